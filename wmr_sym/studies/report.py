"""A study's report: reads ``NAME.parquet`` and ``run.json`` back and writes the figures
(:mod:`wmr_sym.studies.figures`), CSV tables and ``summary.md``; every number in it is
computed from the files."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from wmr_sym.model.checks import write_text
from wmr_sym.studies.figures import REPORTS
from wmr_sym.studies.spec import load_study, read_table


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
        f"({info['cores']} cores); converged = every |final error| < {info['tol']:g} "
        f"(m, m, rad), diverged = sim.bound hit or final position error > "
        f"{info['diverged_error']:g} m, else offset.",
        "",
        _checked_line(data),
        "",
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
