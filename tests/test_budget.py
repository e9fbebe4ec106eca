"""Budgets of derive's exact steps: the solve falls back to the mass-matrix form, a simplification to the result
as solved; CPU-time limits nest; the cache keys a result by its budgets; the options are checked."""

from __future__ import annotations

import random
import time
from pathlib import Path

import pytest
import sympy
from conftest import SYSTEMS_DIR
from helpers import REPO, invoke, run_holocon

from holocon.budget import SIMPLIFY_SECONDS, SOLVE_SECONDS, Budgets, Profile, cpu_limit
from holocon.errors import UsageError
from holocon.io.cache import cached_derive
from holocon.io.load import load_system
from holocon.symbolic.calculus import operation_count, within
from holocon.symbolic.derive import derive, implicit_reason

TEST_SYSTEMS = REPO / "tests" / "systems"
FOUR_BAR = TEST_SYSTEMS / "four-bar.yaml"  # explicit solve estimated under EXPLICIT_MAX_TERMS, never finishing
DUMBBELL = TEST_SYSTEMS / "dumbbell-parabola.yaml"  # both ends on y = k x**2, `independent:` given
SETUP_SECONDS = 3.0  # CPU seconds allowed beyond the budgets for the steps without one (equations, checks)


def _spin(seconds: float) -> None:
    """Burn CPU time (a stand-in for a long exact step that cannot be interrupted any other way)."""
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_cpu_limit_cuts_the_block_and_says_so() -> None:
    with cpu_limit(0.2) as spent:
        _spin(5)
    assert not spent.finished
    assert 0.15 < spent.used < 1.5


def test_cpu_limit_lets_a_finished_block_be() -> None:
    with cpu_limit(5) as spent:
        _spin(0.05)
    assert spent.finished


def test_inner_limit_cuts_the_inner_block_only() -> None:
    with cpu_limit(3) as outer:
        with cpu_limit(0.1) as inner:
            _spin(5)
        _spin(0.1)
    assert not inner.finished and outer.finished


def test_outer_limit_that_ends_first_cuts_the_outer_block() -> None:
    reached = False
    with cpu_limit(0.2) as outer:
        with cpu_limit(5) as inner:
            _spin(5)
        reached = True
    assert not outer.finished and not reached
    assert inner.finished  # it never saw its own alarm: the outer one ended both


def test_outer_limit_is_rearmed_after_an_inner_one() -> None:
    with cpu_limit(0.5) as outer:
        with cpu_limit(0.1):
            _spin(5)
        _spin(5)  # the outer alarm still fires, with what was left of it
    assert not outer.finished
    assert outer.used < 2


def test_wall_time_bound_is_unaffected_by_a_cpu_limit() -> None:
    with within(30) as wall, cpu_limit(0.1) as cpu:
        _spin(5)
    assert not cpu.finished and wall.finished


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf"), True, "5"])
def test_budgets_reject_what_is_not_a_positive_number(value: object) -> None:
    with pytest.raises(UsageError, match="solve_budget"):
        Budgets(solve=value)  # type: ignore[arg-type]


def test_four_bar_falls_back_to_mass_matrix_within_its_budget() -> None:
    system = load_system(FOUR_BAR)
    started = time.process_time()
    fallback = derive(system, budgets=Budgets(solve=1.0))
    spent = time.process_time() - started
    assert fallback.form == "mass_matrix" and fallback.solve_budget == 1.0
    assert spent < 1.0 + SETUP_SECONDS
    assert "ran past its budget of 1 s" in implicit_reason(fallback)
    # the fallback is the mass-matrix form itself: the same linear system as when that form is requested
    requested = derive(system, explicit=False)
    assert requested.solve_budget is None and "requested" in implicit_reason(requested)
    assert fallback.mass_matrix == requested.mass_matrix
    assert fallback.constraint_jacobian == requested.constraint_jacobian
    assert fallback.forcing == requested.forcing and fallback.constraint_bias == requested.constraint_bias
    assert fallback.accelerations == () and fallback.multipliers == ()


def test_four_bar_through_the_command_line_prints_the_note(tmp_path: Path) -> None:
    result = run_holocon("derive", str(FOUR_BAR), "--solve-budget", "1", "--no-cache", text=True)
    assert result.returncode == 0, result.stderr
    note = " ".join(result.stdout.split())
    assert "ran past its budget of 1 s of CPU time" in note
    assert "use --explicit" in note


def test_explicit_has_no_solve_budget() -> None:
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    cut = derive(system, budgets=Budgets(solve=1e-4))
    assert cut.form == "mass_matrix" and cut.solve_budget == pytest.approx(1e-4)
    forced = derive(system, explicit=True, budgets=Budgets(solve=1e-4))
    assert forced.form == "explicit" and forced.solve_budget is None and len(forced.accelerations) == 4


def _on_manifold(system_name: str, symbols: set[sympy.Symbol], seed: int) -> dict[sympy.Symbol, sympy.Expr]:
    """A pseudo-random point, on the double pendulum's constraint manifold where that is the system."""
    rng = random.Random(seed)
    point: dict[sympy.Symbol, sympy.Expr] = {
        s: sympy.Rational(rng.randint(11, 97), rng.randint(7, 31)) for s in sorted(symbols, key=lambda s: s.name)
    }
    if system_name == "double-pendulum":  # the bobs at angles a, b from the vertical, turning at rates da, db
        by_name = {s.name: s for s in symbols}
        l1, l2 = (point[by_name[name]] for name in ("l1", "l2"))
        a, b, da, db = sympy.Rational(2, 7), sympy.Rational(-5, 9), sympy.Rational(3, 4), sympy.Rational(-1, 3)
        place = {
            "x1": l1 * sympy.sin(a), "y1": -l1 * sympy.cos(a),
            "x2": l1 * sympy.sin(a) + l2 * sympy.sin(b), "y2": -l1 * sympy.cos(a) - l2 * sympy.cos(b),
            "dot(x1)": l1 * sympy.cos(a) * da, "dot(y1)": l1 * sympy.sin(a) * da,
            "dot(x2)": l1 * sympy.cos(a) * da + l2 * sympy.cos(b) * db, "dot(y2)": l1 * sympy.sin(a) * da + l2 * sympy.sin(b) * db,
        }
        point.update({by_name[name]: value for name, value in place.items() if name in by_name})
    return point


# the Schur, reduced and full routes (the first evaluated at 40 digits on its manifold: slow)
@pytest.mark.parametrize("name", [pytest.param("double-pendulum", marks=pytest.mark.slow), "double-atwood", "disk"])
def test_simplify_budget_keeps_the_results_as_solved(name: str) -> None:
    system = load_system(SYSTEMS_DIR / f"{name}.yaml")
    profile = Profile()
    cut = derive(system, budgets=Budgets(simplify=1e-4), profile=profile)
    whole = derive(system)
    assert cut.form == whole.form == "explicit"
    assert any("simplifications ran past their budget" in note for note in profile.notes)
    results = (*cut.accelerations, *cut.multipliers, *cut.constraint_forces, *cut.mu_zero.accelerations)
    simplified = (*whole.accelerations, *whole.multipliers, *whole.constraint_forces, *whole.mu_zero.accelerations)
    # the same functions on the constraint manifold ...
    point = _on_manifold(name, set().union(*(e.free_symbols for e in (*results, *simplified))), 1)
    for a, b in zip(results, simplified):
        difference = sympy.N((a - b).xreplace(point), 40)
        assert abs(difference) <= 1e-25 * max(1, abs(sympy.N(b.xreplace(point), 40)))
    # ... and not simplified: no shorter in all
    assert sum(map(operation_count, results)) >= sum(map(operation_count, simplified))


def test_cache_keys_a_result_by_its_budgets(tmp_path: Path) -> None:
    system = load_system(FOUR_BAR)
    first = cached_derive(system, directory=tmp_path, budgets=Budgets(solve=0.5))
    again = cached_derive(system, directory=tmp_path, budgets=Budgets(solve=0.5))
    larger = cached_derive(system, directory=tmp_path, budgets=Budgets(solve=1.0))
    assert first.solve_budget == again.solve_budget == 0.5
    assert larger.solve_budget == 1.0  # not the entry the smaller budget cut short
    assert len(list(tmp_path.glob("*"))) == 2


def test_default_budgets_stay_out_of_the_key(tmp_path: Path) -> None:
    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    cached_derive(system, directory=tmp_path)
    cached_derive(system, directory=tmp_path, budgets=Budgets(SOLVE_SECONDS, SIMPLIFY_SECONDS))
    assert len(list(tmp_path.glob("*"))) == 1


@pytest.mark.parametrize("value", ["0", "-2", "abc", "nan"])
def test_budget_options_reject_bad_values(value: str) -> None:
    for option in ("--solve-budget", "--simplify-budget"):
        result = invoke("derive", "pendulum", option, value)
        assert result.exit_code == 2, result.output
        assert option in result.output


def test_library_budget_arguments_are_checked() -> None:
    import holocon

    with pytest.raises(UsageError, match="simplify_budget"):
        holocon.derive("pendulum", simplify_budget=-1, use_cache=False)


@pytest.mark.slow
def test_dumbbell_on_parabola_returns_within_its_budget() -> None:
    system = load_system(DUMBBELL)
    started = time.process_time()
    derivation = derive(system)
    spent = time.process_time() - started
    assert derivation.form in ("explicit", "mass_matrix")
    assert spent < SOLVE_SECONDS + SIMPLIFY_SECONDS + SETUP_SECONDS
