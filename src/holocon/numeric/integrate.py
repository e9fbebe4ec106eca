"""The motion of a system: consistent initial state, closed form where one exists, numerical integration.

Numerics: the index-1 equations of holocon.numeric.model are integrated by one scipy OdeSolver run over the whole
interval (DOP853 by default), stepped by hand: samples and plot points come from the solver's dense output,
and after every step the constraint residuals are measured; when they exceed PROJECTION_THRESHOLD the state
is projected back onto the constraint manifold (positions by Gauss-Newton steps with J, velocities onto
J qd + df/dt = 0) and the solver restarts from there, so drift cannot accumulate. Every sample is projected
too; the residuals reported are the ones measured *before* any projection. BLAS is limited to one thread for
the integration (threadpoolctl, scoped: the caller's process keeps its own settings), because the per-step
linear systems are small and a multithreaded BLAS on a busy machine made them 100 times slower.

Integrator "auto" starts with DOP853 and watches for stiffness: when the evaluations would exceed
STIFF_EVALUATIONS over the interval, or the step size collapses, it estimates the spectral radius rho of the
right-hand side's Jacobian (power iteration on finite differences); if h rho is at DOP853's stability
limit, the step size is bounded by stability, not accuracy, and the integration continues with LSODA (ODEPACK:
BDF while the problem is stiff) from that point, with a note in the diagnostics. LSODA, not scipy's Radau or BDF:
on a pendulum carrying a mass on a spring of k = 1e8 at rtol 1e-10 it finished in 22,000 evaluations, where
DOP853 took 1,040,000 and Radau and BDF had covered less than 5 % of the interval after 300,000.

The initial state is holocon.numeric.initial's, the closed form holocon.symbolic.closed_form's (cached as generated code, so
that a cached solve evaluates it without sympy).
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from holocon.defaults import (
    DEFAULT_ATOL,
    DEFAULT_RTOL,
    DEFAULT_SAMPLES,
    DEFAULT_T_END,
    EVALUATORS,
    INTEGRATOR,
    INTEGRATORS,
    METHODS,
)
from holocon.errors import SolveError, UsageError
from holocon.limits import MAX_SAMPLES, check_count, check_samples, check_solution_size
from holocon.model import Solution, frozen_mapping
from holocon.numeric.initial import (  # noqa: F401  (re-exported: callers import them from here)
    InconsistentInitialError,
    InitialState,
    check_names,
    consistent_initial_state,
    initial_values,
    parameter_values,
)
from holocon.numeric.jit import DECISION_STEPS, CompiledDerivative, Costs, compile_derivative
from holocon.numeric.jit import costs as jit_costs
from holocon.numeric.model import (
    NumericModel,
    SystemInfo,
    build_numeric_model,
    check_closed_code,
    function_from_source,
    system_info,
)
from holocon.numeric.projection import project  # also imported from here by callers

if TYPE_CHECKING:
    from holocon.model import System

PROJECTION_THRESHOLD = 1e-10  # residual (relative to max(1, |q|), resp. |qd|) above which the state is projected
# The other methods are of lower order (LSODA's BDF, Radau: at most 5) and drift past 1e-10 within a step or
# two; a projection restarts them at order 1, so they are projected at 1e-8 (measured on the stiff spring:
# 59,000 projections and 334,000 evaluations at 1e-10).
PROJECTION_THRESHOLD_LOW_ORDER = 1e-8
STIFF_EVALUATIONS = 50_000  # evaluations over the interval, extrapolated, that call for a stiffness test (24 evaluations)
STIFF_STEP = 1e-7  # a step below this fraction of the interval calls for one too
STIFF_RATIO = 2.5  # h rho at or above this: the step size is bounded by stability (DOP853's limit is ~3-6)
STIFF_INTEGRATOR = "LSODA"  # measured: 40x fewer evaluations than Radau or BDF on the stiff spring at rtol 1e-10
EXPLICIT_RUNGE_KUTTA = ("DOP853", "RK45", "RK23")  # scipy methods whose steps call solver.fun alone

# --------------------------------------------------------------------------------------------- numerics


class _IntegrationFailure(Exception):
    def __init__(self, time: float, reason: str) -> None:
        super().__init__(reason)
        self.time = time
        self.reason = reason


def _not_evaluable(t: float, error: ArithmeticError) -> _IntegrationFailure:
    # the generated code runs on Python floats, which raise where numpy would give inf or nan
    return _IntegrationFailure(t, f"the equations of motion cannot be evaluated here ({error}: a parameter value or the state "
                                  "makes a denominator 0 or a power overflow)")


@dataclass(frozen=True)
class _Path:
    q: np.ndarray  # samples x n
    qd: np.ndarray
    multipliers: np.ndarray  # samples x m, lambda_k (not the scaled Lambda_k)
    diagnostics: dict[str, object]
    dense_q: np.ndarray | None = None  # plot points x n, unprojected (straight from the dense output)
    dense_qd: np.ndarray | None = None


def single_threaded_blas() -> contextlib.AbstractContextManager:
    """BLAS limited to one thread inside the block (threadpoolctl), restored after it; no effect without threadpoolctl."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a declared dependency
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _solver_class(name: str) -> type:
    from scipy.integrate import BDF, LSODA, RK23, RK45, Radau

    from holocon.numeric.stepper import LeanDOP853  # scipy's DOP853, its steps with fewer calls (the same numbers)

    return {"DOP853": LeanDOP853, "RK45": RK45, "RK23": RK23, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}[name]


def _spectral_radius(rhs: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray, f0: np.ndarray) -> float:
    """|largest eigenvalue| of d rhs/dy at (t, y), by power iteration on directional finite differences."""
    rng = np.random.default_rng(13)
    v = rng.standard_normal(y.shape)
    v /= np.linalg.norm(v)
    scale = max(1.0, float(np.linalg.norm(y)))
    growth: list[float] = []
    for _ in range(24):
        eps = 1e-7 * scale
        w = (rhs(t, y + eps * v) - f0) / eps
        norm = float(np.linalg.norm(w))
        if not math.isfinite(norm) or norm == 0.0:
            break
        growth.append(norm)
        v = w / norm
    # a complex pair makes single ratios oscillate; the geometric mean of the last ones is |lambda|
    tail = growth[len(growth) // 2 :] or [0.0]
    return float(np.exp(np.mean(np.log(np.maximum(tail, 1e-300)))))


def _integrate(
    model: NumericModel, mu: float, p: np.ndarray, state: InitialState, times: np.ndarray, rtol: float, atol: float,
    integrator: str = "auto", plot_times: np.ndarray | None = None, evaluator: str = "auto",
) -> _Path:
    """One OdeSolver run over [times[0], times[-1]], projected where the residuals grow (see the module docstring)."""
    plot = np.asarray(plot_times, dtype=float) if plot_times is not None else np.zeros(0)
    run = _Run(model, mu, p, times, plot, rtol, atol, integrator, float(times[0]), float(times[-1]), tuple(p.tolist()), evaluator)
    with single_threaded_blas(), np.errstate(all="ignore"):
        return _integrate_steps(run, state)


@dataclass(frozen=True)
class _Run:
    """What one integration is asked for."""

    model: NumericModel
    mu: float
    p: np.ndarray
    times: np.ndarray  # the sample times, times[0] the start
    plot: np.ndarray  # plot times (dense output), possibly none
    rtol: float
    atol: float
    integrator: str  # "auto" or a scipy method name
    t0: float
    t_end: float
    # p as Python floats, converted once: the generated functions take them so, and the residuals of every step
    # would otherwise convert the 100-chain's 201 parameters again each time
    floats: tuple[float, ...] = ()
    evaluator: str = "auto"  # one of EVALUATORS


@dataclass(frozen=True)
class _Drift:
    """The largest constraint residuals measured (before any projection) and what projecting them took."""

    position: float = 0.0
    velocity: float = 0.0
    correction: float = 0.0  # largest |projected state - state|
    projections: int = 0  # projections of a step (samples are always projected, and not counted)

    def measured(self, position: float, velocity: float) -> _Drift:
        """With one more pair of residuals."""
        return _Drift(max(self.position, position), max(self.velocity, velocity), self.correction, self.projections)

    def corrected(self, correction: float, projections: int = 0) -> _Drift:
        """With one more projection's correction."""
        return _Drift(self.position, self.velocity, max(self.correction, correction), self.projections + projections)


class _RightHandSide:
    """d(q, qd)/dt for the solver; counts its evaluations and keeps the latest (FSAL methods reuse it for residuals).

    It evaluates with numpy (the dynamics output and the model's structured solve) until `compile` gives it a heyoka
    compiled function (holocon.numeric.jit), and with numpy again after `uncompile`.
    """

    __slots__ = ("compile_seconds", "compiled", "compiled_from", "derivative", "evaluations", "function", "last_t", "last_values", "last_y", "n",
                 "outputs", "pars", "returned_at", "size", "solve_values", "time_dependent", "values", "zeros")

    def __init__(self, model: NumericModel, values: Callable[[float, np.ndarray], Any]) -> None:
        self.n, self.size = model.n, 2 * model.n
        self.values = values  # the dynamics evaluator for the run's mu and parameters
        self.solve_values = model._solver.solve
        self.zeros = np.zeros(model.n)
        self.evaluations = 0
        self.last_t: float | None = None
        self.last_y: np.ndarray | None = None
        self.last_values: Any = None
        self.compiled: CompiledDerivative | None = None
        self.compiled_from: int | None = None  # the evaluation count when the compiled function took over
        self.compile_seconds = 0.0
        self.returned_at: float | None = None  # the time at which the solve returned to numpy, if it did
        # the compiled function's call, unpacked and positional: heyoka's keyword arguments cost more per call
        self.function: Any = None
        self.outputs, self.pars, self.time_dependent = np.zeros(0), None, False
        self.derivative = self.outputs  # outputs[:2n]: (qd, qdd)

    def compile(self, compiled: CompiledDerivative) -> None:
        """Evaluate with `compiled` from now on."""
        self.compiled, self.compiled_from, self.compile_seconds = compiled, self.evaluations, compiled.seconds
        self.function, self.pars, self.time_dependent = compiled.function, compiled.pars, compiled.time_dependent
        self.outputs = np.empty(compiled.size)
        self.derivative = self.outputs[: self.size]
        self.last_t = self.last_y = None

    def uncompile(self, t: float) -> None:
        """Evaluate with numpy from time t on."""
        self.compiled, self.returned_at = None, t
        self.last_t = self.last_y = None

    def __call__(self, t: float, y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """d(q, qd)/dt at (t, y), written into `out` when given (a stage row of the stepper: no copy) and returned."""
        self.evaluations += 1
        n = self.n
        result = np.empty(self.size) if out is None else out
        if self.compiled is not None:
            if not y.flags.c_contiguous:  # a column of the implicit methods' finite-difference Jacobian
                y = np.ascontiguousarray(y)
            if self.time_dependent:
                self.function(y, self.outputs, self.pars, t)
            else:
                self.function(y, self.outputs, self.pars)
            result[...] = self.derivative
            qdd, values = result[n:], self.outputs
        else:
            try:
                values = self.values(t, y)
            except (ZeroDivisionError, OverflowError) as error:
                raise _not_evaluable(t, error) from None
            result[:n] = y[n:]
            try:
                qdd, _ = self.solve_values(values, result[n:])
            except np.linalg.LinAlgError:
                raise _IntegrationFailure(t, "the equations of motion are singular here (the augmented matrix [M -J^T; J 0] cannot be inverted)") from None
        # qdd . 0 is 0 exactly when every entry is finite and NaN otherwise: one call instead of isfinite and all
        # (the method: 1.2 against 2.3 us for the @ operator, measured)
        if not math.isfinite(qdd.dot(self.zeros)):
            raise _IntegrationFailure(t, "the accelerations are not finite (a singular or overflowing expression)")
        self.last_t, self.last_y, self.last_values = t, y, values
        return result

    def compiled_residuals(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """f, J qd + df/dt and the pivots at (t, y) from the compiled function's latest outputs, if they are at (t, y)."""
        if self.compiled is None or self.last_t != t or self.last_y is not y:
            return None
        f, g, pivots = self.compiled.residual_slices()
        return self.outputs[f], self.outputs[g], self.outputs[pivots]


def _residuals(run: _Run, rhs: _RightHandSide, t: float, y: np.ndarray) -> tuple[float, float]:
    """|f| relative to max(1, |q|) and |J qd + df/dt| relative to max(1, |qd|) at (t, y)."""
    model, p, n = run.model, run.floats, run.model.n
    if not model.m:
        return 0.0, 0.0
    q, qd = y[:n], y[n:]
    compiled = rhs.compiled_residuals(t, y)
    if compiled is not None:  # the compiled function's latest outputs are at this state
        f, g, _ = compiled
    elif rhs.last_t == t and rhs.last_y is y:  # the solver's latest evaluation: J qd from its values, no J built
        f = model.constraint_values(t, q, p)
        g = model._solver.jacobian_times(rhs.last_values, qd) + model.rate_values(t, q, p)
    else:
        f = model.constraint_values(t, q, p)
        g = model.jacobian_matrix(t, q, p) @ qd + model.rate_values(t, q, p)
    return (float(np.abs(f).max()) / max(1.0, float(np.abs(q).max())),
            float(np.abs(g).max()) / max(1.0, float(np.abs(qd).max())))


class _Samples:
    """The sample and plot arrays, filled in time order from each step's dense output."""

    def __init__(self, run: _Run, state: InitialState) -> None:
        n = run.model.n
        self.q, self.qd = np.empty((len(run.times), n)), np.empty((len(run.times), n))
        self.q[0], self.qd[0] = state.q, state.qd
        self.dense = np.empty((len(run.plot), 2 * n))
        self.next_sample, self.next_plot = 1, 0
        while self.next_plot < len(run.plot) and run.plot[self.next_plot] <= run.t0:
            self.dense[self.next_plot] = np.concatenate([state.q, state.qd])
            self.next_plot += 1

    def missing(self, run: _Run) -> bool:
        """Whether sample times are left."""
        return self.next_sample < len(run.times)

    def take(self, run: _Run, rhs: _RightHandSide, solver: Any, t_new: float, y_new: np.ndarray, drift: _Drift) -> _Drift:
        """The samples and plot points up to t_new; every sample measured and projected."""
        times, plot, n = run.times, run.plot, run.model.n
        inside = self.next_sample < len(times) and times[self.next_sample] <= t_new
        inside_plot = self.next_plot < len(plot) and plot[self.next_plot] <= t_new
        interpolant = solver.dense_output() if inside or inside_plot else None
        while self.next_sample < len(times) and times[self.next_sample] <= t_new:
            t = float(times[self.next_sample])
            y = y_new if t == t_new else interpolant(t)
            drift = drift.measured(*(_residuals(run, rhs, t, y) if t != t_new else (0.0, 0.0)))
            q, qd = project(run.model, t, y[:n], y[n:], run.floats) if run.model.m else (y[:n], y[n:])
            drift = drift.corrected(float(np.abs(np.concatenate([q, qd]) - y).max()))
            self.q[self.next_sample], self.qd[self.next_sample] = q, qd
            self.next_sample += 1
        while self.next_plot < len(plot) and plot[self.next_plot] <= t_new:
            self.dense[self.next_plot] = y_new if plot[self.next_plot] == t_new else interpolant(float(plot[self.next_plot]))
            self.next_plot += 1
        return drift


def _start(run: _Run, method: str, rhs: _RightHandSide, t: float, y: np.ndarray, first_step: float | None) -> Any:
    """A scipy OdeSolver of `method` from (t, y) to the end time."""
    options: dict[str, Any] = {"rtol": run.rtol, "atol": run.atol}
    if first_step is not None:
        options["first_step"] = min(first_step, run.t_end - t)
    solver = _solver_class(method)(rhs, t, y, run.t_end, **options)
    if method in EXPLICIT_RUNGE_KUTTA:
        # scipy's wrapper around rhs counts calls and converts the result with numpy.asarray; rhs counts its own
        # calls and returns a new float array of y's shape, so the Runge-Kutta steps call it directly (the same
        # numbers, two Python calls fewer per evaluation). Stiff methods keep the wrapper they were built with.
        solver.fun = rhs
        if hasattr(solver, "fills_rows"):  # holocon's DOP853: rhs writes each inner stage straight into its row of K
            solver.fills_rows = True
    return solver


def _projection_threshold(method: str) -> float:
    return PROJECTION_THRESHOLD if method == INTEGRATOR else PROJECTION_THRESHOLD_LOW_ORDER


def _needs_stiffness_test(run: _Run, rhs: _RightHandSide, solver: Any, t_new: float) -> bool:
    """Whether the evaluations, extrapolated over the interval, or the step size call for a stiffness test."""
    span = max(t_new - run.t0, 1e-300)
    expected = rhs.evaluations * (run.t_end - run.t0) / span
    return expected > STIFF_EVALUATIONS or solver.step_size < STIFF_STEP * (run.t_end - run.t0)


def _stiffness_note(rhs: _RightHandSide, solver: Any, t_new: float, y_new: np.ndarray, steps: int) -> str | None:
    """The note of a switch to STIFF_INTEGRATOR if h rho is at DOP853's stability limit at (t_new, y_new), else None."""
    rho = _spectral_radius(rhs, t_new, y_new, rhs(t_new, y_new))
    if solver.step_size * rho < STIFF_RATIO:
        return None
    return (f"stiff: {INTEGRATOR} took {steps} steps and {rhs.evaluations} evaluations to t = {t_new:.6g} "
            f"(step {solver.step_size:.3g}, spectral radius {rho:.3g}, h*rho = {solver.step_size * rho:.2f}, "
            f"its stability limit); continued with {STIFF_INTEGRATOR}")


def _integrate_steps(run: _Run, state: InitialState) -> _Path:
    """The solver's steps: samples from the dense output, residuals and projection after each step, the stiff switch."""
    model, n = run.model, run.model.n
    samples, drift = _Samples(run, state), _Drift()
    method = INTEGRATOR if run.integrator == "auto" else run.integrator
    notes: list[str] = []
    # the evaluation count and time at the last look whether to compile; None once there is nothing more to look for
    costs: Costs | None = None
    looked: tuple[int, float] | None = (0, run.t0) if run.evaluator == "auto" else None
    steps, stiff_check_at = 0, 200
    try:
        try:
            # inside the try: with an affine part, its coefficients are evaluated here, once per solve
            rhs = _RightHandSide(model, model.evaluator(run.mu, list(run.floats)))  # Python floats: twice as fast as numpy's
        except (ZeroDivisionError, OverflowError) as error:
            raise _not_evaluable(run.t0, error) from None
        if run.evaluator == "heyoka":
            rhs.compile(_compiled_or_refused(run))
        solver = _start(run, method, rhs, run.t0, np.concatenate([state.q, state.qd]), None)
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise SolveError(
                    f"the integration failed at t = {solver.t:.6g}: {message}",
                    "loosen `rtol`/`atol`, shorten `t_end`, try `integrator` LSODA, or check the system for a singularity",
                )
            steps += 1
            t_new, y_new = solver.t, solver.y
            if not np.all(np.isfinite(y_new)):
                raise _IntegrationFailure(t_new, "the state is not finite")
            drift = samples.take(run, rhs, solver, t_new, y_new, drift)
            if solver.status != "running":
                break
            f_res, g_res = _residuals(run, rhs, t_new, y_new)
            drift = drift.measured(f_res, g_res)
            restart_with: str | None = None
            if max(f_res, g_res) > _projection_threshold(method):
                q, qd = project(model, t_new, y_new[:n], y_new[n:], run.floats)
                y_projected = np.concatenate([q, qd])
                drift = drift.corrected(float(np.abs(y_projected - y_new).max()), projections=1)
                restart_with, y_new = method, y_projected
            if looked is not None and steps % DECISION_STEPS == 0 and method == INTEGRATOR and restart_with is None:
                costs = jit_costs(model) if costs is None else costs
                looked = _compile_if_it_pays(run, rhs, costs, looked, t_new) if costs is not None else None
            elif rhs.compiled is not None and not _pivots_positive(rhs, t_new, y_new):
                rhs.uncompile(t_new)
            watching = run.integrator == "auto" and method == INTEGRATOR and steps >= stiff_check_at
            if watching and _needs_stiffness_test(run, rhs, solver, t_new):
                stiff_check_at = 2 * steps  # not stiff after all: look again much later
                note = _stiffness_note(rhs, solver, t_new, y_new, steps)
                if note is not None:
                    notes.append(note)
                    method = restart_with = STIFF_INTEGRATOR
            if restart_with is not None:
                solver = _start(run, restart_with, rhs, t_new, y_new, solver.step_size if restart_with == INTEGRATOR else None)
    except _IntegrationFailure as failure:
        raise SolveError(f"the integration failed at t = {failure.time:.6g}: {failure.reason}", "check the system near that state") from None
    if samples.missing(run):
        raise SolveError(f"the integration stopped at t = {solver.t:.6g} before the end time", "shorten `t_end`")
    multipliers = _multipliers(model, run.mu, run.p, run.times, samples.q, samples.qd)
    dense_q, dense_qd = (samples.dense[:, :n], samples.dense[:, n:]) if len(run.plot) else (None, None)
    return _Path(samples.q, samples.qd, multipliers, _diagnostics(run, rhs, steps, drift, method, notes), dense_q, dense_qd)


def _compile_if_it_pays(run: _Run, rhs: _RightHandSide, costs: Costs, looked: tuple[int, float], t: float) -> tuple[int, float] | None:
    """Hand the rest of the solve to a compiled derivative where the evaluations' rate since the last look (`looked`:
    the count and the time then), extrapolated to the end, pays for its compilation; returns this look's count and
    time, or None once compiled (or not compilable). The recent rate, not the average: a motion that speeds up from
    rest needs more steps later than its first ones."""
    evaluations, since = looked
    if not (t > since and costs.pays((rhs.evaluations - evaluations) * (run.t_end - t) / (t - since))):
        return rhs.evaluations, t
    compiled = compile_derivative(run.model, run.mu, run.floats)
    if compiled is not None:
        rhs.compile(compiled)
    return None


def _compiled_or_refused(run: _Run) -> CompiledDerivative:
    """The compiled derivative `evaluator` heyoka asks for, or a UsageError saying why there is none."""
    compiled = compile_derivative(run.model, run.mu, run.floats)
    if compiled is None:
        raise UsageError("`evaluator` heyoka needs heyoka (pip install 'holocon[fast]') and equations without abs() or sign()",
                         "use `evaluator` auto or numpy")
    return compiled


def _pivots_positive(rhs: _RightHandSide, t: float, y: np.ndarray) -> bool:
    """Whether the compiled elimination's pivots at the step's end are positive (true where they are not at hand)."""
    latest = rhs.compiled_residuals(t, y)
    return latest is None or bool(latest[2].min(initial=1.0) > 0)


def _diagnostics(run: _Run, rhs: _RightHandSide, steps: int, drift: _Drift, method: str, notes: Sequence[str]) -> dict[str, object]:
    """What the integration reports: method, tolerances, work, residuals and projections."""
    diagnostics: dict[str, object] = {
        "method": method if not notes else f"{INTEGRATOR}+{STIFF_INTEGRATOR}",
        "rtol": run.rtol,
        "atol": run.atol,
        "rhs_evaluations": rhs.evaluations,
        "steps": steps,
        "max_constraint_residual": drift.position,
        "max_velocity_constraint_residual": drift.velocity,
        "residuals_measured": "at every step and sample, before any projection (relative to max(1, |q|) and max(1, |qd|))",
        "drift_control": "projection onto the constraint manifold where a residual exceeds"
                         f" {_projection_threshold(method):g}, and of every sample",
        "projections": drift.projections,
        "max_projection_correction": drift.correction,
        "linear_algebra": run.model.layout,
        "evaluator": "numpy" if rhs.compiled_from is None else "heyoka",
    }
    if rhs.compiled_from is not None:
        returned = "" if rhs.returned_at is None else f"; numpy again from t = {rhs.returned_at:.6g} (a pivot not positive)"
        diagnostics["evaluator_note"] = (f"compiled by heyoka after {rhs.compiled_from} evaluations"
                                         f" in {rhs.compile_seconds:.2f} s{returned}")
    if notes:
        diagnostics["stiffness_note"] = "; ".join(notes)
    return diagnostics


def _multipliers(model: NumericModel, mu: float, p: np.ndarray, times: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    rows = []
    with np.errstate(all="ignore"):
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


# ------------------------------------------------------------------------------------------- closed form


@dataclass(frozen=True)
class PrintedExpression:
    """A closed-form expression as holocon printed it when it was cached (a cached solve has no sympy)."""

    text: str  # holocon's input language (to_text)
    short: str  # numbers to 6 digits, for tables
    latex: str

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class _ClosedNumeric:
    expressions: Mapping[str, object] | None  # sympy expressions, or PrintedExpression from the cache
    reason: str
    evaluate: Callable[[np.ndarray], np.ndarray] | None  # times -> rows q..., qd..., lambda... (those known)
    multipliers: bool  # whether the closed form gives the multipliers too


def _closed_code_options(mu: float, values: Mapping[str, float], state: InitialState) -> dict[str, object]:
    return {"mu": repr(mu), "parameters": {k: repr(v) for k, v in values.items()}, "q": state.q.tolist(), "qd": state.qd.tolist()}


def _parse_closed_code(text: str) -> dict[str, Any]:
    data = check_closed_code(text)  # every field checked like user input before any reaches an output
    if data.get("expressions") is not None:
        function_from_source(data["source"], "closed form")  # validated and executable, or the entry is damage
        for name, entry in data["expressions"]:
            PrintedExpression(str(entry["text"]), str(entry["short"]), str(entry["latex"]))
    return data


def _closed_numeric(
    system: System | SystemInfo, info: SystemInfo, mu: float, values: Mapping[str, float], state: InitialState, use_cache: bool,
) -> _ClosedNumeric:
    """The closed form and its evaluation code: from the code cache (no sympy), else found (sympy) and cached."""
    from holocon.io.cache import cached_text

    options = _closed_code_options(mu, values, state)
    stored = cached_text("closed-form-code", info.text, info.source, options, None, use_cache=use_cache, check=_parse_closed_code)
    if stored is not None:
        data = json.loads(stored)
        if data["expressions"] is None:
            return _ClosedNumeric(None, str(data["reason"]), None, False)
        expressions = {name: PrintedExpression(e["text"], e["short"], e["latex"]) for name, e in data["expressions"]}
        return _ClosedNumeric(frozen_mapping(expressions), "", _evaluator(function_from_source(data["source"], "closed form")),
                              bool(data["multipliers"]))
    if isinstance(system, SystemInfo):
        system = system.load()
    from holocon.io.cache import cached
    from holocon.symbolic.closed_form import ClosedForm, find_closed_form

    closed = cached("closed-form", system, options, lambda: find_closed_form(system, mu, dict(values), state), ClosedForm, use_cache=use_cache)
    text, evaluate, multipliers = _closed_code(system, closed)
    if use_cache and system.text:
        cached_text("closed-form-code", system.text, system.source, options, lambda: text, use_cache=use_cache)
    return _ClosedNumeric(closed.expressions, closed.reason, evaluate, multipliers)


def _evaluator(function: Callable) -> Callable[[np.ndarray], np.ndarray]:
    def evaluate(times: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            rows = function(times)
        return np.array([np.broadcast_to(np.asarray(row, dtype=float), times.shape) for row in rows])

    return evaluate


def _closed_code(system: System, closed: Any) -> tuple[str, Callable | None, bool]:
    """The code entry of a closed form (JSON: printed expressions and the evaluation source) and its evaluator."""
    if closed.expressions is None:
        return json.dumps({"expressions": None, "reason": closed.reason}), None, False
    import sympy

    from holocon.io.expr import to_text
    from holocon.numeric.model import generate_source
    from holocon.render.table import latex_expression, short_expression

    t = system.time
    exprs = closed.expressions
    names = system.coordinate_names
    multipliers = bool(system.multiplier_names) and all(name in exprs for name in system.multiplier_names)
    rows = [exprs[name] for name in names] + [sympy.diff(exprs[name], t) for name in names]
    if multipliers:
        rows += [exprs[name] for name in system.multiplier_names]
    source = generate_source([t], rows)
    # a list of pairs: the order of the closed form's lines is the derivation's, not sorted
    printed = [[name, {"text": to_text(expr), "short": short_expression(expr), "latex": latex_expression(expr)}] for name, expr in exprs.items()]
    text = json.dumps({"expressions": printed, "source": source, "multipliers": multipliers, "reason": ""}, sort_keys=True)
    return text, _evaluator(function_from_source(source, "closed form")), multipliers


# ------------------------------------------------------------------------------------------------ solve


def solve(
    system: System | SystemInfo,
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
    integrator: str = "auto",
    plot_points: int = 0,
    evaluator: str = "auto",
) -> Solution:
    """Solve a system for one mu: consistent initial state, closed form where possible, DOP853 otherwise/as a check.

    `parameters` and `initial` override the file's values; an override that violates the constraints is the
    caller's mistake (UsageError), a file value that does is the file's (SystemFileError). `integrator` is
    "auto" (DOP853, LSODA where stiffness shows) or a scipy method name; `plot_points` > 0 also fills
    Solution.dense with that many evenly spaced points from the dense output (for smooth plots). `evaluator` is
    one of EVALUATORS (holocon.numeric.jit: numpy, heyoka's compiled function where it pays, or either throughout).
    `system` may be a SystemInfo with a model from the code cache: then nothing imports sympy unless the
    closed form is not cached.
    """
    if method not in METHODS:
        raise UsageError(f"unknown method '{method}'", f"use one of: {', '.join(METHODS)}")
    if integrator not in INTEGRATORS:
        raise UsageError(f"unknown integrator '{integrator}'", f"use one of: {', '.join(INTEGRATORS)}")
    if evaluator not in EVALUATORS:
        raise UsageError(f"unknown evaluator '{evaluator}'", f"use one of: {', '.join(EVALUATORS)}")
    if not t_end > 0 or not math.isfinite(t_end):
        raise UsageError(f"the end time must be a positive number, got {t_end!r}")
    samples = check_samples(samples)
    plot_points = check_count("plot_points", plot_points, 2 * MAX_SAMPLES, "plot points", "they are kept in memory", minimum=0)
    info = system_info(system) if model is None else model.info
    # before any array: every sample of t, q, dot(q) and lambda is kept as a Python float
    check_solution_size(samples, 1 + 2 * len(info.coordinate_names) + len(info.multiplier_names))
    mu = info.mu_value if mu is None else float(mu)
    if not math.isfinite(mu):
        raise UsageError(f"mu must be a finite number, got {mu!r}")
    values = parameter_values(info, parameters)
    if model is None:
        system = system.load() if isinstance(system, SystemInfo) else system
        model = build_numeric_model(system)
    p = np.array([values[parameter.name] for parameter in info.parameters], dtype=float)
    state = consistent_initial_state(model, p, initial_values(info, values, initial, model), list(initial or {}))
    times = np.linspace(0.0, float(t_end), int(samples))
    plot_times = np.linspace(0.0, float(t_end), int(plot_points)) if plot_points else None

    closed = _closed_numeric(system, info, mu, values, state, use_cache)
    if method == "closed-form" and closed.expressions is None:
        raise SolveError(f"no closed form for '{info.name}': {closed.reason}", "use `method` numeric or auto")
    use_closed = closed.expressions is not None and method != "numeric"
    path = _integrate(model, mu, p, state, times, rtol, atol, integrator, plot_times, evaluator) if method != "closed-form" else None

    names = info.coordinate_names
    n = model.n
    diagnostics: dict[str, object]
    dense: dict[str, tuple[float, ...]] = {}
    if use_closed:
        rows = closed.evaluate(times)
        q, qd = rows[:n].T, rows[n : 2 * n].T
        lam = rows[2 * n :].T if closed.multipliers else _multipliers(model, mu, p, times, q, qd)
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
        if plot_times is not None:
            dense_rows = closed.evaluate(plot_times)
            dq, dqd = dense_rows[:n].T, dense_rows[n : 2 * n].T
            dlam = dense_rows[2 * n :].T if closed.multipliers else _multipliers(model, mu, p, plot_times, dq, dqd)
            dense = _dense_map(info, plot_times, dq, dqd, dlam)
    else:
        q, qd, lam = path.q, path.qd, path.multipliers
        diagnostics = dict(path.diagnostics)
        if plot_times is not None:
            dense = _dense_map(info, plot_times, path.dense_q, path.dense_qd, _multipliers(model, mu, p, plot_times, path.dense_q, path.dense_qd))
    if path is not None and closed.expressions is not None:
        diagnostics["closed_form_max_relative_deviation"] = _deviation(closed.evaluate(times), n, path)
    if mu == 0 and model.conservative:
        diagnostics["energy_relative_drift"] = _energy_drift(model, p, times, q, qd)
    if closed.expressions is None and closed.reason:
        diagnostics["closed_form_note"] = closed.reason

    sample_map: dict[str, tuple[float, ...]] = {}
    for i, name in enumerate(names):
        sample_map[name] = tuple(float(v) + 0.0 for v in q[:, i])
    for i, name in enumerate(names):
        sample_map[f"dot({name})"] = tuple(float(v) + 0.0 for v in qd[:, i])
    for k, name in enumerate(info.multiplier_names):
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
        dense=frozen_mapping(dense),
    )


def _dense_map(info: SystemInfo, times: np.ndarray, q: np.ndarray, qd: np.ndarray, lam: np.ndarray) -> dict[str, tuple[float, ...]]:
    dense: dict[str, tuple[float, ...]] = {"t": tuple(float(v) for v in times)}
    for i, name in enumerate(info.coordinate_names):
        dense[name] = tuple(float(v) for v in q[:, i])
        dense[f"dot({name})"] = tuple(float(v) for v in qd[:, i])
    for k, name in enumerate(info.multiplier_names):
        dense[name] = tuple(float(v) for v in lam[:, k])
    return dense


def _deviation(rows: np.ndarray, n: int, path: _Path) -> float:
    """max over coordinates and velocities of max|numeric - closed| / max|closed| (norm-wise relative error)."""
    worst = 0.0
    for i in range(n):
        for numeric, exact in ((path.q[:, i], rows[i]), (path.qd[:, i], rows[n + i])):
            scale = max(float(np.abs(exact).max()), 1e-300)
            worst = max(worst, float(np.abs(numeric - exact).max()) / scale if scale > 1e-12 else float(np.abs(numeric - exact).max()))
    return worst


def integrator_names() -> Sequence[str]:
    """The --integrator choices."""
    return INTEGRATORS
