"""Bounds on every size a caller can ask for (samples, runs, batch sizes, workers), checked before any allocation.

Each bound is a memory budget in disguise: a solution keeps every sample of every coordinate, velocity and
multiplier; a sweep batch holds batch size x samples x state width floats in several arrays; a sweep that
keeps its rows (Parquet, a plot, the Python API) holds runs x columns values. The checks are arithmetic on the
requested sizes (a grid's run count is the product of the value counts, never the materialised grid), so a
refusal costs nothing. Messages name the library setting ("samples", "batch_size"); the command line turns
them into its option names with LimitError.for_option. numpy-free: the CLI checks its options before imports.
"""

from __future__ import annotations

import operator
import os

from holocon.errors import UsageError

MAX_SAMPLES = 1_000_000  # samples of one solution or one sweep run
MAX_SOLUTION_CELLS = 10_000_000  # samples x (t + coordinates + velocities + multipliers) over the solutions of one file
MAX_RUNS = 1_000_000  # runs of a sweep: a 1000 x 1000 grid fits
MAX_BATCH_SIZE = MAX_RUNS  # a batch larger than the sweep is the sweep
MAX_BATCH_CELLS = 10_000_000  # batch size x samples x state width of one batch (larger batches are cut to fit)
MAX_STORED_CELLS = 20_000_000  # runs x columns (and runs x samples x columns of kept trajectories) held in memory
MAX_SEED = 2**64 - 1  # numpy's generators take any non-negative integer; beyond 64 bits nothing is gained


class LimitError(UsageError):
    """A requested size above its bound (or below its minimum): `setting` is the library's name for it."""

    def __init__(self, setting: str, value: object, problem: str, hint: str, message: str | None = None) -> None:
        super().__init__(message or f"{setting} = {value}: {problem}", hint)
        self.setting = setting
        self.value = value
        self.problem = problem

    def for_option(self, option: str) -> UsageError:
        """The same refusal naming a command-line option (with its value) instead of the library setting."""
        return UsageError(f"{option}: {self.problem}", self.hint)


def check_count(setting: str, value: int, limit: int, unit: str, why: str, minimum: int = 1) -> int:
    """`value` as an int within [minimum, limit], else LimitError naming the setting, the value and the limit."""
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            if float(value) != int(value):  # type: ignore[arg-type]
                raise ValueError
            value = int(value)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            raise LimitError(setting, repr(value), f"must be a whole number of {unit}", f"give a whole number from {minimum:,} to {limit:,}") from None
    if value < minimum:
        raise LimitError(setting, f"{value:,}", f"at least {minimum:,} {unit} are needed, got {value:,}", f"give a number from {minimum:,} to {limit:,}",
                         message=f"at least {minimum:,} {unit} are needed, got {value:,}")
    if value > limit:
        raise LimitError(setting, f"{value:,}", f"more than the limit of {limit:,} {unit}", f"ask for at most {limit:,} ({why})")
    return value


def check_samples(samples: int) -> int:
    """Samples of a solution or a sweep run: 2 to MAX_SAMPLES."""
    return check_count("samples", samples, MAX_SAMPLES, "samples", "every sample of every coordinate is kept in memory", minimum=2)


def check_solution_size(samples: int, width: int, solutions: int = 1) -> None:
    """samples x width (time, coordinates, velocities, multipliers) x solutions within MAX_SOLUTION_CELLS."""
    cells = samples * max(1, width) * max(1, solutions)
    if cells > MAX_SOLUTION_CELLS:
        fit = max(2, MAX_SOLUTION_CELLS // (max(1, width) * max(1, solutions)))
        several = f" for each of {solutions} values of mu" if solutions > 1 else ""
        raise LimitError(
            "samples", f"{samples:,}",
            f"{samples:,} samples x {width} columns{several} = {cells:,} values, more than the limit of {MAX_SOLUTION_CELLS:,}",
            f"ask for at most {fit:,} samples for this system",
        )


def check_seed(seed: int) -> int:
    """A random sweep's seed: a whole number from 0 to MAX_SEED."""
    try:
        valid = 0 <= operator.index(seed) <= MAX_SEED
    except TypeError:
        valid = False
    if not valid:
        raise LimitError("seed", repr(seed), f"must be a whole number from 0 to {MAX_SEED:,} (2**64 - 1)", "give a non-negative seed, for example 0")
    return operator.index(seed)


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the platform has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def worker_limit(jobs: int | None) -> tuple[int | None, str | None]:
    """Local worker processes for `jobs` (0: one per core), at most the usable cores; and a note when clamped.

    Only local processes are bounded: a Dask scheduler's address brings its own workers.
    """
    if jobs is None:
        return None, None
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise LimitError("jobs", repr(jobs), "must be a whole number, 0 or more", "give 0 (one worker per core) or a positive number")
    cores = usable_cores()
    if jobs > cores:
        return cores, f"{jobs:,} workers asked for, {cores} usable cores here: running {cores} (more need a Dask scheduler's address)"
    return jobs, None
