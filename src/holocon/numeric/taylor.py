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
the (time, run) pairs at once; where a residual exceeds PROJECTION_THRESHOLD (relative, the other engines'
bound after each step) the run is projected there and restarted from the projected state in a later batch
(counted in `projections`): the engine's equivalent of a projection during the integration, checked at the
grid rather than after every step. A pivot that is not positive, a non-finite state or a heyoka outcome other
than reaching the end fails the run in its own row (heyoka stops a whole SIMD batch when one lane fails: its
runs are then integrated again one by one, each in a batch of its own copies). The samples are projected for
output by the DOP853 engine's `project` algorithm compiled into a second heyoka function (its Gauss-Newton
position step, its velocity step, J J^T's pivots and the eliminated Lambda at the projected state), all
(sample, run) pairs in one call per Gauss-Newton step (`project_compiled`); a sample it cannot stand for goes to
`project` itself. heyoka's lanes are independent, its compiled functions are called on whole SIMD batches (a
partial batch's scalar code can differ in the last bit) and every numpy operation here is elementwise over runs,
so a run's numbers do not depend on the batch, the batch size or the worker count.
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
    # expressions of a sample's state (rows: sample_layout): f (m), the pivots of J J^T (m), the elimination's pivots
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

    def evaluate(self, name: str, y: np.ndarray, t: np.ndarray | None, pars: np.ndarray | None) -> np.ndarray:
        """`checks` or `samples` at states y (2n, K), column k at time t[k] with pars[:, k]: (len(expressions), K).

        t may be None where the function does not depend on time. The columns are padded to whole SIMD batches
        (copies of the first): heyoka evaluates a partial batch's columns by scalar code, whose sin or cos can differ
        from the SIMD code's in the last bit, and a column's bits must not depend on where it falls in the call.
        """
        function = self.function(name)
        count = y.shape[1]
        padding = -count % function.batch_size
        order = np.concatenate([np.arange(count), np.zeros(padding, dtype=np.intp)]) if padding and count else None

        def padded(values: np.ndarray | None) -> np.ndarray | None:
            if values is None:
                return None
            return np.ascontiguousarray(values[..., order] if order is not None else values)

        # heyoka spreads a call on many columns over its threads (hy.set_nthreads is process-wide: left alone); each
        # column's numbers are the same either way
        if not function.is_time_dependent:
            out = function(padded(y), pars=padded(pars))
        else:
            out = function(padded(y), pars=padded(pars), time=padded(t))
        return out[:, :count] if order is not None else out



def _operations(expressions: Sequence[Any]) -> int:
    """A size measure of equations' right sides or of expressions: their printed length (heyoka's decomposition shares parts)."""
    return sum(len(str(item[1] if isinstance(item, tuple) else item)) for item in expressions) // 8


def build_taylor(model: NumericModel) -> TaylorModel:
    """The model's explicit equations on heyoka expressions (from the generated source, no sympy), timed."""
    hy = _require_heyoka()
    if model.code is None:
        raise UsageError("the taylor engine needs a numeric model built from generated source")
    started = time.perf_counter()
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
    equations = (*zip(q, qd), *zip(qd, _expressions(hy, solution[:n])))
    # the residuals from the model's own constraint sources (J's entries at their rows and columns), as the compiled engine
    f = _source_values(hy, model.code.sources["constraints"], q, p, model.m)
    j_entries = _source_values(hy, model.code.sources["jacobian"], q, p, len(model.mirror))
    rate = _source_values(hy, model.code.sources["constraint_rate"], q, p, model.m)
    structure = model._solver.structure
    velocity: list[Any] = list(rate)
    for entry, row, column in zip(j_entries, structure.j_rows.tolist(), structure.j_cols.tolist()):
        velocity[row] = velocity[row] + entry * qd[column]
    checks = _expressions(hy, [*f, *velocity, *pivots])
    samples = _sample_expressions(hy, model, q, qd, f, j_entries, velocity, pivots, solution[n:])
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
    return _expressions(hy, [*f, *gram_pivots, *pivots, *stepped, *projected, *substituted, *multipliers])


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


def _propagate(taylor: TaylorModel, tol: float, batch: BatchInput, grid: np.ndarray, start: int, runs: np.ndarray,
               y0: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """heyoka from grid[start] over grid[start:] for these runs (states y0, (2n, k)): states (2n, G - start, k), steps, outcomes."""
    integrator = taylor.integrator(tol)
    width = integrator.batch_size
    count = len(runs)
    states = np.empty((y0.shape[0], len(grid) - start, count))
    steps = np.zeros(count, dtype=np.intp)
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

    def propagate(columns: slice | np.ndarray, y: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, list]:
        integrator.set_time(clock)
        state[:] = y[:, columns]
        if pars.shape[0]:
            pars[:] = p[:, columns]
        _, out = integrator.propagate_grid(lanes, max_steps=MAX_STEPS)
        return out, integrator.propagate_res

    for first in range(0, count, width):
        used = min(width, count - first)
        out, results = propagate(slice(first, first + width), padded_y, padded_pars)
        if all(result[0].name == "time_limit" for result in results):
            states[:, :, first : first + used] = out[:, :, :used].transpose(1, 0, 2)
            steps[first : first + used] = [result[3] for result in results[:used]]
            continue
        # heyoka stops every lane of a batch where one lane fails: each run of it again alone (a batch of its copies),
        # so that a failure is reported in the failing run's row only and the others' numbers do not depend on it
        for run in range(first, first + used):
            out, results = propagate(np.full(width, run), padded_y, padded_pars)
            states[:, :, run] = out[:, :, 0].T
            steps[run], outcomes[run] = results[0][3], results[0][0].name
    return states, steps, outcomes


def integrate_batch_taylor(
    taylor: TaylorModel, batch: BatchInput, times: np.ndarray, *, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
    constraints: ConstraintFunctions,
) -> BatchResult:
    """The sweep engines' BatchResult, integrated by heyoka (tol = rtol; atol is not used: see the module docstring).

    `constraints` are constraint_functions(system) of the model's system.
    """
    del atol  # heyoka's tolerance is one number (the module docstring)
    model = taylor.model
    n = model.n
    count = batch.mu.shape[0]
    times = np.asarray(times, dtype=float)
    grid, sample_rows = check_grid(times)
    rows = len(grid)
    runs = _Runs(states=np.full((2 * n, rows, count), np.nan),
                 failed_row=np.full(count, rows, dtype=np.intp), steps=np.zeros(count, dtype=np.intp),
                 projections=np.zeros(count, dtype=np.intp), position=np.zeros(count), velocity=np.zeros(count))
    messages = [""] * count
    y0 = np.concatenate([batch.q0, batch.qd0]).astype(float)
    runs.states[:, 0] = y0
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
    return _samples(taylor, constraints, batch, times, sample_rows, runs, messages)


def _check(taylor: TaylorModel, batch: BatchInput, grid: np.ndarray, start: int, ids: np.ndarray, states: np.ndarray,
           outcomes: list[str], runs: _Runs, messages: list[str], constraints: ConstraintFunctions) -> dict:
    """Measure the grid rows of one propagation, keep what it vouches for, fail runs; returns {row: (runs, projected states)}."""
    model = taylor.model
    width, rows, count = states.shape
    n, m = model.n, model.m
    flat = states.reshape(width, rows * count)  # column r * count + c: grid row start + r of run c
    t = np.repeat(grid[start:], count) if taylor.function("checks").is_time_dependent else None
    values = taylor.evaluate("checks", flat, t, taylor.pars("checks", batch, ids, rows))
    # a NaN pivot is not > 0 either
    bad = ~np.isfinite(flat).all(axis=0) | ~(values[2 * m : 3 * m + n] > 0).all(axis=0)
    exceeded = np.zeros((rows, count), dtype=bool)
    position = velocity = np.zeros((rows, count))
    if m:
        position, velocity = np.abs(values[:m]).max(axis=0), np.abs(values[m : 2 * m]).max(axis=0)
        relative = np.maximum(position / np.maximum(1.0, np.abs(flat[:n]).max(axis=0)),
                              velocity / np.maximum(1.0, np.abs(flat[n:]).max(axis=0)))
        exceeded = (relative > PROJECTION_THRESHOLD).reshape(rows, count)
        position, velocity = position.reshape(rows, count), velocity.reshape(rows, count)
        # neither the start (measured where it was made, before its projection) nor the end (nothing to restart)
        exceeded[0] = exceeded[-1] = False
    bad = bad.reshape(rows, count)
    first_bad = np.where(bad.any(axis=0), bad.argmax(axis=0), rows)
    first_exceeded = np.where(exceeded.any(axis=0), exceeded.argmax(axis=0), rows)
    restart = first_exceeded < first_bad
    # the last row this propagation vouches for: the exceeding row (its sample is projected, and the run restarts
    # from that projection), else the row before the first bad one
    last = np.where(restart, first_exceeded, np.minimum(first_bad, rows) - 1)
    index = np.arange(rows)[:, None]
    keep = (index >= 1) & (index <= last[None, :])
    # the rows past `last` are overwritten by the restart, or past the failing row (never read)
    if start == 0 and count == runs.states.shape[2]:
        runs.states = states  # the first propagation of every run: its start row is runs.states[:, 0] already
    else:
        runs.states[:, start + 1 :, ids] = states[:, 1:]
    with np.errstate(invalid="ignore"):
        runs.position[ids] = np.maximum(runs.position[ids], np.where(keep & np.isfinite(position), position, 0.0).max(axis=0))
        runs.velocity[ids] = np.maximum(runs.velocity[ids], np.where(keep & np.isfinite(velocity), velocity, 0.0).max(axis=0))
    stopped = ~restart & (first_bad < rows)
    for c in np.flatnonzero(stopped).tolist():
        row = start + int(first_bad[c])
        finite = bool(np.isfinite(states[:, first_bad[c], c]).all())
        # a start state that is not finite: the other engines' message for it
        reason = _MANIFOLD if first_bad[c] == 0 and not finite else _reason(outcomes[c], finite)
        messages[ids[c]] = f"the integration failed at t = {float(grid[row]):.6g}: {reason}"
        runs.failed_row[ids[c]] = row
    for c in np.flatnonzero(~restart & ~stopped).tolist():
        if outcomes[c] != "time_limit":  # heyoka stopped the run at the end (no row is bad, the outcome says so)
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


def _reason(outcome: str, finite: bool) -> str:
    """Why a run stopped at its first bad row: the pivot test where the state there is finite, else heyoka's outcome."""
    if finite and outcome != "step_limit":
        return _SINGULAR
    return _STEP_LIMIT if outcome == "step_limit" else _NOT_FINITE


def sample_layout(n: int, m: int) -> dict[str, slice]:
    """The rows of `TaylorModel.samples`' output by name."""
    sizes = {"f": m, "gram": m, "pivots": n + m, "stepped": n, "projected": n, "projected_multipliers": m, "multipliers": m}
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
            if 4 * moving >= len(left):  # most columns move (the usual case): whole rows, no gathers
                np.copyto(y[:n], values[layout["stepped"]], where=left)
                np.copyto(values, taylor.evaluate("samples", y, times, pars), where=left)
            else:
                columns = np.flatnonzero(left)
                y[:n, columns] = values[layout["stepped"]][:, columns]
                some = None if pars is None else pars[:, columns]
                values[:, columns] = taylor.evaluate("samples", y[:, columns], times[columns], some)
        usable = ((values[layout["gram"]] > 0).all(axis=0) & np.isfinite(values[layout["projected"]]).all(axis=0)
                  & np.isfinite(values[layout["projected_multipliers"]]).all(axis=0) & np.isfinite(y[:n]).all(axis=0))
    np.copyto(y[n:], values[layout["projected"]], where=active & usable)
    return active & ~usable


def _row_max(rows: np.ndarray) -> np.ndarray:
    """The elementwise maximum over the rows of (k, K), k >= 1 (NaN where a row is NaN)."""
    total = rows[0]
    for row in rows[1:]:
        total = np.maximum(total, row)
    return total


def _samples(taylor: TaylorModel, constraints: ConstraintFunctions, batch: BatchInput, times: np.ndarray,
             sample_rows: np.ndarray, runs: _Runs, messages: list[str]) -> BatchResult:
    """Every reached sample projected and its multipliers, by the compiled samples function (all (sample, run) pairs at once).

    Where that function cannot stand for ensemble.project (J J^T's pivots not positive, a non-finite result) the
    DOP853 engine's `project` projects the sample from its unprojected state, and the function is evaluated there.
    """
    model = taylor.model
    n, m = model.n, model.m
    samples, count = len(times), batch.mu.shape[0]
    reached = np.searchsorted(sample_rows, runs.failed_row, side="left")  # the samples before a run's failing row
    # every (sample, run) pair, sample-major: a run's samples past its failure are NaN or never stored
    y = runs.states[:, sample_rows].reshape(2 * n, samples * count)
    sample, run = np.repeat(np.arange(samples), count), np.tile(np.arange(count), samples)
    t = times[sample]
    ok = np.ones(samples * count, dtype=bool)
    layout = sample_layout(n, m)
    with np.errstate(all="ignore"):
        pars = taylor.pars("samples", batch, np.arange(count), samples)
        values = taylor.evaluate("samples", y, t, pars)
        lam = values[layout["multipliers"]]
        if m and samples > 1:
            # the first sample is the initial state as given, as the other engines store it; past a run's failure
            # nothing is read
            active = (sample > 0) & (sample < reached[run])
            slow = np.flatnonzero(project_compiled(taylor, t, pars, y, values, active))
            lam = np.where(active, values[layout["projected_multipliers"]], lam)
            if len(slow):
                y[:, slow] = runs.states[:, sample_rows[sample[slow]], run[slow]]
                q, qd, ok[slow] = project(model, constraints, t[slow], y[:n, slow], y[n:, slow], batch.p[:, run[slow]])
                y[:n, slow], y[n:, slow] = q, qd
                again = taylor.evaluate("samples", y[:, slow], t[slow], None if pars is None else pars[:, slow])
                values[:, slow], lam[:, slow] = again, again[layout["multipliers"]]
        ok &= np.isfinite(y).all(axis=0)
        regular = (values[layout["pivots"]] > 0).all(axis=0)
        multipliers = np.where(regular, lam * np.exp(batch.mu[run] * t), np.nan)
    failed = (~ok).reshape(samples, count) & (np.arange(samples)[:, None] < reached[None, :])
    for c in np.flatnonzero(failed.any(axis=0)).tolist():
        s = int(failed[:, c].argmax())  # the first failed projection in time
        messages[c] = f"the integration failed at t = {float(times[s]):.6g}: {_MANIFOLD}"
        reached[c] = s
    after = (np.arange(samples)[:, None] >= reached[None, :])[:, None, :]
    q = np.where(after, np.nan, y[:n].reshape(n, samples, count).transpose(1, 0, 2))
    qd = np.where(after, np.nan, y[n:].reshape(n, samples, count).transpose(1, 0, 2))
    lam = np.where(after, np.nan, multipliers.reshape(m, samples, count).transpose(1, 0, 2))
    return BatchResult(
        times=times, q=q, qd=qd, multipliers=lam, position_residual=runs.position, velocity_residual=runs.velocity,
        reached=reached.astype(np.intp), messages=tuple(messages), steps=runs.steps, evaluations=runs.steps.copy(),
        projections=runs.projections,
    )
