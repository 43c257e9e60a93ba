"""The one test of whether derive may fork: its parallel parts (claims, robots, model
entries, exports, mutants) read the parent's memory in forked processes, and run in this
process where the platform cannot fork.

Every process derive forks dies quietly on Ctrl-C: SIGINT reaches the whole foreground
process group, the parent prints its one line (``interrupted``, exit 130) and a worker
ends with exit code 130 without the traceback ``multiprocessing`` would print for a
KeyboardInterrupt raised while it waits for a task.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from multiprocessing.context import BaseContext

#: The exit code of a process ended by SIGINT, as shells report it (128 + 2).
INTERRUPTED = 128 + signal.SIGINT


def _quiet_exit(signum, frame) -> None:
    os._exit(INTERRUPTED)


if "fork" in mp.get_all_start_methods():
    from multiprocessing.context import ForkContext, ForkProcess

    class _QuietProcess(ForkProcess):
        """A forked process whose Ctrl-C ends it at once, silently (see the module)."""

        def run(self) -> None:
            signal.signal(signal.SIGINT, _quiet_exit)
            super().run()

    class _QuietForkContext(ForkContext):
        Process = _QuietProcess  # what Process, Pool and ProcessPoolExecutor start

    _FORK: BaseContext | None = _QuietForkContext()
else:  # pragma: no cover - Windows
    _FORK = None


def fork_context() -> BaseContext | None:
    """``multiprocessing``'s fork context (its processes die quietly on Ctrl-C), or None
    where processes cannot be forked."""
    return _FORK


__all__ = ["INTERRUPTED", "fork_context"]
