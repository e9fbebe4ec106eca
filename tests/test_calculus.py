"""holocon.symbolic.calculus: operation_count is sympy.count_ops, on random expressions and on the derivations' own results."""

from __future__ import annotations

import pytest
import sympy
from hypothesis import given, settings

from holocon.io.load import load_system
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import derive
from tests.conftest import SYSTEMS_DIR
from tests.test_rational import expressions

X, Y, Z = sympy.symbols("x y z", real=True)
A = sympy.Symbol("a", positive=True)


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(expressions)
def test_operation_count_is_count_ops(expr: sympy.Expr) -> None:
    """The same number as sympy.count_ops for any expression of the grammar (sums, products, powers, functions)."""
    assert operation_count(expr) == sympy.count_ops(expr)


def test_operation_count_follows_count_ops_in_its_corners() -> None:
    """Negated terms and products, denominators (a number times a sum is a sum), exp(-u), floats, Max, derivatives."""
    f = sympy.Function("f")
    for expr in [
        -X, -2 * X, -X / 2, 1 / X, -1 / X, X**-2, -(X**-2), 2 / X, -2 / (3 * X), X / (Y + Z), -X * Y / (Z + 1) ** 2,
        sympy.exp(-X), -sympy.exp(-X) * Y, sympy.exp(X * Y) / Z, X ** (A * Y), sympy.sqrt(2) / 3, -sympy.sqrt(X) / (2 * Y),
        sympy.Float(2.5) * X / Y, 1 / sympy.sin(X), -X + Y, -X - Y, X - Y, sympy.Rational(-1, 3), sympy.Integer(3),
        sympy.Max(X, Y, Z), sympy.Derivative(f(X), X), X ** sympy.Rational(-3, 2) * Y, sympy.exp(-A) * X, -(X + Y) * Z,
        sympy.exp(-X - Y) / (X + 1), 1 / (X * Y), 1 / (2 * X * Y), -Y / (2 * X**2), X * (Y + Z) / (2 * (X**2 + Y**2)),
    ]:
        assert operation_count(expr) == sympy.count_ops(expr), expr


@pytest.mark.slow
def test_operation_count_on_derived_results() -> None:
    """Every acceleration, multiplier and momentum of two built-in systems, and their subexpressions."""
    for name in ("circling-pivot", "double-atwood"):
        derivation = derive(load_system(SYSTEMS_DIR / f"{name}.yaml"))
        for result in (*derivation.accelerations, *derivation.multipliers, *derivation.momenta):
            for node in sympy.preorder_traversal(result):
                assert operation_count(node) == sympy.count_ops(node), node
