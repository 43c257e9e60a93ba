"""Conveniences of :class:`wmr_sym.sim.SimResult`: a short repr, a pandas DataFrame, a plot.

They live here so the simulator module stays about simulating; ``SimResult`` forwards
``__repr__``, ``to_dataframe`` and ``plot`` to the functions below.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from wmr_sym.sim import SimResult


def _vec(values: Any, digits: int = 3) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}g}" for v in np.ravel(values)) + "]"


def summary_repr(res: SimResult) -> str:
    """``SimResult(paper: kanayama law at com, t = 0..20 s in 2001 points, ...)``, one line."""
    s = res.settings
    n = len(res.t)
    span = f"t = {res.t[0]:g}..{res.t[-1]:g} s in {n} points" if n else "empty"
    if not n:
        return f"SimResult({span})"
    return (
        f"SimResult({s.get('scenario', '?')}: {s.get('variant', '?')} law at "
        f"{s.get('point', '?')}, {span}; final e [x~, y~, phi~] = {_vec(res.final_error())}, "
        f"peak |tau| = {_vec(res.peak_torque())} N m, converged(1e-3) = {res.converged()})"
    )


def to_dataframe(res: SimResult):
    """Every series as a ``pandas.DataFrame`` indexed by t (the CSV columns); needs pandas."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError(
            "SimResult.to_dataframe needs pandas: pip install 'wmr-sym[dataframe]' "
            "(or use res.columns(), a dict of numpy arrays)"
        ) from None
    cols = res.columns()
    t = cols.pop("t")
    df = pd.DataFrame(cols, index=pd.Index(t, name="t"))
    df.attrs["settings"] = res.settings
    return df


def plot(res: SimResult, path: str | Path | None = None) -> Figure:
    """The standard panels of one run in one figure; saved as PNG when ``path`` is given."""
    from wmr_sym.plots import overview

    fig = overview(res)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
