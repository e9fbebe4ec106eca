"""shared_fractions by polynomial composition: the same fractions as substituting and converting each result."""

from __future__ import annotations

import pytest
import sympy

from holocon.io.load import load_system
from holocon.symbolic.abbreviate import (
    Rewriting,
    _composed,
    _composed_fractions,
    _fraction,
    rewriting,
    shared_fractions,
)
from holocon.symbolic.rational import polynomials


@pytest.fixture(scope="module")
def ellipse_rules() -> Rewriting:
    rules = rewriting(load_system("systems/rotating-ellipse.yaml"))
    assert rules is not None and len(rules.substitutions) == 2
    return rules


def _symbols(rules: Rewriting) -> dict[str, sympy.Symbol]:
    return {str(symbol): symbol for substitution in rules.substitutions for symbol in substitution}


def _values(rules: Rewriting) -> list[sympy.Expr]:
    s = _symbols(rules)
    x, y, xd, yd = s["x"], s["y"], s["dot(x)"], s["dot(y)"]
    a, b, w, t = sympy.symbols("a b w t", real=True)
    return [
        # a denominator that becomes u**2 + ... only after the substitution, a numerator sharing a factor with it
        (x**2 * b**2 + y**2 * a**2) * xd / (a**2 * x * yd - b**2 * y * xd + 3),
        (x * yd - y * xd) ** 2 / (a * x + b * y) - w * sympy.cos(w * t) * x,
        (x + y) * (x - y) / (x**2 - y**2 + xd),  # no cancellation before substituting, one after is not expected
        xd**3 * sympy.sin(w * t) / (y**2 + 1),
    ]


def test_composed_fractions_equal_substituted_conversions(ellipse_rules: Rewriting) -> None:
    values = _values(ellipse_rules)
    composed = _composed_fractions(values, ellipse_rules)
    assert composed is not None and set(composed) == set(values)
    for value in values:
        for substitution, fraction in zip(ellipse_rules.substitutions, composed[value]):
            alone = _fraction(value.xreplace(dict(substitution)))
            assert fraction is not None and alone is not None
            assert fraction.field.symbols == alone.field.symbols
            assert fraction.numer == alone.numer.set_ring(fraction.numer.ring)
            assert fraction.denom == alone.denom.set_ring(fraction.denom.ring)


def test_coordinate_inside_a_function_falls_back_to_substituting(ellipse_rules: Rewriting) -> None:
    x = _symbols(ellipse_rules)["x"]
    values = [*_values(ellipse_rules)[:1], sympy.sin(x) / (x + 2)]
    assert _composed_fractions(values, ellipse_rules) is None
    shared = shared_fractions(values, ellipse_rules)
    assert shared is not None
    for substitution, fraction in zip(ellipse_rules.substitutions, shared[values[1]]):
        alone = _fraction(values[1].xreplace(dict(substitution)))
        assert fraction is not None and alone is not None and fraction.as_expr() == alone.as_expr()


def test_composition_past_its_bound_gives_none(ellipse_rules: Rewriting) -> None:
    s = _symbols(ellipse_rules)
    value = (s["x"] + s["y"]) ** 6
    image = sympy.Symbol("u", real=True) + 1
    field, ((numerator, _), (image_numerator, _)) = polynomials([value, image])
    index = field.ring.symbols.index(s["x"])
    assert _composed(numerator, {index: image_numerator}, 10) is None
    full = _composed(numerator, {index: image_numerator}, 1000)
    assert full is not None and full.as_expr() == sympy.expand(value.xreplace({s["x"]: image}))
