"""Euler-Lagrange equations with multipliers (the paper's equation 2), solved on the constraint manifold.

With L = L0 exp(mu t) the equations d/dt(dL/dqdot_i) - dL/dq_i = exp(mu t) Q_i + sum_k lambda_k df_k/dq_i
divide by exp(mu t) into E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i = Q_i + sum_k Lambda_k J_ki
with Lambda_k = lambda_k exp(-mu t) (the paper's equations 4-6). E is linear in the accelerations,
E = M qdd - b, and the constraints differentiated twice give J qdd + c = 0, so

    [ M  -J^T ] [ qdd    ]   [ b + Q ]
    [ J   0   ] [ Lambda ] = [  -c   ]

is solved once, symbolically, and the results are rewritten on the constraint manifold.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Sequence
from dataclasses import dataclass

import sympy
from sympy.polys.matrices import DomainMatrix

from holocon.calculus import total_derivative
from holocon.errors import DerivationError, SystemFileError
from holocon.model import Derivation, Equation, MuZero, System, frozen_mapping

CANCEL_MAX_OPS = 4000  # above this, results are kept as solved (cancel itself gets slow)
SIMPLIFY_MAX_OPS = 80  # sympy.simplify only on small expressions: its cost explodes with size
MAX_DEPENDENT_CHOICES = 200  # coordinate subsets tried when choosing the dependent coordinates


@dataclass(frozen=True)
class _Kinematics:
    """The state symbols of a system and the total time derivative along its motion."""

    time: sympy.Symbol
    q: tuple[sympy.Symbol, ...]
    qd: tuple[sympy.Symbol, ...]
    qdd: tuple[sympy.Symbol, ...]

    def d_dt(self, expr: sympy.Expr) -> sympy.Expr:
        return total_derivative(expr, self.time, self.q, self.qd, self.qdd)

    @classmethod
    def of(cls, system: System) -> _Kinematics:
        return cls(system.time, system.coordinates, system.velocities, system.accelerations)


@dataclass(frozen=True)
class Manifold:
    """How results are rewritten on the constraint manifold."""

    independent: tuple[sympy.Symbol, ...]
    dependent_velocities: dict[sympy.Symbol, sympy.Expr]
    dependent_coordinates: dict[sympy.Symbol, sympy.Expr]
    polynomial_constraints: tuple[sympy.Expr, ...]

    def apply(self, expr: sympy.Expr, coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
        """Substitute eliminated velocities and coordinates, reduce modulo the constraints, tidy."""
        if self.dependent_velocities:
            expr = expr.xreplace(self.dependent_velocities)
        if self.dependent_coordinates:
            expr = expr.xreplace(self.dependent_coordinates)
        expr = tidy(expr)
        if self.polynomial_constraints:
            expr = _reduce_modulo(expr, self.polynomial_constraints, coordinates)
        return expr


def tidy(expr: sympy.Expr) -> sympy.Expr:
    """A bounded-effort simplification: the shortest of a few cheap rewritings."""
    expr = sympy.sympify(expr)
    if expr.is_Atom:
        return expr
    ops = sympy.count_ops(expr)
    if ops > CANCEL_MAX_OPS:
        return expr
    candidates = [expr]
    cancelled = sympy.cancel(expr)
    candidates += [cancelled, sympy.factor_terms(cancelled)]
    if sympy.count_ops(cancelled) <= SIMPLIFY_MAX_OPS:
        candidates.append(sympy.simplify(cancelled))
    return min(candidates, key=_size)


def _size(expr: sympy.Expr) -> tuple[int, int]:
    return (sympy.count_ops(expr), len(str(expr)))


def _reduce_modulo(expr: sympy.Expr, constraints: Sequence[sympy.Expr], coordinates: Sequence[sympy.Symbol]) -> sympy.Expr:
    """Rewrite numerator and denominator modulo polynomial constraints, keeping what is shorter."""
    numerator, denominator = sympy.fraction(sympy.together(expr))
    try:
        parts = []
        for part in (numerator, denominator):
            reduced = sympy.reduced(sympy.expand(part), list(constraints), *coordinates)[1]
            parts.append(reduced if _size(reduced) < _size(part) else part)
    except (sympy.PolynomialError, sympy.polys.polyerrors.PolificationFailed, ValueError, TypeError):
        return expr
    if parts[0] is numerator and parts[1] is denominator:
        return expr
    return min([expr, tidy(parts[0] / parts[1])], key=_size)


def _generic_point(symbols: set[sympy.Symbol], seed: int = 20261213) -> dict[sympy.Symbol, sympy.Rational]:
    """A deterministic pseudo-random rational point, for generic rank tests."""
    rng = random.Random(seed)
    return {symbol: sympy.Rational(rng.randint(11, 97), rng.randint(7, 31)) for symbol in sorted(symbols, key=str)}


def _generic_rank(matrix: sympy.Matrix) -> int:
    if matrix.rows == 0 or matrix.cols == 0:
        return 0
    point = _generic_point(matrix.free_symbols)
    return matrix.xreplace(point).evalf(30).rank(iszerofunc=lambda value: abs(value) < 1e-20)


def _check_solvable(system: System, mass: sympy.Matrix, jacobian: sympy.Matrix) -> None:
    """Name the redundant constraints or the coordinate that makes the equations singular."""
    m = jacobian.rows
    if m and _generic_rank(jacobian) < m:
        for k in range(m):
            rows = [row for row in range(m) if row != k]
            if _generic_rank(jacobian.extract(rows, list(range(jacobian.cols)))) == _generic_rank(jacobian):
                raise SystemFileError(
                    f"constraint {k + 1} is redundant or contradicts the others (the constraint Jacobian has rank"
                    f" {_generic_rank(jacobian)} < {m})",
                    system.position(f"constraints.{k}"),
                    "remove the constraint or fix it so that each one removes a degree of freedom",
                )
    augmented = sympy.BlockMatrix([[mass, -jacobian.T], [jacobian, sympy.zeros(m, m)]]).as_explicit() if m else mass
    if _generic_rank(augmented) < augmented.rows:
        for index, q in enumerate(system.coordinates):
            if all(value == 0 for value in mass.row(index)) and all(value == 0 for value in jacobian.col(index)):
                raise SystemFileError(
                    f"the mass matrix is singular: the velocity of '{q.name}' appears in no kinetic term and no constraint fixes '{q.name}'",
                    system.position(f"coordinates.{index}"),
                    f"give '{q.name}' a kinetic term, add a constraint for it, or remove it",
                )
        raise SystemFileError(
            "the equations of motion are singular: the mass matrix is not invertible on the constraint manifold",
            system.position("kinetic") or system.position("lagrangian"),
            "check the kinetic energy: every coordinate needs inertia or a constraint",
        )


def _choose_manifold(system: System, kin: _Kinematics, jacobian: sympy.Matrix) -> Manifold:
    """Pick the dependent coordinates and the substitutions that write results on the manifold."""
    n, m = len(kin.q), jacobian.rows
    if m == 0:
        return Manifold(kin.q, {}, {}, ())
    columns = list(range(n))
    chosen: tuple[int, ...] | None = None
    eliminate = False
    if system.independent is not None:
        chosen = tuple(i for i in columns if kin.q[i] not in system.independent)
        block = jacobian.extract(list(range(m)), list(chosen))
        if _generic_rank(block) < m:
            raise SystemFileError(
                "the constraints cannot be solved for the coordinates left out of 'independent'",
                system.position("independent"),
                "choose independent coordinates whose complement the constraints determine",
            )
        eliminate = True
    else:
        generic: tuple[int, ...] | None = None
        for tried, subset in enumerate(itertools.combinations(columns, m)):
            if tried >= MAX_DEPENDENT_CHOICES:
                break
            block = jacobian.extract(list(range(m)), list(subset))
            if _generic_rank(block) < m:
                continue
            generic = generic or subset
            if not sympy.simplify(block.det()).has(*kin.q):
                chosen, eliminate = subset, True
                break
        chosen = chosen or generic
        if chosen is None:
            chosen = tuple(columns[:m])
    dependent = [kin.q[i] for i in chosen]
    independent = tuple(q for q in kin.q if q not in dependent)
    velocities: dict[sympy.Symbol, sympy.Expr] = {}
    coordinates: dict[sympy.Symbol, sympy.Expr] = {}
    if eliminate:
        velocity_constraints = [kin.d_dt(f) for f in system.constraints]
        dependent_qd = [kin.qd[i] for i in chosen]
        solution = sympy.solve(velocity_constraints, dependent_qd, dict=True)
        if solution:
            velocities = {symbol: tidy(value) for symbol, value in solution[0].items()}
        block = jacobian.extract(list(range(m)), list(chosen))
        if not block.has(*kin.q):  # linear in the dependent coordinates: a unique, exact elimination
            position_solution = sympy.solve(list(system.constraints), dependent, dict=True)
            if len(position_solution) == 1:
                coordinates = {symbol: tidy(value) for symbol, value in position_solution[0].items()}
    remaining = () if coordinates else system.constraints
    polynomial = tuple(f for f in remaining if f.is_polynomial(*kin.q) and not f.has(kin.time))
    return Manifold(independent, velocities, coordinates, polynomial)


def _euler_lagrange(system: System, kin: _Kinematics, mu: sympy.Expr) -> tuple[sympy.Expr, ...]:
    """E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i, i.e. the paper's (5)-(6) over exp(mu t)."""
    lagrangian0 = system.lagrangian0
    result = []
    for q, qd in zip(kin.q, kin.qd):
        momentum0 = sympy.diff(lagrangian0, qd)
        result.append(sympy.expand(kin.d_dt(momentum0) + mu * momentum0 - sympy.diff(lagrangian0, q)))
    return tuple(result)


def _solve_linear(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[sympy.Expr]:
    """Exact solution of matrix * x = rhs over the rational functions of its symbols (cancelled)."""
    augmented = DomainMatrix.from_Matrix(matrix.row_join(rhs)).to_field()
    reduced, pivots = augmented.rref()
    if len(pivots) < matrix.cols or (pivots and pivots[-1] >= matrix.cols):
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    return list(reduced.to_Matrix()[:, -1])


def _solve_augmented(
    system: System, kin: _Kinematics, equations_e: Sequence[sympy.Expr], jacobian: sympy.Matrix, bias: sympy.Matrix
) -> list[sympy.Expr]:
    """Accelerations then scaled multipliers Lambda_k, as exact rational functions."""
    n, m = len(kin.q), jacobian.rows
    accel_zero = {qdd: 0 for qdd in kin.qdd}
    mass = sympy.Matrix(n, n, lambda i, j: sympy.diff(equations_e[i], kin.qdd[j]))
    forcing = sympy.Matrix([-e.xreplace(accel_zero) + force for e, force in zip(equations_e, system.forces)])
    if m:
        matrix = sympy.BlockMatrix([[mass, -jacobian.T], [jacobian, sympy.zeros(m, m)]]).as_explicit()
        rhs = sympy.Matrix.vstack(forcing, -bias)
    else:
        matrix, rhs = mass, forcing
    return _solve_linear(matrix, rhs)


def derive(system: System, mu: float | None = None) -> Derivation:
    """Derive equations of motion, accelerations, multipliers, momenta and the mu -> 0 limit."""
    kin = _Kinematics.of(system)
    mu_symbol = system.mu
    t = kin.time
    n, m = len(kin.q), len(system.constraints)
    grow = sympy.exp(mu_symbol * t)
    jacobian = sympy.Matrix(m, n, lambda k, i: sympy.diff(system.constraints[k], kin.q[i])) if m else sympy.zeros(0, n)
    accel_zero = {qdd: 0 for qdd in kin.qdd}
    bias = sympy.Matrix([kin.d_dt(kin.d_dt(f)).xreplace(accel_zero) for f in system.constraints]) if m else sympy.zeros(0, 1)
    mass0 = sympy.Matrix(n, n, lambda i, j: sympy.diff(system.lagrangian0, kin.qd[i], kin.qd[j]))
    _check_solvable(system, mass0, jacobian)
    manifold = _choose_manifold(system, kin, jacobian)

    equations_e = _euler_lagrange(system, kin, mu_symbol)
    raw = _solve_augmented(system, kin, equations_e, jacobian, bias)
    natural = _solve_augmented(system, kin, _euler_lagrange(system, kin, sympy.Integer(0)), jacobian, bias)
    # The paper's claim, checked exactly before any rewriting: the mu -> 0 limit is the natural result.
    agrees = all(sympy.cancel(value.subs(mu_symbol, 0) - plain) == 0 for value, plain in zip(raw, natural))
    solved = [manifold.apply(value, kin.q) for value in raw]
    accelerations, scaled_multipliers = tuple(solved[:n]), tuple(solved[n:])

    multiplier_symbols = tuple(sympy.Symbol(name, real=True) for name in system.multiplier_names)
    lagrangian = system.lagrangian0 * grow
    multipliers = tuple(grow * value for value in scaled_multipliers)
    equations = tuple(
        Equation(
            q,
            grow * equations_e[i],
            grow * system.forces[i] + sum((lam * jacobian[k, i] for k, lam in enumerate(multiplier_symbols)), sympy.Integer(0)),
        )
        for i, q in enumerate(kin.q)
    )
    constraint_forces = tuple(
        grow * tidy(sum((scaled_multipliers[k] * jacobian[k, i] for k in range(m)), sympy.Integer(0)))
        for i in range(n)
    )
    momenta = tuple(grow * sympy.factor_terms(sympy.diff(system.lagrangian0, qd)) for qd in kin.qd)

    limit_accelerations = tuple(tidy(a.subs(mu_symbol, 0)) for a in accelerations)
    limit_multipliers = tuple(tidy(lam.subs(mu_symbol, 0)) for lam in multipliers)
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
    )
    return with_mu(derivation, mu) if mu is not None else derivation


def with_mu(derivation: Derivation, mu: float) -> Derivation:
    """The derivation with the number `mu` substituted for the symbol mu (the mu -> 0 part is kept)."""
    if not isinstance(mu, (int, float)) or mu != mu or mu in (float("inf"), float("-inf")):
        raise DerivationError(f"mu must be a finite number, got {mu!r}")
    symbol = derivation.system.mu
    value = sympy.Rational(repr(float(mu))) if mu != int(mu) else sympy.Integer(int(mu))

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
    )
