"""The compiled sweep engine: holocon.numeric.ensemble's integration, run by run in machine code (numba).

The model's generated source (holocon.numeric.model: the dynamics output of [M -J^T; J 0], the constraint
values, J's nonzero entries and df/dt) is validated as always, rewritten into functions that write into an
output array (`_kernel_source`: list unpacking becomes indexing, the returned list becomes stores) and compiled
by numba together with an integrator that follows holocon.numeric.ensemble step for step: scipy's DOP853
coefficients, initial-step rule, error norm and step-size control, restarted at every sample from the state
projected onto the manifold (the same Gauss-Newton and minimum-norm velocity steps), the same sparse Gaussian
elimination on the matrix's pattern with the same pivot test, falling back to partial pivoting. Every run is
integrated alone in the compiled loop, so a run's numbers cannot depend on its batch, the batch size or the
worker count; failures are per run. The explicit form (no constraints) and the mass-matrix form go through the
same kernel: with m = 0 the dense solve is M qdd = b + Q.

Nothing compiled is cached across processes (numba's cache is off): each process compiles once per system
and reports the time (`CompiledModel.compile_seconds`). numba is an optional dependency (`pip install
'holocon[fast]'`); without it, asking for this engine is a UsageError.
"""

from __future__ import annotations

import ast
import functools
import time
import types
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL
from holocon.errors import UsageError
from holocon.numeric.ensemble import (
    _SINGULAR,
    ERROR_EXPONENT,
    MAX_FACTOR,
    MIN_FACTOR,
    SAFETY,
    BatchInput,
    BatchResult,
    elimination_plan,
)
from holocon.numeric.model import CONSTANT_NAMES, FUNCTION_NAMES, NumericModel, validate_source
from holocon.numeric.projection import POSITION_TOLERANCE, PROJECTION_ITERATIONS
from holocon.settings import ENGINES  # noqa: F401  (the engine names, re-exported)

_COLLAPSED = "the step size collapsed (required step size is less than spacing between numbers)"
_MANIFOLD = "the state left the constraint manifold (the projection failed or the state is not finite)"
_REASONS = ("", _SINGULAR, _COLLAPSED, _MANIFOLD)  # the kernel's status codes 1, 2, 3
_KERNEL_FUNCTIONS = ("dynamics", "constraints", "jacobian", "constraint_rate")


def numba_available() -> bool:
    """Whether numba imports here (the compiled engine's optional dependency)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _require_numba() -> types.ModuleType:
    try:
        import numba
    except ImportError:
        raise UsageError("the compiled engine needs numba: pip install 'holocon[fast]' (or use the dop853 engine)") from None
    return numba


def _kernel_source(source: str, name: str) -> str:
    """A validated generated function rewritten to store its returned list into a last argument `_out`.

    `[a, b] = v` becomes `a = v[0]; b = v[1]` (numba does not unpack arrays); nothing else changes, so the
    arithmetic and its order are the generated code's own.
    """
    validate_source(source)
    function = ast.parse(source).body[0]
    assert isinstance(function, ast.FunctionDef)
    body: list[ast.stmt] = []
    for statement in function.body:
        if isinstance(statement, ast.Assign) and isinstance(statement.targets[0], (ast.List, ast.Tuple)):
            for index, element in enumerate(statement.targets[0].elts):
                if not isinstance(element, ast.Name):
                    raise UsageError(f"the compiled engine cannot read the generated {name} function (nested unpacking)")
                value = ast.Subscript(value=statement.value, slice=ast.Constant(index), ctx=ast.Load())
                body.append(ast.Assign(targets=[ast.Name(element.id, ast.Store())], value=value))
        elif isinstance(statement, ast.Return):
            returned = statement.value
            elements = returned.elts if isinstance(returned, (ast.List, ast.Tuple)) else [returned]
            for index, element in enumerate(elements):
                target = ast.Subscript(value=ast.Name("_out", ast.Load()), slice=ast.Constant(index), ctx=ast.Store())
                body.append(ast.Assign(targets=[target], value=element))
            body.append(ast.Return(value=ast.Constant(0)))
        else:
            body.append(statement)
    function.body = body
    function.name = f"_{name}"
    function.args.args.append(ast.arg("_out"))
    return ast.unparse(ast.fix_missing_locations(ast.Module(body=[function], type_ignores=[])))


def _compile_function(numba: types.ModuleType, source: str, name: str) -> Callable:
    """The rewritten function, executed with numpy's elementwise functions only and compiled by numba (no disk cache)."""
    namespace: dict[str, object] = {"__builtins__": {}}
    namespace.update({function: getattr(np, function) for function in FUNCTION_NAMES})
    namespace.update({"pi": np.pi, "e": np.e})
    assert set(namespace) - {"__builtins__"} <= FUNCTION_NAMES | CONSTANT_NAMES
    # as numeric.model builds its functions: the module is compiled and its one function made from its code object,
    # so no module code runs (the source is holocon's validated arithmetic, rewritten to fill `_out`)
    module = compile(_kernel_source(source, name), f"<holocon compiled {name}>", "exec")
    code = next(const for const in module.co_consts if isinstance(const, types.CodeType) and const.co_name == f"_{name}")
    return numba.njit(cache=False, error_model="numpy")(types.FunctionType(code, namespace, f"_{name}"))


@dataclass(frozen=True)
class CompiledModel:
    """A numeric model's compiled integrator, with the index arrays it reads and the time its compilation took."""

    model: NumericModel
    kernel: Callable
    arrays: tuple[np.ndarray, ...]  # the pattern, the elimination plan and the DOP853 tableau, frozen into the kernel
    compile_seconds: float


def _plan_arrays(model: NumericModel) -> tuple[np.ndarray, ...]:
    """The dynamics output's layout and ensemble's elimination plan as flat integer arrays (CSR-like for the column lists)."""
    size = model.n + model.m
    nonzero = tuple(int(i) for i in model.nonzero)
    operations, back = elimination_plan(nonzero, size)
    op_k = np.array([k for k, _, _ in operations], dtype=np.int64)
    op_i = np.array([i for _, i, _ in operations], dtype=np.int64)
    op_start = np.cumsum([0, *(len(columns) for _, _, columns in operations)]).astype(np.int64)
    op_cols = np.array([j for _, _, columns in operations for j in columns], dtype=np.int64)
    back_start = np.cumsum([0, *(len(columns) for columns in back)]).astype(np.int64)
    back_cols = np.array([j for columns in back for j in columns], dtype=np.int64)
    scale_positions = np.array(sorted(set(nonzero)), dtype=np.int64)
    structure = model._solver.structure
    return (
        np.asarray(model.nonzero, dtype=np.int64), np.asarray(structure.mirror, dtype=np.int64), scale_positions,
        op_k, op_i, op_start, op_cols, back_start, back_cols,
        np.asarray(structure.j_rows, dtype=np.int64), np.asarray(structure.j_cols, dtype=np.int64),
    )


def _tableau() -> tuple[np.ndarray, ...]:
    """scipy's DOP853 coefficients with the zero entries dropped, as (start, index, value) arrays per row."""
    from scipy.integrate._ivp import dop853_coefficients as coefficients

    stages = coefficients.N_STAGES

    def rows(matrix: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = np.cumsum([0, *(sum(1 for v in row if v != 0) for row in matrix)]).astype(np.int64)
        index = np.array([j for row in matrix for j, v in enumerate(row) if v != 0], dtype=np.int64)
        value = np.array([float(v) for row in matrix for v in row if v != 0], dtype=float)
        return start, index, value

    a = rows([[float(coefficients.A[s, j]) for j in range(s)] for s in range(stages)])
    weights = rows([[float(v) for v in coefficients.B[:stages]], [float(v) for v in coefficients.E5[: stages + 1]],
                    [float(v) for v in coefficients.E3[: stages + 1]]])
    return (np.asarray(coefficients.C[:stages], dtype=float), *a, *weights)


def compile_model(model: NumericModel) -> CompiledModel:
    """Compile the model's functions and the integrator (numba, in this process only) and time it."""
    numba = _require_numba()
    if model.code is None:
        raise UsageError("the compiled engine needs a numeric model built from generated source")
    started = time.perf_counter()
    functions = [_compile_function(numba, model.code.sources[name], name) for name in _KERNEL_FUNCTIONS]
    arrays = (*_plan_arrays(model), *_tableau())
    kernel = _make_kernel(numba, *functions, model.n, model.m, len(model.nonzero) + model.n + model.m, arrays)
    compiled = CompiledModel(model, kernel, arrays, 0.0)
    # the first call compiles (numba types the arguments then): one run over one short interval
    _call(compiled, BatchInput(np.zeros(1), np.zeros((len(model.info.parameters), 1)), np.zeros((model.n, 1)), np.zeros((model.n, 1))),
          np.array([0.0, 1e-3]), DEFAULT_RTOL, DEFAULT_ATOL)
    import dataclasses

    return dataclasses.replace(compiled, compile_seconds=time.perf_counter() - started)


def _call(compiled: CompiledModel, batch: BatchInput, times: np.ndarray, rtol: float, atol: float) -> tuple[np.ndarray, ...]:
    n, m = compiled.model.n, compiled.model.m
    count, samples = batch.mu.shape[0], len(times)
    q_out = np.full((samples, n, count), np.nan)
    qd_out = np.full((samples, n, count), np.nan)
    lam_out = np.full((samples, m, count), np.nan)
    status = np.zeros(count, dtype=np.int64)
    failed_at = np.zeros(count)
    counters = np.zeros((3, count), dtype=np.int64)  # reached, steps, evaluations
    residuals = np.zeros((2, count))
    if not count:
        return q_out, qd_out, lam_out, status, failed_at, counters, residuals
    with np.errstate(all="ignore"):
        compiled.kernel(
            np.ascontiguousarray(times, dtype=float), np.ascontiguousarray(batch.mu, dtype=float),
            np.ascontiguousarray(batch.p, dtype=float).reshape(-1, count), np.ascontiguousarray(batch.q0, dtype=float),
            np.ascontiguousarray(batch.qd0, dtype=float), float(rtol), float(atol),
            q_out, qd_out, lam_out, status, failed_at, counters, residuals,
        )
    return q_out, qd_out, lam_out, status, failed_at, counters, residuals


def integrate_batch_compiled(
    compiled: CompiledModel, batch: BatchInput, times: np.ndarray, *, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
) -> BatchResult:
    """holocon.numeric.ensemble.integrate_batch's result, computed by the compiled kernel run by run."""
    q_out, qd_out, lam_out, status, failed_at, counters, residuals = _call(compiled, batch, times, rtol, atol)
    messages = tuple(
        "" if code == 0 else f"the integration failed at t = {float(when):.6g}: {_REASONS[code]}"
        for code, when in zip(status.tolist(), failed_at.tolist())
    )
    return BatchResult(
        times=np.asarray(times, dtype=float), q=q_out, qd=qd_out, multipliers=lam_out,
        position_residual=residuals[0], velocity_residual=residuals[1], reached=counters[0].astype(np.intp),
        messages=messages, steps=counters[1].astype(np.intp), evaluations=counters[2].astype(np.intp),
    )


def _make_kernel(numba: types.ModuleType, dynamics: Callable, constraints: Callable, jacobian: Callable, rate: Callable,
                 n: int, m: int, outputs: int, arrays: tuple[np.ndarray, ...]) -> Callable:
    """The compiled integrator of one model: every run of a batch, one after the other (see the module docstring).

    The pattern, the elimination plan and the tableau are closure constants, frozen into the machine code: passed
    as arguments, every call paid for their reference counts (measured: 8 x the time per run of the pendulum).
    """
    (nonzero, mirror, scale_positions, op_k, op_i, op_start, op_cols, back_start, back_cols, j_rows, j_cols,
     c, a_start, a_index, a_value, w_start, w_index, w_value) = arrays
    njit = functools.partial(numba.njit, cache=False, error_model="numpy")  # IEEE results, as numpy gives, not ZeroDivisionError
    size = n + m
    width = 2 * n
    j_count = outputs - size  # generated matrix entries; J's are the last `mirror` of them
    iterations, tolerance = PROJECTION_ITERATIONS, POSITION_TOLERANCE
    safety, min_factor, max_factor, exponent = SAFETY, MIN_FACTOR, MAX_FACTOR, ERROR_EXPONENT

    @njit
    def pymin(a: float, b: float) -> float:
        return b if b < a else a  # noqa: FURB136 - Python's min(a, b) as ensemble has it, NaN never winning

    @njit
    def pymax(a: float, b: float) -> float:
        return b if b > a else a  # noqa: FURB136

    @njit
    def dense_solve(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> bool:
        """Gaussian elimination with partial pivoting (a and b are overwritten); False where a pivot is zero or x not finite."""
        s = b.shape[0]
        for k in range(s):
            best, row = abs(a[k, k]), k
            for i in range(k + 1, s):
                if abs(a[i, k]) > best:
                    best, row = abs(a[i, k]), i
            if not best > 0.0:
                return False
            if row != k:
                for j in range(s):
                    a[k, j], a[row, j] = a[row, j], a[k, j]
                b[k], b[row] = b[row], b[k]
            for i in range(k + 1, s):
                factor = a[i, k] / a[k, k]
                if factor != 0.0:
                    for j in range(k + 1, s):
                        a[i, j] -= factor * a[k, j]
                    b[i] -= factor * b[k]
        for i in range(s - 1, -1, -1):
            total = b[i]
            for j in range(i + 1, s):
                total = total - a[i, j] * x[j]
            x[i] = total / a[i, i]
        for i in range(s):
            if not np.isfinite(x[i]):
                return False
        return True

    @njit(inline="always")
    def solve(t, q, qd, mu, p, values, matrix, work, right, b, x) -> bool:
        """[qdd; Lambda] into x at one state: ensemble.eliminate's pattern elimination, else partial pivoting."""
        dynamics(t, q, qd, mu, p, values)
        # explicit loops, never slice assignment (numba's slice-assignment lowering alone took 30 s to compile)
        # nor reshape (a call per use: it was most of a 3 x 3 solve's time)
        for i in range(size):
            for j in range(size):
                matrix[i, j] = 0.0
        for k in range(nonzero.shape[0]):
            matrix[nonzero[k] // size, nonzero[k] % size] = values[k]
        first = j_count - mirror.shape[0]
        for k in range(mirror.shape[0]):
            matrix[mirror[k] // size, mirror[k] % size] = -values[first + k]
        scale = 0.0
        for k in range(scale_positions.shape[0]):
            scale = max(scale, abs(matrix[scale_positions[k] // size, scale_positions[k] % size]))
        for i in range(size):
            right[i] = values[j_count + i]
            b[i] = right[i]
            for j in range(size):
                work[i, j] = matrix[i, j]
        for o in range(op_k.shape[0]):
            k, i = op_k[o], op_i[o]
            factor = work[i, k] / work[k, k]
            for c in range(op_start[o], op_start[o + 1]):
                j = op_cols[c]
                work[i, j] -= factor * work[k, j]
            b[i] -= factor * b[k]
        good = True
        for i in range(size - 1, -1, -1):
            pivot = work[i, i]
            if not abs(pivot) > 1e-12 * scale:
                good = False
            total = b[i]
            for c in range(back_start[i], back_start[i + 1]):
                j = back_cols[c]
                total = total - work[i, j] * x[j]
            x[i] = total / pivot
        if good:
            for i in range(size):
                if not np.isfinite(x[i]):
                    good = False
        if good:
            return True
        for i in range(size):
            b[i] = right[i]
            for j in range(size):
                work[i, j] = matrix[i, j]
        return dense_solve(work, b, x)

    @njit
    def minimum_norm(jac, right, step, gram, weights) -> bool:
        """J^T (J J^T)^-1 right into step; False where J J^T is singular."""
        for a in range(m):
            for c in range(m):
                total = jac[a, 0] * jac[c, 0]
                for j in range(1, n):
                    total = total + jac[a, j] * jac[c, j]
                gram[a, c] = total
        rhs = right.copy()
        if not dense_solve(gram, rhs, weights):
            return False
        for j in range(n):
            total = jac[0, j] * weights[0]
            for k in range(1, m):
                total = total + jac[k, j] * weights[k]
            step[j] = total
        return True

    @njit
    def fill_jacobian(t, q, p, entries, jac) -> None:
        jacobian(t, q, p, entries)
        for k in range(jac.shape[0]):
            for j in range(jac.shape[1]):
                jac[k, j] = 0.0
        for k in range(j_rows.shape[0]):
            jac[j_rows[k], j_cols[k]] = entries[k]

    @njit
    def project(t, q, qd, p, f, entries, rates, jac, gram, weights, step, residual) -> bool:
        """ensemble.project for one run: Gauss-Newton on f(q, t) = 0, then qd onto J qd + df/dt = 0 (minimum norm)."""
        ok = True
        for _ in range(iterations):
            constraints(t, q, p, f)
            largest, biggest = 0.0, 0.0
            for k in range(m):
                largest = max(largest, abs(f[k]))
            for j in range(n):
                biggest = max(biggest, abs(q[j]))
            if largest <= tolerance * max(1.0, biggest):
                break
            fill_jacobian(t, q, p, entries, jac)
            if not minimum_norm(jac, f[:m], step, gram, weights):
                ok = False
                break
            for j in range(n):
                q[j] = q[j] - step[j]
        fill_jacobian(t, q, p, entries, jac)
        rate(t, q, p, rates)
        for k in range(m):
            total = jac[k, 0] * qd[0]
            for j in range(1, n):
                total = total + jac[k, j] * qd[j]
            residual[k] = total + rates[k]
        if not minimum_norm(jac, residual, step, gram, weights):
            return False
        for j in range(n):
            qd[j] = qd[j] - step[j]
        return ok

    @njit
    def kernel(times, mu_all, p_all, q0, qd0, rtol, atol, q_out, qd_out, lam_out, status, failed_at, counters, residuals):
        count, samples = mu_all.shape[0], times.shape[0]
        stages_count = c.shape[0]
        values = np.empty(outputs)
        matrix = np.empty((size, size))
        work = np.empty((size, size))
        right = np.empty(size)
        b = np.empty(size)
        x = np.empty(size)
        stages = np.empty((stages_count + 1, width))
        y, y_new, y_stage, f0 = np.empty(width), np.empty(width), np.empty(width), np.empty(width)
        fm = np.empty(max(m, 1))
        rates = np.empty(max(m, 1))
        entries = np.empty(max(mirror.shape[0], 1))
        jac = np.zeros((max(m, 1), n))
        gram = np.empty((max(m, 1), max(m, 1)))
        weights = np.empty(max(m, 1))
        step = np.empty(n)
        residual = np.empty(max(m, 1))
        for run in range(count):
            mu = mu_all[run]
            p = p_all[:, run].copy()
            for j in range(n):
                y[j] = q0[j, run]
                y[n + j] = qd0[j, run]
            evaluations = 0
            steps = 0
            code = 0
            when = 0.0
            position_residual, velocity_residual = 0.0, 0.0
            for sample in range(samples):
                end = times[sample]
                if sample > 0:
                    start = times[sample - 1]
                    # ensemble._start_interval: f at the start and scipy's initial step
                    t = start
                    evaluations += 1
                    if not solve(t, y[:n], y[n:], mu, p, values, matrix, work, right, b, x):
                        code, when = 1, t
                        break
                    for j in range(n):
                        f0[j] = y[n + j]
                        f0[n + j] = x[j]
                    length = abs(end - start)
                    d0, d1 = 0.0, 0.0
                    for j in range(width):
                        s = atol + abs(y[j]) * rtol
                        d0 += (y[j] / s) * (y[j] / s)
                        d1 += (f0[j] / s) * (f0[j] / s)
                    d0, d1 = np.sqrt(d0) / width**0.5, np.sqrt(d1) / width**0.5
                    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
                    h0 = pymin(h0, length)
                    for j in range(width):
                        y_stage[j] = y[j] + h0 * f0[j]
                    evaluations += 1
                    if not solve(t + h0, y_stage[:n], y_stage[n:], mu, p, values, matrix, work, right, b, x):
                        code, when = 1, t + h0
                        break
                    d2 = 0.0
                    for j in range(width):
                        s = atol + abs(y[j]) * rtol
                        derivative = y_stage[n + j] if j < n else x[j - n]
                        d = (derivative - f0[j]) / s
                        d2 += d * d
                    d2 = np.sqrt(d2) / width**0.5 / h0
                    if d1 <= 1e-15 and d2 <= 1e-15:
                        h1 = pymax(1e-6, h0 * 1e-3)
                    else:
                        h1 = (0.01 / pymax(d1, d2)) ** (1 / 8)
                    h_abs = pymin(pymin(100 * h0, h1), length)
                    rejected = False
                    while t < end:
                        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
                        if rejected and h_abs < min_step:
                            code, when = 2, t
                            break
                        if not rejected and h_abs < min_step:
                            h_abs = min_step
                        t_new = end if t + h_abs > end else t + h_abs  # noqa: FURB136 - ensemble's np.where, exactly
                        h = t_new - t
                        for j in range(width):
                            stages[0, j] = f0[j]
                        for s_index in range(1, stages_count + 1):
                            last = s_index == stages_count
                            if last:
                                t_stage = t_new
                                for j in range(width):
                                    total = stages[w_index[0], j] * w_value[0]
                                    for k in range(1, w_start[1]):
                                        total = total + stages[w_index[k], j] * w_value[k]
                                    y_new[j] = y[j] + h * total
                                    y_stage[j] = y_new[j]
                            else:
                                t_stage = t + c[s_index] * h
                                for j in range(width):
                                    first = a_start[s_index]
                                    total = stages[a_index[first], j] * a_value[first]
                                    for k in range(first + 1, a_start[s_index + 1]):
                                        total = total + stages[a_index[k], j] * a_value[k]
                                    y_stage[j] = y[j] + total * h
                            evaluations += 1
                            if not solve(t_stage, y_stage[:n], y_stage[n:], mu, p, values, matrix, work, right, b, x):
                                code, when = 1, t_stage
                                break
                            for j in range(n):
                                stages[s_index, j] = y_stage[n + j]
                                stages[s_index, n + j] = x[j]
                        if code:
                            break
                        err5, err3 = 0.0, 0.0
                        for j in range(width):
                            s = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                            total = stages[w_index[w_start[1]], j] * w_value[w_start[1]]
                            for k in range(w_start[1] + 1, w_start[2]):
                                total = total + stages[w_index[k], j] * w_value[k]
                            total = total / s
                            err5 += total * total
                            total = stages[w_index[w_start[2]], j] * w_value[w_start[2]]
                            for k in range(w_start[2] + 1, w_start[3]):
                                total = total + stages[w_index[k], j] * w_value[k]
                            total = total / s
                            err3 += total * total
                        if err5 == 0.0 and err3 == 0.0:
                            error = 0.0
                        else:
                            error = abs(h) * err5 / np.sqrt((err5 + 0.01 * err3) * width)
                        if error < 1.0:
                            factor = max_factor if error == 0.0 else pymin(max_factor, safety * error**exponent)
                            if rejected:
                                factor = pymin(1.0, factor)
                            h_abs = h_abs * factor
                            t = t_new
                            for j in range(width):
                                y[j] = y_new[j]
                                f0[j] = stages[stages_count, j]
                            steps += 1
                            rejected = False
                        else:
                            h_abs = h_abs * pymax(min_factor, safety * error**exponent)
                            rejected = True
                    if code:
                        break
                # ensemble._record: residuals before the projection, the projection, the state and the multipliers
                q, qd = y[:n], y[n:]
                ok = True
                if sample > 0 and m > 0:
                    constraints(end, q, p, fm)
                    fill_jacobian(end, q, p, entries, jac)
                    rate(end, q, p, rates)
                    largest, fastest = 0.0, 0.0
                    for k in range(m):
                        largest = max(largest, abs(fm[k]))
                        total = jac[k, 0] * qd[0]
                        for j in range(1, n):
                            total = total + jac[k, j] * qd[j]
                        fastest = max(fastest, abs(total + rates[k]))
                    position_residual = pymax(position_residual, largest)
                    velocity_residual = pymax(velocity_residual, fastest)
                    ok = project(end, q, qd, p, fm, entries, rates, jac, gram, weights, step, residual)
                for j in range(width):
                    if not np.isfinite(y[j]):
                        ok = False
                if not ok:
                    code, when = 3, end
                    break
                regular = solve(end, q, qd, mu, p, values, matrix, work, right, b, x)
                for j in range(n):
                    q_out[sample, j, run] = y[j]
                    qd_out[sample, j, run] = y[n + j]
                for k in range(m):
                    lam_out[sample, k, run] = x[n + k] * np.exp(mu * end) if regular else np.nan
                counters[0, run] = sample + 1
            status[run] = code
            failed_at[run] = when
            counters[1, run] = steps
            counters[2, run] = evaluations
            residuals[0, run] = position_residual
            residuals[1, run] = velocity_residual

    return kernel
