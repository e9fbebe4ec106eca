"""A derivation cache on disk, so that a repeated derive or solve of an unchanged file skips the symbolic work.

Entries live in $HOLOCON_CACHE_DIR, else $XDG_CACHE_HOME/holocon, else ~/.cache/holocon. The key is the
sha256 of the file's text, the derive options, holocon's version and a fingerprint of holocon's own source
(so that an edited engine never serves stale results). An entry is a one-line header

    holocon-cache <format> <holocon version> <key> <payload bytes> <sha256 of payload>

followed by the pickled value (a Derivation, or another frozen record of sympy objects). Generated numeric
code (holocon.numeric's source text, and the closed form's evaluation code) is stored the same way under the
magic "holocon-code", its payload JSON text, never a pickle: `cached_text` reads and writes it, keyed like
the derivation (`text_key`: the file's text, the options, the version and the engine fingerprint), and it
imports nothing heavier than hashlib and json, so a cached solve never loads sympy. Code read back is
executed only after holocon.numeric.validate_source has accepted it. Writes go through a temporary file and os.replace, so concurrent
workers never see half an entry. On reading, anything unexpected (wrong header, key, length or digest,
an entry not owned by this user or writable by others, a pickle naming anything outside sympy, mpmath
and holocon's record classes) makes the entry count as absent: it is rebuilt, never trusted.

The header catches damage, not malice: like any cache, the directory (created 0700) must be private to
the user. Set HOLOCON_CACHE_LOG=FILE to append one line per cache event ("hit KEY SOURCE", "miss",
"stored", "damaged", "foreign", "unwritable", "unfaithful"), which is how the tests observe hits without timing.
"""

from __future__ import annotations

import copyreg
import dataclasses
import functools
import hashlib
import io
import json
import os
import pickle
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from typing import TYPE_CHECKING

from holocon.files import replacing
from holocon.model import frozen_mapping

if TYPE_CHECKING:
    from holocon.model import Derivation, System

T = TypeVar("T")
CACHE_FORMAT = 1
MAGIC = "holocon-cache"
CODE_MAGIC = "holocon-code"
ENTRY_SUFFIX = ".entry"
ENV_DIR = "HOLOCON_CACHE_DIR"
ENV_LOG = "HOLOCON_CACHE_LOG"
MAX_HEADER = 512
NOT_IN_DERIVATION = ("render/", "cache.py", "budget.py", "__main__.py")  # output and plumbing only
TRUSTED_PREFIXES = ("sympy.", "mpmath.")  # classes only: their constructors rebuild expression trees
TRUSTED_FUNCTIONS = {("holocon.model", "frozen_mapping"), ("holocon.cache", "_rebuild")}
TRUSTED_BUILTINS = {"set", "frozenset", "complex", "slice", "range", "dict", "list", "tuple", "int", "float", "bool", "str"}


class UnfaithfulEntry(Exception):
    """A derivation that would not come back from the cache exactly as it went in (so it is not stored)."""


@dataclass(frozen=True)
class CacheInfo:
    """What a cache directory holds."""

    directory: Path
    entries: int
    size: int  # bytes


def cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """The cache directory: $HOLOCON_CACHE_DIR, else $XDG_CACHE_HOME/holocon, else ~/.cache/holocon."""
    environ = os.environ if environ is None else environ
    if environ.get(ENV_DIR):
        return Path(environ[ENV_DIR]).expanduser()
    xdg = environ.get("XDG_CACHE_HOME", "")
    # The XDG spec says a relative XDG_CACHE_HOME is invalid and must be ignored.
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "holocon"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 over holocon's library sources: a development edit to the engine invalidates old entries."""
    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    # A deny-list rather than an allow-list: a module added later counts until it is known not to matter.
    for path in sorted(package.rglob("*.py")):
        if path.relative_to(package).as_posix().startswith(NOT_IN_DERIVATION):
            continue
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def cache_key(system: System, options: Mapping[str, object]) -> str:
    """The entry key of a system's text under the given derive options."""
    return text_key(system.text, options)


def text_key(text: str, options: Mapping[str, object]) -> str:
    """The entry key of a system file's text under the given options (what cache_key computes for a System)."""
    from holocon import __version__

    material = json.dumps(
        {"format": CACHE_FORMAT, "holocon": __version__, "code": code_fingerprint(), "text": text, "options": dict(options)},
        sort_keys=True, default=repr,
    )
    return hashlib.sha256(material.encode("utf-8")).hexdigest()


def cached_derive(
    system: System,
    mu: float | None = None,
    *,
    use_cache: bool = True,
    with_canonical: bool = False,
    directory: Path | None = None,
    explicit: bool | None = None,
) -> Derivation:
    """`derive(system, mu, explicit)` (with its canonical part when asked), from the cache when an intact entry exists."""
    from holocon.derive import derive
    from holocon.model import Derivation

    def compute() -> Derivation:
        derivation = derive(system, mu=mu, explicit=explicit)
        if with_canonical and derivation.canonical is None:
            from holocon.canonical import canonical

            derivation = dataclasses.replace(derivation, canonical=canonical(derivation))
        return derivation

    options: dict[str, object] = {"mu": None if mu is None else repr(float(mu))}
    if explicit is not None:
        # only when forced, so that the keys of entries written without the option stay valid
        options["explicit"] = bool(explicit)
    derivation = cached(
        "derive+canonical" if with_canonical else "derive", system, options, compute, Derivation,
        use_cache=use_cache, directory=directory,
    )
    # The text is identical; only the name it was read under may differ, so the fresh System is kept.
    return derivation if derivation.system is system else dataclasses.replace(derivation, system=system)


def cached(
    kind: str,
    system: System,
    options: Mapping[str, object],
    compute: Callable[[], T],
    expected: type[T],
    *,
    use_cache: bool = True,
    directory: Path | None = None,
) -> T:
    """compute(), or the value an earlier compute() stored for the same kind, system text and options.

    The value must be a `expected` instance built from sympy objects and holocon's frozen records.
    """
    if not use_cache or not system.text:
        return compute()
    directory = cache_dir() if directory is None else directory
    key = cache_key(system, {"kind": kind, **options})
    path = directory / f"{key}{ENTRY_SUFFIX}"
    stored = read_entry(path, key, system.source, expected)
    if stored is not None:
        _log("hit", key, system.source)
        return stored
    _log("miss", key, system.source)
    value = compute()
    try:
        write_entry(path, key, value)
        _log("stored", key, system.source)
    except UnfaithfulEntry:
        _log("unfaithful", key, system.source)
    except OSError:
        _log("unwritable", key, system.source)  # the cache only saves time; a read-only disk is no error
    return value


def read_entry(path: Path, key: str, source: str = "", expected: type | None = None) -> object | None:
    """The value stored under key at path, or None when it is missing, damaged, not ours or not an `expected`."""
    if expected is None:
        from holocon.model import Derivation

        expected = Derivation
    data = _read_private(path, key, source)
    if data is None:
        return None
    value = _decode(data, key, expected)
    if value is None:
        _log("damaged", key, source)
    return value


def _read_private(path: Path, key: str, source: str) -> bytes | None:
    try:
        with open(path, "rb") as stream:
            if not _is_private(os.fstat(stream.fileno())):
                _log("foreign", key, source)
                return None
            return stream.read()
    except OSError:
        return None


def cached_text(
    kind: str, text: str, source: str, options: Mapping[str, object], compute: Callable[[], str | None] | None,
    *, use_cache: bool = True, directory: Path | None = None, check: Callable[[str], object] | None = None,
) -> str | None:
    """The text (generated code as JSON) stored for kind, file text and options, else compute() stored; None if neither.

    `compute` None only looks up. `check` parses a stored text (raising on anything unexpected, which counts as
    damage); it should not execute anything. Imports neither sympy nor pickle's value classes.
    """
    if not use_cache or not text:
        return compute() if compute is not None else None
    directory = cache_dir() if directory is None else directory
    key = text_key(text, {"kind": kind, **options})
    path = directory / f"{key}{ENTRY_SUFFIX}"
    data = _read_private(path, key, source)
    if data is not None:
        stored = _decode_text(data, key)
        if stored is not None and check is not None:
            try:
                check(stored)
            except Exception:  # anything a parser of our own format raises is damage, not an error
                stored = None
        if stored is not None:
            _log("hit", key, source)
            return stored
        _log("damaged", key, source)
    if compute is None:
        return None
    _log("miss", key, source)
    value = compute()
    if value is None:
        return None
    try:
        write_text_entry(path, key, value)
        _log("stored", key, source)
    except OSError:
        _log("unwritable", key, source)
    return value


def write_text_entry(path: Path, key: str, value: str) -> None:
    """Store text (generated code) under key, atomically, with the checked header of a code entry."""
    _write(path, key, value.encode("utf-8"), CODE_MAGIC)


def _decode_text(data: bytes, key: str) -> str | None:
    payload = _checked_payload(data, key, CODE_MAGIC)
    if payload is None:
        return None
    try:
        return payload.decode("utf-8")
    except UnicodeDecodeError:
        return None


def write_entry(path: Path, key: str, value: object) -> None:
    """Store a value under key, atomically: readers see the old entry or the whole new one."""
    payload = _pickle(value)
    if _unpickle(payload) != value:
        # Structural equality is what the renderers see; an entry that would print differently is not kept.
        raise UnfaithfulEntry("the value does not survive pickling unchanged")
    _write(path, key, payload, MAGIC)


def _write(path: Path, key: str, payload: bytes, magic: str) -> None:
    from holocon import __version__

    header = f"{magic} {CACHE_FORMAT} {__version__} {key} {len(payload)} {hashlib.sha256(payload).hexdigest()}\n"
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    with replacing(path, private=True, prefix=f".{key[:16]}.") as temporary, open(temporary, "wb") as stream:
        stream.write(header.encode("ascii") + payload)
        stream.flush()
        os.fsync(stream.fileno())


def cache_info(directory: Path | None = None) -> CacheInfo:
    """Count the entries and bytes in the cache directory."""
    directory = cache_dir() if directory is None else directory
    entries = _entries(directory)
    return CacheInfo(directory, len(entries), sum(_size(path) for path in entries))


def clear_cache(directory: Path | None = None) -> CacheInfo:
    """Delete holocon's entries (and stale temporary files) from the cache directory; report what went."""
    directory = cache_dir() if directory is None else directory
    # Only holocon's own file names are removed, in case the variable points at a directory with other files.
    doomed = _entries(directory) + (sorted(directory.glob(".*.tmp")) if directory.is_dir() else [])
    removed = CacheInfo(directory, len(_entries(directory)), sum(_size(path) for path in doomed))
    for path in doomed:
        path.unlink(missing_ok=True)
    return removed


# --- encoding --------------------------------------------------------------------------------------


class _Pickler(pickle.Pickler):
    """A pickler that keeps expressions exactly as built and writes the model's read-only mappings.

    sympy's own pickling rebuilds Mul(1/2, a + b) through the evaluating constructor, which distributes
    it into a/2 + b/2: a cached result would then print differently from a fresh one.
    """

    dispatch_table = {**copyreg.dispatch_table, types.MappingProxyType: lambda mapping: (frozen_mapping, (dict(mapping),))}

    def reducer_override(self, obj: object) -> object:
        import sympy

        if isinstance(obj, sympy.Basic) and not obj.is_Atom and isinstance(obj.func, type):
            return _rebuild, (obj.func, obj.args)
        return NotImplemented


def _rebuild(cls: type, args: tuple) -> object:
    """An expression node from its class and arguments, without re-evaluating it."""
    import sympy

    if not (isinstance(cls, type) and issubclass(cls, sympy.Basic)):
        raise pickle.UnpicklingError(f"refusing {cls!r} in a cache entry")
    try:
        return cls(*args, evaluate=False)
    except TypeError:  # classes without an evaluate flag
        return cls(*args)


class _Unpickler(pickle.Unpickler):
    """An unpickler that resolves only sympy/mpmath classes, holocon's record classes and plain builtins."""

    def find_class(self, module: str, name: str) -> object:
        if (module, name) in TRUSTED_FUNCTIONS:
            return super().find_class(module, name)
        if module == "builtins" and name in TRUSTED_BUILTINS:
            return super().find_class(module, name)
        if module.startswith(TRUSTED_PREFIXES) or module.startswith("holocon."):
            found = super().find_class(module, name)
            # sympy classes rebuild expression trees; of holocon only the frozen records are data.
            holocon_record = not module.startswith("holocon.") or dataclasses.is_dataclass(found)
            if isinstance(found, type) and holocon_record:
                return found
        raise pickle.UnpicklingError(f"refusing {module}.{name} in a cache entry")


def _pickle(value: object) -> bytes:
    buffer = io.BytesIO()
    _Pickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(value)
    return buffer.getvalue()


def _checked_payload(data: bytes, key: str, magic: str) -> bytes | None:
    """The payload after an intact header of this magic, key, version, length and digest; else None."""
    newline = data.find(b"\n", 0, MAX_HEADER)
    if newline < 0:
        return None
    from holocon import __version__

    fields = data[:newline].decode("ascii", "replace").split(" ")
    payload = data[newline + 1 :]
    header = [magic, str(CACHE_FORMAT), __version__, key, str(len(payload)), hashlib.sha256(payload).hexdigest()]
    return payload if fields == header else None


def _decode(data: bytes, key: str, expected: type) -> object | None:
    payload = _checked_payload(data, key, MAGIC)
    if payload is None:
        return None
    try:
        value = _unpickle(payload)
    except Exception:  # a digest-valid but unreadable payload (say, a sympy upgrade) is just a miss
        return None
    return value if isinstance(value, expected) else None


def _unpickle(payload: bytes) -> object:
    return _Unpickler(io.BytesIO(payload)).load()


# --- files -----------------------------------------------------------------------------------------


def _is_private(status: os.stat_result) -> bool:
    """Ours and writable only by us (where the platform has owners)."""
    if not hasattr(os, "getuid"):
        return True
    return status.st_uid == os.getuid() and not status.st_mode & 0o022


def _entries(directory: Path) -> list[Path]:
    return sorted(directory.glob(f"*{ENTRY_SUFFIX}")) if directory.is_dir() else []


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _log(event: str, key: str, source: str) -> None:
    target = os.environ.get(ENV_LOG)
    if not target:
        return
    line = f"{event} {key[:16]} {source}\n".encode("utf-8", "replace")
    try:
        # One short O_APPEND write per event keeps lines from concurrent workers whole.
        handle = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        try:
            os.write(handle, line)
        finally:
            os.close(handle)
    except OSError:
        pass
