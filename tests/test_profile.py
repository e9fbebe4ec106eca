"""`holocon derive --profile` (and --debug): where a derivation's time went, on stderr; Profile records in the library."""

from __future__ import annotations

import re
from pathlib import Path

from helpers import run_holocon

import holocon
from holocon.budget import Profile

STEPS = ("load", "equations", "solvability checks", "manifold", "size estimate", "solve", "simplify", "canonical", "rendering")


def _rows(stderr: str) -> dict[str, tuple[float, float]]:
    """The table's rows: step -> (wall s, CPU s)."""
    rows = {}
    for line in stderr.splitlines():
        match = re.fullmatch(r"  (\S.*?)\s+(\d+\.\d{3})\s+(\d+\.\d{3})", line)
        if match:
            rows[match[1]] = (float(match[2]), float(match[3]))
    return rows


def test_profile_prints_every_step_to_stderr_and_leaves_stdout_alone(tmp_path: Path) -> None:
    plain = run_holocon("derive", "pendulum", "--no-cache", text=True)
    profiled = run_holocon("derive", "pendulum", "--no-cache", "--profile", text=True)
    assert plain.returncode == profiled.returncode == 0, profiled.stderr
    assert profiled.stdout == plain.stdout
    assert "profile of pendulum:" in profiled.stderr
    rows = _rows(profiled.stderr)
    assert list(rows) == [*STEPS, "total"]
    wall_total, cpu_total = rows.pop("total")
    assert abs(sum(wall for wall, _ in rows.values()) - wall_total) < 0.01
    assert abs(sum(cpu for _, cpu in rows.values()) - cpu_total) < 0.01
    assert rows["solve"][1] > 0 and rows["simplify"][1] > 0


def test_profile_of_a_cached_derivation_shows_the_cache(tmp_path: Path) -> None:
    first = run_holocon("derive", "pendulum", "--profile", cache=tmp_path, text=True)
    again = run_holocon("derive", "pendulum", "--profile", cache=tmp_path, text=True)
    assert first.returncode == again.returncode == 0
    assert {"cache", "solve"} <= set(_rows(first.stderr))
    rows = _rows(again.stderr)
    assert "cache" in rows and "solve" not in rows and "equations" not in rows  # a hit derives nothing


def test_debug_prints_the_profile_too() -> None:
    result = run_holocon("derive", "pendulum", "--no-cache", "--debug", text=True)
    assert result.returncode == 0
    assert "solve" in _rows(result.stderr)


def test_profile_names_a_budget_fallback() -> None:
    four_bar = Path(__file__).parent / "systems" / "four-bar.yaml"
    result = run_holocon("derive", str(four_bar), "--no-cache", "--profile", "--solve-budget", "0.5", "-s", "equations", text=True)
    assert result.returncode == 0, result.stderr
    assert "note: the exact solve ran past its budget of 0.5 s: mass-matrix form" in result.stderr
    assert 0.4 < _rows(result.stderr)["solve"][1] < 2.0


def test_library_profile_is_the_callers_record() -> None:
    profile = Profile()
    holocon.derive("atwood", use_cache=False, canonical=True, profile=profile)
    assert {"equations", "solve", "simplify", "canonical"} <= set(profile.seconds) == set(profile.cpu)
    assert all(value >= 0 for value in profile.seconds.values())
    table = profile.table("atwood")
    assert table.splitlines()[0] == "profile of atwood:" and "total" in table.splitlines()[-1]
    other = Profile()
    holocon.derive("atwood", use_cache=False, profile=other)
    assert "canonical" not in other.seconds  # each call fills only the record it is given
