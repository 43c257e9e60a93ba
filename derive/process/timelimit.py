"""A time limit on one piece of symbolic work (a claim SymPy cannot finish).

SymPy's algorithms are pure Python, so a signal handler that raises interrupts them between
two bytecodes. The limit counts wall-clock time (``SIGALRM``) or, with ``cpu``, the
process's CPU time (``SIGPROF``): the same work then reaches the same limit however loaded
the machine is, so a verdict that depends on the limit is reproducible. The timer fires again
every second (every ``seconds`` for a limit below one) until the block is left, so a handler
that swallows the first :class:`TimeLimit` (library code, or a garbage-collector callback in
which Python ignores what is raised) does not lift the limit. It works in the main thread
of a POSIX process (where ``wmr-sym verify`` and ``python -m derive`` run their claims);
elsewhere it is not applied.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

#: Seconds between repeated firings once the limit is reached (at most the limit itself).
REFIRE = 1.0


class TimeLimit(Exception):
    """The work did not finish within its limit."""

    def __init__(self, seconds: float, cpu: bool = False):
        super().__init__(f"timed out after {seconds:g} s" + (" of CPU time" if cpu else ""))
        self.seconds = seconds
        self.cpu = cpu


def _applicable() -> bool:
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


@contextmanager
def time_limit(seconds: float | None, cpu: bool = False) -> Iterator[None]:
    """Raise :class:`TimeLimit` in the block once ``seconds`` have passed (None, <= 0 or inf:
    no limit; ``cpu``: seconds of this process's CPU time, else of wall-clock time).
    A limit inside another of the same clock (:func:`inner_limit`) is the sooner of the two;
    the outer one's timer and handler are restored afterwards, less the time spent."""
    if not seconds or not 0 < seconds < math.inf or not _applicable():
        yield
        return
    which, signum = (
        (signal.ITIMER_PROF, signal.SIGPROF) if cpu else (signal.ITIMER_REAL, signal.SIGALRM)
    )
    outer_left = signal.getitimer(which)[0]  # 0: no outer limit on this clock

    def expire(signum, frame):
        raise TimeLimit(seconds, cpu)

    previous = signal.signal(signum, expire)
    first = min(seconds, outer_left) if outer_left > 0 else seconds
    signal.setitimer(which, first, min(REFIRE, seconds))
    start = _clock(cpu)
    try:
        yield
    finally:
        signal.setitimer(which, 0)
        signal.signal(signum, previous)
        if outer_left > 0:  # the outer limit goes on (at once, if it has passed)
            left = max(outer_left - (_clock(cpu) - start), 1e-3)
            signal.setitimer(which, left, min(REFIRE, left))


def _clock(cpu: bool) -> float:
    return time.process_time() if cpu else time.monotonic()


@contextmanager
def inner_limit(seconds: float) -> Iterator[None]:
    """A limit of ``seconds`` of CPU time on a step inside a check (so the step's answer does
    not depend on the machine's load), within the check's own limit if that counts CPU time
    too (a mutation run's) and beside it if it counts wall-clock time."""
    with time_limit(seconds, cpu=True):
        yield
