"""Reduction modulo time-dependent constraints whose coefficients are sines and cosines of time (a turning plane
x sin(w t) - y cos(w t) = 0, a driven pivot): each sin/cos pair of one argument free of the coordinates is a pair
of generators with s^2 + c^2 = 1, and results are reduced modulo a Groebner basis of the position constraints
(coordinates first in lex order, the trigonometric generators last) and the constraints' velocity forms.

On the hoop bead's manifold R^2 cos^2 + 2 x y sin cos + y^2 (sin^2 - cos^2) + z^2 sin^2 is R^2: the sphere alone
does not show it, the turning plane alone neither, their Groebner basis with sin^2 + cos^2 = 1 does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import sympy
from sympy.polys.orderings import lex
from sympy.polys.polyerrors import BasePolynomialError
from sympy.polys.rings import PolyRing

from holocon.budget import cpu_limit
from holocon.symbolic.calculus import expanded_size
from holocon.symbolic.kinematics import Kinematics
from holocon.symbolic.rational import in_one_field
from holocon.symbolic.simplify import (
    CANCEL_MAX_TERMS,
    _remainder_in_ring,
    has_denominator,
    remainder_modulo,
    shortest,
    tidy,
)

# Bounds of the Groebner basis, by measurement (benchmarks/README.md, session 13 H3): a driven double pendulum's
# (4 coordinates, 3 positions) takes 0.05 s, a driven triple pendulum's (6 coordinates) did not end in 60 s in lex
# order. Past a bound the positions themselves are the divisors (a correct, less thorough reduction).
GROEBNER_SECONDS = 0.5  # CPU seconds, the last resort after the size bounds
MAX_COORDINATES = 4  # coordinates that occur in the position constraints
MAX_POSITIONS = 4  # position constraints, the pair relations included
MAX_PAIRS = 2  # sin/cos pairs (distinct arguments)
MAX_DEGREE = 4  # total degree of a position constraint in the coordinates and the pairs
_FAILURES = (BasePolynomialError, sympy.PolynomialError, ValueError, TypeError, ZeroDivisionError, NotImplementedError)


@dataclass(frozen=True)
class TrigonometricReduction:
    """Constraints as polynomials in the state and in one (sine, cosine) generator pair per time argument."""

    coordinates: tuple[sympy.Symbol, ...]
    velocities: tuple[sympy.Symbol, ...]  # empty where the dependent velocities were eliminated
    pairs: tuple[tuple[sympy.Expr, sympy.Symbol, sympy.Symbol], ...]  # (argument, generator of its sine, of its cosine)
    positions: tuple[sympy.Expr, ...]  # f_k in the generators, then s^2 + c^2 - 1 per pair
    velocity_forms: tuple[sympy.Expr, ...]  # df_k/dt along the motion, in the generators

    @property
    def generators(self) -> tuple[sympy.Symbol, ...]:
        """The ring's generators in their order: coordinates, velocities, then the pairs' sines and cosines."""
        return self.coordinates + self.velocities + tuple(symbol for _, sine, cosine in self.pairs for symbol in (sine, cosine))

    @cached_property
    def divisors(self) -> tuple[sympy.Expr, ...]:
        """The Groebner basis of the positions (or, past its bounds, the positions as given), then the velocity forms.

        Computed on first use, within the simplify budget that encloses the reduction: the other users of the
        manifold (the canonical part, linearize) never need it. A cached value of a pure function of the fields.
        """
        trig = self.generators[len(self.coordinates) + len(self.velocities):]
        occurring = [q for q in self.coordinates if any(p.has(q) for p in self.positions)]
        if len(self.pairs) > MAX_PAIRS or len(occurring) > MAX_COORDINATES:
            return self.positions + self.velocity_forms
        return groebner_within(self.positions, self.coordinates + trig) + self.velocity_forms

    def reduce(self, expr: sympy.Expr) -> sympy.Expr:
        """Numerator and denominator reduced modulo the divisors, kept where shorter (by operation count), tidied."""
        if expanded_size(expr, CANCEL_MAX_TERMS + 1) > CANCEL_MAX_TERMS:
            return expr
        forward = {function(argument): symbol for argument, sine, cosine in self.pairs for function, symbol in ((sympy.sin, sine), (sympy.cos, cosine))}
        if not expr.has(*self.coordinates, *self.velocities, *forward):
            return expr  # nothing the constraints relate
        backward = {symbol: function for function, symbol in forward.items()}
        numerator, denominator = sympy.fraction(expr)
        if has_denominator(numerator) or has_denominator(denominator):
            numerator, denominator = sympy.fraction(sympy.together(expr))
        try:
            parts = []
            for part in (numerator, denominator):
                remainder = _remainder(part.xreplace(forward), self.divisors, self.generators).xreplace(backward)
                parts.append(shortest([part, remainder]) if remainder != part else part)
        except _FAILURES:
            return expr
        if parts[0] is numerator and parts[1] is denominator or parts[1] == 0:
            return expr  # unchanged, or a denominator that vanishes on the manifold (no point of it is regular)
        return shortest([expr, tidy(parts[0] / parts[1])])


def trigonometric_reduction(
    constraints: Sequence[sympy.Expr], kin: Kinematics, velocity_forms: bool,
) -> TrigonometricReduction | None:
    """The constraints that are polynomials in q with coefficients polynomial in sines and cosines of arguments free
    of q (and rational in the parameters and t), as a reduction; None unless one of them depends on time (the
    time-free ones alone are reduced as before). `velocity_forms`: whether their time derivatives take part (not
    where the dependent velocities were eliminated: reducing by them would bring those back)."""
    state = set(kin.q) | set(kin.qd)
    arguments: dict[sympy.Expr, None] = {}
    for f in constraints:
        for function in f.atoms(sympy.sin, sympy.cos):
            if not function.args[0].free_symbols & state:
                arguments.setdefault(function.args[0], None)
    pairs = tuple(
        (argument, sympy.Dummy(f"s{i}", real=True), sympy.Dummy(f"c{i}", real=True)) for i, argument in enumerate(arguments)
    )
    forward = {function(argument): symbol for argument, sine, cosine in pairs for function, symbol in ((sympy.sin, sine), (sympy.cos, cosine))}
    trig = tuple(symbol for _, sine, cosine in pairs for symbol in (sine, cosine))
    chosen = [f for f in constraints if _polynomial_with_exact_coefficients(f.xreplace(forward), tuple(kin.q) + trig)]
    if not any(f.has(kin.time) for f in chosen):
        return None
    used = {argument for f in chosen for argument in arguments if f.has(sympy.sin(argument), sympy.cos(argument))}
    pairs = tuple(pair for pair in pairs if pair[0] in used)
    positions = tuple(sympy.expand(f.xreplace(forward)) for f in chosen) + tuple(sine**2 + cosine**2 - 1 for _, sine, cosine in pairs)
    forms = tuple(sympy.expand(kin.d_dt(f)).xreplace(forward) for f in chosen) if velocity_forms else ()
    if any(not form.is_polynomial(*kin.q, *kin.qd, *trig) for form in forms):
        forms = ()  # a time argument whose derivative is no polynomial in the pairs' generators (sin(t**2) gives 2 t cos(t**2): it is)
    return TrigonometricReduction(tuple(kin.q), tuple(kin.qd) if forms else (), pairs, positions, forms)


def groebner_within(polynomials: Sequence[sympy.Expr], generators: Sequence[sympy.Symbol]) -> tuple[sympy.Expr, ...]:
    """The reduced Groebner basis of the polynomials in lex order of the generators, within GROEBNER_SECONDS of CPU
    time and the size bounds; past them (or where sympy cannot compute it) the polynomials as given."""
    given = tuple(polynomials)
    present = [g for g in generators if any(p.has(g) for p in given)]
    if (
        not present or len(given) > MAX_POSITIONS or any(sympy.Poly(p, *present).total_degree() > MAX_DEGREE for p in given)
    ):
        return given
    with cpu_limit(GROEBNER_SECONDS) as spent:
        try:
            basis = tuple(sympy.groebner(list(given), *present, order="lex").exprs)
        except _FAILURES:
            basis = given
    if not spent.finished:
        return given
    return given if basis == (1,) or sympy.Integer(1) in basis else basis  # inconsistent: nothing sensible to reduce by


def _remainder(part: sympy.Expr, divisors: Sequence[sympy.Expr], generators: Sequence[sympy.Symbol]) -> sympy.Expr:
    """The remainder of part modulo the divisors in lex order of the generators, over the field of the other symbols.

    First as remainder_modulo's ring division (where every divisor's leading coefficient is a number), else in one
    sparse polynomial ring over that field: sympy.reduced builds the same ring through its generic Poly layer (two
    thirds of the hoop bead's reduction). sympy.reduced itself where the coefficients are no exact field.
    """
    converted = in_one_field([part, *divisors])
    if converted is not None:
        remainder = _remainder_in_ring(*converted, tuple(generators))
        if remainder is not None:
            return remainder
    ring, polys = sympy.sring([part, *divisors], *generators, order=lex)
    if not ring.domain.is_Exact or ring.domain.is_EX or ring.domain.is_EXRAW:
        return remainder_modulo(part, divisors, generators)
    over_field = PolyRing(ring.symbols, ring.domain.get_field(), lex)
    dividend, *rest = (poly.set_ring(over_field) for poly in polys)
    return dividend.rem([divisor for divisor in rest if divisor]).as_expr()


def _polynomial_with_exact_coefficients(expr: sympy.Expr, generators: Sequence[sympy.Symbol]) -> bool:
    """Whether expr is a polynomial in the generators with coefficients rational in symbols over the rationals."""
    if not expr.is_polynomial(*generators):
        return False
    try:
        domain = sympy.Poly(expr, *generators).domain
    except _FAILURES:
        return False
    if domain.is_ZZ or domain.is_QQ:
        return True
    if not (domain.is_PolynomialRing or domain.is_FractionField):
        return False
    return (domain.dom.is_ZZ or domain.dom.is_QQ) and all(symbol.is_Symbol for symbol in domain.symbols)
