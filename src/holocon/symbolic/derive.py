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

The steps live in their own modules: kinematics (state symbols, d/dt, the Lagrangian's derivatives), rank
(generic ranks), solvability (check_solvable), manifold (dependent coordinates, writing results on the
manifold), linear (exact linear solves) and routes (the reduced, Schur and full routes, explicit_estimate).
This module assembles the Derivation; the names other modules import from it are re-exported here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import sympy
from sympy.polys.fields import FracElement

from holocon.budget import Budgets, Pool, Profile, cpu_limit, timed
from holocon.errors import DerivationError
from holocon.io.expr import exact_number
from holocon.io.load import as_system
from holocon.model import Derivation, Equation, MuZero, System, frozen_mapping
from holocon.symbolic.abbreviate import with_abbreviations
from holocon.symbolic.calculus import at_value, derivative_matrix, operation_count, second_derivative_at_rest
from holocon.symbolic.kinematics import (  # noqa: F401  (re-exported)
    Kinematics,
    Reduction,
    energy_function,
    euler_lagrange,
    lagrange_expressions,
    reduce_to_independent,
    velocity_derivatives,
    velocity_hessian,
)
from holocon.symbolic.linear import augmented_matrix, solve_linear, solve_linear_columns  # noqa: F401  (re-exported)
from holocon.symbolic.manifold import Manifold, choose_manifold, dependent_columns
from holocon.symbolic.rank import GenericValues, generic_point, generic_rank  # noqa: F401  (re-exported)
from holocon.symbolic.routes import (  # noqa: F401  (re-exported)
    ReducedSolve,
    SchurSolution,
    explicit_estimate,
    reduced_solve,
    schur_plain,
    schur_results,
    solve_exactly,
    solve_schur_on_manifold,
    solved_fractions_in_order,
    solved_in_order,
    term_counts,
)
from holocon.symbolic.simplify import known_fraction, reduced_lagrangian, shortest, tidy, tidy_fraction
from holocon.symbolic.solvability import check_solvable

# The estimated terms of the exact solve (explicit_estimate) above which derive stops at the mass-matrix
# form unless explicit=True: the shipped systems estimate at most ~10,000 (the Cartesian double pendulum
# 8,064); the 3-link Cartesian chain, whose exact solve took minutes, 580,608; the rigid triangle 3,265,920.
EXPLICIT_MAX_TERMS = 50_000

# The explicit accelerations and multipliers, as solved and written on the manifold, are given only while their
# operation count is at most this many times that of the linear system they solve (M, J, forcing and bias):
# beyond it the solved form says the same as the linear system in far more text (benchmarks/README.md has the
# ratios of the shipped systems), and its simplification and printing cost more than the solve.
EXPLICIT_MAX_RATIO = 40

T = TypeVar("T")


def _forcing(system: System, kin: Kinematics, equations_e: Sequence[sympy.Expr]) -> sympy.Matrix:
    """The forcing b + Q of E = M qdd - b, so that M qdd - J^T Lambda = b + Q.

    M itself is the Hessian of L0 in the velocities (dE_i/dqdd_j = d2 L0/dqdot_i dqdot_j), computed once.
    """
    accel_zero = {qdd: 0 for qdd in kin.qdd}
    return sympy.Matrix([-e.xreplace(accel_zero) + force for e, force in zip(equations_e, system.forces)])


def implicit_reason(derivation: Derivation) -> str:
    """Why a derivation is in the mass-matrix form: the estimate above its bound, or a request."""
    route = "the reduced equations" if derivation.dependent_velocities else "the linear system"
    estimate = derivation.explicit_terms
    if estimate is None:  # a record built outside derive()
        kin = Kinematics.of(derivation.system)
        manifold = Manifold(derivation.independent, dict(derivation.dependent_velocities), {}, ())
        estimate = explicit_estimate(
            derivation.mass_matrix, derivation.forcing, derivation.constraint_jacobian, derivation.constraint_bias,
            dependent_columns(manifold, kin),
        )
    if derivation.explicit_operations is not None:
        return (
            f"the exact solve of {route} gives accelerations and multipliers of at least {derivation.explicit_operations:,} operations,"
            f" more than {EXPLICIT_MAX_RATIO} x the {linear_operations(derivation):,} of the linear system"
        )
    if derivation.solve_budget is not None:
        return (
            f"the exact solve of {route} (estimated at {estimate:,} terms) ran past its budget of {derivation.solve_budget:g} s"
            " of CPU time"
        )
    if estimate > EXPLICIT_MAX_TERMS:
        return f"the exact solve of {route} is estimated at {estimate:,} terms > {EXPLICIT_MAX_TERMS:,}"
    return f"the exact solve of {route} is estimated at {estimate:,} terms; mass-matrix form requested"


def linear_operations(derivation: Derivation) -> int:
    """The operation count of the mass-matrix form: M, J, forcing and bias."""
    return _operations(derivation.mass_matrix, derivation.constraint_jacobian, derivation.forcing, derivation.constraint_bias)


def _operations(*parts: Sequence[sympy.Expr] | sympy.Matrix) -> int:
    return sum(operation_count(entry) for part in parts for entry in part)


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


def derive(
    system: System, mu: float | None = None, explicit: bool | None = None, budgets: Budgets | None = None,
    profile: Profile | None = None,
) -> Derivation:
    """Derive equations of motion, accelerations, multipliers, momenta and the mu -> 0 limit.

    explicit=None solves for the accelerations exactly where explicit_estimate is at most EXPLICIT_MAX_TERMS and
    the solve finishes within budgets.solve CPU seconds, and gives the mass-matrix form otherwise; True forces the
    exact solve (no budget), False the mass-matrix form. The simplifications of the results share budgets.simplify
    CPU seconds; past it the remaining results are kept as solved (correct, longer). `profile` collects the
    seconds of each step.
    """
    budgets = Budgets() if budgets is None else budgets
    pool = Pool(budgets.simplify)
    system = as_system(system)
    with timed(profile, "equations"):  # the Lagrangian's shortest form, which every later step starts from
        system = _simplified(pool, lambda: _with_reduced_lagrangian(system), lambda: system)
    with timed(profile, "equations"):
        kin = Kinematics.of(system)
        momenta0 = velocity_derivatives(system.lagrangian0, kin.qd)
        mass0, jacobian = _mass_and_jacobian(system, momenta0)
    with timed(profile, "solvability checks"):
        check_solvable(system, mass0, jacobian)
    with timed(profile, "equations"):
        bias = _constraint_bias(system, kin, jacobian)
    with timed(profile, "manifold"):
        manifold = choose_manifold(system, kin, jacobian)
        dependent = dependent_columns(manifold, kin)
    with timed(profile, "equations"):
        equations_e, forcing, agrees = _equations_over_growth(system, kin, momenta0, mass0)
        linear = _Linear(mass0, forcing, jacobian, bias, tuple(sympy.expand(entry) for entry in bias), manifold, dependent)
        multiplier_symbols = tuple(sympy.Symbol(name, real=True) for name in system.multiplier_names)
    with timed(profile, "size estimate"):
        # estimated on the stored (expanded) bias, as implicit_reason estimates it again; the reduced route's first
        # half is built once, for the estimate and the solve
        if explicit is not False and dependent is not None and jacobian.rows:
            linear = dataclasses.replace(linear, reduced=reduced_solve(mass0, forcing, jacobian, sympy.Matrix(linear.constraint_bias), dependent))
        # measured even where the mass-matrix form is requested: its note gives the estimate
        estimate = explicit_estimate(mass0, forcing, jacobian, linear.constraint_bias, dependent, linear.reduced)
        within_bound = explicit is not False and estimate <= EXPLICIT_MAX_TERMS
    forced = explicit is True
    if explicit is None:
        explicit = within_bound
    solution, ran_past, too_long = _Solution(), None, None
    if explicit:
        limit = None if forced else EXPLICIT_MAX_RATIO * _linear_size(linear)
        solved = _explicit_solution(system, kin, linear, within_bound, None if forced else budgets.solve, pool, profile, limit)
        if solved is None:  # the solve ran past its budget: the mass-matrix form, with the note saying so
            explicit, ran_past = False, budgets.solve
        elif isinstance(solved, int):  # the solved form is far longer than the linear system
            explicit, too_long = False, solved
        else:
            solution = solved
    derivation = _assemble(system, kin, linear, equations_e, multiplier_symbols, momenta0, solution, agrees, explicit, ran_past)
    derivation = dataclasses.replace(derivation, explicit_operations=too_long, explicit_terms=estimate)
    with timed(profile, "simplify"):
        derivation = _abbreviated(derivation, pool)
    if profile is not None and pool.exhausted:
        profile.notes.append(f"the simplifications ran past their budget of {budgets.simplify:g} s: later results are kept as solved")
    if profile is not None and ran_past is not None:
        profile.notes.append(f"the exact solve ran past its budget of {ran_past:g} s: mass-matrix form")
    return with_mu(derivation, mu) if mu is not None else derivation


def _abbreviated(derivation: Derivation, pool: Pool) -> Derivation:
    """with_abbreviations within what is left of the simplify budget; the derivation as it is where that runs out."""
    left = pool.left()
    if left == 0:
        return derivation
    with cpu_limit(left) as spent:
        abbreviated = with_abbreviations(derivation)
    pool.used += spent.used
    if not spent.finished:
        pool.exhausted = True
        return derivation
    return abbreviated


def _with_reduced_lagrangian(system: System) -> System:
    """The system with T, V (or L0) in their shortest trigonometric form (reduced_lagrangian), as derive uses them."""
    velocities = system.velocities
    if system.kinetic is None:
        return dataclasses.replace(system, lagrangian0=reduced_lagrangian(system.lagrangian0, velocities))
    kinetic = reduced_lagrangian(system.kinetic, velocities)
    potential = None if system.potential is None else reduced_lagrangian(system.potential, velocities)
    if kinetic is system.kinetic and potential is system.potential:
        return system
    return dataclasses.replace(system, kinetic=kinetic, potential=potential, lagrangian0=kinetic - (potential or 0))


def _simplified(pool: Pool, simplify: Callable[[], T], fallback: Callable[[], T]) -> T:
    """simplify() within what is left of the pool, else fallback() (the correct result as solved, cheap)."""
    left = pool.left()
    if left == 0:  # spent by the simplifications before: this one is cut too
        pool.exhausted = True
        return fallback()
    with cpu_limit(left) as spent:
        value = simplify()
    pool.used += spent.used
    if not spent.finished:
        pool.exhausted = True
        return fallback()
    return value


@dataclass(frozen=True)
class _Linear:
    """The linear system M qdd - J^T Lambda = b + Q, J qdd = -c, and how its results go onto the manifold."""

    mass: sympy.Matrix  # M, the Hessian of L0 in the velocities
    forcing: sympy.Matrix  # b + Q, mu symbolic
    jacobian: sympy.Matrix  # J
    bias: sympy.Matrix  # c as formed
    constraint_bias: tuple[sympy.Expr, ...]  # c expanded (a polynomial in the velocities): what the derivation stores
    manifold: Manifold
    dependent: tuple[int, ...] | None  # the columns of a coordinate-free block J_d (the reduced route), or None
    reduced: ReducedSolve | None = None  # the reduced route's equations, where it is taken


@dataclass(frozen=True)
class _Solution:
    """The explicit results, exp(mu t) included where they carry it; all empty in the mass-matrix form."""

    accelerations: tuple[sympy.Expr, ...] = ()
    multipliers: tuple[sympy.Expr, ...] = ()  # lambda_k
    constraint_forces: tuple[sympy.Expr, ...] = ()  # sum_k lambda_k df_k/dq_i
    limit_accelerations: tuple[sympy.Expr, ...] = ()  # at mu = 0
    limit_multipliers: tuple[sympy.Expr, ...] = ()


def _constraint_bias(system: System, kin: Kinematics, jacobian: sympy.Matrix) -> sympy.Matrix:
    """c_k = d^2 f_k/dt^2 at qdd = 0: carried up f_k's tree (second_derivative_at_rest), else d/dt(J_k qd + df_k/dt).

    sympy.diff of the Jacobian entries asks the assumptions system about every power of every node (most of the
    rotating ellipse's equations step). Both give one polynomial in the velocities (the derivation stores it
    expanded), and the solve converts c into its field: the results are the same.
    """
    n, t = len(kin.q), kin.time
    if not system.constraints:
        return sympy.zeros(0, 1)
    rows = []
    for k, f in enumerate(system.constraints):
        carried = second_derivative_at_rest(f, t, kin.q, kin.qd)
        rows.append(carried if carried is not None else sum(
            (kin.d_dt_at_rest(jacobian[k, i]) * kin.qd[i] for i in range(n) if jacobian[k, i] != 0), kin.d_dt_at_rest(sympy.diff(f, t)),
        ))
    return sympy.Matrix(rows)


def _equations_over_growth(
    system: System, kin: Kinematics, momenta0: Sequence[sympy.Expr], mass0: sympy.Matrix,
) -> tuple[tuple[sympy.Expr, ...], sympy.Matrix, bool]:
    """E_i (the equations over exp(mu t), expanded), the forcing b + Q, and whether mu = 0 agrees with L0 alone.

    The paper's claim, checked on the linear system itself: J and c do not involve mu and the solution is
    unique (check_solvable), so M and b + Q agreeing at mu = 0 with those of L0 alone means the accelerations
    and multipliers agree, in either form, without solving twice. M (mass0) is the same Hessian of L0 for
    both: it agrees when mu does not occur in it.
    """
    mu_symbol = system.mu
    natural_e = euler_lagrange(system, kin, sympy.Integer(0), momenta0)
    equations_e = tuple(sympy.expand(e + mu_symbol * momentum0) for e, momentum0 in zip(natural_e, momenta0))
    forcing, natural_forcing = _forcing(system, kin, equations_e), _forcing(system, kin, natural_e)
    agrees = _vanishes(mass0.subs(mu_symbol, 0) - mass0) and _vanishes(forcing.subs(mu_symbol, 0) - natural_forcing)
    return equations_e, forcing, agrees


def _linear_size(linear: _Linear) -> int:
    """The operation count of M, J, forcing and bias as derive stores them (linear_operations of the Derivation)."""
    return _operations(linear.mass, linear.jacobian, linear.forcing, linear.constraint_bias)


def _explicit_solution(
    system: System, kin: Kinematics, linear: _Linear, within_bound: bool, seconds: float | None, pool: Pool,
    profile: Profile | None, limit: int | None = None,
) -> _Solution | int | None:
    """The accelerations, multipliers and constraint forces solved exactly on the manifold, and their mu = 0 limits.

    The solve runs within `seconds` of CPU time (None: unbounded) and gives None past it; each simplification of
    its results within what is left of `pool`, past which the results are kept as solved. Where the results on
    the manifold, before simplification, exceed `limit` operations, the count of those found when the bound was
    passed is returned instead (the solve stops there).
    """
    mu_symbol, grow = system.mu, sympy.exp(system.mu * kin.time)
    mass0, jacobian, manifold = linear.mass, linear.jacobian, linear.manifold
    n, m = len(kin.q), jacobian.rows
    with timed(profile, "solve"), cpu_limit(seconds) as spent:
        # the manifold route cancels in the field as it goes: only within the bound (forced above it, the gcds of
        # the rigid triangle's 3 x 3 solve ran for minutes; the fraction-free _solve_schur keeps them out)
        schur = (
            solve_schur_on_manifold(mass0, linear.forcing, jacobian, linear.bias, manifold.polynomial_constraints, manifold.state)
            if within_bound and linear.dependent is None and m >= 2 and mass0.is_diagonal() else None
        )
        found = None if schur is not None else _on_manifold_with_fractions(
            solved_fractions_in_order(mass0, linear.forcing, jacobian, linear.bias, linear.dependent, linear.reduced), manifold, limit,
        )
    if not spent.finished:
        return None
    if isinstance(found, int):
        return found
    with timed(profile, "simplify"):
        if found is not None:
            on_manifold, fractions = found
            # tidy, then the reduction modulo the constraints (the dearer step): where the budget runs out in the
            # reduction, the tidied result is kept; tidy starts from the solve's fraction where it is the value's
            tidied = [
                _simplified(pool, lambda v=value, f=fraction: tidy(v, known_fraction(v, f)), lambda v=value: v)
                for value, fraction in zip(on_manifold, fractions)
            ]
            solved = [_simplified(pool, lambda v=value: manifold.reduce(v, kin.q), lambda v=value: v) for value in tidied]
            # a result free of mu is its own limit, already simplified (the kinematic accelerations of a driven loop)
            limits = [
                _simplified(pool, lambda v=value: tidy(at_value(v, mu_symbol, 0)), lambda v=value: at_value(v, mu_symbol, 0))
                if value.has(mu_symbol) else value for value in solved
            ]
            sums = [sum((solved[n + k] * jacobian[k, i] for k in range(m)), sympy.Integer(0)) for i in range(n)]
            scaled_forces = [_simplified(pool, lambda v=value: tidy(v), lambda v=value: v) for value in sums]
        else:
            solved, limits = _simplified(pool, lambda: schur_results(schur, mu_symbol), lambda: schur_plain(schur, mu_symbol))
            sums = [sum((solved[n + k] * jacobian[k, i] for k in range(m)), sympy.Integer(0)) for i in range(n)]
            scaled_forces = [  # as with the accelerations: the one fraction, or the sum that holds the Lambda_k whole
                _simplified(pool, lambda f=force, v=value: shortest([tidy_fraction(f), v]), lambda v=value: v)
                for force, value in zip(schur.constraint_forces, sums)
            ]
    return _Solution(
        accelerations=tuple(solved[:n]),
        multipliers=tuple(grow * value for value in solved[n:]),
        constraint_forces=tuple(grow * force for force in scaled_forces),
        limit_accelerations=tuple(limits[:n]),
        limit_multipliers=tuple(limits[n:]),
    )


def _on_manifold(results: Iterable[tuple[int, sympy.Expr]], manifold: Manifold, limit: int | None) -> list[sympy.Expr] | int:
    """The solve's results written on the manifold, in order; or, as soon as they pass `limit` operations, the count so far.

    The results come as the route finds them: past the bound the later ones are not solved at all (the four-bar's
    multipliers, whose cancellations were most of a solve that was then discarded).
    """
    found = _on_manifold_with_fractions(((index, value, None) for index, value in results), manifold, limit)
    return found if isinstance(found, int) else found[0]


def _on_manifold_with_fractions(
    results: Iterable[tuple[int, sympy.Expr, FracElement | None]], manifold: Manifold, limit: int | None,
) -> tuple[list[sympy.Expr], list[FracElement | None]] | int:
    """_on_manifold of (index, value, fraction) results, with each value's fraction kept where the manifold leaves the
    value as it is (else None)."""
    values: dict[int, sympy.Expr] = {}
    fractions: dict[int, FracElement | None] = {}
    total = 0
    for index, value, fraction in results:
        values[index] = manifold.substitute(value)
        fractions[index] = fraction if values[index] is value else None
        total += operation_count(values[index])
        if limit is not None and total > limit:
            return total
    return [values[index] for index in range(len(values))], [fractions[index] for index in range(len(values))]


def _assemble(
    system: System, kin: Kinematics, linear: _Linear, equations_e: Sequence[sympy.Expr], multiplier_symbols: tuple[sympy.Symbol, ...],
    momenta0: Sequence[sympy.Expr], solution: _Solution, agrees: bool, explicit: bool, ran_past: float | None = None,
) -> Derivation:
    """The Derivation record: equations and momenta with exp(mu t), the linear system, the solution."""
    grow = sympy.exp(system.mu * kin.time)
    jacobian = linear.jacobian
    equations = tuple(
        Equation(
            q,
            grow * equations_e[i],
            grow * system.forces[i] + sum((lam * jacobian[k, i] for k, lam in enumerate(multiplier_symbols)), sympy.Integer(0)),
        )
        for i, q in enumerate(kin.q)
    )
    momenta = tuple(grow * sympy.factor_terms(momentum0) for momentum0 in momenta0)
    return Derivation(
        system=system,
        mu=system.mu,
        lagrangian=system.lagrangian0 * grow,
        multiplier_symbols=multiplier_symbols,
        equations=equations,
        accelerations=solution.accelerations,
        multipliers=solution.multipliers,
        constraint_forces=solution.constraint_forces,
        momenta=momenta,
        independent=linear.manifold.independent,
        dependent_velocities=frozen_mapping(linear.manifold.dependent_velocities),
        mass_matrix=linear.mass,
        constraint_jacobian=jacobian,
        mu_zero=MuZero(solution.limit_accelerations, solution.limit_multipliers, agrees),
        form="explicit" if explicit else "mass_matrix",
        forcing=tuple(linear.forcing),
        constraint_bias=linear.constraint_bias,
        solve_budget=ran_past,
    )


def with_mu(derivation: Derivation, mu: float) -> Derivation:
    """The derivation with the number `mu` substituted for the symbol mu (the mu -> 0 part is kept)."""
    if not isinstance(mu, (int, float)) or (isinstance(mu, float) and not math.isfinite(mu)):  # ints are finite
        raise DerivationError(f"mu must be a finite number, got {mu!r}")
    symbol = derivation.system.mu
    value = exact_number(mu)

    def put(expr: sympy.Expr) -> sympy.Expr:
        return at_value(expr, symbol, value)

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
        solve_budget=derivation.solve_budget,
        explicit_operations=derivation.explicit_operations,
        explicit_terms=derivation.explicit_terms,
        abbreviated=frozen_mapping({key: put(value) for key, value in derivation.abbreviated.items()}),
    )
