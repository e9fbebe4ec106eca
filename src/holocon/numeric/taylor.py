"""The Taylor sweep engine: heyoka.py's adaptive Taylor integrator in SIMD batch mode, on holocon's own equations.

The equations come from the model's validated generated source, never from sympy: the `dynamics` function (M's
and J's nonzero entries, then [b + Q; -c]) is executed on heyoka expressions (state variables for q and qd,
hy.par[0] for mu, hy.par[1:] for the parameters, hy.time for t) with a namespace of heyoka's functions (abs and
sign, which heyoka lacks, are refused by name), and the index-1 system [M -J^T; J 0] [qdd; Lambda] = rhs is
eliminated on those expressions in one fixed order: the DOP853 engine's elimination plan
(holocon.numeric.ensemble.elimination_plan) on the whole pattern, which takes the M block first (M is symmetric
positive definite) and then the Schur complement J M^-1 J^T (positive definite where J has full rank), skipping
structural zeros. The explicit form (m = 0) is M qdd = b + Q.

heyoka's tolerance is one number: tol = the sweep's rtol (heyoka bounds the Taylor series' remainder in a mixed
sense, absolute where the state's infinity norm is below 1, relative above; atol is not used). The runs are
integrated `hy.recommended_simd_size()` at a time (a partial last batch padded with copies of its first run)
with propagate_grid over a check grid: the sample times, refined so that [t0, t_end] has at least
CHECK_INTERVALS intervals. At every grid time, before any projection, the constraint residuals (from the
model's constraint sources) and the elimination's pivots are evaluated by a heyoka compiled function over all
the (time, run) pairs at once: where the check grid is the sample grid, by the samples function below (it has
those rows too, and its values are kept for the output's projection: one call per propagation), on a refined
grid by the checks function (and the samples function at the sample rows); where a residual exceeds
PROJECTION_THRESHOLD (relative, the other engines' bound after each step) the run is projected there and restarted
from the projected state in a later batch (counted in `projections`): the engine's equivalent of a projection during the
integration, checked at the grid rather than after every step. A pivot that is not positive, a non-finite state or
a heyoka outcome other than reaching the end fails the run in its own row (heyoka stops a whole SIMD batch when
one lane fails: its runs are then integrated again one by one, each in a batch of its own copies). The samples are
projected for output by the DOP853 engine's `project` algorithm compiled into a second heyoka function (its Gauss-Newton
position step, its velocity step, J J^T's pivots and the eliminated Lambda at the projected state), all
(sample, run) pairs in one call per Gauss-Newton step after the check's (`project_compiled`); a sample it cannot
stand for goes to `project` itself. Compiled functions run on the calling thread (`batch_parallel=False`).
heyoka's lanes are independent, its compiled functions are called on whole SIMD batches (a partial batch's
scalar code can differ in the last bit) and every numpy operation here is elementwise over runs, so a run's
numbers do not depend on the batch, the batch size or the worker count.
`steps` (and `evaluations`: one Taylor series per step) are heyoka's per-lane step counts.

heyoka's JIT compilation happens in the process that integrates, once per system and tolerance, and is timed
(`TaylorModel.compile_seconds`); nothing is cached on disk (heyoka's own disk cache of machine code is switched off). heyoka is an optional dependency (`pip install
'holocon[fast]'`); without it, asking for this engine is a UsageError.
"""
from __future__ import annotations

import math
import threading
import time
import types
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL
from holocon.errors import UsageError
from holocon.numeric.ensemble import (
    _MANIFOLD,
    _SINGULAR,
    BatchInput,
    BatchResult,
    ConstraintFunctions,
    elimination_plan,
    project,
)
from holocon.numeric.integrate import PROJECTION_THRESHOLD
from holocon.numeric.model import CONSTANT_NAMES, FUNCTION_NAMES, NumericModel, function_from_source
from holocon.numeric.projection import POSITION_TOLERANCE, PROJECTION_ITERATIONS

# the check grid has at least this many intervals over [t0, t_end] (an end-state sweep's two samples included): the
# residuals pass the bound by less between checks on a finer grid, which costs more per run (benchmarks/README.md)
CHECK_INTERVALS = 25
# past this many scalar operations in the eliminated equations heyoka compiles in compact mode (its JIT time in
# default mode grows with the unrolled Taylor recursions of every operation)
COMPACT_OPERATIONS = 2000
MAX_STEPS = 1_000_000  # per lane and propagation: a run that needs more fails with heyoka's step_limit
_NOT_FINITE = "the Taylor integrator's state is not finite (heyoka stopped the run)"
_STEP_LIMIT = f"the Taylor integrator took more than {MAX_STEPS:,} steps (heyoka's step limit)"
# heyoka has these under other names, or they are a composition of its functions
_RENAMED = {"arcsin": "asin", "arccos": "acos", "arctan": "atan", "arctan2": "atan2", "arcsinh": "asinh",
            "arccosh": "acosh", "arctanh": "atanh"}
_MISSING = frozenset({"abs", "sign", "array"})  # no smooth heyoka equivalent: the engine refuses them


def _require_heyoka() -> types.ModuleType:
    """heyoka, with its disk cache of compiled code switched off for this process."""
    try:
        import heyoka
    except ImportError:
        raise UsageError("the taylor engine needs heyoka: pip install 'holocon[fast]' (or use the dop853 engine)") from None
    # heyoka 7 keeps the machine code it compiles in ~/.cache/heyoka and reuses it in later processes by default:
    # holocon never runs machine code stored across processes (only validated source is cached)
    disable = getattr(heyoka.llvm_state, "set_diskcache_enabled", None)
    if disable is not None:
        disable(False)
    return heyoka


def _refused(name: str) -> Callable[..., Any]:
    def refuse(*arguments: object) -> Any:
        raise UsageError(f"the taylor engine cannot integrate this system: its equations call {name}(), which heyoka"
                         " does not have (use the compiled or the dop853 engine)")
    return refuse


def _namespace(hy: types.ModuleType) -> dict[str, object]:
    """FUNCTION_NAMES as heyoka functions (or refusals), pi and e: the globals the dynamics source runs with."""
    log2, log10 = math.log(2.0), math.log(10.0)
    names: dict[str, object] = {"__builtins__": {}, "pi": math.pi, "e": math.e}
    for name in FUNCTION_NAMES:
        if name in _MISSING:
            names[name] = _refused(name)
        elif hasattr(hy, _RENAMED.get(name, name)):
            names[name] = getattr(hy, _RENAMED.get(name, name))
    names.update({
        "power": lambda base, exponent: base**exponent,
        "hypot": lambda a, b: hy.sqrt(a * a + b * b),
        "exp2": lambda x: hy.exp(x * log2),
        "log2": lambda x: hy.log(x) / log2,
        "log10": lambda x: hy.log(x) / log10,
    })
    assert set(names) - {"__builtins__"} == FUNCTION_NAMES | CONSTANT_NAMES
    return names


def eliminate(entries: Sequence[Any], right: Sequence[Any], pattern: Sequence[int], size: int) -> tuple[list, list]:
    """Solve [M -J^T; J 0] x = right in the plan's fixed order on any arithmetic (heyoka expressions, numpy arrays).

    `entries` are the values at the flat positions `pattern` (J's mirror included, already negated); returns x and
    the pivots (the eliminated diagonal), which are positive wherever M is positive definite and J has full rank.
    """
    operations, back = elimination_plan(tuple(int(i) for i in pattern), size)
    a: dict[tuple[int, int], Any] = {divmod(int(position), size): value for position, value in zip(pattern, entries)}
    b = list(right)
    for k, i, columns in operations:
        factor = a[i, k] / a[k, k]
        for j in columns:
            a[i, j] = a[i, j] - factor * a[k, j] if (i, j) in a else -(factor * a[k, j])
        b[i] = b[i] - factor * b[k]
    x: list[Any] = [None] * size
    for i in range(size - 1, -1, -1):
        total = b[i]
        for j in back[i]:
            total = total - a[i, j] * x[j]
        x[i] = total / a[i, i]
    return x, [a[i, i] for i in range(size)]


def _pattern_values(model: NumericModel, values: Sequence[Any]) -> tuple[list, list]:
    """The dynamics output split into the pattern's entries (J's mirror negated) and the right side."""
    nonzero, mirror = len(model.nonzero), len(model.mirror)
    entries = [*values[:nonzero], *(-value for value in values[nonzero - mirror : nonzero])]
    return entries, list(values[nonzero:])


@dataclass(frozen=True)
class TaylorModel:
    """A numeric model's explicit equations on heyoka expressions, and its JIT-compiled integrators by tolerance."""

    model: NumericModel
    equations: tuple  # ((variable, right side), ...): q' = qd, qd' = qdd
    checks: tuple  # expressions of the state: f (m), J qd + df/dt (m), the elimination's pivots (n + m)
    # expressions of a sample's state (rows: sample_layout): f (m), J qd + df/dt (m), the pivots of J J^T (m), the elimination's pivots
    # (n + m), the Gauss-Newton step's position q - J^T (J J^T)^-1 f (n), the projected velocity
    # qd - J^T (J J^T)^-1 (J qd + df/dt) (n), Lambda at (q, projected qd) (m), Lambda at (q, qd) (m)
    samples: tuple
    build_seconds: float  # executing the sources and eliminating
    # heyoka integrators by tol, each built (JIT-compiled) on first use in this process, with its compile time:
    # a pure function of (equations, tol), so the memo changes no result
    integrators: dict = field(default_factory=dict, compare=False, repr=False)
    # a heyoka integrator holds its batch's state: a Dask worker with several threads must not share it mid-call
    lock: Any = field(default_factory=threading.Lock, compare=False, repr=False)

    @property
    def compile_seconds(self) -> float:
        """The equations' build and every JIT compilation this process has done for the model."""
        return self.build_seconds + sum(seconds for _, seconds in self.integrators.values())

    def integrator(self, tol: float) -> Any:
        """heyoka's batch integrator at this tol (compiled now if this process has not yet)."""
        if tol not in self.integrators:
            hy = _require_heyoka()
            width = hy.recommended_simd_size()
            started = time.perf_counter()
            size = 2 * self.model.n
            # no pars given: heyoka sizes them by the highest hy.par index the equations use (mu and the parameters
            # in order, so the first rows of [mu; p])
            integrator = hy.taylor_adaptive_batch(
                list(self.equations), np.zeros((size, width)), tol=float(tol),
                compact_mode=_operations(self.equations) > COMPACT_OPERATIONS,
            )
            self.integrators[tol] = (integrator, time.perf_counter() - started)
        return self.integrators[tol][0]

    def function(self, name: str) -> Any:
        """heyoka's compiled function of `checks` or `samples` (SIMD over states), compiled on first use."""
        if name not in self.integrators:
            hy = _require_heyoka()
            started = time.perf_counter()
            variables = [variable for variable, _ in self.equations]
            expressions = list(getattr(self, name))
            function = hy.cfunc(expressions, variables, compact_mode=_operations(expressions) > COMPACT_OPERATIONS)
            self.integrators[name] = (function, time.perf_counter() - started)
        return self.integrators[name][0]

    def pars(self, name: str, batch: BatchInput, runs: np.ndarray, repeats: int = 1) -> np.ndarray | None:
        """heyoka's pars (mu, then the parameters it uses) per column: runs[c] at column r * len(runs) + c, r < repeats."""
        nparams = self.function(name).nparams
        if not nparams:
            return None
        own = np.concatenate([batch.mu[None, runs], batch.p[:, runs]])[:nparams]
        return np.tile(own, (1, repeats)) if repeats > 1 else np.ascontiguousarray(own)

    def evaluate(self, name: str, y: np.ndarray, t: np.ndarray | None, pars: np.ndarray | None,
                 out: np.ndarray | None = None) -> np.ndarray:
        """`checks` or `samples` at states y (2n, K), column k at time t[k] with pars[:, k]: (len(expressions), K).

        t may be None where the function does not depend on time. The columns are padded to whole SIMD batches
        (copies of the first): heyoka evaluates a partial batch's columns by scalar code, whose sin or cos can differ
        from the SIMD code's in the last bit, and a column's bits must not depend on where it falls in the call.
        `out`, if given, receives the values (heyoka writes into it directly where it is contiguous and no padding
        is needed) and is returned.
        """
        function = self.function(name)
        count = y.shape[1]
        padding = -count % function.batch_size
        order = np.concatenate([np.arange(count), np.zeros(padding, dtype=np.intp)]) if padding and count else None

        def padded(values: np.ndarray | None) -> np.ndarray | None:
            if values is None:
                return None
            return np.ascontiguousarray(values[..., order] if order is not None else values)

        # one thread per call (heyoka would spread a call on many columns over its pool, which costs more CPU than it
        # saves wall time here and competes with a sweep's other workers); each column's numbers are the same either way
        options: dict[str, Any] = {"pars": padded(pars), "batch_parallel": False}
        if function.is_time_dependent:
            options["time"] = padded(t)
        direct = out is not None and order is None and out.flags.c_contiguous and out.shape == (function.nouts, count)
        if direct:
            options["outputs"] = out
        values = function(padded(y), **options)
        if order is not None:
            values = values[:, :count]
        if out is None or direct:
            return values
        out[...] = values
        return out



def _operations(expressions: Sequence[Any]) -> int:
    """A size measure of equations' right sides or of expressions: their printed length (heyoka's decomposition shares parts)."""
    return sum(len(str(item[1] if isinstance(item, tuple) else item)) for item in expressions) // 8


@dataclass(frozen=True)
class Equations:
    """A numeric model's equations on heyoka expressions: the state variables, the eliminated solution and the checks
    (mu is hy.par[0], the parameters hy.par[1:])."""

    q: list  # the position variables q0..q(n-1)
    qd: list  # the velocity variables v0..v(n-1)
    solution: list  # [qdd; Lambda] from the elimination
    pivots: list  # the elimination's pivots (n + m), positive where M is positive definite and J has full rank
    f: list  # the constraints (m)
    j_entries: list  # J's nonzero entries, at the structure's j_rows and j_cols
    velocity: list  # J qd + df/dt (m)


def equations_on_expressions(hy: types.ModuleType, model: NumericModel) -> Equations:
    """The model's generated sources executed on heyoka expressions and the index-1 system eliminated (no sympy)."""
    if model.code is None:
        raise UsageError("the taylor engine needs a numeric model built from generated source")
    n, size = model.n, model.n + model.m
    parameters = 1 + len(model.info.parameters)
    # validated: plain arithmetic and FUNCTION_NAMES calls only
    dynamics = function_from_source(model.code.sources["dynamics"], "taylor dynamics", _namespace(hy))
    q = list(hy.make_vars(*(f"q{k}" for k in range(n)))) if n > 1 else [hy.make_vars("q0")]
    qd = list(hy.make_vars(*(f"v{k}" for k in range(n)))) if n > 1 else [hy.make_vars("v0")]
    p = [hy.par[k] for k in range(1, parameters)]
    try:
        values = dynamics(hy.time, q, qd, hy.par[0], p)
    except (TypeError, ValueError) as error:
        raise UsageError(f"the taylor engine cannot build this system's equations ({error}); use the compiled engine") from None
    entries, right = _pattern_values(model, values)
    solution, pivots = eliminate(entries, right, model.pattern, size)
    # the residuals from the model's own constraint sources (J's entries at their rows and columns), as the compiled engine
    f = _source_values(hy, model.code.sources["constraints"], q, p, model.m)
    j_entries = _source_values(hy, model.code.sources["jacobian"], q, p, len(model.mirror))
    rate = _source_values(hy, model.code.sources["constraint_rate"], q, p, model.m)
    structure = model._solver.structure
    velocity: list[Any] = list(rate)
    for entry, row, column in zip(j_entries, structure.j_rows.tolist(), structure.j_cols.tolist()):
        velocity[row] = velocity[row] + entry * qd[column]
    return Equations(q, qd, solution, pivots, f, j_entries, velocity)


def build_taylor(model: NumericModel) -> TaylorModel:
    """The model's explicit equations on heyoka expressions (from the generated source, no sympy), timed."""
    hy = _require_heyoka()
    started = time.perf_counter()
    e = equations_on_expressions(hy, model)
    n = model.n
    equations = (*zip(e.q, e.qd), *zip(e.qd, _expressions(hy, e.solution[:n])))
    checks = _expressions(hy, [*e.f, *e.velocity, *e.pivots])
    samples = _sample_expressions(hy, model, e.q, e.qd, e.f, e.j_entries, e.velocity, e.pivots, e.solution[n:])
    return TaylorModel(model, tuple(equations), tuple(checks), tuple(samples), time.perf_counter() - started)


def _sample_expressions(hy: types.ModuleType, model: NumericModel, q: list, qd: list, f: list, j_entries: list,
                        velocity: list, pivots: list, multipliers: list) -> list:
    """`TaylorModel.samples`: ensemble.project's position and velocity steps and the multipliers, on expressions.

    The Gram matrix J J^T sums its products in column order and is solved by `eliminate` (J J^T is positive definite
    where J has full row rank: its pivots say so); the multipliers at the projected velocity are the eliminated
    Lambda with qd substituted.
    """
    n, m = model.n, model.m
    structure = model._solver.structure
    jacobian: dict[tuple[int, int], Any] = {}
    for entry, row, column in zip(j_entries, structure.j_rows.tolist(), structure.j_cols.tolist()):
        jacobian[row, column] = jacobian[row, column] + entry if (row, column) in jacobian else entry
    columns = [sorted(column for row, column in jacobian if row == a) for a in range(m)]
    gram_pattern, gram_entries = [], []
    for a in range(m):
        for b in range(m):
            shared = sorted(set(columns[a]) & set(columns[b]))
            if shared:
                total = jacobian[a, shared[0]] * jacobian[b, shared[0]]
                for k in shared[1:]:
                    total = total + jacobian[a, k] * jacobian[b, k]
                gram_pattern.append(a * m + b)
                gram_entries.append(total)

    def minus_step(values: list, right: list) -> tuple[list, list]:
        """values - J^T (J J^T)^-1 right, and J J^T's pivots."""
        weights, gram_pivots = eliminate(gram_entries, right, gram_pattern, m) if m else ([], [])
        result: list[Any] = []
        for k in range(n):
            terms = [jacobian[a, k] * weights[a] for a in range(m) if (a, k) in jacobian]
            total = terms[0] if terms else None
            for term in terms[1:]:
                total = total + term
            result.append(values[k] if total is None else values[k] - total)
        return result, gram_pivots

    stepped, _ = minus_step(q, f)
    projected, gram_pivots = minus_step(qd, velocity)
    multipliers = _expressions(hy, multipliers)
    substituted = list(hy.subs(multipliers, {f"v{k}": value for k, value in enumerate(_expressions(hy, projected))})) if m else []
    return _expressions(hy, [*f, *velocity, *gram_pivots, *pivots, *stepped, *projected, *substituted, *multipliers])


def _expressions(hy: types.ModuleType, values: Sequence[Any]) -> list:
    """heyoka expressions of values that may be Python numbers (a constant entry of the generated code)."""
    return [value if isinstance(value, hy.expression) else hy.expression(float(value)) for value in values]


def _source_values(hy: types.ModuleType, source: str, q: list, p: list, count: int) -> list:
    """A generated (t, q, p) function's output on heyoka expressions (an empty list where the system has none)."""
    if not count:
        return []
    values = function_from_source(source, "taylor", _namespace(hy))(hy.time, q, p)
    return list(values) if isinstance(values, (list, tuple)) else [values]


def check_grid(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sample times refined to at least CHECK_INTERVALS intervals, and the grid rows of the samples."""
    intervals = len(times) - 1
    if intervals < 1:
        return times.copy(), np.arange(len(times))
    parts = -(-CHECK_INTERVALS // intervals)
    fractions = np.arange(parts) / parts
    inner = (times[:-1, None] + (times[1:] - times[:-1])[:, None] * fractions[None, :]).reshape(-1)
    return np.concatenate([inner, times[-1:]]), np.arange(len(times)) * parts


@dataclass
class _Runs:
    """Per-run bookkeeping of one integrate_batch_taylor call (columns: the batch's runs)."""

    # (2n, G, B): the integrated (unprojected) state at every grid time; a reshape to (2n, G * B) is the checks' input
    states: np.ndarray
    failed_row: np.ndarray  # (B,) the first grid row a run does not reach, or G
    steps: np.ndarray
    projections: np.ndarray
    position: np.ndarray  # (B,) max residuals at the checked rows
    velocity: np.ndarray
    sample_of_row: np.ndarray  # (G,) the sample at each grid row, -1 between samples
    # (len(samples), S, B): the samples function at each sample's stored state, evaluated where the check measured it
    values: np.ndarray | None = None
    # heyoka's pars of the samples function at those (S * B) columns, where the first check's call had the same ones
    sample_pars: np.ndarray | None = None


def _propagate(taylor: TaylorModel, tol: float, batch: BatchInput, grid: np.ndarray, start: int, runs: np.ndarray,
               y0: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """heyoka from grid[start] over grid[start:] for these runs (states y0, (2n, k)): states (2n, G - start, k), steps, outcomes."""
    integrator = taylor.integrator(tol)
    width = integrator.batch_size
    count = len(runs)
    states = np.empty((y0.shape[0], len(grid) - start, count))
    outcomes = ["time_limit"] * count
    lanes = np.repeat(grid[start:, None], width, axis=1)
    clock = np.full(width, grid[start])
    # heyoka's state and pars buffers, written in place; the runs padded to whole batches (copies of a batch's first run)
    state, pars = integrator.state, integrator.pars
    batches = -(-count // width)
    order = np.arange(batches * width)
    order = np.where(order < count, order, (order // width) * width)
    padded_y = np.ascontiguousarray(y0[:, order])
    padded_pars = np.ascontiguousarray(np.concatenate([batch.mu[None, runs[order]], batch.p[:, runs[order]]])[: pars.shape[0]])

    reached = _require_heyoka().taylor_outcome.time_limit

    def propagate(columns: slice | np.ndarray) -> tuple[np.ndarray, list]:
        integrator.set_time(clock)
        state[:] = padded_y[:, columns]
        if pars.shape[0]:
            pars[:] = padded_pars[:, columns]
        _, out = integrator.propagate_grid(lanes, max_steps=MAX_STEPS)
        return out, integrator.propagate_res

    counted: list[int] = []  # every run's steps in run order, assigned once after the loop
    for first in range(0, count, width):
        used = min(width, count - first)
        out, results = propagate(slice(first, first + width))
        # the outcome enum compared, not its name (a slow property, read once per lane and batch)
        if [result[0] for result in results].count(reached) == width:
            states[:, :, first : first + used] = out[:, :, :used].transpose(1, 0, 2)
            counted.extend([result[3] for result in results[:used]])
            continue
        # heyoka stops every lane of a batch where one lane fails: each run of it again alone (a batch of its copies),
        # so that a failure is reported in the failing run's row only and the others' numbers do not depend on it
        for run in range(first, first + used):
            out, results = propagate(np.full(width, run))
            states[:, :, run] = out[:, :, 0].T
            counted.append(results[0][3])
            outcomes[run] = results[0][0].name
    return states, np.array(counted, dtype=np.intp).reshape(count), outcomes


def integrate_batch_taylor(
    taylor: TaylorModel, batch: BatchInput, times: np.ndarray, *, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
    constraints: ConstraintFunctions,
) -> BatchResult:
    """The sweep engines' BatchResult, integrated by heyoka (tol = rtol; atol is not used: see the module docstring).

    `constraints` are constraint_functions(system) of the model's system.
    """
    del atol  # heyoka's tolerance is one number (the module docstring)
    times = np.asarray(times, dtype=float)
    runs, messages = _integrate(taylor, batch, times, rtol, constraints)
    return _samples(taylor, constraints, batch, times, check_grid(times)[1], runs, messages)


def _integrate(taylor: TaylorModel, batch: BatchInput, times: np.ndarray, rtol: float,
               constraints: ConstraintFunctions) -> tuple[_Runs, list[str]]:
    """Every run propagated over the check grid and checked there, restarts included: the book and the messages so far."""
    n = taylor.model.n
    count = batch.mu.shape[0]
    grid, sample_rows = check_grid(times)
    rows = len(grid)
    sample_of_row = np.full(rows, -1, dtype=np.intp)
    sample_of_row[sample_rows] = np.arange(len(sample_rows))
    # the first propagation (every run from row 0) replaces the states wholesale: nothing to fill
    runs = _Runs(states=np.empty((2 * n, rows, count)),
                 failed_row=np.full(count, rows, dtype=np.intp), steps=np.zeros(count, dtype=np.intp),
                 projections=np.zeros(count, dtype=np.intp), position=np.zeros(count), velocity=np.zeros(count),
                 sample_of_row=sample_of_row)
    messages = [""] * count
    y0 = np.concatenate([batch.q0, batch.qd0]).astype(float)
    pending = [(0, np.arange(count), y0)]  # (start row, runs, their states there)
    with taylor.lock, np.errstate(all="ignore"):
        while pending:
            start, ids, y = pending.pop(0)
            if rows > 1 and len(ids):
                states, steps, outcomes = _propagate(taylor, rtol, batch, grid, start, ids, y)
                runs.steps[ids] += steps
            else:
                states, outcomes = y[:, None], ["time_limit"] * len(ids)
            states[:, 0] = y  # the start state as given (heyoka's first grid row is it, to the bit)
            restarts = _check(taylor, batch, grid, start, ids, states, outcomes, runs, messages, constraints)
            for row, (chosen, projected) in restarts.items():
                same = next((k for k, item in enumerate(pending) if item[0] == row), None)
                if same is None:
                    pending.append((row, chosen, projected))
                else:  # restarts at one time share padded batches, whichever propagation they came from
                    _, others, their = pending[same]
                    pending[same] = (row, np.concatenate([others, chosen]), np.concatenate([their, projected], axis=1))
            pending.sort(key=lambda item: item[0])
    return runs, messages


def _check(taylor: TaylorModel, batch: BatchInput, grid: np.ndarray, start: int, ids: np.ndarray, states: np.ndarray,
           outcomes: list[str], runs: _Runs, messages: list[str], constraints: ConstraintFunctions) -> dict:
    """Measure the grid rows of one propagation, keep what it vouches for, fail runs; returns {row: (runs, projected states)}."""
    model = taylor.model
    width, rows, count = states.shape
    n, m = model.n, model.m
    flat = states.reshape(width, rows * count)  # column r * count + c: grid row start + r of run c
    f, g, pivots = _measure(taylor, batch, grid, start, ids, states, runs)
    largest_q, largest_qd = np.abs(flat[:n]).max(axis=0), np.abs(flat[n:]).max(axis=0)
    # a NaN or an infinity anywhere in a column's state shows in its maxima; a NaN pivot is not > 0 either
    bad = ~(np.isfinite(largest_q) & np.isfinite(largest_qd) & (pivots > 0).all(axis=0))
    exceeded = np.zeros((rows, count), dtype=bool)
    position = velocity = np.zeros((rows, count))
    if m:
        position, velocity = np.abs(f).max(axis=0), np.abs(g).max(axis=0)
        relative = np.maximum(position / np.maximum(1.0, largest_q), velocity / np.maximum(1.0, largest_qd))
        exceeded = (relative > PROJECTION_THRESHOLD).reshape(rows, count)
        position, velocity = position.reshape(rows, count), velocity.reshape(rows, count)
        # neither the start (measured where it was made, before its projection) nor the end (nothing to restart)
        exceeded[0] = exceeded[-1] = False
    bad = bad.reshape(rows, count)
    # the usual propagation: no row bad or exceeded, every run vouched for to the end (no per-row searches)
    clean = not bad.any() and not exceeded.any()
    if clean:
        first_bad = first_exceeded = np.full(count, rows)
    else:
        first_bad = np.where(bad.any(axis=0), bad.argmax(axis=0), rows)
        first_exceeded = np.where(exceeded.any(axis=0), exceeded.argmax(axis=0), rows)
    restart = first_exceeded < first_bad
    # the last row this propagation vouches for: the exceeding row (its sample is projected, and the run restarts
    # from that projection), else the row before the first bad one
    last = np.where(restart, first_exceeded, np.minimum(first_bad, rows) - 1)
    index = np.arange(rows)[:, None]
    # the rows past `last` are overwritten by the restart, or past the failing row (never read)
    if start == 0 and count == runs.states.shape[2]:
        runs.states = states  # the first propagation of every run: its start row is runs.states[:, 0] already
    else:
        runs.states[:, start + 1 :, ids] = states[:, 1:]
    with np.errstate(invalid="ignore"):
        for largest, measured in ((runs.position, position), (runs.velocity, velocity)):
            if clean and rows > 1 and np.isfinite(measured).all():  # every row but the start kept: a plain max
                kept = measured[1:].max(axis=0)
            else:
                kept = np.where((index >= 1) & (index <= last[None, :]) & np.isfinite(measured), measured, 0.0).max(axis=0)
            largest[ids] = np.maximum(largest[ids], kept)
    stopped = ~restart & (first_bad < rows)
    for c in np.flatnonzero(stopped).tolist():
        row = start + int(first_bad[c])
        finite = bool(np.isfinite(states[:, first_bad[c], c]).all())
        # a start state that is not finite: the other engines' message for it
        reason = _MANIFOLD if first_bad[c] == 0 and not finite else _reason(outcomes[c], finite)
        messages[ids[c]] = f"the integration failed at t = {float(grid[row]):.6g}: {reason}"
        runs.failed_row[ids[c]] = row
    for c in [c for c, outcome in enumerate(outcomes) if outcome != "time_limit"]:
        if not restart[c] and not stopped[c]:  # heyoka stopped the run at the end (no row is bad, the outcome says so)
            messages[ids[c]] = f"the integration failed at t = {float(grid[-1]):.6g}: {_reason(outcomes[c], False)}"
            runs.failed_row[ids[c]] = len(grid) - 1
    projected: dict = {}
    for relative_row in np.unique(first_exceeded[restart]).tolist():
        row = start + relative_row
        chosen = ids[restart & (first_exceeded == relative_row)]
        y = runs.states[:, row, chosen]
        q, qd, ok = project(model, constraints, np.full(len(chosen), float(grid[row])), y[:n], y[n:], batch.p[:, chosen])
        ok &= np.isfinite(q).all(axis=0) & np.isfinite(qd).all(axis=0)
        for run in chosen[~ok].tolist():
            messages[run] = f"the integration failed at t = {float(grid[row]):.6g}: {_MANIFOLD}"
            runs.failed_row[run] = row
        if ok.any():
            runs.projections[chosen[ok]] += 1
            projected[row] = (chosen[ok], np.concatenate([q[:, ok], qd[:, ok]]))
    return projected


def _measure(taylor: TaylorModel, batch: BatchInput, grid: np.ndarray, start: int, ids: np.ndarray, states: np.ndarray,
             runs: _Runs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f, J qd + df/dt and the pivots at a propagation's rows (columns r * count + c); stores the samples' values in runs.

    Where the check grid is the sample grid (the usual case) the samples function (which has those rows too)
    measures every row, and its values are kept for the output's projection: one compiled call per propagation.
    On a refined grid the checks function measures every row (on the states as they are: picking the rows between
    samples costs more than checking the sample rows twice) and the samples function the sample rows. A restart's
    first row (its projected state, not the stored one) is measured but not kept.
    """
    n, m = taylor.model.n, taylor.model.m
    rows, count = states.shape[1:]
    layout = sample_layout(n, m)
    local = np.flatnonzero(runs.sample_of_row[start:] >= 0)  # this propagation's rows that are samples
    if len(local) < rows:
        values = _evaluate_rows(taylor, "checks", batch, grid[start:], ids, states)
        f, g, pivots = values[:m], values[m : 2 * m], values[2 * m :]
        sampled = _evaluate_rows(taylor, "samples", batch, grid[start + local], ids, states[:, local])
    else:
        pars = taylor.pars("samples", batch, ids, rows)
        sampled = _evaluate_rows(taylor, "samples", batch, grid[start:], ids, states, pars)
        f, g, pivots = sampled[layout["f"]], sampled[layout["g"]], sampled[layout["pivots"]]
        if start == 0:  # the first propagation: every run at every sample row, the columns _samples projects
            runs.sample_pars = pars
    sampled = sampled.reshape(len(sampled), len(local), count)
    if start == 0 and count == runs.states.shape[2]:
        runs.values = sampled  # the first propagation: every run, every sample row
    else:
        kept = local >= 1
        samples = runs.sample_of_row[start + local[kept]]
        runs.values[:, samples[:, None], ids[None, :]] = sampled[:, kept]
    return f, g, pivots


def _evaluate_rows(taylor: TaylorModel, name: str, batch: BatchInput, times: np.ndarray, ids: np.ndarray,
                   states: np.ndarray, pars: np.ndarray | None = None) -> np.ndarray:
    """`checks` or `samples` at states (2n, R, k) of runs ids at R times: (len(expressions), R * k), row-major columns.

    `pars`: taylor.pars(name, batch, ids, R), where the caller has them.
    """
    count = len(ids)
    t = np.repeat(times, count) if taylor.function(name).is_time_dependent else None
    flat = states.reshape(states.shape[0], -1)  # a copy where states is a selection of rows
    if pars is None:
        pars = taylor.pars(name, batch, ids, len(times))
    return taylor.evaluate(name, flat, t, pars)


def _reason(outcome: str, finite: bool) -> str:
    """Why a run stopped at its first bad row: the pivot test where the state there is finite, else heyoka's outcome."""
    if finite and outcome != "step_limit":
        return _SINGULAR
    return _STEP_LIMIT if outcome == "step_limit" else _NOT_FINITE


def sample_layout(n: int, m: int) -> dict[str, slice]:
    """The rows of `TaylorModel.samples`' output by name."""
    sizes = {"f": m, "g": m, "gram": m, "pivots": n + m, "stepped": n, "projected": n, "projected_multipliers": m, "multipliers": m}
    layout, first = {}, 0
    for name, size in sizes.items():
        layout[name], first = slice(first, first + size), first + size
    return layout


def project_compiled(taylor: TaylorModel, times: np.ndarray, pars: np.ndarray | None, y: np.ndarray, values: np.ndarray,
                     active: np.ndarray) -> np.ndarray:
    """ensemble.project's algorithm on the samples function, in place on the active columns of y (2n, K) and of its values.

    Column k is at times[k] with heyoka's pars[:, k]. The Gauss-Newton steps run while a column's position residual exceeds
    POSITION_TOLERANCE (at most PROJECTION_ITERATIONS, each an evaluation of the columns still moving), then the
    velocity step at the final position. Returns the active columns it could not stand for (J J^T's pivots not
    positive, or a non-finite result): the caller projects those with ensemble.project.
    """
    n, m = taylor.model.n, taylor.model.m
    layout = sample_layout(n, m)
    left = active.copy()
    with np.errstate(invalid="ignore"):
        for _ in range(PROJECTION_ITERATIONS):
            scale = np.maximum(1.0, _row_max(np.abs(y[:n])))
            left &= ~(_row_max(np.abs(values[layout["f"]])) <= POSITION_TOLERANCE * scale)
            moving = int(np.count_nonzero(left))
            if not moving:
                break
            if 4 * moving >= len(left):  # most columns move (the usual case): whole rows, the others put back
                still = np.flatnonzero(~left)
                kept = values[:, still]
                _copy_where(y[:n], values[layout["stepped"]], left)
                taylor.evaluate("samples", y, times, pars, out=values)
                values[:, still] = kept
            else:
                columns = np.flatnonzero(left)
                y[:n, columns] = values[layout["stepped"]][:, columns]
                some = None if pars is None else pars[:, columns]
                values[:, columns] = taylor.evaluate("samples", y[:, columns], times[columns], some)
        usable = ((values[layout["gram"]] > 0).all(axis=0) & np.isfinite(values[layout["projected"]]).all(axis=0)
                  & np.isfinite(values[layout["projected_multipliers"]]).all(axis=0) & np.isfinite(y[:n]).all(axis=0))
    _copy_where(y[n:], values[layout["projected"]], active & usable)
    return active & ~usable


def _copy_where(target: np.ndarray, source: np.ndarray, where: np.ndarray) -> None:
    """np.copyto(target, source, where=where) for (k, K) rows and a (K,) mask: a masked copy is twice a plain one's cost.

    Where most columns are copied, the rows are copied whole and the few others put back.
    """
    others = np.flatnonzero(~where)
    if 4 * len(others) > len(where):
        np.copyto(target, source, where=where)
        return
    kept = target[:, others]
    target[...] = source
    target[:, others] = kept


def _row_max(rows: np.ndarray) -> np.ndarray:
    """The elementwise maximum over the rows of (k, K), k >= 1 (NaN where a row is NaN)."""
    total = rows[0]
    for row in rows[1:]:
        total = np.maximum(total, row)
    return total


def _samples(taylor: TaylorModel, constraints: ConstraintFunctions, batch: BatchInput, times: np.ndarray,
             sample_rows: np.ndarray, runs: _Runs, messages: list[str]) -> BatchResult:
    """Every reached sample projected and its multipliers, from the samples function's values the check kept.

    Where that function cannot stand for ensemble.project (J J^T's pivots not positive, a non-finite result) the
    DOP853 engine's `project` projects the sample from its unprojected state, and the function is evaluated there.
    """
    model = taylor.model
    n, m = model.n, model.m
    samples, count = len(times), batch.mu.shape[0]
    reached = np.searchsorted(sample_rows, runs.failed_row, side="left")  # the samples before a run's failing row
    # every (sample, run) pair, sample-major (a copy: the projection works in place): a run's samples past its
    # failure are NaN or never stored
    y = _rows(runs.states, sample_rows).reshape(2 * n, samples * count)
    assert runs.values is not None  # the first propagation's check stored them
    values = runs.values.reshape(len(taylor.samples), samples * count)
    t = np.repeat(times, count)
    index = np.arange(samples)[:, None]
    ok = np.ones(samples * count, dtype=bool)
    layout = sample_layout(n, m)
    with np.errstate(all="ignore"):
        lam = values[layout["multipliers"]]
        if m and samples > 1:
            # the first sample is the initial state as given, as the other engines store it; past a run's failure
            # nothing is read
            active = ((index > 0) & (index < reached[None, :])).reshape(-1)
            pars = runs.sample_pars if runs.sample_pars is not None else taylor.pars("samples", batch, np.arange(count), samples)
            slow = np.flatnonzero(project_compiled(taylor, t, pars, y, values, active))
            lam = np.where(active, values[layout["projected_multipliers"]], lam)
            if len(slow):
                sample, run = np.divmod(slow, count)
                y[:, slow] = runs.states[:, sample_rows[sample], run]
                q, qd, ok[slow] = project(model, constraints, t[slow], y[:n, slow], y[n:, slow], batch.p[:, run])
                y[:n, slow], y[n:, slow] = q, qd
                again = taylor.evaluate("samples", y[:, slow], t[slow], None if pars is None else pars[:, slow])
                values[:, slow], lam[:, slow] = again, again[layout["multipliers"]]
        ok &= np.isfinite(y).all(axis=0)
        regular = (values[layout["pivots"]] > 0).all(axis=0)
        # mu * t as the product (t * mu) of the sample times and the runs' mu: the same bits
        multipliers = np.where(regular, lam * np.exp(times[:, None] * batch.mu[None, :]).reshape(-1), np.nan)
    failed = (~ok).reshape(samples, count) & (index < reached[None, :])
    for c in np.flatnonzero(failed.any(axis=0)).tolist():
        s = int(failed[:, c].argmax())  # the first failed projection in time
        messages[c] = f"the integration failed at t = {float(times[s]):.6g}: {_MANIFOLD}"
        reached[c] = s
    after = (index >= reached[None, :])[:, None, :]
    q = np.where(after, np.nan, y[:n].reshape(n, samples, count).transpose(1, 0, 2))
    qd = np.where(after, np.nan, y[n:].reshape(n, samples, count).transpose(1, 0, 2))
    lam = np.where(after, np.nan, multipliers.reshape(m, samples, count).transpose(1, 0, 2))
    return BatchResult(
        times=times, q=q, qd=qd, multipliers=lam, position_residual=runs.position, velocity_residual=runs.velocity,
        reached=reached.astype(np.intp), messages=tuple(messages), steps=runs.steps, evaluations=runs.steps.copy(),
        projections=runs.projections,
    )


def _rows(states: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """A copy of states[:, rows] ((2n, G, B)), by a slice where the rows are evenly spaced (check_grid's samples).

    Picking rows of the middle axis by an index array is an order of magnitude slower than a strided copy.
    """
    if len(rows) > 1 and (np.diff(rows) == rows[1] - rows[0]).all() and rows[1] > rows[0]:
        return states[:, int(rows[0]) : int(rows[-1]) + 1 : int(rows[1] - rows[0])].copy()
    return states[:, rows]
