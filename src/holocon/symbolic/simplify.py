"""Bounded-effort simplification of derived expressions: the shortest of a few cheap rewritings.

No sympy.simplify, trigsimp or multivariate factoring: every step is priced before it starts (operation
counts, the expanded size of a fraction) and skipped above its bound, where the correct unsimplified
expression is kept. Fractions are reduced in sympy's sparse field of rational functions, and factors are
found there as contents (the gcd of the coefficients with respect to one generator), which is what the
factoring of the built-in systems' results finds at a fraction of its cost.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable, Mapping, Sequence

import sympy
from sympy.core.mul import _keep_coeff
from sympy.polys.fields import FracElement, FracField
from sympy.polys.orderings import lex
from sympy.polys.polyerrors import BasePolynomialError
from sympy.polys.rings import PolyElement, PolyRing

from holocon.io.expr import as_expr
from holocon.symbolic import rational
from holocon.symbolic.calculus import _OperationCounter, expanded_size, operation_count
from holocon.symbolic.rational import as_fraction

CANCEL_MAX_OPS = 4000  # above this, results are kept as solved (cancel itself gets slow)
FACTOR_MAX_OPS = 200  # splitting into factors only on small expressions
CANCEL_MAX_TERMS = 3_000  # expanded_size above which quick_cancel keeps the expression as it is
FACTOR_MAX_WORK = 2000  # operations x symbols above which tidy does not look for factors


def tidy(expr: sympy.Expr, fraction: FracElement | None = None) -> sympy.Expr:
    """A bounded-effort simplification: the shortest of a few cheap rewritings (no sympy.simplify).

    `fraction`: expr in lowest terms in a field of rational functions, where the caller already has it (expr is
    then fraction.as_expr()): converting expr into a field again was two fifths of tidy's time.
    """
    expr = as_expr(expr)
    if expr.is_Atom:
        return expr
    # one memo of counted subtrees for the input, its cancelled form and every candidate: they share their parts
    counter = _OperationCounter()
    ops = counter.count(expr)
    if ops > CANCEL_MAX_OPS:
        return expr
    cancelled, fraction = (expr, fraction) if fraction is not None else cancel_fraction(expr)
    candidates = [expr, cancelled, factor_terms(cancelled, fraction)]
    small = ops if cancelled is expr else counter.count(cancelled)
    if small <= FACTOR_MAX_OPS:
        fraction = fraction or _as_fraction(cancelled)
        if fraction is None or len(fraction.denom.terms()) == 1:
            # (a + b)/c as a/c + b/c, as the paper writes the disk's accelerations: over a monomial only; over a
            # sum every term would carry a copy of it (0.5 s of the circling pivot's tidy, no shorter result)
            candidates.append(sympy.expand(cancelled))
        candidates.append(_over_primitive(cancelled))
        if fraction is not None and small * len(cancelled.free_symbols) <= FACTOR_MAX_WORK:
            numerator_factors, denominator_factors = _contents(fraction.numer), _contents(fraction.denom)
            candidates.append(_product(numerator_factors) / _product(denominator_factors))
            moved = _over_content(fraction.numer, denominator_factors)
            if moved is not None:
                candidates.append(sympy.factor_terms(moved))
    if small <= FACTOR_MAX_OPS and cancelled.has(sympy.tan, sympy.cot):
        # tan(u)**2 + 1 = 1/cos(u)**2 (a cone's half-angle): as a sum of its own, and in sines and cosines, where
        # the identities below apply
        candidates.append(sympy.factor_terms(cancelled.replace(_is_secant_square, _secant_square)))
        in_sines = _as_fraction(cancelled.replace(sympy.tan, lambda u: sympy.sin(u) / sympy.cos(u)).replace(
            sympy.cot, lambda u: sympy.cos(u) / sympy.sin(u)))
        if in_sines is not None:
            candidates.append(in_sines.as_expr())
            fraction = in_sines
    if small <= FACTOR_MAX_OPS and fraction is not None:
        # sin**2 + cos**2 = 1 and cosh**2 - sinh**2 = 1, as a remainder in the ring (trigsimp was 70 % of the
        # helix's derive and, over every built-in system, shortened results by 9 operations in all for 5 s)
        for squares in PYTHAGOREAN_SQUARES:
            rewritten = _pythagorean_fraction(fraction, squares)
            if rewritten is not None:
                candidates.append(factor_terms(rewritten.as_expr(), rewritten))
                candidates.append(collected_by_trig(rewritten))
    if fraction is not None and len(fraction.numer) <= COLLECT_MAX_TERMS:
        candidates.append(collected_by_trig(fraction))
    return shortest(candidates, {expr: ops, cancelled: small}, counter)


COLLECT_MAX_TERMS = 2000  # numerator terms above which tidy does not group them by their sines and cosines


def tidy_collects(expr: sympy.Expr, fraction: FracElement) -> bool:
    """Whether tidy(expr, fraction) (expr = fraction.as_expr()) has collected_by_trig(fraction) among its candidates."""
    if expr.is_Atom or len(fraction.numer) > COLLECT_MAX_TERMS:
        return False
    ops = operation_count(expr)
    return ops <= CANCEL_MAX_OPS and not (ops <= FACTOR_MAX_OPS and expr.has(sympy.tan, sympy.cot))


def collected_by_trig(fraction: FracElement) -> sympy.Expr:
    """The numerator as a sum over its monomials in the trigonometric generators, each coefficient in its content form.

    A rotation by an angle w t multiplies every term by one of a few products of cos(w t) and sin(w t): grouped by
    them, each group's coefficient is free of the angle and often has a common factor (in the rotating frame's
    coordinates, u and v, a product such as a**2 v). Linear in the terms; the expression itself where the fraction
    has no trigonometric generator.
    """
    ring = fraction.numer.ring
    trig = [i for i, generator in enumerate(ring.symbols) if isinstance(generator, _TRIGONOMETRIC)]
    if not trig or not fraction.numer:
        return fraction.as_expr()
    groups: dict[tuple[int, ...], dict[tuple[int, ...], object]] = {}
    for monomial, coefficient in fraction.numer.terms():
        key = tuple(monomial[i] for i in trig)
        rest = list(monomial)
        for i in trig:
            rest[i] = 0
        groups.setdefault(key, {})[tuple(rest)] = coefficient
    numerator = sympy.Add(*[
        sympy.Mul(*[ring.symbols[i] ** power for i, power in zip(trig, key)]) * _grouped_form(ring.from_dict(group))
        for key, group in groups.items()
    ])
    return numerator / _grouped_form(fraction.denom)


_TRIGONOMETRIC = (sympy.sin, sympy.cos, sympy.sinh, sympy.cosh)


def _grouped_form(poly: PolyElement) -> sympy.Expr:
    """A polynomial with its integer content and monomial gcd taken out (over ZZ), else as it is."""
    return _content_form(poly) if poly.ring.domain.is_ZZ and poly else poly.as_expr()


def quick_cancel(expr: sympy.Expr) -> sympy.Expr:
    """sympy.cancel, computed more cheaply: p/q in lowest terms, or the expanded polynomial.

    Without a symbolic denominator cancel has nothing to cancel and returns the expanded polynomial;
    expanding is ~6 times cheaper (909 of the 1,124 calls over the shipped systems, identical results,
    0.62 s -> 0.10 s; exponentials of sums are the one difference: expand keeps exp(a + b), cancel
    splits it). With one, the fraction is reduced in sympy's sparse field of rational functions, which
    skips cancel's expression-level passes: 952 of 952 results identical over the shipped systems,
    2.0 s -> 0.6 s. Complex numbers go to cancel itself (the field leaves I*(1 - I)/2 unexpanded).
    """
    return cancel_fraction(expr)[0]


def cancel_fraction(expr: sympy.Expr) -> tuple[sympy.Expr, FracElement | None]:
    """quick_cancel's result and, where it was reduced in the field of rational functions, that fraction."""
    if expanded_size(expr, CANCEL_MAX_TERMS + 1) > CANCEL_MAX_TERMS:
        return expr, None  # expanding it would be the expensive part: the (correct) expression stays as it is
    if not has_denominator(expr):
        return sympy.expand(expr, power_exp=False, power_base=False, log=False), None
    fraction = _as_fraction(expr)
    return (fraction.as_expr(), fraction) if fraction is not None else (sympy.cancel(expr), None)


def known_fraction(expr: sympy.Expr, fraction: FracElement | None) -> FracElement | None:
    """cancel_fraction(expr)'s fraction, from a fraction that expr is the expression of (as_expr), where that is shown;
    None where cancel_fraction would not give one or it is not shown (tidy then converts expr itself)."""
    if fraction is None or expanded_size(expr, CANCEL_MAX_TERMS + 1) > CANCEL_MAX_TERMS or not has_denominator(expr):
        return None
    if expr.has(sympy.I):
        return None
    return rational.own_fraction(expr, fraction)


def _as_fraction(expr: sympy.Expr) -> FracElement | None:
    """expr in sympy's sparse field of rational functions (functions of the state are generators), or None."""
    if expr.has(sympy.I):
        return None
    try:
        return as_fraction(expr)[1]
    except (BasePolynomialError, ValueError, TypeError, NotImplementedError):
        return None


def factor_terms(expr: sympy.Expr, fraction: FracElement | None = None) -> sympy.Expr:
    """sympy.factor_terms(expr); where expr is fraction.as_expr() over the integers, computed in the ring.

    Numerator and denominator of such a fraction are expanded polynomials, whose factor_terms is their
    integer content, the gcd of their monomials and a sign: read off the polynomials that is ~10 times
    cheaper than sympy's walk over the expression (0.5 s against 4.9 s over every built-in system, with
    identical results in all 393 calls; it was a third of the Cartesian double pendulum's derive).
    """
    # over a constant denominator other than 1 the expression is a sum with rational coefficients
    # (-3*x*z/2 - 3*x), which sympy writes -3*x*(z/2 + 1), not as the fraction -3*x*(z + 2)/2: sympy's own
    if fraction is None or not fraction.field.domain.is_ZZ or (fraction.denom.is_ground and fraction.denom not in (1, -1)):
        return sympy.factor_terms(expr)
    if not fraction.numer:
        return sympy.Integer(0)
    return _content_form(fraction.numer) / _content_form(fraction.denom)


def _content_form(poly: PolyElement) -> sympy.Expr:
    """content * monomial gcd * rest, a common sign taken out, as factor_terms writes an expanded polynomial."""
    term, rest = rational.term_content(poly)
    (common, coefficient), = term.terms()
    if all(c < 0 for c in rest.coeffs()):
        coefficient, rest = -coefficient, -rest
    monomial = sympy.Mul(*[generator**power for generator, power in zip(poly.ring.symbols, common)])
    return _keep_coeff(sympy.Integer(int(coefficient)), monomial * rest.as_expr(), sign=True)


def split_factors(fraction: FracElement) -> sympy.Expr:
    """A fraction with numerator and denominator written as products of their contents.

    The content of a polynomial with respect to one generator (the gcd of its coefficients in powers of
    that generator) is a factor free of it; taken with respect to each generator in turn, and again in
    what is left, it finds every factor that lacks at least one generator: a Jacobian entry such as
    y - a*sin(omega*t), or a combination of parameters such as IA + 2*m1*rA**2. Over the built-in systems
    it found every factor that shortened a result which sympy.factor found, in less than half its time;
    a factor in every generator, such as (x + y)**2, stays expanded.
    """
    numerator, denominator = (_product(_contents(part)) for part in (fraction.numer, fraction.denom))
    return numerator / denominator


def _over_content(numerator: PolyElement, factors: Sequence[PolyElement]) -> sympy.Expr | None:
    """n/d with the monomial content of d moved into n, (a + b)/(l*(c + 1)) -> (a/l + b/l)/(c + 1), or None.

    `factors` are d's (_contents). None where d has no such content or is a monomial itself (then it is
    expand's candidate).
    """
    moved = [factor for factor in factors[1:] if len(factor.terms()) == 1]
    kept = [factor for factor in factors[1:] if len(factor.terms()) > 1]
    if not moved or not kept:
        return None
    return sympy.expand(numerator.as_expr() / (factors[0].as_expr() * _product(moved))) / _product(kept)


def _contents(poly: PolyElement) -> list[PolyElement]:
    """poly as a list of factors: its numeric content, then each content, positive leading coefficients."""
    coefficient, primitive = poly.primitive()
    factors = [poly.ring.ground_new(coefficient)]
    pending = [primitive]
    while pending:
        current = pending.pop()
        for generator in range(poly.ring.ngens):
            content = _content_in(current, generator)
            if content is not None:
                pending += [content, current.exquo(content)]
                break
        else:
            if current.LC < 0:
                factors[0], current = -factors[0], -current
            factors.append(current)
    return factors


def _content_in(poly: PolyElement, generator: int) -> PolyElement | None:
    """The gcd of poly's coefficients in the powers of one generator, where it is not a constant, else None."""
    groups = _by_power(poly, generator, 1)
    if len(groups) < 2 or (poly.ring.domain.is_ZZ and _values_coprime(groups.values(), poly.ring.ngens)):
        return None
    parts = iter(poly.ring.from_dict(group) for group in groups.values())
    common = next(parts)
    for part in parts:
        common = common.gcd(part)
        if common.is_ground:
            return None
    return common


def _by_power(poly: PolyElement, index: int, step: int) -> dict[int, dict[tuple[int, ...], object]]:
    """poly's terms grouped by power // step of one generator, each keeping the power % step (step 1: the coefficients
    of the powers; step 2: of the powers of its square)."""
    groups: dict[int, dict[tuple[int, ...], object]] = {}
    for monomial, coefficient in poly.terms():
        power = monomial[index]
        groups.setdefault(power // step, {})[monomial[:index] + (power % step,) + monomial[index + 1:]] = coefficient
    return groups


# A fixed point of large primes, one per generator: a common factor c of polynomials divides the gcd of their
# values there, so where those values are coprime there is none (unless c happens to be +-1 at that point, when
# a factor goes unwritten, never a wrong one). It spared 1,876 of 1,924 multivariate gcds (1.0 s of 1.1 s) over
# four of the built-in systems.
_PROBE = (1000003, 1000033, 1000037, 1000039, 1000081, 1000099, 1000117, 1000121, 1000133, 1000151, 1000159, 1000171)
# At that point every monomial is odd, so polynomials whose coefficient sums are even share the factor 2 there
# whatever they are (and two random integers share a factor 39 % of the time): of the flywheel pendulum's 94 gcds
# that got past it, 86 found no factor. The second point takes pseudo-random values of both parities, and only a
# common part with a prime factor above 3 counts there (a factor of the polynomials is a large number at it).
_SECOND_PROBE = tuple(random.Random(20261219).sample(range(10**6, 10**7), 64))


def _values_coprime(groups: Iterable[Mapping[tuple[int, ...], object]], generators: int) -> bool:
    """Whether the polynomials (monomial -> integer coefficient) have values at the first probe point that are
    coprime, or at the second one values whose gcd has no prime factor above 3."""
    groups = list(groups)
    first = [_PROBE[i % len(_PROBE)] + 2 * (i // len(_PROBE)) for i in range(generators)]
    if _values_gcd(groups, first, stop=lambda common: common == 1) == 1:
        return True
    second = [_SECOND_PROBE[i % len(_SECOND_PROBE)] + i // len(_SECOND_PROBE) for i in range(generators)]
    return _without_small_primes(_values_gcd(groups, second, stop=lambda common: _without_small_primes(common) == 1)) == 1


def _values_gcd(groups: Sequence[Mapping[tuple[int, ...], object]], point: Sequence[int], stop: Callable[[int], bool]) -> int:
    """The gcd of the polynomials' values at a point (early, as soon as `stop` holds for the gcd so far)."""
    common = 0
    for group in groups:
        value = 0
        for monomial, coefficient in group.items():
            term = int(coefficient)
            for base, power in zip(point, monomial):
                if power:
                    term *= base**power
            value += term
        common = math.gcd(common, value)
        if stop(common):
            break
    return common


def _without_small_primes(value: int) -> int:
    """value without its factors 2 and 3."""
    for prime in (2, 3):
        while value and value % prime == 0:
            value //= prime
    return value


def _product(factors: Sequence[PolyElement]) -> sympy.Expr:
    return sympy.Mul(*[factor.as_expr() for factor in factors])


def _over_primitive(expr: sympy.Expr) -> sympy.Expr:
    """n/d with the numeric content and sign of d moved into n: (3a + 2b)/(-3c) -> (-a - 2b/3)/c."""
    numerator, denominator = sympy.fraction(expr)
    content, primitive = denominator.as_content_primitive()
    if primitive.could_extract_minus_sign():
        content, primitive = -content, -primitive
    return sympy.expand(numerator / content) / primitive


# Which squares are rewritten: sin**2 -> 1 - cos**2 with cosh**2 -> 1 + sinh**2, or the other way round.
PYTHAGOREAN_SQUARES = ((sympy.sin, sympy.cosh), (sympy.cos, sympy.sinh))
_IDENTITIES = {  # f(u)**2 = constant + sign * partner(u)**2
    sympy.sin: (sympy.cos, 1, -1), sympy.cos: (sympy.sin, 1, -1), sympy.cosh: (sympy.sinh, 1, 1), sympy.sinh: (sympy.cosh, -1, 1),
}


def _pythagorean_fraction(fraction: FracElement, squares: Sequence[type]) -> FracElement | None:
    """The fraction with every f(u)**2 of the given functions rewritten through its partner (sin**2 = 1 - cos**2),
    where both are generators, in lowest terms; None where nothing is rewritten."""
    ring = fraction.numer.ring
    rules = []
    for index, generator in enumerate(ring.symbols):
        if isinstance(generator, tuple(squares)):
            partner, constant, sign = _IDENTITIES[type(generator)]
            other = partner(*generator.args)
            if other in ring.symbols:
                rules.append((index, constant + sign * ring.gens[ring.symbols.index(other)] ** 2))
    if not rules:
        return None
    parts = [fraction.numer, fraction.denom]
    for index, identity in rules:
        parts = [_rewrite_squares(part, index, identity) for part in parts]
    if parts[0] == fraction.numer and parts[1] == fraction.denom:
        return None
    return rational.lowest_terms(fraction.field, parts[0], parts[1])


def _rewrite_squares(poly: PolyElement, index: int, identity: PolyElement) -> PolyElement:
    """poly with generator**(2j + r) -> identity**j * generator**r."""
    groups = _by_power(poly, index, 2)
    if set(groups) == {0}:
        return poly
    return sum((poly.ring.from_dict(group) * identity**half for half, group in groups.items()), poly.ring.zero)


def _is_secant_square(expr: sympy.Expr) -> bool:
    """Whether expr is tan(u)**2 + 1 or cot(u)**2 + 1."""
    if not (expr.is_Add and len(expr.args) == 2 and sympy.S.One in expr.args):
        return False
    square = expr.args[1] if expr.args[0] is sympy.S.One else expr.args[0]
    return square.is_Pow and square.exp == 2 and isinstance(square.base, (sympy.tan, sympy.cot))


def _secant_square(expr: sympy.Expr) -> sympy.Expr:
    """tan(u)**2 + 1 -> cos(u)**-2, cot(u)**2 + 1 -> sin(u)**-2."""
    square = expr.args[1] if expr.args[0] is sympy.S.One else expr.args[0]
    u = square.base.args[0]
    return (sympy.cos(u) if isinstance(square.base, sympy.tan) else sympy.sin(u)) ** -2


def shortest(
    candidates: Sequence[sympy.Expr], known: Mapping[sympy.Expr, int] | None = None, counter: _OperationCounter | None = None,
) -> sympy.Expr:
    """The candidate with the fewest operations, ties going to the shortest text, then to the first.

    `known` holds operation counts already computed, `counter` the memo they were counted with (where the caller
    has one). The text is printed only for ties between different expressions: printing every candidate was a
    fifth of tidy's time on the disk.
    """
    known = known or {}
    distinct = list(dict.fromkeys(candidates))
    # one memo of counted subtrees for all candidates: they are rewritings of one expression and share most of
    # their parts (a fraction's denominator in its content form, the groups of a collected numerator)
    counter = counter or _OperationCounter()
    ops = [known[candidate] if candidate in known else counter.count(as_expr(candidate)) for candidate in distinct]
    fewest = min(ops)
    tied = [candidate for candidate, count in zip(distinct, ops) if count == fewest]
    return tied[0] if len(tied) == 1 else min(tied, key=lambda candidate: len(str(candidate)))


def reduce_modulo(expr: sympy.Expr, constraints: Sequence[sympy.Expr], coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
    """Rewrite numerator and denominator modulo polynomial constraints, keeping what is shorter (bounded like cancel)."""
    if expanded_size(expr, CANCEL_MAX_TERMS + 1) > CANCEL_MAX_TERMS:
        return expr
    numerator, denominator = sympy.fraction(expr)
    if has_denominator(numerator) or has_denominator(denominator):  # not yet one fraction (tidy's result usually is)
        numerator, denominator = sympy.fraction(sympy.together(expr))
    try:
        parts = []
        for part in (numerator, denominator):
            reduced = remainder_modulo(part, constraints, coordinates)
            parts.append(shortest([part, reduced]) if reduced != part else part)
    except (sympy.PolynomialError, sympy.polys.polyerrors.PolificationFailed, ValueError, TypeError):
        return expr
    if parts[0] is numerator and parts[1] is denominator:
        return expr
    return shortest([expr, tidy(parts[0] / parts[1])])


def remainder_modulo(part: sympy.Expr, constraints: Sequence[sympy.Expr], state: Sequence[sympy.Symbol]) -> sympy.Expr:
    """sympy.reduced(expand(part), constraints, *state)[1], the same expression, computed in one polynomial ring.

    sympy.reduced divides over the field of the other symbols' rational functions; where every constraint's
    leading coefficient in the state is a number (x**2 + y**2 - l**2, a rod, their velocity forms 2 x dot(x) + ...),
    division in the ring of all symbols over QQ, the state first in lex order, takes the same steps without a field
    of fractions (a third of the Cartesian pendulums' reduction), and where its remainder has integer coefficients
    it is written as sympy.reduced writes it. Elsewhere sympy.reduced itself (and its errors: a function of the
    state is no polynomial in it).
    """
    converted = rational.in_one_field([part, *constraints])
    if converted is not None:
        field, fractions = converted
        remainder = _remainder_in_ring(field, fractions, tuple(state))
        if remainder is not None:
            return remainder
    return sympy.reduced(sympy.expand(part), list(constraints), *state)[1]


def _remainder_in_ring(field: FracField, fractions: Sequence[FracElement], state: tuple[sympy.Symbol, ...]) -> sympy.Expr | None:
    """The remainder of fractions[0] modulo the rest as sympy.reduced writes it, or None where its steps would differ."""
    if any(fraction.denom != 1 for fraction in fractions):
        return None
    symbols = field.symbols
    present = [q for q in state if q in symbols]
    others = [i for i, symbol in enumerate(symbols) if symbol not in set(state)]
    if any(symbols[i].free_symbols & set(state) for i in others):
        return None  # a function of the state: sympy.reduced's PolynomialError decides
    order = [symbols.index(q) for q in present] + others
    ring = PolyRing([symbols[i] for i in order], sympy.QQ, lex)
    k = len(present)
    polys = [
        ring.from_dict({tuple(monomial[i] for i in order): sympy.QQ(int(c)) for monomial, c in fraction.numer.terms()})
        for fraction in fractions
    ]
    for divisor in polys[1:]:
        if not divisor:
            return None
        top = max(monomial[:k] for monomial in divisor.monoms())
        leading = [monomial for monomial in divisor.monoms() if monomial[:k] == top]
        if len(leading) != 1 or any(leading[0][k:]):
            return None  # a leading coefficient in the other symbols, which sympy.reduced divides by
    remainder = polys[0].rem(polys[1:])
    if any(c.denominator != 1 for c in remainder.coeffs()):
        return None  # sympy.reduced then keeps its coefficients as fractions
    coefficients: dict[tuple[int, ...], dict[tuple[int, ...], int]] = {}
    for monomial, c in remainder.terms():
        coefficients.setdefault(monomial[:k], {})[monomial[k:]] = int(c.numerator)
    rest = PolyRing([symbols[i] for i in others], sympy.ZZ, lex) if others else None
    terms = []
    for monomial, group in coefficients.items():
        coefficient = rest.from_dict(group).as_expr() if rest is not None else sympy.Integer(group[()])
        terms.append(sympy.Mul(coefficient, *[q**e for q, e in zip(present, monomial) if e]))
    return sympy.Add(*terms)


def tidy_fraction(fraction: FracElement) -> sympy.Expr:
    """tidy of a fraction of a field of rational functions (already in lowest terms: no conversion, no cancel)."""
    return tidy(fraction.as_expr(), fraction)


def reduce_polynomial(poly: PolyElement, divisors: Sequence[PolyElement]) -> PolyElement:
    """The remainder of poly modulo the divisors, each alone and all together, with the fewest terms (poly on a tie).

    The divisors are the constraints, which vanish on the manifold: every remainder equals poly there. Divided by
    all of them at once, (x2 - x1)**2 + (y2 - y1)**2 would lose x1**2 + y1**2 to the first rod and keep the rest;
    by its own rod alone it is l2**2. Bounded like cancel: above CANCEL_MAX_TERMS terms poly is kept.
    """
    if len(poly) > CANCEL_MAX_TERMS or not divisors:
        return poly
    best = poly
    for group in [[divisor] for divisor in divisors] + ([list(divisors)] if len(divisors) > 1 else []):
        remainder = poly.rem(group)
        if len(remainder) < len(best):
            best = remainder
    return best


def reduce_fraction(fraction: FracElement, divisors: Sequence[PolyElement]) -> FracElement:
    """Numerator and denominator reduced modulo the divisors (reduce_polynomial), in lowest terms again."""
    numerator, denominator = (reduce_polynomial(part, divisors) for part in (fraction.numer, fraction.denom))
    if not denominator:  # not on a manifold where the fraction is defined: nothing to rewrite
        return fraction
    if numerator == fraction.numer and denominator == fraction.denom:
        return fraction
    return rational.lowest_terms(fraction.field, numerator, denominator)


def has_denominator(expr: sympy.Expr) -> bool:
    """Whether a symbolic base occurs with a negative exponent."""
    return any(power.exp.is_negative for power in expr.atoms(sympy.Pow) if not power.base.is_number)


def reduced_lagrangian(lagrangian: sympy.Expr, velocities: Sequence[sympy.Symbol]) -> sympy.Expr:
    """L0 with each velocity monomial's coefficient tidied and its products of sines and cosines joined
    (sin a sin b + cos a cos b = cos(a - b): the kinetic energy of linked rods), where that is shorter.

    Every derivative, mass matrix and solve after it starts from fewer terms; a Lagrangian without sines
    and cosines, or one too long for the rewrite, is returned as given.
    """
    if not lagrangian.has(sympy.sin, sympy.cos) or len(sympy.Add.make_args(lagrangian)) > REWRITE_MAX_TERMS:
        return lagrangian
    from sympy.simplify.fu import TR10i

    expanded = sympy.expand(lagrangian)
    if len(sympy.Add.make_args(expanded)) > REWRITE_MAX_TERMS:
        return lagrangian
    groups: dict[sympy.Expr, list[sympy.Expr]] = {}
    for term in sympy.Add.make_args(expanded):
        monomial, coefficient = sympy.Integer(1), []
        for factor in sympy.Mul.make_args(term):
            (monomial := monomial * factor) if factor.free_symbols & set(velocities) else coefficient.append(factor)
        groups.setdefault(monomial, []).append(sympy.Mul(*coefficient))
    rewritten = sympy.Integer(0)
    for monomial, coefficients in groups.items():
        coefficient = sympy.Add(*coefficients)
        tidied = tidy(coefficient)
        rewritten += monomial * shortest([tidied, TR10i(tidied), coefficient])
    return shortest([rewritten, lagrangian])


REWRITE_MAX_TERMS = 2_000  # terms of an expanded Lagrangian above which reduced_lagrangian leaves it as given
