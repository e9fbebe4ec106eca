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

from holocon.model import Derivation, System, frozen_mapping
from holocon.symbolic.calculus import expanded_size, operation_count, within
from holocon.symbolic.rational import in_one_field, in_own_field
from holocon.symbolic.simplify import (
    CANCEL_MAX_TERMS,
    PYTHAGOREAN_SQUARES,
    _as_fraction,
    _pythagorean_fraction,
    collected_by_trig,
    shortest,
    tidy,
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
            candidates += [tidy(fewest.as_expr(), fewest), collected_by_trig(fewest)]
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
    is then taken into the field of its own generators, which makes it the one as_fraction gives.
    """
    items = [(value, index, value.xreplace(dict(substitution)))
             for value in dict.fromkeys(values) if not value.is_Atom and operation_count(value) <= MAX_OPS
             for index, substitution in enumerate(rules.substitutions)]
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
) -> Mapping[str, sympy.Expr]:
    """The named results that are shorter written through the definitions, in those forms (key -> rewritten form)."""
    rules = rewriting(system)
    if rules is None:
        return frozen_mapping()
    with within(SECONDS_PER_RESULT) as effort:
        shared = shared_fractions(list(named.values()), rules)
    if not effort.finished:  # as one result past its bound: the expanded forms are printed
        return frozen_mapping()
    shared = shared or {}
    shorter = {}
    for key, value in named.items():
        rewritten = abbreviate(value, rules, shared.get(value))
        if rewritten is not None:
            shorter[key] = rewritten
    return frozen_mapping(shorter)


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
    return dataclasses.replace(derivation, abbreviated=abbreviations(derivation.system, named))
