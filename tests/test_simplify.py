"""Bounded-effort simplification: cancel in the field of rational functions, factors as contents, shortest form."""

from __future__ import annotations

import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.polys.fields import sfield

from holocon.symbolic.simplify import (
    factor_terms,
    quick_cancel,
    reduce_fraction,
    reduce_polynomial,
    remainder_modulo,
    shortest,
    split_factors,
    tidy,
)

X, Y, Z = sympy.symbols("x y z", real=True)


def test_quick_cancel_is_cancel_where_there_is_nothing_to_cancel() -> None:
    """Without symbolic denominators it expands, as cancel does; with one it is cancel itself."""
    polynomial = X * (Y + 1) ** 2 / 3 + sympy.sin(X * (Y + Z)) * (X - 1)
    assert quick_cancel(polynomial) == sympy.cancel(polynomial)
    fraction = (X**2 - Y**2) / (X - Y) + Z
    assert quick_cancel(fraction) == sympy.cancel(fraction) == X + Y + Z
    mu, t = sympy.symbols("mu t", real=True)
    for expr in [  # reduced in sympy's field of rational functions: the same results as cancel
        sympy.exp(-mu * t) / (sympy.exp(mu * t) + 1),
        sympy.sin(X) * (X**2 - 1) / ((X - 1) * sympy.cos(Y)),
        sympy.sqrt(2) * X / (X * Y + sympy.sqrt(2) * X),
        sympy.Float(0.5) * X / (X + sympy.Float(1.5) * X * Y),
        sympy.sqrt(-1) * X / (X + sympy.sqrt(-1) * X),  # complex: cancel itself
    ]:
        assert quick_cancel(expr) == sympy.cancel(expr), expr
    # exp of a sum: cancel splits it, quick_cancel keeps it; both are the same function
    growth = (X + 1) * sympy.exp(Y + Z)
    assert sympy.expand(quick_cancel(growth) - sympy.cancel(growth)) == 0


def test_shortest_prefers_fewer_operations_then_shorter_text_then_the_first() -> None:
    assert shortest([X * (Y + Z), X * Y + X * Z]) == X * (Y + Z)
    assert shortest([X + Y, Y + X]) == X + Y  # the same expression: the first
    long_name, short_name = sympy.Symbol("a_long_name"), sympy.Symbol("b")
    assert shortest([long_name + 1, short_name + 1]) == short_name + 1


def test_split_factors_finds_the_factors_free_of_some_generator() -> None:
    """A Jacobian entry y - a sin(omega t) and a parameter combination come out as factors, the rest expanded."""
    a, m, omega, t = sympy.symbols("a m omega t", positive=True)
    pivot = Y - a * sympy.sin(omega * t)
    rest = X**2 + Y**2 + a * X * sympy.cos(omega * t) + 1
    expr = sympy.expand(-m * pivot * rest) / sympy.expand((a + 2 * m) * (X**2 + Z))
    split = split_factors(sfield(expr)[1])
    factors = set(sympy.Mul.make_args(sympy.fraction(split)[0])) | set(sympy.Mul.make_args(sympy.fraction(split)[1]))
    assert {m, sympy.expand(pivot), sympy.expand(rest), a + 2 * m, X**2 + Z} <= factors | {-f for f in factors}
    assert sympy.cancel(split - expr) == 0
    assert sympy.count_ops(split) < sympy.count_ops(expr)


def test_split_factors_keeps_a_factor_in_every_generator_expanded() -> None:
    """(x + y)**2 is free of no generator: no content splits it (sympy.factor would)."""
    expr = sympy.expand((X + Y) ** 2 * Z) / (X - Y)
    split = split_factors(sfield(expr)[1])
    assert sympy.cancel(split - expr) == 0
    assert Z in sympy.Mul.make_args(sympy.fraction(split)[0])
    assert not any(factor.is_Pow and factor.base == X + Y for factor in sympy.preorder_traversal(split))


polynomials = st.lists(
    st.tuples(st.integers(-3, 3), st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)), min_size=1, max_size=4,
).map(lambda terms: sympy.Add(*[c * X**i * Y**j * Z**k for c, i, j, k in terms]))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(polynomials, polynomials, polynomials)
def test_split_factors_and_tidy_are_the_same_function(p: sympy.Expr, q: sympy.Expr, r: sympy.Expr) -> None:
    """Whatever the factors: the split form and tidy's choice equal the expression they came from."""
    if sympy.expand(q * r) == 0:
        return
    expr = sympy.expand(p * r) / sympy.expand(q * r)
    assert sympy.cancel(tidy(expr) - expr) == 0
    fraction = sfield(expr)[1]
    assert sympy.cancel(split_factors(fraction) - expr) == 0


@pytest.mark.slow
@settings(max_examples=80, deadline=None)
@given(polynomials, polynomials)
def test_factor_terms_in_the_ring_is_sympys(p: sympy.Expr, q: sympy.Expr) -> None:
    """Read off the polynomials of a fraction over the integers, factor_terms is sympy.factor_terms of its expression."""
    if sympy.expand(q) == 0:
        return
    fraction = sfield(sympy.expand(3 * X * p) / sympy.expand(-2 * Y * q))[1]
    assert factor_terms(fraction.as_expr(), fraction) == sympy.factor_terms(fraction.as_expr())


def test_reduce_polynomial_divides_by_each_constraint_alone_and_by_all() -> None:
    """(x2 - x1)**2 + (y2 - y1)**2 is l2**2 modulo its own rod; divided by both rods at once (lex order) the first
    takes x1**2 + y1**2 and leaves a longer remainder. The shortest is kept; with nothing shorter, the polynomial."""
    _, (first, second, square, other, plain) = sfield([
        sympy.sympify("x1**2 + y1**2 - l1**2"), sympy.sympify("(x2 - x1)**2 + (y2 - y1)**2 - l2**2"),
        sympy.sympify("3*((x2 - x1)**2 + (y2 - y1)**2)"), sympy.sympify("x1**2 + y1**2 + x1*x2"), sympy.sympify("x1*x2 + l1"),
    ], *sympy.symbols("x1 y1 x2 y2 l1 l2"))
    divisors = [first.numer, second.numer]
    assert reduce_polynomial(square.numer, divisors).as_expr() == 3 * sympy.Symbol("l2") ** 2
    assert reduce_polynomial(other.numer, divisors).as_expr() == sympy.sympify("l1**2 + x1*x2")
    assert reduce_polynomial(plain.numer, divisors) == plain.numer
    assert reduce_polynomial(plain.numer, []) == plain.numer


def test_reduce_fraction_cancels_again_and_keeps_a_fraction_whose_denominator_vanishes_there() -> None:
    x, y, l = sympy.symbols("x y l")
    _, (constraint, fraction, singular) = sfield(
        [x**2 + y**2 - l**2, (x**2 + y**2 - l**2 + l * x) / (x**2 + y**2), x / (x**2 + y**2 - l**2)], x, y, l,
    )
    reduced = reduce_fraction(fraction, [constraint.numer])
    assert sympy.cancel(reduced.as_expr() - x / l) == 0  # (l*x)/(l**2), in lowest terms
    assert reduce_fraction(singular, [constraint.numer]) == singular


_L, _M = sympy.symbols("l m", positive=True)
_XD, _YD = sympy.symbols("xd yd", real=True)
_STATE = (X, Y, _XD, _YD)
_CONSTRAINTS = [
    [X**2 + Y**2 - _L**2, 2 * X * _XD + 2 * Y * _YD],  # a rod and its velocity form (leading coefficient 2)
    [X**2 + Y**2 - _L**2],
    [_M * X**2 + Y**2 - 1],  # a leading coefficient in a parameter: sympy.reduced itself
]
state_polynomials = st.lists(
    st.tuples(st.integers(-3, 3), st.integers(0, 3), st.integers(0, 2), st.integers(0, 2), st.integers(0, 1), st.integers(0, 2)),
    min_size=1, max_size=6,
).map(lambda terms: sympy.Add(*[c * X**i * Y**j * _XD**k * _L**a * _M**b for c, i, j, k, a, b in terms]))


@pytest.mark.slow
@settings(max_examples=120, deadline=None)
@given(state_polynomials, st.sampled_from(range(len(_CONSTRAINTS))), st.integers(1, 3))
def test_remainder_modulo_is_sympy_reduced(part: sympy.Expr, which: int, scale: int) -> None:
    """The same remainder expression as sympy.reduced, whichever way it is computed (in the ring, or by sympy)."""
    constraints = _CONSTRAINTS[which]
    part = sympy.expand(part * scale) / (2 if scale == 3 else 1)  # halves: a remainder with fractions
    assert remainder_modulo(part, constraints, _STATE) == sympy.reduced(sympy.expand(part), constraints, *_STATE)[1]
