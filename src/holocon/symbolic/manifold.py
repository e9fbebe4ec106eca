"""The constraint manifold: which coordinates are dependent, and the substitutions and reductions that write
results on the manifold (dependent velocities and coordinates eliminated, polynomial constraints reduced).
"""

from __future__ import annotations

import cmath
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import sympy

from holocon.errors import SystemFileError
from holocon.model import System
from holocon.symbolic.kinematics import Kinematics
from holocon.symbolic.linear import solve_linear
from holocon.symbolic.rank import RANK_SEED, GenericValues, float_determinant, generic_point, values_at
from holocon.symbolic.simplify import reduce_modulo, tidy
from holocon.symbolic.trig_reduction import TrigonometricReduction, trigonometric_reduction

MAX_DEPENDENT_CHOICES = 200  # coordinate subsets tried when choosing the dependent coordinates
DETERMINANT_TOLERANCE = 1e-9  # relative difference of a block's determinant at two points that shows it varies


@dataclass(frozen=True)
class Manifold:
    """How results are rewritten on the constraint manifold."""

    independent: tuple[sympy.Symbol, ...]
    dependent_velocities: dict[sympy.Symbol, sympy.Expr]
    dependent_coordinates: dict[sympy.Symbol, sympy.Expr]
    polynomial_constraints: tuple[sympy.Expr, ...]  # f_k, with their velocity forms J qd (x*dot(x) + y*dot(y))
    state: tuple[sympy.Symbol, ...] = ()  # the generators of that reduction: coordinates, then velocities
    # the time-dependent constraints with sines and cosines of time (and the time-free ones with them), where any
    trigonometric: TrigonometricReduction | None = None

    def apply(self, expr: sympy.Expr, coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
        """Substitute eliminated velocities and coordinates, reduce modulo the constraints, tidy."""
        return self.simplify(self.substitute(expr), coordinates)

    def substitute(self, expr: sympy.Expr) -> sympy.Expr:
        """Substitute eliminated velocities and coordinates: the result on the manifold, correct but not simplified."""
        if self.dependent_velocities:
            expr = expr.xreplace(self.dependent_velocities)
        if self.dependent_coordinates:
            expr = expr.xreplace(self.dependent_coordinates)
        return expr

    def simplify(self, expr: sympy.Expr, coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
        """Tidy, and reduce modulo the polynomial constraints (the steps derive's simplify budget bounds)."""
        return self.reduce(tidy(expr), coordinates)

    def reduce(self, expr: sympy.Expr, coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
        """Reduce modulo the polynomial constraints, then modulo the time-dependent ones with them, where there are any."""
        if self.polynomial_constraints:
            expr = reduce_modulo(expr, self.polynomial_constraints, self.state or tuple(coordinates))
        if self.trigonometric is not None:  # after the reduction above, and kept only where shorter than its result
            expr = self.trigonometric.reduce(expr)
        return expr


def choose_manifold(system: System, kin: Kinematics, jacobian: sympy.Matrix) -> Manifold:
    """Pick the dependent coordinates and the substitutions that write results on the manifold."""
    m = jacobian.rows
    if m == 0:
        return Manifold(kin.q, {}, {}, ())
    values = GenericValues.of(jacobian)
    if system.independent is not None:
        chosen, eliminate = _given_dependent(system, kin, values, m), True
    else:
        chosen, eliminate = _found_dependent(kin, jacobian, values)
    dependent = [kin.q[i] for i in chosen]
    independent = tuple(q for q in kin.q if q not in dependent)
    velocities, coordinates = _eliminated(system, kin, jacobian, chosen) if eliminate else ({}, {})
    remaining = () if coordinates else system.constraints
    polynomial = tuple(f for f in remaining if f.is_polynomial(*kin.q) and not f.has(kin.time))
    # Their time derivatives vanish on the manifold too (x*dot(x) + y*dot(y) = 0 for the pendulum); where
    # dependent velocities were eliminated, reducing by these would bring them back.
    velocity_forms = () if velocities else tuple(sympy.expand(kin.d_dt(f)) for f in polynomial)
    trigonometric = trigonometric_reduction(remaining, kin, velocity_forms=not velocities)
    if trigonometric is not None and _rotating_frame(system):
        trigonometric = None
    return Manifold(independent, velocities, coordinates, polynomial + velocity_forms, tuple(kin.q) + tuple(kin.qd), trigonometric)


def _rotating_frame(system: System) -> bool:
    """Whether a file's definition is linear in the coordinates with coefficients that vary in time (u = x cos(w t) + ...).

    Results are printed through such definitions, and a remainder in the coordinates loses the rotation's structure
    that the rewriting finds (the rotating ellipse's printed results grew, benchmarks/README.md, session 13 H3); a
    frame that only moves (u = x - a cos(w t), the circling pivot) keeps it, and its printed results get shorter.
    """
    coordinates = system.coordinates
    for _, expression in system.definitions:
        present = [q for q in coordinates if expression.has(q)]
        if present and expression.is_polynomial(*present):
            poly = sympy.Poly(expression, *present)
            if poly.total_degree() == 1 and any(c.has(system.time) for m, c in poly.terms() if any(m)):
                return True
    return False


def _given_dependent(system: System, kin: Kinematics, values: GenericValues, m: int) -> tuple[int, ...]:
    """The dependent coordinates the file's 'independent' leaves, if the constraints determine them."""
    columns, constraint_rows = list(range(len(kin.q))), list(range(m))
    assert system.independent is not None
    chosen = tuple(i for i in columns if kin.q[i] not in system.independent)
    rank = values.rank(constraint_rows, chosen)
    if rank < m:
        left_out = ", ".join(f"'{kin.q[i].name}'" for i in chosen)
        workable = next(
            (
                subset
                for subset in itertools.islice(itertools.combinations(columns, m), MAX_DEPENDENT_CHOICES)
                if values.rank(constraint_rows, subset) == m
            ),
            None,
        )
        example = (
            "for example independent: [" + ", ".join(q.name for i, q in enumerate(kin.q) if i not in workable) + "]"
            if workable is not None else "choose independent coordinates whose complement the constraints determine"
        )
        raise SystemFileError(
            f"the constraints do not determine {left_out}, the coordinate{'s' if len(chosen) > 1 else ''} left out of 'independent'"
            f" (their Jacobian block has rank {rank} < {m})",
            system.position("independent"),
            example,
        )
    return chosen


def _found_dependent(kin: Kinematics, jacobian: sympy.Matrix, values: GenericValues) -> tuple[tuple[int, ...], bool]:
    """Dependent coordinates, and whether their velocities are eliminated: first a block whose determinant is free of
    the coordinates (exact elimination), else the first generically invertible one."""
    n, m = len(kin.q), jacobian.rows
    columns, constraint_rows = list(range(n)), list(range(m))
    # the cheap test goes first so that large systems stay fast
    subsets = list(itertools.islice(itertools.combinations(columns, m), MAX_DEPENDENT_CHOICES))
    coordinate_free = [not jacobian.col(j).has(*kin.q) for j in columns]
    for subset in subsets:
        if all(coordinate_free[j] for j in subset):
            determinant_free = True
        else:  # a determinant can still lose the coordinates (cos^2 + sin^2); only small blocks are tried
            determinant_free = m <= 3 and _determinant_free_of(jacobian.extract(constraint_rows, list(subset)), kin.q)
        if determinant_free and values.rank(constraint_rows, subset) == m:
            return subset, True
    return next((subset for subset in subsets if values.rank(constraint_rows, subset) == m), tuple(columns[:m])), False


def _eliminated(
    system: System, kin: Kinematics, jacobian: sympy.Matrix, chosen: Sequence[int],
) -> tuple[dict[sympy.Symbol, sympy.Expr], dict[sympy.Symbol, sympy.Expr]]:
    """The dependent velocities, and the dependent coordinates where the constraints are linear in them."""
    m = jacobian.rows
    dependent = [kin.q[i] for i in chosen]
    # The velocity constraints are linear in the velocities: J_dep qd_dep = -(J_ind qd_ind + df/dt).
    dependent_qd = [kin.qd[i] for i in chosen]
    block = jacobian.extract(list(range(m)), list(chosen))
    rates = sympy.Matrix([kin.d_dt(f).xreplace({v: 0 for v in dependent_qd}) for f in system.constraints])
    velocities = {v: tidy(value) for v, value in zip(dependent_qd, solve_linear(block, -rates))}
    coordinates: dict[sympy.Symbol, sympy.Expr] = {}
    if not block.has(*kin.q):  # linear in the dependent coordinates: a unique, exact elimination
        rest = sympy.Matrix([f.xreplace({q: 0 for q in dependent}) for f in system.constraints])
        coordinates = {q: tidy(value) for q, value in zip(dependent, solve_linear(block, -rest))}
    return velocities, coordinates


def _determinant_free_of(block: sympy.Matrix, coordinates: Sequence[sympy.Symbol]) -> bool:
    """Whether det(block) is free of the coordinates (ruled out in floating point first, exactly where it may be)."""
    if _determinant_varies(block, coordinates):
        # the symbolic determinant and its cancellation were most of the rigid triangle's derive (20 blocks)
        return False
    determinant = sympy.cancel(block.det())
    if determinant.has(*coordinates) and determinant.has(sympy.sin, sympy.cos):
        determinant = sympy.trigsimp(determinant)
    return not determinant.has(*coordinates)


def _determinant_varies(block: sympy.Matrix, coordinates: Sequence[sympy.Symbol]) -> bool:
    """Whether det(block) takes clearly different values at two generic points that differ in the coordinates only.

    True proves the determinant depends on the coordinates; False (equal values, or a point where an entry is not
    finite) decides nothing, and the exact test follows.
    """
    symbols = block.free_symbols
    moved = {q for q in coordinates if q in symbols}
    if not moved:
        return False
    first = generic_point(symbols)
    second = {**first, **generic_point(moved, seed=RANK_SEED + 1)}
    values = [values_at(block, point) for point in (first, second)]
    if values[0] is None or values[1] is None:
        return False
    # the rounding's scale: the product of the rows' largest entries
    one_scale, two_scale = (math.prod(max((abs(value) for value in row), default=0.0) for row in rows) for rows in values)
    one, two = (float_determinant(rows) for rows in values)
    if not all(cmath.isfinite(value) for value in (one, two, one_scale, two_scale)):
        return False
    return abs(one - two) > DETERMINANT_TOLERANCE * max(one_scale, two_scale)


def dependent_columns(manifold: Manifold, kin: Kinematics) -> tuple[int, ...] | None:
    """The columns of J_d where the manifold eliminated the dependent velocities (a coordinate-free block), else None."""
    if not manifold.dependent_velocities:
        return None
    return tuple(i for i, q in enumerate(kin.q) if q not in manifold.independent)
