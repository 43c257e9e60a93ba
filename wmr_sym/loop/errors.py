"""The two ways a run can be refused or stop, shared by every layer above: a scenario that
is malformed (:class:`ScenarioError`, before anything is integrated) and a closed loop that
diverged (:class:`DivergenceError`). Both messages are one line."""

from __future__ import annotations

import math

import numpy as np

from wmr_sym.model.errors import Error


class ScenarioError(Error, ValueError):
    """A scenario (or an argument of a public function) is malformed or non-physical; the
    message is one line naming the field or argument and its value."""


class DivergenceError(Error, RuntimeError):
    """The closed loop diverged: non-finite state, integrator failure, or the bound exceeded."""

    def __init__(self, message: str, t: float = math.nan):
        super().__init__(message)
        self.t = t


def fmt_values(values) -> str:
    """A state or vector as messages print it: ``[0.1, 2, -3.5e-07]`` (6 significant digits)."""
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.ravel(values)) + "]"


def check_divergence(grid: np.ndarray, xf: np.ndarray, bound: float) -> None:
    """DivergenceError at the first column of the states ``xf`` (rows: the closed loop's
    state, columns: the times ``grid``) that is not finite or leaves ``bound``."""
    plant = xf[:5]
    ok = np.all(np.isfinite(xf), axis=0) & np.all(np.abs(plant) <= bound, axis=0)
    if not np.all(ok):
        j = int(np.argmax(~ok))
        why = (
            "non-finite state"
            if not np.all(np.isfinite(xf[:, j]))
            else f"|state| > bound {bound:g}"
        )
        raise DivergenceError(
            f"diverged at t = {grid[j]:.4g} s: state = {fmt_values(plant[:, j])} ({why})",
            float(grid[j]),
        )
