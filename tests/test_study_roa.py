"""The built-in ``roa`` study (issue 12) end to end: `wmr-sym study roa --small`, its
table, summary, boundaries and Lyapunov tables, re-runs from the table and on Dask.

Split from tests/test_study.py for CI's wall time: with ``--dist loadfile`` a file runs on
one worker, and the three --small studies in one file (roa ~106 s, torque ~60 s, mismatch
~44 s on a quiet machine) made it the longest file of the suite. Each study is run once
per session (``small_runs``, tests/conftest.py) and read by one file only: roa here,
torque and mismatch in tests/test_study.py."""

from __future__ import annotations

import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from study_helpers import check_small_study, needs_cc
from study_helpers import law as _law
from study_helpers import rows as _rows

from wmr_sym.app.cli import main
from wmr_sym.run.outcome import OUTCOME_COLUMNS, OUTCOMES
from wmr_sym.studies.boundary import attractor_label
from wmr_sym.studies.report import write_report
from wmr_sym.studies.spec import STUDY_NAMES, load_study, read_table


@needs_cc
def test_small_roa_writes_table_figures_summary(small_runs):
    assert "roa" in STUDY_NAMES
    check_small_study(small_runs, "roa")


@needs_cc
def test_roa_rows_rerun_from_their_json(small_runs):
    """Three seeded rows of the roa table re-run from their ``rerun`` column alone give the
    row's metrics and outcome; every row carries the outcome's quantities (NaN where its
    class reports none) and at least one row its CVODES re-run."""
    from wmr_sym.studies.study import rerun

    data = read_table(small_runs("roa") / "roa.parquet")
    n = len(data["run"])
    for i in np.random.default_rng(3).choice(n, size=3, replace=False):
        res = rerun(data["rerun"][i])
        e = res.final_error()
        # within the row's own final-state estimate (the study's accuracy is 1e-4): the
        # position error moves by at most sqrt(2) of it, plus |e| times its heading's share
        bound = 1e-7 + 2 * data["final_error_estimate"][i]
        assert np.hypot(e[0], e[1]) == pytest.approx(data["error_final"][i], rel=1e-4, abs=bound)
        rms = res.rms_error()
        assert np.hypot(rms[0], rms[1]) == pytest.approx(data["error_rms"][i], rel=1e-4)
        assert res.peak_torque().max() == pytest.approx(data["peak_tau"][i], rel=5e-3)
        # the window class at t_final is the re-run's; the row's own class is where it goes
        assert res.outcome(1e-3)["outcome"] == data["horizon_outcome"][i]
    for k in OUTCOME_COLUMNS:
        assert k in data
    cycle = data["outcome"] == "limit_cycle"
    assert cycle.any() and np.all(data["amplitude_m"][cycle] > 0)
    assert np.all(np.isnan(data["amplitude_m"][~cycle]))
    assert np.all(np.isnan(data["offset_m"][cycle]))
    picked = data["cvodes_outcome"] != ""
    assert picked.sum() >= 1 and np.all(np.isfinite(data["cvodes_rms_e_x"][picked]))
    md = (small_runs("roa") / "summary.md").read_text()
    assert "Re-run by CVODES at abstol = reltol = 1e-10" in md and "Wilson" in md


@needs_cc
def test_roa_summary_matches_table(small_runs):
    d = small_runs("roa")
    data = read_table(d / "roa.parquet")
    md = (d / "summary.md").read_text()
    study = load_study("roa", small=True)
    from wmr_sym.studies.figures import limit_words

    assert set(data["case"]) == {"along", "wheel", "lateral", "velocity"}
    classes = [o for o in OUTCOMES if o in set(data["outcome"])]
    for case, n_limits in (("along", 3), ("wheel", 2), ("lateral", 3), ("velocity", 3)):
        label = study.doc["case"][case]["label"]
        rows = _rows(md, f"## Outcome over the initial-error grid: {label}")
        assert len(rows) == 3 * 2 * n_limits  # law x point x (torque, wheel speed) limits
        for r in rows:
            v = {_law(x): x for x in ("printed", "kanayama", "composite")}[r[0]]
            m = (data["case"] == case) & (data["variant"] == v) & (data["point"] == r[1])
            lim = zip(data["tau_max"], data["wheel_speed_max"], strict=True)
            m &= np.array([limit_words(t, w) == r[2] for t, w in lim])
            assert r[3] == str(int(m.sum()))
            for o, cell in zip(classes, r[4:], strict=True):
                assert cell == f"{np.mean(data['outcome'][m] == o):.1%}"
    assert (d / "roa_map_velocity.png").is_file() and (d / "roa_error_lateral.png").is_file()


@needs_cc
def test_roa_boundaries_and_lyapunov_tables(small_runs):
    """Every boundary edge in roa_boundaries.csv joins two runs of the table with those
    classes; each Lyapunov row's shares are the map's, and a level set never holds a cell
    the simulation did not see converge unless the summary counts it."""
    d = small_runs("roa")
    data = read_table(d / "roa.parquet")
    edges = read_table(d / "roa_boundaries.csv")
    for i in range(len(edges["case"])):
        m = (data["case"] == edges["case"][i]) & (data["variant"] == edges["variant"][i])
        m &= (data["point"] == edges["point"][i]) & (data["tau_max"] == edges["tau_max"][i])
        m &= data["wheel_speed_max"] == edges["wheel_speed_max"][i]
        x, y = data[str(edges["x_axis"][i])], data[str(edges["y_axis"][i])]
        for side in ("lo", "hi"):  # the two cells' attractors (issue 29: not the window's)
            at = m & np.isclose(x, edges[f"x_{side}"][i]) & np.isclose(y, edges[f"y_{side}"][i])
            got = [
                attractor_label(o, a)
                for o, a in zip(data["outcome"][at], data["attractor"][at], strict=True)
            ]
            assert got == [edges[f"class_{side}"][i]]
        assert edges["spacing"][i] > 0  # the bisected bracket's width
    lyap = read_table(d / "roa_lyapunov.csv")
    # W, W + 1/2 z'Mbar z and the fitted V_P (where the real loop has a proven core)
    assert set(lyap["function"]) == {"W", "Wc", "VP"} and set(lyap["variant"]) == {
        "printed", "kanayama", "composite"}  # fmt: skip
    vp = lyap["function"] == "VP"
    assert set(lyap["tau_max"][vp]) >= {20.0, 5.0}  # under the torque limits too
    for i in range(len(lyap["case"])):
        m = (data["case"] == lyap["case"][i]) & (data["variant"] == lyap["variant"][i])
        m &= (data["point"] == lyap["point"][i]) & (data["tau_max"] == lyap["tau_max"][i])
        m &= data["wheel_speed_max"] == lyap["wheel_speed_max"][i]
        assert 0 <= lyap["attracted_fraction"][i] <= 1
        assert np.mean(data["outcome"][m] == "converged") <= lyap["attracted_fraction"][i]
        if not str(lyap["status"][i]).startswith("certified"):  # no proof: nothing printed
            assert lyap["certified_level"][i] == 0 and lyap["estimate_fraction"][i] == 0
        else:  # a proof: re-checked in mpmath.iv, below every other equilibrium
            assert lyap["recheck_failed"][i] == 0 and lyap["rechecked_leaves"][i] > 0
            assert lyap["certified_level"][i] < lyap["cap"][i]
    # a certified set is sound: every cell inside reaches the attractor
    assert set(lyap["inside_not_attracted"].tolist()) == {0}
    # the second equilibrium e = (0, 0, pi) is found and caps W's level at 2 / k_y
    w = lyap["function"] == "W"
    assert np.all(lyap["cap"][w & (lyap["status"] == "certified")] <= 0.2 + 1e-3)
    md = (d / "summary.md").read_text()
    assert "globally attractive on the grid" in md or "cell edges at" in md


@needs_cc
def test_summary_reads_the_table(small_runs, tmp_path):
    """Mutation check: alter the table and the summary's numbers follow, boundary included."""
    d = tmp_path / "roa"
    shutil.copytree(small_runs("roa"), d)
    path = d / "roa.parquet"
    t = pq.read_table(path)
    col = {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}
    outcome = col["outcome"].copy()
    m = (col["variant"] == "kanayama") & (col["point"] == "axle") & (col["case"] == "along")
    m &= col["tau_max"] == 0
    heading = "## Outcome over the initial-error grid"
    before = _rows((d / "summary.md").read_text(), heading)
    upper = m & (col["e0_along"] > 0)  # the upper half of the map diverges
    outcome[upper] = "diverged"
    t = t.set_column(t.column_names.index("outcome"), "outcome", pa.array(list(outcome)))
    pq.write_table(t, path)
    write_report(d)
    md = (d / "summary.md").read_text()
    after = _rows(md, heading)
    changed = [(b, a) for b, a in zip(before, after, strict=True) if b[:5] != a[:5]]
    assert len(changed) == 1 and changed[0][1][:3] == [_law("kanayama"), "axle", "τ_max none"]
    share = f"{np.mean(outcome[m] == 'converged'):.1%}"
    assert changed[0][1][4] == share and changed[0][0][4] != share
    bnd = {(r[0], r[1], r[2]): r[3] for r in _rows(md, "Boundaries between attractors")}
    words = bnd[(_law("kanayama"), "axle", "τ_max none")]
    n_x = len(np.unique(col["phi_err0_deg"][m]))  # one edge per heading, between two offsets
    assert words.startswith(f"converged ↔ diverged: {n_x} cell edges")


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------


@needs_cc
@pytest.mark.slow  # a LocalCluster and the roa --small's first case again
def test_study_on_dask_gives_the_same_table(small_runs, tmp_path, monkeypatch):
    """The same rows on Dask as in the local batch: the case `along` (the first sweeps of
    the study, so the same seeds; every torque limit). Not the whole study again: CI time
    (the `wheel` case's 576 rows alone cost about 60 s of CPU in its CVODES re-runs)."""
    from dataclasses import replace

    from wmr_sym.studies import report, study

    def first_cases(name, small=False):
        st = load_study(name, small)
        return replace(st, structures=tuple(s for s in st.structures if s.case in CASES))

    CASES = ("along",)
    monkeypatch.setattr(study, "load_study", first_cases)
    monkeypatch.setattr(report, "load_study", first_cases)
    d = tmp_path / "dask"
    args = ["study", "roa", "--small", "--quiet", "--scheduler", "local", "--out", str(d)]
    assert main(args) == 0
    a, b = read_table(small_runs("roa") / "roa.parquet"), read_table(d / "roa.parquet")
    assert set(b["case"]) == set(CASES)
    a = {k: v[np.isin(a["case"], CASES)] for k, v in a.items()}
    cols = ("run", "wheel_speed_max", "tau_max", "point", "variant", "case")
    key = lambda t: np.lexsort([t[c] for c in cols])  # noqa: E731
    ia, ib = key(a), key(b)
    for col in ("error_final", "error_rms", "peak_tau"):
        assert np.array_equal(a[col][ia], b[col][ib])
    assert (a["outcome"][ia] == b["outcome"][ib]).all()
