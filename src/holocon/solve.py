"""The motion of a system: consistent initial state, closed form where one exists, numerical integration.

Numerics: the index-1 equations of holocon.numeric are integrated with scipy's DOP853, one output
interval at a time; at the end of each interval the state is projected back onto the constraint
manifold (positions by Gauss-Newton steps with J, velocities onto J qd + df/dt = 0), so drift cannot
accumulate. The residuals reported are the ones measured *before* each projection.

The initial state is holocon.initial's, the closed form holocon.closed_form's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy
from scipy.integrate import solve_ivp

from holocon.cache import cached
from holocon.closed_form import ClosedForm, evaluate_on, find_closed_form
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END, INTEGRATOR, METHODS
from holocon.errors import SolveError, UsageError
from holocon.initial import (  # noqa: F401  (re-exported: callers import them from here)
    InconsistentInitialError,
    InitialState,
    check_names,
    consistent_initial_state,
    initial_values,
    parameter_values,
)
from holocon.load import as_system
from holocon.model import Solution, System, frozen_mapping
from holocon.numeric import NumericModel, build_numeric_model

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
    system = as_system(system)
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
        q = np.column_stack([evaluate_on(exprs[name], t, times) for name in names])
        qd = np.column_stack([evaluate_on(sympy.diff(exprs[name], t), t, times) for name in names])
        if all(name in exprs for name in system.multiplier_names):
            lam = np.column_stack([evaluate_on(exprs[name], t, times) for name in system.multiplier_names]) if model.m else np.zeros((len(times), 0))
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
            exact = evaluate_on(expr, t, times)
            scale = max(float(np.abs(exact).max()), 1e-300)
            worst = max(worst, float(np.abs(numeric - exact).max()) / scale if scale > 1e-12 else float(np.abs(numeric - exact).max()))
    return worst
