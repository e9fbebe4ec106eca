"""derive's skipped steps (issue 26, session 13): each against the step it skips, on real derivations.

- rational.lowest_terms proves numerator and denominator coprime but for their integer and monomial contents
  (images modulo a prime in one generator at a time) and then skips sympy's gcd: the fraction must be the one
  field.new computes, and the proof must never pass where the parts share a factor.
- the solve keeps its fractions (routes.solved_fractions_in_order), and tidy starts from them
  (simplify.known_fraction) instead of converting each result back into a field: the fraction must be the one
  the conversion gives, and tidy's result the same.
"""

from __future__ import annotations

import random

import pytest
import sympy
from helpers import derive_linear_system
from sympy.polys.fields import FracField
from sympy.polys.orderings import lex

from holocon.symbolic import rational
from holocon.symbolic.routes import solved_fractions_in_order, solved_in_order
from holocon.symbolic.simplify import _as_fraction, known_fraction, tidy

# files whose solve runs in a field with functions as generators (the ellipse, the flywheel), by the reduced route
# (the Atwood machines, the slider-crank) and the whole augmented system
SYSTEMS = ("systems/rotating-ellipse.yaml", "systems/double-atwood.yaml", "systems/slider-crank.yaml",
           "benchmarks/systems/flywheel-field.yaml", "systems/spinning-hoop.yaml")


@pytest.fixture(scope="module")
def solved() -> dict[str, list[tuple[int, sympy.Expr, object]]]:
    """Each system's solve results with their fractions (solved_fractions_in_order), computed once for the module."""
    found = {}
    for path in SYSTEMS:
        linear = derive_linear_system(path)[0]
        found[path] = list(solved_fractions_in_order(linear.mass, linear.forcing, linear.jacobian, linear.bias, linear.dependent))
    return found


def test_the_fractions_come_with_the_values_of_the_solve_they_are_the_expressions_of(solved) -> None:
    with_fractions = 0
    for path, results in solved.items():
        linear = derive_linear_system(path)[0]
        plain = list(solved_in_order(linear.mass, linear.forcing, linear.jacobian, linear.bias, linear.dependent))
        assert plain == [(index, value) for index, value, _ in results]
        for _, value, fraction in results:
            if fraction is not None:
                with_fractions += 1
                assert fraction.as_expr() == value
    assert with_fractions >= 10


def test_known_fraction_is_the_conversion_of_the_value_and_tidy_is_unchanged(solved) -> None:
    hits = 0
    for results in solved.values():
        for _, value, fraction in results:
            known = known_fraction(value, fraction)
            if known is None:
                continue
            hits += 1
            converted = _as_fraction(value)
            assert converted is not None
            assert (known.field, known.numer, known.denom) == (converted.field, converted.numer, converted.denom)
            assert sympy.srepr(tidy(value, known)) == sympy.srepr(tidy(value))
    assert hits >= 10


def test_known_fraction_refuses_a_fraction_of_other_generators() -> None:
    a, b, x = sympy.symbols("a b x", real=True)
    field = FracField((a, b, sympy.cos(x), x), sympy.ZZ, lex)
    fraction = field.new(field.ring(a + 2 * b), field.ring(a * sympy.cos(x) + 1))
    value = fraction.as_expr()
    assert known_fraction(value, fraction) == _as_fraction(value)
    # the same value, given a fraction whose field orders the generators otherwise: refused, not mistaken
    other = FracField((sympy.cos(x), b, a), sympy.ZZ, lex)
    assert rational.own_fraction(value, other.new(other.ring(a + 2 * b), other.ring(a * sympy.cos(x) + 1))) is None
    assert known_fraction(value, None) is None
    plain = FracField((a, b), sympy.ZZ, lex)
    assert known_fraction(a + b, plain.from_expr(a + b)) is None  # no denominator: tidy expands it, no fraction


def _pairs_of_results(solved) -> list[tuple[FracField, object, object]]:
    """Uncancelled numerator/denominator pairs built of the solves' results: each alone, and products of two, whose
    common factors the cancellation must find (results of at most 60 terms: sympy's gcds of larger products are the
    slow part of such a test, not the proof)."""
    values = [value for results in solved.values() for _, value, _ in results]
    pairs = []
    for first, second in zip(values, values[1:] + values[:1]):
        converted = rational.polynomials([first, second])
        if converted is None:
            continue
        field, ((n1, d1), (n2, d2)) = converted
        pairs.append((field, n1, d1))
        if len(n1) + len(d1) + len(n2) + len(d2) <= 60:
            pairs += [(field, n1 * d2, d1 * d2), (field, n1 * n2, d1 * n2)]
    return pairs


def test_lowest_terms_is_field_new_on_the_derivations_fractions(solved) -> None:
    pairs = _pairs_of_results(solved)
    assert len(pairs) >= 20
    for field, numerator, denominator in pairs:
        mine, reference = rational.lowest_terms(field, numerator, denominator), field.new(numerator, denominator)
        assert (mine.numer, mine.denom) == (reference.numer, reference.denom)


def test_the_coprimality_proof_never_passes_parts_with_a_common_factor() -> None:
    rng = random.Random(26)
    symbols = sympy.symbols("x y z w", real=True)
    w = symbols[-1]
    field = FracField((*symbols, sympy.sin(w), sympy.cos(w)), sympy.ZZ, lex)
    ring = field.ring
    generators = ring.gens

    def random_poly(terms: int) -> object:
        poly = ring.zero
        for _ in range(terms):
            monomial = ring.one
            for generator in generators:
                monomial *= generator ** rng.randint(0, 2)
            poly += rng.choice([-3, -2, -1, 1, 2, 5]) * monomial
        return poly

    proven = 0
    for _ in range(60):
        common = random_poly(rng.randint(2, 4))
        numerator, denominator = random_poly(rng.randint(1, 6)), random_poly(rng.randint(2, 6))
        if not numerator or not denominator or common.is_ground:
            continue
        for n, d, shared in ((numerator, denominator, False), (numerator * common, denominator * common, True)):
            split = rational._coprime_but_terms(n, d)
            reference = field.new(n, d)
            if split is not None:
                proven += 1
                (_, n_rest), (_, d_rest) = split
                assert n_rest.gcd(d_rest).is_ground  # only ever a proof of what the gcd says
                assert not (shared and not common.exquo(rational.term_content(common)[0]).is_ground)
            mine = rational.lowest_terms(field, n, d)
            assert (mine.numer, mine.denom) == (reference.numer, reference.denom)
    assert proven >= 20  # the proof passes on most coprime pairs: the path is taken, not only its fallback


def test_lowest_terms_takes_out_integer_and_monomial_contents() -> None:
    a, b, c = sympy.symbols("a b c", real=True)
    field = FracField((a, b, c), sympy.ZZ, lex)
    ring = field.ring
    numerator = ring(-6 * a**3 * b * (a + b + c))
    denominator = ring(-4 * a * b**2 * (a * c - b + 1))
    assert rational._coprime_but_terms(numerator, denominator) is not None
    result = rational.lowest_terms(field, numerator, denominator)
    reference = field.new(numerator, denominator)
    assert (result.numer, result.denom) == (reference.numer, reference.denom)
    assert result.denom.LC > 0
    assert rational.lowest_terms(field, ring.zero, denominator) == field.new(ring.zero, denominator)
    with pytest.raises(ZeroDivisionError):
        rational.lowest_terms(field, numerator, ring.zero)
