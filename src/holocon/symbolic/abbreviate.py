"""Results rewritten through the system file's definitions, where that is shorter.

A rotating frame's coordinates (u = x cos(w t) + y sin(w t), v = -x sin(w t) + y cos(w t)) are definitions linear
in the coordinates: such a group is inverted once, q = A^-1 (d - b), and with the velocities
dot(q) = A^-1 (dot(d) - dA/dt q - db/dt) every result is written in the definitions and their rates instead of the
coordinates, reduced with sin**2 + cos**2 = 1 and tidied. Definitions that are no such group are put in where
their expression occurs whole. A rewritten form is kept only where its operation count is lower; the derivation
keeps its expanded results (numeric code is generated from those), and the rewritten forms are equal to them by
construction (exact substitutions and identities; tests check it at random states).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy
from sympy.polys.fields import FracElement
from sympy.polys.rings import PolyElement

from holocon.model import Derivation, System, frozen_mapping
from holocon.symbolic.calculus import expanded_size, operation_count, within
from holocon.symbolic.rational import in_one_field, in_own_field, lowest_terms, polynomials
from holocon.symbolic.simplify import (
    CANCEL_MAX_TERMS,
    PYTHAGOREAN_SQUARES,
    _as_fraction,
    _pythagorean_fraction,
    collected_by_trig,
    shortest,
    tidy,
    tidy_collects,
)

MAX_GROUP = 3  # definitions inverted together (a rotation of 2 or 3 coordinates)
MAX_GROUPS_TRIED = 64  # combinations of linear definitions looked at
MAX_OPS = 20_000  # results above this many operations are not rewritten
SECONDS_PER_RESULT = 10.0  # wall-time bound of one result's rewriting (a last resort: the size guards decide first); past it the expanded form is printed


@dataclass(frozen=True)
class Rewriting:
    """How results are written through definitions: substitutions of the coordinates (and velocities) to try."""

    symbols: tuple[sympy.Symbol, ...]  # the definitions used, as symbols (u, v, dot(u), dot(v))
    substitutions: tuple[Mapping[sympy.Symbol, sympy.Expr], ...]  # coordinate (and velocity) -> expression in them
    whole: Mapping[sympy.Expr, sympy.Symbol]  # a definition's expression -> its symbol, where it occurs whole


def rewriting(system: System) -> Rewriting | None:
    """The rewritings a system's definitions allow, or None where it has none."""
    if not system.definitions:
        return None
    symbols = {name: sympy.Symbol(name, real=True) for name, _ in system.definitions}
    whole = {expression: symbols[name] for name, expression in system.definitions if not expression.is_Atom}
    group = _linear_group(system)
    substitutions: list[Mapping[sympy.Symbol, sympy.Expr]] = []
    used = set()
    if group is not None:
        names, positions = group
        substitutions.append(frozen_mapping(positions))
        velocities = _velocities(system, names, positions)
        if velocities is not None:
            substitutions.append(frozen_mapping({**positions, **velocities}))
        used.update(names)
    if not substitutions and not whole:
        return None
    return Rewriting(tuple(symbols.values()), tuple(substitutions), frozen_mapping(whole))


def _linear_group(system: System) -> tuple[tuple[str, ...], dict[sympy.Symbol, sympy.Expr]] | None:
    """The largest group of definitions linear in as many coordinates with an invertible matrix, and q = A^-1 (d - b)."""
    coordinates = set(system.coordinates)
    linear = []
    for name, expression in system.definitions:
        present = expression.free_symbols & coordinates
        if present and not expression.free_symbols & set(system.velocities) and _is_linear(expression, present):
            linear.append((name, expression, present))
    tried = 0
    for size in range(min(MAX_GROUP, len(linear)), 0, -1):
        for combination in itertools.combinations(linear, size):
            tried += 1
            if tried > MAX_GROUPS_TRIED:
                return None
            present = set().union(*(item[2] for item in combination))
            if len(present) != size:
                continue
            q = [symbol for symbol in system.coordinates if symbol in present]
            matrix = sympy.Matrix([[sympy.diff(expression, symbol) for symbol in q] for _, expression, _ in combination])
            determinant = tidy(matrix.det())
            if determinant == 0 or determinant.free_symbols & coordinates:
                continue
            offsets = sympy.Matrix([expression.xreplace({symbol: 0 for symbol in q}) for _, expression, _ in combination])
            defined = sympy.Matrix([sympy.Symbol(name, real=True) for name, _, _ in combination])
            inverse = matrix.adjugate() / determinant
            solved = inverse * (defined - offsets)
            return tuple(name for name, _, _ in combination), {symbol: tidy(value) for symbol, value in zip(q, solved)}
    return None


def _is_linear(expression: sympy.Expr, present: set[sympy.Symbol]) -> bool:
    """Whether an expression is a polynomial of degree 1 in the coordinates it holds (coefficients free of them)."""
    try:
        poly = sympy.Poly(expression, *sorted(present, key=str))
    except sympy.PolynomialError:
        return False
    return poly.total_degree() == 1 and not any(c.free_symbols & present for c in poly.coeffs())


def _velocities(system: System, names: Sequence[str], positions: Mapping[sympy.Symbol, sympy.Expr]) -> dict[sympy.Symbol, sympy.Expr] | None:
    """The coordinates' velocities in the definitions' rates: dot(q) = dq/dt with dot(d) for dd/dt, q(d, t) as given."""
    time = system.time
    velocity = dict(zip(system.coordinates, system.velocities))
    result = {}
    for q, value in positions.items():
        rate = sympy.diff(value, time) + sum(
            (sympy.diff(value, sympy.Symbol(name, real=True)) * sympy.Symbol(f"dot({name})", real=True) for name in names),
            sympy.Integer(0),
        )
        result[velocity[q]] = tidy(rate)
    return result


def abbreviate(expr: sympy.Expr, rules: Rewriting, substituted: Sequence[FracElement | None] | None = None) -> sympy.Expr | None:
    """expr written through the definitions where that has fewer operations, else None (bounded in time and size).

    substituted: expr under each of rules.substitutions as a fraction in lowest terms (None where it is too large),
    where the caller converted them already (shared_fractions); converted here otherwise.
    """
    ops = operation_count(expr)
    if expr.is_Atom or ops > MAX_OPS:
        return None
    candidates = [expr]
    with within(SECONDS_PER_RESULT) as effort:
        if rules.whole:
            candidates.append(expr.xreplace(dict(rules.whole)))
        if substituted is None:
            substituted = [_fraction(expr.xreplace(dict(substitution))) for substitution in rules.substitutions]
        fractions = [variant for fraction in substituted if fraction is not None for variant in _variants(fraction)]
        if fractions:
            # the form with the fewest terms is the one written out: tidying every substitution and every
            # identity's variant was four times the time, for results at most a few operations shorter
            fewest = min(fractions, key=lambda fraction: len(fraction.numer) + len(fraction.denom))
            written = fewest.as_expr()
            candidates.append(tidy(written, fewest))
            if not tidy_collects(written, fewest):  # else tidy's result is already at most as long as this one
                candidates.append(collected_by_trig(fewest))
    if not effort.finished:
        return None
    best = shortest(candidates, {expr: ops})
    return None if best is expr or operation_count(best) >= ops else best


def _fraction(expr: sympy.Expr) -> FracElement | None:
    """An expression in the definitions as a fraction in lowest terms; None above the size bound of a cancel."""
    if not _convertible(expr):
        return None
    return _as_fraction(expr)


def _convertible(expr: sympy.Expr) -> bool:
    """Whether an expression is small enough to be brought into lowest terms (CANCEL_MAX_TERMS).

    I is not looked for here: in_one_field refuses it and _as_fraction looks for it, so a walk of has(I) over each
    substituted result would be a second one.
    """
    return expanded_size(expr, CANCEL_MAX_TERMS + 1) <= CANCEL_MAX_TERMS


def shared_fractions(values: Sequence[sympy.Expr], rules: Rewriting) -> dict[sympy.Expr, list[FracElement | None]] | None:
    """Each value under each substitution as a fraction in lowest terms, converted in one walk (None: convert each).

    A derivation's results share their large parts (the solve's common denominator, the substituted coordinates):
    one field and one memo of converted nodes for all of them is cheaper than a conversion per result; each fraction
    is then taken into the field of its own generators, which makes it the one as_fraction gives. The images are
    composed into each result's polynomials where they can be (_composed_fractions), else substituted and converted.
    """
    kept = [value for value in dict.fromkeys(values) if not value.is_Atom and operation_count(value) <= MAX_OPS]
    composed = _composed_fractions(kept, rules)
    if composed is not None:
        return composed
    items = [(value, index, value.xreplace(dict(substitution))) for value in kept for index, substitution in enumerate(rules.substitutions)]
    items = [item for item in items if _convertible(item[2])]
    if not items:
        return None
    converted = in_one_field([expr for _, _, expr in items])
    if converted is None:  # something the one-walk conversion does not take: each result is converted alone
        return None
    shared: dict[sympy.Expr, list[FracElement | None]] = {value: [None] * len(rules.substitutions) for value, _, _ in items}
    for (value, index, _), fraction in zip(items, converted[1]):
        shared[value][index] = in_own_field(fraction)
    return shared


def _composed_fractions(values: Sequence[sympy.Expr], rules: Rewriting) -> dict[sympy.Expr, list[FracElement | None]] | None:
    """shared_fractions by composing polynomials: each value converted once, the coordinates' images put in there.

    Building each substituted result as a sympy expression and converting that was most of shared_fractions; the
    fractions are the same (lowest terms over ZZ in the same ordered generators is one pair up to the sign, which
    the field's cancel fixes). None where a replaced coordinate sits inside another generator (sin(x)), an image
    is no polynomial, or the conversion does not take the values: shared_fractions then substitutes.
    """
    values = [value for value in values if _convertible(value)]  # the others abbreviate converts (or not) itself
    if not values:
        return None
    images = [image for substitution in rules.substitutions for image in substitution.values()]
    converted = polynomials([*values, *images])  # not cancelled: the composed fractions are, once
    if converted is None:
        return None
    field, pairs = converted
    ring = field.ring
    index = {symbol: i for i, symbol in enumerate(ring.symbols)}
    replaced = {symbol for substitution in rules.substitutions for symbol in substitution}
    if any(not generator.is_Symbol and generator.free_symbols & replaced for generator in ring.symbols):
        return None
    images_cancelled = [lowest_terms(field, numerator, denominator) for numerator, denominator in pairs[len(values):]]
    if any(image.denom != ring.one for image in images_cancelled):
        return None
    image_polynomials = iter(image.numer for image in images_cancelled)
    replacements = [
        {index[symbol]: polynomial for symbol, polynomial in zip(substitution, image_polynomials) if symbol in index}
        for substitution in rules.substitutions
    ]
    shared: dict[sympy.Expr, list[FracElement | None]] = {}
    for value, (value_numerator, value_denominator) in zip(values, pairs):
        shared[value] = []
        for replacement in replacements:
            numerator = _composed(value_numerator, replacement, CANCEL_MAX_TERMS)
            denominator = None if numerator is None else _composed(value_denominator, replacement, CANCEL_MAX_TERMS - len(numerator))
            # past the bound the substituted result is left unconverted, as _convertible leaves it
            shared[value].append(None if denominator is None else in_own_field(lowest_terms(field, numerator, denominator)))
    return shared


def _composed(poly: PolyElement, replacements: Mapping[int, PolyElement], bound: int) -> PolyElement | None:
    """poly with generator i replaced by replacements[i] at once; None past `bound` terms before collecting."""
    if not replacements:
        return poly
    ring = poly.ring
    groups: dict[tuple[int, ...], dict[tuple[int, ...], object]] = {}
    for monomial, coefficient in poly.terms():
        key = tuple(monomial[i] for i in replacements)
        rest = list(monomial)
        for i in replacements:
            rest[i] = 0
        groups.setdefault(key, {})[tuple(rest)] = coefficient
    powers: dict[tuple[int, int], PolyElement] = {}
    products: list[tuple[PolyElement, PolyElement]] = []
    size = 0
    for key, group in groups.items():
        product = ring.one
        for i, exponent in zip(replacements, key):
            if exponent:
                if (i, exponent) not in powers:
                    powers[i, exponent] = replacements[i] ** exponent
                product = product * powers[i, exponent]
        size += len(product) * len(group)
        if size > bound:
            return None
        products.append((product, ring.from_dict(group)))
    return sum((product * rest for product, rest in products), ring.zero)


def _variants(fraction: FracElement) -> list[FracElement]:
    """A fraction and its variants with sin**2 + cos**2 = 1 (and cosh**2 - sinh**2 = 1)."""
    variants = [fraction]
    for squares in PYTHAGOREAN_SQUARES:
        rewritten = _pythagorean_fraction(fraction, squares)
        if rewritten is not None:
            variants.append(rewritten)
    return variants


def abbreviations(
    system: System,
    named: Mapping[str, sympy.Expr],
    limits: Mapping[str, str] | None = None,
    sums: Mapping[str, Sequence[tuple[str, sympy.Expr]]] | None = None,
) -> Mapping[str, sympy.Expr]:
    """The named results that are shorter written through the definitions, in those forms (key -> rewritten form).

    Results formed from others are rewritten from those others' rewritten forms, where they all have one, instead
    of on their own (which converted, cancelled and tidied the same fractions again); kept where shorter than as
    given. limits: key -> the key of the result it is the mu = 0 value of (the definitions do not hold mu); sums:
    key -> (key, factor) pairs, the result being the sum of those results times their factors (the constraint
    forces, sum_k lambda_k df_k/dq_i).
    """
    rules = rewriting(system)
    if rules is None:
        return frozen_mapping()
    limits = {key: source for key, source in (limits or {}).items() if key in named and source in named}
    sums = {key: terms for key, terms in (sums or {}).items() if key in named and key not in limits}
    formed = set(limits) | set(sums)
    limits = {key: source for key, source in limits.items() if source not in formed}
    sums = {key: terms for key, terms in sums.items() if all(source in named and source not in formed for source, _ in terms)}
    shorter: dict[str, sympy.Expr] = {}
    if not _rewrite_all(rules, {key: value for key, value in named.items() if key not in limits and key not in sums}, shorter):
        return frozen_mapping()
    left = {}
    for key in named:
        if key in limits and named[key] == named[limits[key]]:  # free of mu: its own limit
            if limits[key] in shorter:
                shorter[key] = shorter[limits[key]]
        elif key in limits and limits[key] in shorter:
            _keep_shorter(shorter, key, tidy(shorter[limits[key]].xreplace({system.mu: 0})), named[key])
        elif key in sums and all(source in shorter for source, _ in sums[key]):
            terms = [shorter[source] * (abbreviate(factor, rules) or factor) for source, factor in sums[key]]
            _keep_shorter(shorter, key, tidy(sympy.Add(*terms)), named[key])
        elif key in formed:
            left[key] = named[key]
    if not _rewrite_all(rules, left, shorter):
        return frozen_mapping()
    return frozen_mapping({key: shorter[key] for key in named if key in shorter})


def _keep_shorter(shorter: dict[str, sympy.Expr], key: str, rewritten: sympy.Expr, value: sympy.Expr) -> None:
    """shorter[key] = rewritten where it has fewer operations than the value as given."""
    if operation_count(rewritten) < operation_count(value):
        shorter[key] = rewritten


def _rewrite_all(rules: Rewriting, named: Mapping[str, sympy.Expr], shorter: dict[str, sympy.Expr]) -> bool:
    """Put into `shorter` the named results that are shorter through the definitions; False past the effort bound."""
    if not named:
        return True
    with within(SECONDS_PER_RESULT) as effort:
        shared = shared_fractions(list(named.values()), rules)
    if not effort.finished:  # as one result past its bound: the expanded forms are printed
        return False
    shared = shared or {}
    for key, value in named.items():
        rewritten = abbreviate(value, rules, shared.get(value))
        if rewritten is not None:
            shorter[key] = rewritten
    return True


def derivation_results(accelerations: Sequence[sympy.Expr], multipliers: Sequence[sympy.Expr], constraint_forces: Sequence[sympy.Expr],
                       limit_accelerations: Sequence[sympy.Expr], limit_multipliers: Sequence[sympy.Expr],
                       system: System) -> dict[str, sympy.Expr]:
    """A derivation's printed results by key: accelerations.q, multipliers.lambda_k, constraint_forces.q, mu_zero.* ."""
    names = system.coordinate_names
    return {
        **{f"accelerations.{q}": value for q, value in zip(names, accelerations)},
        **{f"multipliers.{k}": value for k, value in zip(system.multiplier_names, multipliers)},
        **{f"constraint_forces.{q}": value for q, value in zip(names, constraint_forces)},
        **{f"mu_zero.accelerations.{q}": value for q, value in zip(names, limit_accelerations)},
        **{f"mu_zero.multipliers.{k}": value for k, value in zip(system.multiplier_names, limit_multipliers)},
    }


def with_abbreviations(derivation: Derivation) -> Derivation:
    """The derivation with its explicit results also written through the definitions, where that is shorter."""
    if derivation.form != "explicit" or not derivation.system.definitions:
        return derivation
    limit = derivation.mu_zero
    named = derivation_results(
        derivation.accelerations, derivation.multipliers, derivation.constraint_forces, limit.accelerations, limit.multipliers,
        derivation.system,
    )
    system, jacobian = derivation.system, derivation.constraint_jacobian
    limits = {key: key.removeprefix("mu_zero.") for key in named if key.startswith("mu_zero.")}
    sums = {
        f"constraint_forces.{q}": [(f"multipliers.{k}", jacobian[row, i]) for row, k in enumerate(system.multiplier_names) if jacobian[row, i] != 0]
        for i, q in enumerate(system.coordinate_names)
    }
    return dataclasses.replace(derivation, abbreviated=abbreviations(system, named, limits, sums))
