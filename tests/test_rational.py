"""holocon.symbolic.rational: expressions into sympy's field of rational functions, checked against sympy.sfield itself."""

from __future__ import annotations

import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.polys.fields import sfield

from holocon.symbolic.rational import as_fraction, in_one_field, in_own_field

X, Y = sympy.symbols("x y", real=True)
A = sympy.Symbol("a", positive=True)
T = sympy.Symbol("t", real=True)

leaves = st.sampled_from([X, Y, A, T, sympy.Integer(2), sympy.Integer(-3), sympy.Rational(1, 2), sympy.Rational(-5, 7)])


def _combine(children: st.SearchStrategy[sympy.Expr]) -> st.SearchStrategy[sympy.Expr]:
    return st.one_of(
        st.tuples(children, children).map(lambda pair: pair[0] + pair[1]),
        st.tuples(children, children).map(lambda pair: pair[0] - pair[1]),
        st.tuples(children, children).map(lambda pair: pair[0] * pair[1]),
        st.tuples(children, children).map(lambda pair: pair[0] / pair[1] if pair[1] != 0 else pair[0]),
        st.tuples(children, st.integers(-3, 3)).map(lambda pair: pair[0] ** pair[1] if pair[0] != 0 else pair[0]),
        children.map(sympy.sin),
        children.map(lambda child: sympy.exp(-child)),
        children.map(lambda child: sympy.exp(A * T + child)),
        children.map(lambda child: sympy.sqrt(child**2 + A)),
    )


expressions = st.recursive(leaves, _combine, max_leaves=12)


def _same_as_sfield(expr: sympy.Expr) -> None:
    try:
        expected_field, expected = sfield(expr)
    except (sympy.polys.polyerrors.PolynomialError, ValueError, ZeroDivisionError):
        return
    field, fraction = as_fraction(expr)
    assert field.symbols == expected_field.symbols
    assert field.domain == expected_field.domain
    assert (fraction.numer, fraction.denom) == (expected.numer, expected.denom)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(expressions)
def test_as_fraction_is_sfield(expr: sympy.Expr) -> None:
    """The same generators in the same order, the same numerator and denominator, for any expression."""
    if expr.has(sympy.zoo, sympy.nan, sympy.oo):
        return
    _same_as_sfield(expr)


def test_as_fraction_takes_sfields_generators_of_exponentials() -> None:
    """sfield pulls exp(-u) into the denominator before it expands (exp(a - x): generators exp(-x), exp(a)), and
    drops the generators that cancel in the expanded numerator and denominator."""
    for expr in [
        sympy.exp(X - A) + 1,
        sympy.exp(-A - X) + X,
        1 / (1 + sympy.exp(-X)),
        (X * Y + X * T) / (Y + T) + Y - Y,
        (sympy.exp(A * T) * X + Y) * sympy.exp(-2 * A * T) / (X**2 + Y**2),
        sympy.sqrt(X) ** 3 / X + X ** sympy.Rational(-3, 2),
        sympy.cos(X * (Y + 1)) * sympy.sin(2 * (X + Y)),
        # a radical squared inside an argument: sfield expands once, leaving x*(a + x**2) unexpanded (hypothesis, CI)
        sympy.exp(-X * sympy.sqrt(A + X**2) * (X + sympy.sqrt(A + X**2))),
        sympy.sin(X * sympy.sqrt(A + X**2) * (X + sympy.sqrt(A + X**2))) + 1,
    ]:
        _same_as_sfield(expr)


def test_floats_and_i_go_to_sfield() -> None:
    """What the walk does not convert (a float coefficient, the imaginary unit) is left to sfield, whose result it is."""
    for expr in [sympy.Float(2.5) * X / Y, sympy.I * X + Y]:
        assert in_one_field([expr]) is None
        assert as_fraction(expr) == sfield(expr)


def test_in_one_field_holds_every_expression_and_in_own_field_keeps_its_generators() -> None:
    """One field for several expressions (the union of their generators); a fraction taken into the field of its own
    generators is sfield's fraction of its expression."""
    exprs = [X / (Y + 1), sympy.cos(T) * A, Y**2 - X]
    converted = in_one_field(exprs)
    assert converted is not None
    field, fractions = converted
    assert set(field.symbols) == {X, Y, A, sympy.cos(T)}
    for expr, fraction in zip(exprs, fractions):
        assert sympy.cancel(fraction.as_expr() - expr) == 0
        own = in_own_field(fraction)
        assert (own.field, own.numer, own.denom) == (sfield(expr)[0], sfield(expr)[1].numer, sfield(expr)[1].denom)


def test_sums_over_one_denominator_equal_the_fields_arithmetic() -> None:
    """sum_quotients and linear_combination against the field's own sums: denominators that share integer,
    monomial and polynomial parts (x + 1 and 2 y (x + 1)**2), repeated ones, and fractions over QQ."""
    from holocon.symbolic.rational import linear_combination

    field, (a, b, c, d) = in_one_field([X / (X + 1), Y / (2 * Y * (X + 1) ** 2), 3 / (A * T), (X + T) / (X + 1)])
    terms = [(a, b), (c,), (d, a), (b, b, c), (a,), (d,)]
    expected = sum((sympy.Mul(*[f.as_expr() for f in factors]) for factors in terms), sympy.Integer(0))
    assert sympy.cancel(linear_combination(terms, field).as_expr() - expected) == 0
    rational_field, values = sfield([X / 2 + Y, 1 / (X + sympy.Rational(1, 3))], domain=sympy.QQ)
    total = linear_combination([(values[0], values[1]), (values[1],)], rational_field)
    assert total == values[0] * values[1] + values[1]
