"""Time budgets for symbolic work: a pathological input ends with "timed out while <stage>"; derive's exact steps
run within CPU budgets (Budgets, cpu_limit) and fall back when they run out; a Profile records where a run's time went."""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from holocon.errors import StageTimeout, UsageError

REPEAT = 0.05  # seconds between repeated alarms after the budget is spent


class _Expired(BaseException):
    """Raised by the alarm; a BaseException so that no `except Exception` inside sympy swallows it."""


def _on_alarm(signum: int, frame: object) -> None:
    raise _Expired()


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Bound the work inside the block to `seconds` of wall time (main thread, POSIX; else unbounded)."""
    usable = seconds and seconds > 0 and hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    # The alarm repeats every REPEAT seconds once it has fired: an _Expired raised where Python only prints
    # it (a gc callback, a __del__) is then followed by another, instead of the work running on unbounded.
    signal.setitimer(signal.ITIMER_REAL, float(seconds), REPEAT)
    try:
        yield
    except _Expired:
        _disarm()
        raise StageTimeout(f"timed out after {seconds:g} s", "raise `timeout`, or simplify the system") from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Name the work inside the block, so that a time-out says what it interrupted."""
    try:
        yield
    except _Expired:
        _disarm()  # before the StageTimeout travels up, so that no repeated alarm replaces it
        raise StageTimeout(f"timed out while {name}", "raise `timeout`, or simplify the system") from None


def _disarm() -> None:
    if hasattr(signal, "setitimer"):
        signal.setitimer(signal.ITIMER_REAL, 0)


# Budgets of derive's exact steps, in CPU seconds of the process (not wall time: a busy machine must not turn a
# file's explicit result into the mass-matrix form, nor make its cache entry differ). Why these values, and the
# times they bound: benchmarks/README.md, "Budgets of the exact steps".
SOLVE_SECONDS = 2.0  # the exact solve of the accelerations and multipliers; past it, the mass-matrix form
SIMPLIFY_SECONDS = 5.0  # the simplification of all of derive's results together; past it, results stay as solved


@dataclass(frozen=True)
class Budgets:
    """CPU seconds for derive's exact solve and for its simplifications (None: unbounded)."""

    solve: float | None = SOLVE_SECONDS
    simplify: float | None = SIMPLIFY_SECONDS

    def __post_init__(self) -> None:
        for name in ("solve", "simplify"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0):
                raise UsageError(f"`{name}_budget` must be a positive number of seconds or None (unbounded), got {value!r}")

    def key(self) -> dict[str, float | None]:
        """The budgets as cache-key material (a result cut short by a budget depends on it)."""
        return {"solve": self.solve, "simplify": self.simplify}


UNBOUNDED = Budgets(None, None)


class _OutOfCPU(BaseException):
    """Raised by the CPU-time alarm; a BaseException so that no `except Exception` inside sympy swallows it."""


def _on_cpu_alarm(signum: int, frame: object) -> None:
    raise _OutOfCPU()


@dataclass
class Spent:
    """Whether the work inside `cpu_limit` finished (`finished` False when it was cut off), and its CPU seconds."""

    seconds: float | None
    finished: bool = True
    used: float = 0.0


@contextmanager
def cpu_limit(seconds: float | None) -> Iterator[Spent]:
    """Bound the work inside the block to `seconds` of the process's CPU time; past it the block is abandoned, not failed.

    An enclosing cpu_limit that has less left keeps its alarm (it fires first, for the enclosing block); otherwise
    it is re-armed with what is left of it afterwards. The wall-time alarms (time_limit, calculus.within) use
    another timer and are unaffected. Without an interval timer (Windows, threads other than the main one) the
    block runs unbounded.
    """
    spent = Spent(seconds)
    started = time.process_time()
    usable = bool(seconds) and hasattr(signal, "ITIMER_PROF") and threading.current_thread() is threading.main_thread()
    outer_left = signal.getitimer(signal.ITIMER_PROF)[0] if usable else 0.0
    if not usable or (outer_left and outer_left <= seconds):
        try:
            yield spent
        finally:
            spent.used = time.process_time() - started
        return
    previous = signal.signal(signal.SIGPROF, _on_cpu_alarm)
    # repeated, as time_limit's alarm: one raised where Python only prints it (a __del__) is followed by another
    signal.setitimer(signal.ITIMER_PROF, float(seconds), REPEAT)
    try:
        yield spent
    except _OutOfCPU:
        signal.setitimer(signal.ITIMER_PROF, 0)  # first, so that no repeated alarm fires in what follows
        spent.finished = False
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, previous)
        spent.used = time.process_time() - started
        if outer_left:
            signal.setitimer(signal.ITIMER_PROF, max(1e-3, outer_left - spent.used), REPEAT)


@dataclass
class Pool:
    """CPU seconds shared by several bounded steps (derive's simplifications): each runs within what is left."""

    seconds: float | None
    used: float = 0.0
    exhausted: bool = False

    def left(self) -> float | None:
        """The seconds left (None: unbounded); 0 once a step ran out."""
        if self.seconds is None:
            return None
        return 0.0 if self.exhausted else max(0.0, self.seconds - self.used)


@dataclass
class Profile:
    """Where a run's time went: wall and CPU seconds per step, in the order first met. The caller makes it and passes it down."""

    seconds: dict[str, float] = field(default_factory=dict)  # wall time
    cpu: dict[str, float] = field(default_factory=dict)  # CPU time of the process
    notes: list[str] = field(default_factory=list)

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        """Add the wall and CPU time of the block to the step `name`."""
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - wall
            self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - cpu

    def table(self, title: str = "") -> str:
        """The steps and their seconds as a small text table, the total last, then the notes."""
        width = max([len("total"), *(len(name) for name in self.seconds)])
        lines = [f"profile{f' of {title}' if title else ''}:", f"  {'step':<{width}}  {'wall s':>8}  {'CPU s':>8}"]
        lines += [f"  {name:<{width}}  {value:8.3f}  {self.cpu.get(name, 0.0):8.3f}" for name, value in self.seconds.items()]
        lines.append(f"  {'total':<{width}}  {sum(self.seconds.values()):8.3f}  {sum(self.cpu.values()):8.3f}")
        lines += [f"  note: {note}" for note in self.notes]
        return "\n".join(lines)


@contextmanager
def timed(profile: Profile | None, name: str) -> Iterator[None]:
    """profile.step(name), or nothing when there is no profile."""
    if profile is None:
        yield
    else:
        with profile.step(name):
            yield
