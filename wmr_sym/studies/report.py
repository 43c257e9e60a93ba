"""A study's report: reads ``NAME.parquet`` and ``run.json`` back and writes the figures
(:mod:`wmr_sym.studies.figures`), CSV tables and ``summary.md``; every number in it is
computed from the files."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from wmr_sym.model.checks import write_text
from wmr_sym.run.outcome import (
    DECAY_DROP,
    N_SUBWINDOWS,
    OUTCOMES,
    WINDOW_FRACTION,
    mean_ci,
    wilson,
)
from wmr_sym.studies.figures import REPORTS
from wmr_sym.studies.spec import groups, load_study, read_table


def _checked_line(data: dict[str, np.ndarray]) -> str:
    """How many runs the batch flagged (diverged or over its error tolerance) were re-run by
    CVODES, and how many of its divergences that overturned."""
    checked = data["checked"]
    was = checked & (data["batch_outcome"] == "diverged")
    kept = was & (data["outcome"] == "diverged")
    return (
        f"Checked with CVODES (adaptive step): {int(checked.sum())} runs the batch flagged "
        f"diverged or over its error tolerance; {int(was.sum())} batch divergences, of which "
        f"{int(kept.sum())} confirmed and {int(was.sum() - kept.sum())} overturned."
    )


_CVODES_METRICS = (  # (label, batch columns, cvodes columns): largest relative difference
    ("final position error", ("e_x", "e_y"), ("cvodes_e_x", "cvodes_e_y")),
    ("RMS error", ("rms_e_x", "rms_e_y", "rms_e_phi"),
     ("cvodes_rms_e_x", "cvodes_rms_e_y", "cvodes_rms_e_phi")),
    ("peak torque", ("peak_tau_r", "peak_tau_l"), ("cvodes_peak_tau_r", "cvodes_peak_tau_l")),
    ("settling time", ("settling_s",), ("cvodes_settling_s",)),
)  # fmt: skip


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| / max(|b|, 1e-3) per row (the largest over columns), NaN-free rows only."""
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.abs(a - b) / np.maximum(np.abs(b), 1e-3)
    return d


def _cvodes_lines(data: dict[str, np.ndarray]) -> list[str]:
    """The random share of rows re-run by CVODES at 1e-10: the largest disagreement of each
    metric (relative to CVODES's value, floored at 1e-3), overall and in saturated rows
    (tau_max > 0 and the peak torque at the limit), and the outcome agreement."""
    if "cvodes_outcome" not in data:
        return []
    picked = data["cvodes_outcome"] != ""
    n = int(picked.sum())
    if n == 0:
        return []
    sat = picked & (data["tau_max"] > 0) & (data["peak_tau"] >= data["tau_max"] * (1 - 1e-9))
    rows = []
    for label, ours, theirs in _CVODES_METRICS:
        d = np.column_stack([_rel(data[a], data[b]) for a, b in zip(ours, theirs, strict=True)])
        both = np.isfinite(d) | (np.isnan(np.column_stack([data[a] for a in ours]))
                                 & np.isnan(np.column_stack([data[b] for b in theirs])))  # fmt: skip
        worst = np.where(both, np.nan_to_num(d, nan=0.0), np.inf).max(axis=1)
        rows.append([label, _max(worst[picked]), _max(worst[sat])])
    agree = int(np.sum(data["cvodes_outcome"][picked] == data["outcome"][picked]))
    from wmr_sym.studies.spec import md_table

    return [
        f"Re-run by CVODES at abstol = reltol = 1e-10: {n} rows drawn at random "
        f"({int(sat.sum())} saturated: tau_max > 0 and the limit reached). Largest "
        "disagreement with the batch, |batch - CVODES| / max(|CVODES|, 1e-3) (inf: one "
        "of them NaN):",
        "",
        md_table(["metric", "all re-run rows", "saturated rows"], rows),
        "",
        f"Outcome: the same class in {agree} of {n} rows "
        f"(95 % Wilson interval {_interval(agree, n)}).",
        "",
    ]


def _max(v: np.ndarray) -> float:
    return float(np.max(v)) if v.size else float("nan")


def _interval(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"[{lo:.3f}, {hi:.3f}]"


def fraction_cell(k: int, n: int, sampled: bool) -> str:
    """One outcome's cell of the fractions table: ``k/n (fraction)``; for a Monte-Carlo
    sweep (``sampled``: random draws) also its 95 % Wilson score interval, zero and full
    counts included (0/48 -> [0.000, 0.074]). A fixed grid measures no sampling
    uncertainty, so it gets no interval."""
    cell = f"{k}/{n} ({k / n:.3f})"
    return f"{cell} {_interval(k, n)}" if sampled else cell


def _fraction_lines(data: dict[str, np.ndarray], study) -> list[str]:
    """The outcome counts and fractions of every sweep with more than one run, with a 95 %
    Wilson interval only where the runs are random draws (Monte-Carlo sweeps: runs > 1
    draws per grid point), and those sweeps' final and RMS errors and peak torque as mean
    ± 95 % CI."""
    from wmr_sym.studies.spec import md_table

    keys: tuple[str, ...] = ("case", "variant", "point", "tau_max", "wheel_speed_max")
    if "control" in data:  # a law run continuous and digital: two sweeps, not one
        keys = ("case", "variant", "control", "point", "tau_max", "wheel_speed_max")
    grid, sampled, mc = [], [], []
    draws = {st.case: st.spec.runs for st in study.structures}
    for combo, m in groups(data, keys):
        n = int(m.sum())
        if n <= 1:
            continue
        random = draws.get(combo[0], 1) > 1
        cells = [fraction_cell(int(np.sum(data["outcome"][m] == o)), n, random) for o in OUTCOMES]
        (sampled if random else grid).append([*combo, n, *cells])
        if random:
            mc.append([*combo, n] + [
                "{:.4g} ± {:.2g}".format(*mean_ci(data[c][m]))
                for c in ("error_final", "error_rms", "peak_tau")
            ])  # fmt: skip
    out = []
    if grid:
        out += ["Outcome counts and fractions of the sweeps on fixed grids (every grid point "
                "run once: no sampling, so no interval):", "",
                md_table([*keys, "runs", *OUTCOMES], grid), ""]  # fmt: skip
    if sampled:
        out += ["Outcome fractions of the Monte-Carlo sweeps (random draws), with 95 % Wilson "
                "score intervals (zero and full counts too):", "",
                md_table([*keys, "runs", *OUTCOMES], sampled), ""]  # fmt: skip
    if mc:
        out += ["Monte-Carlo sweeps: mean ± half-width of the 95 % confidence interval "
                "(Student's t):", "",
                md_table([*keys, "runs", "final position error (m)", "RMS position error (m)",
                          "peak torque (N m)"], mc), ""]  # fmt: skip
    return out


def write_report(out_dir: str | Path, t_start: float | None = None) -> tuple[Path, list[Path]]:
    """Read ``NAME.parquet`` and ``run.json`` in ``out_dir``; write the figures, CSV tables
    and ``summary.md``. Every number of the summary comes from the files."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    info = json.loads((out / "run.json").read_text())
    name = info["study"]
    study = load_study(name, bool(info["small"]))
    data = read_table(out / f"{name}.parquet")
    body, figures = REPORTS[name](data, study, out, info)
    report_s = time.perf_counter() - t0
    total = (time.perf_counter() - t_start) if t_start is not None else info["runs_s"] + report_s
    head = [
        f"# Study `{name}`{' (--small)' if info['small'] else ''}: {study.title}",
        "",
        f"{info['n_runs']} runs in {info['n_sweeps']} sweeps on {info['scheduler']} "
        f"({info['cores']} cores). Outcomes from the trajectory's final window (the last "
        f"{WINDOW_FRACTION:.0%} of the run, {N_SUBWINDOWS} sub-windows; "
        "`wmr_sym.run.outcome`): converged = every |e| < "
        f"{info['tol']:g} (m, m, rad) over the last sub-window; slow = the envelope of e "
        f"still falls by {DECAY_DROP:.0%} or more over the window (decay_rate, "
        "time_constant); limit_cycle = not decaying and oscillating by tol or more "
        "(amplitude_m, amplitude_rad); offset = not decaying, nearly constant at e* != 0 "
        f"(offset_m, offset_rad); diverged = sim.bound hit or final position error > "
        f"{info['diverged_error']:g} m.",
        "",
        _checked_line(data),
        "",
        *_cvodes_lines(data),
        *_fraction_lines(data, study),
        f"Wall time: {total:.1f} s (runs {info['runs_s']:.1f} s"
        + (f", single simulations {info['laws_s']:.1f} s" if info.get("laws_s") else "")
        + f", report {report_s:.1f} s).",
        "",
    ]
    files = [f"{name}.parquet", *(p.name for p in figures)]
    files += sorted(p.name for p in out.glob("*.csv"))
    tail = ["", "Files: " + ", ".join(f"`{f}`" for f in dict.fromkeys(files)), ""]
    summary = out / "summary.md"
    write_text(summary, "\n".join(head) + body + "\n".join(tail))  # atomic
    return summary, figures
