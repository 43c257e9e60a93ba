"""Traction limits of the ideal model (issue 35): the static normal loads, the ratio of
wheel force to mu N in every run's summary, its one-line warning, and --traction."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import wmr_sym
from wmr_sym.run.sim import prepare
from wmr_sym.run.traction import G, normal_loads, traction_overrides

LOADED = wmr_sym.parameters("fareh_loaded")


@pytest.mark.parametrize("behind", [0.0, 0.05, 0.3])
def test_normal_loads_balance_the_weight_and_its_moments(behind):
    n = normal_loads(LOADED, behind)
    m = LOADED["m_c"] + 2 * LOADED["m_w"] + LOADED["m_p1"]
    assert n["mass"] == pytest.approx(m, rel=1e-15)
    W = m * G
    L, d = LOADED["L"], LOADED["d"]
    assert n["right"] + n["left"] + n["caster"] == pytest.approx(W, rel=1e-12)
    # moments about C_c: pitch (x) and roll (y) of the three supports against the weight
    x_G = (2 * LOADED["m_w"] * d + LOADED["m_p1"] * LOADED["x_p1"]) / m
    y_G = LOADED["m_p1"] * LOADED["y_p1"] / m
    assert (n["left"] - n["right"]) * L == pytest.approx(W * y_G, rel=1e-12)
    if behind > 0:
        pitch = (n["right"] + n["left"]) * d - n["caster"] * behind
        assert pitch == pytest.approx(W * x_G, rel=1e-12)
        assert n["caster"] > 0
    else:
        assert n["caster"] == 0
    assert n["left"] > n["right"]  # the battery sits left of the heading axis


def test_every_summary_reports_the_ratio_and_the_paper_warns():
    res = wmr_sym.simulate("paper", t_final=1)
    tr = res.summary()["traction"]
    assert tr["warning"].startswith("traction: the right wheel's torque reaches")
    assert "\n" not in tr["warning"] and "wheels slip: traction" in repr(res)
    p = res.settings["plant"]
    N = (p["m_c"] + 2 * p["m_w"]) * G / 2  # no caster share: half the weight per wheel
    assert tr["normal_load"] == pytest.approx([N, N], rel=1e-12)
    expected = res.peak_torque() / p["r"] / (1.0 * N)
    assert tr["ratio"] == pytest.approx(expected.tolist(), rel=1e-12)
    assert tr["max_ratio"] == pytest.approx(expected.max(), rel=1e-12) and tr["max_ratio"] > 100


def test_a_run_within_traction_does_not_warn():
    res = wmr_sym.simulate("paper", t_final=1, tau_max=0.3, mu=0.8)
    tr = res.traction()
    assert 0 < tr["max_ratio"] < 1 and tr["mu"] == 0.8
    assert tr["warning"] is None and "slip" not in repr(res)


def test_traction_clips_to_the_friction_limit():
    sc = prepare("paper", overrides={"mu": 0.5, "caster_behind": 0.1})
    limit = traction_overrides(sc)["tau_max"]
    n = normal_loads(dict(zip(sc.plant_names, sc.p_plant, strict=True)), 0.1)
    assert limit == pytest.approx(0.5 * min(n["right"], n["left"]) * sc.params["r"], rel=1e-12)
    res = wmr_sym.simulate("paper", t_final=2, mu=0.5, caster_behind=0.1, traction=True)
    assert res.settings["tau_max"] == pytest.approx(limit, rel=1e-12)
    assert np.abs(res.tau).max() <= limit * (1 + 1e-9)
    assert res.traction()["max_ratio"] <= 1 + 1e-9 and res.traction()["warning"] is None
    # a tighter torque limit of the scenario is kept
    tight = wmr_sym.simulate("paper", t_final=0.5, mu=0.5, tau_max=0.1, traction=True)
    assert tight.settings["tau_max"] == 0.1


def test_bad_mu_is_one_line():
    with pytest.raises(wmr_sym.ScenarioError, match="mu") as info:
        wmr_sym.simulate("paper", mu=0)
    assert "\n" not in str(info.value)


def test_cli_traction_line_and_option():
    cmd = [sys.executable, "-m", "wmr_sym.app.cli", "simulate", "paper", "--set", "t_final=1"]
    plain = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert plain.returncode == 0, plain.stderr
    assert "traction max |tau|/(r mu N)" in plain.stdout
    warned = [ln for ln in plain.stderr.splitlines() if "traction:" in ln]
    assert len(warned) == 1 and warned[0].startswith("wmr-sym: warning: traction:")
    clipped = subprocess.run([*cmd, "--traction"], capture_output=True, text=True, timeout=300)
    assert clipped.returncode == 0, clipped.stderr
    assert "traction:" not in clipped.stderr
    line = next(ln for ln in clipped.stdout.splitlines() if "traction max" in ln)
    assert float(line.split("=")[1].split()[0]) <= 1.0


@pytest.mark.slow
def test_a_urdf_robot_takes_its_casters_position():
    res = wmr_sym.simulate("paper", robot="tests/data/urdf/pioneer.urdf", t_final=0.5, tau_max=1.0)
    # caster_wheel's centre is 0.125 m behind the platform's centre of mass (the URDF)
    assert res.settings["caster_behind"] == pytest.approx(0.125, abs=1e-12)
    tr = res.traction()
    assert tr["caster_load"] > 0 and 0 < tr["max_ratio"] < 1


def test_every_sweep_row_has_its_traction_ratio():
    from wmr_sym.run.sweep import load_spec, run_sweep

    spec = load_spec("sweep_paper_mc")
    from dataclasses import replace

    spec = replace(spec, runs=4, overrides={**spec.overrides, "t_final": 0.5})
    table = run_sweep(spec, progress=False)
    cols = {c: table.column(c).to_numpy() for c in ("traction_ratio", "peak_tau_r", "peak_tau_l")}
    plant = {c[len("plant_") :]: table.column(c).to_numpy() for c in table.column_names
             if c.startswith("plant_")}  # fmt: skip
    N = (plant["m_c"] + 2 * plant["m_w"]) * G / 2  # paper robot, no caster share, mu = 1
    expected = np.fmax(cols["peak_tau_r"], cols["peak_tau_l"]) / plant["r"] / N
    np.testing.assert_allclose(cols["traction_ratio"], expected, rtol=1e-12)
    assert len(set(np.round(cols["traction_ratio"], 9))) > 1  # per run, not one number


def test_one_robots_loads_are_the_doubles_of_its_column():
    """normal_loads of one robot's numbers (Python floats, the summary's fast route) equals
    the same robot as a column of a sweep's arrays (numpy), bit for bit, payloads and a
    caster included; a robot with L = 0 gives numpy's nan, not an exception."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        par = {
            "m_c": rng.uniform(0.5, 30), "m_w": rng.uniform(0.05, 3), "L": rng.uniform(0.05, 0.5),
            "d": rng.normal(0, 0.1), "r": 0.05, "m_p1": rng.uniform(0, 5),
            "x_p1": rng.normal(0, 0.2), "y_p1": rng.normal(0, 0.1),
        }  # fmt: skip
        behind = float(rng.choice([0.0, rng.uniform(0.05, 0.5)]))
        one = normal_loads(par, behind)
        column = normal_loads({k: np.array([v, 2 * v]) for k, v in par.items()}, behind)
        assert all(one[k] == float(column[k][0]) for k in one), (par, behind)
    flat = normal_loads({"m_c": 1.0, "m_w": 0.1, "L": 0.0, "d": 0.0})
    assert np.isnan(flat["right"]) and flat["caster"] == 0.0
