"""Euler-Lagrange equations with multipliers (the paper's equation 2), solved on the constraint manifold.

With L = L0 exp(mu t) the equations d/dt(dL/dqdot_i) - dL/dq_i = exp(mu t) Q_i + sum_k lambda_k df_k/dq_i
divide by exp(mu t) into E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i = Q_i + sum_k Lambda_k J_ki
with Lambda_k = lambda_k exp(-mu t) (the paper's equations 4-6). E is linear in the accelerations,
E = M qdd - b, and the constraints differentiated twice give J qdd + c = 0, so

    [ M  -J^T ] [ qdd    ]   [ b + Q ]
    [ J   0   ] [ Lambda ] = [  -c   ]

is solved once, symbolically, and the results are rewritten on the constraint manifold.

Where a block J_d of the Jacobian has a determinant free of the coordinates (constraints linear in the
dependent coordinates: the disk, the Atwood machines; or a coordinate-free block), the solve goes the
reduced (null-space) route of the paper's equation (16): with qdd_d = A qdd_i + a0 from J qdd + c = 0
(A = -J_d^-1 J_i, a0 = -J_d^-1 c) and S = [I; A], the (n - m) equations S^T M S qdd_i = S^T (b + Q - M s0)
give the independent accelerations, A qdd_i + a0 the dependent ones, and the m rows of the dependent
coordinates the multipliers, Lambda = J_d^-T (M qdd - b - Q)_d. Otherwise, for a diagonal M and several
constraints (Cartesian point masses), through the Schur complement J M^-1 J^T of the constraint block,
else the whole system above at once.

The cost of the exact solve is estimated first (explicit_estimate: the permanent of the term counts of
the matrix to invert, times the largest right-hand side, an upper bound on the terms of the Cramer
numerators); above EXPLICIT_MAX_TERMS the derivation stops at the mass-matrix form: M, J, forcing b + Q
and bias c (`form == "mass_matrix"`), and accelerations and multipliers are left implicit, for a numeric
linear solve per step. `derive(..., explicit=True)` forces the exact solve, `explicit=False` the implicit form.
"""

from __future__ import annotations

import cmath
import itertools
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import sympy
from sympy.polys.fields import FracElement, sfield
from sympy.polys.rings import PolyElement, PolyRing
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMNonInvertibleMatrixError
from sympy.polys.polyerrors import BasePolynomialError

from holocon.symbolic import rational
from holocon.symbolic.calculus import derivative_matrix, expanded_size, permanent_size, total_derivative
from holocon.errors import DerivationError, SystemFileError
from holocon.io.expr import exact_number
from holocon.io.load import as_system
from holocon.model import Derivation, Equation, MuZero, System, frozen_mapping
from holocon.symbolic.simplify import quick_cancel, reduce_fraction, reduce_modulo, shortest, tidy, tidy_fraction

# The estimated terms of the exact solve (explicit_estimate) above which derive stops at the mass-matrix
# form unless explicit=True: the shipped systems estimate at most ~10,000 (the Cartesian double pendulum
# 8,064); the 3-link Cartesian chain, whose exact solve took minutes, 580,608; the rigid triangle 3,265,920.
EXPLICIT_MAX_TERMS = 50_000
RANK_TOLERANCE = 1e-9  # relative pivot size below which a generic rank test counts a pivot as zero
ADJUGATE_MAX_SIZE = 4  # linear systems up to this many unknowns are solved by their adjugate (above, by elimination)
MAX_DEPENDENT_CHOICES = 200  # coordinate subsets tried when choosing the dependent coordinates
RANK_SEED = 20261213  # of the pseudo-random points of the generic rank tests (deterministic results)
POINT_ATTEMPTS = 3  # points tried before the rank test falls back to sympy's arithmetic


@dataclass(frozen=True)
class Kinematics:
    """The state symbols of a system and the total time derivative along its motion."""

    time: sympy.Symbol
    q: tuple[sympy.Symbol, ...]
    qd: tuple[sympy.Symbol, ...]
    qdd: tuple[sympy.Symbol, ...]

    def d_dt(self, expr: sympy.Expr) -> sympy.Expr:
        return total_derivative(expr, self.time, self.q, self.qd, self.qdd)

    def d_dt_at_rest(self, expr: sympy.Expr) -> sympy.Expr:
        """d/dt with the accelerations set to zero (the bias c of J qdd + c)."""
        return total_derivative(expr, self.time, self.q, self.qd, None)

    @classmethod
    def of(cls, system: System) -> Kinematics:
        return cls(system.time, system.coordinates, system.velocities, system.accelerations)


@dataclass(frozen=True)
class Manifold:
    """How results are rewritten on the constraint manifold."""

    independent: tuple[sympy.Symbol, ...]
    dependent_velocities: dict[sympy.Symbol, sympy.Expr]
    dependent_coordinates: dict[sympy.Symbol, sympy.Expr]
    polynomial_constraints: tuple[sympy.Expr, ...]  # f_k, with their velocity forms J qd (x*dot(x) + y*dot(y))
    state: tuple[sympy.Symbol, ...] = ()  # the generators of that reduction: coordinates, then velocities

    def apply(self, expr: sympy.Expr, coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
        """Substitute eliminated velocities and coordinates, reduce modulo the constraints, tidy."""
        if self.dependent_velocities:
            expr = expr.xreplace(self.dependent_velocities)
        if self.dependent_coordinates:
            expr = expr.xreplace(self.dependent_coordinates)
        expr = tidy(expr)
        if self.polynomial_constraints:
            expr = reduce_modulo(expr, self.polynomial_constraints, self.state or tuple(coordinates))
        return expr


def _generic_point(symbols: set[sympy.Symbol], seed: int = RANK_SEED) -> dict[sympy.Symbol, sympy.Rational]:
    """A deterministic pseudo-random rational point, for generic rank tests."""
    rng = random.Random(seed)
    return {symbol: sympy.Rational(rng.randint(11, 97), rng.randint(7, 31)) for symbol in sorted(symbols, key=lambda s: s.name)}


@dataclass(frozen=True)
class GenericValues:
    """A matrix and its entries' values at one generic point, for the rank of any of its blocks."""

    matrix: sympy.Matrix
    point: Mapping[sympy.Symbol, sympy.Rational]
    rows: list[list[complex]] | None  # None where no point tried gave finite values

    @classmethod
    def of(cls, matrix: sympy.Matrix) -> GenericValues:
        symbols = matrix.free_symbols
        for attempt in range(POINT_ATTEMPTS):
            # a point where an entry is singular (1/(x - c) at x = c) is not generic: take the next one
            point = _generic_point(symbols, seed=RANK_SEED + attempt)
            values: dict[sympy.Expr, complex] = {symbol: complex(value.p / value.q) for symbol, value in point.items()}
            try:
                rows = [[_value_at(matrix[i, j], point, values) for j in range(matrix.cols)] for i in range(matrix.rows)]
            except (TypeError, ValueError, OverflowError, ZeroDivisionError):
                continue
            if all(cmath.isfinite(value) for row in rows for value in row):
                return cls(matrix, point, rows)
        return cls(matrix, point, None)

    def rank(self, rows: Sequence[int] | None = None, columns: Sequence[int] | None = None) -> int:
        """The generic rank of the block with these rows and columns (all by default)."""
        rows = range(self.matrix.rows) if rows is None else rows
        columns = range(self.matrix.cols) if columns is None else columns
        if not rows or not columns:
            return 0
        if self.rows is None:
            block = self.matrix.extract(list(rows), list(columns))
            try:  # sympy's exact-enough elimination at 30 digits
                return block.xreplace(self.point).evalf(30).rank(iszerofunc=lambda value: abs(value) < 1e-20)
            except TypeError:  # still undefined there (nan): the symbolic rank, slow but sure
                return block.rank(simplify=True)
        return _float_rank([[self.rows[i][j] for j in columns] for i in rows])


def generic_rank(matrix: sympy.Matrix) -> int:
    """The rank at a pseudo-random point, i.e. the rank for almost every state and parameter value."""
    if matrix.rows == 0 or matrix.cols == 0:
        return 0
    return GenericValues.of(matrix).rank()


_COMPLEX_FUNCTIONS: Mapping[type, Callable[[complex], complex]] = {
    sympy.sin: cmath.sin, sympy.cos: cmath.cos, sympy.tan: cmath.tan,
    sympy.asin: cmath.asin, sympy.acos: cmath.acos, sympy.atan: cmath.atan,
    sympy.sinh: cmath.sinh, sympy.cosh: cmath.cosh, sympy.tanh: cmath.tanh,
    sympy.exp: cmath.exp, sympy.log: cmath.log,
}


def _value_at(expr: sympy.Expr, point: Mapping[sympy.Symbol, sympy.Rational], values: dict[sympy.Expr, complex]) -> complex:
    """An expression's value at the point, in complex floating point, each distinct subexpression once.

    A walk over the tree with Python's cmath: sympy's xreplace + evalf cost ~1 ms an entry, which made
    the rank tests of a 16-coordinate chain take a third of a second. Nodes without a cmath twin
    (sec, atan2, Abs, sign, ...) fall back to sympy's evalf.
    """
    if expr in values:  # the point's symbols are there from the start
        return values[expr]
    if expr.is_number and not expr.has(sympy.Function):
        value = complex(expr.evalf(20)) if not expr.is_Rational else complex(expr.p / expr.q)
    elif expr.is_Add:
        value = sum((_value_at(arg, point, values) for arg in expr.args), 0j)
    elif expr.is_Mul:
        value = 1 + 0j
        for arg in expr.args:
            value *= _value_at(arg, point, values)
    elif expr.is_Pow:
        base, exponent = expr.args
        value = (
            _value_at(base, point, values) ** int(exponent) if exponent.is_Integer
            else _value_at(base, point, values) ** _value_at(exponent, point, values)
        )
    elif type(expr) in _COMPLEX_FUNCTIONS:
        value = _COMPLEX_FUNCTIONS[type(expr)](_value_at(expr.args[0], point, values))
    else:
        value = complex(expr.xreplace(point).evalf(20))
    values[expr] = value
    return value


def _float_rank(rows: list[list[complex]]) -> int:
    """Rank by Gaussian elimination with partial pivoting; pivots below RANK_TOLERANCE of the largest entry count as 0.

    Floating point is enough at a generic point: a dependent row leaves pivots near 1e-16 of the scale,
    an independent one pivots of order one (the point's values lie between 1/3 and 14).
    """
    scale = max(abs(value) for row in rows for value in row)
    if scale == 0:
        return 0
    rank = 0
    for column in range(len(rows[0])):
        pivot = max(range(rank, len(rows)), key=lambda r: abs(rows[r][column]))
        if abs(rows[pivot][column]) <= RANK_TOLERANCE * scale:
            continue
        rows[rank], rows[pivot] = rows[pivot], rows[rank]
        for r in range(rank + 1, len(rows)):
            factor = rows[r][column] / rows[rank][column]
            if factor:
                rows[r] = [a - factor * b for a, b in zip(rows[r], rows[rank])]
        rank += 1
        if rank == len(rows):
            break
    return rank


def check_solvable(system: System, mass: sympy.Matrix, jacobian: sympy.Matrix) -> None:
    """Name the redundant or contradictory constraints, a motionless system, or the coordinate that makes the equations singular."""
    m, n = jacobian.rows, jacobian.cols
    columns = list(range(n))

    values = GenericValues.of(jacobian)

    def rank_of(rows: list[int]) -> int:
        return values.rank(rows, columns)

    def names(indices: list[int]) -> str:
        numbers = [str(k + 1) for k in indices]
        return numbers[0] if len(numbers) == 1 else ", ".join(numbers[:-1]) + " and " + numbers[-1]

    def verdict(indices: list[int]) -> str:
        """'redundant' or 'contradictory' where that can be decided exactly, else both words."""
        constraints = [system.constraints[k] for k in indices]
        if not jacobian.extract(indices, columns).has(*system.coordinates):  # linear in the coordinates
            solutions = sympy.linsolve(constraints, list(system.coordinates))
            return "contradictory" if solutions == sympy.EmptySet else "redundant"
        if len(indices) == 2:  # the same surface, or two parallel ones: f2 = c f1 + d with numbers c, d
            first, second = constraints
            q = next(q for q in system.coordinates if sympy.diff(first, q) != 0)
            ratio = sympy.cancel(sympy.diff(second, q) / sympy.diff(first, q))
            rest = sympy.simplify(second - ratio * first) if not ratio.has(*system.coordinates) else None
            if rest is not None and not rest.has(*system.coordinates):
                return "redundant" if rest == 0 else "contradictory"
        return "redundant or contradictory"

    rank = rank_of(list(range(m)))
    if rank < m:
        # The first constraint that depends on the ones above it, and the fewest of those it depends on.
        k = next(k for k in range(m) if rank_of(list(range(k + 1))) < k + 1)
        others = list(range(k))
        for j in list(others):
            trial = [i for i in others if i != j]
            if rank_of(trial + [k]) < len(trial) + 1:
                others = trial
        if not others:
            raise SystemFileError(
                f"constraint {k + 1} does not restrict the coordinates: its derivatives by the coordinates vanish",
                system.position(f"constraints.{k}"),
                "a constraint f(q, t) = 0 must depend on the coordinates; remove it or fix it",
            )
        group = others + [k]
        kind = verdict(group)
        against = ("constraint " if len(others) == 1 else "constraints ") + names(others)
        relation = {"redundant": f"is redundant: it follows from {against}", "contradictory": f"contradicts {against}"}
        raise SystemFileError(
            f"constraint {k + 1} {relation.get(kind, f'is redundant with or contradicts {against}')}"
            f" (the Jacobian of constraints {names(group)} has rank {len(group) - 1} < {len(group)})",
            system.position(f"constraints.{k}"),
            "remove the repeated constraint" if kind == "redundant"
            else "fix the constraints: they cannot all hold at once" if kind == "contradictory"
            else "remove or fix it so that each constraint removes one degree of freedom",
        )
    if m >= n:
        raise SystemFileError(
            f"{m} independent constraints for {n} coordinates fix every coordinate: there is no motion left",
            system.position(f"constraints.{m - 1}"),
            "a system needs fewer independent constraints than coordinates: remove a constraint or add a coordinate",
        )
    augmented = augmented_matrix(mass, jacobian) if m else mass
    if generic_rank(augmented) < augmented.rows:
        massless = [i for i in range(n) if all(value == 0 for value in mass.row(i))]
        free = [i for i in massless if all(value == 0 for value in jacobian.col(i))]
        for index in free:
            q = system.coordinates[index]
            raise SystemFileError(
                f"the mass matrix is singular: the velocity of '{q.name}' appears in no quadratic kinetic term and no constraint fixes '{q.name}'",
                system.position(f"coordinates.{index}"),
                f"give '{q.name}' a kinetic term, add a constraint for it, or remove it",
            )
        if massless:
            quoted = ", ".join(f"'{system.coordinates[i].name}'" for i in massless)
            raise SystemFileError(
                f"the mass matrix is singular: the velocities of {quoted} appear in no quadratic kinetic term and the constraints"
                " do not fix them",
                system.position(f"coordinates.{massless[0]}"),
                "give each of them a kinetic term, or add a constraint that determines it",
            )
        raise SystemFileError(
            "the equations of motion are singular: the mass matrix is not invertible on the constraint manifold",
            system.position("kinetic") or system.position("lagrangian"),
            "check the kinetic energy: every coordinate needs inertia or a constraint",
        )


def choose_manifold(system: System, kin: Kinematics, jacobian: sympy.Matrix) -> Manifold:
    """Pick the dependent coordinates and the substitutions that write results on the manifold."""
    n, m = len(kin.q), jacobian.rows
    if m == 0:
        return Manifold(kin.q, {}, {}, ())
    columns = list(range(n))
    constraint_rows = list(range(m))
    values = GenericValues.of(jacobian)
    chosen: tuple[int, ...] | None = None
    eliminate = False
    if system.independent is not None:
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
        eliminate = True
    else:
        # First a block whose determinant is free of the coordinates (exact elimination), else the
        # first generically invertible one; the cheap test goes first so that large systems stay fast.
        subsets = list(itertools.islice(itertools.combinations(columns, m), MAX_DEPENDENT_CHOICES))
        coordinate_free = [not jacobian.col(j).has(*kin.q) for j in columns]
        for subset in subsets:
            if all(coordinate_free[j] for j in subset):
                determinant_free = True
            else:  # a determinant can still lose the coordinates (cos^2 + sin^2); only small blocks are tried
                determinant_free = m <= 3 and _determinant_free_of(jacobian.extract(constraint_rows, list(subset)), kin.q)
            if determinant_free and values.rank(constraint_rows, subset) == m:
                chosen, eliminate = subset, True
                break
        else:
            chosen = next(
                (subset for subset in subsets if values.rank(constraint_rows, subset) == m),
                tuple(columns[:m]),
            )
    dependent = [kin.q[i] for i in chosen]
    independent = tuple(q for q in kin.q if q not in dependent)
    velocities: dict[sympy.Symbol, sympy.Expr] = {}
    coordinates: dict[sympy.Symbol, sympy.Expr] = {}
    if eliminate:
        # The velocity constraints are linear in the velocities: J_dep qd_dep = -(J_ind qd_ind + df/dt).
        dependent_qd = [kin.qd[i] for i in chosen]
        block = jacobian.extract(list(range(m)), list(chosen))
        rates = sympy.Matrix([kin.d_dt(f).xreplace({v: 0 for v in dependent_qd}) for f in system.constraints])
        velocities = {v: tidy(value) for v, value in zip(dependent_qd, solve_linear(block, -rates))}
        if not block.has(*kin.q):  # linear in the dependent coordinates: a unique, exact elimination
            rest = sympy.Matrix([f.xreplace({q: 0 for q in dependent}) for f in system.constraints])
            coordinates = {q: tidy(value) for q, value in zip(dependent, solve_linear(block, -rest))}
    remaining = () if coordinates else system.constraints
    polynomial = tuple(f for f in remaining if f.is_polynomial(*kin.q) and not f.has(kin.time))
    # Their time derivatives vanish on the manifold too (x*dot(x) + y*dot(y) = 0 for the pendulum); where
    # dependent velocities were eliminated, reducing by these would bring them back.
    velocity_forms = () if velocities else tuple(sympy.expand(kin.d_dt(f)) for f in polynomial)
    return Manifold(independent, velocities, coordinates, polynomial + velocity_forms, tuple(kin.q) + tuple(kin.qd))


def _determinant_free_of(block: sympy.Matrix, coordinates: Sequence[sympy.Symbol]) -> bool:
    """Whether det(block) is free of the coordinates."""
    determinant = sympy.cancel(block.det())
    if determinant.has(*coordinates) and determinant.has(sympy.sin, sympy.cos):
        determinant = sympy.trigsimp(determinant)
    return not determinant.has(*coordinates)


def lagrange_expressions(
    lagrangian0: sympy.Expr, kin: Kinematics, mu: sympy.Expr, momenta0: Sequence[sympy.Expr] | None = None,
) -> tuple[sympy.Expr, ...]:
    """d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i over kin's coordinates, as formed (not expanded)."""
    momenta0 = velocity_derivatives(lagrangian0, kin.qd) if momenta0 is None else momenta0
    return tuple(kin.d_dt(momentum0) + mu * momentum0 - sympy.diff(lagrangian0, q) for q, momentum0 in zip(kin.q, momenta0))


def euler_lagrange(
    system: System, kin: Kinematics, mu: sympy.Expr, momenta0: Sequence[sympy.Expr] | None = None,
) -> tuple[sympy.Expr, ...]:
    """E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i, i.e. the paper's (5)-(6) over exp(mu t), expanded."""
    return tuple(sympy.expand(e) for e in lagrange_expressions(system.lagrangian0, kin, mu, momenta0))


@dataclass(frozen=True)
class Reduction:
    """A system written in its independent coordinates, where the constraints give the others explicitly."""

    kinematics: Kinematics  # of the independent coordinates
    lagrangian0: sympy.Expr  # L0 with the dependent coordinates and velocities substituted (not simplified)
    forces: tuple[sympy.Expr, ...]  # generalized forces of the independent coordinates: Q_j = sum_i Q_i dq_i/dq_j


def reduce_to_independent(
    system: System, independent: Sequence[sympy.Symbol], dependent: Mapping[sympy.Symbol, sympy.Expr],
) -> Reduction:
    """Substitute q_dep(q_ind, t) and their total time derivatives into L0 and the forces (virtual work)."""
    index = {q: i for i, q in enumerate(system.coordinates)}
    kin = Kinematics(
        system.time,
        tuple(independent),
        tuple(system.velocities[index[q]] for q in independent),
        tuple(system.accelerations[index[q]] for q in independent),
    )
    substitution = dict(dependent)
    substitution.update({system.velocities[index[q]]: kin.d_dt(expr) for q, expr in dependent.items()})
    full = {q: dependent.get(q, q) for q in system.coordinates}
    forces = tuple(
        sum((Q.xreplace(substitution) * sympy.diff(full[q], qj) for Q, q in zip(system.forces, system.coordinates)), sympy.Integer(0))
        for qj in kin.q
    )
    return Reduction(kin, system.lagrangian0.xreplace(substitution), forces)


def velocity_derivatives(lagrangian0: sympy.Expr, velocities: Sequence[sympy.Symbol]) -> tuple[sympy.Expr, ...]:
    """dL0/d(dot(q_i)), the scaled momenta p_i exp(-mu t)."""
    return tuple(sympy.diff(lagrangian0, qd) for qd in velocities)


def energy_function(
    lagrangian0: sympy.Expr, velocities: Sequence[sympy.Symbol], first: Sequence[sympy.Expr] | None = None,
) -> sympy.Expr:
    """h0 = sum dot(q_i) dL0/d(dot(q_i)) - L0, the energy function of L0 (first: those derivatives, if known)."""
    first = velocity_derivatives(lagrangian0, velocities) if first is None else first
    return sum((v * p for v, p in zip(velocities, first)), sympy.Integer(0)) - lagrangian0


def velocity_hessian(first: Sequence[sympy.Expr], velocities: Sequence[sympy.Symbol]) -> sympy.Matrix:
    """d2 L0/d(dot(q_i)) d(dot(q_j)) from the first derivatives, each pair once (n**2 second derivatives of L0 were slow)."""
    n = len(velocities)
    present = [getattr(expr, "free_symbols", set()) for expr in first]
    upper = {
        (i, j): sympy.diff(first[i], velocities[j]) if velocities[j] in present[i] else sympy.Integer(0)
        for i in range(n) for j in range(i, n)
    }
    return sympy.Matrix(n, n, lambda i, j: upper[min(i, j), max(i, j)])


def _function_generators(matrix: sympy.Matrix) -> dict[sympy.Expr, sympy.Dummy]:
    """Each function of state or time in the matrix (cos(omega*t), exp(mu*t), sqrt(...)) -> a Dummy generator."""
    functions = sorted(
        {f for f in matrix.atoms(sympy.Function) if not f.has(sympy.I)}
        | {p for p in matrix.atoms(sympy.Pow) if not p.exp.is_Integer},
        key=sympy.default_sort_key,
    )
    return {f: sympy.Dummy(f"g{k}") for k, f in enumerate(functions)}


def solve_linear(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[sympy.Expr]:
    """Exact solution of matrix * x = rhs over the rational functions of its symbols (cancelled).

    Functions of the state and time (cos(omega*t), sin(z/c), exp(mu*t)) become generators first: left in,
    they put DomainMatrix in its expression domain, which cancels with sympy.cancel at every step (3 of the
    circling pivot's 10 s under the profiler); as symbols the elimination runs in a field of rational functions.
    """
    return solve_linear_columns(matrix, rhs)[0]


def solve_linear_columns(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[list[sympy.Expr]]:
    """solve_linear for each column of rhs, from one elimination: the solutions, column by column."""
    (augmented,), to_matrix = in_one_field(matrix.row_join(rhs))
    domain = augmented.domain
    if _over_integers(domain) and matrix.cols <= ADJUGATE_MAX_SIZE:
        # one cancellation per unknown instead of a gcd after every operation of the elimination (within derive's
        # bound on Cramer's numerators, which are what this builds)
        n, rows = matrix.cols, augmented.to_list()
        pairs = _adjugate_solve([row[:n] for row in rows], [[row[n + c] for row in rows] for c in range(rhs.cols)], domain.field.ring)
        solution = DomainMatrix([[domain.field.new(*pair) for pair in column] for column in pairs], (rhs.cols, n), domain)
        return [list(column) for column in to_matrix(solution).tolist()]  # to_matrix puts functions back for Dummies
    reduced, pivots = augmented.rref()
    if len(pivots) < matrix.cols or (pivots and pivots[-1] >= matrix.cols):
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    solution = to_matrix(reduced.extract(list(range(matrix.cols)), list(range(matrix.cols, matrix.cols + rhs.cols))))
    return [list(solution[:, j]) for j in range(rhs.cols)]


def _forcing(system: System, kin: Kinematics, equations_e: Sequence[sympy.Expr]) -> sympy.Matrix:
    """The forcing b + Q of E = M qdd - b, so that M qdd - J^T Lambda = b + Q.

    M itself is the Hessian of L0 in the velocities (dE_i/dqdd_j = d2 L0/dqdot_i dqdot_j), computed once.
    """
    accel_zero = {qdd: 0 for qdd in kin.qdd}
    return sympy.Matrix([-e.xreplace(accel_zero) + force for e, force in zip(equations_e, system.forces)])


def augmented_matrix(mass: sympy.Matrix, jacobian: sympy.Matrix) -> sympy.Matrix:
    """[M -J^T; J 0] (joined directly: BlockMatrix.as_explicit took 60 ms for a 16-coordinate chain)."""
    m = jacobian.rows
    return mass.row_join(-jacobian.T).col_join(jacobian.row_join(sympy.zeros(m, m)))


def _solve_augmented(mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix) -> list[sympy.Expr]:
    """Accelerations then scaled multipliers Lambda_k, as exact rational functions (the full system at once)."""
    m = jacobian.rows
    if m:
        matrix = augmented_matrix(mass, jacobian)
        rhs = sympy.Matrix.vstack(forcing, -bias)
    else:
        matrix, rhs = mass, forcing
    return solve_linear(matrix, rhs)


@dataclass(frozen=True)
class ReducedSolve:
    """The null-space form of the linear system: qdd_d = A qdd_i + a0 and S^T M S qdd_i = S^T (b + Q - M s0),
    held in one field of rational functions (DomainMatrix), where the solve runs; `to_matrix` turns a
    DomainMatrix of that field back into a sympy matrix."""

    independent: tuple[int, ...]  # indices of the independent coordinates
    dependent: tuple[int, ...]  # indices of the dependent ones (the columns of J_d)
    mass: DomainMatrix  # M
    forcing: DomainMatrix  # b + Q
    block_t: DomainMatrix  # J_d^T
    dependent_map: DomainMatrix  # A = -J_d^-1 J_i
    dependent_offset: DomainMatrix  # a0 = -J_d^-1 c
    reduced_matrix: DomainMatrix  # S^T M S, (n - m) x (n - m)
    reduced_rhs: DomainMatrix  # S^T (b + Q - M s0)
    to_matrix: Callable[[DomainMatrix], sympy.Matrix]

    @property
    def matrix(self) -> sympy.Matrix:
        """S^T M S as a sympy matrix."""
        return self.to_matrix(self.reduced_matrix)

    @property
    def rhs(self) -> sympy.Matrix:
        """S^T (b + Q - M s0) as a sympy matrix."""
        return self.to_matrix(self.reduced_rhs)


def in_one_field(*matrices: sympy.Matrix) -> tuple[list[DomainMatrix], Callable[[DomainMatrix], sympy.Matrix]]:
    """The matrices as DomainMatrices over one field of rational functions, and the way back to sympy matrices.

    Functions of the state and time are generators (as in solve_linear). Arithmetic there cancels as it goes, in
    sparse polynomials: the reduced route's residual M qdd - b - Q built as sympy expressions and converted for
    the multipliers' solve was 0.9 s of the double Atwood machine's derive.
    """
    entries = [entry for matrix in matrices for entry in matrix]
    generators: dict[sympy.Expr, sympy.Dummy] = {}
    in_field = rational.in_one_field(entries)
    if in_field is not None and in_field[0].ngens:  # the field of sfield's generators, functions of the state among them
        field, values = in_field[0].to_domain(), in_field[1]
    else:  # floats, I, radicals, number symbols: functions as Dummy generators, the domain as DomainMatrix finds it
        column = sympy.Matrix(entries)
        generators = _function_generators(column)
        if generators:
            column = column.xreplace(generators)
        flat = DomainMatrix.from_Matrix(column).to_field()
        values, field = [row[0] for row in flat.to_list()], flat.domain
    converted, start = [], 0
    for matrix in matrices:
        rows, cols = matrix.shape
        converted.append(DomainMatrix([values[start + i * cols:start + (i + 1) * cols] for i in range(rows)], (rows, cols), field))
        start += rows * cols
    back = {g: f for f, g in generators.items()}

    def to_matrix(matrix: DomainMatrix) -> sympy.Matrix:
        result = matrix.to_Matrix()
        return result.xreplace(back) if back else result

    return converted, to_matrix


def reduced_solve(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix, dependent: Sequence[int],
) -> ReducedSolve:
    """The reduced equations in the independent accelerations, for a block J_d with a coordinate-free determinant."""
    n, m = jacobian.cols, jacobian.rows
    dependent = tuple(dependent)
    independent = tuple(i for i in range(n) if i not in dependent)
    (mass_f, forcing_f, jacobian_f, bias_f), to_matrix = in_one_field(mass, forcing, jacobian, bias)
    field = mass_f.domain
    constraint_rows = list(range(m))
    # J_d^-1 [J_i | c] in one elimination (its determinant is free of the coordinates: a small exact inverse)
    block = jacobian_f.extract(constraint_rows, list(dependent))
    right = jacobian_f.extract(constraint_rows, list(independent)).hstack(bias_f)
    reduced_rows, pivots = block.hstack(right).rref()
    if len(pivots) < m or pivots[-1] >= m:
        raise DerivationError("the constraint block of the dependent coordinates is singular")
    k = len(independent)
    dependent_map = -reduced_rows.extract(constraint_rows, list(range(m, m + k)))
    dependent_offset = -reduced_rows.extract(constraint_rows, [m + k])
    zero, one = field.zero, field.one
    basis_rows = [[zero] * k for _ in range(n)]
    offset_rows = [[zero] for _ in range(n)]
    for column, i in enumerate(independent):
        basis_rows[i][column] = one
    map_rows, offset_values = dependent_map.to_list(), dependent_offset.to_list()
    for row, i in enumerate(dependent):
        basis_rows[i] = list(map_rows[row])
        offset_rows[i] = list(offset_values[row])
    basis = DomainMatrix(basis_rows, (n, k), field)
    offset = DomainMatrix(offset_rows, (n, 1), field)
    return ReducedSolve(
        independent, dependent, mass_f, forcing_f, block.transpose(), dependent_map, dependent_offset,
        basis.transpose() * mass_f * basis, basis.transpose() * (forcing_f - mass_f * offset), to_matrix,
    )


def _solve_reduced(reduced: ReducedSolve) -> list[sympy.Expr]:
    """Accelerations then Lambda_k by the reduced route: only the (n - m) x (n - m) system is solved, in the field."""
    field = reduced.mass.domain
    if _over_integers(field) and reduced.reduced_matrix.shape[0] <= ADJUGATE_MAX_SIZE:
        accelerations, multipliers = _solve_reduced_over_one_denominator(reduced)
    else:
        accelerations, multipliers = _solve_reduced_in_field(reduced)
    values = [*accelerations, *multipliers]
    return list(reduced.to_matrix(DomainMatrix([[value] for value in values], (len(values), 1), field)))  # Dummies back


def _over_integers(domain: object) -> bool:
    """Whether a DomainMatrix domain is a field of rational functions over ZZ (where the adjugate solve and the
    sums over one denominator apply)."""
    return bool(getattr(domain, "is_FractionField", False) and domain.domain.is_ZZ)


def _solve_reduced_in_field(reduced: ReducedSolve) -> tuple[list, list]:
    """The reduced route by the field's own elimination, which cancels after every operation."""
    try:
        independent_accelerations = reduced.reduced_matrix.lu_solve(reduced.reduced_rhs)
    except (DMNonInvertibleMatrixError, ZeroDivisionError):
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers") from None
    dependent_accelerations = reduced.dependent_map * independent_accelerations + reduced.dependent_offset
    n = len(reduced.independent) + len(reduced.dependent)
    rows: list[list] = [[] for _ in range(n)]
    for indices, solved in ((reduced.independent, independent_accelerations), (reduced.dependent, dependent_accelerations)):
        for i, row in zip(indices, solved.to_list()):
            rows[i] = list(row)
    accelerations = DomainMatrix(rows, (n, 1), reduced.mass.domain)
    # J^T Lambda = M qdd - (b + Q): the m rows of the dependent coordinates determine Lambda
    dependent = list(reduced.dependent)
    residual = reduced.mass.extract(dependent, list(range(n))) * accelerations - reduced.forcing.extract(dependent, [0])
    multipliers = reduced.block_t.lu_solve(residual)
    return [row[0] for row in accelerations.to_list()], [row[0] for row in multipliers.to_list()]


def _adjugate_solve(
    matrix: Sequence[Sequence[FracElement]], columns: Sequence[Sequence[FracElement]], ring: PolyRing,
) -> list[list[tuple[PolyElement, PolyElement]]]:
    """matrix^-1 times each column as adj(A') c' / det(A') over the polynomials, each row of [matrix | columns] cleared
    of its denominators first: numerator/denominator pairs, not cancelled (no gcd is taken)."""
    k = len(matrix)
    cleared = []
    for i, row in enumerate(matrix):
        entries = [*row, *(column[i] for column in columns)]
        scale = rational.lcm_of_denominators(entries, ring)
        cleared.append([value.numer * scale.exquo(value.denom) for value in entries])
    rows, determinant = _adjugate([row[:k] for row in cleared], ring)
    if not determinant:
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    return [
        [(sum((rows[i][j] * cleared[j][k + c] for j in range(k) if rows[i][j]), ring.zero), determinant) for i in range(k)]
        for c in range(len(columns))
    ]


def _adjugate(matrix: Sequence[Sequence[PolyElement]], ring: PolyRing) -> tuple[list[list[PolyElement]], PolyElement]:
    """adj(A) and det(A) of a small square matrix of polynomials by cofactors (each minor once, no division)."""
    k = len(matrix)
    minors: dict[tuple[tuple[int, ...], tuple[int, ...]], PolyElement] = {}

    def minor(rows: tuple[int, ...], cols: tuple[int, ...]) -> PolyElement:
        if not rows:
            return ring.one
        key = (rows, cols)
        if key not in minors:
            first, rest = rows[0], rows[1:]
            total = ring.zero
            for position, col in enumerate(cols):
                if matrix[first][col]:
                    term = matrix[first][col] * minor(rest, cols[:position] + cols[position + 1:])
                    total = total - term if position % 2 else total + term
            minors[key] = total
        return minors[key]

    everything = tuple(range(k))
    determinant = minor(everything, everything)
    adjugate = [
        [
            (-1 if (i + j) % 2 else 1) * minor(everything[:j] + everything[j + 1:], everything[:i] + everything[i + 1:])
            for j in range(k)
        ]
        for i in range(k)
    ]
    return adjugate, determinant


def _solve_reduced_over_one_denominator(reduced: ReducedSolve) -> tuple[list[FracElement], list[FracElement]]:
    """The reduced route with one cancellation per result: the field's elimination cancels after every operation
    (a gcd each: half of the double Atwood machine's derive). The small reduced system is solved by its adjugate
    over the polynomials (rows cleared of their denominators), the dependent accelerations and the residual of the
    dependent rows are sums over one denominator, each result is cancelled once."""
    field = reduced.mass.domain.field
    ring = field.ring
    (independent,) = _adjugate_solve(reduced.reduced_matrix.to_list(), [[row[0] for row in reduced.reduced_rhs.to_list()]], ring)
    n = len(reduced.independent) + len(reduced.dependent)
    pairs: list = [None] * n
    for i, value in zip(reduced.independent, independent):
        pairs[i] = value
    def pair(fraction: FracElement) -> tuple[PolyElement, PolyElement]:
        return fraction.numer, fraction.denom

    map_rows, offsets = reduced.dependent_map.to_list(), reduced.dependent_offset.to_list()
    for i, row, (offset,) in zip(reduced.dependent, map_rows, offsets):
        pairs[i] = rational.sum_of_products([*((pair(a), value) for a, value in zip(row, independent)), (pair(offset),)], ring)
    accelerations = [field.new(*value) for value in pairs]
    # J^T Lambda = M qdd - (b + Q): the m rows of the dependent coordinates determine Lambda
    mass, forcing = reduced.mass.to_list(), reduced.forcing.to_list()
    residual = [
        rational.sum_of_products([*((pair(entry), pair(a)) for entry, a in zip(mass[r], accelerations)), (pair(-forcing[r][0]),)], ring)
        for r in reduced.dependent
    ]
    try:
        inverse = reduced.block_t.inv().to_list()  # J_d^T, free of the coordinates' determinant: a small inverse
    except (DMNonInvertibleMatrixError, ZeroDivisionError):
        raise DerivationError("the constraint block of the dependent coordinates is singular") from None
    multipliers = [field.new(*rational.sum_of_products([(pair(c), value) for c, value in zip(row, residual)], ring)) for row in inverse]
    return accelerations, multipliers


def solve_fraction_free(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[sympy.Expr]:
    """matrix^-1 rhs as adj(matrix) rhs / det(matrix), by fraction-free elimination over the polynomials of its symbols.

    For a small matrix of polynomials: no gcd is taken (the quotients are not in lowest terms); where an entry
    is not a polynomial, the field elimination of solve_linear instead.
    """
    joined = matrix.row_join(rhs)
    generators = _function_generators(joined)
    joined = joined.xreplace(generators) if generators else joined
    whole = DomainMatrix.from_Matrix(joined)
    if whole.domain.is_Field or not whole.domain.is_PolynomialRing:
        return solve_linear(matrix, rhs)
    n = matrix.cols
    adjugate, determinant = whole.extract(list(range(n)), list(range(n))).adj_det()
    if determinant == whole.domain.zero:
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    numerators = (adjugate * whole.extract(list(range(n)), [n])).to_Matrix()  # products in the ring, not expand
    denominator = whole.domain.to_sympy(determinant)
    back = {g: f for f, g in generators.items()}
    return [(numerator / denominator).xreplace(back) for numerator in numerators]


def _solve_schur(mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix) -> list[sympy.Expr]:
    """Accelerations then Lambda_k through the Schur complement of a diagonal M (Cartesian point masses).

    qdd = M^-1 (b + Q + J^T Lambda) in J qdd = -c gives (J M^-1 J^T) Lambda = -c - J M^-1 (b + Q): the m x m
    matrix is cancelled before it is solved, instead of eliminating in the (n + m) x (n + m) system. For the
    Cartesian double pendulum the second bob's accelerations come out in 243 operations instead of 323.
    """
    inverse = sympy.diag(*[1 / mass[i, i] for i in range(mass.rows)])
    weighted = inverse * jacobian.T
    free = inverse * forcing
    # times the product of the distinct masses, J M^-1 J^T and its right side are polynomials: Cramer's rule by
    # the fraction-free adjugate (no gcds; the rigid triangle's 3 x 3 system in the field of rational functions
    # spent minutes in them), lowest terms left to tidy
    scale = sympy.Mul(*dict.fromkeys(mass[i, i] for i in range(mass.rows)))
    schur = (jacobian * weighted * scale).applyfunc(quick_cancel)
    rhs = ((-bias - jacobian * free) * scale).applyfunc(quick_cancel)
    multipliers = sympy.Matrix(solve_fraction_free(schur, rhs))
    return list(free + weighted * multipliers) + list(multipliers)


@dataclass(frozen=True)
class SchurSolution:
    """The Schur route's results on the manifold, as fractions of one field of rational functions (lowest terms)."""

    accelerations: tuple[FracElement, ...]  # qdd_i, as one fraction each
    multipliers: tuple[FracElement, ...]  # Lambda_k
    free: tuple[FracElement, ...]  # (b + Q)_i / M_ii: qdd_i = free_i + sum_k weights[i][k] Lambda_k
    weights: tuple[tuple[FracElement, ...], ...]  # J_ki / M_ii
    constraint_forces: tuple[FracElement, ...]  # sum_k Lambda_k J_ki

    def sums(self, multipliers: Sequence[sympy.Expr], mu: sympy.Symbol | None = None) -> list[sympy.Expr]:
        """free_i + sum_k J_ki Lambda_k / M_ii with the given Lambda_k expressions (mu = 0 first where mu is given)."""
        def text(fraction: FracElement) -> sympy.Expr:
            value = fraction.as_expr()
            return value.subs(mu, 0) if mu is not None else value

        return [
            text(free) + sum((text(weight) * multiplier for weight, multiplier in zip(weights, multipliers) if weight), sympy.Integer(0))
            for free, weights in zip(self.free, self.weights)
        ]


def solve_schur_on_manifold(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    constraints: Sequence[sympy.Expr], state: Sequence[sympy.Symbol],
) -> SchurSolution | None:
    """Accelerations and Lambda_k through the Schur complement of a diagonal M, on the manifold, in one field.

    As _solve_schur, but J M^-1 J^T and its right side are reduced modulo the polynomial constraints before
    the m x m solve (4 (x1**2 + y1**2)/m1 is 4 l1**2/m1 on the manifold), and the results after it, in one
    field of rational functions whose generators are the state first (so the constraints' leading terms are
    state monomials). For the Cartesian double pendulum that takes a fifth of the terms out of its results and
    three quarters of the derive's time. None where an entry is not a rational function of its symbols over the
    rationals (functions of the state or time, floats): then _solve_schur.
    """
    n, m = jacobian.cols, jacobian.rows
    entries = [mass[i, i] for i in range(n)] + list(forcing) + list(jacobian) + list(bias) + list(constraints)
    symbols = set().union(*(entry.free_symbols for entry in entries))
    generators = [q for q in state if q in symbols] + sorted(symbols - set(state), key=lambda symbol: symbol.name)
    try:
        field, values = sfield(entries, *generators)
    except (BasePolynomialError, ValueError, TypeError, NotImplementedError):
        return None
    if not (field.domain.is_ZZ or field.domain.is_QQ):
        return None
    masses, values = values[:n], values[n:]
    forces, values = values[:n], values[n:]
    rows, values = [values[k * n:(k + 1) * n] for k in range(m)], values[m * n:]
    biases, values = values[:m], values[m:]
    divisors = [value.numer for value in values if value.numer]
    inverse = [1 / mass_i for mass_i in masses]
    free = tuple(inverse[i] * forces[i] for i in range(n))
    weights = tuple(tuple(inverse[i] * rows[k][i] for k in range(m)) for i in range(n))
    one, minus = field.one, -field.one

    def combination(terms: Sequence[Sequence[FracElement]]) -> FracElement:
        return rational.linear_combination(terms, field)  # one cancellation per entry, not one per operation

    schur = [[reduce_fraction(combination([(rows[k][i], weights[i][l]) for i in range(n)]), divisors) for l in range(m)] for k in range(m)]
    rhs = [
        reduce_fraction(combination([(minus, biases[k]), *((minus, rows[k][i], free[i]) for i in range(n))]), divisors)
        for k in range(m)
    ]
    if field.domain.is_ZZ and m <= ADJUGATE_MAX_SIZE:
        (pairs,) = _adjugate_solve(schur, [rhs], field.ring)
        solved = [field.new(*pair) for pair in pairs]
    else:
        domain = field.to_domain()
        try:
            matrix = DomainMatrix(schur, (m, m), domain).lu_solve(DomainMatrix([[value] for value in rhs], (m, 1), domain))
        except (DMNonInvertibleMatrixError, ZeroDivisionError):
            raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers") from None
        solved = [row[0] for row in matrix.to_list()]
    multipliers = tuple(reduce_fraction(value, divisors) for value in solved)
    accelerations = tuple(
        reduce_fraction(combination([(one, free[i]), *((weights[i][k], multipliers[k]) for k in range(m))]), divisors)
        for i in range(n)
    )
    forces = tuple(combination([(multipliers[k], rows[k][i]) for k in range(m)]) for i in range(n))
    return SchurSolution(accelerations, multipliers, free, weights, forces)


def _limit_mu(fraction: FracElement, mu: sympy.Symbol) -> FracElement | None:
    """fraction at mu = 0 in its own field, or None where mu is not one of its generators or the limit is singular."""
    field = fraction.field
    if mu not in field.symbols:
        return fraction
    try:
        return fraction.subs(field.gens[field.symbols.index(mu)], 0)
    except ZeroDivisionError:
        return None


def _schur_results(schur: SchurSolution, mu: sympy.Symbol) -> tuple[list[sympy.Expr], list[sympy.Expr]]:
    """Accelerations then Lambda_k, and the same at mu = 0: tidied without converting them into a field again.

    Each acceleration is the shorter of its one fraction and free_i + sum_k J_ki Lambda_k / M_ii (for the
    Cartesian double pendulum the second bob's accelerations are 150 operations that way, 230 as one fraction).
    """
    multipliers = [tidy_fraction(value) for value in schur.multipliers]
    at_zero = [_limit_mu(value, mu) for value in schur.multipliers]
    limit_multipliers = [
        tidy_fraction(limit) if limit is not None else tidy(value.subs(mu, 0)) for limit, value in zip(at_zero, multipliers)
    ]
    accelerations, limit_accelerations = [], []
    for value, total, limit_total in zip(schur.accelerations, schur.sums(multipliers), schur.sums(limit_multipliers, mu)):
        acceleration = shortest([tidy_fraction(value), total])
        accelerations.append(acceleration)
        # the limit takes the same form, so that it is the acceleration at mu = 0 off the manifold too
        limit = _limit_mu(value, mu) if acceleration is not total else None
        limit_accelerations.append(
            limit_total if acceleration is total else tidy_fraction(limit) if limit is not None else tidy(acceleration.subs(mu, 0))
        )
    return accelerations + multipliers, limit_accelerations + limit_multipliers


def term_counts(matrix: sympy.Matrix) -> list[list[int]]:
    """expanded_size of every entry (0 for a zero entry): the weights of explicit_estimate's permanent."""
    return [[0 if matrix[i, j] == 0 else expanded_size(matrix[i, j]) for j in range(matrix.cols)] for i in range(matrix.rows)]


def explicit_estimate(
    mass: sympy.Matrix, forcing: Sequence[sympy.Expr], jacobian: sympy.Matrix, bias: Sequence[sympy.Expr],
    dependent: Sequence[int] | None,
) -> int:
    """Estimated terms of the exact solve: permanent of the term counts of the matrix solved, times its largest right side.

    `dependent`: the columns of a coordinate-free block J_d (the reduced route), or None (the full system).
    Cramer's rule writes every unknown as det(matrix with one column replaced) / det(matrix), whose
    expanded terms the permanent bounds: this is the size the exact solve and its cancellation must build.
    """
    forcing = sympy.Matrix(list(forcing))
    bias = sympy.Matrix(list(bias)) if len(bias) else sympy.zeros(0, 1)
    if dependent is not None and jacobian.rows:
        reduced = reduced_solve(mass, forcing, jacobian, bias, dependent)
        matrix, rhs = reduced.matrix, reduced.rhs
    elif jacobian.rows:
        matrix, rhs = augmented_matrix(mass, jacobian), sympy.Matrix.vstack(forcing, -bias)
    else:
        matrix, rhs = mass, forcing
    largest = max((expanded_size(entry) for entry in rhs if entry != 0), default=1)
    return permanent_size(term_counts(matrix)) * largest


def _dependent_columns(manifold: Manifold, kin: Kinematics) -> tuple[int, ...] | None:
    """The columns of J_d where the manifold eliminated the dependent velocities (a coordinate-free block), else None."""
    if not manifold.dependent_velocities:
        return None
    return tuple(i for i, q in enumerate(kin.q) if q not in manifold.independent)


def implicit_reason(derivation: Derivation) -> str:
    """Why a derivation is in the mass-matrix form: the estimate above its bound, or a request."""
    system = derivation.system
    kin = Kinematics.of(system)
    manifold = Manifold(derivation.independent, dict(derivation.dependent_velocities), {}, ())
    dependent = _dependent_columns(manifold, kin)
    estimate = explicit_estimate(
        derivation.mass_matrix, derivation.forcing, derivation.constraint_jacobian, derivation.constraint_bias, dependent,
    )
    route = "the reduced equations" if dependent is not None else "the linear system"
    if estimate > EXPLICIT_MAX_TERMS:
        return f"the exact solve of {route} is estimated at {estimate:,} terms > {EXPLICIT_MAX_TERMS:,}"
    return f"the exact solve of {route} is estimated at {estimate:,} terms; mass-matrix form requested"


def solve_exactly(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    dependent: Sequence[int] | None, route: str = "auto",
) -> list[sympy.Expr]:
    """Accelerations then Lambda_k: by the reduced route where `dependent` is given, by the Schur complement of a
    diagonal M with several constraints, else the whole system.

    route="full" always solves the whole augmented system (the reference the other routes are tested against).
    """
    if route == "full" or not jacobian.rows:
        return _solve_augmented(mass, forcing, jacobian, bias)
    if dependent is not None:
        return _solve_reduced(reduced_solve(mass, forcing, jacobian, bias, dependent))
    if jacobian.rows >= 2 and mass.is_diagonal():
        return _solve_schur(mass, forcing, jacobian, bias)
    return _solve_augmented(mass, forcing, jacobian, bias)


def _vanishes(matrix: sympy.Matrix) -> bool:
    """Whether every entry is identically zero (expand first: cancel only where expand is not enough)."""
    return all(sympy.expand(entry) == 0 or sympy.cancel(entry) == 0 for entry in matrix)


def _mass_and_jacobian(system: System, momenta0: Sequence[sympy.Expr]) -> tuple[sympy.Matrix, sympy.Matrix]:
    """The mass matrix d2 L0/dqdot_i dqdot_j and the constraint Jacobian df_k/dq_i."""
    q = system.coordinates
    n, m = len(q), len(system.constraints)
    jacobian = derivative_matrix(system.constraints, q) if m else sympy.zeros(0, n)
    return velocity_hessian(momenta0, system.velocities), jacobian


def check_system(system: System) -> None:
    """The solvability checks derive() starts with, without deriving (for `holocon check`)."""
    check_solvable(system, *_mass_and_jacobian(system, velocity_derivatives(system.lagrangian0, system.velocities)))


def derive(system: System, mu: float | None = None, explicit: bool | None = None) -> Derivation:
    """Derive equations of motion, accelerations, multipliers, momenta and the mu -> 0 limit.

    explicit=None solves for the accelerations exactly where explicit_estimate is at most EXPLICIT_MAX_TERMS
    and gives the mass-matrix form above; True or False forces one or the other.
    """
    system = as_system(system)
    kin = Kinematics.of(system)
    mu_symbol = system.mu
    t = kin.time
    n, m = len(kin.q), len(system.constraints)
    grow = sympy.exp(mu_symbol * t)
    momenta0 = velocity_derivatives(system.lagrangian0, kin.qd)
    mass0, jacobian = _mass_and_jacobian(system, momenta0)
    check_solvable(system, mass0, jacobian)
    # c_k = d/dt(J_k qd + df_k/dt) at qdd = 0, from the small Jacobian entries rather than f_k itself
    bias = sympy.Matrix([
        sum((kin.d_dt_at_rest(jacobian[k, i]) * kin.qd[i] for i in range(n) if jacobian[k, i] != 0), kin.d_dt_at_rest(sympy.diff(f, t)))
        for k, f in enumerate(system.constraints)
    ]) if m else sympy.zeros(0, 1)
    manifold = choose_manifold(system, kin, jacobian)
    dependent = _dependent_columns(manifold, kin)

    natural_e = euler_lagrange(system, kin, sympy.Integer(0), momenta0)
    equations_e = tuple(sympy.expand(e + mu_symbol * momentum0) for e, momentum0 in zip(natural_e, momenta0))
    forcing, natural_forcing = _forcing(system, kin, equations_e), _forcing(system, kin, natural_e)
    # The paper's claim, checked on the linear system itself: J and c do not involve mu and the solution
    # is unique (check_solvable), so M and b + Q agreeing at mu = 0 with those of L0 alone means the
    # accelerations and multipliers agree, in either form, without solving twice. M (mass0) is the same
    # Hessian of L0 for both: it agrees when mu does not occur in it.
    agrees = _vanishes(mass0.subs(mu_symbol, 0) - mass0) and _vanishes(forcing.subs(mu_symbol, 0) - natural_forcing)

    multiplier_symbols = tuple(sympy.Symbol(name, real=True) for name in system.multiplier_names)
    constraint_bias = tuple(sympy.expand(entry) for entry in bias)  # a polynomial in the velocities
    # estimated on the stored (expanded) bias, as implicit_reason estimates it again
    within_bound = explicit is not False and explicit_estimate(mass0, forcing, jacobian, constraint_bias, dependent) <= EXPLICIT_MAX_TERMS
    if explicit is None:
        explicit = within_bound
    if explicit:
        # the manifold route cancels in the field as it goes: only within the bound (forced above it, the gcds of
        # the rigid triangle's 3 x 3 solve ran for minutes; the fraction-free _solve_schur keeps them out)
        schur = (
            solve_schur_on_manifold(mass0, forcing, jacobian, bias, manifold.polynomial_constraints, manifold.state)
            if within_bound and dependent is None and m >= 2 and mass0.is_diagonal() else None
        )
        if schur is None:
            solved = [manifold.apply(value, kin.q) for value in solve_exactly(mass0, forcing, jacobian, bias, dependent)]
            limits = [tidy(value.subs(mu_symbol, 0)) for value in solved]
            scaled_forces = [
                tidy(sum((solved[n + k] * jacobian[k, i] for k in range(m)), sympy.Integer(0))) for i in range(n)
            ]
        else:
            solved, limits = _schur_results(schur, mu_symbol)
            scaled_forces = [  # as with the accelerations: the one fraction, or the sum that holds the Lambda_k whole
                shortest([tidy_fraction(force), sum((solved[n + k] * jacobian[k, i] for k in range(m)), sympy.Integer(0))])
                for i, force in enumerate(schur.constraint_forces)
            ]
        accelerations, multipliers = tuple(solved[:n]), tuple(grow * value for value in solved[n:])
        constraint_forces = tuple(grow * force for force in scaled_forces)
        limit_accelerations, limit_multipliers = tuple(limits[:n]), tuple(limits[n:])
    else:
        accelerations = multipliers = constraint_forces = limit_accelerations = limit_multipliers = ()

    lagrangian = system.lagrangian0 * grow
    equations = tuple(
        Equation(
            q,
            grow * equations_e[i],
            grow * system.forces[i] + sum((lam * jacobian[k, i] for k, lam in enumerate(multiplier_symbols)), sympy.Integer(0)),
        )
        for i, q in enumerate(kin.q)
    )
    momenta = tuple(grow * sympy.factor_terms(momentum0) for momentum0 in momenta0)
    derivation = Derivation(
        system=system,
        mu=mu_symbol,
        lagrangian=lagrangian,
        multiplier_symbols=multiplier_symbols,
        equations=equations,
        accelerations=accelerations,
        multipliers=multipliers,
        constraint_forces=constraint_forces,
        momenta=momenta,
        independent=manifold.independent,
        dependent_velocities=frozen_mapping(manifold.dependent_velocities),
        mass_matrix=mass0,
        constraint_jacobian=jacobian,
        mu_zero=MuZero(limit_accelerations, limit_multipliers, agrees),
        form="explicit" if explicit else "mass_matrix",
        forcing=tuple(forcing),
        constraint_bias=constraint_bias,
    )
    return with_mu(derivation, mu) if mu is not None else derivation


def with_mu(derivation: Derivation, mu: float) -> Derivation:
    """The derivation with the number `mu` substituted for the symbol mu (the mu -> 0 part is kept)."""
    if not isinstance(mu, (int, float)) or mu != mu or mu in (float("inf"), float("-inf")):
        raise DerivationError(f"mu must be a finite number, got {mu!r}")
    symbol = derivation.system.mu
    value = exact_number(mu)

    def put(expr: sympy.Expr) -> sympy.Expr:
        return expr.subs(symbol, value)

    return Derivation(
        system=derivation.system,
        mu=value,
        lagrangian=put(derivation.lagrangian),
        multiplier_symbols=derivation.multiplier_symbols,
        equations=tuple(Equation(e.coordinate, put(e.lhs), put(e.rhs)) for e in derivation.equations),
        accelerations=tuple(put(a) for a in derivation.accelerations),
        multipliers=tuple(put(lam) for lam in derivation.multipliers),
        constraint_forces=tuple(put(f) for f in derivation.constraint_forces),
        momenta=tuple(put(p) for p in derivation.momenta),
        independent=derivation.independent,
        dependent_velocities=derivation.dependent_velocities,
        mass_matrix=derivation.mass_matrix,
        constraint_jacobian=derivation.constraint_jacobian,
        mu_zero=derivation.mu_zero,
        canonical=derivation.canonical,
        form=derivation.form,
        forcing=tuple(put(f) for f in derivation.forcing),
        constraint_bias=derivation.constraint_bias,
    )
