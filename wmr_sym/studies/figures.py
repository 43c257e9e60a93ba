"""Figures, CSV tables and summary text of the built-in studies (:mod:`wmr_sym.studies.study`).

One place for the studies' figure style (:func:`figure`, :func:`save`, :data:`LAW_COLOR`,
:data:`OUTCOME_COLOR`, :func:`mark_paper`); one report function per study in
:data:`REPORTS`, each ``(data, study, out_dir, info) -> (markdown, [png paths])`` computing
every number it prints from the table ``data``. Matplotlib's Agg canvas, no display.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from wmr_sym.model.checks import atomic_output
from wmr_sym.run.plots import DPI, POINT_LABEL, VARIANT_STYLE
from wmr_sym.studies.basins import CAP
from wmr_sym.studies.boundary import (
    BISECT_STEPS,
    EDGE_COLUMNS,
    attractor_label,
    bisect_edges,
    describe,
    edge_rows,
    find_boundaries,
)
from wmr_sym.studies.spec import (
    OUTCOMES,
    Study,
    StudyError,
    groups,
    md_table,
    read_table,
    tau_label,
)

Data = dict[str, np.ndarray]  # a study table's columns (wmr_sym.studies.spec.read_table)

LAW_COLOR = {v: s["color"] for v, s in VARIANT_STYLE.items()} | {"nmpc": "C3"}
LAW_MARKER = {"printed": "o", "kanayama": "s", "composite": "^", "nmpc": "D"}
OUTCOME_COLOR = {"converged": "#4daf4a", "offset": "#ffbf00", "limit_cycle": "#984ea3",
                 "slow": "#377eb8", "diverged": "#e41a1c",
                 "undetermined": "#bdbdbd"}  # fmt: skip
PAPER_STYLE = {"marker": "*", "s": 220, "color": "k", "zorder": 5}
#: one law per line style, marker and z-order, so a law under another still shows (wide
#: solid under hollow dashed squares under small dotted triangles)
LAW_LINE = {
    "printed": {"color": LAW_COLOR["printed"], "linestyle": "-", "linewidth": 3.0,
                "marker": "o", "markersize": 8, "alpha": 0.6, "zorder": 2},
    "kanayama": {"color": LAW_COLOR["kanayama"], "linestyle": "--", "linewidth": 2.0,
                 "marker": "s", "markersize": 10, "markerfacecolor": "none",
                 "markeredgewidth": 1.6, "zorder": 3},
    "composite": {"color": LAW_COLOR["composite"], "linestyle": ":", "linewidth": 1.6,
                  "marker": "^", "markersize": 5, "zorder": 4},
    "nmpc": {"color": LAW_COLOR["nmpc"], "linestyle": "-.", "linewidth": 1.2, "marker": "D",
             "markersize": 5, "zorder": 5},
}  # fmt: skip
#: the no-limit stars: the bigger under the smaller, so coinciding ones both show
STAR_SIZE = {"printed": {"s": 420, "zorder": 5}, "kanayama": {"s": 260, "zorder": 6},
             "composite": {"s": 110, "zorder": 7}, "nmpc": {"s": 60, "zorder": 8}}  # fmt: skip


def figure(
    nrows: int, ncols: int, title: str, size: tuple[float, float]
) -> tuple[Figure, np.ndarray]:
    """A constrained-layout figure with a grid of axes (always 2-D) and a title."""
    fig = Figure(figsize=size, layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False))
    fig.suptitle(title, fontsize=11)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def save(fig: Figure, path: Path) -> Path:
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=DPI)
    return path


def mark_paper(ax: Any, x: float, y: float, label: str = "paper (Section V)") -> None:
    """The paper's operating point: a black star."""
    ax.scatter([x], [y], label=label, **PAPER_STYLE)


def _law(v: str) -> str:
    """A law's name in figures and tables; ``"kanayama, digital"`` (:func:`_law_keys`):
    the law run as a digital controller."""
    base, _, tail = str(v).partition(", ")
    names = {"printed": "printed (14)", "kanayama": "Kanayama", "composite": "composite"}
    name = {**names, "nmpc": "NMPC"}.get(base, base)
    return f"{name}, {tail}" if tail else name


def _law_keys(data: Data) -> np.ndarray:
    """Per row, its law as the mismatch report groups them: the variant, with
    ``", digital"`` for a law run as a digital controller (column ``control``; the NMPC
    is always digital and keeps its name)."""
    v = np.asarray(data["variant"], dtype=object)
    ctl = data.get("control")
    if ctl is None:
        return v
    digital = (np.asarray(ctl, dtype=object) == "digital") & (v != "nmpc")
    return np.where(digital, v + ", digital", v).astype(object)


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> Path:
    import csv

    with atomic_output(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def paper_start() -> tuple[float, float, float]:
    """Section V's initial error of C_c in the reference's frame: (along m, lateral m, phi~ deg)."""
    from wmr_sym.run.sim import prepare

    sc = prepare("paper")
    ref, ini = sc.reference, sc.initial
    ph = math.radians(ref["phi0_deg"])
    dx, dy = ini["x0"] - ref["x0"], ini["y0"] - ref["y0"]
    along = math.cos(ph) * dx + math.sin(ph) * dy
    lateral = -math.sin(ph) * dx + math.cos(ph) * dy
    return along, lateral, ref["phi0_deg"] - ini["phi0_deg"]


# --------------------------------------------------------------------------------------
# roa
# --------------------------------------------------------------------------------------
#: a roa panel's limits: the torque and wheel speed limits it runs under
LIMIT_KEYS = ("tau_max", "wheel_speed_max")


def limit_words(tau: float, wheel: float) -> str:
    """A panel's limits as text: ``τ_max 20 N·m`` and, under a wheel speed limit,
    ``, ω_max 27 rad/s``."""
    return f"τ_max {tau_label(tau)}" + (f", ω_max {wheel:g} rad/s" if wheel else "")


def roa_fractions(data: dict[str, np.ndarray], classes: list[str]) -> list[list[Any]]:
    """Per (case, variant, point, tau_max, wheel_speed_max): runs and the fraction of each
    outcome class."""
    rows = []
    for (c, v, p, tau, w), m in groups(data, ("case", "variant", "point", *LIMIT_KEYS)):
        n = int(m.sum())
        fr = [float(np.mean(data["outcome"][m] == o)) for o in classes]
        rows.append([c, v, p, tau, w, n, *fr])
    return rows


#: map axes: study table column -> axis label (units) and period (None: not periodic)
MAP_AXES = {
    "phi_err0_deg": ("initial heading error φ̃₀ (deg)", 360.0),
    "e0_along": ("initial along-track offset (m)", None),
    "e0_lateral": ("initial lateral offset (m)", None),
    "v0": ("initial speed v₀ (m/s)", None),
    "omega0": ("initial turning rate ω₀ (rad/s)", None),
}


def _panel(data, m, values, x: str, y: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(``x`` column values, ``y`` column values, grid of ``values``) of the runs ``m`` of a
    map; cells without a run hold None."""
    xs, ys = np.unique(data[x][m]), np.unique(data[y][m])
    grid = np.full((ys.size, xs.size), None, dtype=object)
    ix = np.searchsorted(xs, data[x][m])
    iy = np.searchsorted(ys, data[y][m])
    grid[iy, ix] = list(values)
    return xs, ys, grid


def _subset(data: Data, m: np.ndarray) -> Data:
    return {k: v[m] for k, v in data.items()}


@dataclass
class _MapCase:
    """One ROA case: its rows and the map's axes (study table columns)."""

    name: str
    label: str
    data: Data
    x: str  # phi_err0_deg, v0, ...
    y: str  # e0_along, e0_lateral, omega0, ...
    paper: tuple[float, float] | None  # (x, y) of Section V's start, if on this map

    @property
    def x_label(self) -> str:
        return MAP_AXES.get(self.x, (self.x, None))[0]

    @property
    def y_label(self) -> str:
        return MAP_AXES.get(self.y, (self.y, None))[0]


def _map_cases(data: Data, study: Study) -> list[_MapCase]:
    along0, lateral0, phi0 = paper_start()
    start = {"phi_err0_deg": phi0, "e0_along": along0, "e0_lateral": lateral0, "v0": 0.0,
             "omega0": 0.0}  # fmt: skip
    out = []
    for (name,), m in groups(data, ("case",)):
        case = study.doc["case"].get(name, {})
        x, y = str(case.get("map_x", "phi_err0_deg")), str(case.get("map_y", "e0_along"))
        for key, col in (("map_x", x), ("map_y", y)):
            if col not in MAP_AXES:
                raise StudyError(f"{study.source}: case.{name}.{key} = {col!r}: expected one of "
                                 f"{', '.join(MAP_AXES)}", study.source)  # fmt: skip
        paper = (start[x], start[y]) if case.get("paper_on_map") else None
        out.append(_MapCase(name, str(case.get("label", name)), _subset(data, m), x, y, paper))
    return out


def _grid_of_panels(c: _MapCase, title: str, width: float):
    """(figure, axes, [(ax, variant, point, (tau_max, wheel_speed_max), rows)]): one panel
    per law (rows) x point and limits (columns), axes labelled and limited to the grid's
    range."""
    variants = list(dict.fromkeys(c.data["variant"].tolist()))
    keys = ("point", *LIMIT_KEYS)
    cols = list(dict.fromkeys(zip(*(c.data[k].tolist() for k in keys), strict=True)))
    size = (width * len(cols) + 1.2, 2.8 * len(variants) + 1.4)
    # a fixed layout (constrained layout took most of the report's time on 18 panels)
    fig = Figure(figsize=size)
    axes = np.atleast_2d(fig.subplots(len(variants), len(cols), squeeze=False, sharex=True,
                                      sharey=True))  # fmt: skip
    fig.subplots_adjust(left=0.6 / size[0], right=1 - 1.3 / size[0], bottom=1.1 / size[1],
                        top=1 - 0.95 / size[1], wspace=0.12, hspace=0.42)  # fmt: skip
    fig.suptitle(f"{title}: {c.label}", fontsize=11)
    panels = []
    for i, v in enumerate(variants):
        for j, (p, tau, wheel) in enumerate(cols):
            m = (c.data["variant"] == v) & (c.data["point"] == p) & (c.data["tau_max"] == tau)
            m &= c.data["wheel_speed_max"] == wheel
            ax = axes[i, j]
            if i == len(variants) - 1:
                ax.set_xlabel(c.x_label, fontsize=8)
            if j == 0:
                ax.set_ylabel(c.y_label, fontsize=8)
            ax.tick_params(labelsize=7)
            panels.append((ax, v, p, (tau, wheel), m))
    _limit_axis(axes[0, 0], c.x, c.data[c.x], "x")  # shared by every panel
    _limit_axis(axes[0, 0], c.y, c.data[c.y], "y")
    return fig, axes, panels


def _wrapped(xs: np.ndarray, ys: np.ndarray, grid: np.ndarray, period: float | None):
    """For drawing: a periodic x axis whose grid ends at +period/2 gets that column again at
    -period/2 (the same heading), so the map fills -180 .. 180 deg."""
    if period and xs.size > 1 and np.isclose(xs[-1], period / 2) and xs[0] > -period / 2 + 1e-9:
        return np.r_[-period / 2, xs], ys, np.column_stack([grid[:, -1], grid])
    return xs, ys, grid


def _limit_axis(ax: Any, col: str, values: np.ndarray, which: str) -> None:
    """A periodic axis (the heading, deg) spans its period, -180 .. 180; others the grid."""
    period = MAP_AXES.get(col, (col, None))[1]
    lo, hi = float(np.min(values)), float(np.max(values))
    lim = (-period / 2, period / 2) if period else (lo, hi)
    getattr(ax, f"set_{which}lim")(*lim)
    if period:
        getattr(ax, f"set_{which}ticks")(np.linspace(-period / 2, period / 2, 5))


def roa_error_map(c: _MapCase, study: Study, out: Path) -> Path:
    """The final position error (m, log colour) over one case's maps, clipped to the errors
    that mean something: from tol/10 (below: integration noise, one colour) to the study's
    diverged_error (above: diverged, one colour)."""
    from matplotlib.colors import LogNorm

    lo, hi = study.tol / 10, study.diverged_error
    norm, mesh = LogNorm(lo, hi), None
    t_f = study.doc["sweep"]["overrides"]["t_final"]
    title = f"Final position error |e_xy|(t_f), t_final = {t_f:g} s, over the initial state"
    fig, axes, panels = _grid_of_panels(c, title, 3.4)
    for ax, v, p, tau, m in panels:
        err = np.clip(c.data["error_final"][m], lo, hi)
        err = np.where(np.isfinite(err), err, hi)  # a run that left sim.bound: diverged
        xs, ys, grid = _panel(c.data, m, err, c.x, c.y)
        period = MAP_AXES.get(c.x, (c.x, None))[1]
        mesh = ax.pcolormesh(*_wrapped(xs, ys, grid.astype(float), period), norm=norm,
                             cmap="viridis", shading="nearest")  # fmt: skip
        if c.paper is not None:
            mark_paper(ax, *c.paper, "Section V start")
        ax.set_title(f"{_law(v)}, {p}\n{limit_words(*tau)}", fontsize=8.5)
    right = axes[0, -1].get_position().x1
    cax = fig.add_axes((right + 0.25 / fig.get_figwidth(), 0.2, 0.12 / fig.get_figwidth(), 0.6))
    fig.colorbar(
        mesh,
        cax=cax,
        extend="both",
        label=f"final position error |e_xy|(t_f) (m), clipped: below {lo:g} (tol/10) and "
        f"above {hi:g} (diverged_error) one colour",
    )
    if c.paper is not None:  # below the panels (inside one, it hid cells)
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center", fontsize=8,
                   bbox_to_anchor=(0.5, 0.0))  # fmt: skip
    return save(fig, out / f"roa_error_{c.name}.png")


def outcome_classes(labels: np.ndarray) -> list[str]:
    """The classes present, in :data:`OUTCOMES` order first, then any others seen."""
    seen = set(np.asarray(labels).tolist())
    return [o for o in OUTCOMES if o in seen] + sorted(seen - set(OUTCOMES))


def _outcome_color(o: str, i: int) -> str:
    return OUTCOME_COLOR.get(o, f"C{(i + 4) % 10}")


def _draw_edges(
    ax: Any, edges: list, xs: np.ndarray, ys: np.ndarray, period: float | None = None
) -> bool:
    """Each boundary edge as the segment between its two cells (a cell side); True if any.
    On a periodic axis the cells at +period/2 are drawn at -period/2 too (:func:`_wrapped`),
    and so are their edges."""
    from matplotlib.collections import LineCollection

    hx = float(np.min(np.diff(xs))) / 2 if xs.size > 1 else 0.5
    hy = float(np.min(np.diff(ys))) / 2 if ys.size > 1 else 0.5
    segs = []
    for e in edges:
        if e.axis == "x" and e.x_hi < e.x_lo:  # across a periodic axis' wrap: both ends
            segs += [[(x, e.y_lo - hy), (x, e.y_lo + hy)] for x in (e.x_lo + hx, e.x_hi - hx)]
        elif e.axis == "x":
            xm = e.mid[0]  # the cells' midpoint, or the bisected bracket's
            segs.append([(xm, e.y_lo - hy), (xm, e.y_lo + hy)])
        else:
            ym = e.mid[1]
            for x in (
                (e.x_lo, e.x_lo - period)
                if period and np.isclose(e.x_lo, period / 2)
                else (e.x_lo,)
            ):
                segs.append([(x - hx, ym), (x + hx, ym)])
    if segs:
        ax.add_collection(LineCollection(segs, colors="k", linewidths=1.4, zorder=3))
    return bool(segs)


@dataclass
class _Panel:
    """What one ROA panel holds beyond its pixels: boundary and Lyapunov estimate."""

    case: str
    variant: str
    point: str
    limits: tuple[float, float]  # (tau_max N m, wheel_speed_max rad/s)
    classes: list[str]  # the classes on this panel
    edges: list
    lyap: dict[str, Any]  # "W"/"Wc" -> (Level, cells inside (bool), fine grid)
    undetermined: int = 0  # cells whose attractor was not determined by the cap


def roa_outcome_map(
    c: _MapCase, study: Study, out: Path, lyap: dict[tuple, dict[str, Any]]
) -> tuple[Path, list[_Panel]]:
    """The outcome classes over one case's maps, the boundary between classes (cell sides)
    and the Lyapunov estimates (level-set edges on the map's slice) drawn over them."""
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    classes = outcome_classes(c.data["outcome"])
    cmap = ListedColormap([_outcome_color(o, i) for i, o in enumerate(classes)])
    code = {o: i for i, o in enumerate(classes)}
    t_f = study.doc["sweep"]["overrides"]["t_final"]
    title = f"Region of attraction (t_final = {t_f:g} s, tol {study.tol:g})"
    if study.get("basins", False):
        title = (f"Region of attraction: each run classed by its attractor (t_final = {t_f:g} s, "
                 f"extended up to {CAP * t_f:g} s)")  # fmt: skip
    fig, axes, panels = _grid_of_panels(c, title, 3.3)
    period = MAP_AXES.get(c.x, (c.x, None))[1]
    drawn: dict[str, Any] = {}
    info = []
    for ax, v, p, tau, m in panels:
        labels = c.data["outcome"][m]
        xs, ys, grid = _panel(c.data, m, labels, c.x, c.y)
        codes = np.array([[np.nan if g is None else code[g] for g in row] for row in grid])
        ax.pcolormesh(*_wrapped(xs, ys, codes, period), cmap=cmap, vmin=-0.5,
                      vmax=len(classes) - 0.5, shading="nearest")  # fmt: skip
        # a boundary only between different attractors, bisected to BISECT_STEPS halvings
        att = _attractor_labels(c.data, m)
        _, _, agrid = _panel(c.data, m, att, c.x, c.y)
        edges = find_boundaries(xs, ys, agrid, period)
        if edges:
            label_at = _label_at(c, m, study, v, p, tau)
            if label_at is not None:
                edges = bisect_edges(edges, label_at)
        if _draw_edges(ax, edges, xs, ys, period):
            drawn["edge"] = Line2D([], [], color="k", linewidth=1.4, label="class boundary")
        est = lyap.get((c.name, v, p, *tau), {})
        notes = []
        for fname, style in LYAP_STYLE.items():
            if fname not in est:
                continue
            note = _lyap_note(est[fname])
            if note is not None:  # nothing to draw on this slice: said on the panel
                line = f"{LYAP_SHORT[fname]}: {note}"  # wrapped to the panel's width
                notes.append("\n  ".join(textwrap.wrap(line, 58, break_on_hyphens=False)))
                continue
            fx, fy, fz = est[fname]["fine"]
            ax.contour(fx, fy, fz, levels=[est[fname]["level"].c], colors=style["color"],
                       linestyles=style["linestyle"], linewidths=1.6, zorder=4)  # fmt: skip
            drawn[fname] = Line2D([], [], **style, linewidth=1.6, label=LYAP_LABEL[fname])
        if notes:
            ax.text(0.02, 0.03, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                    va="bottom", zorder=6, bbox={"facecolor": "w", "alpha": 0.75, "lw": 0})  # fmt: skip
        if c.paper is not None:
            mark_paper(ax, *c.paper, "Section V start")
            drawn["paper"] = ax.collections[-1]
        frac = float(np.mean(labels == "converged"))
        ax.set_title(f"{_law(v)}, {p}: {frac:.0%} converged\n{limit_words(*tau)}", fontsize=8.5)
        info.append(_Panel(c.name, v, p, tau, [a for a in att if a], edges, est,
                           int(np.sum(labels == "undetermined"))))  # fmt: skip
    handles = [Patch(color=_outcome_color(o, i), label=o) for i, o in enumerate(classes)]
    handles += [drawn[k] for k in ("paper", "edge", *LYAP_STYLE) if k in drawn]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=8,
               bbox_to_anchor=(0.5, 0.0))  # fmt: skip
    return save(fig, out / f"roa_map_{c.name}.png"), info


def _attractor_labels(data: Data, m: np.ndarray) -> list[str | None]:
    """The attractor of each run of ``m`` (:func:`~wmr_sym.studies.boundary.attractor_label`;
    the window class where the table has no ``attractor`` column)."""
    att = data.get("attractor")
    return [attractor_label(o, "" if att is None else str(a))
            for o, a in zip(data["outcome"][m], (att[m] if att is not None else [""] * int(m.sum())),
                            strict=True)]  # fmt: skip


def _label_at(c: _MapCase, m: np.ndarray, study: Study, v: str, p: str, tau: tuple):
    """A function of map points (M, 2) -> the attractor label of a run started there (the
    panel's structure: the batch, then :func:`wmr_sym.studies.basins.settle`); None where
    the map is no affine slice of the initial state or the study does not class by
    attractor."""
    from wmr_sym.run.batch import batch_for
    from wmr_sym.run.sweep import plan
    from wmr_sym.studies.basins import settle

    coef = _affine_fit(c, m)
    if coef is None or not study.get("basins", False):
        return None
    st = next((s for s in study.structures if (s.case, s.variant, s.point, s.tau_max,
               s.wheel_speed_max) == (c.name, v, p, *tau)), None)  # fmt: skip
    if st is None:
        return None
    sc = plan(st.spec).scenario

    def label_at(pts: np.ndarray) -> list[str | None]:
        init = np.column_stack([pts, np.ones(len(pts))]) @ coef  # x0, y0, phi0_deg, v0, omega0
        init[:, 2] = np.radians(init[:, 2])
        res = batch_for(sc).run(initial=init, tol=study.tol)
        ef, xf = res["final_error"], res["final_state"]
        cols = {"run": np.arange(len(pts)), "e_x": ef[:, 0], "e_y": ef[:, 1], "e_phi": ef[:, 2],
                "x_f": xf[:, 0], "y_f": xf[:, 1], "phi_f": xf[:, 2], "v_f": xf[:, 3],
                "omega_f": xf[:, 4], "diverged": res["diverged"], "outcome": res["outcome"]}  # fmt: skip
        got = settle(cols, v, p, tau[0], sc, study.tol)
        return [
            attractor_label(o, a) for o, a in zip(got["outcome"], got["attractor"], strict=True)
        ]

    return label_at


#: the Lyapunov estimates drawn over the maps
LYAP_STYLE = {
    "Wc": {"color": "#1f3fff", "linestyle": "-"},
    "W": {"color": "#ff00ff", "linestyle": ":"},
    "VP": {"color": "#00a0a0", "linestyle": "--"},
}
LYAP_LABEL = {
    "Wc": "certified level set: edge of W + ½zᵀM̄z < c (real loop, the panel's limits)",
    "W": "certified level set: edge of W < c (kinematic loop, z = 0)",
    "VP": "certified ellipsoid: edge of V_P ≤ c_P (fitted to the real loop under the "
    "panel's limits)",
}
LYAP_SHORT = {"Wc": "W + ½zᵀM̄z", "W": "W", "VP": "V_P (fitted)"}


def _lyap_note(est: dict[str, Any]) -> str | None:
    """Why a Lyapunov estimate has no edge on a map's slice (None: it has one)."""
    lv, fine = est["level"], est["fine"]
    if lv.c <= 0:
        return f"nothing certified ({est['cert'].status})"
    if fine is None:
        return "not drawn (the map is no affine slice of the state)"
    lo, hi = float(np.nanmin(fine[2])), float(np.nanmax(fine[2]))
    c = f"certified c = {lv.c:.3g}"
    if lv.c <= lo:
        return f"{c} < min on the map ({lo:.3g}): no cell inside"
    if lv.c >= hi:
        return f"{c}: the whole map inside"
    return None


def _affine_fit(c: _MapCase, m: np.ndarray) -> np.ndarray | None:
    """The initial fields (x0, y0, phi0_deg, v0, omega0) as an affine function of the map's
    axes, fitted on the runs ``m`` (3 x 5 coefficients); None when they are not affine in
    them (the map is then not a slice the estimate can be drawn on)."""
    a = np.column_stack([c.data[c.x][m], c.data[c.y][m], np.ones(int(m.sum()))])
    b = np.column_stack([c.data[k][m] for k in INITIAL_FIELDS])
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    if np.max(np.abs(a @ coef - b)) > 1e-6 * max(1.0, float(np.max(np.abs(b)))):
        return None
    return coef


INITIAL_FIELDS = ("x0", "y0", "phi0_deg", "v0", "omega0")
#: the fitted V_P's independent re-check: pieces of its core (and leaves) re-proven in
#: mpmath.iv per loop (tests/test_certify.py re-proves all of them)
RECHECK_PIECES = 24
FINE = 121  # points per axis of the grid the level-set edges are drawn from


#: the certified levels of each (law, loop, box, samples, seed) this process has proven: a
#: report written again from a changed table (its outcomes, not its loops) reuses them
_LEVELS: dict[tuple, tuple] = {}


def lyapunov_estimates(
    cases: list[_MapCase], study: Study, n: int, seed: int
) -> tuple[dict[tuple, dict[str, Any]], list[list[Any]]]:
    """Per (case, variant, point, tau_max, wheel_speed_max) with a law that has W: each estimate's level
    (:class:`~wmr_sym.studies.lyapunov.ClosedLoopLyapunov`, the box covering every map's
    initial state), which of the map's cells it holds and its function on a fine grid of
    the map; and the CSV rows (the ratio of estimated to simulated converged area)."""
    from wmr_sym.run.sweep import plan
    from wmr_sym.studies.certify import (
        certified_levels,
        equilibria_words,
        fitted_certificate,
        fitted_values,
        recheck,
        recheck_ellipsoid,
    )
    from wmr_sym.studies.lyapunov import LYAPUNOV_LAWS, Box, ClosedLoopLyapunov, initial_state

    scen: dict[tuple, Any] = {}
    for st in study.structures:
        key = (st.case, st.variant, st.point, st.tau_max, st.wheel_speed_max)
        if st.variant in LYAPUNOV_LAWS and key not in scen:
            scen[key] = plan(st.spec).scenario
    states: dict[tuple, np.ndarray] = {}
    for c in cases:
        for (v, p, tau, w), m in groups(c.data, ("variant", "point", *LIMIT_KEYS)):
            if (c.name, v, p, tau, w) in scen:
                sc = scen[(c.name, v, p, tau, w)]
                init = {k: c.data[k][m] for k in INITIAL_FIELDS}
                states[(c.name, v, p, tau, w)] = initial_state(sc, v, _a(sc, p), init)
    if not states:
        return {}, []
    allx = np.abs(np.vstack(list(states.values())))
    box = Box(1.05 * float(np.max(allx[:, :2])), 1.05 * float(np.max(allx[:, 3])),
              1.05 * float(np.max(allx[:, 4])))  # fmt: skip
    levels: dict[tuple, tuple] = {}
    kinematic: dict[tuple, dict[str, Any]] = {}
    out: dict[tuple, dict[str, Any]] = {}
    rows = []
    for c in cases:
        for (v, p, tau, w), m in groups(c.data, ("variant", "point", *LIMIT_KEYS)):
            key = (c.name, v, p, tau, w)
            if key not in states:
                continue
            sc = scen[key]
            same = (v, p, tau, w, tuple(sc.k), tuple(sc.K), tuple(sc.p), sc.robot,
                    sc.reference["v_r"], sc.reference.get("omega_r"))  # fmt: skip
            memo = (same, tuple(box.half_widths), n, seed)  # the same proof: this process's
            if same not in levels and memo in _LEVELS:  # report of the same loops again
                levels[same] = _LEVELS[memo]
            if same not in levels:  # one search per law and loop, shared by the cases
                L = ClosedLoopLyapunov(v, sc, _a(sc, p), tau, w)
                sampled = L.levels(box, n, seed)
                # W's loop is kinematic (z = 0): no torque, the same proof at every limit
                kin = same[:2] + same[4:]
                if kin not in kinematic:
                    kinematic[kin] = certified_levels(L, box.half_widths, {"W": sampled["W"].c})
                certs = {**kinematic[kin],
                         **certified_levels(L, box.half_widths, {"Wc": sampled["Wc"].c})}  # fmt: skip
                checks = {k: recheck(L, ct, 60, seed) for k, ct in certs.items() if ct.c > 0}
                # the fitted function V_P (the real loop's linearization under the limits)
                fit = fitted_certificate(certs["Wc"])
                if fit is not None and fit.c > 0:
                    certs["VP"] = fit
                    checks["VP"] = recheck_ellipsoid(L, fit, RECHECK_PIECES, seed)
                levels[same] = _LEVELS[memo] = (L, sampled, certs, checks)
            L, found, certs, checks = levels[same]
            coef = _affine_fit(c, m)
            val0 = L(states[key])
            conv = _attracted(c.data, m)
            if "VP" in certs:  # V_P's level is its certificate's (no sampled search)
                found = {**found, "VP": found["Wc"]}
                val0 = {**val0, "VP": fitted_values(certs["VP"], states[key])}
            out[key] = {}
            for fname, lv0 in found.items():
                cert = certs[fname]
                # only the certified level is printed: the sampled one is not a proof
                lv = replace(lv0, c=cert.c, limited_by="certified" if cert.c > 0 else "none")
                inside = val0[fname] < lv.c  # (c = 0: nothing, not the cells where f = 0)
                fine = None
                if coef is not None and lv.c > 0:
                    fx = np.linspace(c.data[c.x][m].min(), c.data[c.x][m].max(), FINE)
                    fy = np.linspace(c.data[c.y][m].min(), c.data[c.y][m].max(), FINE)
                    gx, gy = np.meshgrid(fx, fy)
                    pts = np.column_stack([gx.ravel(), gy.ravel(), np.ones(gx.size)]) @ coef
                    init = {k: pts[:, i] for i, k in enumerate(INITIAL_FIELDS)}
                    xf = initial_state(sc, v, _a(sc, p), init)
                    fz = fitted_values(cert, xf) if fname == "VP" else L(xf)[fname]
                    fz = fz.reshape(gx.shape)
                    fine = (fx, fy, fz)
                out[key][fname] = {"level": lv, "inside": inside, "fine": fine, "cert": cert,
                                   "check": checks.get(fname)}  # fmt: skip
                est, sim = float(np.mean(inside)), float(np.mean(conv))
                chk = checks.get(fname) or {}
                rows.append([c.name, v, p, tau, w, fname, cert.c, cert.status, cert.cap,
                             " ".join(f"{x:.4g}" for x in cert.attractor or ()),
                             equilibria_words(cert), cert.boxes,
                             chk.get("checked", 0), chk.get("failed", 0), chk.get("tiles", ""),
                             est, sim, est / sim if sim > 0 else math.nan,
                             int(np.sum(inside & ~conv))])  # fmt: skip
    return out, rows


def _attracted(data: Data, m: np.ndarray) -> np.ndarray:
    """The runs of ``m`` that reach the loop's attractor near e = 0: ``converged``, or an
    ``offset`` within 0.01 (m and rad) of e = 0 (C_c's own e* when omega_r d != 0)."""
    o = data["outcome"][m]
    near = (o == "offset") & (np.nan_to_num(data["offset_m"][m], nan=1.0) < 0.01)
    near &= np.nan_to_num(data["offset_rad"][m], nan=1.0) < 0.01
    return (o == "converged") | near


LYAP_COLUMNS = ["case", "variant", "point", *LIMIT_KEYS, "function", "certified_level",
                "status", "cap", "attractor", "equilibria", "boxes", "rechecked_leaves",
                "recheck_failed", "recheck_tiles", "estimate_fraction", "attracted_fraction",
                "ratio", "inside_not_attracted"]  # fmt: skip


def _a(sc: Any, point: str) -> float:
    """The tracked point's offset ahead of C_c (m): 0 at C_c, the robot's d at the axle."""
    from wmr_sym.model.loader import parameters

    return 0.0 if point == "com" else float(sc.p[list(parameters(sc.robot)).index("d")])


BOUNDARY_COLUMNS = ["case", "variant", "point", *LIMIT_KEYS, "x_axis", "y_axis", *EDGE_COLUMNS]


def _level_words(est: dict[str, Any]) -> str:
    cert, chk = est["cert"], est.get("check")
    if cert.c <= 0:
        return f"none certified: {cert.status}"
    cap = f", cap {cert.cap:.3g}" if math.isfinite(cert.cap) else ""
    if cert.function == "VP" and cert.leaves is None:  # the core alone: Rohn's test
        again = (f"; {chk['checked']} of its pieces re-proven in mpmath.iv, {chk['failed']} "
                 "failed" if chk else "")  # fmt: skip
        return f"{cert.c:.3g} (the ellipsoid's core, Rohn's test{cap}{again})"
    again = (f"; {chk['checked']} leaves re-proven in mpmath.iv, {chk['failed']} failed"
             if chk else "")  # fmt: skip
    return f"{cert.c:.3g} ({cert.boxes} boxes{cap}{again})"


def _equilibria_lines(lyap: dict[tuple, dict[str, Any]], case: str) -> list[str]:
    """One Markdown bullet per distinct list of equilibria of a case's certificates."""
    from wmr_sym.studies.certify import equilibria_words

    seen: dict[str, list[str]] = {}
    for key, est in lyap.items():
        if key[0] != case:
            continue
        for fname, e in est.items():
            words = equilibria_words(e["cert"])
            seen.setdefault(words, []).append(
                f"{_law(key[1])} {key[2]} {limit_words(key[3], key[4])} {fname}"
            )
    return [f"- {w} — {'; '.join(where)}" for w, where in seen.items()]


def roa_report(data: Data, study: Study, out: Path, info: dict[str, Any]) -> tuple[str, list[Path]]:
    """Per case: outcome maps with their boundaries and Lyapunov estimates, final-error
    maps, the fraction of each class per law x point x limit (roa_fractions.csv), the
    boundaries (roa_boundaries.csv) and the estimates (roa_lyapunov.csv)."""
    classes = outcome_classes(data["outcome"])
    rows = roa_fractions(data, classes)
    _write_csv(
        out / "roa_fractions.csv", ["case", "variant", "point", *LIMIT_KEYS, "runs", *classes], rows
    )
    along0, _, phi0 = paper_start()
    cases = _map_cases(data, study)
    n_samples = int(study.get("lyapunov_samples", 20000))
    lyap, lyap_rows = lyapunov_estimates(
        cases, study, n_samples, int(study.doc["sweep"].get("seed", 0))
    )
    _write_csv(out / "roa_lyapunov.csv", LYAP_COLUMNS, lyap_rows)
    body, figures, edge_csv = [], [], []
    for c in cases:
        png, panels = roa_outcome_map(c, study, out, lyap)
        figures += [png, roa_error_map(c, study, out)]
        for pn in panels:
            edge_csv += [[c.name, pn.variant, pn.point, *pn.limits, c.x, c.y, *r]
                         for r in edge_rows(pn.edges)]  # fmt: skip
        lookup = {(r[1], r[2], r[3]): r for r in rows if r[0] == c.name}
        head = ["law", "point", "limits", "runs", *classes]
        table = [[_law(r[1]), r[2], limit_words(r[3], r[4]), r[5], *(f"{x:.1%}" for x in r[6:])]
                 for r in rows if r[0] == c.name]  # fmt: skip
        bnd = [[_law(pn.variant), pn.point, limit_words(*pn.limits),
                describe(pn.edges, pn.classes, _short(c.x), _short(c.y))
                + (f"; {pn.undetermined} cells undetermined by the cap ({CAP} × t_final)"
                   if pn.undetermined else "")]
               for pn in panels]  # fmt: skip
        est = []
        for r in (dict(zip(LYAP_COLUMNS, row, strict=True)) for row in lyap_rows):
            if r["case"] == c.name:
                key = (r["case"], r["variant"], r["point"], r["tau_max"], r["wheel_speed_max"])
                lv = lyap[key][r["function"]]
                est.append([_law(r["variant"]), r["point"],
                            limit_words(r["tau_max"], r["wheel_speed_max"]),
                            r["function"], _level_words(lv),
                            f"{r['estimate_fraction']:.1%}", f"{r['attracted_fraction']:.1%}",
                            r["ratio"], r["inside_not_attracted"]])  # fmt: skip
        n_grid = next(iter(lookup.values()))[5]
        body += [
            f"## Outcome over the initial-error grid: {c.label}",
            "",
            f"{n_grid} initial states per panel: {c.x_label} × {c.y_label} "
            "(the reference starting at the origin along +x; the pose is C_c's).",
            "",
            md_table(head, table),
            "",
            f"![ROA maps](roa_map_{c.name}.png)",
            "",
            "Boundaries between attractors (e = 0, a named e*, a named cycle, divergence; "
            "an undetermined cell is never part of one), each bracket bisected "
            f"{BISECT_STEPS} times by runs at its midpoint: ± half the final bracket, "
            "every edge in `roa_boundaries.csv`. Each row is classed by where it goes, not "
            "by its last 30 % (`wmr_sym.studies.basins`): converged / offset inside the "
            "proven core of a stable equilibrium's Lyapunov ellipsoid, limit_cycle on a "
            "located periodic orbit, diverged, or undetermined after extending the run up "
            f"to {CAP} × t_final:",
            "",
            md_table(["law", "point", "limits", "boundary"], bnd),
            "",
        ]
        if est:
            body += [
                "Certified level sets (`wmr_sym.studies.certify`; `roa_lyapunov.csv`): the "
                "largest level c tried of the function whose sub-level set is proven, by "
                "interval branch and bound over the CasADi graph of the loop, to lie in the "
                "basin of the stable equilibrium x* nearest e = 0 (e = 0 at the axle; C_c's "
                "own e* when d ω_r ≠ 0): every box of the set either has the rate < 0 or lies "
                "in the linearization's Lyapunov ellipsoid, itself proven invariant. c is "
                "capped below the function's value at every other equilibrium found (grid + "
                "Newton; listed in the CSV, e.g. e = (0, 0, π), where W = 2/k_y). A sample of "
                "each proof's boxes is re-proven in a second interval library (mpmath.iv). "
                "W's rate is zero along e_x = φ̃ = 0 (LaSalle's case), so only the part of its "
                "level sets that the ellipsoid covers there is certified: the sets are small. "
                "Where nothing is certified, the table says why; no sampled estimate is "
                "printed. W < c is the kinematic loop's (z = 0: the runs start with "
                "z₀ ≠ 0, so a cell inside it need not converge); W + ½zᵀM̄z < c the real "
                "loop's under the panel's limits. VP: a function fitted to the real loop "
                "under the panel's limits, where a global quadratic W certifies nothing: "
                "V_P = (x − x*)ᵀP(x − x*), P from AᵀP + PA = −I with A the loop's Jacobian at "
                "x* (saturation inactive there), its level c_P proven on the core by Rohn's "
                "test or beyond it by branch and bound, capped below V_P at every other "
                "equilibrium, and re-proven in mpmath.iv; the runs start at rest, z₀ = −V_c(e₀) "
                "≠ 0, so a map cell lies inside only if c_P reaches that far. Beside each, the "
                "share of the map's runs that reach x* (converged, or an offset within 0.01 of "
                "e = 0):",
                "",
                md_table(
                    [
                        "law",
                        "point",
                        "limits",
                        "function",
                        "certified c",
                        "certified (map share)",
                        "reach x* (map share, simulated)",
                        "ratio certified / simulated",
                        "cells inside, not reaching x*",
                    ],
                    est,
                ),  # fmt: skip
                "",
                "Equilibria found in the box (grid + Newton; state (e_x m, e_y m, φ̃ rad) "
                "of the kinematic loop for W, (e, z_v m/s, z_ω rad/s) of the real loop for "
                "W + ½zᵀM̄z; stable: every eigenvalue of the Jacobian in the left half "
                "plane), each list with the panels it holds for:",
                "",
                *_equilibria_lines(lyap, c.name),
                "",
            ]
        body += [f"![final error maps](roa_error_{c.name}.png)", ""]
    _write_csv(out / "roa_boundaries.csv", BOUNDARY_COLUMNS, edge_csv)
    body.insert(0, f"Section V's start is φ̃₀ = {phi0:g}°, C_c {abs(along0):.2f} m behind the "
                "reference (★ on the along-track maps).\n")  # fmt: skip
    return "\n".join(body), figures


def line_boundaries(
    data: Data, m: np.ndarray, axis: str, axis_name: str, extra: np.ndarray | None = None
) -> tuple[list[list[Any]], list[list[Any]]]:
    """Boundaries along one axis (a 1-D grid: the column ``axis`` of the runs ``m``), per law
    x tracked point: Markdown rows (law, point, words) and CSV rows (law, point, axis,
    edges). ``extra``: more runs (a mask) on the same axis, e.g. the nominal plant at 1."""
    md, csv_rows = [], []
    for (v, p), lp in groups(data, ("variant", "point")):
        sel = (m | (np.zeros_like(m) if extra is None else extra)) & lp
        if not (m & lp).any():
            continue
        xs, idx = np.unique(data[axis][sel], return_index=True)
        labels = data["outcome"][sel][idx][None, :]
        edges = find_boundaries(xs, np.zeros(1), labels)
        words = describe(edges, list(labels.ravel()), axis_name, none_words=LINE_WORDS)
        md.append([_law(v), p, words])
        csv_rows += [[v, p, axis, *r] for r in edge_rows(edges)]
    return md, csv_rows


#: a one-start sweep with one class: what that class means there
LINE_WORDS = {"converged": "converges at every value on the grid"}
LINE_BOUNDARY_COLUMNS = ["variant", "point", "swept", *EDGE_COLUMNS]


def _short(col: str) -> str:
    return {"phi_err0_deg": "φ̃₀ (deg)", "e0_along": "along (m)", "e0_lateral": "lateral (m)",
            "v0": "v₀ (m/s)", "omega0": "ω₀ (rad/s)"}.get(col, col)  # fmt: skip


# --------------------------------------------------------------------------------------
# torque
# --------------------------------------------------------------------------------------
def gain_factors(data: Data, m: np.ndarray) -> str:
    """The range of the runs ``m``'s gains as factors of the paper's: ``1/4 … 4``."""
    from wmr_sym.run.sim import prepare

    f = np.concatenate([data[k][m] / v for k, v in prepare("paper").gains.items()])
    if not f.size:
        return "1"

    def word(x: float) -> str:
        return f"{x:.3g}" if x >= 1 else f"1/{1 / x:.3g}"

    return f"{word(float(np.min(f)))} … {word(float(np.max(f)))}"


def _is_paper_gains(data, m) -> np.ndarray:
    from wmr_sym.run.sim import prepare

    g = prepare("paper").gains
    ok = m.copy()
    for k, v in g.items():
        ok &= np.isclose(data[k], v)
    return ok


def torque_report(
    data: Data, study: Study, out: Path, info: dict[str, Any]
) -> tuple[str, list[Path]]:
    """Error (m) and peak torque (N m) against the limit and the gains; the laws table."""
    figures = []
    lim = data["case"] == "limit"
    points = list(dict.fromkeys(data["point"][lim].tolist()))
    variants = list(dict.fromkeys(data["variant"].tolist()))
    fig, axes = figure(
        3,
        len(points),
        "Tracking error and peak torque against the torque limit (paper gains, Section V "
        f"start, t_final {study.doc['sweep']['overrides']['t_final']:g} s)",
        (5.2 * len(points), 9.0),
    )
    what = (
        ("error_final", "final position error |e_xy|(t_f) (m)"),
        ("error_rms", "RMS position error (m)"),
        ("peak_tau", "peak wheel torque (N·m)"),
    )
    curve_rows = []
    for j, p in enumerate(points):
        for v in variants:
            m = lim & (data["point"] == p) & (data["variant"] == v)
            if not m.any():
                continue
            tau, order = data["tau_max"][m], np.argsort(data["tau_max"][m])
            limited = tau[order] > 0
            none = ~limited
            for i, (col, ylabel) in enumerate(what):
                y = data[col][m][order]
                ax = axes[i, j]
                ax.plot(tau[order][limited], y[limited], label=_law(v), **LAW_LINE[v])
                if none.any():  # no limit: drawn at its own peak torque
                    x0 = data["peak_tau"][m][order][none][0]
                    ax.scatter([x0], [y[none][0]], marker="*", color=LAW_COLOR[v],
                               edgecolor="k", **STAR_SIZE[v])  # fmt: skip
                ax.set_xscale("log")
                ax.set_yscale("log" if col != "peak_tau" else "linear")
                ax.set_ylabel(ylabel)
                ax.set_xlabel("torque limit τ_max (N·m); ★ no limit, at its peak torque")
                ax.set_title(f"tracking {POINT_LABEL.get(p, p)}", fontsize=9)
            for t_, ef, er, pk, oc in zip(
                tau[order],
                data["error_final"][m][order],
                data["error_rms"][m][order],
                data["peak_tau"][m][order],
                data["outcome"][m][order],
                strict=True,
            ):
                curve_rows.append([v, p, t_, ef, er, pk, oc])
    # one legend below the panels (inside, it covered the printed law's curve)
    axes[0, 0].scatter([], [], marker="*", s=120, color="w", edgecolor="k",
                       label="no limit, at its own peak torque (law's colour)")  # fmt: skip
    seen: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=len(seen),
               fontsize=8)  # fmt: skip
    p0 = [r for r in curve_rows if r[2] == 0 and r[0] == "kanayama" and r[1] == "com"]
    if p0 and "com" in points:
        axes[2, points.index("com")].annotate(
            f"Section V (Kanayama at C_c, no limit): {p0[0][5]:.1f} N·m at t = 0",
            (p0[0][5], p0[0][5]),
            textcoords="offset points",
            xytext=(-260, -30),
            fontsize=8,
            arrowprops={"arrowstyle": "->"},
        )
    figures.append(save(fig, out / "torque_limit.png"))
    _write_csv(
        out / "torque_limit.csv",
        ["variant", "point", "tau_max", "error_final", "error_rms", "peak_tau", "outcome"],
        curve_rows,
    )
    tau_bnd, tau_csv = line_boundaries(data, lim & (data["tau_max"] > 0), "tau_max", "τ_max (N·m)")
    _write_csv(out / "torque_boundaries.csv", LINE_BOUNDARY_COLUMNS, tau_csv)
    lyap_md = torque_lyapunov(study, out)
    wheel_md, wheel_png = torque_wheel(data, study, out)
    figures += wheel_png
    # gains trade-off
    gm = data["case"] == "gains"
    fig, axes = figure(
        1,
        1,
        "Gains trade-off: peak torque against RMS position error\n"
        f"(paper gains × {{{gain_factors(data, gm)}}}, no limit, Section V start)",
        (7.5, 5.2),
    )
    ax = axes[0, 0]
    gain_rows = []
    for v in variants:
        m = gm & (data["variant"] == v) & (data["outcome"] != "diverged")
        if not m.any():
            continue
        x, y = data["peak_tau"][m], data["error_rms"][m]
        st = LAW_LINE[v]
        hollow = st.get("markerfacecolor") == "none"
        ax.scatter(x, y, s=st["markersize"] ** 2 * 0.5, marker=st["marker"], alpha=0.5,
                   facecolors="none" if hollow else st["color"], edgecolors=st["color"],
                   zorder=st["zorder"], label=f"{_law(v)} ({int(m.sum())} gain sets)")  # fmt: skip
        order = np.argsort(x)
        front = np.minimum.accumulate(y[order])
        keep = np.r_[True, front[1:] < front[:-1]]
        ax.step(x[order][keep], front[keep], where="post", color=st["color"],
                linestyle=st["linestyle"], linewidth=st["linewidth"], zorder=st["zorder"],
                label=f"{_law(v)}: lowest RMS at or below each peak torque")  # fmt: skip
        pg = _is_paper_gains(data, m)
        if pg.any():
            px, py = float(data["peak_tau"][pg][0]), float(data["error_rms"][pg][0])
            ax.scatter([px], [py], marker="*", color=LAW_COLOR[v], edgecolor="k", **STAR_SIZE[v])
            better = int(np.sum((x < px) & (y < py)))
            within = y[x <= float(study.get("limit", 20.0))]
            gain_rows.append(
                [v, px, py, better, int(m.sum()), float(within.min()) if within.size else math.nan]
            )
    ax.scatter([], [], marker="*", s=200, color="w", edgecolor="k", label="paper gains (Section V)")
    ax.axvline(
        float(study.get("limit", 20.0)),
        color="gray",
        linestyle="-.",
        linewidth=0.8,
        label=f"the laws table's torque limit, {study.get('limit', 20.0):g} N·m",
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("peak wheel torque (N·m)")
    ax.set_ylabel("RMS position error over the run (m)")
    # below the axes: inside, it hid the runs and fronts of the lower left
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    figures.append(save(fig, out / "torque_gains.png"))
    # summary
    lim_v = float(study.get("limit", 20.0))
    head = [
        "law",
        "point",
        "τ_max",
        "final |e_xy| (m)",
        "RMS |e_xy| (m)",
        "peak τ (N·m)",
        "outcome",
    ]
    rows = [
        [_law(r[0]), r[1], tau_label(r[2]), r[3], r[4], r[5], r[6]]
        for r in curve_rows
        if r[2] in (0.0, lim_v)
    ]
    taus = sorted({r[2] for r in curve_rows}, key=lambda t: (t == 0, t))
    look = {(r[0], r[1], r[2]): r for r in curve_rows}
    pivot = [
        [_law(v), p, *(look[(v, p, t)][3] if (v, p, t) in look else math.nan for t in taus)]
        for p in points
        for v in variants
    ]
    body = [
        "## Final position error |e_xy|(t_f) (m) against the torque limit τ_max "
        "(paper gains, Section V start)",
        "",
        md_table(["law", "point", *(tau_label(t) for t in taus)], pivot),
        "",
        f"## At the torque limit {lim_v:g} N·m and without one (paper gains, Section V start)",
        "",
        md_table(head, rows),
        "",
        "![error against the torque limit](torque_limit.png)",
        "",
        "## Where the outcome changes along the torque limit",
        "",
        "Between neighbouring limits of the grid (± half their spacing; no limit left out; "
        "every edge in `torque_boundaries.csv`):",
        "",
        md_table(["law", "point", "boundary"], tau_bnd),
        "",
        *wheel_md,
        *lyap_md,
        "## Gains trade-off",
        "",
        md_table(
            [
                "law",
                "paper gains: peak τ (N·m)",
                "paper gains: RMS |e_xy| (m)",
                "gain sets better on both",
                "gain sets (not diverged)",
                f"best RMS |e_xy| with peak τ ≤ {lim_v:g} N·m (m)",
            ],
            [[_law(r[0]), *r[1:]] for r in gain_rows],
        ),
        "",
        "![gains trade-off](torque_gains.png)",
        "",
    ]
    laws = out / "laws.csv"
    if laws.is_file():
        body += laws_markdown(laws, study, info)
    return "\n".join(body), figures


def spaced_ticks(ticks: list[float], ratio: float = 1.1) -> list[float]:
    """The ticks (ascending, > 0) to label on a log axis: each at least ``ratio`` times the
    one labelled before it (the full torque study's 25, 26, 26.5, 27, 28 rad/s overlapped)."""
    named: list[float] = []
    for w in ticks:
        if not named or w >= ratio * named[-1]:
            named.append(w)
    return named


def torque_wheel(data: Data, study: Study, out: Path) -> tuple[list[str], list[Path]]:
    """Case ``wheel``: final and RMS position error against the wheel speed limit (paper
    gains, Section V's start, under the case's torque limit), the no-limit value of each
    law as a horizontal line, the reference's own largest wheel speed marked; where the
    class changes along the limit (``torque_wheel_boundaries.csv``). Markdown lines and
    the figure (none when the study has no such case)."""
    wm = data["case"] == "wheel"
    if not wm.any():
        return [], []
    points = list(dict.fromkeys(data["point"][wm].tolist()))
    variants = list(dict.fromkeys(data["variant"][wm].tolist()))
    taus = sorted(set(data["tau_max"][wm].tolist()))
    need = reference_wheel_speed(study)
    fig, axes = figure(2, len(points), "Tracking error against the wheel speed limit ω_max "
                       f"(paper gains, Section V start, τ_max {', '.join(map(tau_label, taus))})",
                       (5.2 * len(points), 6.8))  # fmt: skip
    what = (("error_final", "final position error |e_xy|(t_f) (m)"),
            ("error_rms", "RMS position error (m)"))  # fmt: skip
    for j, p in enumerate(points):
        for v in variants:
            m = wm & (data["point"] == p) & (data["variant"] == v)
            w = data["wheel_speed_max"][m]
            order = np.argsort(w)
            lim = w[order] > 0
            for i, (col, ylabel) in enumerate(what):
                ax, y = axes[i, j], data[col][m][order]
                ax.plot(w[order][lim], y[lim], label=_law(v), **LAW_LINE[v])
                if (~lim).any():
                    ax.axhline(y[~lim][0], color=LAW_COLOR[v], linestyle=LAW_LINE[v]["linestyle"],
                               linewidth=0.9, alpha=0.7)  # fmt: skip
                ax.set_yscale("log")
                ax.set_ylabel(ylabel)
                ax.set_title(f"tracking {POINT_LABEL.get(p, p)}", fontsize=9)
                ax.set_xlabel("wheel speed limit ω_max (rad/s)")
    ticks = sorted(w for w in set(data["wheel_speed_max"][wm].tolist()) if w > 0)
    named = spaced_ticks(ticks)  # the limits run, labelled where the labels do not overlap
    for ax in axes.flat:
        ax.axvline(need, color="gray", linestyle="--", linewidth=0.9)
        ax.set_xscale("log")
        ax.set_xticks(named, [f"{w:g}" for w in named], minor=False, fontsize=7)
        rest = [w for w in ticks if w not in named]
        ax.set_xticks(rest, [""] * len(rest), minor=True)  # marks without labels
    for ax in axes[0]:  # converged needs every |error| below tol
        ax.axhline(study.tol, color="gray", linestyle=":", linewidth=0.8)
    axes[0, 0].plot(
        [],
        [],
        color="gray",
        linestyle="--",
        label=f"the reference's largest wheel speed, {need:.4g} rad/s",
    )
    axes[0, 0].plot([], [], color="k", linewidth=0.9, label="no wheel limit (law's colour)")
    axes[0, 0].plot([], [], color="gray", linestyle=":", label=f"tol {study.tol:g} m")
    seen: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=3, fontsize=8)
    png = save(fig, out / "torque_wheel.png")  # fmt: skip
    md, rows = line_boundaries(data, wm & (data["wheel_speed_max"] > 0), "wheel_speed_max",
                               "ω_max (rad/s)")  # fmt: skip
    _write_csv(out / "torque_wheel_boundaries.csv", LINE_BOUNDARY_COLUMNS, rows)
    return [
        f"## Where the outcome changes along the wheel speed limit (τ_max "
        f"{', '.join(map(tau_label, taus))}; the reference's outer wheel turns at "
        f"{need:.4g} rad/s)",
        "",
        "Between neighbouring limits of the grid (± half their spacing; no limit left out; "
        "every edge in `torque_wheel_boundaries.csv`):",
        "",
        md_table(["law", "point", "boundary"], md),
        "",
        "![error against the wheel speed limit](torque_wheel.png)",
        "",
    ], [png]


def reference_wheel_speed(study: Study) -> float:
    """The largest wheel speed (rad/s) the paper scenario's reference needs: its (v_r,
    omega_r) through derive's ``wheel_speeds`` of the study's robot."""
    from wmr_sym.loop.controllers.base import generated
    from wmr_sym.run.sim import prepare

    sc = prepare("paper").with_robots(study.robot, study.plant_robot)
    V_r = [float(sc.reference["v_r"]), float(sc.reference.get("omega_r", 0.0))]
    W = generated("wheel_speeds", sc.robot)(V=V_r, p=list(sc.p))["W"]
    return float(np.max(np.abs(np.asarray(W))))


def limits_label(tau: float, wheel: float) -> str:
    """The limits a row ran under: ``20 N·m, 50 rad/s``, or ``none``."""
    parts = [f"{tau:g} N·m"] if tau else []
    parts += [f"{wheel:g} rad/s"] if wheel else []
    return ", ".join(parts) or "none"


def nmpc_timing_line(t: dict[str, Any]) -> str:
    """One sentence of the NMPC's solve times against its sampling period (run.json)."""
    if not t:
        return ""
    at_once = "one at a time" if t.get("at_once") == 1 else f"{t.get('at_once', 2)} at a time"
    return (
        f"NMPC solve times ({t['runs']} runs, {at_once}, {t['wall_s']:.1f} s of wall time): the "
        f"largest median over the runs {t['solve_ms_median']:.1f} ms, p95 "
        f"{t['solve_ms_p95']:.1f} ms, max {t['solve_ms_max']:.1f} ms, against the sampling "
        f"period {t['period_ms']:g} ms: {t['missed']} of {t['solves']} solves took longer "
        "(missed periods; the simulation waits for each solve, a real controller would not). "
        f"Load average {t.get('load_1min', math.nan):.2f} on {t.get('cores', '?')} cores "
        "when they ended: above 1, the runs shared a core with other work."
    )


def torque_lyapunov(study: Study, out: Path) -> list[str]:
    """The level c of W + ½zᵀM̄z (the real loop's Lyapunov estimate) against the torque
    limit (case ``limit``) and against the wheel speed limit (case ``wheel``), per law with
    W and tracked point, the box around Section V's start state; whether that start lies
    inside ({Wc < c}). Markdown lines; the numbers in ``torque_lyapunov.csv``."""
    n, seed = int(study.get("lyapunov_samples", 4000)), int(study.doc["sweep"].get("seed", 0))
    md, rows = [], []
    for case, what in (("limit", "the torque limit"), ("wheel", "the wheel speed limit")):
        head, cells, mine = _lyapunov_line(study, case, n, seed)
        if not cells:
            continue
        rows += mine
        inside = sum(r[-1] for r in mine)
        verdict = ("so the simulation's convergence from it is not certified by this function"
                   if inside == 0 else "where it does, this function certifies the convergence "
                   "from it")  # fmt: skip
        md += [
            f"## Certified level set against {what}",
            "",
            "The certified level c of W + ½zᵀM̄z on the real loop (torque saturated at "
            "τ_max; under a wheel speed limit ω_max, the torque the motors' envelope "
            "applies): its sub-level set proven, by interval branch and bound, to lie in the "
            "basin of the stable equilibrium nearest e = 0, capped below every other "
            "equilibrium found (`wmr_sym.studies.certify`; the equilibria and why a level is "
            "'none' in `torque_lyapunov.csv`). 'none': no level was proven within the "
            "proof's budget; no sampled estimate is printed. Section V's start (robot at "
            f"rest, so z₀ = −V_c(e₀)) lies inside in {inside} of {len(mine)} cases: {verdict}.",
            "",
            md_table(["law", "point", *head, "W + ½zᵀM̄z at the start"], cells),
            "",
        ]
    _write_csv(out / "torque_lyapunov.csv",
               ["case", "variant", "point", "tau_max", "wheel_speed_max", "certified_level",
                "status", "cap", "equilibria", "Wc_start", "start_inside"], rows)  # fmt: skip
    return md


def _lyapunov_line(study: Study, case: str, n: int, seed: int):
    """(column heads, Markdown rows, CSV rows) of :func:`torque_lyapunov` for one case: the
    level of W + ½zᵀM̄z per law x point (rows) at each of the case's limits (columns)."""
    from wmr_sym.run.sweep import plan
    from wmr_sym.studies.certify import certified_levels, equilibria_words
    from wmr_sym.studies.lyapunov import LYAPUNOV_LAWS, Box, ClosedLoopLyapunov, initial_state

    firsts = {}
    for st in study.structures:
        if st.case == case and st.variant in LYAPUNOV_LAWS:
            firsts.setdefault((st.variant, st.point), st)
    limits = sorted({(st.tau_max, st.wheel_speed_max) for st in study.structures
                     if st.case == case}, key=lambda t: (t[1] == 0, t[1], t[0] == 0, t[0]))  # fmt: skip
    md, rows = [], []
    for (v, p), st in firsts.items():
        sc = plan(st.spec).scenario
        a = _a(sc, p)
        init = {k: np.array([float(sc.initial[k])]) for k in INITIAL_FIELDS}
        x0 = initial_state(sc, v, a, init)
        h = np.maximum(1.05 * np.abs(x0[0]), 1.0)
        box = Box(float(max(h[0], h[1])), float(h[3]), float(h[4]))
        cells = []
        for tau, wheel in limits:
            L = ClosedLoopLyapunov(v, sc, a, tau, wheel)
            lv = L.levels(box, n, seed, which=("Wc",))["Wc"]
            cert = certified_levels(L, box.half_widths, {"Wc": lv.c})["Wc"]
            wc0 = float(L(x0)["Wc"][0])
            rows.append([case, v, p, tau, wheel, cert.c, cert.status, cert.cap,
                         equilibria_words(cert), wc0, wc0 < cert.c])  # fmt: skip
            cells.append(f"{cert.c:.3g}" if cert.c > 0 else "none")
        md.append([_law(v), p, *cells, f"{rows[-1][9]:.4g}"])
    none = ", no wheel limit" if case == "wheel" else ""
    head = [f"c, {limit_words(t, w)}" + ("" if w else none) for t, w in limits]
    return head, md, rows


def _control_label(sampling: float, delay: float) -> str:
    """'continuous', or 'digital, h = 20 ms, delay 1' (a sampled controller)."""
    if not sampling > 0:
        return "continuous"
    return f"digital, h = {sampling * 1e3:g} ms, delay {delay:g}"


def laws_markdown(path: Path, study: Study, info: dict[str, Any] | None = None) -> list[str]:
    """The laws x criteria table (``laws.csv``) as Markdown lines."""
    d = read_table(path)
    n = len(d["variant"])
    sampling = d.get("sampling_s", np.zeros(n))
    delay = d.get("delay_periods", np.zeros(n))
    rows = [
        [
            _law(str(v)),
            p,
            _control_label(float(h), float(dl)),
            limits_label(float(t), float(w)),
            "yes" if o == "converged" else "no",
            float(ef),
            float(ep),
            float(pk),
            float(pw),
            float(ts),
            float(cs) * 1e6,
        ]
        for v, p, h, dl, t, w, o, ef, ep, pk, pw, ts, cs in zip(
            d["variant"],
            d["point"],
            sampling,
            delay,
            d["tau_max"],
            d["wheel_speed_max"],
            d["outcome"],
            d["error_final"],
            d["e_phi"],
            d["peak_tau"],
            d["peak_wheel_speed"],
            d["settling_s"],
            d["step_compute_s"],
            strict=True,
        )
    ]
    band = study.settle_band
    tau, wheel = float(study.get("limit", 20.0)), float(study.get("wheel_limit", 0.0))
    limited = (d["tau_max"] == tau) & (d["wheel_speed_max"] == wheel)
    worst = float(np.nanmax(d["peak_wheel_speed"][limited])) if limited.any() else math.nan
    within = (
        f"Under the limits the largest peak wheel speed is {worst:.4g} rad/s "
        f"({'within' if worst <= wheel * (1 + 1e-6) else 'ABOVE'} {wheel:g} rad/s). "
        if wheel and math.isfinite(worst)
        else ""
    )
    timing = nmpc_timing_line((info or {}).get("nmpc", {}))
    return [
        "## Laws × criteria (paper scenario, Section V start, t_final 20 s; every law, the "
        f"NMPC included, under the same limits |τ| ≤ {limits_label(tau, 0.0)} and wheel "
        f"speed |ω_R|, |ω_L| ≤ {limits_label(0.0, wheel)}; the laws also without limits, as "
        "in the paper)",
        "",
        md_table(
            [
                "law",
                "point",
                "control",
                "limits",
                f"converges (tol {study.tol:g})",
                "steady offset |e_xy| (m)",
                "final φ̃ (rad)",
                "peak τ (N·m)",
                "peak wheel speed (rad/s)",
                f"settling time to {band:g} m (s)",
                "compute per step (µs)",
            ],
            rows,
        ),
        "",
        "Control: continuous (the law evaluated at every instant, as in the paper), or "
        "digital: the torque computed from the state sampled every period h and applied "
        "from the next period on (the one-period computational delay), held in between; the "
        "NMPC is digital, and the laws are run digital too with its h and delay, so they "
        "compare on equal terms. Peak wheel speed: max |ω_R|, |ω_L| on the output grid. "
        + within
        + "Compute per "
        "step: one call of the generated control law on CasADi's VM (median); for the NMPC, "
        "its median solve time. Also in `laws.csv` (with the NMPC's solve-time columns). " + timing,
        "",
    ]


# --------------------------------------------------------------------------------------
# mismatch
# --------------------------------------------------------------------------------------
def mismatch_report(
    data: Data, study: Study, out: Path, info: dict[str, Any]
) -> tuple[str, list[Path]]:
    """Final and RMS position error (m) per law, tracked point and plant case."""
    cases = list(dict.fromkeys(data["case"].tolist()))
    labels = {st.case: st.label for st in study.structures}  # "m_c x {0.25 .. 4}", ...
    points = list(dict.fromkeys(data["point"].tolist()))
    laws = _law_keys(data)
    variants = list(dict.fromkeys(laws.tolist()))
    fig, axes = figure(
        2,
        len(points),
        "Model mismatch: the controllers (Table I model) on other plants; the laws "
        f"{_laws_limits(data)}, the NMPC under "
        f"{limits_label(float(study.get('limit', 20.0)), float(study.get('wheel_limit', 0.0)))}",
        (6.5 * len(points), 7.9),
    )
    csv_rows = []
    seen_laws: set[str] = set()  # each law labelled once (digital rows: only some cases)
    for j, p in enumerate(points):
        for k, v in enumerate(variants):
            for c_i, c in enumerate(cases):
                m = (data["case"] == c) & (data["point"] == p) & (laws == v)
                if not m.any():
                    continue
                x = c_i + (k - (len(variants) - 1) / 2) * (0.9 / max(len(variants), 1))
                base = v.partition(", ")[0]
                colour = LAW_COLOR.get(base, "C4")
                digital = base != v  # a law as a digital controller: hollow
                for i, col in enumerate(("error_final", "error_rms")):
                    axes[i, j].scatter(
                        np.full(int(m.sum()), x),
                        data[col][m],
                        s=14,
                        marker=LAW_MARKER.get(base, "o"),
                        facecolors="none" if digital else colour,
                        edgecolors=colour,
                        label=_law(v) if c_i == 0 or v not in seen_laws else None,
                        alpha=0.7,
                    )
                seen_laws.add(v)
                csv_rows.append(
                    [
                        base,
                        "digital" if digital or base == "nmpc" else "continuous",
                        p,
                        c,
                        int(m.sum()),
                        float(np.nanmax(data["error_final"][m])),
                        float(np.nanmedian(data["error_final"][m])),
                        float(np.nanmax(data["error_rms"][m])),
                        int(np.sum(data["outcome"][m] == "converged")),
                        float(data["tau_max"][m][0]),
                    ]
                )
        for i, ylabel in enumerate(
            ("final position error |e_xy|(t_f) (m)", "RMS position error (m)")
        ):
            ax = axes[i, j]
            ax.set_yscale("log" if i == 0 else "linear")  # RMS: the transient, a narrow range
            if i == 0:  # where the class changes: converged needs every |error| below tol
                ax.axhline(study.tol, color="gray", linestyle="--", linewidth=0.8,
                           label=f"tol {study.tol:g} m (converged below, φ̃ too)")  # fmt: skip
            ax.set_xticks(range(len(cases)), [labels.get(c, c) for c in cases], rotation=30,
                          ha="right", fontsize=7)  # fmt: skip
            ax.set_xlabel("plant (case: the parameter of Table I scaled in the plant)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"tracking {POINT_LABEL.get(p, p)}", fontsize=9)
    seen: dict[str, Any] = {}  # one legend below the panels (inside, it hid runs)
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=len(seen),
               fontsize=8)  # fmt: skip
    png = save(fig, out / "mismatch.png")
    _write_csv(
        out / "mismatch_cases.csv",
        [
            "variant",
            "control",
            "point",
            "case",
            "runs",
            "error_final_max",
            "error_final_median",
            "error_rms_max",
            "converged",
            "tau_max",
        ],
        csv_rows,
    )
    head = ["law", "point", *(f"{c}: final / RMS (m)" for c in cases)]
    look = {(r[0] + (", digital" if r[1] == "digital" and r[0] != "nmpc" else ""), r[2], r[3]): r
            for r in csv_rows}  # fmt: skip
    rows = []
    for v in variants:
        for p in points:
            cells = []
            for c in cases:
                r = look.get((v, p, c))
                cells.append("—" if r is None else f"{r[5]:.3g} / {r[7]:.3g}")
            rows.append([_law(v), p, *cells])
    body = [
        "## Final and RMS position error per law and plant (worst run of each case)",
        "",
        "Cases: "
        + "; ".join(
            f"`{c}` {study.doc['case'][c].get('label', c)}" for c in cases if c in study.doc["case"]
        )
        + ". Every law and the NMPC run under the same limits "
        + limits_label(float(study.get("limit", 20.0)), float(study.get("wheel_limit", 0.0)))
        + "; the NMPC rows (when present) are digital, sampled every period with the "
        "one-period computational delay, and beside each NMPC run every law is run digital "
        "too (rows `law, digital`: the same plant, start and limits, the NMPC's period "
        "and delay, a zero-order hold), so that the comparison is on equal terms; the "
        "laws' other rows are continuous"
        + "".join(
            f"; in `{c}` on the plants of its first {n} run(s)"
            for c, n in dict(study.get("nmpc_draws", {})).items()
        )
        + ". "
        + nmpc_timing_line(info.get("nmpc", {})),
        "",
        md_table(head, rows),
        "",
        "![mismatch](mismatch.png)",
        "",
    ]
    body += mismatch_boundaries(data, study, out)
    return "\n".join(body), [png]


def _laws_limits(data: Data) -> str:
    """The limits the laws' rows (not the NMPC's) ran under, in words."""
    laws = data["variant"] != "nmpc"
    pairs = sorted(set(zip(data["tau_max"][laws].tolist(), data["wheel_speed_max"][laws].tolist(),
                           strict=True)))  # fmt: skip
    words = [limits_label(t, w) for t, w in pairs]
    return "without limits" if words == ["none"] else "under " + " / ".join(words)


def mismatch_boundaries(data: Data, study: Study, out: Path) -> list[str]:
    """Where the outcome changes along each one-parameter case's factor (the nominal plant
    at factor 1 included): Markdown lines; the edges in ``mismatch_boundaries.csv``."""
    nominal = data["case"] == "nominal"
    lines, csv_rows = [], []
    for name, case in study.doc["case"].items():
        grid = case.get("mismatch", {})
        if len(grid) != 1 or "values" not in next(iter(grid.values())):
            continue  # only cases that sweep one parameter over a list of factors
        param = next(iter(grid))
        col = f"mismatch_{param}"
        m = (data["case"] == name) & (data["variant"] != "nmpc")
        if not m.any() or col not in data:
            continue
        md, rows = line_boundaries(
            data, m, col, f"{param} factor", nominal & np.isfinite(data[col])
        )
        lines += [
            f"### {case.get('label', name)}",
            "",
            md_table(["law", "point", "boundary"], md),
            "",
        ]
        csv_rows += [[name, *r] for r in rows]
    _write_csv(out / "mismatch_boundaries.csv", ["case", *LINE_BOUNDARY_COLUMNS], csv_rows)
    if not lines:
        return []
    head = ["## Where the outcome changes along each parameter's factor", "",
            "Between neighbouring factors (the nominal plant at 1; ± half their spacing; every "
            "edge in `mismatch_boundaries.csv`):", ""]  # fmt: skip
    return head + lines


REPORTS = {"roa": roa_report, "torque": torque_report, "mismatch": mismatch_report}
