"""The motion of a system: consistent initial state, closed form where one exists, numerical integration.

Numerics: the index-1 equations of holocon.numeric are integrated with scipy's DOP853, one output
interval at a time; at the end of each interval the state is projected back onto the constraint
manifold (positions by Gauss-Newton steps with J, velocities onto J qd + df/dt = 0), so drift cannot
accumulate. The residuals reported are the ones measured *before* each projection.

Closed form: where the constraints are linear in the dependent coordinates they are eliminated, the
reduced Euler-Lagrange equations are formed, and sympy's dsolve is called only when they are linear with
constant coefficients (dsolve on nonlinear equations has unbounded cost).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy
from scipy.integrate import solve_ivp

from holocon.budget import stage
from holocon.cache import cached
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END, INTEGRATOR, METHODS
from holocon.derive import Kinematics, choose_manifold, euler_lagrange, lagrange_expressions, reduce_to_independent
from holocon.errors import SolveError, SystemFileError, UsageError
from holocon.expr import as_expr, did_you_mean, exact_number, to_text
from holocon.model import Solution, System, frozen_mapping
from holocon.numeric import NumericModel, build_numeric_model

# Given initial values may be off the manifold by rounding (x = 0.5, y = -0.866 for a unit rod):
# a projection that moves them by at most this fraction of their scale is accepted with a warning.
PROJECTION_TOLERANCE = 1e-3
NEWTON_ITERATIONS = 60
MAX_CLOSED_FORM_COORDINATES = 3


@dataclass(frozen=True)
class InitialState:
    """A consistent initial state and the notes on how it was obtained."""

    q: np.ndarray
    qd: np.ndarray
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ClosedForm:
    """Closed-form q(t) (and lambda_k(t) where they follow), or why there is none."""

    expressions: Mapping[str, sympy.Expr] | None
    reason: str = ""


class InconsistentInitialError(SolveError):
    """Initial values that violate a constraint by more than rounding."""


# ---------------------------------------------------------------------------------------------- input


def check_names(system: System, parameters: Mapping[str, object], initial: Mapping[str, object]) -> None:
    """Refuse --set / --initial names the system does not have, with the closest known name."""
    known = [p.name for p in system.parameters]
    for name in parameters:
        if name not in known:
            hint = did_you_mean(name, known) or f"the parameters of {system.name} are: {', '.join(known) or 'none'}"
            raise UsageError(f"--set {name}: '{system.name}' has no parameter '{name}'", hint)
    states = [q.name for q in system.coordinates] + [f"dot({q.name})" for q in system.coordinates]
    for name in initial:
        if name not in states:
            raise UsageError(
                f"--initial {name}: '{system.name}' has no coordinate or velocity '{name}'",
                did_you_mean(name, states) or f"use one of: {', '.join(states)}",
            )


def parameter_values(system: System, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """Parameter values from the file, overridden by `overrides`; a parameter with no value is an error."""
    overrides = dict(overrides or {})
    check_names(system, overrides, {})
    values: dict[str, float] = {}
    for parameter in system.parameters:
        value = overrides.get(parameter.name, parameter.value)
        if value is None:
            raise SystemFileError(
                f"parameter '{parameter.name}' has no value",
                system.position(f"parameters.{parameter.name}"),
                f"give it a value in the file or on the command line: --set {parameter.name}=VALUE",
            )
        if not math.isfinite(float(value)):
            raise UsageError(f"parameter '{parameter.name}' must be a finite number, got {value!r}")
        values[parameter.name] = float(value)
    return values


def initial_values(system: System, parameters: Mapping[str, float], overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """The file's `initial` values (evaluated with the parameters), overridden by `overrides`."""
    overrides = dict(overrides or {})
    check_names(system, {}, overrides)
    numbers = {p.symbol: sympy.Float(parameters[p.name]) for p in system.parameters}
    values: dict[str, float] = {}
    for key, expr in system.initial.items():
        try:
            value = float(as_expr(expr).xreplace(numbers).evalf())
        except TypeError:
            raise SystemFileError(f"the initial value of '{key}' is not a number", system.position(f"initial.{key}")) from None
        if not math.isfinite(value):
            raise SystemFileError(f"the initial value of '{key}' is not finite", system.position(f"initial.{key}"))
        values[key] = value
    values.update({key: float(value) for key, value in overrides.items()})
    return values


# -------------------------------------------------------------------------------- consistent initial state


def _rank(block: np.ndarray) -> int:
    """Numerical rank, with singular values below 1e-9 of the block's scale counted as zero."""
    return int(np.linalg.matrix_rank(block, tol=1e-9 * max(1.0, np.abs(block).max())))


def _numeric_rank(model: NumericModel, columns: Sequence[int], t: float, base: np.ndarray, free: Sequence[int], p: np.ndarray) -> int:
    """Rank of J[:, columns] at a few pseudo-random values of the free coordinates (the best one seen)."""
    rng = np.random.default_rng(20261213)
    best = 0
    for _ in range(3):
        q = base.copy()
        q[list(free)] = rng.uniform(-1.3, 1.7, size=len(free))
        block = model.jacobian_matrix(t, q, p)[:, list(columns)]
        if np.all(np.isfinite(block)):
            best = max(best, _rank(block))
    return best


def _first_full_rank(
    unknown: Sequence[int], preferred: Sequence[int], m: int, rank_of: Callable[[list[int]], int]
) -> list[int] | None:
    """The first m of the unknown indices (preferred ones first, at most 201 subsets tried) whose block has rank m."""
    if len(unknown) < m:
        return None
    ordered = [i for i in preferred if i in unknown] + [i for i in unknown if i not in preferred]
    for count, subset in enumerate(itertools.combinations(ordered, m)):
        if count > 200:
            break
        if rank_of(list(subset)) == m:
            return list(subset)
    return None


def _solvable_subset(model: NumericModel, unknown: Sequence[int], preferred: Sequence[int], t: float, base: np.ndarray, p: np.ndarray) -> list[int] | None:
    """m of the unknown coordinates whose Jacobian block is generically invertible, preferring `preferred`."""
    return _first_full_rank(unknown, preferred, model.m, lambda subset: _numeric_rank(model, subset, t, base, unknown, p))


def _newton(model: NumericModel, t: float, q: np.ndarray, columns: Sequence[int], p: np.ndarray) -> np.ndarray | None:
    """Gauss-Newton on f(q, t) = 0 moving only `columns` (minimum-norm steps); None if it does not converge."""
    q = q.copy()
    columns = list(columns)
    for _ in range(NEWTON_ITERATIONS):
        f = model.constraint_values(t, q, p)
        if not np.all(np.isfinite(f)):
            return None
        scale = max(1.0, float(np.abs(q).max(initial=0.0)))
        if np.abs(f).max() <= 1e-14 * scale:
            return q
        block = model.jacobian_matrix(t, q, p)[:, columns]
        if not np.all(np.isfinite(block)):
            return None
        step = np.linalg.lstsq(block, -f, rcond=None)[0]
        q[columns] += step
        if np.abs(step).max() <= 1e-15 * scale:
            break
    f = model.constraint_values(t, q, p)
    return q if np.all(np.isfinite(f)) and np.abs(f).max() <= 1e-11 * max(1.0, float(np.abs(q).max())) else None


def _roots(model: NumericModel, t: float, guess: np.ndarray, columns: Sequence[int], p: np.ndarray) -> list[np.ndarray]:
    """Distinct solutions for `columns` from several starting points (the constraints may allow several)."""
    scale = max(1.0, float(np.abs(guess).max(initial=0.0)))
    levels = sorted({0.0, 1.0, -1.0, scale, -scale})
    if len(columns) <= 4:
        starts = [np.array(point) for point in itertools.product(levels, repeat=len(columns))]
    else:
        rng = np.random.default_rng(7)
        starts = [np.zeros(len(columns))] + [rng.uniform(-scale, scale, len(columns)) for _ in range(300)]
    found: list[np.ndarray] = []
    for start in starts:
        q = guess.copy()
        q[list(columns)] = start
        root = _newton(model, t, q, columns, p)
        if root is not None and not any(np.abs(root - other).max() <= 1e-7 * scale for other in found):
            found.append(root)
    return found


def _describe_constraint(system: System, k: int) -> str:
    return f"constraint {k + 1} ({to_text(system.constraints[k])} = 0)"


def _project_given(
    model: NumericModel, t: float, guess: np.ndarray, given: Sequence[int], p: np.ndarray, names: Sequence[str], from_cli: bool
) -> tuple[np.ndarray, str]:
    """Project over-determined positions onto the manifold; refuse if that moves given values beyond rounding."""
    system = model.system
    residual = model.constraint_values(t, guess, p)
    worst = int(np.argmax(np.abs(residual)))
    projected = _newton(model, t, guess, range(model.n), p)
    scale = max(1.0, float(np.abs(guess).max()))
    moved = float(np.abs(projected - guess)[list(given)].max(initial=0.0)) if projected is not None else math.inf
    if moved > PROJECTION_TOLERANCE * scale:
        _refuse(system, f"the initial values violate {_describe_constraint(system, worst)}: residual {residual[worst]:.3g} at t = {t:g}"
                + (f"; the nearest consistent state is {moved:.3g} away" if math.isfinite(moved) else "; no consistent state was found near them"),
                from_cli)
    if moved <= 1e-12 * scale:
        return projected, ""  # consistent to double precision already: nothing worth a warning
    note = (
        f"initial values projected onto the constraints (moved by {moved:.2g}): "
        + ", ".join(f"{names[i]} = {projected[i]:.12g}" for i in given)
    )
    return projected, note


def _refuse(system: System, message: str, from_cli: bool) -> None:
    hint = "give fewer initial values: dependent coordinates and velocities are solved from the constraints"
    if from_cli:
        raise UsageError(message, hint)
    position = system.position("initial")
    raise SystemFileError(message, position, hint) if position else InconsistentInitialError(message, hint)


def consistent_initial_state(
    model: NumericModel, p: np.ndarray, values: Mapping[str, float], from_cli: Sequence[str] = (), t: float = 0.0
) -> InitialState:
    """Initial q and qd on the constraint manifold: given values kept, missing independent ones 0, dependent ones solved.

    Where the constraints allow several positions, the one of lowest potential energy is taken (a warning
    says so). Given values that over-determine the state are projected if that moves them by at most
    PROJECTION_TOLERANCE of their scale, else refused, naming the violated constraint.
    """
    system = model.system
    names = system.coordinate_names
    n, m = model.n, model.m
    q = np.array([values.get(name, 0.0) for name in names], dtype=float)
    qd = np.array([values.get(f"dot({name})", 0.0) for name in names], dtype=float)
    if not m:
        return InitialState(q, qd)
    warnings: list[str] = []
    given = [i for i, name in enumerate(names) if name in values]
    unknown = [i for i in range(n) if i not in given]
    preferred = [i for i, symbol in enumerate(system.coordinates) if system.independent is not None and symbol not in system.independent]
    positions_from_cli = any(names[i] in from_cli for i in given)

    subset = _solvable_subset(model, unknown, preferred, t, q, p)
    roots = _roots(model, t, q, subset, p) if subset else []
    if roots:
        energies = [float(model.potential(t, root, p)) for root in roots]
        lowest = min(energies)
        tolerance = 1e-9 * max(1.0, abs(lowest))
        candidates = [root for root, energy in zip(roots, energies) if energy <= lowest + tolerance]
        chosen = min(candidates, key=lambda root: float(np.abs(root[subset] - q[subset]).sum()))
        if len(roots) > 1:
            others = "; ".join(", ".join(f"{names[i]} = {root[i]:.6g}" for i in subset) for root in roots if root is not chosen)
            warnings.append(
                f"the constraints allow several initial positions; took {', '.join(f'{names[i]} = {chosen[i]:.6g}' for i in subset)}"
                f" (lowest potential energy) over {others}; give {', '.join(names[i] for i in subset)} in the initial values to choose"
            )
        q = chosen
    else:
        q, note = _project_given(model, t, q, given, p, names, positions_from_cli)
        if note:
            warnings.append(note)

    jacobian = model.jacobian_matrix(t, q, p)
    rate = model.rate_values(t, q, p)
    given_v = [i for i, name in enumerate(names) if f"dot({name})" in values]
    unknown_v = [i for i in range(n) if i not in given_v]
    chosen_v = _first_full_rank(unknown_v, (subset or []) + preferred, m, lambda cols: _rank(jacobian[:, cols]))
    if chosen_v is not None:
        others = [i for i in range(n) if i not in chosen_v]
        qd[chosen_v] = np.linalg.solve(jacobian[:, chosen_v], -(rate + jacobian[:, others] @ qd[others]))
    else:
        residual = jacobian @ qd + rate
        correction = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
        moved = float(np.abs(correction)[given_v].max(initial=0.0))
        scale = max(1.0, float(np.abs(qd).max()))
        if moved > PROJECTION_TOLERANCE * scale:
            worst = int(np.argmax(np.abs(residual)))
            _refuse(system, f"the initial velocities violate the time derivative of {_describe_constraint(system, worst)}:"
                    f" residual {residual[worst]:.3g} at t = {t:g}", any(f"dot({names[i]})" in from_cli for i in given_v))
        qd = qd - correction
        if moved > 1e-12 * scale:
            warnings.append(
                f"initial velocities projected onto the velocity constraints (moved by {moved:.2g}): "
                + ", ".join(f"dot({names[i]}) = {qd[i]:.12g}" for i in given_v)
            )
    return InitialState(q, qd, tuple(warnings))


# --------------------------------------------------------------------------------------------- numerics


class _IntegrationFailure(Exception):
    def __init__(self, time: float, reason: str) -> None:
        super().__init__(reason)
        self.time = time
        self.reason = reason


def project(model: NumericModel, t: float, q: np.ndarray, qd: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nearest state on the manifold: Gauss-Newton on f(q, t) = 0, then qd onto J qd + df/dt = 0 (minimum norm)."""
    if not model.m:
        return q, qd
    q = q.copy()
    for _ in range(8):
        f = model.constraint_values(t, q, p)
        if np.abs(f).max() <= 1e-15 * max(1.0, float(np.abs(q).max())):
            break
        q -= np.linalg.lstsq(model.jacobian_matrix(t, q, p), f, rcond=None)[0]
    jacobian = model.jacobian_matrix(t, q, p)
    qd = qd - np.linalg.lstsq(jacobian, jacobian @ qd + model.rate_values(t, q, p), rcond=None)[0]
    return q, qd


@dataclass(frozen=True)
class _Path:
    q: np.ndarray  # samples x n
    qd: np.ndarray
    multipliers: np.ndarray  # samples x m, lambda_k (not the scaled Lambda_k)
    diagnostics: dict[str, object]


def _integrate(
    model: NumericModel, mu: float, p: np.ndarray, state: InitialState, times: np.ndarray, rtol: float, atol: float
) -> _Path:
    """DOP853 over each output interval, projecting onto the manifold at its end."""
    n = model.n
    evaluations = 0

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        try:
            qdd, _ = model.accelerations(t, y[:n], y[n:], mu, p)
        except np.linalg.LinAlgError:
            raise _IntegrationFailure(t, "the equations of motion are singular here (the augmented matrix [M -J^T; J 0] cannot be inverted)") from None
        if not np.all(np.isfinite(qdd)):
            raise _IntegrationFailure(t, "the accelerations are not finite (a singular or overflowing expression)")
        return np.concatenate([y[n:], qdd])

    qs, qds = [state.q], [state.qd]
    position_residual = velocity_residual = correction = 0.0
    q, qd = state.q, state.qd
    for start, end in zip(times[:-1], times[1:]):
        try:
            with np.errstate(all="ignore"):
                result = solve_ivp(rhs, (start, end), np.concatenate([q, qd]), method=INTEGRATOR, rtol=rtol, atol=atol)
        except _IntegrationFailure as failure:
            raise SolveError(f"the integration failed at t = {failure.time:.6g}: {failure.reason}", "check the system near that state") from None
        if result.status != 0 or not np.all(np.isfinite(result.y[:, -1])):
            reached = float(result.t[-1]) if len(result.t) else float(start)
            raise SolveError(
                f"the integration failed at t = {reached:.6g}: {result.message}",
                "loosen --rtol/--atol, shorten --t-end, or check the system for a singularity",
            )
        y = result.y[:, -1]
        f, g = model.residuals(end, y[:n], y[n:], p)
        position_residual = max(position_residual, float(np.abs(f).max(initial=0.0)))
        velocity_residual = max(velocity_residual, float(np.abs(g).max(initial=0.0)))
        q, qd = project(model, end, y[:n], y[n:], p)
        correction = max(correction, float(np.abs(np.concatenate([q, qd]) - y).max()))
        qs.append(q)
        qds.append(qd)
    q_samples, qd_samples = np.array(qs), np.array(qds)
    multipliers = _multipliers(model, mu, p, times, q_samples, qd_samples)
    diagnostics: dict[str, object] = {
        "method": INTEGRATOR,
        "rtol": rtol,
        "atol": atol,
        "rhs_evaluations": evaluations,
        "max_constraint_residual": position_residual,
        "max_velocity_constraint_residual": velocity_residual,
        "residuals_measured": "at each sample, before the projection onto the constraint manifold",
        "drift_control": "projection onto the constraint manifold after each output interval",
        "max_projection_correction": correction,
    }
    return _Path(q_samples, qd_samples, multipliers, diagnostics)


def _multipliers(model: NumericModel, mu: float, p: np.ndarray, times: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    rows = []
    for t, qi, qdi in zip(times, q, qd):
        try:
            _, scaled = model.accelerations(float(t), qi, qdi, mu, p)
        except np.linalg.LinAlgError:
            scaled = np.full(model.m, np.nan)
        rows.append(scaled * math.exp(mu * t))
    return np.array(rows).reshape(len(times), model.m)


def _energy_drift(model: NumericModel, p: np.ndarray, times: np.ndarray, q: np.ndarray, qd: np.ndarray) -> float:
    """max |h(t) - h(0)| relative to max(|h(0)|, |T|, |V(t) - V(0)|) over the samples (|h(0)| is 0 for a disk at rest)."""
    h = np.array([float(model.energy(float(t), qi, qdi, p)) for t, qi, qdi in zip(times, q, qd)])
    v = np.array([float(model.potential(float(t), qi, p)) for t, qi in zip(times, q)])
    scale = max(abs(float(h[0])), float(np.abs(h - v).max()), float(np.abs(v - v[0]).max()), 1e-300)
    return float(np.abs(h - h[0]).max() / scale)


# ------------------------------------------------------------------------------------------ closed form


def find_closed_form(system: System, mu: float, parameters: Mapping[str, float], state: InitialState) -> ClosedForm:
    """q(t) for every coordinate (and lambda_k(t)) where the reduced equations are linear with constant coefficients."""
    kin = Kinematics.of(system)
    t = system.time
    n, m = len(kin.q), len(system.constraints)
    jacobian = sympy.Matrix(list(system.constraints)).jacobian(list(kin.q)) if m else sympy.zeros(0, n)
    manifold = choose_manifold(system, kin, jacobian)
    dependent = dict(manifold.dependent_coordinates)
    if m and len(dependent) != m:
        return ClosedForm(None, "the constraints cannot be solved explicitly for the dependent coordinates")
    independent = list(manifold.independent)
    if len(independent) > MAX_CLOSED_FORM_COORDINATES:
        return ClosedForm(None, f"more than {MAX_CLOSED_FORM_COORDINATES} independent coordinates")
    numbers = {p.symbol: exact_number(parameters[p.name]) for p in system.parameters}
    numbers[system.mu] = exact_number(mu)
    index = {q: i for i, q in enumerate(kin.q)}
    reduction = reduce_to_independent(system, independent, dependent)
    ind_qd, ind_qdd = list(reduction.kinematics.qd), list(reduction.kinematics.qdd)
    equations = [
        sympy.expand((e - force).xreplace(numbers))
        for e, force in zip(lagrange_expressions(reduction.lagrangian0, reduction.kinematics, system.mu), reduction.forces)
    ]
    state_symbols = independent + ind_qd + ind_qdd
    for equation in equations:
        if not equation.is_polynomial(*state_symbols) or sympy.Poly(equation, *state_symbols).total_degree() > 1:
            return ClosedForm(None, "the reduced equations of motion are nonlinear")
        if any(sympy.diff(equation, s).has(t) for s in state_symbols):
            return ClosedForm(None, "the reduced equations of motion have time-dependent coefficients")
    functions = {q: sympy.Function(q.name)(t) for q in independent}
    replace = {}
    for q, qd, qdd in zip(independent, ind_qd, ind_qdd):
        replace.update({qdd: functions[q].diff(t, 2), qd: functions[q].diff(t), q: functions[q]})
    odes = [sympy.Eq(equation.xreplace(replace), 0) for equation in equations]
    targets = [functions[q] for q in independent]
    ics = {}
    for q in independent:
        i = index[q]
        ics[functions[q].subs(t, 0)] = exact_number(state.q[i])
        ics[functions[q].diff(t).subs(t, 0)] = exact_number(state.qd[i])
    with stage("finding the closed form"):
        try:
            if len(odes) == 1:
                # The check above already proved linearity with constant coefficients; naming the hint makes
                # dsolve classify once (a full classify_ode tries every hint and costs seconds).
                solved = _dsolve_linear(odes[0], targets[0], ics)
                if solved is None:
                    return ClosedForm(None, "sympy does not classify the reduced equation as linear with constant coefficients")
            else:
                solved = sympy.dsolve(odes, targets, ics=ics)
        except (NotImplementedError, ValueError, TypeError) as error:
            return ClosedForm(None, f"sympy's dsolve could not solve the reduced equations ({error})")
    solved = solved if isinstance(solved, list) else [solved]
    paths = {eq.lhs: eq.rhs for eq in solved}
    if any(functions[q] not in paths for q in independent) or any(rhs.has(*functions.values()) for rhs in paths.values()):
        return ClosedForm(None, "sympy's dsolve gave no explicit solution")
    values = {q: paths[functions[q]] for q in independent}
    for q, expr in dependent.items():
        values[q] = expr.xreplace(numbers).xreplace(values)
    result = {q.name: _tidy_closed(values[q]) for q in kin.q}
    result.update(_closed_multipliers(system, kin, jacobian, manifold, numbers, values))
    return ClosedForm(frozen_mapping({name: _numeric(expr) for name, expr in result.items()}))


def _dsolve_linear(ode: sympy.Eq, function: sympy.Expr, ics: dict) -> sympy.Eq | None:
    """dsolve with the constant-coefficient hint that matches (homogeneous first), or None."""
    for hint in ("nth_linear_constant_coeff_homogeneous", "nth_linear_constant_coeff_undetermined_coefficients",
                 "nth_linear_constant_coeff_variation_of_parameters"):
        try:
            return sympy.dsolve(ode, function, hint=hint, ics=ics)
        except ValueError as error:
            if "match hint" in str(error):
                continue
            raise
    return None


def _closed_multipliers(system, kin, jacobian, manifold, numbers, values) -> dict[str, sympy.Expr]:
    """lambda_k(t) from the rows of the dependent coordinates: J_S^T Lambda = E_S - Q_S, lambda = Lambda exp(mu t)."""
    m = len(system.constraints)
    if not m:
        return {}
    t = system.time
    rows = [i for i, q in enumerate(kin.q) if q not in manifold.independent]
    paths = {}
    for i, q in enumerate(kin.q):
        paths[kin.qdd[i]] = sympy.diff(values[q], t, 2)
        paths[kin.qd[i]] = sympy.diff(values[q], t)
    for i, q in enumerate(kin.q):
        paths[q] = values[q]
    equations = euler_lagrange(system, kin, system.mu)
    rhs = sympy.Matrix([(equations[i] - system.forces[i]).xreplace(numbers).xreplace(paths) for i in rows])
    block = jacobian.extract(list(range(m)), rows).T.xreplace(numbers).xreplace(paths)
    if block.det() == 0:
        return {}
    scaled = block.LUsolve(rhs)
    grow = sympy.exp(numbers[system.mu] * t)
    return {name: _tidy_closed(grow * scaled[k]) for k, name in enumerate(system.multiplier_names)}


def _tidy_closed(expr: sympy.Expr) -> sympy.Expr:
    """A sum of terms with their exponentials merged: c1*t + c0 + c2*exp(k*t) reads best for these solutions."""
    return sympy.powsimp(sympy.expand(expr), combine="exp")


def _numeric(expr: sympy.Expr) -> sympy.Expr:
    """Every number as a double-precision Float (inside exp too), so that JSON and tables show numbers."""
    return sympy.nfloat(expr, n=17)


def _evaluate(expr: sympy.Expr, t: sympy.Symbol, times: np.ndarray) -> np.ndarray:
    function = sympy.lambdify(t, expr, modules="numpy")
    return np.broadcast_to(np.asarray(function(times), dtype=float), times.shape).copy()


# ------------------------------------------------------------------------------------------------ solve


def solve(
    system: System,
    *,
    mu: float | None = None,
    parameters: Mapping[str, float] | None = None,
    initial: Mapping[str, float] | None = None,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    method: str = "auto",
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    model: NumericModel | None = None,
    use_cache: bool = False,
) -> Solution:
    """Solve a system for one mu: consistent initial state, closed form where possible, DOP853 otherwise/as a check.

    `parameters` and `initial` override the file's values; an override that violates the constraints is the
    caller's mistake (UsageError), a file value that does is the file's (SystemFileError).
    """
    if method not in METHODS:
        raise UsageError(f"unknown method '{method}'", f"use one of: {', '.join(METHODS)}")
    if not t_end > 0 or not math.isfinite(t_end):
        raise UsageError(f"the end time must be a positive number, got {t_end!r}")
    if samples < 2:
        raise UsageError(f"at least 2 samples are needed, got {samples}")
    mu = system.mu_value if mu is None else float(mu)
    if not math.isfinite(mu):
        raise UsageError(f"mu must be a finite number, got {mu!r}")
    values = parameter_values(system, parameters)
    model = model or build_numeric_model(system)
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    state = consistent_initial_state(model, p, initial_values(system, values, initial), list(initial or {}))
    times = np.linspace(0.0, float(t_end), int(samples))

    closed = cached(
        "closed-form", system,
        {"mu": repr(mu), "parameters": {k: repr(v) for k, v in values.items()}, "q": state.q.tolist(), "qd": state.qd.tolist()},
        lambda: find_closed_form(system, mu, values, state), ClosedForm, use_cache=use_cache,
    )
    if method == "closed-form" and closed.expressions is None:
        raise SolveError(f"no closed form for '{system.name}': {closed.reason}", "use --method numeric or auto")
    use_closed = closed.expressions is not None and method != "numeric"
    path = _integrate(model, mu, p, state, times, rtol, atol) if method != "closed-form" else None

    names = system.coordinate_names
    diagnostics: dict[str, object]
    if use_closed:
        exprs = closed.expressions
        t = system.time
        q = np.column_stack([_evaluate(exprs[name], t, times) for name in names])
        qd = np.column_stack([_evaluate(sympy.diff(exprs[name], t), t, times) for name in names])
        if all(name in exprs for name in system.multiplier_names):
            lam = np.column_stack([_evaluate(exprs[name], t, times) for name in system.multiplier_names]) if model.m else np.zeros((len(times), 0))
        else:
            lam = _multipliers(model, mu, p, times, q, qd)
        residuals = [model.residuals(float(ti), qi, qdi, p) for ti, qi, qdi in zip(times, q, qd)]
        diagnostics = {
            "method": "closed-form",
            "max_constraint_residual": max((float(np.abs(f).max(initial=0.0)) for f, _ in residuals), default=0.0),
            "max_velocity_constraint_residual": max((float(np.abs(g).max(initial=0.0)) for _, g in residuals), default=0.0),
        }
        if path is not None:
            diagnostics["numeric_check"] = {
                key: path.diagnostics[key] for key in ("method", "rtol", "atol", "rhs_evaluations", "max_constraint_residual", "max_velocity_constraint_residual")
            }
    else:
        q, qd, lam = path.q, path.qd, path.multipliers
        diagnostics = dict(path.diagnostics)
    if path is not None and closed.expressions is not None:
        diagnostics["closed_form_max_relative_deviation"] = _deviation(closed.expressions, system.time, names, times, path)
    if mu == 0 and model.conservative:
        diagnostics["energy_relative_drift"] = _energy_drift(model, p, times, q, qd)
    if closed.expressions is None and closed.reason:
        diagnostics["closed_form_note"] = closed.reason

    sample_map: dict[str, tuple[float, ...]] = {}
    for i, name in enumerate(names):
        sample_map[name] = tuple(float(v) + 0.0 for v in q[:, i])
    for i, name in enumerate(names):
        sample_map[f"dot({name})"] = tuple(float(v) + 0.0 for v in qd[:, i])
    for k, name in enumerate(system.multiplier_names):
        sample_map[name] = tuple(float(v) + 0.0 for v in lam[:, k])
    initial_used = {name: float(state.q[i]) + 0.0 for i, name in enumerate(names)}
    initial_used.update({f"dot({name})": float(state.qd[i]) + 0.0 for i, name in enumerate(names)})
    return Solution(
        system=system,
        mu=mu,
        parameters=frozen_mapping(values),
        initial=frozen_mapping(initial_used),
        times=tuple(float(v) for v in times),
        samples=frozen_mapping(sample_map),
        closed_form=closed.expressions,
        diagnostics=frozen_mapping(diagnostics),
        warnings=state.warnings,
    )


def _deviation(exprs: Mapping[str, sympy.Expr], t: sympy.Symbol, names: Sequence[str], times: np.ndarray, path: _Path) -> float:
    """max over coordinates and velocities of max|numeric - closed| / max|closed| (norm-wise relative error)."""
    worst = 0.0
    for i, name in enumerate(names):
        for numeric, expr in ((path.q[:, i], exprs[name]), (path.qd[:, i], sympy.diff(exprs[name], t))):
            exact = _evaluate(expr, t, times)
            scale = max(float(np.abs(exact).max()), 1e-300)
            worst = max(worst, float(np.abs(numeric - exact).max()) / scale if scale > 1e-12 else float(np.abs(numeric - exact).max()))
    return worst
