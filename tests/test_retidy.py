"""calculus.at_value, which puts a number in for mu where derive used subs: the same expressions, node for node."""

from __future__ import annotations

import pytest
import sympy
from conftest import SYSTEMS_DIR, derived

from holocon.symbolic.calculus import at_value
from holocon.symbolic.derive import with_mu

# Files whose results hold mu inside sums, products, powers, exp(mu t) and trigonometric functions of the state and
# of time: a damped rotating curve with a multiplier, a time-dependent mass, a driven loop.
FILES = ("rotating-ellipse.yaml", "caldirola-kanai.yaml", "slider-crank.yaml")


def _results(path: str) -> list[sympy.Expr]:
    """Every expression of a derivation with mu symbolic that derive or with_mu evaluates at a number."""
    derivation = derived(path)
    return [
        derivation.lagrangian,
        *(side for e in derivation.equations for side in (e.lhs, e.rhs)),
        *derivation.accelerations, *derivation.multipliers, *derivation.constraint_forces, *derivation.momenta,
        *derivation.forcing, *derivation.abbreviated.values(),
    ]


@pytest.mark.parametrize("name", FILES)
@pytest.mark.parametrize("value", [sympy.Integer(0), sympy.Rational(1, 10), sympy.Rational(-7, 3)])
def test_at_value_is_subs_on_derived_results(name: str, value: sympy.Rational) -> None:
    """Node for node (srepr) what subs gives, at mu = 0 and at other numbers, for every kind of result."""
    path = str(SYSTEMS_DIR / name)
    mu = derived(path).mu
    results = _results(path)
    assert any(result.has(mu) for result in results)
    for result in results:
        assert sympy.srepr(at_value(result, mu, value)) == sympy.srepr(result.subs(mu, value))


def test_at_value_evaluates_what_subs_evaluates() -> None:
    """exp(0) = 1, 0 * anything = 0, a power of 0 and a quotient are rebuilt and evaluated as subs rebuilds them."""
    mu, t, x = sympy.symbols("mu t x", real=True)
    expr = sympy.exp(mu * t) * sympy.sin(x) + mu**2 / (1 + mu) + sympy.cos(mu * x) * x**mu - 3 * mu * t / (x**2 + mu)
    assert at_value(expr, mu, 0) == sympy.sin(x) + 1
    for value in (0, sympy.Rational(1, 10), 2):
        assert sympy.srepr(at_value(expr, mu, value)) == sympy.srepr(expr.subs(mu, value))


def test_with_mu_is_the_substituted_derivation() -> None:
    """with_mu (at_value) gives each result of the symbolic derivation with the number put in, mu = 0 limit kept."""
    derivation = derived(str(SYSTEMS_DIR / "rotating-ellipse.yaml"))
    numeric = with_mu(derivation, 0.1)
    tenth = sympy.Rational(1, 10)
    assert numeric.mu == tenth
    for given, put in zip((*derivation.accelerations, *derivation.multipliers), (*numeric.accelerations, *numeric.multipliers)):
        assert put == given.subs(derivation.mu, tenth)
        assert not put.has(derivation.mu)
    assert numeric.mu_zero == derivation.mu_zero
    assert dict(numeric.abbreviated) == {key: value.subs(derivation.mu, tenth) for key, value in derivation.abbreviated.items()}
