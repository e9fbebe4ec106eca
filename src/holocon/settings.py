"""Settings records of solve, sweep and animate (like black's Mode): frozen, validated once, passed on whole.

A record refuses a bad value when it is made, naming the library setting ("samples", "batch_size"); the command
line builds one record from its options and translates the setting names into its flags where it reports errors.
numpy-free, like holocon.limits: the command line builds these before any heavy import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from holocon.defaults import (
    DEFAULT_ATOL,
    DEFAULT_BATCH_SIZE,
    DEFAULT_RTOL,
    DEFAULT_SAMPLES,
    DEFAULT_T_END,
    EVALUATORS,
    INTEGRATORS,
    METHODS,
)
from holocon.errors import UsageError
from holocon.limits import MAX_BATCH_SIZE, MAX_SAMPLES, check_count, check_samples, worker_limit

ENGINES = ("dop853", "compiled", "taylor")  # sweep engines: numpy DOP853, numba (numeric.compiled), heyoka (numeric.taylor)
FRAME_MS = 40  # 25 frames per second; GIF delays are whole hundredths of a second, so 40 ms is exact
MAX_FRAMES = 500  # 20 s of animation at 25 frames per second; longer motions play faster instead


def _positive(setting: str, value: float) -> float:
    """`value` as a finite float above 0, else a UsageError naming the setting."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (number > 0 and math.isfinite(number)):
        raise UsageError(f"`{setting}` must be a positive number, got {value!r}")
    return number


def _choice(setting: str, value: str, choices: tuple[str, ...]) -> str:
    """`value` if it is one of `choices`, else a UsageError naming the setting and the choices."""
    if value not in choices:
        raise UsageError(f"`{setting}` must be one of {', '.join(choices)}, got {value!r}")
    return value


@dataclass(frozen=True)
class Integration:
    """How one motion is integrated and sampled: end time, evenly spaced samples and the tolerances."""

    t_end: float = DEFAULT_T_END
    samples: int = DEFAULT_SAMPLES
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL

    def __post_init__(self) -> None:
        if not (isinstance(self.t_end, (int, float)) and self.t_end > 0 and math.isfinite(self.t_end)):
            raise UsageError(f"the end time must be a positive number, got {self.t_end!r}")
        object.__setattr__(self, "samples", check_samples(self.samples))
        object.__setattr__(self, "rtol", _positive("rtol", self.rtol))
        object.__setattr__(self, "atol", _positive("atol", self.atol))


@dataclass(frozen=True)
class SolveSettings(Integration):
    """A solve's settings: the integration, the method (closed form or numbers), the integrator, the plot's points and the evaluator."""

    method: str = "auto"
    integrator: str = "auto"
    plot_points: int = 0  # points per curve from the dense output (0: no plot)
    evaluator: str = "auto"  # how the equations are evaluated: one of EVALUATORS

    def __post_init__(self) -> None:
        super().__post_init__()
        _choice("method", self.method, METHODS)
        _choice("integrator", self.integrator, INTEGRATORS)
        _choice("evaluator", self.evaluator, EVALUATORS)
        if self.plot_points:
            # a plot draws at least as finely as the samples: up to twice the samples' limit
            check_count("plot_points", self.plot_points, 2 * MAX_SAMPLES, "points", "every point of every curve is kept", minimum=2)

    @property
    def integration(self) -> Integration:
        """The integration settings alone."""
        return Integration(self.t_end, self.samples, self.rtol, self.atol)


@dataclass(frozen=True)
class SweepSettings:
    """A sweep's settings: each run's integration, and how the runs are batched and where they run."""

    run: Integration = field(default_factory=Integration)
    batch_size: int = DEFAULT_BATCH_SIZE  # runs integrated together (the results do not depend on it)
    jobs: int | None = None  # local worker processes (0: one per core; None: in this process)
    scheduler: str | None = None  # a dask.distributed scheduler's address, or "local" for a LocalCluster
    engine: str = "dop853"  # one of ENGINES (the rows agree to 1e-8 whatever the engine)

    def __post_init__(self) -> None:
        _choice("engine", self.engine, ENGINES)
        if not isinstance(self.run, Integration):
            raise UsageError(f"`run` must be an Integration record, got {self.run!r}")
        object.__setattr__(self, "batch_size", check_count(
            "batch_size", self.batch_size, MAX_BATCH_SIZE, "runs per batch", "a batch larger than the sweep is the sweep"))
        worker_limit(self.jobs)  # refuses a negative or non-integer count; the clamping to the cores is the caller's note
        if self.scheduler is not None and not (isinstance(self.scheduler, str) and self.scheduler.strip()):
            raise UsageError(f"`scheduler` must be an address or 'local', got {self.scheduler!r}")


@dataclass(frozen=True)
class AnimateSettings:
    """An animation's settings: seconds of motion per second of animation, the frame delay and the frame limit."""

    speed: float = 1.0
    interval_ms: int = FRAME_MS
    max_frames: int = MAX_FRAMES

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", _positive("speed", self.speed))
        object.__setattr__(self, "interval_ms", check_count("interval_ms", self.interval_ms, 60_000, "milliseconds", "a frame a minute"))
        object.__setattr__(self, "max_frames", check_count("max_frames", self.max_frames, 100_000, "frames", "every frame is kept", minimum=2))

    @property
    def fps(self) -> float:
        """Frames per second of the animation."""
        return 1000 / self.interval_ms
