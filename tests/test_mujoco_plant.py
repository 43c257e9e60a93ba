"""The MuJoCo plant (issue 35): the project's controller driving MuJoCo's contact dynamics of
the Pioneer-like test URDF. Skipped without mujoco (pip install "wmr-sym[mujoco]"), except
the one-line message that says how to install it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wmr_sym

ROOT = Path(__file__).resolve().parents[1]
URDF = str(ROOT / "tests" / "data" / "urdf" / "pioneer.urdf")
#: agreement with the ideal model at tau_max = 1 N m (stated in the README)
FINAL_POSITION_TOL = 0.01  # m, final C_c positions
FINAL_HEADING_TOL = 0.01  # rad, final headings (modulo a full turn)
EARLY_TOL = 0.05  # m, positions over the first 3.5 s (before the ideal robot spins at 11 rad/s)
RMS_RATIO_TOL = 0.25  # the RMS position errors over 10-20 s within 25 % of each other


def _quiet(**kw):
    return wmr_sym.simulate("paper", robot=URDF, **kw)


def test_without_mujoco_one_line_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    from wmr_sym.run import mujoco_plant

    with pytest.raises(wmr_sym.ScenarioError, match=r'pip install "wmr-sym\[mujoco\]"') as info:
        mujoco_plant.build_model(URDF, None, 1.0, 0.1)
    assert "\n" not in str(info.value)


def test_mujoco_plant_with_a_urdf_takes_no_plant_robot():
    with pytest.raises(wmr_sym.ScenarioError, match="give no plant_robot") as info:
        wmr_sym.simulate("paper", robot=URDF, plant_robot="fareh", plant="mujoco", t_final=0.1)
    assert "\n" not in str(info.value)


mujoco = pytest.importorskip("mujoco")

#: agreement of a robot file's MuJoCo model (primitive shapes) with the ideal model, at a
#: torque within the tyres' grip, the controller sampled every 1 ms (at the scenario's
#: 10 ms the paper's K_2 / Mbar_22 = 1200 1/s makes the held torque chatter between the
#: limits; see docs/incoming/s6-robots.md)
FILE_FINAL_TOL = 0.01  # m and rad
WHEEL_LIMIT_GAP_TOL = 0.05  # m: largest position gap under a wheel speed limit


def _rolling_basis(model, names, d: float, L: float, r: float) -> np.ndarray:
    """S: qvel of the MuJoCo model (free joint, two wheel hinges) of a body velocity
    [v, omega] at heading 0 with no slip: C_c (the root's origin) moves at v along x and
    -d omega along y (the axle, d ahead, has no sideways velocity), the wheels spin at
    (v +- L omega) / r."""
    S = np.zeros((model.nv, 2))
    S[0, 0], S[1, 1], S[5, 1] = 1.0, -d, 1.0  # qvel[3:6]: the body frame's angular velocity
    for k, body in enumerate(names["wheels"]):
        dof = int(model.jnt_dofadr[model.body_jntadr[model.body(body).id]])
        S[dof] = [1 / r, (L if k == 0 else -L) / r]
    return S


@pytest.mark.parametrize("robot", ["fareh", "fareh_loaded"])
def test_a_robot_files_mujoco_model_has_the_models_mass_matrix(robot):
    """Built from the parameters alone (no URDF): MuJoCo's joint-space inertia projected on
    the rolling constraints, S^T M S, is the generated Mbar (10) to 1e-9 (MuJoCo's own
    composite-rigid-body algorithm, a route independent of the symbolic derivation)."""
    from wmr_sym.model.loader import load, parameters
    from wmr_sym.run.mujoco_plant import build_model, robot_mjcf

    p = parameters(robot)
    built = robot_mjcf(robot, p)
    model, names = build_model(built, built, 1.0, p["r"])
    assert names["casters"] == ["caster"] and names["notes"] == []
    data = mujoco.MjData(model)
    data.qpos[2] = names["lift"]
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)  # MuJoCo 4: (model, data, dst)
    S = _rolling_basis(model, names, p["d"], p["L"], p["r"])
    Mbar = np.asarray(
        load("reduced_dynamics", robot)(q=[0, 0, 0], V=[0, 0], p=list(p.values()))["Mbar"]
    )
    spin = p.get("I_w", 0.0) == 0  # MuJoCo's wheels need a spin inertia: 1e-3 I_m
    extra = 2 * 1e-3 * p["I_m"] * np.diag([1, p["L"] ** 2]) / p["r"] ** 2 if spin else 0.0
    np.testing.assert_allclose(S.T @ M @ S, Mbar + extra, rtol=0, atol=1e-9)
    assert abs(Mbar[0, 1]) > 0 if robot == "fareh_loaded" else True  # the payload off-axis


def test_a_robot_file_stands_on_its_wheels_and_support():
    """The support is placed where the static loads are all positive; after 1 s at rest
    the contacts carry normal_loads' shares (the caster_behind it reports)."""
    from wmr_sym.model.loader import parameters
    from wmr_sym.run.mujoco_plant import build_model, robot_mjcf, support_ahead
    from wmr_sym.run.traction import normal_loads

    p = parameters("fareh_loaded")
    ahead = support_ahead(p)
    assert ahead < 0  # the centre of mass behind the axle: the support behind it
    built = robot_mjcf("fareh_loaded", p)
    model, names = build_model(built, built, 1.0, p["r"])
    data = mujoco.MjData(model)
    data.qpos[2] = names["lift"]
    mujoco.mj_step(model, data, nstep=1000)
    geoms = {model.geom(i).name: i for i in range(model.ngeom)}
    load = dict.fromkeys(("wmr_right_tyre", "wmr_left_tyre", "support"), 0.0)
    f = np.zeros(6)
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, f)
        g = {data.contact[i].geom1, data.contact[i].geom2} - {geoms["wmr_floor"]}
        name = model.geom(g.pop()).name
        load["support" if name.endswith("_support") else name] += f[0]
    expected = normal_loads(p, -ahead)
    assert min(expected["right"], expected["left"], expected["caster"]) > 0
    np.testing.assert_allclose(
        [load["wmr_right_tyre"], load["wmr_left_tyre"], load["support"]],
        [expected["right"], expected["left"], expected["caster"]],
        rtol=0.02,
    )


@pytest.mark.slow
def test_a_robot_file_on_mujoco_agrees_with_the_ideal_model():
    """fareh_loaded (a robot file, no URDF) at tau_max = 0.3 N m (traction ratio 0.5), the
    controller sampled every 1 ms: final positions within 1 cm, headings within 0.01 rad;
    the CLI's command of the issue runs (at tau_max = 1 it slips, and says so)."""
    mj = wmr_sym.simulate("paper", robot="fareh_loaded", plant="mujoco", tau_max=0.3, dt=0.001)
    info = mj.settings["mujoco"]
    assert info["model"] == "primitive shapes" and info["urdf"] is None
    assert info["diverged_at"] is None and 0 < mj.traction()["max_ratio"] < 1
    assert mj.settings["caster_behind"] == pytest.approx(-info_support(mj))
    assert info["gap"]["position_final_m"] < FILE_FINAL_TOL
    assert abs(info["gap"]["heading_final_rad"]) < FILE_FINAL_TOL
    hard = wmr_sym.simulate("paper", robot="fareh_loaded", plant="mujoco", tau_max=1.0)
    assert hard.traction()["max_ratio"] > 1 and hard.settings["mujoco"]["flagged"]
    assert math.isfinite(hard.final_state()[0])


def info_support(res) -> float:
    from wmr_sym.run.mujoco_plant import support_ahead

    return support_ahead(res.settings["plant"])


def _peak_wheel_speed(res) -> float:
    p = res.settings["plant"]
    v, w = res.state[:, 3], res.state[:, 4]
    return float(np.max(np.abs([(v + p["L"] * w) / p["r"], (v - p["L"] * w) / p["r"]])))


@pytest.mark.slow
def test_the_wheel_speed_limit_holds_on_mujoco_as_in_the_ideal_model():
    """sim.wheel_speed_max = 20 rad/s (below the 25 rad/s the reference needs): MuJoCo's
    wheels, driven through the ideal plant's motor envelope, reach its no-load speed
    0.95 x 20 and stay below the limit as the ideal model's do (without the limit both pass 100 rad/s), and the two
    runs stay within 5 cm of each other."""
    from wmr_sym.loop.closed_loop import NO_LOAD

    kw = {"robot": "fareh_loaded", "tau_max": 0.3}
    free = wmr_sym.simulate("paper", plant="mujoco", t_final=5.0, **kw)
    assert _peak_wheel_speed(free) > 100
    mj = wmr_sym.simulate("paper", plant="mujoco", wheel_speed_max=20.0, **kw)
    ideal = mj.ideal
    for res in (ideal, mj):  # up to the no-load speed, held below the limit by braking
        assert NO_LOAD * 20.0 * 0.98 < _peak_wheel_speed(res) < 20.0
    assert mj.settings["mujoco"]["gap"]["position_max_m"] < WHEEL_LIMIT_GAP_TOL
    assert mj.settings["mujoco"]["diverged_at"] is None


@pytest.fixture(scope="module")
def report():
    from wmr_sym.app import tools

    return tools.urdf_robot_file(URDF)[1]


def test_the_model_rests_on_its_static_loads(report):
    """Wheels and caster carry what :func:`wmr_sym.run.traction.normal_loads` says; the right
    wheel (a <visual> only) got its tyre; the caster support is frictionless."""
    from wmr_sym.run.mujoco_plant import build_model
    from wmr_sym.run.traction import normal_loads

    p = _quiet(t_final=0.01).settings["plant"]
    model, names = build_model(URDF, report, 1.0, p["r"])
    geoms = {model.geom(i).name: i for i in range(model.ngeom)}
    assert {"wmr_left_tyre", "wmr_right_tyre"} <= set(geoms)
    assert names["notes"] == [
        "right_wheel has no <collision> shape: given a cylinder of the wheel radius 0.0975 m"
    ]
    support = geoms[f"wmr_{names['casters'][0]}_support"]
    assert model.geom_condim[support] == 1 and model.geom_priority[support] == 1
    data = mujoco.MjData(model)
    data.qpos[2] = names["lift"]
    mujoco.mj_step(model, data, nstep=1000)  # settle 1 s
    load = dict.fromkeys(("wmr_right_tyre", "wmr_left_tyre", "caster"), 0.0)
    f = np.zeros(6)
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, f)
        g = {data.contact[i].geom1, data.contact[i].geom2} - {geoms["wmr_floor"]}
        name = model.geom(g.pop()).name
        load["caster" if name.endswith("_support") else name] += f[0]
    expected = normal_loads(p, 0.125)  # caster_wheel: 0.125 m behind C_c
    np.testing.assert_allclose(
        [load["wmr_right_tyre"], load["wmr_left_tyre"], load["caster"]],
        [expected["right"], expected["left"], expected["caster"]],
        rtol=0.02,
    )


#: the paper's dynamic gains, set explicitly: --robot scales K with Mbar (issue 31, to keep
#: the unsaturated loop's rates), and at tau_max = 1 N m the ideal run of the scaled gains
#: (K = 92, 445) turns on the spot for 20 s (final heading error -18.4 rad) while MuJoCo's
#: settles: no agreement to test there (docs/incoming/s6-robots.md)
PAPER_K = {"K_1": 25.0, "K_2": 25.0}


@pytest.mark.slow
def test_at_one_newton_metre_it_agrees_with_the_ideal_model():
    ideal = _quiet(tau_max=1.0, **PAPER_K)
    mj = _quiet(tau_max=1.0, plant="mujoco", **PAPER_K)
    info = mj.settings["mujoco"]
    assert info["diverged_at"] is None and mj.t[-1] == ideal.t[-1]
    gap = info["gap"]
    assert gap["position_final_m"] < FINAL_POSITION_TOL
    assert abs(gap["heading_final_rad"]) < FINAL_HEADING_TOL
    early = mj.t <= 3.5
    dp = np.hypot(*(mj.state[early, :2] - ideal.state[early, :2]).T)
    assert dp.max() < EARLY_TOL
    rms = gap["error_rms_second_half_m"]
    assert abs(rms["mujoco"] - rms["ideal"]) < RMS_RATIO_TOL * rms["ideal"]
    # the summary is plain data and carries the traction ratio (below 1 at this limit)
    s = json.loads(json.dumps(mj.summary()))
    assert 0 < s["traction"]["max_ratio"] < 1
    assert s["settings"]["mujoco"]["slip"]["lateral_rms"] >= 0


@pytest.mark.slow
def test_the_unbounded_paper_torque_is_flagged_and_does_not_crash():
    mj = wmr_sym.simulate("paper", robot=URDF, plant="mujoco")
    info = mj.settings["mujoco"]
    assert info["flagged"] and info["slip"]["max"] > 1.0  # m/s: the wheels spin and slide
    assert mj.traction()["max_ratio"] > 1 and "traction" in mj.traction()["warning"]
    assert math.isfinite(mj.final_state()[0])
    json.dumps(mj.summary())


@pytest.mark.slow
def test_cli_mujoco_run_reports_the_gap():
    # Its duration (issue 35: under 10 s) is measured by hand and reported, not asserted:
    # a timed test measures the machine's load.
    _quiet(t_final=0.01)  # the robot derived and cached (first use: ~25 s)
    cmd = [sys.executable, "-m", "wmr_sym.app.cli", "simulate", "paper", "--robot", URDF]
    proc = subprocess.run(
        [*cmd, "--plant", "mujoco", "--set", "tau_max=1"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "gap to the ideal model" in proc.stdout and "slip lateral rms" in proc.stdout


def test_gap_plot_draws_both_runs(tmp_path):
    from wmr_sym.run.mujoco_plant import plot_gap

    mj = _quiet(tau_max=1.0, t_final=1.0, plant="mujoco")
    fig = plot_gap(mj, tmp_path / "gap.png")
    assert [a.get_title() for a in fig.axes][:2] == ["path of C_c", "position error"]
    assert len(fig.axes[0].lines) == 3  # the reference, the ideal run, the MuJoCo run
    assert (tmp_path / "gap.png").stat().st_size > 20_000
    with pytest.raises(wmr_sym.ScenarioError, match="plant='mujoco'"):
        plot_gap(_quiet(t_final=0.1))


def test_cli_gap_plot_needs_the_mujoco_plant(tmp_path):
    from wmr_sym.app.cli import main

    code = main(["simulate", "paper", "--gap-plot", str(tmp_path / "g.png")])
    assert code == 2 and not (tmp_path / "g.png").exists()
