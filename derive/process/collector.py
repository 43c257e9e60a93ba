"""The cyclic garbage collector paused for one bounded derivation.

SymPy builds millions of short-lived, acyclic expression nodes (reference counting frees
them), and each full collection walks every live object, SymPy's caches included: with the
collector running, a cold ``derive --check`` spent about 0.5 s of its 6.7 s CPU (2 jobs) in
collections that freed next to nothing; its peak memory was the same within 2 % with the
collector paused (132 MB both). A derivation is a bounded job, so the collector is paused
for it and its previous state restored when it ends; forked workers inherit the pause.
:func:`collector_paused` is a context manager and a decorator (``@collector_paused()``:
:func:`derive.pipeline.verify.report`; ``wmr-sym derive`` runs its whole derivation in one,
SymPy's and CasADi's imports included). The commands that end when the derivation does
(``python -m derive``, ``wmr-sym derive`` and ``verify``, not ``verify --mutations``, whose
checks leave cycles) turn it off for the whole process instead: restored, its first
collection walked every object the derivation left, 0.17 s of CPU just before the process
ends.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def collector_paused() -> Iterator[None]:
    """Run the block with the cyclic collector off (reference counting still frees what is
    not in a cycle); the collector's previous state is restored afterwards."""
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()
