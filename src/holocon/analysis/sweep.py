"""Ensembles: one system solved for a grid (or zip, or random sample) of mu, parameter and initial values.

A sweep is planned (SweepPlan: the axes, how they combine, the integration settings), cut into batches of
consecutive runs, and each batch integrated by holocon.numeric.ensemble in one go. Batches run in this process or
on a dask.distributed cluster (--jobs N starts a LocalCluster of N worker processes); the system travels
to the workers once, as its file text, and each worker builds its numeric model once. Results come back
in run order and every run's numbers depend only on that run's values, so the rows (and the files
written from them) are the same whatever the engine, the number of workers or the batch size.

numpy, pandas, pyarrow, xarray and dask are imported inside the functions that need them: `import holocon`
and `holocon derive` never load them.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import itertools
import json
import math
import shutil
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from holocon.columns import SWEEP_RESERVED, renamed
from holocon.columns import column as user_column
from holocon.columns import notes as column_notes  # noqa: F401  (re-exported for the command line)
from holocon.defaults import DEFAULT_BATCH_SIZE
from holocon.errors import ExpressionError, HoloconError, UsageError
from holocon.io.files import replacing
from holocon.limits import (
    MAX_BATCH_CELLS,
    MAX_BATCH_SIZE,
    MAX_RUNS,
    MAX_STORED_CELLS,
    LimitError,
    check_count,
    check_samples,
    check_seed,
    usable_cores,
    worker_limit,
)
from holocon.model import System
from holocon.settings import Integration

if TYPE_CHECKING:
    import pandas
    import xarray

    from holocon.numeric.ensemble import ConstraintFunctions
    from holocon.numeric.model import NumericModel

MAX_REMEMBERED_STATES = 100_000
TRAJECTORY_RUNS_PER_GROUP = 64  # Parquet row groups of the trajectories: a fixed number of runs, not a batch
OUTPUT_ROWS_PER_GROUP = 65536
FORMATS = ("csv", "jsonl", "parquet")
KINDS = ("mu", "parameter", "initial")

# ---------------------------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class Axis:
    """One swept quantity: mu, a parameter or an initial value, with its values (and range, for --random)."""

    kind: str  # "mu", "parameter" or "initial"
    name: str  # "mu", the parameter's name, or "theta" / "dot(theta)"
    values: tuple[float, ...]
    bounds: tuple[float, float] | None = None  # start and stop of a range, for uniform sampling

    @property
    def column(self) -> str:
        """The column of the swept value in the rows (a parameter named like a reserved column: `parameter.NAME`)."""
        if self.kind == "initial":
            return f"initial.{self.name}"
        return self.name if self.kind == "mu" else user_column(self.name, "parameter", SWEEP_RESERVED)


Settings = Integration  # how every run is integrated (holocon.settings, validated when made)


@dataclass(frozen=True)
class Run:
    """One run: its index and the values it sets (mu None: the file's)."""

    index: int
    mu: float | None
    parameters: tuple[tuple[str, float], ...]
    initial: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class SweepPlan:
    """The axes, how they combine (grid, zip or random), and the integration settings."""

    axes: tuple[Axis, ...]
    combine: str = "grid"  # "grid", "zip" or "random"
    count: int | None = None  # runs of a random sweep
    seed: int = 0
    settings: Settings = field(default_factory=Settings)

    @property
    def swept_columns(self) -> tuple[str, ...]:
        """The columns of the swept values, in axis order."""
        return tuple(axis.column for axis in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Values per axis of a grid (the heat map's shape)."""
        return tuple(len(axis.values) for axis in self.axes)

    def size(self) -> int:
        """The number of runs."""
        if self.combine == "random":
            return int(self.count or 0)
        if self.combine == "zip":
            return len(self.axes[0].values) if self.axes else 1
        return math.prod(len(axis.values) for axis in self.axes)

    def values(self) -> list[tuple[float, ...]]:
        """The swept values of every run, in run order (a grid's last axis varies fastest)."""
        return list(self.iter_values())

    def iter_values(self) -> Iterator[tuple[float, ...]]:
        """The swept values of every run, one at a time (a large grid is never held whole)."""
        if not self.axes:
            yield ()
            return
        if self.combine == "zip":
            yield from zip(*(axis.values for axis in self.axes))
            return
        if self.combine == "random":
            columns = _random_columns(self)
            for i in range(int(self.count or 0)):
                yield tuple(float(column[i]) for column in columns)
            return
        yield from itertools.product(*(axis.values for axis in self.axes))

    def runs(self) -> list[Run]:
        """Every run of the sweep."""
        return list(self.iter_runs())

    def iter_runs(self) -> Iterator[Run]:
        """Every run of the sweep, one at a time."""
        for index, values in enumerate(self.iter_values()):
            yield self._run(index, values)

    def runs_at(self, indices: Iterable[int]) -> list[Run]:
        """The runs of these indices, as iter_runs makes them (a worker's batch travels as its indices)."""
        if self.combine == "random":
            columns = _random_columns(self)
            return [self._run(i, tuple(float(column[i]) for column in columns)) for i in indices]
        sizes = [len(axis.values) for axis in self.axes]
        runs = []
        for i in indices:
            if self.combine == "zip":
                runs.append(self._run(i, tuple(axis.values[i] for axis in self.axes)))
                continue
            positions, rest = [], i
            for size in reversed(sizes):  # the last axis varies fastest, as itertools.product
                rest, position = divmod(rest, size)
                positions.append(position)
            runs.append(self._run(i, tuple(axis.values[k] for axis, k in zip(self.axes, reversed(positions)))))
        return runs

    def _run(self, index: int, values: tuple[float, ...]) -> Run:
        """The run of one index and its swept values."""
        mu = None
        parameters, initial = [], []
        for axis, value in zip(self.axes, values):
            if axis.kind == "mu":
                mu = value
            elif axis.kind == "parameter":
                parameters.append((axis.name, value))
            else:
                initial.append((axis.name, value))
        return Run(index, mu, tuple(parameters), tuple(initial))


@functools.lru_cache(maxsize=2)
def _random_columns(plan: SweepPlan) -> tuple[Any, ...]:
    """The drawn values of a random plan, one array per axis (what iter_values draws), made once per process."""
    import numpy as np

    rng = np.random.default_rng(plan.seed)
    columns = []
    for axis in plan.axes:
        if axis.bounds is not None:
            columns.append(rng.uniform(axis.bounds[0], axis.bounds[1], int(plan.count or 0)))
        else:
            columns.append(rng.choice(np.array(axis.values, dtype=float), int(plan.count or 0)))
    return tuple(columns)


def parse_number(text: str, what: str) -> float:
    """A number or a constant expression such as pi/6 (the whitelist parser, never eval)."""
    import sympy

    from holocon.io.expr import Namespace, parse_expression

    text = text.strip()
    try:
        value = parse_expression(text, Namespace({}))
    except ExpressionError as error:
        raise UsageError(f"{what}: '{text}' is not a number ({error.message})") from None
    if value.free_symbols or not value.is_number:
        raise UsageError(f"{what}: '{text}' is not a number")
    number = float(sympy.N(value))
    if not math.isfinite(number):
        raise UsageError(f"{what}: '{text}' is not a finite number")
    return number


def parse_values(text: str, what: str) -> tuple[tuple[float, ...], tuple[float, float] | None]:
    """START:STOP:COUNT (COUNT evenly spaced values, both ends included), V1,V2,... or one value."""
    text = text.strip()
    if ":" in text:
        pieces = text.split(":")
        if len(pieces) != 3:
            raise UsageError(f"{what}: '{text}' is not START:STOP:COUNT", "for example 0:1:21 (21 values from 0 to 1)")
        start, stop = parse_number(pieces[0], what), parse_number(pieces[1], what)
        count_text = pieces[2].strip()
        if not (count_text.isascii() and count_text.isdigit()) or len(count_text) > 100 or int(count_text) < 1:
            raise UsageError(f"{what}: the count in '{text}' must be a positive whole number")
        count = int(count_text)
        if count == 1:
            return (start,), (start, stop)
        import numpy as np

        return tuple(float(v) for v in np.linspace(start, stop, count)), (start, stop)
    pieces = [piece for piece in text.split(",")]
    if any(not piece.strip() for piece in pieces):
        raise UsageError(f"{what}: '{text}' has an empty value", "use V1,V2,... or START:STOP:COUNT")
    return tuple(parse_number(piece, what) for piece in pieces), None


def value_count(values: object) -> int | None:
    """How many values a spec gives, read from its text alone (no value is parsed or made); None if it is malformed."""
    if isinstance(values, str):
        text = values.strip()
        if ":" in text:
            pieces = text.split(":")
            count_text = pieces[-1].strip()
            if len(pieces) != 3 or not (count_text.isascii() and count_text.isdigit()):
                return None  # parse_values says what is wrong with it
            return int(count_text) if len(count_text) <= 100 else 10**100  # (int() refuses thousands of digits)
        return text.count(",") + 1
    if isinstance(values, (int, float)):
        return 1
    try:
        return len(values)  # type: ignore[arg-type]
    except TypeError:
        return None


def check_sizes(axes: Sequence[tuple[str, str, object]], combine: str, count: int | None) -> int:
    """The number of runs, computed from the value counts (never by making the grid), within MAX_RUNS; LimitError otherwise.

    Each entry of `axes` is (kind, name, spec). The setting of a refusal is the column of the axis at fault,
    or "runs" for the combination.
    """
    counts = []
    for kind, name, spec in axes:
        setting = Axis(kind, name, ()).column
        values = value_count(spec)
        if values is not None:
            check_count(setting, values, MAX_RUNS, "values", "a sweep has at most that many runs")
        counts.append((setting, values or 1))
    if combine == "random":
        return check_count("random", int(count or 0), MAX_RUNS, "runs", "rows and batches grow with the runs")
    if combine == "zip":
        return counts[0][1] if counts else 1
    total = math.prod(values for _, values in counts)
    if total > MAX_RUNS:
        product = " x ".join(f"{values:,} ({setting})" for setting, values in counts)
        raise LimitError(
            "runs", f"{total:,}", f"the grid has {product} = {total:,} runs, more than the limit of {MAX_RUNS:,} runs",
            f"sweep fewer values (at most {MAX_RUNS:,} runs, a 1000 x 1000 grid), or draw a random sample of the grid",
        )
    return total


def axis_from(kind: str, name: str, values: object) -> Axis:
    """An axis from a spec string, a number or a sequence of numbers."""
    what = {"mu": "`mu`", "parameter": f"`parameters` {name}", "initial": f"`initial` {name}"}[kind]
    if isinstance(values, str):
        numbers, bounds = parse_values(values, what)
        return Axis(kind, name, numbers, bounds)
    if isinstance(values, (int, float)):
        numbers = (float(values),)
    else:
        numbers = tuple(float(v) for v in values)  # type: ignore[union-attr]
    if not numbers:
        raise UsageError(f"{what}: no values given")
    if not all(math.isfinite(v) for v in numbers):
        raise UsageError(f"{what}: every value must be a finite number")
    return Axis(kind, name, numbers, (min(numbers), max(numbers)) if len(numbers) > 1 else None)


def make_plan(
    system: System,
    *,
    mu: object = None,
    parameters: Mapping[str, object] | None = None,
    initial: Mapping[str, object] | None = None,
    zipped: bool = False,
    random: int | None = None,
    seed: int = 0,
    settings: Settings | None = None,
) -> SweepPlan:
    """Check the names and values against the system and plan the sweep."""
    from holocon.numeric.initial import check_names

    parameters, initial = dict(parameters or {}), dict(initial or {})
    check_names(system, parameters, initial)
    if zipped and random is not None:
        raise UsageError("`zipped` and `random` exclude each other", "a random sweep draws every value independently")
    if random is not None and random < 1:
        raise UsageError(f"`random` needs a positive number of runs, got {random}")
    specs = ([("mu", "mu", mu)] if mu is not None else [])
    specs += [("parameter", name, value) for name, value in parameters.items()]
    specs += [("initial", name, value) for name, value in initial.items()]
    # sizes first, from the counts alone: a range of 10**9 values is refused before any value is made
    check_sizes(specs, "random" if random is not None else "zip" if zipped else "grid", random)
    settings = settings or Settings()
    check_samples(settings.samples)
    width = 2 * len(system.coordinate_names) + len(system.multiplier_names)
    if settings.samples * width > MAX_BATCH_CELLS:
        raise LimitError(
            "samples", f"{settings.samples:,}",
            f"one run of {settings.samples:,} samples x {width} state columns is more than the limit of {MAX_BATCH_CELLS:,} values per batch",
            f"ask for at most {MAX_BATCH_CELLS // width:,} samples for this system",
        )
    seed = check_seed(seed)
    axes = ([axis_from("mu", "mu", mu)] if mu is not None else [])
    axes += [axis_from("parameter", name, value) for name, value in parameters.items()]
    axes += [axis_from("initial", name, value) for name, value in initial.items()]
    if not settings.t_end > 0 or not math.isfinite(settings.t_end):
        raise UsageError(f"the end time must be a positive number, got {settings.t_end!r}")
    if zipped and len({len(axis.values) for axis in axes}) > 1:
        lengths = ", ".join(f"{axis.column}: {len(axis.values)}" for axis in axes)
        raise UsageError(f"`zipped` pairs the values, so every swept quantity needs as many values ({lengths})")
    combine = "random" if random is not None else "zip" if zipped else "grid"
    return SweepPlan(tuple(axes), combine, random, int(seed), settings)


# ------------------------------------------------------------------------------------------- the rows


def coordinate_column(name: str) -> str:
    """The column of a coordinate's value (end state in the rows, samples in the trajectories)."""
    return user_column(name, "coordinate", SWEEP_RESERVED)


def renamed_columns(system: System, plan: SweepPlan) -> dict[str, str]:
    """User names written under another column because the sweep's outputs have a column of that name."""
    swept = [("parameter", axis.name) for axis in plan.axes if axis.kind == "parameter"]
    return renamed([*(("coordinate", name) for name in system.coordinate_names), *swept], SWEEP_RESERVED)


def row_columns(system: System, plan: SweepPlan) -> list[str]:
    """The columns of a row, in order."""
    names = system.coordinate_names
    mu = [] if "mu" in plan.swept_columns else ["mu"]  # the value used, the file's when mu is not swept
    columns = ["run", *plan.swept_columns, *mu, *map(coordinate_column, names), *(f"dot({name})" for name in names)]
    for name in names:
        columns += [f"min({name})", f"max({name})"]
    columns += [f"max_abs({name})" for name in system.multiplier_names]
    return columns + ["constraint_residual", "velocity_residual", "energy_drift", "status", "message"]


def column_units(system: System, plan: SweepPlan) -> dict[str, str]:
    """The unit of each row column whose unit the system's units give (none at all for a system without units)."""
    units = system.units
    if not units:
        return {}
    # residuals mix the constraints' units and the energy drift is relative: they get none
    sources = {"mu": "mu", **{axis.column: axis.name for axis in plan.axes}}
    for name in system.coordinate_names:
        sources.update({coordinate_column(name): name, f"dot({name})": f"dot({name})", f"min({name})": name, f"max({name})": name})
    sources.update({f"max_abs({name})": name for name in system.multiplier_names})
    return {column: units[key] for column, key in sources.items() if key in units}


def column_labels(system: System, plan: SweepPlan, columns: Sequence[str]) -> list[str]:
    """The CSV header: each column with its unit in brackets where known (`x [m]`), else the plain column name."""
    units = column_units(system, plan)
    return [f"{column} [{units[column]}]" if column in units else column for column in columns]


@dataclass(frozen=True)
class BatchRows:
    """The rows of one batch (column name -> values, in run order), and its trajectories when asked."""

    first: int  # the index of its first run
    columns: Mapping[str, list]
    trajectories: Mapping[str, Any] | None = None  # long format: run, t, q, dot(q), lambda_k as numpy arrays
    compile_seconds: float = 0.0  # the compiled engine's compile time in the process that computed the batch

    @property
    def runs(self) -> list[int]:
        """The run indices of the rows."""
        return list(self.columns["run"])

    def failures(self) -> int:
        """Rows whose run failed."""
        return sum(status != "ok" for status in self.columns["status"])

    def noted(self) -> int:
        """Rows of runs that succeeded with a note in their message."""
        return sum(status == "ok" and bool(message) for status, message in zip(self.columns["status"], self.columns["message"]))


@dataclass(frozen=True)
class Prepared:
    """What a process needs to integrate batches of a system: the system, its numeric model, its constraint functions."""

    system: System
    model: NumericModel
    constraints: ConstraintFunctions
    compiled: Any = None  # numeric.compiled.CompiledModel (compiled engine), numeric.taylor.TaylorModel (taylor), else None
    # consistent initial states by (parameters, initial values): they do not depend on mu, and a grid over mu
    # repeats them in every batch (a pure function of its key, so the memo changes no result)
    initial_states: dict = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class SystemPayload:
    """The system as it travels to workers: its file text and name (never generated code)."""

    text: str
    source: str
    use_cache: bool = True
    numeric: str = "dop853"  # the integration engine: one of holocon.settings.ENGINES


def prepare(system: System, use_cache: bool = True, numeric: str = "dop853") -> Prepared:
    """Derive (through the disk cache) and generate the numeric functions once (and compile them for the compiled engine)."""
    from holocon.io.cache import cached_derive
    from holocon.numeric.ensemble import constraint_functions
    from holocon.numeric.model import build_numeric_model

    derivation = cached_derive(system, use_cache=use_cache, explicit=False)
    model = build_numeric_model(system, derivation)
    compiled = None
    if numeric == "compiled":
        from holocon.numeric.compiled import compile_model

        compiled = compile_model(model)
    elif numeric == "taylor":
        from holocon.numeric.taylor import build_taylor

        compiled = build_taylor(model)  # heyoka's JIT runs at the first batch, for the sweep's rtol
    return Prepared(system, model, constraint_functions(system), compiled)


@functools.lru_cache(maxsize=4)
def prepared_from_payload(payload: SystemPayload) -> Prepared:
    """The prepared system of a payload, built once per process (a worker's cache of its numeric model)."""
    from holocon.io.load import load_system_text

    return prepare(load_system_text(payload.text, payload.source), payload.use_cache, payload.numeric)


def compute_batch(prepared: Prepared, plan: SweepPlan, runs: Sequence[Run], with_trajectories: bool) -> BatchRows:
    """Integrate one batch of runs and summarise each run in a row."""
    import numpy as np

    from holocon.numeric.ensemble import BatchInput, energy_drift, integrate_batch
    from holocon.numeric.initial import consistent_initial_states, parameter_values

    system, model = prepared.system, prepared.model
    settings = plan.settings
    n, m = model.n, model.m
    order = [parameter.name for parameter in system.parameters]
    # a state's key leaves out mu alone, so only a grid over mu meets a key again in a later batch: any other sweep
    # remembers nothing past its batch (a 1000 x 1000 grid of initial values would hold 10**6 states)
    repeats = plan.combine == "grid" and any(axis.kind == "mu" for axis in plan.axes)
    states = prepared.initial_states if repeats else {}
    if len(states) > MAX_REMEMBERED_STATES:
        states.clear()
    # the batch's new initial states are made together (consistent_initial_states: the same states, to the bit)
    keyed: list[tuple[tuple, np.ndarray] | HoloconError] = []
    pending: dict[tuple, tuple[np.ndarray, dict[str, float], list[str]]] = {}
    # the file's initial values depend on the parameters alone: evaluated (by sympy) once per parameter row
    from_file: dict[tuple, dict[str, float] | HoloconError] = {}
    for run in runs:
        try:
            values = parameter_values(system, dict(run.parameters))
            p = np.array([values[name] for name in order], dtype=float)
            key = (tuple(p.tolist()), run.initial)
            if key not in states and key not in pending:
                try:
                    pending[key] = (p, _initial_values(system, values, dict(run.initial), from_file, key[0]), [name for name, _ in run.initial])
                except HoloconError as error:
                    states[key] = error
            keyed.append((key, p))
        except HoloconError as error:
            keyed.append(error)
    if pending:
        # a row reports an error's message alone: its hint's searches (the bounds a value would have to meet) are skipped
        made = consistent_initial_states(model, *(list(column) for column in zip(*pending.values())), hints=False)
        states.update(zip(pending, made))
    mus, ps, q0, qd0, notes = [], [], [], [], []
    usable = []
    for run, entry in zip(runs, keyed):
        try:
            if isinstance(entry, HoloconError):
                raise entry
            key, p = entry
            state = states[key]
            if isinstance(state, HoloconError):
                raise state
        except HoloconError as error:
            notes.append(f"the initial state failed: {error.message}")
            usable.append(False)
            mus.append(0.0)
            ps.append(np.zeros(len(order)))
            q0.append(np.zeros(n))
            qd0.append(np.zeros(n))
            continue
        usable.append(True)
        mus.append(system.mu_value if run.mu is None else run.mu)
        ps.append(p)
        q0.append(state.q)
        qd0.append(state.qd)
        notes.append("; ".join(state.warnings))
    good = np.flatnonzero(usable)
    count = len(runs)
    times = np.linspace(0.0, float(settings.t_end), int(settings.samples))
    samples = len(times)
    q = np.full((samples, n, count), np.nan)
    qd = np.full((samples, n, count), np.nan)
    lam = np.full((samples, m, count), np.nan)
    position = np.full(count, np.nan)
    velocity = np.full(count, np.nan)
    reached = np.zeros(count, dtype=np.intp)
    messages = list(notes)
    status = ["ok" if flag else "failed" for flag in usable]
    mu_array = np.array(mus, dtype=float)
    p_array = np.array(ps, dtype=float).reshape(count, len(order)).T.copy()
    if len(good):
        batch = BatchInput(
            mu=mu_array[good], p=np.ascontiguousarray(p_array[:, good]),
            q0=np.array(q0)[good].T.copy(), qd0=np.array(qd0)[good].T.copy(),
        )
        if prepared.compiled is not None:
            from holocon.numeric.compiled import integrate_batch_compiled
            from holocon.numeric.taylor import TaylorModel, integrate_batch_taylor

            if isinstance(prepared.compiled, TaylorModel):
                result = integrate_batch_taylor(prepared.compiled, batch, times, rtol=settings.rtol, atol=settings.atol,
                                                constraints=prepared.constraints)
            else:
                result = integrate_batch_compiled(prepared.compiled, batch, times, rtol=settings.rtol, atol=settings.atol)
        else:
            result = integrate_batch(model, batch, times, rtol=settings.rtol, atol=settings.atol, constraints=prepared.constraints)
        q[:, :, good], qd[:, :, good], lam[:, :, good] = result.q, result.qd, result.multipliers
        position[good], velocity[good] = result.position_residual, result.velocity_residual
        reached[good] = result.reached
        for slot, run in enumerate(good):
            if result.messages[slot]:
                status[run] = "failed"
                messages[run] = result.messages[slot] + (f"; {messages[run]}" if messages[run] else "")
    ok = np.array([s == "ok" for s in status], dtype=bool)
    drift = np.full(count, np.nan)
    conserved = np.flatnonzero(ok & (mu_array == 0.0)) if model.conservative else np.array([], dtype=np.intp)
    if len(conserved):
        drift[conserved] = energy_drift(model, times, q[:, :, conserved], qd[:, :, conserved], np.ascontiguousarray(p_array[:, conserved]))
    final_q = np.where(ok, q[-1], np.nan)
    final_qd = np.where(ok, qd[-1], np.nan)
    low = np.where(ok, q.min(axis=0), np.nan)  # a run that is ok has every sample
    high = np.where(ok, q.max(axis=0), np.nan)
    lam_abs = np.where(ok, np.abs(lam).max(axis=0), np.nan)  # NaN where a sample's matrix was singular
    position = np.where(ok, position, np.nan)
    velocity = np.where(ok, velocity, np.nan)

    columns: dict[str, list] = {"run": [run.index for run in runs]}
    plan_values: dict[str, list] = {axis.column: [] for axis in plan.axes}
    for run in runs:
        lookup = {("mu", "mu"): run.mu, **{("parameter", k): v for k, v in run.parameters}, **{("initial", k): v for k, v in run.initial}}
        for axis in plan.axes:
            plan_values[axis.column].append(float(lookup[axis.kind, axis.name]))
    columns.update(plan_values)
    if "mu" not in plan_values:
        columns["mu"] = [float(system.mu_value if run.mu is None else run.mu) for run in runs]
    names = system.coordinate_names
    for i, name in enumerate(names):
        columns[coordinate_column(name)] = final_q[i].tolist()
    for i, name in enumerate(names):
        columns[f"dot({name})"] = final_qd[i].tolist()
    for i, name in enumerate(names):
        columns[f"min({name})"] = low[i].tolist()
        columns[f"max({name})"] = high[i].tolist()
    for k, name in enumerate(system.multiplier_names):
        columns[f"max_abs({name})"] = lam_abs[k].tolist()
    columns["constraint_residual"] = position.tolist()
    columns["velocity_residual"] = velocity.tolist()
    columns["energy_drift"] = drift.tolist()
    columns["status"] = status
    columns["message"] = messages

    trajectories = None
    if with_trajectories:
        run_ids = np.repeat(np.array([run.index for run in runs], dtype=np.int64), reached)
        picks = [(slot, s) for slot in range(count) for s in range(int(reached[slot]))]
        slots = np.array([slot for slot, _ in picks], dtype=np.intp)
        steps = np.array([s for _, s in picks], dtype=np.intp)
        trajectories = {"run": run_ids, "t": times[steps] if len(steps) else np.zeros(0)}
        for i, name in enumerate(names):
            trajectories[coordinate_column(name)] = q[steps, i, slots]
        for i, name in enumerate(names):
            trajectories[f"dot({name})"] = qd[steps, i, slots]
        for k, name in enumerate(system.multiplier_names):
            trajectories[name] = lam[steps, k, slots]
    compile_seconds = prepared.compiled.compile_seconds if prepared.compiled is not None else 0.0
    return BatchRows(runs[0].index if runs else 0, columns, trajectories, compile_seconds)


def _initial_values(
    system: System, parameters: Mapping[str, float], given: Mapping[str, float], from_file: dict[tuple, dict[str, float] | HoloconError],
    row: tuple,
) -> dict[str, float]:
    """initial_values(system, parameters, given), the file's values taken from `from_file` (by parameter row) once made."""
    from holocon.numeric.initial import check_names, initial_values

    check_names(system, {}, given)  # initial_values' first refusal, before the file's values
    if row not in from_file:
        try:
            from_file[row] = initial_values(system, parameters)
        except HoloconError as error:
            from_file[row] = error
    values = from_file[row]
    if isinstance(values, HoloconError):
        raise values
    return {**values, **{key: float(value) for key, value in given.items()}}


def _worker_batch(payload: SystemPayload, plan: SweepPlan, indices: Sequence[int], with_trajectories: bool) -> BatchRows:
    """The task a Dask worker runs: its cached numeric model applied to one batch (the runs of these indices)."""
    return compute_batch(prepared_from_payload(payload), plan, plan.runs_at(indices), with_trajectories)


def _indices(runs: Sequence[Run]) -> Sequence[int]:
    """A batch's run indices as they travel: a range where they are consecutive (a few bytes, not the runs).

    The scheduler holds what a task was sent with; 512 runs with their values were about 0.2 MB a batch.
    """
    first = runs[0].index if runs else 0
    consecutive = all(run.index == first + k for k, run in enumerate(runs))
    return range(first, first + len(runs)) if consecutive else tuple(run.index for run in runs)


def batches(runs: Iterable[Run], size: int) -> Iterator[list[Run]]:
    """Consecutive runs in batches of at most `size`, made as they are taken."""
    iterator = iter(runs)
    while batch := list(itertools.islice(iterator, size)):
        yield batch


def batch_runs(system: System, plan: SweepPlan, batch_size: int) -> int:
    """`batch_size`, cut so that a batch's arrays (runs x samples x state width) stay within MAX_BATCH_CELLS.

    The rows do not depend on the batch size, so cutting it changes nothing but the memory.
    """
    width = max(1, 2 * len(system.coordinate_names) + len(system.multiplier_names))
    return max(1, min(batch_size, MAX_BATCH_CELLS // (plan.settings.samples * width)))


def check_stored(system: System, plan: SweepPlan, columns: int, rows: bool, trajectories: bool) -> None:
    """Refuse a sweep whose kept rows (runs x columns) or kept trajectories (runs x samples x columns) exceed MAX_STORED_CELLS."""
    runs = plan.size()
    if rows and runs * columns > MAX_STORED_CELLS:
        raise LimitError(
            "runs", f"{runs:,}", f"{runs:,} runs x {columns} columns = {runs * columns:,} values kept in memory, more than the limit of {MAX_STORED_CELLS:,}",
            f"sweep at most {MAX_STORED_CELLS // columns:,} runs, or write CSV or JSON Lines, whose rows are streamed and not kept",
        )
    width = 2 + 2 * len(system.coordinate_names) + len(system.multiplier_names)
    cells = runs * plan.settings.samples * width
    if trajectories and cells > MAX_STORED_CELLS:
        raise LimitError(
            "runs", f"{runs:,}", f"{runs:,} runs x {plan.settings.samples:,} samples x {width} columns = {cells:,} trajectory values"
            f" kept in memory, more than the limit of {MAX_STORED_CELLS:,}",
            "sweep fewer runs or samples, or write the trajectories to a Parquet file (streamed in row groups, not kept)",
        )


# ------------------------------------------------------------------------------------------- engines


@dataclass(frozen=True)
class Engine:
    """Where batches run: here (no jobs or 1, no scheduler), a LocalCluster of `jobs` processes, or a scheduler's address.

    jobs None: in this process, or one LocalCluster worker per core with scheduler "local"; 0: one per core.
    """

    jobs: int | None = None
    scheduler: str | None = None  # None, "local" or an address such as tcp://10.0.0.5:8786
    client: object | None = None  # a dask.distributed.Client to use as is (tests, notebooks)
    numeric: str = "dop853"  # how each batch is integrated: holocon.settings.ENGINES (the rows agree to 1e-8)

    @property
    def distributed(self) -> bool:
        """Whether batches go to Dask."""
        return self.client is not None or self.scheduler is not None or self.jobs not in (None, 1)


def _payload(system: System, use_cache: bool, numeric: str = "dop853") -> SystemPayload:
    if not system.text:
        raise UsageError(
            f"'{system.name}' has no file text, so it cannot be sent to workers",
            "load it with holocon.load_system or load_system_text, or run the sweep in this process",
        )
    return SystemPayload(system.text, system.source, use_cache, numeric)


def run_batches(
    system: System, plan: SweepPlan, work: Iterable[list[Run]], engine: Engine, with_trajectories: bool, use_cache: bool,
) -> Iterator[BatchRows]:
    """The rows of every batch of `work`, in order."""
    work = iter(work)
    first = next(work, None)
    if first is None:
        return
    work = itertools.chain([first], work)
    if not engine.distributed:
        prepared = prepared_from_payload(_payload(system, use_cache, engine.numeric)) if system.text else prepare(system, use_cache, engine.numeric)
        for runs in work:
            yield compute_batch(prepared, plan, runs, with_trajectories)
        return
    yield from _dask_batches(system, plan, work, engine, with_trajectories, use_cache)


def _worker_count(jobs: int | None) -> int:
    """LocalCluster workers: `jobs`, or one per usable core for None or 0; never more than the usable cores."""
    if not jobs:
        return usable_cores()
    return worker_limit(jobs)[0] or 1


def _dask_batches(
    system: System, plan: SweepPlan, work: Iterable[list[Run]], engine: Engine, with_trajectories: bool, use_cache: bool,
) -> Iterator[BatchRows]:
    """Batches on a Dask cluster, a bounded number in flight, yielded in order (Dask reruns those of a dead worker)."""
    import contextlib
    import logging

    payload = _payload(system, use_cache, engine.numeric)
    with contextlib.ExitStack() as stack:
        client = engine.client
        if client is None:
            from dask.distributed import Client, LocalCluster

            if engine.scheduler in (None, "local"):
                workers = _worker_count(engine.jobs)
                cluster = stack.enter_context(LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=logging.ERROR,
                ))
                client = stack.enter_context(Client(cluster))
            else:
                try:
                    client = stack.enter_context(Client(engine.scheduler, timeout="20s"))
                except (OSError, TimeoutError) as error:
                    raise UsageError(f"`scheduler` {engine.scheduler}: cannot reach the Dask scheduler ({error})") from None
        from dask.distributed import as_completed

        shared = client.scatter(payload, broadcast=True, hash=False)
        shared_plan = client.scatter(plan, broadcast=True, hash=False)  # once, not with every batch
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        window = 4 * workers
        pending = iter(enumerate(work))
        token = uuid.uuid4().hex  # keys unique to this sweep on a long-lived client
        results: dict[int, BatchRows] = {}
        futures = as_completed()
        for index, runs in itertools.islice(pending, window):
            futures.add(client.submit(_worker_batch, shared, shared_plan, _indices(runs), with_trajectories, pure=False, key=f"holocon-sweep-{index}-{token}"))
        next_index = 0
        for future in futures:
            rows = future.result()
            future.release()
            results[_index_of(future.key)] = rows
            for index, runs in itertools.islice(pending, 1):
                futures.add(client.submit(_worker_batch, shared, shared_plan, _indices(runs), with_trajectories, pure=False, key=f"holocon-sweep-{index}-{token}"))
            while next_index in results:
                yield results.pop(next_index)
                next_index += 1


def _index_of(key: object) -> int:
    return int(str(key).split("-")[2])


# ------------------------------------------------------------------------------------------- writers


def _number(value: object) -> str:
    """A float as the shortest text that reads back to it; NaN as an empty field."""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def csv_text(columns: Sequence[str], rows: BatchRows, header: bool, labels: Sequence[str] | None = None) -> str:
    """Rows as CSV (floats in shortest round-trip form, NaN empty); the header row is `labels` (default: the columns)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(columns if labels is None else labels)
    data = [rows.columns[column] for column in columns]
    for values in zip(*data):
        writer.writerow([_number(value) for value in values])
    return buffer.getvalue()


def jsonl_text(columns: Sequence[str], rows: BatchRows) -> str:
    """Rows as JSON lines (NaN as null)."""
    data = [rows.columns[column] for column in columns]
    lines = []
    for values in zip(*data):
        record = {column: (None if isinstance(value, float) and math.isnan(value) else value) for column, value in zip(columns, values)}
        lines.append(json.dumps(record, allow_nan=False) + "\n")
    return "".join(lines)


def _arrow_schema(columns: Sequence[str]):
    """int64 for the run index, strings for status and message, float64 for the rest."""
    import pyarrow as pa

    fields = []
    for column in columns:
        if column == "run":
            fields.append(pa.field(column, pa.int64()))
        elif column in ("status", "message"):
            fields.append(pa.field(column, pa.string()))
        else:
            fields.append(pa.field(column, pa.float64()))
    return pa.schema(fields)


def arrow_table(columns: Sequence[str], rows: Sequence[BatchRows], fingerprint: str):
    """The rows of several batches as one pyarrow Table (NaN stays NaN: a float column has no nulls)."""
    import pyarrow as pa

    schema = _arrow_schema(columns)
    data = {column: [value for batch in rows for value in batch.columns[column]] for column in columns}
    table = pa.table(data, schema=schema)
    return table.replace_schema_metadata({"holocon.analysis.sweep": fingerprint})


def fingerprint(system: System, plan: SweepPlan) -> str:
    """What identifies a sweep's results: the system text, the plan and holocon's version."""
    from dataclasses import asdict

    from holocon import __version__

    material = json.dumps({"text": system.text, "name": system.name, "plan": asdict(plan), "holocon": __version__}, sort_keys=True, default=repr)
    return hashlib.sha256(material.encode("utf-8")).hexdigest()


def parts_directory(output: Path) -> Path:
    """Where a Parquet sweep keeps the batches already written, for --resume."""
    return output.resolve().parent / f".{output.name}.parts"


def read_done(output: Path, columns: Sequence[str], key: str) -> list[BatchRows]:
    """The batches a previous run of the same sweep wrote (its part files, or the finished output)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    found: list[BatchRows] = []
    candidates = sorted(parts_directory(output).glob("runs-*.parquet")) if parts_directory(output).is_dir() else []
    if not candidates and output.is_file():
        candidates = [output]
    for path in candidates:
        try:
            table = pq.read_table(path)
        except (OSError, ValueError, pa.ArrowException) as error:  # a damaged or foreign file: what pyarrow raises
            if path == output:
                raise UsageError(f"`resume`: {output} is not a Parquet file this sweep wrote ({error})") from None
            continue  # a part is written atomically, so this is not ours: ignore it
        metadata = table.schema.metadata or {}
        if metadata.get(b"holocon.analysis.sweep", b"").decode() != key or table.column_names != list(columns):
            raise UsageError(
                f"`resume`: {path} was written by a different sweep (another system, other values or settings)",
                "remove it, or run without `resume`",
            )
        data = table.to_pydict()
        found.append(BatchRows(int(data["run"][0]) if data["run"] else 0, data))
    return found


def write_part(output: Path, columns: Sequence[str], rows: BatchRows, key: str) -> None:
    """One batch as a part file, written atomically (a killed sweep leaves whole parts only)."""
    import pyarrow.parquet as pq

    directory = parts_directory(output)
    directory.mkdir(exist_ok=True)
    runs = rows.runs
    with replacing(directory / f"runs-{runs[0]:09d}-{runs[-1]:09d}.parquet") as temporary:
        pq.write_table(arrow_table(columns, [rows], key), temporary)


def assemble_parquet(path: Path, columns: Sequence[str], key: str, total: int, group_rows: int = OUTPUT_ROWS_PER_GROUP) -> None:
    """The part files, in run order, as one Parquet file in row groups of a fixed size (so the bytes do not depend on the
    batches), one row group in memory at a time: the same bytes as pq.write_table of all the rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _arrow_schema(columns).with_metadata({"holocon.analysis.sweep": key})
    parts = sorted(parts_directory(path).glob("runs-*.parquet"))  # named by their first run, zero-padded: run order
    pending: list[Any] = []
    count = written = 0
    with replacing(path) as temporary, pq.ParquetWriter(temporary, schema) as writer:
        for part in parts:
            table = pq.read_table(part, schema=schema)
            pending.append(table)
            count += table.num_rows
            while count >= group_rows or (part == parts[-1] and count):
                joined = pa.concat_tables(pending).combine_chunks()
                group = joined.slice(0, group_rows)
                writer.write_table(group, row_group_size=group_rows)
                written += group.num_rows
                pending = [joined.slice(group.num_rows)] if joined.num_rows > group.num_rows else []
                count = joined.num_rows - group.num_rows
        if written != total:
            raise HoloconError(f"the sweep's part files in {parts_directory(path)} hold {written:,} runs, not {total:,}",
                               "run the sweep again without `resume`")


class TrajectoryWriter:
    """The samples of every run, long format, in Parquet row groups of a fixed number of runs (bounded memory)."""

    def __init__(self, path: Path, system: System, stack: Any) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        names = system.coordinate_names
        self.columns = ["run", "t", *map(coordinate_column, names), *(f"dot({name})" for name in names), *system.multiplier_names]
        self.schema = pa.schema([pa.field("run", pa.int64())] + [pa.field(column, pa.float64()) for column in self.columns[1:]])
        self.temporary = stack.enter_context(replacing(path))
        self.writer = stack.enter_context(pq.ParquetWriter(self.temporary, self.schema))
        self.pending: list[Mapping[str, Any]] = []
        self.pending_runs = 0

    def add(self, rows: BatchRows) -> None:
        """Queue a batch's samples; write whole groups of TRAJECTORY_RUNS_PER_GROUP runs."""
        import numpy as np

        data = rows.trajectories or {}
        runs = np.asarray(data.get("run", np.zeros(0, dtype=np.int64)))
        for run in rows.runs:
            mask = runs == run
            self.pending.append({column: np.asarray(data[column])[mask] for column in self.columns})
            self.pending_runs += 1
            if self.pending_runs == TRAJECTORY_RUNS_PER_GROUP:
                self.flush()

    def flush(self) -> None:
        """Write what is queued as one row group."""
        import numpy as np
        import pyarrow as pa

        if not self.pending:
            return
        table = pa.table({column: np.concatenate([part[column] for part in self.pending]) for column in self.columns}, schema=self.schema)
        self.writer.write_table(table, row_group_size=max(1, table.num_rows))
        self.pending, self.pending_runs = [], 0


# ------------------------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class Outputs:
    """Where the rows and the trajectories go (None: kept in memory and returned)."""

    output: Path | None = None
    output_format: str = "csv"
    trajectories: Path | None = None
    resume: bool = False
    stream: Any = None  # a text stream for csv/jsonl without an output file (the CLI's stdout)


@dataclass(frozen=True)
class SweepBatches:
    """What execute produced: every batch's rows in order (when kept), the failures and the runs computed now."""

    columns: tuple[str, ...]
    rows: tuple[BatchRows, ...]
    failures: int
    computed: int
    noted: int  # runs that succeeded with a note (how their initial state was made consistent)
    engine: str = "dop853"  # the integration engine (Engine.numeric)
    compile_seconds: float = 0.0  # the compiled engine's compile time: the largest of the processes that ran batches


def execute(
    system: System,
    plan: SweepPlan,
    *,
    outputs: Outputs = Outputs(),
    engine: Engine = Engine(),
    batch_size: int = DEFAULT_BATCH_SIZE,
    use_cache: bool = True,
    keep: bool = True,
    keep_trajectories: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SweepBatches:
    """Run the sweep batch by batch and write every output as the batches come back, in run order."""
    import contextlib

    batch_size = check_count("batch_size", batch_size, MAX_BATCH_SIZE, "runs per batch", "a batch larger than the sweep is the sweep")
    columns = row_columns(system, plan)
    labels = column_labels(system, plan, columns)  # units in the CSV header only: JSON and Parquet keys stay plain
    total = plan.size()
    check_stored(system, plan, len(columns), keep, keep_trajectories)  # a Parquet output is assembled from its parts on disk
    batch_size = batch_runs(system, plan, batch_size)
    key = fingerprint(system, plan)
    parquet = outputs.output is not None and outputs.output_format == "parquet"
    done: list[BatchRows] = []
    if outputs.resume:
        if not parquet:
            raise UsageError("`resume` needs a Parquet `output` (`output_format` parquet)", "the batches already written are read back from it")
        if outputs.trajectories is not None:
            raise UsageError("`resume` cannot be combined with `trajectories`", "the trajectories of earlier batches are not kept")
        done = read_done(outputs.output, columns, key)
        if done and not parts_directory(outputs.output).is_dir():  # resumed from the finished file: its rows become parts
            for batch in done:
                write_part(outputs.output, columns, batch, key)
    elif parquet and parts_directory(outputs.output).is_dir():
        shutil.rmtree(parts_directory(outputs.output))
    finished = {run for batch in done for run in batch.runs}
    # made batch by batch: a 10**6-run grid is never held as a list of runs
    work = batches((run for run in plan.iter_runs() if run.index not in finished), batch_size)
    todo = total - len(finished)
    kept: list[BatchRows] = list(done) if keep else []
    failures = sum(batch.failures() for batch in done)
    noted = sum(batch.noted() for batch in done)
    completed = len(finished)
    compile_seconds = 0.0
    with contextlib.ExitStack() as stack:
        trajectory_writer = TrajectoryWriter(outputs.trajectories, system, stack) if outputs.trajectories is not None else None
        stream = outputs.stream
        if outputs.output is not None and not parquet:
            temporary = stack.enter_context(replacing(outputs.output))
            stream = stack.enter_context(temporary.open("w", encoding="utf-8", newline=""))
        header = True
        if progress is not None:
            progress(completed, total)
        for rows in run_batches(system, plan, work, engine, outputs.trajectories is not None or keep_trajectories, use_cache):
            compile_seconds = max(compile_seconds, rows.compile_seconds)
            failures += rows.failures()
            noted += rows.noted()
            completed += len(rows.runs)
            if stream is not None:
                stream.write(csv_text(columns, rows, header, labels) if outputs.output_format == "csv" else jsonl_text(columns, rows))
                header = False
            if trajectory_writer is not None:
                trajectory_writer.add(rows)
            if parquet:
                write_part(outputs.output, columns, rows, key)
            if keep:
                kept.append(rows if keep_trajectories else BatchRows(rows.first, rows.columns))
            if progress is not None:
                progress(completed, total)
        if stream is not None and header and outputs.output_format == "csv":
            stream.write(csv_text(columns, BatchRows(0, {column: [] for column in columns}), True, labels))
        if trajectory_writer is not None:
            trajectory_writer.flush()
    if parquet:
        assemble_parquet(outputs.output, columns, key, total)
        shutil.rmtree(parts_directory(outputs.output), ignore_errors=True)
    kept.sort(key=lambda batch: batch.first)
    return SweepBatches(tuple(columns), tuple(kept) if keep else (), failures, todo, noted, engine.numeric, compile_seconds)


def data_frame(result: SweepBatches) -> pandas.DataFrame:
    """The rows as a pandas DataFrame, one row per run, in run order."""
    import pandas

    data = {column: [value for batch in result.rows for value in batch.columns[column]] for column in result.columns}
    frame = pandas.DataFrame(data, columns=list(result.columns))
    return frame.set_index("run", drop=False)


def trajectory_dataset(system: System, plan: SweepPlan, result: SweepBatches) -> xarray.Dataset:
    """The samples of every run as an xarray Dataset over (run, t); NaN after a failure."""
    import numpy as np
    import xarray

    runs = [run for batch in result.rows for run in batch.runs]
    times = np.linspace(0.0, float(plan.settings.t_end), int(plan.settings.samples))
    names = system.coordinate_names
    variables = [*map(coordinate_column, names), *(f"dot({name})" for name in names), *system.multiplier_names]
    data = {name: np.full((len(runs), len(times)), np.nan) for name in variables}
    position = {run: i for i, run in enumerate(runs)}
    for batch in result.rows:
        traj = batch.trajectories or {}
        rows_of = np.array([position[int(run)] for run in traj.get("run", [])], dtype=np.intp)
        steps = np.searchsorted(times, np.asarray(traj.get("t", [])))
        for name in variables:
            data[name][rows_of, steps] = np.asarray(traj[name])
    swept = {}
    for column in plan.swept_columns:
        swept[column] = ("run", [value for batch in result.rows for value in batch.columns[column]])
    return xarray.Dataset(
        {name: (("run", "t"), values) for name, values in data.items()},
        coords={"run": runs, "t": times, **swept},
        attrs={"system": system.name},
    )


@dataclass(frozen=True, eq=False)
class SweepResult:
    """What `holocon.sweep` returns: one row per run, and every sample of every run when trajectories were asked for."""

    runs: pandas.DataFrame  # indexed by run, with the columns of `holocon sweep`'s rows
    trajectories: xarray.Dataset | None = None  # over (run, t); None unless sweep(..., trajectories=True)
    engine: str = "dop853"  # the integration engine that ran (sweep(..., engine=...))
    compile_seconds: float = 0.0  # the compiled engine's compile time (the largest of the processes that ran batches)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SweepResult):
            return NotImplemented
        same_samples = (self.trajectories is None) == (other.trajectories is None) and (
            self.trajectories is None or self.trajectories.identical(other.trajectories)
        )
        return self.runs.equals(other.runs) and same_samples

    __hash__ = None  # a DataFrame is mutable: no hash

    def to_pandas(self) -> pandas.DataFrame:
        """The rows, one per run (the DataFrame itself)."""
        return self.runs

    def to_xarray(self) -> xarray.Dataset:
        """The trajectories over (run, t) when kept, else the rows as a Dataset along run."""
        if self.trajectories is not None:
            return self.trajectories
        return self.runs.drop(columns="run").to_xarray()

    def to_json(self) -> str:
        """The rows as the JSON Lines `holocon sweep -f jsonl` writes (one object per run, NaN as null)."""
        columns = list(self.runs.columns)
        return jsonl_text(columns, BatchRows(0, {column: self.runs[column].tolist() for column in columns}))


