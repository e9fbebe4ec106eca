"""Equilibria, small oscillations and their stability; Floquet multipliers where the driving is periodic.

With E = d/dt(dL0/dqdot) + mu dL0/dqdot - dL0/dq - Q (the equations over exp(mu t)), an equilibrium solves
the equations at rest. Two routes lead to the linear equations M s'' + C s' + K s = 0 in independent
coordinates s:

- reduced (symbolic): where the constraints give the dependent coordinates explicitly (the disk, the hoop,
  the spinning hoop in theta), E is formed for the reduced Lagrangian and M, C, K are its exact derivatives
  by s'', s' and s at rest;
- chart (numeric): where they do not (Cartesian pendulums, chains), the independent coordinates of a chart
  with an invertible Jacobian block parametrize the manifold to first order, dq = N ds with J N = 0, and
  virtual work gives M = N^T E_qdd N, C = N^T E_qd N, K = N^T (E_q - sum_k Lambda_k d2f_k/dq2) N from
  holocon's exact derivative matrices evaluated at the equilibrium.

Without time-dependent constraints or forces, C = mu M, so every mode of natural frequency omega has the
eigenvalues -mu/2 +- i sqrt(omega**2 - mu**2/4). Periodically driven systems have no equilibrium but a
periodic orbit; its stability is that of the monodromy matrix (holocon.analysis.floquet).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import sympy

from holocon.analysis.floquet import TimeDependence, monodromy, time_dependence
from holocon.errors import SolveError, UsageError
from holocon.io.expr import did_you_mean, to_text
from holocon.model import Derivation, System, frozen_mapping
from holocon.numeric.initial import _newton as project_positions
from holocon.numeric.initial import check_names, consistent_initial_state, initial_values, parameter_values
from holocon.numeric.model import NumericModel, build_numeric_model
from holocon.symbolic.calculus import derivative_matrix
from holocon.symbolic.derive import Kinematics, choose_manifold, derive, lagrange_expressions, reduce_to_independent
from holocon.symbolic.simplify import tidy

NEWTON_ITERATIONS = 60
GLOBAL_ITERATIONS = 200  # steps of the damped Newton's method, tried where plain Newton's does not converge
LEVENBERG_DAMPING = (0.0, 1e-6, 1e-4, 1e-2, 1.0, 1e2)  # relative to |K|^2; 0 is Newton's step
LINE_SEARCH_SMALLEST = 2.0 ** -12  # the shortest fraction of a step tried
RANK_TOLERANCE = 1e-10  # a mass matrix's singular values below this (relative to its largest) count as zero
NEARBY = 1e-3  # the step (relative) to a nearby point, to tell a singular chart from singular parameter values
ARMIJO = 1e-4  # a step of fraction a must reduce |r| by the factor (1 - ARMIJO a)
FORCE_TOLERANCE = 1e-10  # relative to the forces at the start: an equilibrium's equations at rest vanish to this
SHOOTING_ITERATIONS = 20
RESONANCE_TOLERANCE = 1e-8  # singular values of Phi - I below this (relative) count as zero (integration error ~1e-10)
SHOOTING_TOLERANCE = 1e-10  # |z(T) - z(0)| relative to |z| for a periodic orbit
STABILITY_TOLERANCE = 1e-8  # real parts within this of zero (relative to the largest eigenvalue) count as zero
MULTIPLIER_TOLERANCE = 1e-6  # |multiplier| within this of 1 counts as on the unit circle (integration error ~1e-10)
CONDITION_LIMIT = 0.1  # smallest singular value of a chart's dependent block relative to J's largest (else pivoted QR)
SYMBOLIC_STATE_MAX = 3  # independent coordinates up to which the state matrix is also given symbolically


class LinearizeError(SolveError):
    """No equilibrium or periodic orbit where one was asked for, or time dependence that admits neither."""


@dataclass(frozen=True)
class Linearization:
    """An equilibrium (or periodic orbit) of a system, its linear equations and their stability."""

    system: System
    mu: float
    parameters: Mapping[str, float]
    start: Mapping[str, float]  # the coordinates Newton's method started from
    equilibrium: Mapping[str, float]  # every coordinate, at time `time`
    velocities: Mapping[str, float]  # dot(q) there: zero, except for coordinates driven by the constraints
    time: float
    residual: float  # largest |equation at rest| (or |z(T) - z(0)| of a periodic orbit), and |f|
    independent: tuple[str, ...]
    route: str  # "reduced" (symbolic) or "chart" (numeric, null space of J)
    mass_matrix: tuple[tuple[float, ...], ...]
    damping_matrix: tuple[tuple[float, ...], ...]  # at the given mu
    stiffness_matrix: tuple[tuple[float, ...], ...]
    state_matrix: tuple[tuple[float, ...], ...]  # d/dt (s, s') = A (s, s') at the given mu
    symbolic: Mapping[str, sympy.Matrix] | None  # the same matrices exactly, mu a symbol (reduced route)
    omega_squared: tuple[float, ...]  # eigenvalues of M^-1 K at mu = 0, ascending
    natural_frequencies: tuple[float | None, ...]  # sqrt of those (None where omega**2 < 0)
    eigenvalues: tuple[complex, ...]  # of the state matrix at the given mu
    stable: bool | None  # None: marginal
    verdict: str  # "stable", "unstable" or "marginal"
    reason: str
    period: float | None = None  # of the driving, for Floquet
    floquet_multipliers: tuple[complex, ...] | None = None
    notes: tuple[str, ...] = ()

    @property
    def damping_rates(self) -> tuple[float, ...]:
        """-Re of each eigenvalue: the decay rate of its mode (negative: growth)."""
        return tuple(-value.real for value in self.eigenvalues)

    def to_json(self, lines: bool = False) -> str:
        """The document `holocon linearize -f json` prints (one line, as `-f jsonl`, when `lines`)."""
        from holocon.render.linearize import render_json

        return render_json(self, lines)


# --------------------------------------------------------------------------------------- preparation


def _plain(expr: object) -> object:
    """Matrices as nested lists, so that the generated code builds lists, not numpy arrays (plain arithmetic)."""
    if isinstance(expr, sympy.MatrixBase):
        return expr.tolist()
    if isinstance(expr, (list, tuple)):
        return [_plain(item) for item in expr]
    return expr


def _lambdify(args: list, expr: object) -> Callable:
    return sympy.lambdify(args, _plain(expr), modules="numpy", cse=True, dummify=True)  # user names never meet numpy's


@dataclass(frozen=True)
class _Reduced:
    """The reduced system in the independent coordinates, where the constraints give the others explicitly."""

    kinematics: Kinematics
    dependent: Mapping[sympy.Symbol, sympy.Expr]
    equations: tuple[sympy.Expr, ...]  # E over exp(mu t), forces subtracted
    mass: sympy.Matrix  # dE/ds'' at rest
    damping: sympy.Matrix  # dE/ds' at rest
    stiffness: sympy.Matrix  # dE/ds at rest
    rest: Callable  # (s, t, mu, p) -> E at rest
    matrices: Callable  # (s, t, mu, p) -> (M, C, K) at rest
    motion: Callable  # (s, sd, t, mu, p) -> (M, E at s'' = 0)
    derivatives: Callable  # (s, sd, sdd, t, mu, p) -> (dE/ds, dE/ds')
    coordinates: Callable  # (s, t, p) -> q, every coordinate
    velocities: Callable  # (s, sd, t, p) -> dot(q), every coordinate


@dataclass(frozen=True)
class _Chart:
    """Exact derivative matrices of the full equations, for linearizing in a chart of the manifold."""

    rest: Callable  # (t, q, mu, p) -> E at rest
    r1_q: Callable  # (t, q, qd, qdd, Lambda, mu, p) -> dE/dq - sum_k Lambda_k d2f_k/dq2
    r1_qd: Callable  # (t, q, qd, qdd, mu, p) -> dE/dqdot
    mass: Callable  # (t, q, qd, p) -> dE/dqdd
    r2_q: Callable  # (t, q, qd, qdd, p) -> d(d2f/dt2)/dq
    r2_qd: Callable  # (t, q, qd, p) -> d(d2f/dt2)/dqdot
    velocity_q: Callable  # (t, q, qd, p) -> d(J qd + df/dt)/dq


@dataclass(frozen=True)
class Prepared:
    """The symbolic work of linearizing one system, done once (a sweep reuses it for every parameter value)."""

    system: System
    model: NumericModel
    reduced: _Reduced | None
    chart: _Chart | None
    preferred_independent: tuple[int, ...]  # the derivation's independent coordinates (indices)


def prepare(system: System, derivation: Derivation | None = None) -> Prepared:
    """Derive (unless given the mass-matrix-form derivation, mu symbolic) and generate the numeric pieces."""
    if derivation is None:
        derivation = derive(system, explicit=False)
    model = build_numeric_model(system, derivation)
    kin = Kinematics.of(system)
    reduced = _reduced(system, kin, derivation.constraint_jacobian)
    chart = None if reduced is not None else _chart(system, kin, derivation.constraint_jacobian)
    preferred = tuple(i for i, q in enumerate(system.coordinates) if q in derivation.independent)
    return Prepared(system, model, reduced, chart, preferred)


def _reduced(system: System, kin: Kinematics, jacobian: sympy.Matrix) -> _Reduced | None:
    manifold = choose_manifold(system, kin, jacobian)
    dependent = dict(manifold.dependent_coordinates)
    if system.constraints and len(dependent) != len(system.constraints):
        return None
    reduction = reduce_to_independent(system, manifold.independent, dependent)
    rk = reduction.kinematics
    equations = tuple(
        sympy.expand(e - force)
        for e, force in zip(lagrange_expressions(reduction.lagrangian0, rk, system.mu), reduction.forces)
    )
    rest = {v: 0 for v in (*rk.qd, *rk.qdd)}
    full = [derivative_matrix(equations, symbols) for symbols in (rk.qdd, rk.qd, rk.q)]
    mass, damping, stiffness = (matrix.xreplace(rest).applyfunc(tidy) for matrix in full)
    t, mu = system.time, system.mu
    s, sd, sdd = list(rk.q), list(rk.qd), list(rk.qdd)
    p = [parameter.symbol for parameter in system.parameters]
    values = [dependent.get(q, q) for q in system.coordinates]
    rates = [rk.d_dt(value) for value in values]
    at_rest = [equation.xreplace(rest) for equation in equations]
    no_acceleration = {a: 0 for a in rk.qdd}
    return _Reduced(
        kinematics=rk,
        dependent=frozen_mapping(dependent),
        equations=equations,
        mass=mass,
        damping=damping,
        stiffness=stiffness,
        rest=_lambdify([s, t, mu, p], at_rest),
        matrices=_lambdify([s, t, mu, p], [mass, damping, stiffness]),
        motion=_lambdify([s, sd, t, mu, p], [full[0], [e.xreplace(no_acceleration) for e in equations]]),
        derivatives=_lambdify([s, sd, sdd, t, mu, p], [full[2], full[1]]),
        coordinates=_lambdify([s, t, p], values),
        velocities=_lambdify([s, sd, t, p], rates),
    )


def _chart(system: System, kin: Kinematics, jacobian: sympy.Matrix) -> _Chart:
    t, mu = system.time, system.mu
    q, qd, qdd = list(kin.q), list(kin.qd), list(kin.qdd)
    p = [parameter.symbol for parameter in system.parameters]
    multipliers = [sympy.Dummy(f"Lambda_{k + 1}") for k in range(len(system.constraints))]
    equations = [e - force for e, force in zip(lagrange_expressions(system.lagrangian0, kin, mu), system.forces)]
    reaction = [sum((lam * jacobian[k, i] for k, lam in enumerate(multipliers)), sympy.Integer(0)) for i in range(len(q))]
    second = [kin.d_dt(kin.d_dt(f)) for f in system.constraints]  # J qdd + c
    velocity = [kin.d_dt(f) for f in system.constraints]  # J qd + df/dt
    rest = {v: 0 for v in (*qd, *qdd)}
    return _Chart(
        rest=_lambdify([t, q, mu, p], [e.xreplace(rest) for e in equations]),
        r1_q=_lambdify([t, q, qd, qdd, multipliers, mu, p], derivative_matrix(equations, q) - derivative_matrix(reaction, q)),
        r1_qd=_lambdify([t, q, qd, qdd, mu, p], derivative_matrix(equations, qd)),
        mass=_lambdify([t, q, qd, p], derivative_matrix(equations, qdd)),
        r2_q=_lambdify([t, q, qd, qdd, p], derivative_matrix(second, q)),
        r2_qd=_lambdify([t, q, qd, p], derivative_matrix(second, qd)),
        velocity_q=_lambdify([t, q, qd, p], derivative_matrix(velocity, q)),
    )


# ------------------------------------------------------------------------------------------ helpers


def _matrix(value: object, rows: int, columns: int) -> np.ndarray:
    """A lambdified matrix as a float array of the right shape (constant entries broadcast)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (rows, columns)).copy() if rows * columns else np.zeros((rows, columns))


def _vector(value: object, size: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float).reshape(-1) if size else np.zeros(0), (size,)).copy()


def _newton(residual: Callable[[np.ndarray], np.ndarray], jacobian: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
            converged: Callable[[np.ndarray], bool]) -> tuple[np.ndarray, np.ndarray, bool]:
    """Newton's method with least-squares steps, halved until the residual decreases."""
    x, r = x0.copy(), residual(x0)
    for _ in range(NEWTON_ITERATIONS):
        if converged(r):
            return x, r, True
        step = np.linalg.lstsq(jacobian(x), -r, rcond=None)[0]
        size = 1.0
        while size > 1e-6:
            trial = x + size * step
            trial_r = residual(trial)
            if np.all(np.isfinite(trial_r)) and np.linalg.norm(trial_r) < np.linalg.norm(r):
                break
            size /= 2
        else:
            return x, r, converged(r)
        x, r = trial, trial_r
    return x, r, converged(r)


def _damped_newton(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray] | None],
    retract: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray | None],
    x0: np.ndarray, converged: Callable[[np.ndarray], bool],
) -> tuple[np.ndarray, np.ndarray, bool]:
    """A globalised Newton's method: Levenberg-Marquardt steps (Newton's first) with a backtracking line search on |r|.

    evaluate(x) gives the residual r, its Jacobian K in local coordinates and the basis of those coordinates
    (None where x is not admissible); retract(x, basis, ds) maps a local step back to a point (None where it
    cannot, for example off the constraint manifold). Each accepted step decreases |r| by a sufficient amount
    (Armijo); where no step of Newton's direction does, the direction is bent towards steepest descent of |r|^2.
    """
    x = x0.copy()
    local = evaluate(x)
    if local is None:
        return x, np.full(1, np.inf), False
    r, jacobian, basis = local
    for _ in range(GLOBAL_ITERATIONS):
        if converged(r):
            return x, r, True
        norm = float(np.linalg.norm(r))
        gradient = jacobian.T @ r
        scale = max(float(np.linalg.norm(jacobian, 2)) ** 2 if jacobian.size else 0.0, 1e-300)
        accepted = None
        for damping in LEVENBERG_DAMPING:
            if damping == 0.0:
                step = np.linalg.lstsq(jacobian, -r, rcond=None)[0]
            else:
                step = np.linalg.solve(jacobian.T @ jacobian + damping * scale * np.eye(len(gradient)), -gradient)
            if not np.all(np.isfinite(step)):
                continue
            size = 1.0
            while size >= LINE_SEARCH_SMALLEST:
                trial = retract(x, basis, size * step)
                trial_local = evaluate(trial) if trial is not None else None
                if trial_local is not None and np.all(np.isfinite(trial_local[0])) and (
                        float(np.linalg.norm(trial_local[0])) <= (1.0 - ARMIJO * size) * norm):
                    accepted = trial, trial_local
                    break
                size /= 2
            if accepted is not None:
                break
        if accepted is None:
            break
        x, (r, jacobian, basis) = accepted
    return x, r, converged(r)


def _singular_mass(
    context: _Context, names: Sequence[str], s: np.ndarray, mass: np.ndarray, mass_at: Callable[[np.ndarray], np.ndarray],
) -> LinearizeError | None:
    """The error for a mass matrix that loses rank at the point s of the coordinates `names` (None where it is regular).

    mass_at(s) is the mass matrix at another point: where moving one coordinate a little restores the rank, the
    chart is singular at this point (Euler angles at theta = 0); where none does, the parameter values make it so.
    """
    d = len(names)
    if not d:
        return None
    singular_values = np.linalg.svd(mass, compute_uv=False)
    largest = float(singular_values.max())
    rank = int(np.sum(singular_values > RANK_TOLERANCE * largest)) if largest > 0 else 0
    if rank == d and np.all(np.isfinite(mass)):
        return None
    null = np.linalg.svd(mass)[2][-1]
    null = null / float(np.abs(null).max())
    moving = [i for i in range(d) if abs(null[i]) > 1e-6]
    null = null if null[moving[0]] > 0 else -null
    motion = ", ".join(f"dot({names[i]}) = {null[i]:.3g}" for i in moving)
    where = _describe(names, s)
    cause = []
    for i in range(d):
        shifted = s.copy()
        shifted[i] += NEARBY * max(1.0, abs(s[i]))
        values = np.linalg.svd(mass_at(shifted), compute_uv=False)
        if np.all(np.isfinite(values)) and values.min() > RANK_TOLERANCE * values.max():
            cause.append(i)
    moved = ", ".join(names[i] for i in moving)
    detail = (f"the mass matrix has rank {rank} of {d} there: the motion {motion} carries no kinetic energy,"
              f" so the accelerations of {moved} cannot be solved for")
    if cause:
        regular = " or ".join(f"{names[i]} != {s[i]:.6g}" for i in cause)
        return LinearizeError(
            f"the coordinates are singular at {where}: {detail} (they are regular where {regular})",
            "describe the system in coordinates that are regular at this point (another chart: angles measured from"
            " another axis, or Cartesian coordinates with constraints), or look for another point with `about`",
        )
    values = ", ".join(f"{name} = {value:g}" for name, value in context.parameters.items())
    return LinearizeError(
        f"the mass matrix is singular at {where} and nearby for the parameter values {values}: {detail}",
        "check the masses and moments of inertia (`parameters`): every coordinate needs kinetic energy",
    )


def _describe(names: Sequence[str], values: Sequence[float]) -> str:
    return ", ".join(f"{name} = {value:.6g}" for name, value in zip(names, values))


def _state_matrix(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    d = mass.shape[0]
    return np.block([[np.zeros((d, d)), np.eye(d)], [-np.linalg.solve(mass, stiffness), -np.linalg.solve(mass, damping)]])


def _cleaned(values: np.ndarray) -> list[complex]:
    """Eigenvalues with rounding noise (parts below 1e-12 of the largest) set to zero, sorted."""
    scale = max(1.0, float(np.abs(values).max(initial=0.0)))
    cleaned = [complex(0.0 if abs(v.real) < 1e-12 * scale else v.real, 0.0 if abs(v.imag) < 1e-12 * scale else v.imag) for v in values]
    return sorted(cleaned, key=lambda v: (round(v.real, 12), v.imag))


def _frequencies(mass0: np.ndarray, stiffness0: np.ndarray) -> tuple[list[float], list[float | None]]:
    """omega**2 (eigenvalues of M^-1 K at mu = 0, ascending) and omega = sqrt(omega**2) where it is not negative."""
    values = np.linalg.eigvals(np.linalg.solve(mass0, stiffness0)) if mass0.size else np.zeros(0)
    scale = max(1.0, float(np.abs(values).max(initial=0.0)))
    squares = sorted(float(v.real) if abs(v.real) > 1e-12 * scale else 0.0 for v in values)
    return squares, [math.sqrt(w2) if w2 >= 0 else None for w2 in squares]


def _verdict(eigenvalues: Sequence[complex], mu: float, conservative: bool, stiffness_positive: bool) -> tuple[bool | None, str, str]:
    """Stability from the eigenvalues of the state matrix: (stable, verdict, reason)."""
    if not eigenvalues:
        return None, "marginal", "no independent coordinates: nothing can move"
    scale = max(1.0, max(abs(v) for v in eigenvalues))
    tolerance = STABILITY_TOLERANCE * scale
    growing = max(eigenvalues, key=lambda v: v.real)
    if growing.real > tolerance:
        kind = "real" if growing.imag == 0 else "complex"
        return False, "unstable", f"the {kind} eigenvalue {_complex(growing)} has a positive real part: perturbations grow like exp({growing.real:.6g} t)"
    if growing.real < -tolerance:
        return True, "stable", (f"every eigenvalue has a negative real part: perturbations decay at least like exp({growing.real:.6g} t)"
                                + (f" (mu/2 = {mu / 2:.6g})" if abs(-growing.real - mu / 2) <= 1e-9 * scale else ""))
    zero = [v for v in eigenvalues if abs(v) <= tolerance]
    if zero:
        return None, "marginal", (f"{len(zero)} eigenvalue(s) zero: K is singular, a neutral direction"
                                  " (the linear equations do not decide; look at higher orders)")
    if conservative and stiffness_positive:
        return None, "marginal", ("every eigenvalue is imaginary (undamped oscillations at mu = 0); K is positive definite and the"
                                  " energy is conserved, so the equilibrium is Lyapunov-stable (Lagrange-Dirichlet), not asymptotically;"
                                  " any mu > 0 makes it stable")
    return None, "marginal", "the eigenvalues with the largest real part lie on the imaginary axis: the linear equations do not decide"


def _complex(value: complex) -> str:
    if value.imag == 0:
        return f"{value.real:.6g}"
    return f"{value.real:.6g} {'+' if value.imag > 0 else '-'} {abs(value.imag):.6g} i"


def _floquet_verdict(multipliers: Sequence[complex], period: float) -> tuple[bool | None, str, str]:
    largest = max(multipliers, key=abs)
    size = abs(largest)
    if size > 1 + MULTIPLIER_TOLERANCE:
        return False, "unstable", (f"the Floquet multiplier {_complex(largest)} lies outside the unit circle (|rho| = {size:.6g}):"
                                   f" perturbations grow by that factor every period T = {period:.6g}")
    if size < 1 - MULTIPLIER_TOLERANCE:
        return True, "stable", (f"every Floquet multiplier lies inside the unit circle (largest |rho| = {size:.6g}):"
                                f" perturbations shrink at least by that factor every period T = {period:.6g}")
    return None, "marginal", (f"the largest Floquet multiplier lies on the unit circle (|rho| = {size:.9g}, within {MULTIPLIER_TOLERANCE:g}):"
                              " bounded, not decaying (linearly stable, not asymptotically)")


def _exact_point(value: float) -> sympy.Expr | None:
    """0 or a multiple of pi/2 when value is one to rounding: where a symbolic matrix can take the exact point."""
    quarter = value / (math.pi / 2)
    nearest = round(quarter)
    if abs(quarter - nearest) <= 1e-12 * max(1.0, abs(quarter)):
        return sympy.Rational(nearest, 2) * sympy.pi
    return None


# -------------------------------------------------------------------------------------------- main


def linearize(
    system: System,
    about: Mapping[str, float] | None = None,
    mu: float | None = None,
    parameters: Mapping[str, float] | None = None,
    floquet: bool = False,
    prepared: Prepared | None = None,
) -> Linearization:
    """The equilibrium near `about` (default: the file's initial positions), its linear equations and stability.

    With floquet=True the system must be driven periodically: the periodic orbit near `about` is found by
    shooting and the monodromy matrix's multipliers decide its stability.
    """
    prepared = prepared if prepared is not None else prepare(system)
    system = prepared.system
    about = dict(about or {})
    for name in about:
        if name not in system.coordinate_names:
            velocity = name.startswith("dot(")
            raise UsageError(
                f"`about` {name}: " + ("give coordinates only (an equilibrium is at rest)" if velocity
                                       else f"'{system.name}' has no coordinate '{name}'"),
                (None if velocity else did_you_mean(name, system.coordinate_names)) or f"use one of: {', '.join(system.coordinate_names)}",
            )
    values = parameter_values(system, parameters)
    mu = system.mu_value if mu is None else float(mu)
    if not math.isfinite(mu):
        raise UsageError(f"mu must be a finite number, got {mu!r}")
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    numbers = {parameter.symbol: sympy.Float(values[parameter.name]) for parameter in system.parameters}
    start_values = about if about else {
        key: value for key, value in initial_values(system, values).items() if not key.startswith("dot(")
    }
    state = consistent_initial_state(prepared.model, p, start_values, list(about))  # `about` is the caller's, not the file's
    if prepared.reduced is not None:
        dependence = time_dependence(prepared.reduced.equations, system.time, numbers)
    else:
        dependence = time_dependence([system.lagrangian0, *system.constraints, *system.forces], system.time, numbers)
    _check_time_dependence(system, dependence, floquet, prepared.reduced is not None)
    context = _Context(system, prepared, mu, p, frozen_mapping(values), state.q, tuple(state.warnings))
    try:
        if floquet:
            return _floquet(context, dependence)
        if prepared.reduced is not None:
            return _reduced_equilibrium(context)
        return _chart_equilibrium(context)
    except np.linalg.LinAlgError as error:  # a singular matrix the checks above did not foresee (mid-integration)
        raise LinearizeError(
            f"the linear equations of '{system.name}' could not be solved: a matrix is singular ({error})",
            "start elsewhere with `about`, or check the parameter values (`parameters`)",
        ) from None


@dataclass(frozen=True)
class _Context:
    system: System
    prepared: Prepared
    mu: float
    p: np.ndarray
    parameters: Mapping[str, float]
    start: np.ndarray  # consistent positions to start from
    notes: tuple[str, ...]

    def start_mapping(self) -> Mapping[str, float]:
        return frozen_mapping(dict(zip(self.system.coordinate_names, map(float, self.start))))


def _check_time_dependence(system: System, dependence: TimeDependence, floquet: bool, reduced: bool) -> None:
    where = "the reduced equations" if reduced else "the equations (Lagrangian, constraints or forces)"
    if dependence.kind == "other":
        raise LinearizeError(
            f"{where} of '{system.name}' depend on {system.time} and not periodically ({dependence.reason}):"
            " there is no equilibrium and no periodic orbit to linearize about",
            "linearize needs equations free of t (equilibria, relative equilibria) or periodic in t (`floquet`)",
        )
    if dependence.kind == "periodic" and not floquet:
        raise LinearizeError(
            f"{where} of '{system.name}' depend on {system.time} periodically (period {dependence.period:.6g}):"
            " there is no equilibrium at rest, only periodic orbits",
            "use `floquet` for the stability of the periodic orbit near the start (Floquet multipliers)",
        )
    if dependence.kind == "none" and floquet:
        raise LinearizeError(
            f"`floquet` needs periodic driving, but {where} of '{system.name}' do not depend on {system.time}",
            "leave out `floquet`: the eigenvalues of the state matrix decide the stability of its equilibria",
        )


def _no_equilibrium(context: _Context, names: Sequence[str], start: Sequence[float], residual: float, hint_extra: str = "") -> LinearizeError:
    return LinearizeError(
        f"no equilibrium found near {_describe(names, start)}: Newton's method on the equations at rest did not converge"
        f" (residual {residual:.3g}){hint_extra}",
        "start elsewhere with `about` NAME=VALUE (repeatable), or check that the system can be at rest",
    )


def _reduced_equilibrium(context: _Context) -> Linearization:
    system, reduced, p, mu = context.system, context.prepared.reduced, context.p, context.mu
    assert reduced is not None
    names = [q.name for q in reduced.kinematics.q]
    index = [system.coordinates.index(q) for q in reduced.kinematics.q]
    d = len(index)
    s0 = context.start[index]

    def residual(s: np.ndarray) -> np.ndarray:
        return _vector(reduced.rest(s, 0.0, mu, p), d)

    def stiffness(s: np.ndarray) -> np.ndarray:
        return _matrix(reduced.matrices(s, 0.0, mu, p)[2], d, d)

    scale = max(float(np.abs(residual(s0)).max(initial=0.0)), float(np.abs(stiffness(s0)).max(initial=0.0)) * max(1.0, float(np.abs(s0).max(initial=0.0))))
    def small(r: np.ndarray) -> bool:
        return float(np.abs(r).max(initial=0.0)) <= FORCE_TOLERANCE * scale

    s, r, ok = _newton(residual, stiffness, s0, small)
    if not ok:
        identity = np.eye(d)
        s, r, ok = _damped_newton(lambda s: (residual(s), stiffness(s), identity), lambda s, basis, step: s + step, s0, small)
    if not ok:
        free = [e.xreplace({v: 0 for v in (*reduced.kinematics.qd, *reduced.kinematics.qdd)}) for e in reduced.equations]
        if not any(e.has(*reduced.kinematics.q) for e in free):
            raise LinearizeError(
                f"'{system.name}' has no equilibrium: at rest its reduced equations "
                + "; ".join(f"{name}: {to_text(e)} = 0" for name, e in zip(names, free) if e != 0)
                + f" do not involve the coordinates and do not hold (residual {float(np.abs(r).max()):.3g})",
                "a body that is always pushed the same way never rests: there is nothing to linearize about",
            )
        raise _no_equilibrium(context, names, s0, float(np.abs(r).max()))
    mass, damping, stiff = (_matrix(value, d, d) for value in reduced.matrices(s, 0.0, mu, p))
    singular = _singular_mass(context, names, s, mass, lambda point: _matrix(reduced.matrices(point, 0.0, mu, p)[0], d, d))
    if singular is not None:
        raise singular
    mass0, _, stiff0 = (_matrix(value, d, d) for value in reduced.matrices(s, 0.0, 0.0, p))
    symbolic = _symbolic_matrices(system, reduced, s)
    q = _vector(reduced.coordinates(s, 0.0, p), len(system.coordinates))
    qd = _vector(reduced.velocities(s, np.zeros(d), 0.0, p), len(system.coordinates))
    return _static_result(context, names, "reduced", q, qd, float(np.abs(r).max(initial=0.0)), mass, damping, stiff,
                          mass0, stiff0, symbolic, conservative=_conservative(system, reduced=True))


def _conservative(system: System, reduced: bool) -> bool:
    """Energy conserved at mu = 0 in the coordinates linearized: no forces, and no t where it matters."""
    if any(force != 0 for force in system.forces):
        return False
    return reduced or not (system.lagrangian0.has(system.time) or any(f.has(system.time) for f in system.constraints))


def _symbolic_matrices(system: System, reduced: _Reduced, s: np.ndarray) -> Mapping[str, sympy.Matrix]:
    """M, C, K (and A for few coordinates) exactly, at the equilibrium's coordinates where they are exact (0, pi/2, ...)."""
    exact = {}
    for symbol, value in zip(reduced.kinematics.q, s):
        point = _exact_point(float(value))
        if point is not None:
            exact[symbol] = point
    mass, damping, stiffness = (matrix.xreplace(exact).applyfunc(tidy) for matrix in (reduced.mass, reduced.damping, reduced.stiffness))
    result = {"mass_matrix": mass, "damping_matrix": damping, "stiffness_matrix": stiffness}
    d = mass.rows
    if d <= SYMBOLIC_STATE_MAX:
        inverse = mass.inv()
        result["state_matrix"] = sympy.Matrix(sympy.BlockMatrix([
            [sympy.zeros(d, d), sympy.eye(d)], [(-inverse * stiffness).applyfunc(tidy), (-inverse * damping).applyfunc(tidy)]
        ]).as_explicit()) if d else sympy.zeros(0, 0)
    return frozen_mapping(result)


def _chart_columns(jacobian: np.ndarray, preferred_independent: Sequence[int]) -> tuple[list[int], list[int]]:
    """Independent and dependent coordinate indices of a chart: the derivation's choice if its block is well conditioned."""
    m, n = jacobian.shape
    largest = float(np.linalg.svd(jacobian, compute_uv=False).max(initial=0.0)) if jacobian.size else 0.0
    dependent = [i for i in range(n) if i not in preferred_independent]
    if len(dependent) == m and m:
        smallest = float(np.linalg.svd(jacobian[:, dependent], compute_uv=False).min())
        if smallest > CONDITION_LIMIT * largest:
            return list(preferred_independent), dependent
    from scipy.linalg import qr

    pivots = qr(jacobian, pivoting=True, mode="r")[1]
    dependent = sorted(int(i) for i in pivots[:m])
    return [i for i in range(n) if i not in dependent], dependent


def _null_basis(jacobian: np.ndarray, independent: Sequence[int], dependent: Sequence[int]) -> np.ndarray:
    """N with J N = 0 and the identity in the independent rows: dq = N ds."""
    n = jacobian.shape[1]
    basis = np.zeros((n, len(independent)))
    basis[list(independent), range(len(independent))] = 1.0
    basis[list(dependent)] = -np.linalg.solve(jacobian[:, dependent], jacobian[:, independent])
    return basis


def _chart_equilibrium(context: _Context) -> Linearization:
    system, prepared, p, mu = context.system, context.prepared, context.p, context.mu
    chart, model = prepared.chart, prepared.model
    assert chart is not None
    n, m = model.n, model.m
    zeros = np.zeros(n)

    def split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x[:n], x[n:]

    def residual(x: np.ndarray) -> np.ndarray:
        q, lam = split(x)
        return np.concatenate([_vector(chart.rest(0.0, q, mu, p), n) - model.jacobian_matrix(0.0, q, p).T @ lam,
                               model.constraint_values(0.0, q, p)])

    def jacobian(x: np.ndarray) -> np.ndarray:
        q, lam = split(x)
        J = model.jacobian_matrix(0.0, q, p)
        return np.block([[_matrix(chart.r1_q(0.0, q, zeros, zeros, lam, mu, p), n, n), -J.T], [J, np.zeros((m, m))]])

    q0 = context.start
    forces0 = _vector(chart.rest(0.0, q0, mu, p), n)
    J0 = model.jacobian_matrix(0.0, q0, p)
    lam0 = np.linalg.lstsq(J0.T, forces0, rcond=None)[0]
    force_scale = max(float(np.abs(forces0).max(initial=0.0)), 1e-300)
    length_scale = max(1.0, float(np.abs(q0).max(initial=0.0)))

    def converged(r: np.ndarray) -> bool:
        return float(np.abs(r[:n]).max(initial=0.0)) <= FORCE_TOLERANCE * force_scale and float(np.abs(r[n:]).max(initial=0.0)) <= 1e-12 * length_scale

    x, r, ok = _newton(residual, jacobian, np.concatenate([q0, lam0]), converged)
    if not ok:
        found = _manifold_search(context, q0, FORCE_TOLERANCE * force_scale)
        if found is not None:
            multipliers = np.linalg.lstsq(model.jacobian_matrix(0.0, found, p).T, _vector(chart.rest(0.0, found, mu, p), n), rcond=None)[0]
            x, r, ok = _newton(residual, jacobian, np.concatenate([found, multipliers]), converged)
    q, lam = split(x)
    J = model.jacobian_matrix(0.0, q, p)
    independent, dependent = _chart_columns(J, prepared.preferred_independent)
    names = [system.coordinate_names[i] for i in independent]
    if not ok:
        raise _no_equilibrium(context, system.coordinate_names, q0, float(np.abs(r).max()))
    basis = _null_basis(J, independent, dependent)

    def reduced_matrices(at_mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mass = basis.T @ _matrix(chart.mass(0.0, q, zeros, p), n, n) @ basis
        damping = basis.T @ _matrix(chart.r1_qd(0.0, q, zeros, zeros, at_mu, p), n, n) @ basis
        stiffness = basis.T @ _matrix(chart.r1_q(0.0, q, zeros, zeros, lam, at_mu, p), n, n) @ basis
        return mass, damping, stiffness

    mass, damping, stiffness = reduced_matrices(mu)

    def mass_at(point: np.ndarray) -> np.ndarray:
        shifted = q.copy()
        shifted[independent] = point
        return basis.T @ _matrix(chart.mass(0.0, shifted, zeros, p), n, n) @ basis

    singular = _singular_mass(context, names, q[independent], mass, mass_at)
    if singular is not None:
        raise singular
    mass0, _, stiffness0 = reduced_matrices(0.0)
    return _static_result(context, names, "chart", q, np.zeros(n), float(np.abs(r).max(initial=0.0)),
                          mass, damping, stiffness, mass0, stiffness0, None, conservative=_conservative(system, reduced=False))


def _manifold_search(context: _Context, q0: np.ndarray, tolerance: float) -> np.ndarray | None:
    """An equilibrium on the constraint manifold by the damped Newton's method, every iterate projected onto it.

    The residual is the generalized force along the manifold, Z^T E with Z an orthonormal basis of the null
    space of J (E - J^T Lambda in any chart), so the constraints hold at every iterate and the multipliers drop out.
    """
    from scipy.linalg import null_space

    model, chart, p, mu = context.prepared.model, context.prepared.chart, context.p, context.mu
    assert chart is not None
    n, zeros, columns = model.n, np.zeros(model.n), list(range(model.n))

    def evaluate(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        forces = _vector(chart.rest(0.0, q, mu, p), n)
        J = model.jacobian_matrix(0.0, q, p)
        if not (np.all(np.isfinite(forces)) and np.all(np.isfinite(J))):
            return None
        multipliers = np.linalg.lstsq(J.T, forces, rcond=None)[0] if J.size else np.zeros(0)
        basis = null_space(J) if J.size else np.eye(n)
        hessian = _matrix(chart.r1_q(0.0, q, zeros, zeros, multipliers, mu, p), n, n)
        if not np.all(np.isfinite(hessian)):
            return None
        return basis.T @ forces, basis.T @ hessian @ basis, basis

    def retract(q: np.ndarray, basis: np.ndarray, step: np.ndarray) -> np.ndarray | None:
        return project_positions(model, 0.0, q + basis @ step, columns, p)

    q, _, ok = _damped_newton(evaluate, retract, q0, lambda r: float(np.abs(r).max(initial=0.0)) <= tolerance)
    return q if ok else None


def _static_result(
    context: _Context, names: Sequence[str], route: str, q: np.ndarray, qd: np.ndarray, residual: float,
    mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray, mass0: np.ndarray, stiffness0: np.ndarray,
    symbolic: Mapping[str, sympy.Matrix] | None, conservative: bool,
) -> Linearization:
    state = _state_matrix(mass, damping, stiffness)
    squares, frequencies = _frequencies(mass0, stiffness0)
    eigenvalues = _cleaned(np.linalg.eigvals(state)) if state.size else []
    symmetric = np.allclose(stiffness0, stiffness0.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(stiffness0).max(initial=0.0))))
    positive = symmetric and bool(squares) and min(squares) > 0
    undamped = np.allclose(damping - context.mu * mass, 0.0, atol=1e-12 * max(1.0, float(np.abs(damping).max(initial=0.0))))
    stable, verdict, reason = _verdict(eigenvalues, context.mu, conservative and undamped, positive)
    return _record(
        context, q, qd, residual, names, route, (mass, damping, stiffness, state),
        symbolic=symbolic, omega_squared=tuple(squares), natural_frequencies=tuple(frequencies), eigenvalues=tuple(eigenvalues),
        stable=stable, verdict=verdict, reason=reason, notes=context.notes,
    )


def _record(context: _Context, q: np.ndarray, qd: np.ndarray, residual: float, independent: Sequence[str], route: str,
            matrices: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], **fields: object) -> Linearization:
    """The Linearization of a point (q, qd) at t = 0 with its matrices M, C, K, A; `fields` the rest."""
    names = context.system.coordinate_names
    mass, damping, stiffness, state = matrices
    return Linearization(
        system=context.system,
        mu=context.mu,
        parameters=context.parameters,
        start=context.start_mapping(),
        equilibrium=frozen_mapping(dict(zip(names, map(float, q)))),
        velocities=frozen_mapping(dict(zip(names, map(float, qd)))),
        time=0.0,
        residual=float(residual),
        independent=tuple(independent),
        route=route,
        mass_matrix=_rows(mass),
        damping_matrix=_rows(damping),
        stiffness_matrix=_rows(stiffness),
        state_matrix=_rows(state),
        **fields,  # type: ignore[arg-type]
    )


def _rows(matrix: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(value) for value in row) for row in np.asarray(matrix, dtype=float))


# ------------------------------------------------------------------------------------------ Floquet


def _floquet(context: _Context, dependence: TimeDependence) -> Linearization:
    """Shooting for the periodic orbit near the start, then the multipliers of its monodromy matrix."""
    period = float(dependence.period)
    orbit: _Orbit = _ReducedOrbit(context, period) if context.prepared.reduced is not None else _ChartOrbit(context, period)
    start, chart = orbit.start()
    start_names = orbit.names(chart)
    d = len(start) // 2
    singular = _singular_mass(context, start_names, start[:d], orbit.mass(start, chart)[0],
                              lambda point: orbit.mass(np.concatenate([point, start[d:]]), chart)[0])
    if singular is not None:
        raise singular
    shot = _shoot(orbit, start.copy(), chart)
    if _gap_size(shot.gap, shot.z) > SHOOTING_TOLERANCE:
        singular = np.linalg.svd(shot.phi - np.eye(len(shot.z)), compute_uv=False)
        resonant = singular.size and singular.min() <= _resonance_threshold(shot.phi)
        raise LinearizeError(
            f"no periodic orbit found near {_describe(start_names, start[:d])}: shooting over the period T = {period:.6g}"
            f" did not converge (|z(T) - z(0)| = {float(np.abs(shot.gap).max()):.3g})"
            + ("; a Floquet multiplier is 1 (Phi - I is singular): the driving is resonant with a free motion" if resonant else ""),
            "start elsewhere with `about` NAME=VALUE",
        )
    multipliers = sorted((complex(v) for v in np.linalg.eigvals(shot.phi)), key=lambda v: (-abs(v), v.real, v.imag))
    stable, verdict, reason = _floquet_verdict(multipliers, period)
    q, qd, chart = orbit.full_state(shot.z, shot.chart)
    mass, chart = orbit.mass(shot.z, chart)
    state = shot.state
    damping, stiffness = -mass @ state[d:, d:], -mass @ state[d:, :d]
    return _record(
        context, q, qd, float(np.abs(shot.gap).max(initial=0.0)), orbit.names(chart), orbit.route, (mass, damping, stiffness, state),
        symbolic=None, omega_squared=(), natural_frequencies=(), eigenvalues=(), stable=stable, verdict=verdict, reason=reason,
        period=period, floquet_multipliers=tuple(multipliers),
        notes=context.notes + ("the periodic orbit starts at t = 0; matrices are those of the variational equation at t = 0",),
    )


@dataclass(frozen=True)
class _OrbitChart:
    """The chart the shooting iterates in: independent and dependent coordinates, and the latest point on the manifold.

    Each projection onto the manifold starts from the point the previous one found (a continuation along the
    iterates), so every step that projects returns the chart with its new point. The reduced route has none.
    """

    independent: tuple[int, ...] = ()
    dependent: tuple[int, ...] = ()
    guess: np.ndarray | None = None

    def pick(self, n: int) -> list[int]:
        """The rows of (s, s') in the full state (q, qd)."""
        return [*self.independent, *(n + i for i in self.independent)]


@dataclass(frozen=True)
class _ReducedOrbit:
    """A periodic orbit in the reduced system's independent coordinates s: z = (s, s'), one chart throughout."""

    context: _Context
    period: float
    route = "reduced"

    @property
    def _reduced(self) -> _Reduced:
        assert self.context.prepared.reduced is not None
        return self.context.prepared.reduced

    def names(self, chart: _OrbitChart) -> list[str]:
        """The coordinates of z."""
        return [q.name for q in self._reduced.kinematics.q]

    def start(self) -> tuple[np.ndarray, _OrbitChart]:
        """z at the start: the reduced coordinates of the consistent start, at rest."""
        index = [self.context.system.coordinates.index(q) for q in self._reduced.kinematics.q]
        return np.concatenate([self.context.start[index], np.zeros(len(index))]), _OrbitChart()

    def variational(self, t: float, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dz/dt and the matrix of the variational equation at (t, z)."""
        reduced, mu, p = self._reduced, self.context.mu, self.context.p
        d = len(z) // 2
        s, sd = z[:d], z[d:]
        mass_value, free = reduced.motion(s, sd, t, mu, p)
        mass = _matrix(mass_value, d, d)
        sdd = np.linalg.solve(mass, -_vector(free, d))
        by_s, by_sd = (_matrix(value, d, d) for value in reduced.derivatives(s, sd, sdd, t, mu, p))
        matrix = np.block([[np.zeros((d, d)), np.eye(d)], [-np.linalg.solve(mass, by_s), -np.linalg.solve(mass, by_sd)]])
        return np.concatenate([sd, sdd]), matrix

    def period_map(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, np.ndarray, np.ndarray, _OrbitChart]:
        """z(T), the monodromy matrix and the variational matrix at t = 0."""
        end, phi = monodromy(self.variational, z, np.eye(len(z)), 0.0, self.period)
        return end, phi, self.variational(0.0, z)[1], chart

    def full_state(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, np.ndarray, _OrbitChart]:
        """Every coordinate and velocity at t = 0."""
        d, n, p = len(z) // 2, self.context.prepared.model.n, self.context.p
        return _vector(self._reduced.coordinates(z[:d], 0.0, p), n), _vector(self._reduced.velocities(z[:d], z[d:], 0.0, p), n), chart

    def mass(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, _OrbitChart]:
        """The reduced mass matrix at (z, t = 0)."""
        d = len(z) // 2
        return _matrix(self._reduced.motion(z[:d], z[d:], 0.0, self.context.mu, self.context.p)[0], d, d), chart

    def rechart(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, bool, _OrbitChart]:
        """The reduced coordinates never change."""
        return z, False, chart


@dataclass(frozen=True)
class _ChartOrbit:
    """A periodic orbit in a chart of the constraint manifold: z = (s, s') for the chart's independent coordinates.

    The chart's columns are chosen where the orbit is at t = 0, and chosen again as the iterate moves (the
    circling pivot's bob passes the bottom, where y alone cannot give x).
    """

    context: _Context
    period: float
    route = "chart"

    def names(self, chart: _OrbitChart) -> list[str]:
        """The coordinates of z."""
        return [self.context.system.coordinate_names[i] for i in chart.independent]

    def start(self) -> tuple[np.ndarray, _OrbitChart]:
        """z at the start (the consistent start at rest) and the chart chosen there."""
        chart, _ = self._choose(self.context.start, _OrbitChart(guess=self.context.start.copy()))
        return np.concatenate([self.context.start[list(chart.independent)], np.zeros(len(chart.independent))]), chart

    def _choose(self, q: np.ndarray, chart: _OrbitChart) -> tuple[_OrbitChart, bool]:
        """The chart for the point q, and whether its columns differ from `chart`'s."""
        model, prepared = self.context.prepared.model, self.context.prepared
        independent, dependent = _chart_columns(model.jacobian_matrix(0.0, q, self.context.p), prepared.preferred_independent)
        changed = list(chart.independent) != independent
        return _OrbitChart(tuple(independent), tuple(dependent), chart.guess), changed

    def full_state(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, np.ndarray, _OrbitChart]:
        """(q, qd) at t = 0 on the manifold for the chart's z, and the chart with that point."""
        model, p, n = self.context.prepared.model, self.context.p, self.context.prepared.model.n
        independent, dependent = list(chart.independent), list(chart.dependent)
        d = len(independent)
        assert chart.guess is not None
        q = chart.guess.copy()
        q[independent] = z[:d]
        projected = project_positions(model, 0.0, q, dependent, p)
        if projected is None:
            raise LinearizeError(
                f"the chart of {', '.join(self.names(chart))} left the constraint manifold"
                " while looking for a periodic orbit", "start closer to the orbit with `about`")
        J = model.jacobian_matrix(0.0, projected, p)
        qd = np.zeros(n)
        qd[independent] = z[d:]
        qd[dependent] = np.linalg.solve(J[:, dependent], -(J[:, independent] @ z[d:] + model.rate_values(0.0, projected, p)))
        return projected, qd, replace(chart, guess=projected)

    def rechart(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, bool, _OrbitChart]:
        """z in the chart chosen where z is, whether that chart is new, and the chart."""
        q, qd, chart = self.full_state(z, chart)
        chart, changed = self._choose(q, chart)
        independent = list(chart.independent)
        return np.concatenate([q[independent], qd[independent]]), changed, chart

    def variational(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d(q, qd)/dt and the matrix of the full variational equation at (t, q, qd)."""
        model, derivatives, mu, p = self.context.prepared.model, self.context.prepared.chart, self.context.mu, self.context.p
        assert derivatives is not None
        n = model.n
        q, qd = y[:n], y[n:]
        qdd, lam = model.accelerations(t, q, qd, mu, p)
        J = model.jacobian_matrix(t, q, p)
        m = J.shape[0]
        augmented = np.block([[_matrix(derivatives.mass(t, q, qd, p), n, n), -J.T], [J, np.zeros((m, m))]])
        right = -np.block([
            [_matrix(derivatives.r1_q(t, q, qd, qdd, lam, mu, p), n, n), _matrix(derivatives.r1_qd(t, q, qd, qdd, mu, p), n, n)],
            [_matrix(derivatives.r2_q(t, q, qd, qdd, p), m, n), _matrix(derivatives.r2_qd(t, q, qd, p), m, n)],
        ])
        rows = np.linalg.solve(augmented, right)[:n]
        return np.concatenate([qd, qdd]), np.block([[np.zeros((n, n)), np.eye(n)], [rows]])

    def _tangent(self, q: np.ndarray, qd: np.ndarray, chart: _OrbitChart) -> np.ndarray:
        """(ds, ds') -> (dq, dq') on the tangent space of the state manifold at t = 0."""
        model, derivatives, p = self.context.prepared.model, self.context.prepared.chart, self.context.p
        assert derivatives is not None
        n, independent, dependent = model.n, list(chart.independent), list(chart.dependent)
        d = len(independent)
        J = model.jacobian_matrix(0.0, q, p)
        basis = _null_basis(J, independent, dependent)
        velocity = np.zeros((n, d))
        velocity[dependent] = -np.linalg.solve(J[:, dependent], _matrix(derivatives.velocity_q(0.0, q, qd, p), len(dependent), n) @ basis)
        return np.block([[basis, np.zeros((n, d))], [velocity, basis]])

    def period_map(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, np.ndarray, np.ndarray, _OrbitChart]:
        """z(T), the monodromy matrix and the variational matrix at t = 0, in the chart; and the chart with its new point."""
        q, qd, chart = self.full_state(z, chart)
        lift = self._tangent(q, qd, chart)
        pick = chart.pick(self.context.prepared.model.n)
        end, phi = monodromy(self.variational, np.concatenate([q, qd]), lift, 0.0, self.period)
        return end[pick], phi[pick], self.variational(0.0, np.concatenate([q, qd]))[1][pick] @ lift, chart

    def mass(self, z: np.ndarray, chart: _OrbitChart) -> tuple[np.ndarray, _OrbitChart]:
        """N^T M N at (z, t = 0): the mass matrix in the chart's coordinates."""
        model, derivatives, p = self.context.prepared.model, self.context.prepared.chart, self.context.p
        assert derivatives is not None
        q, qd, chart = self.full_state(z, chart)
        basis = _null_basis(model.jacobian_matrix(0.0, q, p), list(chart.independent), list(chart.dependent))
        return basis.T @ _matrix(derivatives.mass(0.0, q, qd, p), model.n, model.n) @ basis, chart


_Orbit = _ReducedOrbit | _ChartOrbit


@dataclass(frozen=True)
class _Shot:
    """One iterate of the shooting: z(0), z(T), the monodromy matrix, the variational matrix at t = 0, the gap
    z(T) - z(0) as it was measured (before a rechart moved z), and the chart."""

    z: np.ndarray
    end: np.ndarray
    phi: np.ndarray
    state: np.ndarray
    gap: np.ndarray
    chart: _OrbitChart


def _gap_size(gap: np.ndarray, z: np.ndarray) -> float:
    return float(np.abs(gap).max(initial=0.0)) / max(1.0, float(np.abs(z).max(initial=0.0)))


def _shot(orbit: _Orbit, z: np.ndarray, chart: _OrbitChart) -> _Shot:
    end, phi, state, chart = orbit.period_map(z, chart)
    return _Shot(z, end, phi, state, end - z, chart)


def _shoot(orbit: _Orbit, z: np.ndarray, chart: _OrbitChart) -> _Shot:
    """Newton's method on the period map z -> z(T) - z(0) from z, at most SHOOTING_ITERATIONS steps."""
    shot = _shot(orbit, z, chart)
    for _ in range(SHOOTING_ITERATIONS):
        if _gap_size(shot.gap, shot.z) <= SHOOTING_TOLERANCE:
            break
        step = _shooting_step(shot.phi, shot.gap)
        shot, improved = _line_search(orbit, shot, step)
        if not improved:
            break
    return shot


def _shooting_step(phi: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """Newton's step -(Phi - I)^+ gap, without the directions where Phi - I vanishes to integration error.

    Those are resonances (a multiplier 1): following them would walk to an "orbit" at infinity whose gap is
    small only relative to its size. The threshold is relative to |Phi|, not to |Phi - I|, which may be all noise.
    """
    u, singular, vt = np.linalg.svd(phi - np.eye(len(gap)))
    kept = singular > _resonance_threshold(phi)
    return -(vt[kept].T @ ((u[:, kept].T @ gap) / singular[kept]))


def _resonance_threshold(phi: np.ndarray) -> float:
    return RESONANCE_TOLERANCE * max(1.0, float(np.linalg.norm(phi, 2)) if phi.size else 0.0)


def _line_search(orbit: _Orbit, shot: _Shot, step: np.ndarray) -> tuple[_Shot, bool]:
    """Newton's step, halved while it leaves the chart or does not bring z(T) closer to z(0); the shot taken (recharted
    where the chart changed) or, if none was better, the same shot with the chart's latest point."""
    chart = shot.chart
    for size in (1.0, 0.5, 0.25, 0.125, 0.0625):
        trial = shot.z + size * step
        try:
            trial_end, trial_phi, trial_state, chart = orbit.period_map(trial, chart)
        except LinearizeError:
            continue
        if _gap_size(trial_end - trial, trial) < _gap_size(shot.gap, shot.z):
            z, changed, chart = orbit.rechart(trial, chart)
            if changed:
                return _shot(orbit, z, chart), True
            return _Shot(z, trial_end, trial_phi, trial_state, trial_end - trial, chart), True
    return replace(shot, chart=chart), False


@dataclass(frozen=True)
class SweepPoint:
    """One value of a Floquet sweep: its linearization, or the message of the error that stopped it there."""

    parameter: str
    value: float
    result: Linearization | None
    error: str | None = None
    hint: str | None = None

    @property
    def failed(self) -> bool:
        """Whether the analysis failed at this value."""
        return self.result is None


def floquet_point(
    system: System, name: str, value: float, about: Mapping[str, float] | None = None, mu: float | None = None,
    parameters: Mapping[str, float] | None = None, prepared: Prepared | None = None,
) -> SweepPoint:
    """The Floquet analysis at one value of a swept parameter; a failure of the analysis there is recorded, not raised.

    What fails at one value (no periodic orbit, a singular matrix, an inconsistent start) is a SolveError; errors
    that would fail every value alike (an unknown name, a missing parameter value) are raised.
    """
    try:
        result = linearize(system, about=about, mu=mu, parameters={**dict(parameters or {}), name: float(value)}, floquet=True,
                           prepared=prepared)
    except SolveError as error:
        return SweepPoint(name, float(value), None, error.message, error.hint)
    return SweepPoint(name, float(value), result)


def floquet_sweep(
    system: System, name: str, values: Sequence[float], about: Mapping[str, float] | None = None, mu: float | None = None,
    parameters: Mapping[str, float] | None = None, prepared: Prepared | None = None,
) -> tuple[SweepPoint, ...]:
    """The Floquet analysis at each value of one parameter (the symbolic work done once), failed values marked."""
    prepared = prepared if prepared is not None else prepare(system)
    check_names(prepared.system, {name: 0.0}, {})
    return tuple(floquet_point(prepared.system, name, value, about, mu, parameters, prepared) for value in values)
