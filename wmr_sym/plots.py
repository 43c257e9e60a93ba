"""Figures of a run as PNG (matplotlib's Agg canvas; no pyplot, no display needed).

:func:`paper_figures` draws Figs. 3-9 of the paper (x, y, phi tracking; their errors; the
XY plane) for one run; :func:`extra_figures` the body velocities against their command,
the wheel torques and the Lyapunov functions W, Vz, Wc; :func:`variant_figures` the
variants side by side. The reference is dashed throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from wmr_sym.sim import SimResult

DPI = 110
REF_STYLE = {"color": "k", "linestyle": "--", "linewidth": 1.2, "label": "reference"}
POINT_LABEL = {"com": "centre of mass C_c", "axle": "axle midpoint C_0"}


def _subtitle(res: SimResult) -> str:
    s = res.settings
    return f"{s.get('scenario', '')}: {s.get('variant', '')} law, tracking the {POINT_LABEL.get(s.get('point'), s.get('point'))}"


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _new(title: str, res: SimResult | None = None, size=(7.0, 4.2)) -> tuple[Figure, object]:
    fig = Figure(figsize=size, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.set_title(title + (f"\n{_subtitle(res)}" if res is not None else ""), fontsize=10)
    ax.grid(True, alpha=0.3)
    return fig, ax


_TRACKING = (
    # fig, index, symbol, unit, file stem
    (3, 0, "x", "m", "fig3_x_tracking"),
    (4, 1, "y", "m", "fig4_y_tracking"),
    (5, 2, "φ", "rad", "fig5_phi_tracking"),
)
_ERRORS = (
    (6, 0, "x̃", "m", "fig6_x_error"),
    (7, 1, "ỹ", "m", "fig7_y_error"),
    (8, 2, "φ̃", "rad", "fig8_phi_error"),
)


def paper_figures(res: SimResult, out: str | Path) -> list[Path]:
    """Figs. 3-9 of the paper for one run; returns the PNG paths."""
    out = Path(out)
    paths = []
    which = "robot (tracked point)"
    for num, i, sym, unit, stem in _TRACKING:
        name = {0: "x", 1: "y", 2: "phi"}[i]
        fig, ax = _new(f"Fig. {num} (paper): {name} tracking", res)
        ax.plot(res.t, res.q_p[:, i], color="C0", linewidth=1.6, label=which)
        ax.plot(res.t, res.q_r[:, i], **REF_STYLE)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{sym} ({unit})")
        ax.legend(loc="best")
        paths.append(_save(fig, out / f"{stem}.png"))
    for num, i, sym, unit, stem in _ERRORS:
        name = {0: "x", 1: "y", 2: "phi"}[i]
        fig, ax = _new(f"Fig. {num} (paper): {name} tracking error", res)
        ax.plot(res.t, res.e[:, i], color="C3", linewidth=1.6, label=f"{sym} = error ({unit})")
        ax.axhline(0.0, **{**REF_STYLE, "label": "zero (reference)"})
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{sym} ({unit})")
        ax.legend(loc="best")
        paths.append(_save(fig, out / f"{stem}.png"))
    fig, ax = _new("Fig. 9 (paper): tracking in the (X, Y) plane", res, size=(6.4, 6.0))
    ax.plot(res.q_p[:, 0], res.q_p[:, 1], color="C0", linewidth=1.6, label=which)
    ax.plot(res.q_r[:, 0], res.q_r[:, 1], **REF_STYLE)
    ax.plot(res.q_p[0, 0], res.q_p[0, 1], "o", color="C0", label="robot start")
    ax.plot(res.q_r[0, 0], res.q_r[0, 1], "s", color="k", mfc="none", label="reference start")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    paths.append(_save(fig, out / "fig9_xy.png"))
    return paths


def extra_figures(res: SimResult, out: str | Path) -> list[Path]:
    """V against V_c, the wheel torques, and W, Vz, Wc for one run."""
    out = Path(out)
    paths = []
    fig = Figure(figsize=(7.0, 5.6), layout="constrained")
    for row, (sym, unit) in enumerate((("v", "m/s"), ("ω", "rad/s"))):
        ax = fig.add_subplot(2, 1, row + 1)
        ax.plot(res.t, res.V[:, row], color="C0", linewidth=1.6, label=f"{sym} (robot)")
        ax.plot(
            res.t, res.V_c[:, row], color="C1", linewidth=1.2, label=f"{sym}_c (kinematic command)"
        )
        ax.plot(res.t, res.V_r[:, row], **{**REF_STYLE, "label": f"{sym}_r (reference)"})
        ax.set_ylabel(f"{sym} ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if row == 0:
            ax.set_title(f"Body velocity V and its command V_c\n{_subtitle(res)}", fontsize=10)
    ax.set_xlabel("t (s)")
    paths.append(_save(fig, out / "velocities.png"))

    fig, ax = _new("Wheel torques", res)
    for j, (name, color) in enumerate((("τ_r (right)", "C0"), ("τ_l (left)", "C3"))):
        ax.plot(res.t, res.tau[:, j], color=color, linewidth=1.4, label=f"{name} applied")
        if not np.allclose(res.tau[:, j], res.tau_cmd[:, j]):
            ax.plot(res.t, res.tau_cmd[:, j], color=color, linestyle=":", label=f"{name} commanded")
    tau_max = res.settings.get("tau_max", 0.0)
    if tau_max:
        ax.axhline(tau_max, color="gray", linestyle="-.", linewidth=0.8, label="±τ_max")
        ax.axhline(-tau_max, color="gray", linestyle="-.", linewidth=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("τ (N m)")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.legend(loc="best", fontsize=8)
    paths.append(_save(fig, out / "torques.png"))

    fig, ax = _new("Lyapunov functions", res)
    floor = 1e-300
    ax.semilogy(res.t, np.maximum(res.W, floor), color="C0", label="W, eq. (15)")
    ax.semilogy(res.t, np.maximum(res.Vz, floor), color="C1", label="Vz = ½ zᵀ M̄ z, eq. (20)")
    ax.semilogy(res.t, np.maximum(res.Wc, floor), color="C2", linestyle="-.", label="Wc = W + Vz")
    positive = np.concatenate([res.W[res.W > 0], res.Vz[res.Vz > 0]])
    if positive.size:
        ax.set_ylim(max(positive.min(), 1e-20), positive.max() * 3)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("W (m²), Vz (J)")
    ax.legend(loc="best")
    paths.append(_save(fig, out / "lyapunov.png"))
    return paths


def variant_figures(results: Mapping[tuple[str, str], SimResult], out: str | Path) -> list[Path]:
    """The variants side by side: errors per tracked point, XY paths, Lyapunov functions."""
    out = Path(out)
    points = sorted({p for _, p in results}, key=["com", "axle"].index)
    variants = sorted({v for v, _ in results}, key=["printed", "kanayama", "composite"].index)
    colors = {v: f"C{i}" for i, v in enumerate(variants)}
    paths = []

    fig = Figure(figsize=(12.0, 3.2 * len(points) + 0.6), layout="constrained")
    syms = (("x̃", "m"), ("ỹ", "m"), ("φ̃", "rad"))
    for r, pt in enumerate(points):
        for c, (sym, unit) in enumerate(syms):
            ax = fig.add_subplot(len(points), 3, 3 * r + c + 1)
            for v in variants:
                res = results.get((v, pt))
                if res is not None:
                    ax.plot(res.t, res.e[:, c], color=colors[v], linewidth=1.3, label=v)
            ax.axhline(0.0, **{**REF_STYLE, "label": "zero"})
            ax.set_title(f"{sym}, tracking the {POINT_LABEL[pt]}", fontsize=9)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{sym} ({unit})")
            ax.grid(True, alpha=0.3)
            if c == 0:
                ax.legend(loc="best", fontsize=8)
    fig.suptitle("Variants side by side: tracking errors (Figs. 6-8 of the paper)", fontsize=11)
    paths.append(_save(fig, out / "variants_errors.png"))

    fig = Figure(figsize=(6.0 * len(points), 5.6), layout="constrained")
    for c, pt in enumerate(points):
        ax = fig.add_subplot(1, len(points), c + 1)
        ref_drawn = False
        for v in variants:
            res = results.get((v, pt))
            if res is None:
                continue
            ax.plot(res.q_p[:, 0], res.q_p[:, 1], color=colors[v], linewidth=1.3, label=v)
            if not ref_drawn:
                ax.plot(res.q_r[:, 0], res.q_r[:, 1], **REF_STYLE)
                ref_drawn = True
        ax.set_title(f"(X, Y) plane, tracking the {POINT_LABEL[pt]}", fontsize=9)
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("Variants side by side: paths (Fig. 9 of the paper)", fontsize=11)
    paths.append(_save(fig, out / "variants_xy.png"))

    def lyapunov(ax, res, color, v):
        ax.semilogy(res.t, np.maximum(res.W, 1e-300), color=color, label=f"W, {v}")
        ax.semilogy(
            res.t, np.maximum(res.Wc, 1e-300), color=color, linestyle="-.", label=f"Wc, {v}"
        )
        ax.set_ylim(bottom=1e-20)

    def torques(ax, res, color, v):
        ax.plot(res.t, res.tau[:, 0], color=color, label=f"τ_r, {v}")
        ax.plot(res.t, res.tau[:, 1], color=color, linestyle=":", label=f"τ_l, {v}")
        ax.set_yscale("symlog", linthresh=1e-3)

    for draw, title, ylabel, name in (
        (lyapunov, "Lyapunov functions", "W (m²), Wc = W + Vz", "variants_lyapunov.png"),
        (torques, "Wheel torques", "τ (N m)", "variants_torques.png"),
    ):
        fig = _per_point_panels(results, points, variants, colors, draw, title, ylabel)
        paths.append(_save(fig, out / name))
    return paths


def _per_point_panels(results, points, variants, colors, draw, title: str, ylabel: str) -> Figure:
    """One panel per tracked point, every variant drawn on it by ``draw(ax, res, color, v)``."""
    fig = Figure(figsize=(6.0 * len(points), 4.2), layout="constrained")
    for c, pt in enumerate(points):
        ax = fig.add_subplot(1, len(points), c + 1)
        for v in variants:
            res = results.get((v, pt))
            if res is not None:
                draw(ax, res, colors[v], v)
        ax.set_title(f"{title}, tracking the {POINT_LABEL[pt]}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    return fig
