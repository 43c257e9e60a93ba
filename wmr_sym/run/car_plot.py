"""The figure of a car-like robot's run: the path, R's trail and the car drawn at a few
instants with its steered front wheel at the steering angle delta; beside it the lateral
error e(t) and the steering angle delta(t) with the law's demand delta_d(t)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wmr_sym.run.car import CarResult


def car_outline(
    rear: np.ndarray, theta: float, delta: float, wheelbase: float
) -> dict[str, np.ndarray]:
    """The segments that draw the car at one instant (2 x 2 arrays of [x, y] ends): the
    body from R to the steered wheel, the rear wheel along the heading, the front wheel
    along theta + delta; wheels drawn 0.35 wheelbase long."""
    h = np.array([math.cos(theta), math.sin(theta)])
    front = rear + wheelbase * h
    w = 0.175 * wheelbase
    f = np.array([math.cos(theta + delta), math.sin(theta + delta)])
    return {
        "body": np.array([rear, front]),
        "rear_wheel": np.array([rear - w * h, rear + w * h]),
        "front_wheel": np.array([front - w * f, front + w * f]),
    }


def car_figure(res: CarResult, path: Path, instants: int = 6) -> Path:
    """Write the run's figure (:func:`car_axes`) to ``path`` (the suffix picks the format)."""
    fig = car_axes(res, instants)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def car_axes(res: CarResult, instants: int = 6):
    """The run's matplotlib Figure: the path panel and the e(t), delta(t) panels."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 4.6), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=[1.25, 1.0])
    ax = left.subplots()
    ae, ad = right.subplots(2, 1, sharex=True)
    s = res.settings
    ax.plot(*res.path_xy.T, color="0.6", lw=1.2, ls="--", label=f"path ({s.get('path')})")
    ax.plot(*res.rear.T, color="C0", lw=1.2, label="rear point R")
    l_ = float(s["wheelbase"])
    span = float(np.ptp(np.vstack([res.path_xy, res.rear]), axis=0).max())
    scale = max(1.0, round(0.06 * span / l_))  # so the car shows on a path of metres
    drawn = "car" if scale == 1 else f"car (drawn x{scale:g})"
    for j, i in enumerate(np.linspace(0, len(res.t) - 1, instants).astype(int)):
        seg = car_outline(res.rear[i], res.z[i, 2], res.err[i, 2], scale * l_)
        kw = {"label": None}
        if j == 0:
            kw = {"label": f"{drawn}: front wheel at delta"}
        ax.plot(*seg["body"].T, color="k", lw=1.0, **kw)
        ax.plot(*seg["rear_wheel"].T, color="k", lw=3.5, solid_capstyle="butt")
        ax.plot(*seg["front_wheel"].T, color="C3", lw=3.5, solid_capstyle="butt")
        ax.annotate(f"{res.t[i]:.3g} s", seg["body"][1], fontsize=7, xytext=(3, 3),
                    textcoords="offset points")  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{s.get('robot_name', '')}: {s.get('law', '')}, {s.get('model')} model", fontsize=9
    )
    ax.legend(fontsize=7, loc="best")
    ae.plot(res.t, res.err[:, 0], color="C0")
    ae.set_ylabel("lateral error e (m)")
    ae.axhline(0.0, color="0.7", lw=0.8)
    ad.plot(res.t, np.degrees(res.err[:, 2]), color="C3", label="delta")
    ad.plot(res.t, np.degrees(res.err[:, 3]), color="k", lw=0.8, ls=":", label="delta_d")
    ad.set_ylabel("steering (deg)")
    ad.set_xlabel("t (s)")
    ad.legend(fontsize=7)
    return fig
