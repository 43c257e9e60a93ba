"""Figures of a run as PNG (matplotlib's Agg canvas; no pyplot, no display needed).

:func:`paper_figures` draws Figs. 3-9 of the paper (x, y, phi tracking; their errors,
each with a log-scale |error| panel; the XY plane) for one run; :func:`extra_figures` the
body velocities against their command, the wheel torques and the Lyapunov functions W,
Vz, Wc; :func:`variant_figures` the variants side by side; :func:`overview` the standard
panels of one run in one figure (``SimResult.plot()``). Every figure names the control law
it shows (:func:`law_label`); the reference is dashed throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from wmr_sym.loop.controllers import NAMES
from wmr_sym.model.checks import ArgumentError, atomic_output, writable_folder

if TYPE_CHECKING:  # annotations only: SimResult.plot() imports this module
    from wmr_sym.run.results import SimResult

DPI = 110
REF_STYLE = {"color": "k", "linestyle": "--", "linewidth": 1.2, "label": "reference"}
POINT_LABEL = {"com": "centre of mass C_c", "axle": "axle midpoint C_0"}
#: variants drawn on one axis: distinguishable even where they coincide (wide solid under
#: narrower dashed under thin dotted)
VARIANT_STYLE = {
    "printed": {"color": "C0", "linestyle": "-", "linewidth": 3.2, "alpha": 0.55, "zorder": 2},
    # sparse markers, staggered (start, spacing as fractions of the axes' diagonal), so a
    # law drawn under another still shows where they coincide
    "kanayama": {"color": "C1", "linestyle": "--", "linewidth": 2.0, "zorder": 3, "marker": "s",
                 "markersize": 7, "markerfacecolor": "none", "markevery": (0.0, 0.08)},
    "composite": {"color": "C2", "linestyle": ":", "linewidth": 1.6, "zorder": 4, "marker": "^",
                  "markersize": 5, "markevery": (0.04, 0.08)},
    "nmpc": {"color": "C3", "linestyle": "-", "linewidth": 1.0, "zorder": 5},
}  # fmt: skip
VARIANT_ORDER = NAMES  # the registered controllers, in the registry's order
LOG_FLOOR = 1e-16  # log panels: values below are drawn at the floor (said in the legend)
_PAPER_SOURCE = "built-in scenario paper"


def law_label(res: SimResult) -> str:
    """Which control law a run used, plainly (the paper prints (14) with k_phi = 0)."""
    s = res.settings
    variant = s.get("variant", "")
    k_phi = s.get("gains", {}).get("k_phi")
    if variant == "printed":
        return "law (14) as printed (k_φ = 0, k_1 = k_y) with (18)"
    if variant == "kanayama":
        kp = f" = {k_phi:g}" if isinstance(k_phi, int | float) else ""
        return f"Kanayama's law, k_φ{kp}: (14) plus k_φ sin φ̃, not (14) as printed; with (18)"
    if variant == "composite":
        return "composite (backstepping) law"
    if variant == "nmpc":
        n = s.get("nmpc", {})
        horizon, h = n.get("horizon"), n.get("sampling")
        if isinstance(horizon, int | float) and isinstance(h, int | float):
            return f"NMPC (IPOPT, horizon {horizon:g} s, sampling {h:g} s)"
        return "NMPC (IPOPT)"
    return f"{variant} law"


def _subtitle(res: SimResult) -> str:
    s = res.settings
    point = POINT_LABEL.get(s.get("point"), s.get("point"))
    return f"{s.get('scenario', '')}, tracking the {point}\n{law_label(res)}"


def is_paper_run(res: SimResult) -> bool:
    """Whether ``res`` is Section V's run (the built-in paper scenario, no field changed
    but the variant and the tracked point)."""
    from wmr_sym.loop.scenario import load_scenario

    s = res.settings
    if s.get("source") != _PAPER_SOURCE:
        return False
    paper = load_scenario("paper")
    same = [s.get(k) == getattr(paper, k) for k in ("params", "gains", "reference", "initial")]
    same.append(s.get("plant") == dict(zip(paper.params, paper.p_plant, strict=True)))
    same += [s.get(k) == paper.sim[k] for k in ("t_final", "dt", "tau_max", "bound")]
    return all(same)


def _fig_title(res: SimResult, num: int, what: str) -> str:
    """'Fig. 3 (paper): x tracking' for Section V's run; 'X tracking' otherwise."""
    if is_paper_run(res):
        return f"Fig. {num} (paper): {what}"
    return what[0].upper() + what[1:]


def _save(fig: Figure, path: Path) -> Path:
    with atomic_output(path) as tmp:  # the folder was checked (and made) by _folder
        fig.savefig(tmp, dpi=DPI)
    return path


def _folder(out: str | Path, *results: object) -> Path:
    """The figures' folder, checked and created before anything is drawn (one line); the
    results checked to be results."""
    for res in results:  # by its attributes: results.py imports this module
        if not all(hasattr(res, a) for a in ("t", "q_p", "settings")):
            raise ArgumentError(f"res = {type(res).__name__}: expected a SimResult (simulate's)")
    return writable_folder(out, "out")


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
#: eq. (12): the error is in the robot's frame (x~ along its heading), not the world's
ERROR_LABEL = {
    0: "x̃ (robot frame, eq. 12)",
    1: "ỹ (robot frame, eq. 12)",
    2: "φ̃ = φ_r − φ",
}
_ERRORS = (
    (6, 0, "m", "fig6_x_error"),
    (7, 1, "m", "fig7_y_error"),
    (8, 2, "rad", "fig8_phi_error"),
)


def _log_abs(ax, t, values, **style) -> bool:
    """|values| on a log axis, floored at LOG_FLOOR; True when some were floored."""
    mag = np.abs(np.asarray(values, dtype=float))
    ax.semilogy(t, np.maximum(mag, LOG_FLOOR), **style)
    return bool(np.any(mag < LOG_FLOOR))


def _error_panels(fig: Figure, res: SimResult, i: int, unit: str, title: str) -> None:
    sym = ERROR_LABEL[i]
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    top.set_title(f"{title}\n{_subtitle(res)}", fontsize=10)
    top.plot(res.t, res.e[:, i], color="C3", linewidth=1.6, label=sym)
    top.axhline(0.0, **{**REF_STYLE, "label": "zero (reference)"})
    top.set_ylabel(f"{sym.split(' ')[0]} ({unit})")
    top.legend(loc="best", fontsize=8)
    floored = _log_abs(bottom, res.t, _wrapped(res.e[:, i], i), color="C3", linewidth=1.2)
    label = f"|{sym.split(' ')[0]}|, log scale: steady offset and rates"
    bottom.plot(
        [], [], color="C3", label=label + (f" (< {LOG_FLOOR:g} drawn at it)" if floored else "")
    )
    bottom.set_ylabel(f"|{sym.split(' ')[0]}| ({unit})")
    bottom.set_xlabel("t (s)")
    bottom.legend(loc="best", fontsize=8)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)


def _wrapped(values: np.ndarray, i: int) -> np.ndarray:
    return (values + np.pi) % (2 * np.pi) - np.pi if i == 2 else values


def paper_figures(res: SimResult, out: str | Path) -> list[Path]:
    """Figs. 3-9 of the paper for one run; returns the PNG paths."""
    out = _folder(out, res)
    paths = []
    which = "robot (tracked point)"
    for num, i, sym, unit, stem in _TRACKING:
        name = {0: "x", 1: "y", 2: "phi"}[i]
        fig, ax = _new(_fig_title(res, num, f"{name} tracking"), res)
        ax.plot(res.t, res.q_p[:, i], color="C0", linewidth=1.6, label=which)
        ax.plot(res.t, res.q_r[:, i], **REF_STYLE)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{sym} ({unit})")
        ax.legend(loc="best")
        paths.append(_save(fig, out / f"{stem}.png"))
    for num, i, unit, stem in _ERRORS:
        name = {0: "x", 1: "y", 2: "phi"}[i]
        fig = Figure(figsize=(7.0, 5.4), layout="constrained")
        _error_panels(fig, res, i, unit, _fig_title(res, num, f"{name} tracking error"))
        paths.append(_save(fig, out / f"{stem}.png"))
    fig, ax = _new(_fig_title(res, 9, "tracking in the (X, Y) plane"), res, size=(6.4, 6.0))
    _xy(ax, res, which)
    paths.append(_save(fig, out / "fig9_xy.png"))
    return paths


def _xy(ax, res: SimResult, which: str = "robot (tracked point)") -> None:
    ax.plot(res.q_p[:, 0], res.q_p[:, 1], color="C0", linewidth=1.6, label=which)
    ax.plot(res.q_r[:, 0], res.q_r[:, 1], **REF_STYLE)
    ax.plot(res.q_p[0, 0], res.q_p[0, 1], "o", color="C0", label="robot start")
    ax.plot(res.q_r[0, 0], res.q_r[0, 1], "s", color="k", mfc="none", label="reference start")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)


def _velocities(ax, res: SimResult, row: int) -> None:
    sym, unit = (("v", "m/s"), ("ω", "rad/s"))[row]
    ax.plot(res.t, res.V[:, row], color="C0", linewidth=1.6, label=f"{sym} (robot)")
    ax.plot(res.t, res.V_c[:, row], color="C1", linewidth=1.2, label=f"{sym}_c (kinematic command)")
    ax.plot(res.t, res.V_r[:, row], **{**REF_STYLE, "label": f"{sym}_r (reference)"})
    ax.set_ylabel(f"{sym} ({unit})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _torques(ax, res: SimResult, t_end: float | None = None) -> None:
    """Applied and (where they differ) commanded torques, every curve inside the axis."""
    sel = slice(None) if t_end is None else res.t <= t_end
    t = res.t[sel]
    for j, (name, color) in enumerate((("τ_r (right)", "C0"), ("τ_l (left)", "C3"))):
        ax.plot(t, res.tau[sel, j], color=color, linewidth=1.4, label=f"{name} applied")
        if not np.allclose(res.tau[:, j], res.tau_cmd[:, j]):
            ax.plot(t, res.tau_cmd[sel, j], color=color, linestyle=":", label=f"{name} commanded")
    tau_max = res.settings.get("tau_max", 0.0)
    if tau_max:
        ax.axhline(tau_max, color="gray", linestyle="-.", linewidth=0.8, label="±τ_max")
        ax.axhline(-tau_max, color="gray", linestyle="-.", linewidth=0.8)
    top = float(np.max(np.abs(np.concatenate([res.tau[sel], res.tau_cmd[sel]])), initial=0.0))
    ax.set_yscale("symlog", linthresh=1e-3)
    lim = max(top, tau_max or 0.0, 1e-3) * 2.0
    ax.set_ylim(-lim, lim)  # explicit: a one-sample spike of the command stays visible
    ax.set_ylabel("τ (N m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def _lyapunov(ax, res: SimResult) -> None:
    series = (
        (res.W, {"color": "C0", "label": "W, eq. (15)"}),
        (res.Vz, {"color": "C1", "label": "Vz = ½ zᵀ M̄ z, eq. (20)"}),
        (res.Wc, {"color": "C2", "linestyle": "-.", "label": "Wc = W + Vz"}),
    )
    positive = np.concatenate([v[v > 0] for v, _ in series])
    floor = max(float(positive.min()), LOG_FLOOR) if positive.size else LOG_FLOOR
    floored = False
    for values, style in series:
        floored |= bool(np.any(values < floor))
        ax.semilogy(res.t, np.maximum(values, floor), **style)
    top = float(positive.max()) * 3 if positive.size else 1.0
    ax.set_ylim(floor / 3, top)  # every curve, including Vz -> 0, stays inside the axis
    if floored:
        ax.plot([], [], " ", label=f"(values < {floor:.1g} drawn at {floor:.1g})")
    ax.set_ylabel("W (m²), Vz (J)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def extra_figures(res: SimResult, out: str | Path) -> list[Path]:
    """V against V_c, the wheel torques, and W, Vz, Wc for one run."""
    out = _folder(out, res)
    paths = []
    fig = Figure(figsize=(7.0, 5.6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for row, ax in enumerate(axes):
        _velocities(ax, res, row)
    axes[0].set_title(f"Body velocity V and its command V_c\n{_subtitle(res)}", fontsize=10)
    axes[1].set_xlabel("t (s)")
    paths.append(_save(fig, out / "velocities.png"))

    saturated = not np.allclose(res.tau, res.tau_cmd)
    fig = Figure(figsize=(7.0, 6.4 if saturated else 4.2), layout="constrained")
    axes = fig.subplots(2 if saturated else 1, 1, squeeze=False)[:, 0]
    _torques(axes[0], res)
    axes[0].set_title(f"Wheel torques\n{_subtitle(res)}", fontsize=10)
    if saturated:  # the saturation happens in the first instants: show them
        t_sat = float(res.t[np.nonzero(np.any(res.tau != res.tau_cmd, axis=1))[0][-1]])
        _torques(axes[1], res, t_end=min(res.t[-1], max(1.5 * t_sat, 0.2)))
        axes[1].set_title("while saturated", fontsize=9)
    axes[-1].set_xlabel("t (s)")
    paths.append(_save(fig, out / "torques.png"))

    fig, ax = _new("Lyapunov functions", res)
    _lyapunov(ax, res)
    ax.set_xlabel("t (s)")
    paths.append(_save(fig, out / "lyapunov.png"))
    return paths


def overview(res: SimResult) -> Figure:
    """The standard panels of one run: XY path, errors (linear and log |e|), V, torques, W."""
    fig = Figure(figsize=(14.0, 8.4), layout="constrained")
    axes = fig.subplots(2, 3)
    _xy(axes[0, 0], res)
    axes[0, 0].set_title("(X, Y) plane", fontsize=9)
    axes[0, 0].grid(True, alpha=0.3)
    ax = axes[0, 1]
    for i, (color, unit) in enumerate((("C0", "m"), ("C1", "m"), ("C2", "rad"))):
        ax.plot(res.t, _wrapped(res.e[:, i], i), color=color, label=f"{ERROR_LABEL[i]} ({unit})")
    ax.axhline(0.0, **{**REF_STYLE, "label": "zero"})
    ax.set_title("tracking error e", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    ax = axes[0, 2]
    for i, color in enumerate(("C0", "C1", "C2")):
        _log_abs(
            ax,
            res.t,
            _wrapped(res.e[:, i], i),
            color=color,
            label=f"|{ERROR_LABEL[i].split(' ')[0]}|",
        )
    ax.set_title("|e|, log scale", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    _velocities(axes[1, 0], res, 0)
    axes[1, 0].set_title("forward speed v", fontsize=9)
    _torques(axes[1, 1], res)
    axes[1, 1].set_title("wheel torques", fontsize=9)
    _lyapunov(axes[1, 2], res)
    axes[1, 2].set_title("Lyapunov functions", fontsize=9)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(_subtitle(res).replace("\n", ": "), fontsize=11)
    return fig


def variant_figures(results: Mapping[tuple[str, str], SimResult], out: str | Path) -> list[Path]:
    """The variants side by side: errors per tracked point, XY paths, |e_xy| on a log
    scale, Lyapunov functions (W only for nmpc: Wc is a law's), torques."""
    out = _folder(out, *results.values())
    points = sorted({p for _, p in results}, key=["com", "axle"].index)
    variants = sorted({v for v, _ in results}, key=VARIANT_ORDER.index)
    style = {v: VARIANT_STYLE.get(v, {"color": f"C{i}"}) for i, v in enumerate(variants)}
    name = next(iter(results.values())).settings.get("scenario", "") if results else ""
    paths = []

    fig = Figure(figsize=(12.0, 3.2 * len(points) + 0.6), layout="constrained")
    syms = (("x̃", "m"), ("ỹ", "m"), ("φ̃", "rad"))
    for r, pt in enumerate(points):
        for c, (sym, unit) in enumerate(syms):
            ax = fig.add_subplot(len(points), 3, 3 * r + c + 1)
            for v in variants:
                res = results.get((v, pt))
                if res is not None:
                    ax.plot(res.t, res.e[:, c], label=v, **style[v])
            ax.axhline(0.0, **{**REF_STYLE, "linewidth": 0.8, "label": "zero"})
            frame = " (robot frame)" if c < 2 else ""
            ax.set_title(f"{sym}{frame}, tracking the {POINT_LABEL[pt]}", fontsize=9)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{sym} ({unit})")
            ax.grid(True, alpha=0.3)
            if c == 0:
                ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: the variants side by side, tracking errors (cf. Figs. 6-8)", fontsize=11)
    paths.append(_save(fig, out / "variants_errors.png"))

    fig = Figure(figsize=(6.0 * len(points), 5.6), layout="constrained")
    for c, pt in enumerate(points):
        ax = fig.add_subplot(1, len(points), c + 1)
        ref_drawn = False
        for v in variants:
            res = results.get((v, pt))
            if res is None:
                continue
            ax.plot(res.q_p[:, 0], res.q_p[:, 1], label=v, **style[v])
            if not ref_drawn:
                ax.plot(res.q_r[:, 0], res.q_r[:, 1], **{**REF_STYLE, "linewidth": 0.8})
                ref_drawn = True
        ax.set_title(f"(X, Y) plane, tracking the {POINT_LABEL[pt]}", fontsize=9)
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: the variants side by side, paths (cf. Fig. 9)", fontsize=11)
    paths.append(_save(fig, out / "variants_xy.png"))

    def error_norm(ax, res, v):
        norm = np.hypot(res.e[:, 0], res.e[:, 1])
        ax.semilogy(res.t, np.maximum(norm, LOG_FLOOR), label=v, **style[v])
        ax.set_ylim(bottom=LOG_FLOOR / 3)

    def lyapunov(ax, res, v):
        st = style[v]
        ax.semilogy(res.t, np.maximum(res.W, LOG_FLOOR), label=f"W, {v}", **st)
        if v == "nmpc":  # z and Wc measure against a law's velocity command
            ax.set_ylim(bottom=LOG_FLOOR / 3)
            return
        ax.semilogy(
            res.t,
            np.maximum(res.Wc, LOG_FLOOR),
            label=f"Wc, {v}",
            **{**st, "linestyle": "-." if st.get("linestyle") != "-." else "-"},
        )
        ax.set_ylim(bottom=LOG_FLOOR / 3)

    def torques(ax, res, v):
        st = style[v]
        ax.plot(res.t, res.tau[:, 0], label=f"τ_r, {v}", **st)
        ax.plot(res.t, res.tau[:, 1], label=f"τ_l, {v}", **{**st, "alpha": 0.35})
        ax.set_yscale("symlog", linthresh=1e-3)

    for draw, title, ylabel, stem in (
        (error_norm, "Position error", "|(x̃, ỹ)| (m)", "variants_error_norm.png"),
        (lyapunov, "Lyapunov functions", "W (m²), Wc = W + Vz", "variants_lyapunov.png"),
        (torques, "Wheel torques", "τ (N m)", "variants_torques.png"),
    ):
        fig = _per_point_panels(results, points, variants, draw, title, ylabel)
        fig.suptitle(f"{name}: the variants side by side, {title.lower()}", fontsize=11)
        paths.append(_save(fig, out / stem))
    return paths


def _per_point_panels(results, points, variants, draw, title: str, ylabel: str) -> Figure:
    """One panel per tracked point, every variant drawn on it by ``draw(ax, res, v)``."""
    fig = Figure(figsize=(6.0 * len(points), 4.2), layout="constrained")
    for c, pt in enumerate(points):
        ax = fig.add_subplot(1, len(points), c + 1)
        for v in variants:
            res = results.get((v, pt))
            if res is not None:
                draw(ax, res, v)
        ax.set_title(f"{title}, tracking the {POINT_LABEL[pt]}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    # one legend below the panels: inside, it covered the transient
    seen: dict[str, Any] = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center",
               ncol=min(len(seen), 6), fontsize=7)  # fmt: skip
    return fig
