"""Time budgets for symbolic work: a pathological input ends with "timed out while <stage>"."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from holocon.errors import StageTimeout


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
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    except _Expired:
        raise StageTimeout(f"timed out after {seconds:g} s", "raise --timeout, or simplify the system") from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Name the work inside the block, so that a time-out says what it interrupted."""
    try:
        yield
    except _Expired:
        raise StageTimeout(f"timed out while {name}", "raise --timeout, or simplify the system") from None
