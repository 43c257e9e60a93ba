"""A wall-clock limit on one piece of symbolic work (a claim SymPy cannot finish).

SymPy's algorithms are pure Python, so a ``SIGALRM`` handler that raises interrupts them
between two bytecodes. The limit works in the main thread of a POSIX process (where
``wmr-sym verify`` and ``python -m derive`` run their claims); elsewhere it is not applied.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class TimeLimit(Exception):
    """The work did not finish within its limit."""

    def __init__(self, seconds: float):
        super().__init__(f"time limit of {seconds:g} s reached")
        self.seconds = seconds


def _applicable() -> bool:
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`TimeLimit` in the block once ``seconds`` have passed (None or <= 0:
    no limit). Nested limits are not supported: an outer timer is restored afterwards."""
    if not seconds or seconds <= 0 or not _applicable():
        yield
        return

    def expire(signum, frame):
        raise TimeLimit(seconds)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
