"""Figures, CSV tables and summary text of the built-in studies (:mod:`wmr_sym.studies.study`).

One place for the studies' figure style (:func:`figure`, :func:`save`, :data:`LAW_COLOR`,
:data:`OUTCOME_COLOR`, :func:`mark_paper`); one report function per study in
:data:`REPORTS`, each ``(data, study, out_dir, info) -> (markdown, [png paths])`` computing
every number it prints from the table ``data``. Matplotlib's Agg canvas, no display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from wmr_sym.model.checks import atomic_output
from wmr_sym.run.plots import DPI, POINT_LABEL, VARIANT_STYLE
from wmr_sym.studies.spec import OUTCOMES, Study, groups, md_table, read_table, tau_label

Data = dict[str, np.ndarray]  # a study table's columns (wmr_sym.studies.spec.read_table)

LAW_COLOR = {v: s["color"] for v, s in VARIANT_STYLE.items()} | {"nmpc": "C3"}
LAW_MARKER = {"printed": "o", "kanayama": "s", "composite": "^", "nmpc": "D"}
OUTCOME_COLOR = {"converged": "#4daf4a", "offset": "#ffbf00", "limit_cycle": "#984ea3",
                 "slow": "#377eb8", "diverged": "#e41a1c"}  # fmt: skip
PAPER_STYLE = {"marker": "*", "s": 220, "color": "k", "zorder": 5}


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
    names = {"printed": "printed (14)", "kanayama": "Kanayama", "composite": "composite"}
    return {**names, "nmpc": "NMPC"}.get(v, v)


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
def roa_fractions(data: dict[str, np.ndarray]) -> list[list[Any]]:
    """Per (case, variant, point, tau_max): runs and the fraction of each outcome."""
    rows = []
    for (c, v, p, tau), m in groups(data, ("case", "variant", "point", "tau_max")):
        n = int(m.sum())
        fr = [float(np.mean(data["outcome"][m] == o)) for o in OUTCOMES]
        rows.append([c, v, p, tau, n, *fr])
    return rows


def _panel(data, m, values, y: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(phi~0 values, ``y`` column values, grid of ``values``) of the runs ``m`` of a map."""
    xs, ys = np.unique(data["phi_err0_deg"][m]), np.unique(data[y][m])
    grid = np.full((ys.size, xs.size), np.nan)
    ix = np.searchsorted(xs, data["phi_err0_deg"][m])
    iy = np.searchsorted(ys, data[y][m])
    grid[iy, ix] = values
    return xs, ys, grid


def _subset(data: Data, m: np.ndarray) -> Data:
    return {k: v[m] for k, v in data.items()}


@dataclass
class _MapCase:
    """One ROA case: its rows and the map's vertical axis (a study table column)."""

    name: str
    label: str
    data: Data
    y: str  # e0_along or e0_lateral
    y_label: str
    paper: tuple[float, float] | None  # (phi~0 deg, y) of Section V's start, if on this map


def _map_cases(data: Data, study: Study) -> list[_MapCase]:
    along0, lateral0, phi0 = paper_start()
    out = []
    for (name,), m in groups(data, ("case",)):
        case = study.doc["case"].get(name, {})
        y = str(case.get("map_y", "e0_along"))
        paper = (
            (phi0, along0 if y == "e0_along" else lateral0) if case.get("paper_on_map") else None
        )
        label = str(case.get("label", name))
        y_label = {"e0_along": "initial along-track offset (m)"}.get(
            y, "initial lateral offset (m)"
        )
        out.append(_MapCase(name, label, _subset(data, m), y, y_label, paper))
    return out


def _grid_of_panels(c: _MapCase, title: str, width: float):
    """(figure, axes, [(ax, variant, point, tau_max, rows)]): one panel per law (rows) x
    point and torque limit (columns), axes labelled."""
    variants = list(dict.fromkeys(c.data["variant"].tolist()))
    cols = list(
        dict.fromkeys(zip(c.data["point"].tolist(), c.data["tau_max"].tolist(), strict=True))
    )
    size = (width * len(cols), 2.9 * len(variants) + 0.6)
    fig, axes = figure(len(variants), len(cols), f"{title}: {c.label}", size)
    panels = []
    for i, v in enumerate(variants):
        for j, (p, tau) in enumerate(cols):
            m = (c.data["variant"] == v) & (c.data["point"] == p) & (c.data["tau_max"] == tau)
            ax = axes[i, j]
            ax.set_xlabel("initial heading error φ̃₀ (deg)")
            ax.set_ylabel(c.y_label)
            panels.append((ax, v, p, tau, m))
    return fig, axes, panels


def roa_error_map(c: _MapCase, out: Path) -> Path:
    """The final position error (m, log colour) over one case's maps."""
    from matplotlib.colors import LogNorm

    norm, mesh = LogNorm(1e-12, 10.0), None
    title = "Final position error |e_xy|(t_f) over the initial error"
    fig, axes, panels = _grid_of_panels(c, title, 3.4)
    for ax, v, p, tau, m in panels:
        err = np.clip(c.data["error_final"][m], 1e-12, 10.0)
        xs, ys, grid = _panel(c.data, m, err, c.y)
        mesh = ax.pcolormesh(xs, ys, grid, norm=norm, cmap="viridis", shading="nearest")
        if c.paper is not None:
            mark_paper(ax, *c.paper, "Section V start")
        ax.set_title(f"{_law(v)}, {p}, τ_max {tau_label(tau)}", fontsize=9)
    fig.colorbar(mesh, ax=axes, label="final position error |e_xy|(t_f) (m)", shrink=0.6)
    if c.paper is not None:
        axes[0, 0].legend(fontsize=7, loc="upper right")
    return save(fig, out / f"roa_error_{c.name}.png")


def roa_outcome_map(c: _MapCase, study: Study, out: Path) -> Path:
    """The outcome classes over one case's maps, with the boundaries drawn."""
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cmap = ListedColormap([OUTCOME_COLOR[o] for o in OUTCOMES])
    code = {o: i for i, o in enumerate(OUTCOMES)}
    t_f = study.doc["sweep"]["overrides"]["t_final"]
    title = f"Region of attraction (t_final = {t_f:g} s, tol {study.tol:g})"
    fig, axes, panels = _grid_of_panels(c, title, 3.3)
    for ax, v, p, tau, m in panels:
        xs, ys, grid = _panel(c.data, m, [code[o] for o in c.data["outcome"][m]], c.y)
        ax.pcolormesh(xs, ys, grid, cmap=cmap, vmin=-0.5, vmax=len(OUTCOMES) - 0.5,
                      shading="nearest")  # fmt: skip
        bounded = grid < code["diverged"]
        for inside, style in ((grid == code["converged"], "-"), (bounded, "--")):
            if xs.size > 1 and ys.size > 1 and inside.any() and (~inside).any():
                ax.contour(xs, ys, inside.astype(float), levels=[0.5], colors="k",
                           linewidths=1.2, linestyles=style)  # fmt: skip
        if c.paper is not None:
            mark_paper(ax, *c.paper, "Section V start")
        frac = float(np.mean(c.data["outcome"][m] == "converged"))
        ax.set_title(f"{_law(v)}, {p}, τ_max {tau_label(tau)}: {frac:.0%} conv.", fontsize=9)
    handles = [Patch(color=OUTCOME_COLOR[o], label=o) for o in OUTCOMES]
    if c.paper is not None:
        handles.append(axes[0, 0].collections[-1])
    handles.append(Line2D([], [], color="k", label="converged boundary"))
    handles.append(Line2D([], [], color="k", linestyle="--", label="diverged boundary"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               bbox_to_anchor=(0.5, -0.01))  # fmt: skip
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))
    return save(fig, out / f"roa_map_{c.name}.png")


def roa_report(data: Data, study: Study, out: Path, info: dict[str, Any]) -> tuple[str, list[Path]]:
    """Per case: outcome and final-error maps, the fraction converged per law x point x
    limit (all in roa_fractions.csv) and the steady offset."""
    rows = roa_fractions(data)
    _write_csv(
        out / "roa_fractions.csv", ["case", "variant", "point", "tau_max", "runs", *OUTCOMES], rows
    )
    along0, _, phi0 = paper_start()
    body, figures = [], []
    for c in _map_cases(data, study):
        figures += [roa_outcome_map(c, study, out), roa_error_map(c, out)]
        taus = sorted(set(c.data["tau_max"].tolist()))
        lookup = {(r[1], r[2], r[3]): r for r in rows if r[0] == c.name}
        head = ["law", "point", *(f"converged, τ_max {tau_label(t)}" for t in taus)]
        head += [f"{' / '.join(OUTCOMES[1:])}, τ_max {tau_label(t)}" for t in taus]
        table = []
        for v in dict.fromkeys(c.data["variant"].tolist()):
            for p in dict.fromkeys(c.data["point"].tolist()):
                r = [lookup[(v, p, t)] for t in taus]
                table.append(
                    [_law(v), p, *(f"{x[5]:.1%}" for x in r)]
                    + [" / ".join(f"{f:.1%}" for f in x[6 : 5 + len(OUTCOMES)]) for x in r]
                )
        offsets = [
            [_law(v), p, tau_label(tau), float(np.median(c.data["error_final"][m])),
             float(np.max(c.data["error_final"][m]))]
            for (v, p, tau), m in groups(c.data, ("variant", "point", "tau_max"))
        ]  # fmt: skip
        n_grid = next(iter(lookup.values()))[4]
        body += [
            f"## Fraction of the initial-error grid that converges: {c.label}",
            "",
            f"{n_grid} initial errors per panel: φ̃₀ ∈ (−180°, 180°] × {c.y_label[8:-4]} of "
            "C_c from the reference's start (the reference starting at the origin along +x).",
            "",
            md_table(head, table),
            "",
            f"![ROA maps](roa_map_{c.name}.png)",
            "",
            f"Final position error over the grid (the steady offset), {c.label}:",
            "",
            md_table(
                ["law", "point", "τ_max", "median |e_xy|(t_f) (m)", "max |e_xy|(t_f) (m)"],
                offsets,
            ),
            "",
            f"![final error maps](roa_error_{c.name}.png)",
            "",
        ]
    body.insert(0, f"Section V's start is φ̃₀ = {phi0:g}°, C_c {abs(along0):.2f} m behind the "
                "reference (★ on the along-track maps).\n")  # fmt: skip
    return "\n".join(body), figures


# --------------------------------------------------------------------------------------
# torque
# --------------------------------------------------------------------------------------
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
        "Tracking error and peak torque against the torque limit (paper gains)",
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
                ax.plot(
                    tau[order][limited],
                    y[limited],
                    marker=LAW_MARKER[v],
                    color=LAW_COLOR[v],
                    label=_law(v),
                )
                if none.any():  # no limit: drawn at its own peak torque (the paper's point)
                    x0 = data["peak_tau"][m][order][none][0]
                    ax.scatter(
                        [x0],
                        [y[none][0]],
                        marker="*",
                        s=160,
                        color=LAW_COLOR[v],
                        edgecolor="k",
                        zorder=5,
                    )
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
    for ax in axes.flat:
        ax.scatter([], [], marker="*", s=120, color="w", edgecolor="k",
                   label="no limit (Kanayama at C_c: Section V)")  # fmt: skip
        ax.legend(fontsize=7)
    p0 = [r for r in curve_rows if r[2] == 0 and r[0] == "kanayama" and r[1] == "com"]
    if p0:
        axes[2, 0].annotate(
            f"paper: {p0[0][5]:.1f} N·m at t = 0",
            (p0[0][5], p0[0][5]),
            textcoords="offset points",
            xytext=(-120, -10),
            fontsize=8,
            arrowprops={"arrowstyle": "->"},
        )
    figures.append(save(fig, out / "torque_limit.png"))
    _write_csv(
        out / "torque_limit.csv",
        ["variant", "point", "tau_max", "error_final", "error_rms", "peak_tau", "outcome"],
        curve_rows,
    )
    # gains trade-off
    gm = data["case"] == "gains"
    fig, axes = figure(
        1,
        1,
        "Gains trade-off: peak torque against RMS position error "
        "(paper gains × {1/4 … 4}, no limit)",
        (7.5, 5.2),
    )
    ax = axes[0, 0]
    gain_rows = []
    for v in variants:
        m = gm & (data["variant"] == v) & (data["outcome"] != "diverged")
        if not m.any():
            continue
        x, y = data["peak_tau"][m], data["error_rms"][m]
        ax.scatter(
            x, y, s=8, alpha=0.35, color=LAW_COLOR[v], label=f"{_law(v)} ({int(m.sum())} gain sets)"
        )
        order = np.argsort(x)
        front = np.minimum.accumulate(y[order])
        keep = np.r_[True, front[1:] < front[:-1]]
        ax.step(x[order][keep], front[keep], where="post", color=LAW_COLOR[v], linewidth=1.5)
        pg = _is_paper_gains(data, m)
        if pg.any():
            px, py = float(data["peak_tau"][pg][0]), float(data["error_rms"][pg][0])
            ax.scatter([px], [py], marker="*", s=260, color=LAW_COLOR[v], edgecolor="k", zorder=6)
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
        label=f"{study.get('limit', 20.0):g} N·m",
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("peak wheel torque (N·m)")
    ax.set_ylabel("RMS position error over the run (m)")
    ax.legend(fontsize=8)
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
        body += laws_markdown(laws, study)
    return "\n".join(body), figures


def laws_markdown(path: Path, study: Study) -> list[str]:
    """The laws x criteria table (``laws.csv``) as Markdown lines."""
    d = read_table(path)
    rows = [
        [
            _law(str(v)),
            p,
            tau_label(float(t)),
            "yes" if o == "converged" else "no",
            float(ef),
            float(ep),
            float(pk),
            float(ts),
            float(cs) * 1e6,
        ]
        for v, p, t, o, ef, ep, pk, ts, cs in zip(
            d["variant"],
            d["point"],
            d["tau_max"],
            d["outcome"],
            d["error_final"],
            d["e_phi"],
            d["peak_tau"],
            d["settling_s"],
            d["step_compute_s"],
            strict=True,
        )
    ]
    band = float(study.get("settle_band", 0.01))
    return [
        "## Laws × criteria (paper scenario, Section V start, t_final 20 s)",
        "",
        md_table(
            [
                "law",
                "point",
                "τ_max",
                f"converges (tol {study.tol:g})",
                "steady offset |e_xy| (m)",
                "final φ̃ (rad)",
                "peak τ (N·m)",
                f"settling time to {band:g} m (s)",
                "compute per step (µs)",
            ],
            rows,
        ),
        "",
        "Compute per step: one call of the generated control law on CasADi's VM (median); "
        "for the NMPC, its median solve time. Also in `laws.csv`.",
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
    points = list(dict.fromkeys(data["point"].tolist()))
    variants = list(dict.fromkeys(data["variant"].tolist()))
    fig, axes = figure(
        2,
        len(points),
        "Model mismatch: the controller (Table I model) on other plants",
        (6.5 * len(points), 7.5),
    )
    csv_rows = []
    for j, p in enumerate(points):
        for k, v in enumerate(variants):
            for c_i, c in enumerate(cases):
                m = (data["case"] == c) & (data["point"] == p) & (data["variant"] == v)
                if not m.any():
                    continue
                x = c_i + (k - (len(variants) - 1) / 2) * 0.18
                for i, col in enumerate(("error_final", "error_rms")):
                    axes[i, j].scatter(
                        np.full(int(m.sum()), x),
                        data[col][m],
                        s=14,
                        marker=LAW_MARKER.get(v, "o"),
                        color=LAW_COLOR.get(v, "C4"),
                        label=_law(v) if c_i == 0 else None,
                        alpha=0.7,
                    )
                csv_rows.append(
                    [
                        v,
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
            ax.set_xticks(range(len(cases)), cases, rotation=45, ha="right", fontsize=8)
            ax.set_xlabel("plant (case)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"tracking {POINT_LABEL.get(p, p)}", fontsize=9)
            ax.legend(fontsize=8)
    png = save(fig, out / "mismatch.png")
    _write_csv(
        out / "mismatch_cases.csv",
        [
            "variant",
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
    look = {(r[0], r[1], r[2]): r for r in csv_rows}
    rows = []
    for v in variants:
        for p in points:
            cells = []
            for c in cases:
                r = look.get((v, p, c))
                cells.append("—" if r is None else f"{r[4]:.3g} / {r[6]:.3g}")
            rows.append([_law(v), p, *cells])
    body = [
        "## Final and RMS position error per law and plant (worst run of each case)",
        "",
        "Cases: "
        + "; ".join(
            f"`{c}` {study.doc['case'][c].get('label', c)}" for c in cases if c in study.doc["case"]
        )
        + ". The NMPC rows (when present) run with its torque limit "
        f"{study.get('limit', 20.0):g} N·m.",
        "",
        md_table(head, rows),
        "",
        "![mismatch](mismatch.png)",
        "",
    ]
    return "\n".join(body), [png]


REPORTS = {"roa": roa_report, "torque": torque_report, "mismatch": mismatch_report}
