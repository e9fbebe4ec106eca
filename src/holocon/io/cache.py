"""A derivation cache on disk, so that a repeated derive or solve of an unchanged file skips the symbolic work.

Entries live in $HOLOCON_CACHE_DIR, else $XDG_CACHE_HOME/holocon, else ~/.cache/holocon. The key is the
sha256 of the file's text, the derive options, holocon's version and a fingerprint of holocon's own source
(so that an edited engine never serves stale results). An entry is a one-line header

    holocon-cache <format> <holocon version> <key> <payload bytes> <sha256 of payload>

followed by the value (a Derivation, or another frozen record of sympy objects) as JSON data: a table of
expression nodes of an explicit list of classes and the records around them (see "encoding" below; never a
pickle, and no string ever reaches sympify). Generated numeric code (holocon.numeric.model's source text, and the
closed form's evaluation code) is stored the same way under the magic "holocon-code", its payload JSON text: `cached_text` reads and writes it, keyed like
the derivation (`text_key`: the file's text, the options, the version and the engine fingerprint), and it
imports nothing heavier than hashlib and json, so a cached solve never loads sympy. Code read back is
executed only after holocon.numeric.model.validate_source has accepted it. Writes go through a temporary file and os.replace, so concurrent
workers never see half an entry. On reading, anything unexpected (wrong header, key, length or digest,
an entry not owned by this user or writable by others, a node or record outside the admitted lists, a name
that is not holocon's, code that holocon.numeric.model's validator refuses, printed LaTeX with a command sympy does
not print) makes the entry count as absent: it is rebuilt, never trusted.

The header catches damage, not malice: like any cache, the directory (created 0700) must be private to
the user. Set HOLOCON_CACHE_LOG=FILE to append one line per cache event ("hit KEY SOURCE", "miss",
"stored", "damaged", "foreign", "unwritable", "unfaithful"), which is how the tests observe hits without timing.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import re
import stat
import time
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from holocon.budget import Budgets, Profile, timed
from holocon.io.files import replacing
from holocon.model import frozen_mapping

if TYPE_CHECKING:
    from holocon.model import Derivation, System

T = TypeVar("T")
CACHE_FORMAT = 3  # 3: SystemInfo carries the units; 2: value entries are JSON node tables (1 was pickle)
MAGIC = "holocon-cache"
CODE_MAGIC = "holocon-code"
ENTRY_SUFFIX = ".entry"
ENV_DIR = "HOLOCON_CACHE_DIR"
ENV_LOG = "HOLOCON_CACHE_LOG"
MAX_HEADER = 512
NOT_IN_DERIVATION = ("render/", "io/cache.py", "budget.py", "__main__.py")  # output and plumbing only


class UnfaithfulEntry(Exception):
    """A derivation that would not come back from the cache exactly as it went in (so it is not stored)."""


@dataclass(frozen=True)
class CacheInfo:
    """What a cache directory holds."""

    directory: Path
    entries: int
    size: int  # bytes
    skipped: tuple[str, ...] = ()  # what clear_cache left, each "name (why)"


def cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """The cache directory: $HOLOCON_CACHE_DIR, else $XDG_CACHE_HOME/holocon, else ~/.cache/holocon."""
    environ = os.environ if environ is None else environ
    if environ.get(ENV_DIR):
        return Path(environ[ENV_DIR]).expanduser()
    xdg = environ.get("XDG_CACHE_HOME", "")
    # The XDG spec says a relative XDG_CACHE_HOME is invalid and must be ignored.
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "holocon"


def fingerprinted_sources() -> tuple[Path, ...]:
    """holocon's library sources that a cached result depends on (the whole package but output and plumbing)."""
    package = Path(__file__).resolve().parent.parent  # holocon/, not this module's io/ folder
    # A deny-list rather than an allow-list: a module added later counts until it is known not to matter.
    return tuple(path for path in sorted(package.rglob("*.py")) if not path.relative_to(package).as_posix().startswith(NOT_IN_DERIVATION))


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 over holocon's library sources: a development edit to the engine invalidates old entries."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in fingerprinted_sources():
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
    budgets: Budgets | None = None,
    profile: Profile | None = None,
) -> Derivation:
    """`derive(system, mu, explicit, budgets)` (with its canonical part when asked), from the cache when an intact entry exists.

    `profile` collects the seconds of derive's steps, the canonical part's and the cache's own (reading, writing).
    """
    from holocon.model import Derivation
    from holocon.symbolic.derive import derive

    computing = [0.0, 0.0]  # the wall and CPU seconds of compute(), when the cache missed

    def compute() -> Derivation:
        started, cpu = time.perf_counter(), time.process_time()
        derivation = derive(system, mu=mu, explicit=explicit, budgets=budgets, profile=profile)
        if with_canonical and derivation.canonical is None:
            from holocon.symbolic.canonical import canonical

            with timed(profile, "canonical"):
                derivation = dataclasses.replace(derivation, canonical=canonical(derivation))
        computing[:] = [time.perf_counter() - started, time.process_time() - cpu]
        return derivation

    options: dict[str, object] = {"mu": None if mu is None else repr(float(mu))}
    if explicit is not None:
        # only when forced, so that the keys of entries written without the option stay valid
        options["explicit"] = bool(explicit)
    if budgets is not None and budgets != Budgets():
        # a result a budget cut short (the mass-matrix form, results left as solved) is not served to a run that
        # gives more; the default budgets stay out of the key, as `explicit` does
        options["budgets"] = budgets.key()
    started, cpu = time.perf_counter(), time.process_time()
    derivation = cached(
        "derive+canonical" if with_canonical else "derive", system, options, compute, Derivation,
        use_cache=use_cache, directory=directory,
    )
    if profile is not None and use_cache and system.text:  # what the cache itself took: reading, decoding, writing
        profile.seconds["cache"] = profile.seconds.get("cache", 0.0) + time.perf_counter() - started - computing[0]
        profile.cpu["cache"] = profile.cpu.get("cache", 0.0) + time.process_time() - cpu - computing[1]
    # The text is identical; only the name it was read under may differ, so the fresh System is kept, with the
    # energies in the shortest form derive gave them (derive's reduced Lagrangian), as a fresh derivation has them.
    if derivation.system is system:
        return derivation
    reduced = derivation.system
    fresh = dataclasses.replace(system, kinetic=reduced.kinetic, potential=reduced.potential, lagrangian0=reduced.lagrangian0)
    return dataclasses.replace(derivation, system=fresh)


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
        checks = [c for c in (check, _text_check(kind)) if c is not None]
        if stored is not None and checks:
            try:
                for check_text in checks:
                    check_text(stored)
            except Exception:  # noqa: BLE001  (anything a parser of our own format raises is damage, not an error)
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


# The cache's own check of each kind of code entry whose fields reach an output, applied whatever check the
# caller passes: a closed form's printed LaTeX goes into reports (holocon.numeric.model.check_closed_code).
TEXT_CHECKS = {"closed-form-code": ("holocon.numeric.model", "check_closed_code")}


def _text_check(kind: str) -> Callable[[str], object] | None:
    if kind not in TEXT_CHECKS:
        return None
    import importlib

    module, name = TEXT_CHECKS[kind]
    return getattr(importlib.import_module(module), name)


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
    try:
        payload = _pickle(value)
        faithful = _unpickle(payload) == value
    except (_Refused, ValueError, TypeError, RecursionError) as error:
        raise UnfaithfulEntry(f"the value cannot be cached: {error}") from None
    if not faithful:
        # Structural equality is what the renderers see; an entry that would print differently is not kept.
        raise UnfaithfulEntry("the value does not survive encoding unchanged")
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
    """Count the entries and bytes in the cache directory (HoloconError if it cannot be read)."""
    directory = cache_dir() if directory is None else directory
    entries, _, _ = _survey(directory)
    return CacheInfo(directory, len(entries), sum(size for _, size in entries))


def clear_cache(directory: Path | None = None) -> CacheInfo:
    """Delete holocon's entries (and stale temporary files) from the cache directory; report what went and what stayed.

    Only regular files of this user with holocon's own names are removed (the variable may point at a directory
    with other files); anything else there (other names, directories, symbolic links, others' files) is left and
    named in `skipped`, as is an entry that cannot be removed. HoloconError if the directory cannot be read.
    """
    directory = cache_dir() if directory is None else directory
    entries, temporaries, skipped = _survey(directory)
    removed, size = 0, 0
    for path, length in entries + temporaries:
        try:
            path.unlink()
        except FileNotFoundError:
            continue  # another process removed or replaced it
        except OSError as error:
            skipped.append(f"{path.name} (cannot be removed: {error.strerror or error})")
            continue
        size += length
        removed += path.name.endswith(ENTRY_SUFFIX)
    return CacheInfo(directory, removed, size, tuple(skipped))


_ENTRY_NAME = re.compile(r"[0-9a-f]{64}" + re.escape(ENTRY_SUFFIX))
_TEMPORARY_NAME = re.compile(r"\.[0-9a-f]{16}\..*\.tmp")  # files.replacing's name for an entry being written


def _survey(directory: Path) -> tuple[list[tuple[Path, int]], list[tuple[Path, int]], list[str]]:
    """The directory's entries and temporaries (path, bytes) that are ours, and what else is there, described."""
    from holocon.errors import HoloconError

    entries: list[tuple[Path, int]] = []
    temporaries: list[tuple[Path, int]] = []
    skipped: list[str] = []
    try:
        if not directory.is_dir():
            if directory.exists() or directory.is_symlink():
                raise HoloconError(f"the cache directory {directory} is not a directory", f"remove it or set {ENV_DIR}")
            return entries, temporaries, skipped
        names = sorted(os.listdir(directory))
    except OSError as error:
        raise HoloconError(f"cannot read the cache directory {directory}: {error.strerror or error}",
                           f"check its permissions or set {ENV_DIR}") from None
    for name in names:
        path = directory / name
        ours = _ENTRY_NAME.fullmatch(name) or _TEMPORARY_NAME.fullmatch(name)
        try:
            status = path.lstat()
        except OSError:
            continue  # gone since the listing
        if not ours:
            skipped.append(f"{name} (not a holocon cache file)")
        elif os.path.islink(path) or not stat.S_ISREG(status.st_mode):
            skipped.append(f"{name} (not a regular file)")
        elif hasattr(os, "getuid") and status.st_uid != os.getuid():
            skipped.append(f"{name} (belongs to another user)")
        else:
            (entries if _ENTRY_NAME.fullmatch(name) else temporaries).append((path, status.st_size))
    return entries, temporaries, skipped


# --- encoding --------------------------------------------------------------------------------------
#
# A value entry is JSON data, never a pickle: a table of expression nodes, each naming its kind from a fixed
# list and its arguments by their index in the table (earlier entries only, so the table is a DAG), and the
# value as a tree of plain data, holocon's records and node references. Decoding builds every node itself,
# with arguments that are nodes it built (no string ever reaches a sympy constructor, so nothing is sympified),
# and every record from its fields without running its code. A value holding anything else (a class outside
# these lists, a name that is not holocon's, a non-finite or oversized number) is not written ("unfaithful")
# and, read back, is damage. Expressions keep the structure they were built with (evaluate=False): sympy's
# own reconstruction would distribute Mul(1/2, a + b) into a/2 + b/2 and print differently.

# Expression classes by the key the table names them with: what holocon's language, its derivations and
# dsolve's constant-coefficient solutions are made of.
_COMPOUND_NAMES = {
    "Add": "Add", "Mul": "Mul", "Pow": "Pow", "exp": "exp", "log": "log", "sin": "sin", "cos": "cos", "tan": "tan",
    "sec": "sec", "csc": "csc", "cot": "cot", "asin": "asin", "acos": "acos", "atan": "atan", "atan2": "atan2",
    "acot": "acot", "asec": "asec", "acsc": "acsc", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "coth": "coth",
    "sech": "sech", "csch": "csch", "asinh": "asinh", "acosh": "acosh", "atanh": "atanh", "Abs": "Abs", "sign": "sign",
    "DiracDelta": "DiracDelta", "re": "re", "im": "im",
}
_SINGLETON_NAMES = ("Zero", "One", "NegativeOne", "Half", "Pi", "Exp1", "ImaginaryUnit", "Infinity", "NegativeInfinity",
                    "ComplexInfinity", "NaN")
# holocon's records (frozen dataclasses of data) by module and class name
_RECORD_NAMES = {
    "holocon.model": ("System", "Parameter", "Shape", "Drawing", "Equation", "MuZero", "Derivation"),
    "holocon.errors": ("SourcePosition",),
    "holocon.symbolic.canonical": ("Canonical", "EnergyBalance", "HamiltonEquation", "Hamiltonian", "Legendre", "Reduced"),
    "holocon.symbolic.closed_form": ("ClosedForm",),
}
# The symbols holocon makes: a name of the language, dot(name), ddot(name), p_name, lambda_k, L0, mu, t.
_SYMBOL_NAME = re.compile(r"(?:d{1,2}ot\()?[A-Za-z][A-Za-z0-9_]{0,79}\)?")
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")  # in record text: tab and newlines only
MAX_FLOAT_PRECISION = 4096  # bits (holocon's Floats have 53, nfloat's 17 digits about 60)
MAX_FLOAT_EXPONENT = 1 << 20
MAX_INTEGER_BITS = 4096


class _Refused(ValueError):
    """Something in a value or an entry outside what the encoding admits."""


@functools.lru_cache(maxsize=1)
def _classes() -> tuple[dict[str, type], dict[type, str], dict[str, object]]:
    """The admitted sympy classes (imported once, on first use): compound, their keys, singletons."""
    import sympy

    compound = {key: getattr(sympy, name) for key, name in _COMPOUND_NAMES.items()}
    singletons = {name: getattr(sympy.S, name) for name in _SINGLETON_NAMES}
    return compound, {cls: key for key, cls in compound.items()}, singletons


@functools.cache
def _record_class(key: str) -> type | None:
    """The admitted record class named `key` ('module.Name'), its module imported on first use; else None.

    One module at a time: a cached derivation holds no ClosedForm, so reading it never imports
    closed_form (and numpy with it).
    """
    import importlib

    module, _, name = key.rpartition(".")
    if name not in _RECORD_NAMES.get(module, ()):
        return None
    return getattr(importlib.import_module(module), name)


def _record_key(cls: type) -> str | None:
    """The key of an admitted record class, or None for any other class."""
    key = f"{cls.__module__}.{cls.__qualname__}"
    return key if cls.__qualname__ in _RECORD_NAMES.get(cls.__module__, ()) and _record_class(key) is cls else None


class _Encoder:
    """Turns a value into the JSON data of an entry (raises _Refused on anything outside the admitted set)."""

    def __init__(self) -> None:
        import sympy

        self.sympy = sympy
        self.compound, self.compound_keys, singletons = _classes()
        self.singleton_keys = {type(value): name for name, value in singletons.items()}
        self.nodes: list[list] = []
        self.index: dict[int, int] = {}
        self.keep: list[object] = []  # the encoded nodes stay alive, so that their ids stay theirs

    def value(self, obj: object) -> object:
        sympy = self.sympy
        kind = type(obj)
        if obj is None or kind in (bool, int, str):
            if kind is int and obj.bit_length() > MAX_INTEGER_BITS:
                raise _Refused("integer too large")
            return obj
        if kind is float:
            return obj
        if kind is tuple:
            return [self.value(item) for item in obj]
        if kind is list:
            return {"L": [self.value(item) for item in obj]}
        if kind is types.MappingProxyType or kind is dict:
            return {"m" if kind is types.MappingProxyType else "d": [[self.value(k), self.value(v)] for k, v in obj.items()]}
        if kind in (sympy.MutableDenseMatrix, sympy.ImmutableDenseMatrix):
            return {"M": ["mutable" if kind is sympy.MutableDenseMatrix else "immutable", obj.rows, obj.cols,
                          [self.node(entry) for entry in obj]]}
        if isinstance(obj, sympy.Basic):
            return {"n": self.node(obj)}
        if (record := _record_key(kind)) is not None:
            return {"r": record, "f": [self.value(getattr(obj, f.name)) for f in dataclasses.fields(obj)]}
        raise _Refused(f"{kind.__module__}.{kind.__qualname__} cannot be cached")

    def node(self, expr: object) -> int:
        found = self.index.get(id(expr))
        if found is not None:
            return found
        sympy = self.sympy
        kind = type(expr)
        if kind is sympy.Symbol:
            entry: list = ["s", expr.name, sorted([key, bool(value)] for key, value in expr.assumptions0.items())]
        elif kind is sympy.Integer:
            entry = ["i", int(expr.p)]
        elif kind is sympy.Rational:
            entry = ["q", int(expr.p), int(expr.q)]
        elif kind is sympy.Float:
            sign, mantissa, exponent, bits = expr._mpf_
            entry = ["f", int(sign), int(mantissa), int(exponent), int(bits), int(expr._prec)]
        elif kind in self.singleton_keys:
            entry = ["c", self.singleton_keys[kind]]
        elif kind in self.compound_keys:
            entry = [self.compound_keys[kind], *(self.node(arg) for arg in expr.args)]
        else:
            raise _Refused(f"{kind.__name__} cannot be cached")
        _check_node(entry)
        self.index[id(expr)] = len(self.nodes)
        self.keep.append(expr)
        self.nodes.append(entry)
        return len(self.nodes) - 1


def _check_node(entry: list) -> None:
    """_Refused unless an atom's fields are holocon's kind of name or a bounded, finite number."""
    kind = entry[0]
    if kind == "s":
        if not (isinstance(entry[1], str) and _SYMBOL_NAME.fullmatch(entry[1])):
            raise _Refused("not a name of holocon's")
    elif kind in ("i", "q", "f") and any(type(n) is not int or n.bit_length() > MAX_INTEGER_BITS for n in entry[1:]):
        raise _Refused("not a bounded integer")


class _Decoder:
    """Builds a value from the JSON data of an entry (raises _Refused on anything the encoder would not write)."""

    def __init__(self, nodes: object) -> None:
        import sympy
        from mpmath.libmp import MPZ

        self.sympy, self.mpz = sympy, MPZ
        self.compound, _, self.singletons = _classes()
        from sympy.core.assumptions import _assume_defined

        self.assumptions = frozenset(_assume_defined)
        if type(nodes) is not list:
            raise _Refused("no node table")
        self.nodes: list[object] = []
        for entry in nodes:
            self.nodes.append(self.build(entry))

    def build(self, entry: object) -> object:
        sympy = self.sympy
        if type(entry) is not list or not entry or type(entry[0]) is not str:
            raise _Refused("not a node")
        kind, fields = entry[0], entry[1:]
        if kind in self.compound:
            if any(type(i) is not int or not 0 <= i < len(self.nodes) for i in fields):
                raise _Refused("argument index out of range")
            arguments = [self.nodes[i] for i in fields]
            cls = self.compound[kind]
            try:
                return cls(*arguments, evaluate=False)
            except TypeError:  # classes without an evaluate flag
                return cls(*arguments)
        _check_node(entry)
        if kind == "s" and len(fields) == 2 and type(fields[1]) is list:
            assumptions = {}
            for pair in fields[1]:
                if type(pair) is not list or len(pair) != 2 or pair[0] not in self.assumptions or type(pair[1]) is not bool:
                    raise _Refused("unknown assumption")
                assumptions[pair[0]] = pair[1]
            return sympy.Symbol(fields[0], **assumptions)
        if kind == "i" and len(fields) == 1:
            return sympy.Integer(fields[0])
        if kind == "q" and len(fields) == 2 and fields[1] > 1:
            value = sympy.Rational(fields[0], fields[1])
            if type(value) is not sympy.Rational or (value.p, value.q) != tuple(fields):
                raise _Refused("not a reduced fraction")
            return value
        if kind == "f" and len(fields) == 5:
            sign, mantissa, exponent, bits, precision = fields
            zero = mantissa == exponent == bits == sign == 0
            if not zero and (sign not in (0, 1) or mantissa <= 0 or mantissa % 2 == 0 or bits != mantissa.bit_length()
                             or abs(exponent) > MAX_FLOAT_EXPONENT or not 0 < precision <= MAX_FLOAT_PRECISION or bits > precision):
                raise _Refused("not a finite, normalized float")
            return sympy.Float._new((sign, self.mpz(mantissa), exponent, bits), precision)
        if kind == "c" and len(fields) == 1 and fields[0] in self.singletons:
            return self.singletons[fields[0]]
        raise _Refused(f"unknown node kind {kind!r}")

    def value(self, data: object) -> object:
        kind = type(data)
        if data is None or kind in (bool, int, float):
            return data
        if kind is str:
            if _CONTROL.search(data):
                raise _Refused("control characters in text")
            return data
        if kind is list:
            return tuple(self.value(item) for item in data)
        if kind is not dict or len(data) not in (1, 2):
            raise _Refused("unknown value")
        if len(data) == 1:
            (tag, body), = data.items()
            if tag == "n" and type(body) is int and 0 <= body < len(self.nodes):
                return self.nodes[body]
            if tag == "L" and type(body) is list:
                return [self.value(item) for item in body]
            if tag in ("m", "d") and type(body) is list:
                pairs = {}
                for pair in body:
                    if type(pair) is not list or len(pair) != 2:
                        raise _Refused("not a pair")
                    key = self.value(pair[0])
                    pairs[key] = self.value(pair[1])
                return frozen_mapping(pairs) if tag == "m" else pairs
            if tag == "M" and type(body) is list and len(body) == 4:
                return self.matrix(*body)
            raise _Refused("unknown value")
        cls = _record_class(data["r"]) if type(data.get("r")) is str else None
        fields = data.get("f")
        if cls is None or type(fields) is not list or len(fields) != len(dataclasses.fields(cls)):
            raise _Refused("unknown record")
        record = object.__new__(cls)  # the fields as stored, without running any of the record's code
        for field, item in zip(dataclasses.fields(cls), fields):
            object.__setattr__(record, field.name, self.value(item))
        return record

    def matrix(self, kind: object, rows: object, cols: object, entries: object) -> object:
        sympy = self.sympy
        if kind not in ("mutable", "immutable") or type(rows) is not int or type(cols) is not int or type(entries) is not list \
                or rows < 0 or cols < 0 or len(entries) != rows * cols:
            raise _Refused("not a matrix")
        if any(type(i) is not int or not 0 <= i < len(self.nodes) for i in entries):
            raise _Refused("matrix entry out of range")
        cls = sympy.MutableDenseMatrix if kind == "mutable" else sympy.ImmutableDenseMatrix
        return cls(rows, cols, [self.nodes[i] for i in entries])


def _pickle(value: object) -> bytes:
    """The payload of a value entry (the name is historical: JSON, not a pickle). _Refused if it holds anything else."""
    encoder = _Encoder()
    try:
        tree = encoder.value(value)
    except RecursionError:
        raise _Refused("nested too deeply") from None
    return json.dumps({"nodes": encoder.nodes, "value": tree}, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _unpickle(payload: bytes) -> object:
    """The value of a payload (_Refused, or json's and sympy's own errors, on anything not written by _pickle)."""
    data = json.loads(payload)
    if type(data) is not dict or set(data) != {"nodes", "value"}:
        raise _Refused("not an entry")
    decoder = _Decoder(data["nodes"])
    return decoder.value(data["value"])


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
    except Exception:  # noqa: BLE001  (a digest-valid but unreadable payload, say after a sympy upgrade, is a miss)
        return None
    return value if type(value) is expected else None


# --- files -----------------------------------------------------------------------------------------


def _is_private(status: os.stat_result) -> bool:
    """Ours and writable only by us (where the platform has owners)."""
    if not hasattr(os, "getuid"):
        return True
    return status.st_uid == os.getuid() and not status.st_mode & 0o022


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
