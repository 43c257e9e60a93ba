"""Gains and limits that fit the robot a scenario runs on (issue 31, item 6;
wmr_sym.loop.tuning): a robot file's [gains] by the laws' gain names, the dynamic gains
otherwise scaled with the reduced mass matrix (checked against Mbar written out by hand
from the robot's parameters), [limits] as the run's tau_max / wheel_speed_max, and the
steady state the paper's scenario reaches on a robot with d != 0 (an equilibrium of the
loop worked out by hand)."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from derive.model.robot import GAINS, RobotFileError, read_robot
from wmr_sym.loop.scenario import DEFAULTS, GAIN_NAMES, SCHEMA
from wmr_sym.loop.tuning import mbar_diagonal, robot_gains, robot_limit_overrides
from wmr_sym.model.loader import parameters
from wmr_sym.run.sim import prepare, simulate


def test_robot_file_gain_names_and_rules_are_the_scenarios():
    """One list of gains: the robot file's [gains] take exactly the scenario's gain names
    (the laws' inputs k and K, as the manifest lists them), under the same sign rules."""
    assert tuple(GAINS) == GAIN_NAMES
    assert {k: SCHEMA["gains"][k].check for k in GAIN_NAMES} == GAINS


@pytest.mark.parametrize(
    "table, expected",
    [
        ("K_3 = 1.0", "gains.K_3 = 1.0: unknown field; expected one of k_x, k_y"),
        ("K_1 = -2.0", "gains.K_1 = -2.0: must be > 0"),
        ("k_phi = -1.0", "gains.k_phi = -1.0: must be >= 0"),
        ('k_x = "fast"', "gains.k_x = 'fast': must be a number"),
    ],
)
def test_bad_gains_are_one_line(tmp_path, table, expected):
    path = tmp_path / "r.toml"
    path.write_text(f'base = "fareh"\n[gains]\n{table}\n')
    with pytest.raises(RobotFileError) as info:
        read_robot(path)
    assert expected in str(info.value) and "\n" not in str(info.value)


def _mbar_by_hand(p: dict[str, float]) -> tuple[float, float]:
    """Mbar's diagonal from the parameters, written out: the total mass plus the wheels'
    spin 2 I_w / r^2; the yaw inertia about the axle midpoint C_0 (d ahead of C_c): the
    platform's I_c + m_c d^2, the wheels' 2 (I_m + m_w L^2) + their spin 2 I_w L^2 / r^2,
    and the payload's I_p + m_p ((x_p - d)^2 + y_p^2) (parallel-axis theorem)."""
    I_w = p.get("I_w", 0.0)
    m = p["m_c"] + 2 * p["m_w"] + p.get("m_p1", 0.0) + 2 * I_w / p["r"] ** 2
    I = p["I_c"] + p["m_c"] * p["d"] ** 2 + 2 * (p["I_m"] + p["m_w"] * p["L"] ** 2)
    I += 2 * I_w * p["L"] ** 2 / p["r"] ** 2
    if "m_p1" in p:
        I += p["I_p1"] + p["m_p1"] * ((p["x_p1"] - p["d"]) ** 2 + p["y_p1"] ** 2)
    return m, I


@pytest.mark.parametrize("robot", ["fareh", "fareh_loaded"])
def test_mbar_is_the_hand_written_one(robot):
    assert mbar_diagonal(robot) == pytest.approx(_mbar_by_hand(parameters(robot)), rel=1e-12)


def test_dynamic_gains_keep_the_z_loops_rates():
    """fareh -> fareh_loaded: K_i / Mbar_ii (the rates of Mbar z' = -K z, law (18)) are the
    paper robot's, Mbar by hand; the kinematic gains are kept; back on fareh nothing moves."""
    paper = prepare("paper")
    sc = paper.with_robots("fareh_loaded")
    M0, M1 = _mbar_by_hand(parameters("fareh")), _mbar_by_hand(parameters("fareh_loaded"))
    for name, i in (("K_1", 0), ("K_2", 1)):
        assert sc.gains[name] / M1[i] == pytest.approx(paper.gains[name] / M0[i], rel=1e-12)
        assert sc.gains[name] > paper.gains[name]  # the loaded robot is heavier
    for name in ("k_x", "k_y", "k_phi"):
        assert sc.gains[name] == paper.gains[name]
    assert sc.tuning["gains"]["K_1"].startswith("scaled x 1.30")
    assert sc.with_robots("fareh").gains == pytest.approx(paper.gains, rel=1e-12)
    # the record follows the run; an explicit override wins and leaves the record
    assert simulate(sc.with_overrides({"t_final": 0.1, "dt": 0.01})).settings["tuning"]
    over = sc.with_overrides({"K_1": 7.0})
    assert over.gains["K_1"] == 7.0 and "K_1" not in over.tuning["gains"]
    assert "tuning" not in simulate(prepare("paper", overrides={"t_final": 0.1})).settings


def test_plant_robot_alone_keeps_the_controllers_gains():
    """--plant-robot changes the plant, not the controller: its gains stay the scenario's."""
    sc = prepare("paper").with_robots(None, "fareh_loaded")
    assert sc.gains == DEFAULTS["gains"] and not sc.tuning


def test_limits_rule_on_a_stub_manifest(monkeypatch):
    """[limits] fill only what the scenario leaves at 0 (none); a wheel speed limit needs a
    torque limit, so without one it is not applied."""
    from wmr_sym.loop import tuning

    limits = {"torque": 1.2, "wheel_speed": 12.0}
    monkeypatch.setattr(tuning, "manifest", lambda r: {"robot": {"limits": dict(limits)}})
    none = {"tau_max": 0.0, "wheel_speed_max": 0.0}
    assert robot_limit_overrides(none, "x") == {"tau_max": 1.2, "wheel_speed_max": 12.0}
    assert robot_limit_overrides({**none, "tau_max": 3.0}, "x") == {"wheel_speed_max": 12.0}
    del limits["torque"]
    assert robot_limit_overrides(none, "x") == {}
    assert robot_limit_overrides(none, "fareh") == {}  # the paper's robot: as printed


def equilibrium(d: float, gains: dict[str, float], v_r: float, omega_r: float) -> np.ndarray:
    """The loop's steady state on the paper's circle when C_c, d behind the axle, is tracked
    with Kanayama's law: e constant in the robot frame while the robot turns at omega_r,
    z = 0. The C_c's sideways velocity -d omega_r gives, with s = sin(e_phi),
    v_r s + d omega_r = omega_r e_x, k_x e_x = omega_r e_y and k_y e_y + k_phi s = 0:
    s = -d omega_r / (v_r + omega_r^2 k_phi / (k_x k_y)). Independent of the masses."""
    k_x, k_y, k_phi = gains["k_x"], gains["k_y"], gains["k_phi"]
    s = -d * omega_r / (v_r + omega_r**2 * k_phi / (k_x * k_y))
    e_y = -k_phi * s / k_y
    return np.array([omega_r * e_y / k_x, e_y, math.asin(s)])


@pytest.mark.parametrize("robot", ["fareh", "fareh_loaded"])
def test_the_paper_run_ends_at_the_hand_worked_equilibrium(robot):
    """Scaled gains leave the kinematic loop, hence the equilibrium, as it was: the paper's
    final error is e*(d) to 1e-6 on either robot (the paper's (0.27, 7.1) mm, -5.9 mrad)."""
    sc = prepare("paper").with_robots(robot) if robot != "fareh" else prepare("paper")
    res = simulate(sc.with_overrides({"t_final": 30.0}))
    ref = sc.reference
    e_star = equilibrium(sc.params["d"], sc.gains, ref["v_r"], ref["omega_r"])
    np.testing.assert_allclose(res.e[-1], e_star, atol=1e-6)
    assert abs(e_star[1]) > 5e-3  # not a check that cannot fail: e* is far from 0


@pytest.mark.slow
def test_robot_file_gains_are_used(tmp_path):
    """A robot file's [gains] reach the run (the manifest records them); the gains it
    leaves out are scaled as without the section."""
    from wmr_sym.app.api import robot_spec

    path = tmp_path / "tuned.toml"
    path.write_text(
        textwrap.dedent(
            """
            name = "tuned"
            base = "fareh_loaded"
            [gains]
            k_x = 4.0
            K_2 = 3.0
            [limits]
            torque = 2.5
            """
        )
    )
    folder = robot_spec(str(path))
    from wmr_sym.model.loader import manifest

    assert manifest(folder)["robot"]["gains"] == {"k_x": 4.0, "K_2": 3.0}
    sc = prepare("paper").with_robots(folder)
    scaled, _ = robot_gains(dict(DEFAULTS["gains"]), "fareh", "fareh_loaded")
    assert sc.gains == {**scaled, "k_x": 4.0, "K_2": 3.0}
    assert sc.tuning["gains"]["k_x"] == "[gains]"
    assert sc.sim["tau_max"] == 2.5 and sc.sim["wheel_speed_max"] == 0.0
    res = simulate(sc)
    assert float(np.max(res.peak_torque())) <= 2.5 + 1e-9
