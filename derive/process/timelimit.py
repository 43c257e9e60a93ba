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
    Nested limits are not supported: an outer timer is cancelled afterwards."""
    if not seconds or not 0 < seconds < math.inf or not _applicable():
        yield
        return
    which, signum = (
        (signal.ITIMER_PROF, signal.SIGPROF) if cpu else (signal.ITIMER_REAL, signal.SIGALRM)
    )

    def expire(signum, frame):
        raise TimeLimit(seconds, cpu)

    previous = signal.signal(signum, expire)
    signal.setitimer(which, seconds, min(REFIRE, seconds))
    try:
        yield
    finally:
        signal.setitimer(which, 0)
        signal.signal(signum, previous)
