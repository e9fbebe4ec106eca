"""Expressions as elements of sympy's sparse field of rational functions, converted by one walk of the tree.

`sympy.sfield(expr)` brings the expression over one denominator with `as_numer_denom` and expands numerator
and denominator as expressions before it reads off their polynomials: for the rational functions of the
derivations that was two fifths of every simplification (0.86 s of the double Atwood machine's 2.4 s
canonical part under the profiler). Here each node of the tree becomes a numerator and a denominator in the
polynomial ring directly (sums over a common denominator, products and integer powers by ring arithmetic),
and the quotient is cancelled once at the end. The generators are what sfield would take (the same
decomposition of powers, the same expansion of functions, the same order), so the field and the fraction
are sfield's; where an expression holds anything else (floats, I, radicals, number symbols such as pi,
non-commutative parts) sfield itself runs.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import sympy
from sympy.core.exprtools import decompose_power
from sympy.polys.fields import FracElement, FracField, sfield
from sympy.polys.orderings import lex
from sympy.polys.polyoptions import build_options
from sympy.polys.polyutils import _sort_gens
from sympy.polys.rings import PolyElement, PolyRing

# An atom's expansion is converted in its place (exp(a + b) -> exp(a)*exp(b), as sfield's expand writes it);
# a chain of such rewritings longer than this is not expected and goes to sfield.
MAX_EXPANSION_DEPTH = 8


class _Unsupported(Exception):
    """The expression holds something the walk does not convert: sfield decides."""


def as_fraction(expr: sympy.Expr) -> tuple[FracField, FracElement]:
    """expr in lowest terms in sympy's field of rational functions of its generators: sfield(expr), faster."""
    converted = polynomials([expr])
    if converted is None:
        return sfield(expr)
    field, ((numerator, denominator),) = converted
    used = _used_generators((numerator, denominator))  # sfield's: those of numerator and denominator before cancelling
    if not used:
        return sfield(expr)  # a number: sfield's field of no generators
    if len(used) < field.ngens:
        field, (numerator, denominator) = _restricted(field, used, (numerator, denominator))
    return field, lowest_terms(field, numerator, denominator)


def in_one_field(exprs: Sequence[sympy.Expr]) -> tuple[FracField, list[FracElement]] | None:
    """The expressions as fractions in lowest terms of one field over ZZ (sfield's generators of them all), or None
    where one holds what this conversion does not take (floats, I, radicals, number symbols, non-commutative parts)."""
    converted = polynomials(exprs)
    if converted is None:
        return None
    field, pairs = converted
    return field, [lowest_terms(field, numerator, denominator) for numerator, denominator in pairs]


def polynomials(exprs: Sequence[sympy.Expr]) -> tuple[FracField, list[tuple[PolyElement, PolyElement]]] | None:
    """The field of the expressions' generators and each one's numerator and denominator there (not cancelled)."""
    generators: dict[sympy.Expr, None] = {}
    forms: dict[tuple[sympy.Expr, bool], object] = {}  # (node, inside an atom's expansion) -> its form
    try:
        for expr in exprs:
            _collect(expr, False, generators, forms, 0)
        ordered = _sort_gens(list(generators), opt=build_options((), {}))
        field = FracField(ordered, sympy.ZZ, lex)
        index = {generator: i for i, generator in enumerate(ordered)}
        memo: dict = {}
        pairs = [_value(expr, False, field.ring, index, memo, forms) for expr in exprs]
    except (_Unsupported, RecursionError):
        return None
    if any(not denominator for _, denominator in pairs):
        return None
    return field, pairs


def _used_generators(parts: Sequence[PolyElement]) -> list[int]:
    """The indices of the generators that occur in any of the polynomials."""
    return [i for i in range(parts[0].ring.ngens) if any(part.degree(i) > 0 for part in parts)]


def _restricted(field: FracField, used: Sequence[int], parts: Sequence[PolyElement]) -> tuple[FracField, list[PolyElement]]:
    """The field of the generators `used` (in their order) and the polynomials, free of the others, in its ring."""
    smaller = FracField([field.symbols[i] for i in used], field.domain, field.order)
    return smaller, [
        smaller.ring.from_dict({tuple(monomial[i] for i in used): c for monomial, c in part.terms()}) for part in parts
    ]


def in_own_field(fraction: FracElement) -> FracElement:
    """The fraction in the field of only the generators it holds (sfield's field of its expression)."""
    field = fraction.field
    used = _used_generators((fraction.numer, fraction.denom))
    if len(used) == field.ngens:
        return fraction
    smaller, (numerator, denominator) = _restricted(field, used, (fraction.numer, fraction.denom))
    return smaller.raw_new(numerator, denominator)  # lowest terms and sign as they were: the order of the rest is kept


def own_fraction(expr: sympy.Expr, fraction: FracElement) -> FracElement | None:
    """as_fraction(expr)[1] for an expression that is fraction.as_expr(), from the fraction, or None where not shown.

    A fraction in lowest terms is one pair of polynomials in a given field (the denominator's leading coefficient
    positive), so where the generators the conversion would find in expr (its first pass) are, in its order, those
    the fraction holds, that pair in the field of those generators is what as_fraction computes, without the ring
    arithmetic of its second pass and the cancellation.
    """
    if not fraction.field.domain.is_ZZ:
        return None
    generators: dict[sympy.Expr, None] = {}
    try:
        _collect(expr, False, generators, {}, 0)
    except (_Unsupported, RecursionError):
        return None
    own = in_own_field(fraction)
    if own.field.symbols != _sort_gens(list(generators), opt=build_options((), {})):
        return None
    if own.denom.LC < 0:
        return own.field.raw_new(-own.numer, -own.denom)
    return own


def _collect(expr: sympy.Expr, inside: bool, generators: dict, forms: dict, depth: int) -> None:
    """First pass: the generators, as sfield finds them, and each node's form.

    sfield takes numerator and denominator apart first (exp(-a - b) is 1/exp(a + b)), then expands them
    (exp(a)*exp(b)), then decomposes each factor into a generator and an exponent: a negative exponent left
    after the expansion makes a generator of its own (exp(-x)). `inside`: within an atom's expansion.
    """
    key = (expr, inside)
    if key in forms:
        return
    if expr.is_Rational:
        forms[key] = "number"
    elif expr.is_Number or expr is sympy.I or expr.is_commutative is False:
        raise _Unsupported  # floats, I, nan, oo: sfield's domains, not ZZ
    elif expr.is_Add or expr.is_Mul:
        forms[key] = "node"
        for arg in expr.args:
            _collect(arg, inside, generators, forms, depth)
    elif expr.is_Pow and expr.exp.is_Integer:
        forms[key] = "node"
        _collect(expr.base, inside, generators, forms, depth)
    elif expr.is_Symbol:
        forms[key] = (expr, 1)
        generators[expr] = None
    else:
        if depth >= MAX_EXPANSION_DEPTH or not expr.free_symbols:
            raise _Unsupported  # number symbols (pi, E, exp(1/2)): sympy's own arithmetic of numbers decides
        if any(not power.exp.is_Integer and power.exp.is_Rational for arg in expr.args for power in arg.atoms(sympy.Pow)):
            # a radical in an argument: squared by the expansion (sqrt(u)**2 -> u), it leaves a product that one more
            # expansion would multiply out, and sfield expands once (exp(-x sqrt(u) (x + sqrt(u))))
            raise _Unsupported
        numerator, denominator = (expr, sympy.Integer(1)) if inside else expr.as_numer_denom()
        if denominator != 1:  # exp(-x), x**(-1/2): a denominator, expanded as sfield expands it
            parts = (numerator.expand(), denominator.expand())
            for part in parts:
                _collect(part, True, generators, forms, depth + 1)
            forms[key] = ("quotient", *parts)
            return
        expanded = expr.expand()  # a function, a symbolic or fractional power, a number symbol
        if expanded != expr:
            _collect(expanded, True, generators, forms, depth + 1)
            forms[key] = ("quotient", expanded, sympy.Integer(1))
            return
        base, exponent = decompose_power(expr)
        if exponent < 0 and inside:
            base, exponent = sympy.Pow(base, -1), -exponent
        if base.is_Rational or (base.is_Pow and base.exp.is_Rational):
            # a radical: sfield's as_numer_denom multiplies x**(1/2) and x**(3/2) into x**2 as expressions, where the
            # walk would keep the power of one generator x**(1/2); its field is sfield's only by sfield itself
            raise _Unsupported
        forms[key] = (base, exponent)
        generators[base] = None


def _value(
    expr: sympy.Expr, inside: bool, ring: PolyRing, index: dict, memo: dict, forms: dict,
) -> tuple[PolyElement, PolyElement]:
    """Second pass: numerator and denominator of expr in the ring (not in lowest terms)."""
    key = (expr, inside)
    known = memo.get(key)
    if known is not None:
        return known
    form = forms[key]
    one = ring.one
    if form == "number":
        value = (ring(expr.p), ring(expr.q))
    elif form == "node" and expr.is_Mul:
        value = quotient_product(*(_value(arg, inside, ring, index, memo, forms) for arg in expr.args))
    elif form == "node" and expr.is_Add:
        value = sum_quotients([_value(arg, inside, ring, index, memo, forms) for arg in expr.args], ring)
    elif form == "node":  # an integer power
        n, d = _value(expr.base, inside, ring, index, memo, forms)
        power = int(expr.exp)
        if power < 0:
            if not n:
                raise _Unsupported  # 1/0: sfield's error, not ours
            n, d, power = d, n, -power
        value = (n**power, d**power)
    elif form[0] == "quotient":
        n1, d1 = _value(form[1], True, ring, index, memo, forms)
        n2, d2 = (one, one) if form[2] is sympy.S.One else _value(form[2], True, ring, index, memo, forms)
        if not n2:
            raise _Unsupported
        value = (n1 * d2, d1 * n2)
    else:
        base, exponent = form
        generator = ring.gens[index[base]]
        value = (generator**exponent, one) if exponent >= 0 else (one, generator**-exponent)
    memo[key] = value
    return value


def sum_quotients(parts: Sequence[tuple[PolyElement, PolyElement]], ring: PolyRing) -> tuple[PolyElement, PolyElement]:
    """n_1/d_1 + n_2/d_2 + ... over one denominator (not in lowest terms): equal denominators added first, their
    integer and monomial parts by their lcm, the rest multiplied.

    Without gcds, as as_numer_denom does it; the one cancellation at the end takes out common factors.
    """
    # keyed by their terms, not by the polynomials: a PolyElement keeps the hash it first computed, and sympy's
    # arithmetic builds some of them in place, so equal denominators could hash apart (and be multiplied twice)
    grouped: dict[frozenset, list[PolyElement]] = {}
    for numerator, denominator in parts:
        key = frozenset(denominator.items())
        if key in grouped:
            grouped[key][1] = grouped[key][1] + numerator
        else:
            grouped[key] = [denominator, numerator]
    if len(grouped) == 1:
        ((denominator, numerator),) = grouped.values()
        return numerator, denominator
    # d = (integer content x monomial) x primitive rest: the lcm of the first parts, the product of the distinct rests
    split = {key: term_content(denominator) for key, (denominator, _) in grouped.items()}
    common_monomial = ring.one
    rests: dict[frozenset, PolyElement] = {}
    for content, rest in split.values():
        common_monomial = _lcm_term(common_monomial, content)
        if rest != ring.one:
            rests[frozenset(rest.items())] = rest
    total_rest = ring.one
    for rest in rests.values():
        total_rest = total_rest * rest
    numerator = ring.zero
    for key, (_, part) in grouped.items():
        content, rest = split[key]
        scale = common_monomial.exquo(content)
        own = frozenset(rest.items())
        for other_key, other in rests.items():
            if other_key != own:
                scale = scale * other
        numerator = numerator + part * scale
    return numerator, common_monomial * total_rest


def term_content(poly: PolyElement) -> tuple[PolyElement, PolyElement]:
    """poly = (integer content x monomial gcd) x rest, over ZZ: the term (the whole poly where it is one term) and the
    rest, which keeps poly's signs (the content is positive)."""
    ring = poly.ring
    if len(poly) == 1:
        return poly, ring.one
    content, primitive = poly.primitive()
    monomials = primitive.monoms()
    common = tuple(min(monomial[i] for monomial in monomials) for i in range(ring.ngens))
    if any(common):
        monomial = ring.from_dict({common: ring.domain.one})
        primitive = primitive.exquo(monomial)
    else:
        monomial = ring.one
    return monomial * content, primitive


def _lcm_term(a: PolyElement, b: PolyElement) -> PolyElement:
    """The lcm of two terms (integer coefficient times monomial)."""
    ring = a.ring
    (ma, ca), = a.terms()
    (mb, cb), = b.terms()
    monomial = tuple(max(x, y) for x, y in zip(ma, mb))
    coefficient = abs(ca * cb) // sympy.igcd(int(ca), int(cb))
    return ring.from_dict({monomial: ring.domain(coefficient)})


def quotient_product(*parts: tuple[PolyElement, PolyElement]) -> tuple[PolyElement, PolyElement]:
    """The product of numerator/denominator pairs, not cancelled."""
    numerator, denominator = parts[0]
    for n, d in parts[1:]:
        numerator, denominator = numerator * n, denominator * d
    return numerator, denominator


def lcm_of_denominators(fractions: Sequence[FracElement], ring: PolyRing) -> PolyElement:
    """The lcm of the fractions' denominators: of their integer and monomial parts by exponents, of the rest by gcds."""
    common, rest = ring.one, ring.one
    for fraction in fractions:
        content, primitive = term_content(fraction.denom)
        common = _lcm_term(common, content)
        if primitive != ring.one:
            rest = rest.lcm(primitive)
    return common * rest


def sum_of_products(
    terms: Sequence[Sequence[tuple[PolyElement, PolyElement]]], ring: PolyRing,
) -> tuple[PolyElement, PolyElement]:
    """The sum over terms of the product of each one's numerator/denominator pairs, over one denominator, not
    cancelled; terms with a zero factor are left out."""
    products = [quotient_product(*factors) for factors in terms if all(numerator for numerator, _ in factors)]
    return sum_quotients(products, ring) if products else (ring.zero, ring.one)


def linear_combination(terms: Sequence[Sequence[FracElement]], field: FracField) -> FracElement:
    """The sum over terms of the product of each one's fractions, cancelled once (not after every operation).

    Over ZZ only (sum_quotients takes integer contents apart); in a field over another domain, its own arithmetic.
    """
    if not field.domain.is_ZZ:
        total = field.zero
        for factors in terms:
            product = field.one
            for factor in factors:
                product = product * factor
            total = total + product
        return total
    return lowest_terms(field, *sum_of_products([[(f.numer, f.denom) for f in factors] for factors in terms], field.ring))


def lowest_terms(field: FracField, numerator: PolyElement, denominator: PolyElement) -> FracElement:
    """field.new(numerator, denominator), the gcd skipped where a test proves the parts coprime but for their terms.

    Most of the derivations' quotients are in lowest terms already, or up to an integer and a monomial (the solve's
    common denominator over 2 a**2 b**2 m): the gcd sympy's cancel computes for them was most of its time, and the
    fraction in lowest terms with the denominator's leading coefficient positive is one pair, however it is found.
    """
    split = _coprime_but_terms(numerator, denominator) if field.domain.is_ZZ and denominator else None
    if split is None:
        return field.new(numerator, denominator)
    (numerator_term, numerator_rest), (denominator_term, denominator_rest) = split
    # the rests have no integer or monomial content, so the gcd of the parts is that of their terms
    numerator_term, denominator_term = _cancel_terms(numerator_term, denominator_term)
    numerator, denominator = numerator_term * numerator_rest, denominator_term * denominator_rest
    if denominator.LC < 0:
        numerator, denominator = -numerator, -denominator
    return field.raw_new(numerator, denominator)


def _cancel_terms(a: PolyElement, b: PolyElement) -> tuple[PolyElement, PolyElement]:
    """Two terms (integer x monomial) divided by their gcd."""
    ring = a.ring
    (ma, ca), = a.terms()
    (mb, cb), = b.terms()
    common = math.gcd(int(ca), int(cb))
    low = tuple(min(x, y) for x, y in zip(ma, mb))
    return (
        ring.from_dict({tuple(x - y for x, y in zip(ma, low)): ring.domain(int(ca) // common)}),
        ring.from_dict({tuple(x - y for x, y in zip(mb, low)): ring.domain(int(cb) // common)}),
    )


# Arithmetic modulo a prime at a fixed point of pseudo-random residues, one per generator: see _coprime_but_terms.
_PRIME = 2**31 - 1
_POINT = tuple(random.Random(20261221).sample(range(2, _PRIME - 1), 64))


def _coprime_but_terms(
    numerator: PolyElement, denominator: PolyElement,
) -> tuple[tuple[PolyElement, PolyElement], tuple[PolyElement, PolyElement]] | None:
    """Each part as (integer content x monomial gcd, rest), where the rests are proven coprime; None where not proven.

    A common factor h of the rests with degree d > 0 in a generator x divides both at every point of the other
    generators, modulo a prime too: where the leading coefficient in x of one rest does not vanish there, neither does
    h's, so the images, polynomials in x modulo the prime, share a factor of degree d. Images without a common factor,
    for every generator that both rests hold, leave h free of every generator: a number, which divides both rests'
    integer contents, 1 here. The test only ever skips a gcd that is 1; where it does not prove that, sympy's cancel
    runs (an unlucky point costs time, never a wrong result).
    """
    if not numerator or len(numerator) + len(denominator) < 3:
        return None  # a monomial part: the gcd is read off it by sympy's cancel already
    ring = numerator.ring
    numerator_term, numerator_rest = term_content(numerator)
    denominator_term, denominator_rest = term_content(denominator)
    if numerator_rest.is_ground or denominator_rest.is_ground:
        return (numerator_term, numerator_rest), (denominator_term, denominator_rest)
    numerator_degrees, denominator_degrees = numerator_rest.degrees(), denominator_rest.degrees()
    shared = [i for i in range(ring.ngens) if numerator_degrees[i] > 0 and denominator_degrees[i] > 0]
    if not shared:
        return (numerator_term, numerator_rest), (denominator_term, denominator_rest)
    point = [_POINT[i % len(_POINT)] + i // len(_POINT) for i in range(ring.ngens)]
    images = [_images(part, degrees, point, shared) for part, degrees in ((numerator_rest, numerator_degrees),
                                                                          (denominator_rest, denominator_degrees))]
    for i in shared:
        first, second = images[0][i], images[1][i]
        if (first[-1] == 0 and second[-1] == 0) or not _coprime_modulo(first, second):
            return None
    return (numerator_term, numerator_rest), (denominator_term, denominator_rest)


def _images(poly: PolyElement, degrees: Sequence[int], point: Sequence[int], shared: Sequence[int]) -> dict[int, list[int]]:
    """For each generator in `shared`, poly at the point in all the others, modulo _PRIME: its coefficients, lowest first.

    One pass over the terms: each term's value at the whole point, divided by its own generator's power there.
    """
    p = _PRIME
    powers = [[pow(point[i], e, p) for e in range(degrees[i] + 1)] for i in range(len(point))]
    inverse_powers = {i: [pow(point[i], -e, p) for e in range(degrees[i] + 1)] for i in shared}
    images = {i: [0] * (degrees[i] + 1) for i in shared}
    for monomial, coefficient in poly.items():
        value = int(coefficient) % p
        for i, e in enumerate(monomial):
            if e:
                value = value * powers[i][e] % p
        for i in shared:
            e = monomial[i]
            images[i][e] = (images[i][e] + value * inverse_powers[i][e]) % p
    return images


def _coprime_modulo(a: Sequence[int], b: Sequence[int]) -> bool:
    """Whether two polynomials modulo _PRIME (coefficients, lowest first) have a constant gcd, by Euclid's algorithm."""
    p = _PRIME
    a, b = _trimmed(list(a)), _trimmed(list(b))
    if len(a) < len(b):
        a, b = b, a
    while b:
        inverse = pow(b[-1], -1, p)
        while len(a) >= len(b):
            factor = a[-1] * inverse % p
            shift = len(a) - len(b)
            for k, c in enumerate(b):
                a[shift + k] = (a[shift + k] - factor * c) % p
            a = _trimmed(a)
        a, b = b, a
    return len(a) == 1


def _trimmed(coefficients: list[int]) -> list[int]:
    """The coefficients without zero leading ones."""
    while coefficients and coefficients[-1] == 0:
        coefficients.pop()
    return coefficients
