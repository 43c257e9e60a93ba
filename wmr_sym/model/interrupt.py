"""Ctrl-C around calls into CasADi, which would swallow it.

CasADi polls Python for a pending signal inside its calls, and a KeyboardInterrupt raised
there does not come out as one: IPOPT reports a failed solve (status
``NonIpopt_Exception_Thrown``, with a ``KeyboardInterruptException`` warning on the
console) and the run goes on; CVODES prints "rhs failed: KeyboardInterrupt" and reports an
integrator failure; one raised while CasADi converts a numpy argument vanishes. Two guards
make Ctrl-C stop the command with exit 130 like everywhere else, without CasADi's messages:

- :func:`deferred_interrupt` holds a SIGINT back while a short call runs (an NMPC solve
  and its sampling period: milliseconds) and raises KeyboardInterrupt once it has
  returned; a second Ctrl-C inside the call interrupts at once;
- :func:`interruptible` lets SIGINT interrupt a long call (a CVODES integration, which
  stops at once) and raises KeyboardInterrupt in place of the failure CasADi makes of
  it; what CasADi writes to ``sys.stderr`` meanwhile is held, and written out after the
  call unless it was interrupted.
"""

from __future__ import annotations

import io
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class Pending:
    """How many SIGINTs arrived inside a guard's block."""

    def __init__(self) -> None:
        self.hits = 0


@contextmanager
def _guard(hold: bool) -> Iterator[Pending]:
    pending = Pending()
    if threading.current_thread() is not threading.main_thread():
        yield pending  # Python delivers signals to the main thread only
        return
    previous = signal.getsignal(signal.SIGINT)

    def record(signum, frame) -> None:
        pending.hits += 1
        if not hold or pending.hits > 1:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, record)
    try:
        yield pending
    except Exception:
        if pending.hits:  # the library's own failure, made of the interrupt
            raise KeyboardInterrupt from None
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending.hits:  # swallowed by the library, or held back
        if callable(previous) and previous is not signal.default_int_handler:
            previous(signal.SIGINT, None)  # a handler of the caller's, or an outer guard's
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt


@contextmanager
def deferred_interrupt() -> Iterator[Pending]:
    """Hold back SIGINT while the block runs; on leaving it, raise KeyboardInterrupt if one
    arrived (also in place of an error a library made of a second one), or hand it to the
    handler that was installed when that is not Python's own. Outside the main thread
    (where Python never delivers signals) the block runs as it is."""
    with _guard(hold=True) as pending:
        yield pending


@contextmanager
def interruptible() -> Iterator[Pending]:
    """Let SIGINT interrupt the block at once, and make sure it comes out of it as a
    KeyboardInterrupt (not the error or the result a library made of it); the block's
    writes to ``sys.stderr`` are held and written after it unless it was interrupted."""
    held, shown = io.StringIO(), sys.stderr
    pending = Pending()
    sys.stderr = held
    try:
        with _guard(hold=False) as pending:
            yield pending
    finally:
        sys.stderr = shown
        if not pending.hits and held.getvalue():
            shown.write(held.getvalue())


__all__ = ["Pending", "deferred_interrupt", "interruptible"]
