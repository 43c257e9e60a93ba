"""The built-in studies (issue 12): `wmr-sym study NAME --small` end to end (torque and
mismatch here; roa, the longest, in tests/test_study_roa.py, so that CI's two workers run
them side by side), the one classification of outcomes (wmr_sym.run.outcome), rerun, and
bad input. Each study runs once per session (``small_runs``, tests/conftest.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from study_helpers import check_small_study, needs_cc
from study_helpers import law as _law
from study_helpers import rows as _rows

from wmr_sym.app.cli import main
from wmr_sym.run.outcome import OUTCOMES
from wmr_sym.studies.spec import STUDY_NAMES, load_study, read_table, tau_label


# --------------------------------------------------------------------------------------
# classification on constructed cases
# --------------------------------------------------------------------------------------
def _one_run(study, variant, point, tau, overrides):
    """One run through the sweep machinery and the study's columns (with the CVODES check)."""
    from dataclasses import replace

    from wmr_sym.run.sweep import compute_chunk, parse_spec, plan
    from wmr_sym.studies.spec import Structure
    from wmr_sym.studies.study import confirm_runs, study_columns

    doc = {"base": "paper", "runs": 1, "tol": study.tol, "overrides": overrides}
    spec = parse_spec(doc)
    spec = replace(spec, variant=variant, point=point, overrides={**overrides, "tau_max": tau})
    pl = plan(spec)
    t = compute_chunk(pl, 0, 1)
    cols = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    st = Structure("x", "x", variant, point, tau, spec)
    out = study_columns(confirm_runs(cols, st, pl.scenario, study), st, pl.scenario, study)
    return {k: v[0] for k, v in out.items()}


@needs_cc
def test_classify_real_runs_through_the_sweep():
    """A converging run (Kanayama, axle), one with a steady offset (Kanayama at C_c: about
    d w_r / v_r), and one that diverges (leaves a 5 m sim.bound; CVODES agrees)."""
    study = load_study("roa", small=True)
    conv = _one_run(study, "kanayama", "axle", 0.0, {"t_final": 30.0})
    assert conv["outcome"] == "converged" and not conv["checked"]
    off = _one_run(study, "kanayama", "com", 0.0, {"t_final": 30.0})
    assert off["outcome"] == "offset" and 0.005 < off["error_final"] < 0.01
    div = _one_run(study, "kanayama", "com", 0.0, {"t_final": 30.0, "bound": 5.0})
    assert div["outcome"] == div["batch_outcome"] == "diverged" and div["checked"]


@needs_cc
def test_a_fixed_step_blow_up_is_not_a_divergence():
    """Under a 20 N m limit the 80 ms step blows up on this run (where the torque leaves
    saturation); the batch redoes it with smaller steps and keeps it bounded. Its estimate
    stays over the tolerance at the finest step (the saturation switches: low order), so
    the study runs it again with CVODES, which agrees on the outcome."""
    from wmr_sym import simulate

    study = load_study("roa", small=True)
    over = {"t_final": 30.0, "reference.x0": 0.0, "reference.y0": 0.0, "reference.phi0_deg": 0.0}
    case = {**over, "x0": -4.5, "phi0_deg": 180.0}
    row = _one_run(study, "printed", "com", 20.0, case)
    assert row["batch_outcome"] == row["outcome"] == "limit_cycle" and row["checked"]
    ref = simulate("paper", variant="printed", point="com", tau_max=20.0, **case)
    assert abs(row["e_y"] - ref.final_error()[1]) < 1e-9  # the checked row is CVODES's


# --------------------------------------------------------------------------------------
# the studies end to end
# --------------------------------------------------------------------------------------
@needs_cc
@pytest.mark.parametrize("name", [n for n in STUDY_NAMES if n != "roa"])  # roa: test_study_roa.py
def test_small_study_writes_table_figures_summary(small_runs, name):
    check_small_study(small_runs, name)


@needs_cc
def test_mismatch_nmpc_rows_rerun_from_their_json(small_runs):
    """The NMPC rows of the mismatch table re-run from their ``rerun`` column alone (the
    roa rows: tests/test_study_roa.py)."""
    from wmr_sym.studies.study import rerun

    # NMPC rows (mismatch: paper robot and fareh_loaded, under 20 N m and 50 rad/s, with
    # the one-period delay): their JSON is case_kwargs's too; a full run is 15-30 s, so it
    # is re-run over its first 5 s: the NMPC's limits, delay and plant are the row's, and
    # its peak torque is the row's (at 0.06 s on the paper robot, 4.2 s on fareh_loaded)
    data = read_table(small_runs("mismatch") / "mismatch.parquet")
    nm = np.flatnonzero(data["variant"] == "nmpc")
    assert nm.size >= 2
    for i in nm[[0, -1]]:
        res = rerun(data["rerun"][i], t_final=5.0)
        n = res.settings["nmpc"]
        assert n["delay"] == 1
        assert (n["tau_max"], n["wheel_speed_max"]) == (
            data["tau_max"][i], data["wheel_speed_max"][i]) == (20.0, 50.0)  # fmt: skip
        assert res.settings["plant_robot"] == data["plant"][i]
        assert res.peak_torque().max() == pytest.approx(data["peak_tau"][i], rel=1e-6)


@needs_cc
def test_torque_summary_matches_table(small_runs):
    d = small_runs("torque")
    data = read_table(d / "torque.parquet")
    md = (d / "summary.md").read_text()
    rows = _rows(md, "## At the torque limit")
    assert rows
    for law, p, tau, ef, er, pk, oc in rows:
        v = {_law(x): x for x in ("printed", "kanayama", "composite")}[law]
        m = (data["case"] == "limit") & (data["variant"] == v) & (data["point"] == p)
        m &= np.array([tau_label(t) == tau for t in data["tau_max"]])
        assert m.sum() == 1
        assert ef == f"{data['error_final'][m][0]:.4g}"
        assert er == f"{data['error_rms'][m][0]:.4g}"
        assert pk == f"{data['peak_tau'][m][0]:.4g}"
        assert oc == data["outcome"][m][0]
    paper = [r for r in rows if r[0] == _law("kanayama") and r[1] == "com" and r[2] == "none"]
    assert abs(float(paper[0][5]) - 152.6) < 0.1  # Section V's peak torque at t = 0
    assert "## Laws × criteria" in md and (d / "laws.csv").is_file()
    lyap = read_table(d / "torque_lyapunov.csv")
    ok = lyap["status"] == "certified"
    assert np.all((lyap["certified_level"] > 0) == ok)
    assert np.all(lyap["certified_level"][ok] < lyap["cap"][ok])
    assert not np.any(lyap["start_inside"] & ~ok)
    # the wheel speed limit at the axle: converged from 30 rad/s (the motors' no-load speed,
    # 0.95 x the limit, above the 25.75 rad/s the reference's outer wheel turns at), slow
    # at 26 and 27, a limit cycle at 24: boundaries between the neighbouring grid values
    edges = read_table(d / "torque_wheel_boundaries.csv")
    for v in ("kanayama", "composite"):
        e = (edges["variant"] == v) & (edges["point"] == "axle")
        pairs = sorted(zip(edges["x_lo"][e], edges["x_hi"][e], strict=True))
        assert pairs == [(24.0, 26.0), (27.0, 30.0)]
        classes = {(lo, hi): {a, b} for lo, hi, a, b in zip(
            edges["x_lo"][e], edges["x_hi"][e], edges["class_lo"][e], edges["class_hi"][e],
            strict=True)}  # fmt: skip
        assert classes == {
            (24.0, 26.0): {"limit_cycle", "slow"},
            (27.0, 30.0): {"slow", "converged"},
        }
    assert "## Where the outcome changes along the wheel speed limit" in md


@needs_cc
def test_mismatch_summary_matches_table(small_runs):
    d = small_runs("mismatch")
    data = read_table(d / "mismatch.parquet")
    md = (d / "summary.md").read_text()
    header = [ln for ln in md.splitlines() if ln.startswith("| law | point")][0]
    cases = [c.split(":")[0] for c in header.strip("|").split("|")[2:]]
    assert {"nominal", "loaded"} <= {c.strip() for c in cases}
    names = {_law(x): (x, "continuous") for x in ("printed", "kanayama", "composite")}
    names |= {_law(f"{x}, digital"): (x, "digital") for x in ("printed", "kanayama", "composite")}
    names[_law("nmpc")] = ("nmpc", "digital")
    seen = set()
    for r in _rows(md, "## Final and RMS"):
        v, control = names[r[0]]
        seen.add(control)
        for c, cell in zip(cases, r[2:], strict=True):
            m = (data["case"] == c.strip()) & (data["variant"] == v) & (data["point"] == r[1])
            m &= data["control"] == control
            if cell == "—":  # the NMPC runs only some cases
                assert not m.any()
                continue
            assert cell == f"{data['error_final'][m].max():.3g} / {data['error_rms'][m].max():.3g}"
    assert seen == {"continuous", "digital"}  # the laws both ways: equal comparisons


_BAND_STUDY = """
title = "a sweep's settle band"
variants = ["kanayama"]
points = ["axle"]
[sweep]
base = "paper"
runs = 1
tol = 1e-3
settle_band = 0.05
[sweep.overrides]
t_final = 12.0
[case.start]
label = "Section V's start"
"""


@needs_cc
def test_a_sweep_tables_settle_band_reaches_every_row(tmp_path, monkeypatch):
    """A study that sets ``settle_band`` (5 cm) only in its [sweep] table gets it on its
    batch rows, on the rows the CVODES check redoes and on the laws table (before, the
    last two took the study-level default, 1 cm, and settled seconds later)."""
    from wmr_sym.run.sweep import compute_chunk, plan
    from wmr_sym.studies import spec, study

    (tmp_path / "torque.toml").write_text(_BAND_STUDY)
    monkeypatch.setattr(spec, "study_dir", lambda: tmp_path)
    st = spec.load_study("torque")
    (s,) = st.structures
    assert s.settle_band == st.settle_band == 0.05
    pl = plan(s.spec)
    t = compute_chunk(pl, 0, 1)
    cols = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    batch = float(cols["settling_s"][0])
    cols["accurate"] = np.array([False])  # the check redoes the row with CVODES
    out = study.confirm_runs(cols, s, pl.scenario, st)
    assert out["checked"][0] and out["settling_s"][0] == pytest.approx(batch, rel=1e-3)
    at_1cm = study.simulate_case(study._case_of(json.loads(out["rerun"][0]), 0.01, 1e-3))
    assert at_1cm["settling_s"] > batch + 0.5  # the band decides the number
    bands = []

    def record(cases, processes=False, workers=2):
        bands.extend(c["band"] for c in cases)
        raise StopIteration

    monkeypatch.setattr(study, "simulate_cases", record)
    with pytest.raises(StopIteration):
        study.write_laws_table(st, tmp_path)
    assert bands and set(bands) == {0.05}


def test_unknown_study_is_one_line_exit_2(tmp_path, capsys):
    assert main(["study", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "study = 'nope'" in err and "roa" in err


def test_unwritable_out_is_one_line_exit_2(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["study", "roa", "--small", "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"--out {f}" in err


def test_study_files_parse():
    for name in STUDY_NAMES:
        for small in (False, True):
            st = load_study(name, small)
            assert st.structures and all(s.spec.n_runs >= 1 for s in st.structures)
    roa = load_study("roa")
    assert {s.tau_max for s in roa.structures} == {0.0, 20.0, 5.0}
    wheel = {(s.tau_max, s.wheel_speed_max, s.spec.overrides.get("wheel_speed_max"))
             for s in roa.structures if s.case == "wheel"}  # fmt: skip
    assert wheel == {(20.0, 27.0, 27.0), (20.0, 50.0, 50.0)}  # the limit reaches the plant
    assert len({(s.variant, s.point) for s in roa.structures}) == 6
    # --small keeps every panel (case x law x point x limit), at a lower resolution
    for name in ("roa", "torque"):
        full, small = load_study(name), load_study(name, small=True)
        panels = [{(s.case, s.variant, s.point, s.tau_max, s.wheel_speed_max)
                   for s in st.structures}
                  for st in (full, small)]  # fmt: skip
        assert panels[0] == panels[1] or name == "torque"  # torque: fewer limits, same cases
        assert {s.case for s in full.structures} == {s.case for s in small.structures}
        assert sum(s.spec.n_runs for s in small.structures) < sum(
            s.spec.n_runs for s in full.structures
        )


def test_studies_ship_with_the_package():
    from wmr_sym.studies.spec import study_dir

    assert sorted(p.stem for p in Path(study_dir()).glob("*.toml")) == sorted(STUDY_NAMES)


# --------------------------------------------------------------------------------------
# NMPC rows
# --------------------------------------------------------------------------------------
def test_nmpc_rows_in_the_laws_table(monkeypatch, tmp_path):
    """The laws table and the mismatch table get NMPC rows through simulate (faked here
    for speed: a Kanayama run under the NMPC's name, with a solve-time median)."""
    from wmr_sym.studies import figures, study

    st = load_study("torque", small=True)
    assert [c["point"] for c in study._nmpc_cases(st, ["paper"])] == ["com", "axle"]
    real = study.simulate_case

    def fake(case):
        if case["variant"] != "nmpc" and "sampling" in case.get("overrides", {}):
            # a digital law: 2 s of it (the sampling, delay and limits are what is checked)
            return real({**case, "overrides": {**case["overrides"], "t_final": 2.0}})
        if case["variant"] != "nmpc":
            return real(case)
        row = real({**case, "variant": "kanayama"})
        timing = {"solve_ms_median": 10.0, "solve_ms_p95": 12.0, "solve_ms_max": 30.0}
        timing |= {"period_ms": 20.0, "solves": 1000.0, "missed": 3.0}
        return {**row, "variant": "nmpc", "step_compute_s": 0.01, **timing}

    monkeypatch.setattr(study, "simulate_case", fake)
    monkeypatch.setattr(
        study, "simulate_cases", lambda cases, processes=False, workers=2: [fake(c) for c in cases]
    )
    path, timing = study.write_laws_table(st, tmp_path)
    laws = read_table(path)
    nm = laws["variant"] == "nmpc"
    # every law, the NMPC included, under the same limits; the laws also without them
    assert nm.sum() == 2 and set(laws["tau_max"][nm]) == {20.0}
    assert set(laws["wheel_speed_max"][nm]) == {50.0}
    limited = (laws["tau_max"] == 20.0) & (laws["wheel_speed_max"] == 50.0)
    # the laws continuous and digital (the NMPC's 20 ms and one-period delay) under them
    assert limited.sum() == 2 + 2 * 2 * len(st.get("variants"))
    digital = (laws["sampling_s"] > 0) & ~nm
    assert digital.sum() == 2 * len(st.get("variants")) and np.all(limited[digital])
    assert set(laws["sampling_s"][digital]) == {0.02} and set(laws["delay_periods"][digital]) == {1}
    assert "digital, h = 20 ms, delay 1" in "\n".join(figures.laws_markdown(path, st, {}))
    assert np.all(laws["peak_wheel_speed"][limited] <= 50.0 * (1 + 1e-6))
    assert np.any(laws["peak_wheel_speed"][~limited] > 50.0)  # without: the laws go faster
    assert np.allclose(laws["step_compute_s"][nm], 0.01)
    # traction (issue 35): the paper robot's wheels each carry half its weight, so every
    # row's ratio is its peak torque over mu N r = 1 x (2.3 + 2 x 0.28) kg x g / 2 x 0.04 m
    grip = (2.3 + 2 * 0.28) * 9.81 / 2 * 0.04
    np.testing.assert_allclose(laws["traction_ratio"], laws["peak_tau"] / grip, rtol=1e-3)
    assert timing["missed"] == 6 and timing["solves"] == 2000 and timing["period_ms"] == 20.0
    md = "\n".join(figures.laws_markdown(path, st, {"nmpc": timing}))
    assert "wheel speed |ω_R|, |ω_L| ≤ 50 rad/s" in md and "6 of 2000 solves" in md
    mism = load_study("mismatch", small=True)
    small, _ = study._extra_rows(mism)
    assert sorted(set(small["case"])) == ["loaded", "nominal"]
    # beside each NMPC run, every law as a digital controller: the same case, point, start
    # and limits, the NMPC's period and one-period delay (equal comparisons, issue 29)
    laws = list(mism.get("variants"))
    nm_s = small["variant"] == "nmpc"
    dig = small["control"] == "digital"
    assert np.all(dig) and nm_s.sum() == 4 and (~nm_s).sum() == 4 * len(laws)
    law = ~nm_s  # (the NMPC rows are faked here: Kanayama's runs)
    assert set(small["sampling_s"][law]) == {0.02} and set(small["delay_periods"][law]) == {1.0}
    assert set(small["tau_max"]) == {20.0} and set(small["wheel_speed_max"]) == {50.0}
    for case in ("nominal", "loaded"):
        for p in ("com", "axle"):
            m = (small["case"] == case) & (small["point"] == p)
            assert sorted(small["variant"][m]) == sorted([*laws, "nmpc"])
            assert len(set(small["plant"][m])) == 1 and len(set(small["phi0_deg"][m])) == 1
    for i in np.flatnonzero(~nm_s)[:2]:  # a row's JSON re-runs it as the digital law it was
        kw = json.loads(small["rerun"][i])
        assert (kw["sampling"], kw["delay"], kw["variant"]) == (0.02, 1.0, small["variant"][i])
    # each extra row carries its own run's error estimate, and accurate says estimate <= tol
    assert np.all(np.isfinite(small["error_estimate"]))
    assert np.array_equal(small["accurate"], small["error_estimate"] <= 1e-3)
    extra, _ = study._extra_rows(load_study("mismatch"))
    assert sorted(set(extra["case"])) == ["loaded", "nominal", "random"]
    assert set(extra["variant"]) == {"nmpc", *laws} and set(extra["outcome"]) <= set(OUTCOMES)
    # the drawn NMPC rows, and the digital laws beside them, run on the plants their runs
    # drew (runs 0 and 1 of case random)
    drawn = extra["case"] == "random"
    assert drawn.sum() == 4 * (1 + len(laws)) and set(extra["run"][drawn]) == {0, 1}
    assert (drawn & (extra["variant"] == "nmpc")).sum() == 4
    from wmr_sym.run.sweep import plan

    random = next(x for x in load_study("mismatch").structures if x.case == "random")
    drew = plan(random.spec).chunk(0, 2).columns  # what the laws' runs 0 and 1 drew
    for run in (0, 1):
        for k in ("mismatch_m_c", "mismatch_L", "mismatch_I_m"):
            assert np.all(extra[k][drawn & (extra["run"] == run)] == drew[k][run]), (run, k)
    assert np.all(extra["mismatch_m_c"][drawn] != 1.0)


def test_solve_median_reads_the_nmpc_settings():
    from wmr_sym.studies.study import _solve_median_s

    s = {"nmpc": {"iterations": {"median": 9.0}, "solve_ms": {"median": 10.0, "p95": 12.0}}}
    assert _solve_median_s(s) == pytest.approx(0.010)
    assert np.isnan(_solve_median_s({}))


_UNGUARDED = """
from wmr_sym.studies.study import CasePool, _case_of

kw = {"scenario": "paper", "variant": "kanayama", "point": "axle", "tau_max": 0.0,
      "sim.t_final": 0.2}
cases = [_case_of(kw, 0.01, 1e-3), _case_of(kw | {"sim.t_final": 0.3}, 0.01, 1e-3)]
with CasePool(2) as pool:
    rows = pool.map(cases)
print("rows", len(rows), rows[0]["diverged"], rows[1]["diverged"])
"""


def test_worker_processes_do_not_rerun_an_unguarded_script(tmp_path, python):
    """A user's script that runs studies at its top level (no ``if __name__ ==
    "__main__":``) gets its rows: the spawned workers do not import it again (they would
    start the pool again and break it)."""
    script = tmp_path / "my_study.py"
    script.write_text(_UNGUARDED)
    proc = python(str(script), timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "rows 2 False False"


def test_the_study_table_has_the_traction_ratio(small_runs):
    """Every row's traction ratio (issue 35) is the paper robot's grip computed by hand:
    max |tau| / (r mu N), N the static load of one wheel (no payload, no caster share)."""
    import wmr_sym
    from wmr_sym.run.traction import G

    table = pq.read_table(small_runs("torque") / "torque.parquet")
    assert table.num_rows > 0
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    ratio = cols["traction_ratio"]
    ok = np.isfinite(ratio)
    assert ok.mean() > 0.9
    assert set(cols["plant"]) == {"fareh"}
    p = wmr_sym.parameters("fareh")
    N = (p["m_c"] + 2 * p["m_w"]) * G / 2
    expected = np.fmax(cols["peak_tau_r"], cols["peak_tau_l"]) / p["r"] / N
    np.testing.assert_allclose(ratio[ok], expected[ok], rtol=1e-9)
