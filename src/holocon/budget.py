"""Time budgets for symbolic work: a pathological input ends with "timed out while <stage>"."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from holocon.errors import StageTimeout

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
