"""Intervals only where there is sampling (issue 29): a study's summary gives Wilson
intervals on Monte-Carlo draws only, zero and full counts included; fixed grids get
counts and fractions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from wmr_sym.run.outcome import OUTCOMES
from wmr_sym.studies.report import _fraction_lines, fraction_cell


def test_zero_and_full_counts_get_their_bounds_on_draws():
    assert fraction_cell(0, 48, True) == "0/48 (0.000) [0.000, 0.074]"
    assert fraction_cell(48, 48, True) == "48/48 (1.000) [0.926, 1.000]"
    assert fraction_cell(3, 10, True).startswith("3/10 (0.300) [0.108, 0.603]")
    assert fraction_cell(0, 48, False) == "0/48 (0.000)"  # a grid: no interval


def test_grids_get_counts_and_draws_get_intervals():
    rng = np.random.default_rng(3)
    n_grid, n_mc = 4, 48
    outcome = np.array(["converged"] * 3 + ["offset"] + list(rng.choice(["converged"], n_mc)))
    data = {
        "case": np.array(["d"] * n_grid + ["random"] * n_mc, dtype=object),
        "variant": np.full(n_grid + n_mc, "kanayama", dtype=object),
        "point": np.full(n_grid + n_mc, "axle", dtype=object),
        "tau_max": np.zeros(n_grid + n_mc),
        "wheel_speed_max": np.zeros(n_grid + n_mc),
        "outcome": outcome.astype(object),
        **{k: rng.random(n_grid + n_mc) for k in ("error_final", "error_rms", "peak_tau")},
    }
    study = SimpleNamespace(structures=[
        SimpleNamespace(case="d", spec=SimpleNamespace(runs=1)),
        SimpleNamespace(case="random", spec=SimpleNamespace(runs=n_mc)),
    ])  # fmt: skip
    md = "\n".join(_fraction_lines(data, study))
    grid_part, mc_part = md.split("Monte-Carlo sweeps (random draws)", 1)
    assert "| d |" in grid_part and "3/4 (0.750)" in grid_part and "[" not in grid_part
    i = list(OUTCOMES).index("offset")
    row = next(ln for ln in mc_part.splitlines() if ln.startswith("| random |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[6 + i] == "0/48 (0.000) [0.000, 0.074]"  # zero count: its upper bound
    assert cells[6 + list(OUTCOMES).index("converged")] == "48/48 (1.000) [0.926, 1.000]"
