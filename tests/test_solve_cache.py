"""A repeated `holocon solve` of an unchanged file skips the symbolic work (observed through HOLOCON_CACHE_LOG)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def solve(*args: str, cache: Path, log: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache), "HOLOCON_CACHE_LOG": str(log)}
    return subprocess.run(
        [sys.executable, "-m", "holocon", "solve", *args, "--format", "json"], capture_output=True, cwd=REPO, env=env, timeout=300
    )


def events(log: Path) -> list[str]:
    return [line.split()[0] for line in log.read_text().splitlines()] if log.exists() else []


def test_second_solve_of_the_disk_reuses_derivation_and_closed_form(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    first = solve("--mu", "0.1", cache=cache, log=log)
    assert first.returncode == 0, first.stderr.decode()
    # The mass-matrix derivation and the closed form are the two symbolic steps of a solve.
    assert events(log) == ["miss", "stored", "miss", "stored"]
    second = solve("--mu", "0.1", cache=cache, log=log)
    assert second.returncode == 0
    assert events(log)[4:] == ["hit", "hit"]
    assert second.stdout == first.stdout
    document = json.loads(second.stdout)
    assert document["closed_form"] is not None and document["diagnostics"]["method"] == "closed-form"


def test_a_new_mu_reuses_the_derivation_but_not_the_closed_form(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    assert solve("--mu", "0.1", cache=cache, log=log).returncode == 0
    assert solve("--mu", "0.2", cache=cache, log=log).returncode == 0
    assert events(log)[4:] == ["hit", "miss", "stored"]


def test_numeric_only_system_and_no_cache(tmp_path: Path) -> None:
    cache, log = tmp_path / "cache", tmp_path / "events.log"
    assert solve("pendulum", "--t-end", "1", "--samples", "5", cache=cache, log=log).returncode == 0
    first_run = events(log)
    # the derivation, and the finding that there is no closed form, are both stored
    assert first_run == ["miss", "stored", "miss", "stored"]
    assert solve("pendulum", "--t-end", "1", "--samples", "5", cache=cache, log=log).returncode == 0
    assert events(log)[len(first_run):] == ["hit", "hit"]
    before = events(log)
    assert solve("pendulum", "--t-end", "1", "--samples", "5", "--no-cache", cache=cache, log=log).returncode == 0
    assert events(log) == before
