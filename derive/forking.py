"""The one test of whether derive may fork: its parallel parts (claims, robots, model
entries, exports, mutants) read the parent's memory in forked processes, and run in this
process where the platform cannot fork."""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.context import BaseContext


def fork_context() -> BaseContext | None:
    """``multiprocessing``'s fork context, or None where processes cannot be forked."""
    return mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None


__all__ = ["fork_context"]
