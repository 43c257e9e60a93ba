"""An animation of one run: the robot (body, wheels, C_c and C_0; a car-like robot's body,
rear wheel and steered front wheel at the steering angle delta), the reference, the trail.

``wmr-sym animate SCENARIO --out robot.gif`` (or ``.mp4``) and :func:`animate`. GIFs are
written by matplotlib's Pillow writer (Pillow ships with matplotlib); MP4 needs ``ffmpeg``
on PATH. The robot is drawn to scale when that is readable; otherwise it is enlarged so
that its footprint spans :data:`ROBOT_FRACTION` of the view (the paper's 0.22 m robot on a
7 m circle would be a few pixels wide), and the title and the legend state the factor
("not to scale").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from wmr_sym.model.checks import (
    InputError,
    atomic_output,
    is_integer,
    positive_number,
    writable_file,
)
from wmr_sym.model.loader import parameters
from wmr_sym.run.car import CarResult
from wmr_sym.run.plots import POINT_LABEL, REF_STYLE, law_label
from wmr_sym.run.results import SimResult

FORMATS = (".gif", ".mp4")
MAX_FRAMES = 2000
#: the robot's footprint (its largest extent) as a fraction of the view's span, by default
ROBOT_FRACTION = 0.12
DPI = 100  # 640 x 600 pixels


def _rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def robot_outline(q: np.ndarray, p: dict[str, float], scale: float = 1.0) -> dict[str, np.ndarray]:
    """World coordinates of the body polygon, the two wheels, C_c and C_0 at pose ``q``
    (of C_c: x, y, phi), with Table I parameters ``p`` (C_0 is d ahead of C_c, the wheels
    L either side of C_0, radius r); lengths multiplied by ``scale`` about C_c."""
    L, r, d = (p[k] * scale for k in ("L", "r", "d"))
    R, c = _rot(float(q[2])), np.asarray(q[:2], dtype=float)

    def world(pts) -> np.ndarray:
        return c + np.asarray(pts, dtype=float) @ R.T

    back = -max(1.2 * L, d + r)  # the platform reaches behind C_c like a caster base
    body = world(
        [[d + 0.6 * L, -0.8 * L], [d + 0.6 * L, 0.8 * L], [back, 0.8 * L], [back, -0.8 * L]]
    )
    wheels = [
        world(
            [
                [d + r, y - 0.12 * L],
                [d + r, y + 0.12 * L],
                [d - r, y + 0.12 * L],
                [d - r, y - 0.12 * L],
            ]
        )
        for y in (L, -L)
    ]
    return {
        "body": body,
        "left": wheels[0],
        "right": wheels[1],
        "C_c": c,
        "C_0": world([[d, 0.0]])[0],
    }


def footprint(p: dict[str, float]) -> float:
    """The robot's largest extent (m) as :func:`robot_outline` draws it at true size."""
    shape = robot_outline(np.zeros(3), p)
    pts = np.vstack([shape["body"], shape["left"], shape["right"]])
    return float(np.max(pts.max(axis=0) - pts.min(axis=0)))


def _frames(n: int, frames: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, max(2, min(frames, n))).round().astype(int))


def length(res: SimResult | CarResult, fps: int = 20, frames: int = 150) -> dict[str, float]:
    """What an animation of ``res`` shows: ``frames`` (drawn), ``fps``, ``seconds`` (its
    playing length, frames / fps) and ``simulated_s`` (the span of the run it covers)."""
    n = int(len(_frames(len(res.t), frames)))
    return {"frames": n, "fps": fps, "seconds": n / fps, "simulated_s": float(res.t[-1] - res.t[0])}


def _strip(seg: np.ndarray, width: float) -> np.ndarray:
    """A wheel drawn as a rectangle: the segment ``seg`` (2 x 2 ends) ``width`` wide."""
    a, b = seg
    d = b - a
    n = np.array([-d[1], d[0]]) / (np.hypot(*d) or 1.0) * width / 2
    return np.array([a - n, b - n, b + n, a + n])


def car_shapes(res: CarResult, k: int, scale: float = 1.0) -> dict[str, np.ndarray]:
    """The car at sample ``k`` (:func:`wmr_sym.run.car_plot.car_outline`, lengths x
    ``scale`` about R): the body (R to the steered wheel, a polygon), the rear wheel along
    the heading theta and the front wheel along theta + delta (rectangles 0.35 wheelbase
    long), and R."""
    from wmr_sym.run.car_plot import car_outline

    l_ = float(res.settings["wheelbase"]) * scale
    seg = car_outline(res.rear[k], float(res.z[k, 2]), float(res.err[k, 2]), l_)
    return {
        "body": _strip(seg["body"], 0.25 * l_),
        "rear_wheel": _strip(seg["rear_wheel"], 0.12 * l_),
        "front_wheel": _strip(seg["front_wheel"], 0.12 * l_),
        "R": np.asarray(res.rear[k], float),
    }


@dataclass
class Scene:
    """What an animation draws of one run, whatever its loop: the reference (a curve),
    the tracked point's trail and the reference's point now (N x 2), and the robot at a
    sample (``shapes(k, scale)``: polygons and points by name, styled by ``styles``)."""

    reference: np.ndarray
    trail: np.ndarray
    now: np.ndarray
    shapes: Callable[[int, float], dict[str, np.ndarray]]
    styles: dict[str, dict[str, Any]]
    title: str
    robot: str  # the robot's legend label ("robot" or "car")
    trail_label: str
    size: float  # m: the robot's largest extent at true size (the default scale's)


def scene(res: SimResult | CarResult) -> Scene:
    """The :class:`Scene` of a two-wheel run (body, wheels, C_c, C_0) or of a car-like
    robot's run (body, rear wheel, steered front wheel at delta, R)."""
    s = res.settings
    if isinstance(res, CarResult):
        return Scene(
            res.path_xy, res.rear, res.ref[:, :2], lambda k, sc: car_shapes(res, k, sc),
            {"body": {"fc": "C0", "ec": "k", "alpha": 0.5, "legend": True},
             "rear_wheel": {"fc": "k"},
             "front_wheel": {"fc": "C3", "label": "steered wheel (at delta)"},
             "R": {"marker": "o", "color": "C2", "ms": 3, "label": "R (rear point)"}},
            f"{s.get('scenario', '')}: {s.get('robot_name', '')} on the {s.get('path')} path\n"
            f"{s.get('law', '')}, {s.get('model')} model", "car", "trail of R",
            1.35 * float(s["wheelbase"]),  # R to the front wheel, and half a wheel each end
        )  # fmt: skip
    p = s.get("plant") or parameters()  # Table I, from the paper robot's manifest
    return Scene(
        res.q_r[:, :2], res.q_p[:, :2], res.q_r[:, :2],
        lambda k, sc: robot_outline(res.q[k], p, sc),
        {"body": {"fc": "C0", "ec": "k", "alpha": 0.5, "legend": True},
         "left": {"fc": "k"}, "right": {"fc": "k"},
         "C_c": {"marker": "o", "color": "C3", "ms": 3, "label": "C_c (centre of mass)"},
         "C_0": {"marker": "x", "color": "C2", "ms": 4, "label": "C_0 (axle midpoint)"}},
        f"{s.get('scenario', '')}: tracking the {POINT_LABEL.get(s.get('point'), '')}",
        "robot", "trail of the tracked point", footprint(p),
    )  # fmt: skip


def animation_frames(
    res: SimResult | CarResult, frames: int = 150, scale: float | None = None
) -> tuple[Figure, Callable[[int], tuple], int]:
    """The animation's figure, its ``draw(j)`` (frame j: sets every artist to sample
    ``draw.samples[j]``; ``draw.artists`` holds them by the :class:`Scene`'s names) and its
    number of frames; :func:`animate` writes them."""
    sc = scene(res)
    pts = np.vstack([sc.trail, sc.reference])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    size = sc.size
    if scale is None:
        scale = max(1.0, ROBOT_FRACTION * span / size)
    pad = 0.05 * span + 0.6 * size * scale

    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    enlarged = f", {sc.robot} drawn ×{scale:.3g} (not to scale)" if scale > 1.0 else ""
    robot = f"{sc.robot}, ×{scale:.3g} (not to scale)" if scale > 1.0 else f"{sc.robot} (to scale)"
    head, _, tail = sc.title.partition("\n")
    law = tail if isinstance(res, CarResult) else law_label(res)
    ax.set_title(f"{head}{enlarged}\n{law}", fontsize=9)
    ax.plot(sc.reference[:, 0], sc.reference[:, 1], **{**REF_STYLE, "linewidth": 0.9})
    (trail,) = ax.plot([], [], color="C0", linewidth=1.4, label=sc.trail_label)
    (ref_dot,) = ax.plot([], [], "s", color="k", mfc="none", label="reference now")
    artists: dict[str, Any] = {}
    for name, st in sc.styles.items():
        st = dict(st)
        label = robot if st.pop("legend", False) else st.pop("label", None)
        if "marker" in st:
            (artists[name],) = ax.plot([], [], st.pop("marker"), label=label, **st)
        else:
            poly = Polygon(np.zeros((4, 2)), closed=True, label=label, **st)
            artists[name] = ax.add_patch(poly)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    idx = _frames(len(res.t), frames)

    def draw(j: int):
        k = int(idx[j])
        shape = sc.shapes(k, scale)
        for name, art in artists.items():
            if isinstance(art, Polygon):
                art.set_xy(shape[name])
            else:
                art.set_data([shape[name][0]], [shape[name][1]])
        trail.set_data(sc.trail[: k + 1, 0], sc.trail[: k + 1, 1])
        ref_dot.set_data([sc.now[k, 0]], [sc.now[k, 1]])
        clock.set_text(f"t = {res.t[k]:.2f} s")
        return *artists.values(), trail, ref_dot, clock

    draw.artists, draw.samples = artists, idx  # what each frame draws (tests read them)
    return fig, draw, len(idx)


def animate(
    res: SimResult | CarResult,
    out: str | Path,
    fps: int = 20,
    frames: int = 150,
    scale: float | None = None,
) -> Path:
    """Write the animation of ``res`` to ``out`` (``.gif`` or ``.mp4``); returns the path.

    ``frames`` samples of the output grid are shown (evenly spaced in time) at ``fps``
    frames per second. ``scale`` enlarges the robot (default: so that its footprint spans
    :data:`ROBOT_FRACTION` of the view, never less than true size; the title and the legend
    say "not to scale" and give the factor when it is enlarged).
    """
    out = Path(out)
    ext = out.suffix.lower()
    if ext not in FORMATS:
        raise InputError(f"--out {out}: unknown extension {ext or '(none)'}; use .gif or .mp4")
    if ext == ".mp4" and not FFMpegWriter.isAvailable():
        raise InputError(f"--out {out}: writing .mp4 needs ffmpeg on PATH; use .gif instead")
    if not is_integer(fps) or not (1 <= fps <= 100):
        raise InputError(f"--fps {fps!r}: must be a whole number between 1 and 100")
    if not is_integer(frames) or not (2 <= frames <= MAX_FRAMES):
        raise InputError(f"--frames {frames!r}: must be a whole number between 2 and {MAX_FRAMES}")
    if scale is not None:
        positive_number(scale, "scale")
    writable_file(out, "--out")  # its folder exists: checked before anything is drawn
    fig, draw, n = animation_frames(res, frames, scale)
    draw(n - 1)
    fig.canvas.draw()  # lay the figure out once, with the widest clock text ...
    fig.set_layout_engine("none")  # ... then keep it: a layout per frame triples the time
    anim = FuncAnimation(fig, draw, frames=n, blit=False)
    writer = PillowWriter(fps=fps) if ext == ".gif" else FFMpegWriter(fps=fps)
    with atomic_output(out, "out") as tmp:  # its folder must exist (checked before drawing)
        anim.save(str(tmp), writer=writer, dpi=DPI)
    return out
