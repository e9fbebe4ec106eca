"""The compiled sweep engine: holocon.numeric.ensemble's integration, run by run in machine code (numba).

The model's generated source (holocon.numeric.model: the dynamics output of [M -J^T; J 0], the constraint
values, J's nonzero entries and df/dt) is validated as always, rewritten into functions that write through
raw pointers (`_kernel_source`: list unpacking becomes indexing, the returned list becomes stores) and compiled
by numba with fixed signatures. The integrator (`_integrator`) does not depend on the model: it is compiled once
per process and takes the model's functions as function pointers and its sparsity pattern and elimination plan
as index arrays, so a further system costs only its own four small functions. It follows
holocon.numeric.ensemble step for step: scipy's DOP853 coefficients, initial-step rule, error norm and
step-size control over the whole interval, samples from the dense output (the same 3 extra stages, only for
a step with a sample inside) projected for output, the same residual bound after every step with a
projection and restart where it is exceeded (the same Gauss-Newton and minimum-norm velocity steps),
ensemble.accelerations' elimination on the whole pattern of [M -J^T; J 0] (J's mirror included) with the same
pivot test, falling back to partial pivoting: the same accepted steps, evaluations and projections. Every run is integrated alone
in the compiled loop, so a run's numbers cannot depend on its batch, the batch size or the worker count;
failures are per run. The explicit form (no constraints) and the mass-matrix form go through the same code: with
m = 0 the solve is M qdd = b + Q.

Nothing compiled is cached across processes (numba's cache is off): each process compiles the integrator once
and each system's functions once, and reports the time (`CompiledModel.compile_seconds`). numba is an optional
dependency (`pip install 'holocon[fast]'`); without it, asking for this engine is a UsageError.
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
from holocon.numeric.integrate import PROJECTION_THRESHOLD
from holocon.numeric.model import CONSTANT_NAMES, FUNCTION_NAMES, NumericModel, validate_source
from holocon.numeric.projection import POSITION_TOLERANCE, PROJECTION_ITERATIONS
from holocon.settings import ENGINES  # noqa: F401  (the engine names, re-exported)

_COLLAPSED = "the step size collapsed (required step size is less than spacing between numbers)"
_MANIFOLD = "the state left the constraint manifold (the projection failed or the state is not finite)"
_REASONS = ("", _SINGULAR, _COLLAPSED, _MANIFOLD)  # the kernel's status codes 1, 2, 3
_KERNEL_FUNCTIONS = ("dynamics", "constraints", "jacobian", "constraint_rate")
# statements of a straight-line elimination at most (`_pattern_source`): numba's compile time grows with them (a
# 10-chain's plan, over this bound, would compile for longer than its loops save in a sweep of a thousand runs)
PATTERN_STATEMENTS = 300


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


def _signatures(numba: types.ModuleType) -> tuple[object, object, object]:
    """numba signatures of the compiled model functions: dynamics (t, q, qd, mu, p, out), the constraints' (t, q, p, out), pattern (values, x).

    The vectors are raw pointers to float64, not arrays: an array passed through a function pointer is
    reference-counted at every call (two atomic operations per array, which dominated a small system's run time).
    """
    f8, i8, pointer = numba.types.float64, numba.types.int64, numba.types.CPointer(numba.types.float64)
    return i8(f8, pointer, pointer, f8, pointer, pointer), i8(f8, pointer, pointer, pointer), i8(pointer, pointer)


def _compile_function(numba: types.ModuleType, source: str, name: str) -> Callable:
    """The rewritten function, executed with numpy's elementwise functions only and compiled now by numba (no disk cache)."""
    namespace: dict[str, object] = {"__builtins__": {}}
    namespace.update({function: getattr(np, function) for function in FUNCTION_NAMES})
    namespace.update({"pi": np.pi, "e": np.e})
    assert set(namespace) - {"__builtins__"} <= FUNCTION_NAMES | CONSTANT_NAMES
    # as numeric.model builds its functions: the module is compiled and its one function made from its code object,
    # so no module code runs (the source is holocon's validated arithmetic, rewritten to fill `_out`)
    module = compile(_kernel_source(source, name), f"<holocon compiled {name}>", "exec")
    code = next(const for const in module.co_consts if isinstance(const, types.CodeType) and const.co_name == f"_{name}")
    dynamics, constraint, _ = _signatures(numba)
    # an explicit signature compiles it here, once, and gives the integrator a function pointer of a fixed type
    return numba.njit(dynamics if name == "dynamics" else constraint, cache=False, error_model="numpy")(
        types.FunctionType(code, namespace, f"_{name}"))


@dataclass(frozen=True)
class CompiledModel:
    """A numeric model's compiled functions, the index arrays the integrator reads and the time its compilation took."""

    model: NumericModel
    functions: tuple[Callable, ...]  # dynamics, constraints, jacobian, constraint_rate (numba, explicit signatures)
    pattern: Callable  # the straight-line elimination (`_pattern_source`), or a placeholder where `unrolled` is 0
    unrolled: int  # 1 where `pattern` is the model's elimination, 0 where the integrator's loops run the plan
    arrays: tuple[np.ndarray, ...]  # the pattern's rows and columns and the elimination plan (`_plan_arrays`)
    compile_seconds: float  # this model's functions, plus the integrator where this call compiled it (once per process)


def _plan_arrays(model: NumericModel) -> tuple[np.ndarray, ...]:
    """The dynamics output's layout and ensemble's elimination plan as flat integer arrays (CSR-like for the column lists)."""
    size = model.n + model.m
    # ensemble.accelerations' plan: on the whole pattern, J's mirror (-J^T, not generated) included; the plan of the
    # generated entries alone never eliminated into the -J^T columns, failed the pivot test at every evaluation of
    # a constrained system and left every solve to the dense fallback
    pattern = tuple(int(i) for i in model.pattern)
    operations, back = elimination_plan(pattern, size)
    op_k = np.array([k for k, _, _ in operations], dtype=np.int64)
    op_i = np.array([i for _, i, _ in operations], dtype=np.int64)
    op_start = np.cumsum([0, *(len(columns) for _, _, columns in operations)]).astype(np.int64)
    op_cols = np.array([j for _, _, columns in operations for j in columns], dtype=np.int64)
    back_start = np.cumsum([0, *(len(columns) for columns in back)]).astype(np.int64)
    back_cols = np.array([j for columns in back for j in columns], dtype=np.int64)
    scale_positions = np.array(sorted(set(pattern)), dtype=np.int64)
    structure = model._solver.structure
    # flat positions split into rows and columns here: a runtime integer division per entry and evaluation was a
    # large part of a small system's solve
    positions = [np.asarray(array, dtype=np.int64) for array in (model.nonzero, structure.mirror, scale_positions)]
    split = [part for flat in positions for part in (flat // size, flat % size)]
    # every entry the elimination reads or writes: the pattern, its fill-in and the diagonal (the pivots)
    filled = sorted({*pattern, *(i * size + j for _, i, columns in operations for j in columns), *(i * (size + 1) for i in range(size))})
    return tuple(np.ascontiguousarray(array, dtype=np.int64) for array in (
        *split, op_k, op_i, op_start, op_cols, back_start, back_cols, structure.j_rows, structure.j_cols, filled,
    ))


@functools.cache
def _tableau() -> tuple[np.ndarray, ...]:
    """scipy's DOP853 coefficients with the zero entries dropped: c, then (start, index, value) of A and of the weights B, E5, E3."""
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


@functools.cache
def _dense_tableau() -> tuple[np.ndarray, ...]:
    """The dense output's coefficients, zero entries dropped: c of the 3 extra stages, (start, index, value) of their A rows and of D."""
    from scipy.integrate._ivp import dop853_coefficients as coefficients

    stages, extended = coefficients.N_STAGES, coefficients.N_STAGES_EXTENDED

    def rows(matrix: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = np.cumsum([0, *(sum(1 for v in row if v != 0) for row in matrix)]).astype(np.int64)
        index = np.array([j for row in matrix for j, v in enumerate(row) if v != 0], dtype=np.int64)
        value = np.array([float(v) for row in matrix for v in row if v != 0], dtype=float)
        return start, index, value

    extra = rows([[float(coefficients.A[s, j]) for j in range(s)] for s in range(stages + 1, extended)])
    d = rows([[float(v) for v in row] for row in coefficients.D])
    return (np.asarray(coefficients.C[stages + 1 : extended], dtype=float), *extra, *d)


def compile_model(model: NumericModel) -> CompiledModel:
    """Compile the model's functions (and, first in a process, the integrator) with numba, in this process only, and time it."""
    numba = _require_numba()
    if model.code is None:
        raise UsageError("the compiled engine needs a numeric model built from generated source")
    started = time.perf_counter()
    _integrator(numba)
    functions = tuple(_compile_function(numba, model.code.sources[name], name) for name in _KERNEL_FUNCTIONS)
    arrays = _plan_arrays(model)
    source = _pattern_source(model.n + model.m, len(model.nonzero) + model.n + model.m, arrays)
    pattern = _no_pattern(numba) if source is None else _compile_pattern(numba, source)
    return CompiledModel(model, functions, pattern, int(source is not None), arrays, time.perf_counter() - started)


def _pattern_source(size: int, outputs: int, arrays: tuple[np.ndarray, ...]) -> str | None:
    """The integrator's `eliminate` for this plan as straight-line code on local scalars; None past PATTERN_STATEMENTS.

    The same operations in the same order (so the same numbers, bit for bit), with the plan's indices as constants:
    no index arrays, no work matrix in memory. A large plan stays with the loops, whose compile time does not grow.
    """
    (nonzero_row, nonzero_col, mirror_row, mirror_col, scale_row, scale_col, op_k, op_i, op_start, op_cols, back_start,
     back_cols, _, _, filled) = (array.tolist() for array in arrays)
    j_count = outputs - size
    first = j_count - len(mirror_row)
    entry = {position: "0.0" for position in filled}
    for k, (i, j) in enumerate(zip(nonzero_row, nonzero_col)):
        entry[i * size + j] = f"_v[{k}]"
    for k, (i, j) in enumerate(zip(mirror_row, mirror_col)):
        entry[i * size + j] = f"-_v[{first + k}]"
    lines = [f"w{position} = {value}" for position, value in entry.items()]
    lines += ["scale = 0.0", *(f"scale = max(scale, abs(w{i * size + j}))" for i, j in zip(scale_row, scale_col))]
    lines += [f"b{i} = _v[{j_count + i}]" for i in range(size)]
    for o, (k, i) in enumerate(zip(op_k, op_i)):
        lines.append(f"factor = w{i * size + k} / w{k * size + k}")
        lines += [f"w{i * size + j} = w{i * size + j} - factor * w{k * size + j}" for j in op_cols[op_start[o] : op_start[o + 1]]]
        lines.append(f"b{i} = b{i} - factor * b{k}")
    lines.append("good = 1")
    for i in range(size - 1, -1, -1):
        lines += [f"if not abs(w{i * (size + 1)}) > 1e-12 * scale:", "    good = 0", f"total = b{i}"]
        lines += [f"total = total - w{i * size + j} * x{j}" for j in back_cols[back_start[i] : back_start[i + 1]]]
        lines.append(f"x{i} = total / w{i * (size + 1)}")
    lines += [f"_x[{i}] = x{i}" for i in range(size)]
    lines += [line for i in range(size) for line in (f"if not isfinite(x{i}):", "    good = 0")]
    if len(lines) > PATTERN_STATEMENTS:
        return None
    return "def _pattern(_v, _x):\n" + "".join(f"    {line}\n" for line in lines) + "    return good\n"


def _compile_pattern(numba: types.ModuleType, source: str) -> Callable:
    """`_pattern_source`'s function (holocon's own arithmetic on the plan's constants), compiled now by numba."""
    namespace: dict[str, object] = {"__builtins__": {}, "abs": abs, "max": max, "isfinite": np.isfinite}
    module = compile(source, "<holocon compiled pattern>", "exec")
    code = next(const for const in module.co_consts if isinstance(const, types.CodeType) and const.co_name == "_pattern")
    return numba.njit(_signatures(numba)[2], cache=False, error_model="numpy")(types.FunctionType(code, namespace, "_pattern"))


@functools.cache
def _no_pattern(numba: types.ModuleType) -> Callable:
    """The placeholder `pattern` of a model whose plan runs in the integrator's loops (never called there)."""
    return _compile_pattern(numba, "def _pattern(_v, _x):\n    return 0\n")


def _call(compiled: CompiledModel, batch: BatchInput, times: np.ndarray, rtol: float, atol: float) -> tuple[np.ndarray, ...]:
    n, m = compiled.model.n, compiled.model.m
    count, samples = batch.mu.shape[0], len(times)
    q_out = np.full((samples, n, count), np.nan)
    qd_out = np.full((samples, n, count), np.nan)
    lam_out = np.full((samples, m, count), np.nan)
    status = np.zeros(count, dtype=np.int64)
    failed_at = np.zeros(count)
    counters = np.zeros((4, count), dtype=np.int64)  # reached, steps, evaluations, projections
    residuals = np.zeros((2, count))
    if not count:
        return q_out, qd_out, lam_out, status, failed_at, counters, residuals
    sizes = np.array([n, m, len(compiled.model.nonzero) + n + m, compiled.unrolled], dtype=np.int64)
    with np.errstate(all="ignore"):
        _integrator(_require_numba())(
            *compiled.functions, compiled.pattern, sizes, compiled.arrays,
            np.ascontiguousarray(times, dtype=float), np.ascontiguousarray(batch.mu, dtype=float),
            np.ascontiguousarray(np.ascontiguousarray(batch.p, dtype=float).reshape(-1, count)),
            np.ascontiguousarray(batch.q0, dtype=float), np.ascontiguousarray(batch.qd0, dtype=float), float(rtol), float(atol),
            q_out, qd_out, lam_out, status, failed_at, counters, residuals,
        )
    return q_out, qd_out, lam_out, status, failed_at, counters, residuals


def integrate_batch_compiled(
    compiled: CompiledModel, batch: BatchInput, times: np.ndarray, *, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
) -> BatchResult:
    """holocon.numeric.ensemble.integrate_batch's result, computed by the compiled integrator run by run."""
    q_out, qd_out, lam_out, status, failed_at, counters, residuals = _call(compiled, batch, times, rtol, atol)
    messages = tuple(
        "" if code == 0 else f"the integration failed at t = {float(when):.6g}: {_REASONS[code]}"
        for code, when in zip(status.tolist(), failed_at.tolist())
    )
    return BatchResult(
        times=np.asarray(times, dtype=float), q=q_out, qd=qd_out, multipliers=lam_out,
        position_residual=residuals[0], velocity_residual=residuals[1], reached=counters[0].astype(np.intp),
        messages=messages, steps=counters[1].astype(np.intp), evaluations=counters[2].astype(np.intp),
        projections=counters[3].astype(np.intp),
    )


@functools.cache
def _integrator(numba: types.ModuleType) -> Callable:
    """The model-independent integrator, compiled once per process (see the module docstring).

    The model enters as function pointers of fixed signatures (`_signatures`) and index arrays, so one compiled
    integrator serves every model: a new system costs only the compilation of its own four small functions.
    """
    # IEEE results, as numpy gives, not ZeroDivisionError; the helpers are never called from Python, so they get
    # no CPython or C wrapper (each wrapper is lowered and optimised too)
    njit = functools.partial(numba.njit, cache=False, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
    nb = numba.types
    iterations, tolerance = PROJECTION_ITERATIONS, POSITION_TOLERANCE
    # the tableau is model-independent: as closure constants it is frozen into the machine code, where the stage sums
    # unroll (read from argument arrays, they were a large part of a small system's time per evaluation)
    c, a_start, a_index, a_value, w_start, w_index, w_value = _tableau()
    e_c, e_start, e_index, e_value, d_start, d_index, d_value = _dense_tableau()
    threshold = PROJECTION_THRESHOLD
    safety, min_factor, max_factor, exponent = SAFETY, MIN_FACTOR, MAX_FACTOR, ERROR_EXPONENT

    from numba.extending import intrinsic

    @intrinsic
    def data(typing_context: object, array: object) -> tuple[object, Callable]:
        """A C-contiguous array's data pointer (no reference counting; the array must outlive its use)."""

        def codegen(context: object, builder: object, signature: object, arguments: tuple) -> object:
            return context.make_array(signature.args[0])(context, builder, arguments[0]).data

        return nb.CPointer(array.dtype)(array), codegen

    @njit
    def pymin(a: float, b: float) -> float:
        return b if b < a else a  # noqa: FURB136 - Python's min(a, b) as ensemble has it, NaN never winning

    @njit
    def pymax(a: float, b: float) -> float:
        return b if b > a else a  # noqa: FURB136

    @njit
    def dense_solve(s: int, a: object, b: object, x: object) -> bool:
        """Gaussian elimination with partial pivoting on the row-major s x s `a` (a and b are overwritten); False where a pivot is zero or x not finite."""
        for k in range(s):
            best, row = abs(a[k * s + k]), k
            for i in range(k + 1, s):
                if abs(a[i * s + k]) > best:
                    best, row = abs(a[i * s + k]), i
            if not best > 0.0:
                return False
            if row != k:
                for j in range(s):
                    a[k * s + j], a[row * s + j] = a[row * s + j], a[k * s + j]
                b[k], b[row] = b[row], b[k]
            for i in range(k + 1, s):
                factor = a[i * s + k] / a[k * s + k]
                if factor != 0.0:
                    for j in range(k + 1, s):
                        a[i * s + j] -= factor * a[k * s + j]
                    b[i] -= factor * b[k]
        for i in range(s - 1, -1, -1):
            total = b[i]
            for j in range(i + 1, s):
                total = total - a[i * s + j] * x[j]
            x[i] = total / a[i * s + i]
        for i in range(s):
            if not np.isfinite(x[i]):
                return False
        return True

    @njit
    def eliminate(plan, counts, size, j_count, values, work, b, x) -> bool:
        """ensemble.eliminate for one run on raw pointers: the pattern's elimination and pivot test; False where it fails."""
        (nonzero_row, nonzero_col, mirror_row, mirror_col, scale_row, scale_col, op_k, op_i, op_start, op_cols, back_start,
         back_cols, filled) = plan
        nonzeros, mirrors, scales, operations, fills, _ = counts
        # the pattern's entries only (fill-in and diagonal included: all the elimination reads), never all size^2
        for k in range(fills):
            work[filled[k]] = 0.0
        for k in range(nonzeros):
            work[nonzero_row[k] * size + nonzero_col[k]] = values[k]
        first = j_count - mirrors
        for k in range(mirrors):
            work[mirror_row[k] * size + mirror_col[k]] = -values[first + k]
        scale = 0.0
        for k in range(scales):
            scale = max(scale, abs(work[scale_row[k] * size + scale_col[k]]))
        for i in range(size):
            b[i] = values[j_count + i]
        for o in range(operations):
            k, i = op_k[o], op_i[o]
            factor = work[i * size + k] / work[k * size + k]
            for c in range(op_start[o], op_start[o + 1]):
                j = op_cols[c]
                work[i * size + j] -= factor * work[k * size + j]
            b[i] -= factor * b[k]
        good = True
        for i in range(size - 1, -1, -1):
            pivot = work[i * size + i]
            if not abs(pivot) > 1e-12 * scale:
                good = False
            total = b[i]
            for c in range(back_start[i], back_start[i + 1]):
                j = back_cols[c]
                total = total - work[i * size + j] * x[j]
            x[i] = total / pivot
        if good:
            for i in range(size):
                if not np.isfinite(x[i]):
                    good = False
        return good

    @njit
    def solve(dynamics, pattern, plan, counts, size, j_count, t, q, qd, mu, p, buffers) -> bool:
        """[qdd; Lambda] into x at one state: the pattern's elimination, else partial pivoting.

        Every vector and matrix here is a raw pointer (matrices row-major): arrays passed to a function that is
        called at every evaluation were reference-counted at every call, a large part of a small system's run time.
        The elimination is the model's straight-line `pattern` function where it has one (`_pattern_source`).
        """
        nonzero_row, nonzero_col, mirror_row, mirror_col = plan[0], plan[1], plan[2], plan[3]
        nonzeros, mirrors, unrolled = counts[0], counts[1], counts[5]
        values, work, b, x = buffers
        dynamics(t, q, qd, mu, p, values)
        if unrolled:
            if pattern(values, x) == 1:
                return True
        elif eliminate(plan, counts, size, j_count, values, work, b, x):
            return True
        # the whole matrix, for partial pivoting
        first = j_count - mirrors
        for i in range(size * size):
            work[i] = 0.0
        for k in range(nonzeros):
            work[nonzero_row[k] * size + nonzero_col[k]] = values[k]
        for k in range(mirrors):
            work[mirror_row[k] * size + mirror_col[k]] = -values[first + k]
        for i in range(size):
            b[i] = values[j_count + i]
        return dense_solve(size, work, b, x)

    @njit
    def minimum_norm(n, m, jac, right, step, gram, weights, rhs) -> bool:
        """J^T (J J^T)^-1 right into step; False where J J^T is singular."""
        for a in range(m):
            for c in range(m):
                total = jac[a, 0] * jac[c, 0]
                for j in range(1, n):
                    total = total + jac[a, j] * jac[c, j]
                gram[a, c] = total
        for k in range(m):
            rhs[k] = right[k]
        if not dense_solve(m, data(gram), data(rhs), data(weights)):
            return False
        for j in range(n):
            total = jac[0, j] * weights[0]
            for k in range(1, m):
                total = total + jac[k, j] * weights[k]
            step[j] = total
        return True

    @njit
    def fill_jacobian(jacobian, j_rows, j_cols, t, q, p, entries, jac) -> None:
        jacobian(t, data(q), data(p), data(entries))
        for k in range(jac.shape[0]):
            for j in range(jac.shape[1]):
                jac[k, j] = 0.0
        for k in range(j_rows.shape[0]):
            jac[j_rows[k], j_cols[k]] = entries[k]

    @njit
    def project(constraints, jacobian, rate, j_rows, j_cols, n, m, t, q, qd, p, f, entries, rates, jac, gram, weights,
                step, residual, rhs) -> bool:
        """ensemble.project for one run: Gauss-Newton on f(q, t) = 0, then qd onto J qd + df/dt = 0 (minimum norm)."""
        ok = True
        for _ in range(iterations):
            constraints(t, data(q), data(p), data(f))
            largest, biggest = 0.0, 0.0
            for k in range(m):
                largest = max(largest, abs(f[k]))
            for j in range(n):
                biggest = max(biggest, abs(q[j]))
            if largest <= tolerance * max(1.0, biggest):
                break
            fill_jacobian(jacobian, j_rows, j_cols, t, q, p, entries, jac)
            if not minimum_norm(n, m, jac, f, step, gram, weights, rhs):
                ok = False
                break
            for j in range(n):
                q[j] = q[j] - step[j]
        fill_jacobian(jacobian, j_rows, j_cols, t, q, p, entries, jac)
        rate(t, data(q), data(p), data(rates))
        for k in range(m):
            total = jac[k, 0] * qd[0]
            for j in range(1, n):
                total = total + jac[k, j] * qd[j]
            residual[k] = total + rates[k]
        if not minimum_norm(n, m, jac, residual, step, gram, weights, rhs):
            return False
        for j in range(n):
            qd[j] = qd[j] - step[j]
        return ok

    @njit
    def residuals(constraints, jacobian, rate, j_rows, j_cols, n, m, t, q, qd, p, fm, entries, rates, jac) -> tuple[float, float]:
        """max |f| and max |J qd + df/dt| at one state (ensemble._residuals)."""
        constraints(t, data(q), data(p), data(fm))
        fill_jacobian(jacobian, j_rows, j_cols, t, q, p, entries, jac)
        rate(t, data(q), data(p), data(rates))
        largest, fastest = 0.0, 0.0
        for k in range(m):
            largest = max(largest, abs(fm[k]))
            total = jac[k, 0] * qd[0]
            for j in range(1, n):
                total = total + jac[k, j] * qd[j]
            fastest = max(fastest, abs(total + rates[k]))
        return largest, fastest

    dynamics_type, constraint_type, pattern_type = (nb.FunctionType(signature) for signature in _signatures(numba))
    vector, indices = nb.float64[::1], nb.int64[::1]
    signature = nb.void(
        dynamics_type, constraint_type, constraint_type, constraint_type, pattern_type, indices, nb.UniTuple(indices, 15),
        vector, vector, nb.float64[:, ::1], nb.float64[:, ::1], nb.float64[:, ::1], nb.float64, nb.float64,
        nb.float64[:, :, ::1], nb.float64[:, :, ::1], nb.float64[:, :, ::1], indices, vector, nb.int64[:, ::1], nb.float64[:, ::1],
    )

    @numba.njit(signature, cache=False, error_model="numpy")
    def kernel(dynamics, constraints, jacobian, rate, pattern, sizes, plan, times, mu_all, p_all, q0, qd0, rtol, atol,
               q_out, qd_out, lam_out, status, failed_at, counters, residuals_out):
        n, m, outputs = sizes[0], sizes[1], sizes[2]
        mirror_row, j_rows, j_cols = plan[2], plan[12], plan[13]
        # the plan's pointers stay valid: `plan` is an argument, alive for the whole call
        pointers = (data(plan[0]), data(plan[1]), data(plan[2]), data(plan[3]), data(plan[4]), data(plan[5]), data(plan[6]),
                    data(plan[7]), data(plan[8]), data(plan[9]), data(plan[10]), data(plan[11]), data(plan[14]))
        counts = (plan[0].shape[0], plan[2].shape[0], plan[4].shape[0], plan[6].shape[0], plan[14].shape[0], sizes[3])
        size, width = n + m, 2 * n
        j_count = outputs - size  # generated matrix entries; J's are the last `mirror` of them
        count, samples = mu_all.shape[0], times.shape[0]
        stages_count = c.shape[0]
        values = np.empty(outputs)
        work = np.empty((size, size))
        b = np.empty(size)
        x = np.empty(size)
        stages = np.empty((stages_count + 1 + e_c.shape[0], width))  # the step's stages, f at its end, the dense output's
        dense = np.empty((7, width))  # the interpolant's rows F
        y, y_new, y_stage, f0 = np.empty(width), np.empty(width), np.empty(width), np.empty(width)
        y_old, y_sample = np.empty(width), np.empty(width)
        # views made once: a slice per evaluation costs a reference-counted array each time
        q, qd, q_stage, qd_stage = y[:n], y[n:], y_stage[:n], y_stage[n:]
        q_sample, qd_sample = y_sample[:n], y_sample[n:]
        fm = np.empty(max(m, 1))
        rates = np.empty(max(m, 1))
        entries = np.empty(max(mirror_row.shape[0], 1))
        jac = np.zeros((max(m, 1), n))
        gram = np.empty((max(m, 1), max(m, 1)))
        weights = np.empty(max(m, 1))
        step = np.empty(n)
        residual = np.empty(max(m, 1))
        rhs = np.empty(max(m, 1))
        p = np.empty(p_all.shape[0])
        start, end = times[0], times[samples - 1]
        for run in range(count):
            # taken in the loop, so that these arrays are live (not freed) wherever the pointers are used
            buffers = (data(values), data(work), data(b), data(x))
            q_pointer, qd_pointer, q_stage_pointer, qd_stage_pointer, p_pointer = data(q), data(qd), data(q_stage), data(qd_stage), data(p)
            q_sample_pointer, qd_sample_pointer = data(q_sample), data(qd_sample)
            mu = mu_all[run]
            for k in range(p_all.shape[0]):
                p[k] = p_all[k, run]
            for j in range(n):
                y[j] = q0[j, run]
                y[n + j] = qd0[j, run]
            evaluations = 0
            steps = 0
            projections = 0
            code = 0
            when = 0.0
            position_residual, velocity_residual = 0.0, 0.0
            # ensemble.integrate_batch's first sample: the initial state as given, and its multipliers
            t = start
            finite = True
            for j in range(width):
                if not np.isfinite(y[j]):
                    finite = False
            if not finite:
                code, when = 3, t
            else:
                regular = solve(dynamics, pattern, pointers, counts, size, j_count, t, q_pointer, qd_pointer, mu, p_pointer, buffers)
                for j in range(n):
                    q_out[0, j, run] = y[j]
                    qd_out[0, j, run] = y[n + j]
                for k in range(m):
                    lam_out[0, k, run] = x[n + k] * np.exp(mu * t) if regular else np.nan
                counters[0, run] = 1
            following = 1  # the first sample not yet taken
            h_abs, h, t_old = 0.0, 0.0, t
            if code == 0 and samples > 1:
                # ensemble._start: f at the start and scipy's initial step over the whole interval
                evaluations += 1
                if not solve(dynamics, pattern, pointers, counts, size, j_count, t, q_pointer, qd_pointer, mu, p_pointer, buffers):
                    code, when = 1, t
                else:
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
                    if not solve(dynamics, pattern, pointers, counts, size, j_count, t + h0, q_stage_pointer, qd_stage_pointer, mu, p_pointer, buffers):
                        code, when = 1, t + h0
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
                while code == 0 and t < end:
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
                        if not solve(dynamics, pattern, pointers, counts, size, j_count, t_stage, q_stage_pointer, qd_stage_pointer, mu, p_pointer, buffers):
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
                    if not error < 1.0:
                        h_abs = h_abs * pymax(min_factor, safety * error**exponent)
                        rejected = True
                        continue
                    factor = max_factor if error == 0.0 else pymin(max_factor, safety * error**exponent)
                    if rejected:
                        factor = pymin(1.0, factor)
                    h_abs = h_abs * factor
                    t_old, t = t, t_new
                    for j in range(width):
                        y_old[j] = y[j]
                        y[j] = y_new[j]
                        f0[j] = stages[stages_count, j]
                    steps += 1
                    rejected = False
                    # ensemble._take_samples: the samples in (t_old, t] from the dense output, measured and projected
                    if following < samples and times[following] < t:
                        # ensemble._dense_output: the extra stages, then the interpolant's rows
                        for e in range(e_c.shape[0]):
                            s_index = stages_count + 1 + e
                            t_stage = t_old + e_c[e] * h
                            for j in range(width):
                                first = e_start[e]
                                total = stages[e_index[first], j] * e_value[first]
                                for k in range(first + 1, e_start[e + 1]):
                                    total = total + stages[e_index[k], j] * e_value[k]
                                y_stage[j] = y_old[j] + total * h
                            evaluations += 1
                            if not solve(dynamics, pattern, pointers, counts, size, j_count, t_stage, q_stage_pointer, qd_stage_pointer, mu, p_pointer, buffers):
                                code, when = 1, t_stage
                                break
                            for j in range(n):
                                stages[s_index, j] = y_stage[n + j]
                                stages[s_index, n + j] = x[j]
                        if code:
                            break
                        for j in range(width):
                            delta = y[j] - y_old[j]
                            dense[0, j] = delta
                            dense[1, j] = h * stages[0, j] - delta
                            dense[2, j] = 2 * delta - h * (stages[stages_count, j] + stages[0, j])
                            for row in range(4):
                                first = d_start[row]
                                total = stages[d_index[first], j] * d_value[first]
                                for k in range(first + 1, d_start[row + 1]):
                                    total = total + stages[d_index[k], j] * d_value[k]
                                dense[3 + row, j] = h * total
                    while following < samples and times[following] <= t:
                        t_sample = times[following]
                        if t_sample == t:
                            for j in range(width):
                                y_sample[j] = y[j]
                        else:
                            # ensemble._interpolate: scipy's Dop853DenseOutput, the same operations in the same order
                            fraction = (t_sample - t_old) / h
                            for j in range(width):
                                total = 0.0
                                for row in range(7):
                                    total = total + dense[6 - row, j]
                                    total = total * fraction if row % 2 == 0 else total * (1 - fraction)
                                y_sample[j] = total + y_old[j]
                        ok = True
                        if m > 0:
                            largest, fastest = residuals(constraints, jacobian, rate, j_rows, j_cols, n, m, t_sample, q_sample,
                                                         qd_sample, p, fm, entries, rates, jac)
                            position_residual = pymax(position_residual, largest)
                            velocity_residual = pymax(velocity_residual, fastest)
                            ok = project(constraints, jacobian, rate, j_rows, j_cols, n, m, t_sample, q_sample, qd_sample, p, fm,
                                         entries, rates, jac, gram, weights, step, residual, rhs)
                        for j in range(width):
                            if not np.isfinite(y_sample[j]):
                                ok = False
                        if not ok:
                            code, when = 3, t_sample
                            break
                        regular = solve(dynamics, pattern, pointers, counts, size, j_count, t_sample, q_sample_pointer,
                                        qd_sample_pointer, mu, p_pointer, buffers)
                        for j in range(n):
                            q_out[following, j, run] = y_sample[j]
                            qd_out[following, j, run] = y_sample[n + j]
                        for k in range(m):
                            lam_out[following, k, run] = x[n + k] * np.exp(mu * t_sample) if regular else np.nan
                        following += 1
                        counters[0, run] = following
                    if code or m == 0 or not t < end:
                        continue
                    # ensemble._control_drift: holocon solve's residual bound after the step; a projection restarts there
                    largest, fastest = residuals(constraints, jacobian, rate, j_rows, j_cols, n, m, t, q, qd, p, fm, entries, rates, jac)
                    position_residual = pymax(position_residual, largest)
                    velocity_residual = pymax(velocity_residual, fastest)
                    biggest, quickest = 0.0, 0.0
                    for j in range(n):
                        biggest = max(biggest, abs(y[j]))
                        quickest = max(quickest, abs(y[n + j]))
                    if not pymax(largest / pymax(1.0, biggest), fastest / pymax(1.0, quickest)) > threshold:
                        continue
                    ok = project(constraints, jacobian, rate, j_rows, j_cols, n, m, t, q, qd, p, fm, entries, rates, jac, gram,
                                 weights, step, residual, rhs)
                    for j in range(width):
                        if not np.isfinite(y[j]):
                            ok = False
                    if not ok:
                        code, when = 3, t
                        break
                    evaluations += 1
                    if not solve(dynamics, pattern, pointers, counts, size, j_count, t, q_pointer, qd_pointer, mu, p_pointer, buffers):
                        code, when = 1, t
                        break
                    for j in range(n):
                        f0[j] = y[n + j]
                        f0[n + j] = x[j]
                    h_abs = pymin(h, end - t)
                    rejected = False
                    projections += 1
            status[run] = code
            failed_at[run] = when
            counters[1, run] = steps
            counters[2, run] = evaluations
            counters[3, run] = projections
            residuals_out[0, run] = position_residual
            residuals_out[1, run] = velocity_residual

    return kernel
