"""A repeated `holocon solve` of an unchanged file skips the symbolic work (observed through HOLOCON_CACHE_LOG)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO, run_holocon, solve_noting_sympy

pytestmark = pytest.mark.slow  # each test runs `holocon solve` as real processes, twice


def solve(*args: str, cache: Path, log: Path) -> subprocess.CompletedProcess:
    return run_holocon("solve", *args, "--format", "json", cache=cache, env={"HOLOCON_CACHE_LOG": str(log)})


def events(log: Path) -> list[str]:
    return [line.split()[0] for line in log.read_text().splitlines()] if log.exists() else []


def test_second_solve_of_the_disk_reuses_derivation_and_closed_form(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    first = solve("--mu", "0.1", cache=cache, log=log)
    assert first.returncode == 0, first.stderr.decode()
    # The numeric code (its miss, then the derivation's miss and store, then its store) and the closed form
    # (the sympy record and its evaluation code) are the symbolic steps of a solve.
    assert events(log) == ["miss", "miss", "stored", "stored", "miss", "stored", "miss", "stored"]
    second = solve("--mu", "0.1", cache=cache, log=log)
    assert second.returncode == 0
    # only the generated code is read back: the numeric functions and the closed form's evaluation
    assert events(log)[8:] == ["hit", "hit"]
    assert second.stdout == first.stdout
    document = json.loads(second.stdout)
    assert document["closed_form"] is not None and document["diagnostics"]["method"] == "closed-form"


def test_a_new_mu_reuses_the_derivation_but_not_the_closed_form(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    assert solve("--mu", "0.1", cache=cache, log=log).returncode == 0
    assert solve("--mu", "0.2", cache=cache, log=log).returncode == 0
    # the numeric code hits; the closed form for the new mu is found (its derivation is no longer needed)
    assert events(log)[8:] == ["hit", "miss", "stored", "miss", "stored"]


def test_numeric_only_system_and_no_cache(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    assert solve("pendulum", "--t-end", "1", "--samples", "5", cache=cache, log=log).returncode == 0
    first_run = events(log)
    # the numeric code, the derivation, and the finding that there is no closed form (twice: record and code)
    assert first_run == ["miss", "miss", "stored", "stored", "miss", "stored", "miss", "stored"]
    assert solve("pendulum", "--t-end", "1", "--samples", "5", cache=cache, log=log).returncode == 0
    assert events(log)[len(first_run):] == ["hit", "hit"]
    before = events(log)
    assert solve("pendulum", "--t-end", "1", "--samples", "5", "--no-cache", cache=cache, log=log).returncode == 0
    assert events(log) == before


def test_a_cached_solve_imports_numpy_and_scipy_but_not_sympy(tmp_path: Path) -> None:
    """The second solve of a file runs from the cached source text: sympy never enters sys.modules."""
    cache = tmp_path / "cache"
    seen: set[str] = set()
    for args in (["pendulum", "--t-end", "1", "--samples", "5"], ["--mu", "0.1", "--rows", "3"],
                 ["pendulum", "--t-end", "1", "--samples", "5", "--format", "csv", "--set", "g=9.5"],
                 ["pendulum", "--t-end", "1", "--samples", "5", "--format", "json"],
                 ["disk", "--mu", "0.1", "--samples", "5", "--format", "jsonl"]):
        first = solve_noting_sympy(cache, *args)
        assert first.returncode == 0, first.stderr.decode()
        system = "disk" if args[0].startswith("-") else args[0]  # solve's default system is the disk
        if system not in seen:  # the first run of a file derives, with sympy
            assert "SYMPY ['sympy'" in first.stderr.decode()
        seen.add(system)
        second = solve_noting_sympy(cache, *args)
        assert second.returncode == 0, second.stderr.decode()
        assert "SYMPY []" in second.stderr.decode(), second.stderr.decode()
        assert second.stdout == first.stdout  # and prints exactly what the first run printed


def test_python_importtime_of_a_cached_solve_shows_no_sympy(tmp_path: Path) -> None:
    """`python -X importtime -m holocon solve` of a cached file lists numpy and scipy, and no sympy module."""
    cache = tmp_path / "cache"
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache)}
    command = [sys.executable, "-X", "importtime", "-m", "holocon", "solve", "pendulum", "--t-end", "1", "--samples", "3"]
    assert subprocess.run(command, capture_output=True, cwd=REPO, env=env, timeout=300, check=False).returncode == 0
    run = subprocess.run(command, capture_output=True, cwd=REPO, env=env, timeout=300, check=False)
    imported = [line.rsplit("|", 1)[-1].strip() for line in run.stderr.decode().splitlines() if line.startswith("import time:")]
    assert "numpy" in imported and "scipy" in imported
    assert not [name for name in imported if name.split(".")[0] == "sympy"]


def test_a_tampered_code_entry_is_rebuilt_not_executed(tmp_path: Path) -> None:
    """Generated code in the cache that is not plain arithmetic (here: an import smuggled into it) is refused and rebuilt."""
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    assert solve("pendulum", "--t-end", "1", "--samples", "3", cache=cache, log=log).returncode == 0
    marker = tmp_path / "executed"
    tampered = 0
    for entry in cache.glob("*.entry"):
        data = entry.read_bytes()
        header, _, payload = data.partition(b"\n")
        if not header.startswith(b"holocon-code") or b'"dynamics"' not in payload:
            continue
        document = json.loads(payload)
        source = document["sources"]["dynamics"]
        document["sources"]["dynamics"] = source.replace("):\n", f"):\n    __import__('pathlib').Path({str(marker)!r}).touch()\n", 1)
        new_payload = json.dumps(document).encode()
        import hashlib

        fields = header.decode().split(" ")
        fields[4], fields[5] = str(len(new_payload)), hashlib.sha256(new_payload).hexdigest()  # a valid header: only the code is foreign
        entry.write_bytes(" ".join(fields).encode() + b"\n" + new_payload)
        tampered += 1
    assert tampered == 1
    again = solve("pendulum", "--t-end", "1", "--samples", "3", cache=cache, log=log)
    assert again.returncode == 0, again.stderr.decode()
    assert not marker.exists()
    assert "damaged" in events(log)
