"""The MuJoCo plant (issue 35): the project's controller driving MuJoCo's contact dynamics of
the Pioneer-like test URDF. Skipped without mujoco (pip install "wmr-sym[mujoco]"), except
the one-line message that says how to install it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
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


def test_mujoco_plant_needs_a_urdf_robot():
    with pytest.raises(wmr_sym.ScenarioError, match="needs a robot imported from a URDF") as info:
        wmr_sym.simulate("paper", plant="mujoco", t_final=0.1)
    assert "\n" not in str(info.value)


mujoco = pytest.importorskip("mujoco")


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


@pytest.mark.slow
def test_at_one_newton_metre_it_agrees_with_the_ideal_model():
    ideal = _quiet(tau_max=1.0)
    mj = _quiet(tau_max=1.0, plant="mujoco")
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
def test_cli_mujoco_run_is_quick_and_reports_the_gap():
    _quiet(t_final=0.01)  # the robot derived and cached (first use: ~25 s)
    cmd = [sys.executable, "-m", "wmr_sym.app.cli", "simulate", "paper", "--robot", URDF]
    t0 = time.perf_counter()
    proc = subprocess.run(
        [*cmd, "--plant", "mujoco", "--set", "tau_max=1"], capture_output=True, text=True
    )
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    assert "gap to the ideal model" in proc.stdout and "slip lateral rms" in proc.stdout
    assert elapsed < 10.0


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
