"""The report of a car-like robot's study (:mod:`wmr_sym.studies.car_study`): the class map
(roa) or the error against each parameter's factor (mismatch), and ``summary.md``. Every
number comes from the table and ``run.json``; a level set is called a region of attraction
only when ``run.json`` says branch and bound proved it."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym.model.checks import write_text
from wmr_sym.studies.spec import md_table

#: colours of the classes on the map
COLOURS = {"converged": "#4c9a2a", "offset": "#e0a526", "undetermined": "#9e9e9e",
           "diverged": "#b22222"}  # fmt: skip


def certificate_line(h: dict[str, Any]) -> str:
    """What is proven about one loop's ellipsoid E, in one sentence."""
    c, ext = h["c"], h["e_extent_m"]
    if h["certified"]:
        return (f"certified: dV_P/dt < 0 on {{{100 * 1e-2:g} % c <= V_P <= c}}, c = {c:.3g} "
                f"(|e| <= {ext:.3g} m), proven by branch and bound in {h['boxes']} boxes")  # fmt: skip
    return (
        f"**no certificate**: E = {{V_P <= {c:.3g}}} (|e| <= {ext:.3g} m) is a sampled "
        f"level (every seeded state in it has dV_P/dt < 0), not a proof; {h['why']}"
    )


def _map(cols: dict[str, np.ndarray], info: dict[str, Any], out: Path) -> Path:
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    phi, y0 = np.asarray(cols["phi0_deg"], float), np.asarray(cols["y0"], float)
    cls = np.asarray(cols["outcome"])
    xs, ys = np.unique(-phi), np.unique(y0)  # heading error theta~0 = -phi0 on a +x line
    fig = Figure(figsize=(6.4, 4.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    dx = float(np.min(np.diff(xs))) if xs.size > 1 else 10.0
    dy = float(np.min(np.diff(ys))) if ys.size > 1 else 1.0
    for k in range(cls.size):
        i, j = np.searchsorted(xs, -phi[k]), np.searchsorted(ys, y0[k])
        ax.add_patch(_rect(xs[i] - dx / 2, ys[j] - dy / 2, dx, dy, COLOURS[cls[k]]))
    ax.set_xlim(xs[0] - dx, xs[-1] + dx)
    ax.set_ylim(ys[0] - dy, ys[-1] + dy)
    ax.set_xlabel("initial heading error -phi0 (deg)")
    ax.set_ylabel("initial lateral offset y0 of P (m)")
    h = info["neighbourhoods"]["nominal car"]
    one = len(set(cls.tolist())) == 1
    ax.set_title(
        f"{info['robot_name']} on the {info['path']}: class by attractor"
        + (" (one class takes the whole grid)" if one else "")
        + "\n"
        + ("certified E" if h["certified"] else "no certificate: no region drawn"),
        fontsize=9,
    )
    seen = [c for c in COLOURS if c in set(cls.tolist())]
    ax.legend(handles=[Patch(color=COLOURS[c], label=c) for c in seen], fontsize=7,
              loc="upper right")  # fmt: skip
    path = out / f"{info['study']}_car_map.png"
    fig.savefig(path, dpi=110)
    return path


def _rect(x: float, y: float, w: float, h: float, colour: str):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, fc=colour, ec="white", lw=0.5)


def _mismatch_plot(cols: dict[str, np.ndarray], info: dict[str, Any], out: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    par, fac = np.asarray(cols["parameter"]), np.asarray(cols["factor"], float)
    e = np.abs(np.asarray(cols["final_e"], float))
    for name in dict.fromkeys(p for p in par.tolist() if p):
        m = par == name
        order = np.argsort(fac[m])
        ax.plot(fac[m][order], e[m][order], "o-", label=name)
    ax.set_yscale("log")
    ax.set_xlabel("plant parameter / the law's value")
    ax.set_ylabel("|e| at the end (m)")
    ax.set_title(f"{info['robot_name']}: the law on mismatched plants ({info['path']})",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=7)
    path = out / f"{info['study']}_car.png"
    fig.savefig(path, dpi=110)
    return path


def write_car_report(
    out: Path, cols: dict[str, list], info: dict[str, Any], t_start: float
) -> tuple[Path, list[Path]]:
    """Write the figure and ``summary.md``; returns (summary, figures)."""
    from wmr_sym.run.car import manifest_name

    t0 = time.perf_counter()
    info = {**info, "robot_name": manifest_name(info["robot"])}
    data = {k: np.asarray(v) for k, v in cols.items()}
    name = info["study"]
    lines = [
        f"# Study `{name}`{' (--small)' if info['small'] else ''} on the car-like robot "
        f"`{info['robot_name']}`",
        "",
        f"{info['n_runs']} runs of the rear-wheel feedback law (De Luca, Oriolo, Samson 1998) "
        f"on the posture kinematic model, along the {info['path']}, t_final "
        f"{info['t_final']:g} s (cap {info['cap']:g} s), gains "
        + ", ".join(f"{k} {v:g}" for k, v in info["gains"].items())
        + ".",
        "",
        "Classes by attractor (`wmr_sym.studies.car_study`): the error x = [e, beta, "
        "theta_e] is autonomous on this path; x* is its stable equilibrium nearest e = 0 and "
        "E = {V_P(x - x*) <= c} the linearization's ellipsoid. converged / offset = the "
        "run enters E and stays in it to its end (x* is e = 0 / x* has e* != 0), run on to "
        "the cap if it has not; diverged = the integrator stopped; undetermined = neither "
        "by the cap. E is sampled unless the line below says certified, so converged "
        "means *reached the sampled neighbourhood of x**, and E is no region of attraction.",
        "",
    ]
    rows = []
    for label, h in info["neighbourhoods"].items():
        eig = ", ".join(f"{re:.3g}" + (f"±{abs(im):.3g}i" if im else "") for re, im in
                        h["eigenvalues"] if im >= 0)  # fmt: skip
        others = [q for q in h["equilibria"] if q["x"] != h["x_star"]]
        stable = sum(q["re_max"] < 0 for q in others)
        at = ", ".join(f"{q['x'][0]:.3g}" for q in others if q["re_max"] < 0)
        words = f"{len(others)}" + (
            f" ({stable} stable, at e = {at} m)" if stable else " (none stable)" if others else ""
        )
        rows.append([label, ", ".join(f"{v:.3g}" for v in h["x_star"]), eig, words,
                     certificate_line(h)])  # fmt: skip
    lines += [md_table(["loop", "x* = [e, beta, theta_e]", "eigenvalues (1/s)",
                        "other equilibria", "E"], rows), ""]  # fmt: skip
    counts = []
    for label in dict.fromkeys(data["label"].tolist()):
        m = data["label"] == label
        n = int(m.sum())
        counts.append([label, n, *(f"{int(np.sum(data['outcome'][m] == c))}/{n}"
                                   for c in COLOURS)])  # fmt: skip
    lines += ["Counts on the grid (fixed starts, no sampling: no intervals):", "",
              md_table(["loop", "runs", *COLOURS], counts), ""]  # fmt: skip
    same = np.sum(data["horizon_outcome"] == np.where(data["outcome"] == "converged",
                                                      "converged", "x"))  # fmt: skip
    lines += [
        f"At t_final (the final window, |e|, |theta_e| < {info['tol']:g}), "
        f"{int(same)} of {data['outcome'].size} rows already read converged.",
        "",
    ]
    if name == "roa":
        figures = [_map(data, info, out)]
    else:
        figures = [_mismatch_plot(data, info, out)]
        m = data["parameter"] != ""
        table = [[data["label"][i], data["outcome"][i], f"{data['final_e'][i]:.4g}",
                  f"{data['rms_e'][i]:.4g}"] for i in np.flatnonzero(m)]  # fmt: skip
        lines += [md_table(["plant", "class", "e at the end (m)", "RMS e (m)"], table), ""]
        if info.get("not_varied"):
            lines += [f"Not varied: {', '.join(info['not_varied'])} (the plant's kinematics of "
                      f"`{info['robot_name']}` do not depend on it).", ""]  # fmt: skip
    total = time.perf_counter() - t_start
    lines += [f"Wall time: {total:.1f} s (runs {info['runs_s']:.1f} s, report "
              f"{time.perf_counter() - t0:.1f} s).", "",
              "Files: " + ", ".join(f"`{p}`" for p in
                                    [f"{name}.parquet", *(f.name for f in figures)]), ""]  # fmt: skip
    summary = out / "summary.md"
    write_text(summary, "\n".join(lines))
    return summary, figures


__all__ = ["certificate_line", "write_car_report"]
