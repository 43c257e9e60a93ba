"""The studies' worker processes: spawned, quiet on Ctrl-C, blind to the caller's script.

:class:`wmr_sym.studies.study.CasePool` and :func:`wmr_sym.studies.study.simulate_cases` run
their cases in processes made here.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager


def spawn_executor(workers: int):
    """A process pool of ``workers`` spawned processes (a fork of a process whose OpenMP
    threads ran, as the batch's did, may hang). Start its processes inside
    :func:`script_hidden`."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        workers, mp_context=mp.get_context("spawn"), initializer=quiet_on_ctrl_c
    )


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while workers are spawned: they inherit it ignored, so a Ctrl-C while
    one imports (before :func:`quiet_on_ctrl_c` runs in it) prints no traceback. The
    submissions take milliseconds; the parent's Ctrl-C counts again after them."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def quiet_on_ctrl_c() -> None:
    """A worker's Ctrl-C (SIGINT reaches the whole process group) ends it at once and
    silently, exit 130: the parent prints the one line, no traceback per worker."""
    import os
    import signal

    signal.signal(signal.SIGINT, lambda signum, frame: os._exit(128 + signal.SIGINT))


@contextmanager
def script_hidden() -> Iterator[None]:
    """Processes spawned within do not import the caller's ``__main__``.

    A spawned process imports the script that started its parent before it runs anything:
    a user's script calling :func:`wmr_sym.studies.study.run_study` at its top level, without an
    ``if __name__ == "__main__":`` guard, would start the study again in every worker, and
    the pool would break (BrokenProcessPool). The workers run only the study module's functions
    on plain data, so they need nothing from that script: while they start, ``__main__``
    names neither its file nor its module spec."""
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    hidden = {k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__}
    main.__dict__.pop("__file__", None)
    main.__spec__ = None
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(hidden)
