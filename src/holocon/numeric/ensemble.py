"""A batched integrator: many runs of one system advanced together, each with its own step size.

The numeric model's functions are evaluated on arrays of states (one array per coordinate, one entry per
run) and the index-1 linear systems [M -J^T; J 0] [qdd; Lambda] = [b + Q; -c] of all the runs are solved
together (Gaussian elimination vectorised over the runs, on the matrix's sparsity pattern). The method is
scipy's DOP853 (its coefficients, initial-step rule, error norm and step-size control, with holocon.numeric.integrate's
rtol/atol defaults) and the policy holocon solve's (holocon.numeric.integrate): one integration per run over
[times[0], times[-1]], each step clipped to the end; after every accepted step the constraint residuals are
measured and, where one exceeds PROJECTION_THRESHOLD (relative to max(1, |q|), resp. |qd|), the state is projected
onto the manifold (holocon.numeric.projection's Gauss-Newton and minimum-norm velocity steps) and the run
restarts there (f evaluated anew, the first step the last step's size), counted in `projections`. The samples
come from DOP853's 7th-order dense output (scipy's 3 extra stages, evaluated only for a step with a sample
inside it; a sample at a step's end is that end state) and are projected for output only: the projected
sample never feeds back into the integration, so the steps do not depend on the sample times. The runs
agree with holocon.numeric.integrate to rounding (~1e-13) except where a residual close to the bound makes
one of them project a step earlier (then ~1e-10: the step sizes differ at ~1e-7 relative, the rounding of
an error estimate that cancels). Every run keeps its own t, h and accept/reject decision; the runs merely
advance in lockstep iterations. Error control is therefore per run (each run's own norm, never a
norm across runs), and a run's result does not depend on which other runs share its batch: every
operation here is elementwise over runs (no reductions across them, no BLAS calls that mix them), so the
numbers are the same for a batch of 1 or of 1000. Runs that fail (a singular matrix, a non-finite state,
a step-size collapse, a failed projection) leave the batch with their message; the others go on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL
from holocon.model import System
from holocon.numeric.integrate import PROJECTION_THRESHOLD
from holocon.numeric.model import NumericModel
from holocon.numeric.projection import POSITION_TOLERANCE, PROJECTION_ITERATIONS

if TYPE_CHECKING:  # sympy only in annotations: numeric/ imports it where it generates code (tests/test_architecture.py)
    import sympy

# DOP853's step-size control constants, as in scipy.integrate (holocon.numeric.integrate's integrator).
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1.0 / 8.0  # -1 / (error estimator order 7 + 1)


@dataclass(frozen=True)
class ConstraintFunctions:
    """f, J = df/dq and df/dt as flat lists of entries (scalars where constant), for arrays of states."""

    values: Callable[..., list]  # (t, q, p) -> [f_1 .. f_m]
    jacobian: Callable[..., list]  # (t, q, p) -> J row by row
    rate: Callable[..., list]  # (t, q, p) -> [df_1/dt .. df_m/dt]


def constraint_functions(system: System) -> ConstraintFunctions:
    """Generate the constraint functions in list form (the model's return numpy matrices, which cannot mix scalars and arrays)."""
    import sympy

    t, q = system.time, list(system.coordinates)
    p = [parameter.symbol for parameter in system.parameters]
    f = sympy.Matrix(list(system.constraints))
    jacobian = f.jacobian(q) if system.constraints else sympy.zeros(0, len(q))

    def generate(entries: Sequence[sympy.Expr]) -> Callable[..., list]:
        return sympy.lambdify([t, q, p], list(entries), modules="numpy", cse=True, dummify=True)

    return ConstraintFunctions(generate(list(f)), generate(list(jacobian)), generate(list(f.diff(t))))


@dataclass(frozen=True)
class BatchInput:
    """The runs of one batch: their mu, parameter vectors and consistent initial states."""

    mu: np.ndarray  # (B,)
    p: np.ndarray  # (P, B), rows in the order of system.parameters
    q0: np.ndarray  # (n, B)
    qd0: np.ndarray  # (n, B)


@dataclass(frozen=True)
class BatchResult:
    """Samples and per-run outcome of one batch; failed runs keep the samples they reached."""

    times: np.ndarray  # (S,)
    q: np.ndarray  # (S, n, B), NaN after a failure
    qd: np.ndarray  # (S, n, B)
    multipliers: np.ndarray  # (S, m, B), lambda_k (not the scaled Lambda_k)
    position_residual: np.ndarray  # (B,) max |f| over the samples and steps, measured before any projection
    velocity_residual: np.ndarray  # (B,) max |J qd + df/dt|, the same way
    reached: np.ndarray  # (B,) samples reached (S for a run that succeeded)
    messages: tuple[str, ...]  # "" for a run that succeeded, else why it failed
    steps: np.ndarray  # (B,) accepted steps (a failed run's: to where its integration stopped)
    evaluations: np.ndarray  # (B,) right-hand side evaluations
    projections: np.ndarray  # (B,) projections during the integration, each a restart (the samples' are not counted)

    @property
    def ok(self) -> np.ndarray:
        """Which runs reached the end."""
        return np.array([not message for message in self.messages], dtype=bool)


def _stacked(values: Sequence, count: int) -> np.ndarray:
    """Generated entries as one (entries, count) array; a constant entry comes back as a scalar, and the assignment broadcasts it."""
    stacked = np.empty((len(values), count))
    for row, value in enumerate(values):
        stacked[row] = value
    return stacked


def stacked_solve(matrices: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve matrices[b] x[b] = right[b] for every b; a singular or non-finite system gives NaN and ok False there."""
    with np.errstate(all="ignore"):
        try:
            solution = np.linalg.solve(matrices, right[..., None])[..., 0]
        except np.linalg.LinAlgError:
            # One singular matrix fails the whole stack: solve one by one (the same LAPACK call per matrix).
            solution = np.full(right.shape, np.nan)
            for b in range(len(matrices)):
                try:
                    solution[b] = np.linalg.solve(matrices[b : b + 1], right[b : b + 1, :, None])[0, :, 0]
                except np.linalg.LinAlgError:
                    pass
    ok = np.isfinite(solution).all(axis=1)
    return solution, ok


def accelerations(
    model: NumericModel, t: np.ndarray, q: np.ndarray, qd: np.ndarray, mu: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """qdd (n, B), the scaled multipliers Lambda (m, B) and which runs have a regular, finite system."""
    count = t.shape[0]
    size = model.n + model.m
    values = model.dynamics(t, q, qd, mu, p)
    nonzero = len(model.nonzero)
    matrices = np.zeros((size * size, count))
    for value, position in zip(values[:nonzero], model.nonzero):
        matrices[position] = value  # a constant entry comes back as a scalar: the assignment broadcasts it
    # the -J^T block is not generated: it is the mirror of J's entries, the last ones of the matrix entries
    for value, position in zip(values[nonzero - len(model.mirror) : nonzero], model.mirror):
        matrices[position] = -np.asarray(value)
    right = np.empty((size, count))
    for row, value in enumerate(values[nonzero:]):
        right[row] = value
    solution, ok = eliminate(matrices.reshape(size, size, count), right, model.pattern)
    return solution[: model.n], solution[model.n :], ok


@functools.lru_cache(maxsize=32)
def elimination_plan(nonzero: tuple[int, ...], size: int) -> tuple[tuple[tuple[int, int, tuple[int, ...]], ...], tuple[tuple[int, ...], ...]]:
    """The row operations of Gaussian elimination on this sparsity pattern (fill-in included), and back substitution's columns.

    Each operation (k, i, columns) subtracts a[i, k] / a[k, k] times row k from row i, on the given columns
    only; entries that are zero in the pattern, and stay zero, are never touched.
    """
    pattern = np.zeros((size, size), dtype=bool)
    pattern.reshape(-1)[list(nonzero)] = True
    operations = []
    for k in range(size):
        for i in range(k + 1, size):
            if pattern[i, k]:
                columns = tuple(j for j in range(k + 1, size) if pattern[k, j])
                operations.append((k, i, columns))
                pattern[i, list(columns)] = True
    back = tuple(tuple(j for j in range(i + 1, size) if pattern[i, j]) for i in range(size))
    return tuple(operations), back


def eliminate(matrices: np.ndarray, right: np.ndarray, nonzero: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Solve matrices[:, :, b] x[:, b] = right[:, b] for every run b: (s, s, B), (s, B) -> x (s, B) and ok (B,).

    Gaussian elimination without pivoting, elementwise over the runs and only where the sparsity pattern
    `nonzero` (flat positions) can hold a nonzero (numpy.linalg.solve on a stack spends most of its time per
    matrix on a 3 x 3). No pivoting is stable here: [M -J^T; J 0] with M positive definite leaves the
    positive definite J M^-1 J^T to eliminate. A run whose pivots are not clearly nonzero (a singular or
    indefinite M) is solved again by LAPACK with partial pivoting, on its own matrix alone, so every run's
    result depends on its own numbers only.
    """
    size, count = right.shape
    operations, back = elimination_plan(tuple(int(i) for i in nonzero), size)
    a, b = matrices.copy(), right.copy()
    # the largest entry per run, over the pattern's rows only (a contiguous block: cheaper than all s x s)
    flat = matrices.reshape(size * size, count)
    scale = np.abs(flat[sorted(set(nonzero))]).max(axis=0) if len(nonzero) else np.zeros(count)
    for k, i, columns in operations:
        factor = a[i, k] / a[k, k]
        for j in columns:
            a[i, j] -= factor * a[k, j]
        b[i] -= factor * b[k]
    good = np.ones(count, dtype=bool)
    x = np.empty((size, count))
    for i in range(size - 1, -1, -1):
        pivot = a[i, i]
        good &= np.abs(pivot) > 1e-12 * scale
        total = b[i]
        for j in back[i]:
            total = total - a[i, j] * x[j]
        x[i] = total / pivot
    good &= np.isfinite(x).all(axis=0)
    if not good.all():
        bad = np.flatnonzero(~good)
        retry, solved = stacked_solve(np.ascontiguousarray(matrices[:, :, bad].transpose(2, 0, 1)), np.ascontiguousarray(right[:, bad].T))
        x[:, bad] = retry.T
        good[bad] = solved
    return x, good


def _squared_sum(rows: np.ndarray) -> np.ndarray:
    """Sum of squares over the first axis, one run at a time (a fixed order of additions, whatever the batch)."""
    total = rows[0] * rows[0]
    for row in rows[1:]:
        total = total + row * row
    return total


def _rms(rows: np.ndarray) -> np.ndarray:
    return np.sqrt(_squared_sum(rows)) / rows.shape[0] ** 0.5


def _python_min(a: np.ndarray | float, b: np.ndarray) -> np.ndarray:
    """Python's min(a, b) elementwise: b only where b < a (so NaN never wins), as scipy's scalar code does."""
    return np.where(b < a, b, a)


def _python_max(a: np.ndarray | float, b: np.ndarray) -> np.ndarray:
    return np.where(b > a, b, a)


def _matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(r, c, B) @ (c, B) -> (r, B), summing over c in a fixed order."""
    total = matrix[:, 0] * vector[0]
    for column in range(1, matrix.shape[1]):
        total = total + matrix[:, column] * vector[column]
    return total


class _Dop853:
    """DOP853 coefficients (scipy's), with the zero entries dropped from the stage sums."""

    def __init__(self) -> None:
        from scipy.integrate._ivp import dop853_coefficients as coefficients

        stages = coefficients.N_STAGES
        self.stages = stages
        self.c = coefficients.C[:stages]
        self.a = [[(j, float(coefficients.A[s, j])) for j in range(s) if coefficients.A[s, j] != 0] for s in range(stages)]
        self.b = [(j, float(coefficients.B[j])) for j in range(stages) if coefficients.B[j] != 0]
        self.e5 = [(j, float(coefficients.E5[j])) for j in range(stages + 1) if coefficients.E5[j] != 0]
        self.e3 = [(j, float(coefficients.E3[j])) for j in range(stages + 1) if coefficients.E3[j] != 0]
        # the dense output's 3 extra stages (stage s from the first s) and its 4 rows of D
        self.extended = coefficients.N_STAGES_EXTENDED
        self.extra = [(s, float(coefficients.C[s]), [(j, float(coefficients.A[s, j])) for j in range(s) if coefficients.A[s, j] != 0])
                      for s in range(stages + 1, self.extended)]
        self.d = [[(j, float(row[j])) for j in range(self.extended) if row[j] != 0] for row in coefficients.D]


def _combine(terms: Sequence[tuple[int, float]], stages: np.ndarray) -> np.ndarray:
    total = stages[terms[0][0]] * terms[0][1]
    for j, coefficient in terms[1:]:
        total = total + stages[j] * coefficient
    return total


@dataclass
class _Runs:
    """The mutable state of the runs still integrating (columns: runs)."""

    t: np.ndarray
    y: np.ndarray  # (2n, B)
    f: np.ndarray  # (2n, B)
    h: np.ndarray  # |h|
    rejected: np.ndarray  # the current step has been rejected at least once


@dataclass(frozen=True)
class _Step:
    """The accepted steps of one attempt: which runs (positions in `runs`), from where, to where, and their stages."""

    index: np.ndarray  # (k,) positions in `runs`
    t_old: np.ndarray
    t_new: np.ndarray
    y_old: np.ndarray  # (2n, k)
    y_new: np.ndarray
    stages: np.ndarray  # (13, 2n, k): the 12 stages and f at the new state


@dataclass
class _Outputs:
    """What integrate_batch fills in, run by run (columns: all the batch's runs)."""

    q: np.ndarray  # (S, n, B)
    qd: np.ndarray
    lam: np.ndarray  # (S, m, B)
    position_residual: np.ndarray  # (B,)
    velocity_residual: np.ndarray
    next_sample: np.ndarray  # (B,) the first sample not yet taken
    projections: np.ndarray  # (B,)


def integrate_batch(
    model: NumericModel,
    batch: BatchInput,
    times: np.ndarray,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    constraints: ConstraintFunctions,
) -> BatchResult:
    """Integrate every run of the batch over [times[0], times[-1]] (one DOP853 integration, samples from its dense output).

    `constraints` are constraint_functions(system) of the model's system.
    """
    method = _Dop853()
    n, m = model.n, model.m
    count = batch.mu.shape[0]
    samples = len(times)
    times = np.asarray(times, dtype=float)
    out = _Outputs(
        q=np.full((samples, n, count), np.nan), qd=np.full((samples, n, count), np.nan), lam=np.full((samples, m, count), np.nan),
        position_residual=np.zeros(count), velocity_residual=np.zeros(count), next_sample=np.ones(count, dtype=np.intp),
        projections=np.zeros(count, dtype=np.intp),
    )
    steps = np.zeros(count, dtype=np.intp)
    evaluations = np.zeros(count, dtype=np.intp)
    messages = [""] * count
    alive = np.ones(count, dtype=bool)

    def fail(runs: np.ndarray, when: np.ndarray, reason: str) -> None:
        for run, time in zip(runs, when):
            if alive[run]:
                alive[run] = False
                messages[run] = f"the integration failed at t = {float(time):.6g}: {reason}"

    def rhs(runs: np.ndarray, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        evaluations[runs] += 1
        qdd, _, ok = accelerations(model, t, y[:n], y[n:], batch.mu[runs], batch.p[:, runs])
        return np.concatenate([y[n:], qdd]), ok

    y = np.concatenate([batch.q0, batch.qd0]).astype(float)
    everyone = np.arange(count)
    with np.errstate(all="ignore"):  # once here: a failing run's NaN and inf are expected, and reported per run
        start, end = float(times[0]), float(times[-1])
        stored = _record(model, constraints, batch, everyone, np.full(count, start), np.zeros(count, dtype=np.intp), y, out, measure=False)
        fail(everyone[~stored], np.full(count, start)[~stored], _MANIFOLD)
        out.next_sample[~alive] = 0
        runs = np.flatnonzero(alive)
        if samples > 1 and len(runs):
            state = _start(rhs, runs, start, end, y[:, runs], rtol, atol, fail)
            while True:
                active = alive[runs] & (state.t < end)
                if not active.any():
                    break
                step = _attempt(method, rhs, runs, active, state, end, rtol, atol, fail, steps)
                if len(step.index):
                    _take_samples(method, rhs, runs[step.index], step, times, out, alive, fail)
                    _control_drift(model, constraints, batch, rhs, runs, step, state, end, out, alive, fail)
            _finish_samples(model, constraints, batch, times, out, alive, messages)
    reached = np.where(alive, samples, np.minimum(out.next_sample, samples))
    return BatchResult(
        times=times, q=out.q, qd=out.qd, multipliers=out.lam,
        position_residual=out.position_residual, velocity_residual=out.velocity_residual, reached=reached.astype(np.intp),
        messages=tuple(messages), steps=steps, evaluations=evaluations, projections=out.projections,
    )


def _start(rhs: Callable, runs: np.ndarray, start: float, end: float, y: np.ndarray, rtol: float, atol: float, fail: Callable) -> _Runs:
    """f at the start and scipy's initial step over the whole interval (Hairer, Norsett & Wanner II.4), per run."""
    t = np.full(len(runs), start)
    f, ok = rhs(runs, t, y)
    fail(runs[~ok], t[~ok], _SINGULAR)
    length = abs(end - start)
    with np.errstate(all="ignore"):
        scale = atol + np.abs(y) * rtol
        d0, d1 = _rms(y / scale), _rms(f / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
        h0 = _python_min(h0, np.full(len(runs), length))
        f1, ok1 = rhs(runs, t + h0, y + h0 * f)
        fail(runs[~ok1], (t + h0)[~ok1], _SINGULAR)
        d2 = _rms((f1 - f) / scale) / h0
        h1 = np.where((d1 <= 1e-15) & (d2 <= 1e-15), _python_max(1e-6, h0 * 1e-3), (0.01 / _python_max(d1, d2)) ** (1 / 8))
        h = _python_min(_python_min(100 * h0, h1), np.full(len(runs), length))
    return _Runs(t=t, y=y.copy(), f=f, h=h, rejected=np.zeros(len(runs), dtype=bool))


_SINGULAR = "the equations of motion are singular here or not finite (the augmented matrix [M -J^T; J 0] cannot be inverted)"
_MANIFOLD = "the state left the constraint manifold (the projection failed or the state is not finite)"


def _attempt(
    method: _Dop853, rhs: Callable, runs: np.ndarray, active: np.ndarray, state: _Runs, end: float, rtol: float, atol: float,
    fail: Callable, steps: np.ndarray,
) -> _Step:
    """One step attempt of every active run, each with its own h; accepted or rejected run by run."""
    index = np.flatnonzero(active)
    ids = runs[index]
    t, y, f = state.t[index], state.y[:, index], state.f[:, index]
    h_abs = state.h[index]
    rejected = state.rejected[index]
    min_step = 10 * np.abs(np.nextafter(t, np.inf) - t)
    # A new step starts at no less than min_step; a step being retried fails below it (scipy's rule).
    h_abs = np.where(~rejected & (h_abs < min_step), min_step, h_abs)
    collapsed = rejected & (h_abs < min_step)
    if collapsed.any():
        fail(ids[collapsed], t[collapsed], "the step size collapsed (required step size is less than spacing between numbers)")
    t_new = np.where(t + h_abs > end, end, t + h_abs)  # clipped to the end, as scipy's t_bound
    h = t_new - t
    stages = np.empty((method.stages + 1, *y.shape))
    stages[0] = f
    good = np.ones(len(index), dtype=bool)
    with np.errstate(all="ignore"):
        for s in range(1, method.stages):
            stages[s], ok = rhs(ids, t + method.c[s] * h, y + _combine(method.a[s], stages[:s]) * h)
            if not ok.all():
                fail(ids[~ok], (t + method.c[s] * h)[~ok], _SINGULAR)
                good &= ok
        y_new = y + h * _combine(method.b, stages)
        f_new, ok = rhs(ids, t_new, y_new)
        if not ok.all():
            fail(ids[~ok], t_new[~ok], _SINGULAR)
            good &= ok
        stages[-1] = f_new
        scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
        err5 = _squared_sum(_combine(method.e5, stages) / scale)
        err3 = _squared_sum(_combine(method.e3, stages) / scale)
        error = np.where((err5 == 0) & (err3 == 0), 0.0, np.abs(h) * err5 / np.sqrt((err5 + 0.01 * err3) * y.shape[0]))
        growth = SAFETY * error**ERROR_EXPONENT
        accepted = error < 1
        factor = np.where(error == 0, MAX_FACTOR, _python_min(MAX_FACTOR, growth))
        factor = np.where(rejected, _python_min(1.0, factor), factor)
        shrink = _python_max(MIN_FACTOR, growth)
    accepted &= good & ~collapsed
    state.h[index] = np.where(accepted, h_abs * factor, h_abs * shrink)
    state.rejected[index] = ~accepted
    taken = index[accepted]
    state.t[taken] = t_new[accepted]
    state.y[:, taken] = y_new[:, accepted]
    state.f[:, taken] = f_new[:, accepted]
    steps[ids[accepted]] += 1
    return _Step(taken, t[accepted], t_new[accepted], y[:, accepted], y_new[:, accepted], stages[:, :, accepted])


def _dense_output(method: _Dop853, rhs: Callable, ids: np.ndarray, step: _Step, fail: Callable) -> tuple[np.ndarray, np.ndarray]:
    """scipy's DOP853 dense output of these steps: the 3 extra stages and the 7 interpolant rows F (7, 2n, k), and which runs had them."""
    h = step.t_new - step.t_old
    stages = np.empty((method.extended, *step.y_old.shape))
    stages[: method.stages + 1] = step.stages
    good = np.ones(len(ids), dtype=bool)
    for s, c, terms in method.extra:
        t = step.t_old + c * h
        stages[s], ok = rhs(ids, t, step.y_old + _combine(terms, stages[:s]) * h)
        if not ok.all():
            fail(ids[~ok], t[~ok], _SINGULAR)
            good &= ok
    delta = step.y_new - step.y_old
    f_old, f_new = stages[0], stages[method.stages]
    rows = [delta, h * f_old - delta, 2 * delta - h * (f_new + f_old)]
    rows += [h * _combine(terms, stages) for terms in method.d]
    return np.array(rows), good


def _interpolate(rows: np.ndarray, t_old: np.ndarray, t_new: np.ndarray, y_old: np.ndarray, t: np.ndarray) -> np.ndarray:
    """scipy's Dop853DenseOutput at t (one time per run), the same operations in the same order."""
    x = (t - t_old) / (t_new - t_old)
    y = np.zeros_like(y_old)
    for i, row in enumerate(rows[::-1]):
        y = y + row
        y = y * x if i % 2 == 0 else y * (1 - x)
    return y + y_old


def _take_samples(method: _Dop853, rhs: Callable, ids: np.ndarray, step: _Step, times: np.ndarray, out: _Outputs, alive: np.ndarray,
                  fail: Callable) -> None:
    """The samples in (t_old, t_new] of every accepted step, stored as they come from the dense output (the step's end state at t_new).

    They are measured and projected later, all runs of a sample together (`_finish_samples`): the projected sample
    never feeds back, and a projection per step and subset of runs cost several times the integration.
    """
    last = len(times) - 1
    pending = alive[ids] & (out.next_sample[ids] <= last)
    pending &= times[np.minimum(out.next_sample[ids], last)] <= step.t_new
    if not pending.any():
        return
    # the extra stages only for steps with a sample strictly inside: one at the step's end is the end state itself
    inside = pending & (times[np.minimum(out.next_sample[ids], last)] < step.t_new)
    rows = np.zeros((7, *step.y_old.shape))
    if inside.any():
        where = np.flatnonzero(inside)
        part = _Step(where, step.t_old[where], step.t_new[where], step.y_old[:, where], step.y_new[:, where], step.stages[:, :, where])
        rows[:, :, where], _ = _dense_output(method, rhs, ids[where], part, fail)
    n = out.q.shape[1]
    while True:
        pending &= alive[ids] & (out.next_sample[ids] <= last)
        pending &= times[np.minimum(out.next_sample[ids], last)] <= step.t_new
        if not pending.any():
            return
        where = np.flatnonzero(pending)
        sample = out.next_sample[ids[where]]
        t = times[sample]
        t_new = step.t_new[where]
        interpolated = _interpolate(rows[:, :, where], step.t_old[where], t_new, step.y_old[:, where], t)
        y = np.where(t == t_new, step.y_new[:, where], interpolated)
        # advanced indices on the first and last axes: the selection's shape is (runs, n)
        out.q[sample, :, ids[where]], out.qd[sample, :, ids[where]] = y[:n].T, y[n:].T
        out.next_sample[ids[where]] = sample + 1


def _finish_samples(
    model: NumericModel, constraints: ConstraintFunctions, batch: BatchInput, times: np.ndarray, out: _Outputs, alive: np.ndarray,
    messages: list[str],
) -> None:
    """Every stored sample measured, projected and given its multipliers, sample by sample over the runs that reached it.

    A projection that fails fails its run there, whatever came after it in the integration (the compiled engine,
    which projects each sample as it comes, stops there): the run keeps the samples before it.
    """
    good = np.ones(out.q.shape[2], dtype=bool)  # no sample projection has failed
    for sample in range(1, len(times)):
        runs = np.flatnonzero(good & (out.next_sample > sample))
        if not len(runs):
            break
        y = np.concatenate([out.q[sample][:, runs], out.qd[sample][:, runs]])
        stored = _record(model, constraints, batch, runs, np.full(len(runs), float(times[sample])), np.full(len(runs), sample), y, out,
                         measure=True)
        for run in runs[~stored]:
            # the first failure in time: whatever the integration met later is not reported
            messages[run] = f"the integration failed at t = {float(times[sample]):.6g}: {_MANIFOLD}"
            alive[run] = good[run] = False
            out.next_sample[run] = sample
    failed = np.flatnonzero(~good)
    for run in failed:
        for array in (out.q, out.qd, out.lam):
            array[out.next_sample[run] :, :, run] = np.nan


def _control_drift(
    model: NumericModel, constraints: ConstraintFunctions, batch: BatchInput, rhs: Callable, runs: np.ndarray, step: _Step,
    state: _Runs, end: float, out: _Outputs, alive: np.ndarray, fail: Callable,
) -> None:
    """holocon solve's drift control after each accepted step: residuals measured, and where one exceeds PROJECTION_THRESHOLD a projection and a restart."""
    if not model.m:
        return
    keep = alive[runs[step.index]] & (step.t_new < end)
    index, t, y = step.index[keep], step.t_new[keep], step.y_new[:, keep]
    if not len(index):
        return
    ids, n = runs[index], model.n
    q, qd, p = y[:n], y[n:], batch.p[:, ids]
    position, velocity = _residuals(model, constraints, t, q, qd, p)
    out.position_residual[ids] = _python_max(out.position_residual[ids], position)
    out.velocity_residual[ids] = _python_max(out.velocity_residual[ids], velocity)
    relative = _python_max(position / _python_max(1.0, np.abs(q).max(axis=0)), velocity / _python_max(1.0, np.abs(qd).max(axis=0)))
    drifted = relative > PROJECTION_THRESHOLD
    if not drifted.any():
        return
    index, ids, t = index[drifted], ids[drifted], t[drifted]
    q, qd, ok = project(model, constraints, t, q[:, drifted], qd[:, drifted], p[:, drifted])
    ok &= np.isfinite(q).all(axis=0) & np.isfinite(qd).all(axis=0)
    fail(ids[~ok], t[~ok], _MANIFOLD)
    index, ids, t = index[ok], ids[ok], t[ok]
    projected = np.concatenate([q[:, ok], qd[:, ok]])
    f, regular = rhs(ids, t, projected)
    fail(ids[~regular], t[~regular], _SINGULAR)
    # holocon solve's restart: a new solver from the projected state, its first step the last step's size
    length = (step.t_new - step.t_old)[keep][drifted][ok]
    state.y[:, index], state.f[:, index] = projected, f
    state.h[index] = _python_min(length, end - t)
    state.rejected[index] = False
    out.projections[ids] += 1


def _residuals(
    model: NumericModel, constraints: ConstraintFunctions, t: np.ndarray, q: np.ndarray, qd: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """max |f| and max |J qd + df/dt| per run (absolute)."""
    count = t.shape[0]
    f = np.abs(_stacked(constraints.values(t, q, p), count)).max(axis=0)
    g = np.abs(_matvec(_jacobian(model, constraints, t, q, p), qd) + _stacked(constraints.rate(t, q, p), count)).max(axis=0)
    return f, g


def project(
    model: NumericModel, constraints: ConstraintFunctions, t: np.ndarray, q: np.ndarray, qd: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """holocon.numeric.projection.project for every run: Gauss-Newton on f(q, t) = 0, then qd onto J qd + df/dt = 0 (minimum norm).

    The minimum-norm steps are J^T (J J^T)^-1 r, which is lstsq's answer for a J of full row rank.
    Returns q, qd and which runs could be projected (a rank-deficient J cannot).
    """
    count = t.shape[0]
    ok = np.ones(count, dtype=bool)
    if not model.m:
        return q, qd, ok
    q = q.copy()
    done = np.zeros(count, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(PROJECTION_ITERATIONS):
            f = _stacked(constraints.values(t, q, p), count)
            scale = np.maximum(1.0, np.abs(q).max(axis=0))
            done |= np.abs(f).max(axis=0) <= POSITION_TOLERANCE * scale
            if done.all():
                break
            step, solved = _minimum_norm(model, constraints, t, q, p, f)
            ok &= solved | done
            q = np.where(done | ~solved, q, q - step)
        jacobian = _jacobian(model, constraints, t, q, p)
        residual = _matvec(jacobian, qd) + _stacked(constraints.rate(t, q, p), count)
        step, solved = _minimum_norm(model, constraints, t, q, p, residual, jacobian)
    ok &= solved
    return q, np.where(solved, qd - step, qd), ok


def _jacobian(model: NumericModel, constraints: ConstraintFunctions, t: np.ndarray, q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """J as (m, n, B)."""
    return _stacked(constraints.jacobian(t, q, p), t.shape[0]).reshape(model.m, model.n, t.shape[0])


def _minimum_norm(
    model: NumericModel, constraints: ConstraintFunctions, t: np.ndarray, q: np.ndarray, p: np.ndarray, right: np.ndarray,
    jacobian: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """J^T (J J^T)^-1 right per run, and which runs had an invertible J J^T."""
    if jacobian is None:
        jacobian = _jacobian(model, constraints, t, q, p)
    m, count = model.m, t.shape[0]
    gram = np.empty((count, m, m))
    for a in range(m):
        for b in range(m):
            gram[:, a, b] = _squared_dot(jacobian[a], jacobian[b])
    weights, ok = stacked_solve(gram, np.ascontiguousarray(right.T))
    weights = weights.T
    step = jacobian[0] * weights[0]
    for k in range(1, m):
        step = step + jacobian[k] * weights[k]
    return step, ok


def _squared_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum over the first axis of a * b, in a fixed order."""
    total = a[0] * b[0]
    for row in range(1, a.shape[0]):
        total = total + a[row] * b[row]
    return total


def _record(
    model: NumericModel, constraints: ConstraintFunctions, batch: BatchInput, runs: np.ndarray, t: np.ndarray, sample: np.ndarray,
    y: np.ndarray, out: _Outputs, *, measure: bool,
) -> np.ndarray:
    """Store a sample of each run (its own time and sample index): residuals measured, projected (where `measure`), multipliers.

    Returns which runs' samples could be stored (the others' projection failed or their state is not finite).
    """
    if not len(runs):
        return np.ones(0, dtype=bool)
    n = model.n
    q, qd, p = y[:n], y[n:], batch.p[:, runs]
    ok = np.ones(len(runs), dtype=bool)
    if measure and model.m:
        with np.errstate(all="ignore"):
            position, velocity = _residuals(model, constraints, t, q, qd, p)
        out.position_residual[runs] = _python_max(out.position_residual[runs], position)
        out.velocity_residual[runs] = _python_max(out.velocity_residual[runs], velocity)
        q, qd, ok = project(model, constraints, t, q, qd, p)
    finite = ok & np.isfinite(q).all(axis=0) & np.isfinite(qd).all(axis=0)
    _, scaled, regular = accelerations(model, t, q, qd, batch.mu[runs], p)
    keep = runs[finite]
    # advanced indices on the first and last axes: the selection's shape is (runs, n)
    out.q[sample[finite], :, keep] = q[:, finite].T
    out.qd[sample[finite], :, keep] = qd[:, finite].T
    with np.errstate(all="ignore"):
        lam = np.where(regular, scaled * np.exp(batch.mu[runs] * t), np.nan)
    out.lam[sample[finite], :, keep] = lam[:, finite].T
    return finite


def energy_drift(model: NumericModel, times: np.ndarray, q: np.ndarray, qd: np.ndarray, p: np.ndarray) -> np.ndarray:
    """holocon.numeric.integrate's energy drift per run, (S, n, B) samples: max |h - h(0)| over max(|h(0)|, max |h - V|, max |V - V(0)|)."""
    count = q.shape[2]
    h = np.empty((len(times), count))
    v = np.empty((len(times), count))
    with np.errstate(all="ignore"):
        for sample, time in enumerate(times):
            t = np.full(count, float(time))
            h[sample] = model.energy(t, q[sample], qd[sample], p)  # a scalar (a constant) broadcasts
            v[sample] = model.potential(t, q[sample], p)
        scale = np.maximum.reduce([np.abs(h[0]), np.abs(h - v).max(axis=0), np.abs(v - v[0]).max(axis=0), np.full(count, 1e-300)])
        return np.abs(h - h[0]).max(axis=0) / scale
