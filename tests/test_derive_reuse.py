"""Results derive and the canonical part take from one another instead of forming them again: a limit free of mu,
the mu -> 0 forms through the definitions, -dL/dt of the energy function, tidy's own trigonometric grouping."""

from __future__ import annotations

import random

import pytest
import sympy
from helpers import REPO

from holocon.io.load import load_system
from holocon.symbolic.abbreviate import abbreviations, derivation_results
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.canonical import canonical
from holocon.symbolic.derive import derive
from holocon.symbolic.simplify import _as_fraction, collected_by_trig, tidy, tidy_collects

SLIDER_CRANK = REPO / "systems" / "slider-crank.yaml"
CIRCLING_PIVOT = REPO / "systems" / "circling-pivot.yaml"


@pytest.fixture(scope="module")
def slider_crank():
    """The driven slider-crank (two time-dependent loop constraints), derived once."""
    return derive(load_system(SLIDER_CRANK))


@pytest.fixture(scope="module")
def circling_pivot():
    """The pendulum on a circling pivot (definitions u, w), derived once, and its printed results by key."""
    derivation = derive(load_system(CIRCLING_PIVOT))
    limit = derivation.mu_zero
    named = derivation_results(
        derivation.accelerations, derivation.multipliers, derivation.constraint_forces, limit.accelerations, limit.multipliers,
        derivation.system,
    )
    return derivation, named


def _point(system, generator: random.Random) -> dict[sympy.Symbol, float]:
    """A random state, time, mu and parameter values (not special: no zero, no symmetric values)."""
    point = {symbol: generator.uniform(-1, 1) for symbol in (*system.coordinates, *system.velocities)}
    point.update({system.time: generator.uniform(0, 3), system.mu: generator.uniform(0.1, 0.5)})
    point.update({parameter.symbol: generator.uniform(0.5, 2) for parameter in system.parameters})
    return point


def _close(a: sympy.Expr, b: sympy.Expr, point: dict[sympy.Symbol, float]) -> bool:
    left, right = complex(a.evalf(subs=point)), complex(b.evalf(subs=point))
    return abs(left - right) <= 1e-9 * max(1.0, abs(left), abs(right))


def test_a_limit_free_of_mu_is_the_result_itself_and_every_limit_is_the_result_at_mu_zero(slider_crank):
    system, mu = slider_crank.system, slider_crank.mu
    limits = slider_crank.mu_zero
    free = [i for i, value in enumerate(slider_crank.accelerations) if not value.has(mu)]
    assert free == [0, 1]  # phi and x follow the crank alone: the loop closes them at every instant
    assert all(limits.accelerations[i] is slider_crank.accelerations[i] for i in free)
    generator = random.Random(26)
    grow = sympy.exp(mu * system.time)
    for _ in range(3):
        point = _point(system, generator)
        at_zero = {**point, mu: 0.0}
        for value, limit in zip(slider_crank.accelerations, limits.accelerations):
            assert _close(limit, value, at_zero)
        for value, limit in zip(slider_crank.multipliers, limits.multipliers):
            assert _close(limit, value / grow, at_zero)


def test_the_energy_functions_explicit_time_part_is_minus_dl_dt_on_the_manifold(slider_crank):
    system = slider_crank.system
    energy = canonical(slider_crank).energy
    # the independent route: L as derive stores it, differentiated in t at fixed q, dot(q), then put on the manifold
    on_manifold = dict(slider_crank.dependent_velocities)
    expected = -sympy.diff(slider_crank.lagrangian, system.time).xreplace(on_manifold)
    expected0 = -sympy.diff(system.lagrangian0, system.time).xreplace(on_manifold)
    generator = random.Random(10)
    for _ in range(3):
        point = _point(system, generator)
        assert _close(energy.energy_function_explicit_time, expected, point)
        assert _close(energy.explicit_time, expected0, point)


def test_limits_through_the_definitions_are_those_of_rewriting_each_limit_alone(circling_pivot):
    derivation, named = circling_pivot
    system = derivation.system
    keys = {key: key.removeprefix("mu_zero.") for key in named if key.startswith("mu_zero.")}
    direct, from_results = abbreviations(system, named), abbreviations(system, named, keys)
    assert set(keys) <= set(direct)  # every limit of the circling pivot is shorter through its definitions
    assert dict(from_results) == dict(direct)
    assert all(operation_count(from_results[key]) < operation_count(named[key]) for key in keys)


@pytest.mark.parametrize("text", [
    "(a*sin(t)**2*cos(t) + b*cos(t)**3 + a*cos(t)*sin(s)**2)/(c*cos(s) + d)",
    "(sin(t)*cos(s) + cos(t)*sin(s) + a*sin(t)**2 + a*cos(t)**2)/(sin(s)**2 + b)",
    "a*sin(t)*cos(t)**2 + a*sin(t)**3 - b*cos(s)*sin(s) + c",
])
def test_tidy_is_at_most_as_long_as_the_trigonometric_grouping_it_collects(text):
    expr = sympy.sympify(text)
    fraction = _as_fraction(expr)
    written = fraction.as_expr()
    assert tidy_collects(written, fraction)
    assert operation_count(tidy(written, fraction)) <= operation_count(collected_by_trig(fraction))


def test_tidy_does_not_collect_where_tangents_are_rewritten_first():
    expr = sympy.sympify("(tan(t)**2 + 1)*a/(b + cos(t))")
    fraction = _as_fraction(expr)
    assert not tidy_collects(fraction.as_expr(), fraction)


def test_constraint_forces_through_the_definitions_are_the_multipliers_forms_times_the_jacobian(circling_pivot):
    derivation, named = circling_pivot
    system, jacobian = derivation.system, derivation.constraint_jacobian
    forces = [f"constraint_forces.{q}" for q in system.coordinate_names]
    sums = {key: [(f"multipliers.{k}", jacobian[row, i]) for row, k in enumerate(system.multiplier_names)] for i, key in enumerate(forces)}
    direct, from_multipliers = abbreviations(system, named), abbreviations(system, named, sums=sums)
    for key in forces:  # lambda in (u, w) times grad f: shorter than rewriting the expanded force on its own
        assert operation_count(from_multipliers[key]) < operation_count(direct[key]) < operation_count(named[key])
        assert derivation.abbreviated[key] == from_multipliers[key]
    generator = random.Random(5)
    definitions = {sympy.Symbol(name, real=True): value for name, value in system.definitions}
    rates = {sympy.Symbol(f"dot({name})", real=True): sympy.diff(value, system.time) + sum(
        (sympy.diff(value, q) * qd for q, qd in zip(system.coordinates, system.velocities)), sympy.Integer(0))
        for name, value in system.definitions}
    for _ in range(3):
        point = _point(system, generator)
        for key in forces:
            in_state = from_multipliers[key].xreplace(rates).xreplace(definitions)
            assert _close(in_state, named[key], point), key
