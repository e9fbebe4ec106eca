"""The derivation cache: hits observed through HOLOCON_CACHE_LOG, damaged and foreign entries, concurrency."""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import pickle
import subprocess
from pathlib import Path

import pytest
from conftest import SYSTEMS_DIR, loaded
from helpers import run_holocon

from holocon import __version__
from holocon.io.cache import (
    CACHE_FORMAT,
    ENV_LOG,
    cache_dir,
    cache_info,
    cache_key,
    cached_derive,
    clear_cache,
    fingerprinted_sources,
    read_entry,
    write_entry,
)
from holocon.io.load import load_system, load_system_text
from holocon.render import json as render_json
from holocon.symbolic.derive import derive

CHEAP = str(SYSTEMS_DIR / "rotating-wire.yaml")


@pytest.fixture
def log(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A cache event log for this test."""
    path = tmp_path / "events.log"
    monkeypatch.setenv(ENV_LOG, str(path))
    return path


def events(log: Path) -> list[str]:
    """The event names logged so far."""
    return [line.split(" ")[0] for line in log.read_text().splitlines()] if log.exists() else []


def only_entry(directory: Path) -> Path:
    entries = sorted(directory.glob("*.entry"))
    assert len(entries) == 1, entries
    return entries[0]


def test_second_derive_is_a_hit_with_identical_output(tmp_path: Path, log: Path) -> None:
    system = loaded(str(SYSTEMS_DIR / "cone.yaml"))  # its results keep unevaluated products such as (a + b)/2
    first = cached_derive(system, directory=tmp_path)
    assert events(log) == ["miss", "stored"]
    second = cached_derive(system, directory=tmp_path)
    assert events(log) == ["miss", "stored", "hit"]
    assert second == first
    assert render_json.render_derivation(second) == render_json.render_derivation(derive(system))


def test_key_follows_content_and_options_not_the_path(tmp_path: Path, log: Path) -> None:
    text = Path(CHEAP).read_text()
    here, there = load_system_text(text, "here.yaml"), load_system_text(text, "there.yaml")
    assert cache_key(here, {"mu": None}) == cache_key(there, {"mu": None})
    assert cache_key(here, {"mu": None}) != cache_key(here, {"mu": "0.5"})
    assert cache_key(here, {}) != cache_key(load_system_text(text + "# edited\n", "here.yaml"), {})
    cached_derive(here, directory=tmp_path)
    moved = cached_derive(there, directory=tmp_path)
    assert events(log)[-1] == "hit"
    assert moved.system.source == "there.yaml"  # the copy answers under its own name
    numeric = cached_derive(here, 0.25, directory=tmp_path)
    assert events(log)[-2:] == ["miss", "stored"]
    assert numeric == derive(here, mu=0.25)


def test_no_cache_neither_reads_nor_writes(tmp_path: Path, log: Path) -> None:
    cached_derive(loaded(CHEAP), use_cache=False, directory=tmp_path)
    assert events(log) == [] and cache_info(tmp_path).entries == 0


@pytest.mark.parametrize("damage", ["truncate", "flip-payload-byte", "garble-header", "empty", "binary-noise"])
def test_a_damaged_entry_is_ignored_and_rebuilt(tmp_path: Path, log: Path, damage: str) -> None:
    system = loaded(CHEAP)
    good = cached_derive(system, directory=tmp_path)
    entry = only_entry(tmp_path)
    data = entry.read_bytes()
    damaged = {
        "truncate": data[: len(data) // 2],
        "flip-payload-byte": data[:-10] + bytes([data[-10] ^ 0xFF]) + data[-9:],
        "garble-header": b"holocon-cache 1 0.0.0" + data[21:],
        "empty": b"",
        "binary-noise": os.urandom(4096),
    }[damage]
    entry.write_bytes(damaged)
    rebuilt = cached_derive(system, directory=tmp_path)
    assert events(log)[-3:] == ["damaged", "miss", "stored"]
    assert rebuilt == good
    assert entry.read_bytes() == data  # the rebuilt entry is whole again (pickling is deterministic)
    cached_derive(system, directory=tmp_path)
    assert events(log)[-1] == "hit"


class _Planted:
    """A pickle payload that would run a command when unpickled by an unrestricted loader."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def test_an_entry_with_a_valid_digest_but_foreign_code_is_refused(tmp_path: Path, log: Path) -> None:
    system = loaded(CHEAP)
    cached_derive(system, directory=tmp_path)
    entry = only_entry(tmp_path)
    key = entry.name.removesuffix(".entry")
    marker = tmp_path / "executed"
    payload = pickle.dumps(_Planted(marker))
    header = f"holocon-cache {CACHE_FORMAT} {__version__} {key} {len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode()
    entry.write_bytes(header + payload)
    assert read_entry(entry, key) is None
    assert not marker.exists()
    assert cached_derive(system, directory=tmp_path) == derive(system)
    assert "damaged" in events(log)


def test_an_entry_writable_by_others_is_not_trusted(tmp_path: Path, log: Path) -> None:
    system = loaded(CHEAP)
    cached_derive(system, directory=tmp_path)
    only_entry(tmp_path).chmod(0o666)
    cached_derive(system, directory=tmp_path)
    assert events(log)[-3:] == ["foreign", "miss", "stored"]
    assert only_entry(tmp_path).stat().st_mode & 0o777 == 0o600  # replaced by a private one


def test_an_unwritable_cache_does_not_fail_the_derivation(tmp_path: Path, log: Path) -> None:
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("a file where the cache directory should be")
    assert cached_derive(loaded(CHEAP), directory=blocked) == derive(loaded(CHEAP))
    assert events(log) == ["miss", "unwritable"]


def _hammer(arguments: tuple[Path, str, int]) -> list[str]:
    """Write and read one entry many times; report what each read saw."""
    path, key, rounds = arguments
    derivation = derive(load_system(CHEAP))
    seen = []
    for _ in range(rounds):
        write_entry(path, key, derivation)
        value = read_entry(path, key)
        seen.append("whole" if value == derivation else "missing" if value is None else "wrong")
    return seen


@pytest.mark.slow
def test_concurrent_writers_never_leave_half_an_entry(tmp_path: Path) -> None:
    path, key = tmp_path / "shared.entry", "k" * 64
    context = multiprocessing.get_context("fork")
    with context.Pool(4) as pool:
        results = pool.map(_hammer, [(path, key, 15)] * 4)
    assert all(outcome == "whole" for seen in results for outcome in seen)
    assert read_entry(path, key) == derive(load_system(CHEAP))
    assert list(tmp_path.glob(".*.tmp")) == []  # every temporary file was renamed into place


def test_cache_directory_precedence(tmp_path: Path) -> None:
    home = Path.home()
    assert cache_dir({"HOLOCON_CACHE_DIR": str(tmp_path), "XDG_CACHE_HOME": "/x"}) == tmp_path
    assert cache_dir({"XDG_CACHE_HOME": "/var/cache/me"}) == Path("/var/cache/me/holocon")
    assert cache_dir({"XDG_CACHE_HOME": "relative/dir"}) == home / ".cache" / "holocon"  # the spec says ignore it
    assert cache_dir({}) == home / ".cache" / "holocon"


def test_clear_removes_only_holocon_entries(tmp_path: Path) -> None:
    cached_derive(loaded(CHEAP), directory=tmp_path)
    (tmp_path / "notes.txt").write_text("not ours")
    info = cache_info(tmp_path)
    assert info.entries == 1 and info.size == only_entry(tmp_path).stat().st_size
    removed = clear_cache(tmp_path)
    assert removed.entries == 1 and removed.size == info.size
    assert cache_info(tmp_path).entries == 0
    assert (tmp_path / "notes.txt").read_text() == "not ours"


def run_cli(*args: str, cache: Path) -> subprocess.CompletedProcess:
    return run_holocon(*args, cache=cache, env={ENV_LOG: str(cache.parent / "events.log")})


@pytest.mark.slow
def test_a_repeated_cli_derive_skips_the_derivation(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = run_cli("derive", "disk", "--format", "json", cache=cache)
    second = run_cli("derive", "disk", "--format", "json", cache=cache)
    assert first.returncode == second.returncode == 0
    assert second.stdout == first.stdout
    assert events(tmp_path / "events.log") == ["miss", "stored", "hit"]
    bypass = run_cli("derive", "disk", "--format", "json", "--no-cache", cache=cache)
    assert bypass.stdout == first.stdout and events(tmp_path / "events.log") == ["miss", "stored", "hit"]
    info = run_cli("cache", "info", cache=cache)
    assert f"directory: {cache}" in info.stdout.decode() and "entries:   1" in info.stdout.decode()
    cleared = run_cli("cache", "clear", cache=cache)
    assert cleared.returncode == 0 and "removed 1 entry" in cleared.stdout.decode()
    assert cache_info(cache).entries == 0


def test_the_code_fingerprint_covers_every_stage_that_shapes_a_result() -> None:
    """Every module of the stages before rendering is hashed (it once hashed only io/, its own folder); render/ is not."""
    import holocon

    package = Path(holocon.__file__).resolve().parent
    hashed = {path.relative_to(package).as_posix() for path in fingerprinted_sources()}
    for stage in ("io", "symbolic", "numeric", "analysis"):
        modules = {path.relative_to(package).as_posix() for path in (package / stage).glob("*.py")}
        assert modules, stage
        assert modules - {"io/cache.py"} <= hashed, stage
    assert {"model.py", "io/load.py", "symbolic/derive.py", "numeric/model.py"} <= hashed
    assert not any(name.startswith("render/") for name in hashed)
    assert "io/cache.py" not in hashed
