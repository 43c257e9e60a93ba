"""Ctrl-C around calls into CasADi, which would swallow it.

CasADi polls Python for a pending signal inside its calls, and a KeyboardInterrupt raised
there does not come out as one: IPOPT reports a failed solve (status
``NonIpopt_Exception_Thrown``, with a ``KeyboardInterruptException`` warning on the
console) and the run goes on; CVODES reports "rhs failed" and an integrator failure; one
raised while CasADi converts a numpy argument vanishes. :func:`deferred_interrupt` holds a
SIGINT back while such a call runs (it finishes: a solve takes milliseconds, a paper run's
integration a fraction of a second) and raises KeyboardInterrupt once it has returned, so
Ctrl-C stops the command with exit 130 like everywhere else, without CasADi's messages.
A second Ctrl-C inside the same call interrupts at once.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class Pending:
    """How many SIGINTs arrived inside :func:`deferred_interrupt`'s block."""

    def __init__(self) -> None:
        self.hits = 0


@contextmanager
def deferred_interrupt() -> Iterator[Pending]:
    """Hold back SIGINT while the block runs; on leaving it, raise KeyboardInterrupt if one
    arrived (also in place of the error a library made of a second one), or hand it to the
    handler that was installed when that is not Python's own. Outside the main thread (where
    Python never delivers signals) the block runs as it is."""
    pending = Pending()
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    previous = signal.getsignal(signal.SIGINT)

    def record(signum, frame) -> None:
        pending.hits += 1
        if pending.hits > 1:  # the user insists: interrupt the call itself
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
    if pending.hits:
        if callable(previous) and previous is not signal.default_int_handler:
            previous(signal.SIGINT, None)  # a handler of the caller's, or an outer block's
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt


__all__ = ["Pending", "deferred_interrupt"]
