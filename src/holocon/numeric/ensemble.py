"""A batched integrator: many runs of one system advanced together, each with its own step size.

The numeric model's functions are evaluated on arrays of states (one array per coordinate, one entry per
run) and the index-1 linear systems [M -J^T; J 0] [qdd; Lambda] = [b + Q; -c] of all the runs are solved
together (Gaussian elimination vectorised over the runs, on the matrix's sparsity pattern). The method is
scipy's DOP853 (its coefficients, initial-step rule, error norm and step-size control, with holocon.numeric.integrate's
rtol/atol defaults), restarted at every sample time from the state projected onto the constraint manifold
there (holocon.numeric.projection's Gauss-Newton and minimum-norm velocity steps); the runs agree with
holocon.numeric.integrate to about 1e-10 relative. Every run keeps its own t, h and accept/reject decision; the runs
merely advance in lockstep iterations. Error control is therefore per run (each run's own norm, never a
norm across runs), and a run's result does not depend on which other runs share its batch: every
operation here is elementwise over runs (no reductions across them, no BLAS calls that mix them), so the
numbers are the same for a batch of 1 or of 1000. Runs that fail (a singular matrix, a non-finite state,
a step-size collapse) leave the batch with their message; the others go on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL
from holocon.model import System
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
    position_residual: np.ndarray  # (B,) max |f| over the samples, before each projection
    velocity_residual: np.ndarray  # (B,) max |J qd + df/dt|
    reached: np.ndarray  # (B,) samples reached (S for a run that succeeded)
    messages: tuple[str, ...]  # "" for a run that succeeded, else why it failed
    steps: np.ndarray  # (B,) accepted steps
    evaluations: np.ndarray  # (B,) right-hand side evaluations

    @property
    def ok(self) -> np.ndarray:
        """Which runs reached the end."""
        return np.array([not message for message in self.messages], dtype=bool)


def _entries(values: Sequence, count: int) -> list[np.ndarray]:
    """Generated entries as arrays of `count` runs (constant entries come back as scalars)."""
    return [np.broadcast_to(np.asarray(value, dtype=float), (count,)) for value in values]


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


def integrate_batch(
    model: NumericModel,
    batch: BatchInput,
    times: np.ndarray,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    constraints: ConstraintFunctions,
) -> BatchResult:
    """Integrate every run of the batch over the sample times (DOP853 per interval, projection at each sample).

    `constraints` are constraint_functions(system) of the model's system.
    """
    method = _Dop853()
    n, m = model.n, model.m
    count = batch.mu.shape[0]
    samples = len(times)
    q_out = np.full((samples, n, count), np.nan)
    qd_out = np.full((samples, n, count), np.nan)
    lam_out = np.full((samples, m, count), np.nan)
    position_residual = np.zeros(count)
    velocity_residual = np.zeros(count)
    reached = np.zeros(count, dtype=np.intp)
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
    with np.errstate(all="ignore"):  # once here: a failing run's NaN and inf are expected, and reported per run
        _record(model, constraints, batch, np.arange(count), float(times[0]), y, q_out, qd_out, lam_out, 0, alive, fail)
        reached[alive] = 1
        for sample in range(1, samples):
            start, end = float(times[sample - 1]), float(times[sample])
            runs = np.flatnonzero(alive)
            if not len(runs):
                break
            state = _start_interval(method, rhs, runs, start, end, y[:, runs], rtol, atol, fail)
            active = alive[runs].copy()
            while True:
                active &= alive[runs] & (state.t < end)
                if not active.any():
                    break
                _attempt(method, rhs, runs, active, state, end, rtol, atol, fail, steps)
            y[:, runs] = state.y
            _record(model, constraints, batch, runs[alive[runs]], end, y, q_out, qd_out, lam_out, sample, alive, fail,
                    position_residual, velocity_residual)
            reached[runs[alive[runs]]] = sample + 1
    return BatchResult(
        times=np.asarray(times, dtype=float), q=q_out, qd=qd_out, multipliers=lam_out,
        position_residual=position_residual, velocity_residual=velocity_residual, reached=reached,
        messages=tuple(messages), steps=steps, evaluations=evaluations,
    )


def _start_interval(
    method: _Dop853, rhs: Callable, runs: np.ndarray, start: float, end: float, y: np.ndarray, rtol: float, atol: float,
    fail: Callable,
) -> _Runs:
    """f at the start and scipy's initial step (Hairer, Norsett & Wanner II.4), per run, as solve_ivp does for each interval."""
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


def _attempt(
    method: _Dop853, rhs: Callable, runs: np.ndarray, active: np.ndarray, state: _Runs, end: float, rtol: float, atol: float,
    fail: Callable, steps: np.ndarray,
) -> None:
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
    t_new = np.where(t + h_abs > end, end, t + h_abs)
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
            f = np.array(_entries(constraints.values(t, q, p), count))
            scale = np.maximum(1.0, np.abs(q).max(axis=0))
            done |= np.abs(f).max(axis=0) <= POSITION_TOLERANCE * scale
            if done.all():
                break
            step, solved = _minimum_norm(model, constraints, t, q, p, f)
            ok &= solved | done
            q = np.where(done | ~solved, q, q - step)
        jacobian = _jacobian(model, constraints, t, q, p)
        residual = _matvec(jacobian, qd) + np.array(_entries(constraints.rate(t, q, p), count))
        step, solved = _minimum_norm(model, constraints, t, q, p, residual, jacobian)
    ok &= solved
    return q, np.where(solved, qd - step, qd), ok


def _jacobian(model: NumericModel, constraints: ConstraintFunctions, t: np.ndarray, q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """J as (m, n, B)."""
    return np.array(_entries(constraints.jacobian(t, q, p), t.shape[0])).reshape(model.m, model.n, t.shape[0])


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
    model: NumericModel, constraints: ConstraintFunctions, batch: BatchInput, runs: np.ndarray, time: float, y: np.ndarray,
    q_out: np.ndarray, qd_out: np.ndarray, lam_out: np.ndarray, sample: int, alive: np.ndarray, fail: Callable,
    position_residual: np.ndarray | None = None, velocity_residual: np.ndarray | None = None,
) -> None:
    """Measure the residuals at a sample, project onto the manifold, and store the state and the multipliers."""
    if not len(runs):
        return
    n = model.n
    t = np.full(len(runs), time)
    q, qd, p = y[:n, runs], y[n:, runs], batch.p[:, runs]
    if position_residual is not None and model.m:
        with np.errstate(all="ignore"):
            f = np.abs(np.array(_entries(constraints.values(t, q, p), len(runs)))).max(axis=0)
            g = np.abs(_matvec(_jacobian(model, constraints, t, q, p), qd) + np.array(_entries(constraints.rate(t, q, p), len(runs)))).max(axis=0)
        position_residual[runs] = _python_max(position_residual[runs], f)
        velocity_residual[runs] = _python_max(velocity_residual[runs], g)
    q, qd, ok = project(model, constraints, t, q, qd, p) if position_residual is not None else (q, qd, np.ones(len(runs), dtype=bool))
    finite = ok & np.isfinite(q).all(axis=0) & np.isfinite(qd).all(axis=0)
    fail(runs[~finite], t[~finite], "the state left the constraint manifold (the projection failed or the state is not finite)")
    y[:n, runs], y[n:, runs] = q, qd
    _, scaled, regular = accelerations(model, t, q, qd, batch.mu[runs], p)
    keep = runs[finite]
    q_out[sample][:, keep] = q[:, finite]
    qd_out[sample][:, keep] = qd[:, finite]
    with np.errstate(all="ignore"):
        lam = np.where(regular, scaled * np.exp(batch.mu[runs] * time), np.nan)
    lam_out[sample][:, keep] = lam[:, finite]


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
