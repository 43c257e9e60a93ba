"""Gains and limits that fit the robot a scenario runs on (issue 31, item 6).

A scenario's gains are tuned for its robot (the paper's Section V gains for Table I's). Run
on another robot (``--robot``, ``Scenario.with_robots``), the controller gets:

* the **gains** of the robot file's ``[gains]`` section where it gives them (the names of
  the laws' gain inputs k = [k_x, k_y, k_phi], K = [K_1, K_2], as every manifest lists
  them: :data:`wmr_sym.loop.scenario.GAIN_NAMES`);
* for every other gain, the scenario's, **scaled to keep its closed loop's rates**:

  - the kinematic gains k_x, k_y, k_phi unchanged: the kinematic loop of law (14) (or
    Kanayama's) is written in the error coordinates (13) and its rates, k_x and v_r k_y,
    v_r k_phi at the linearisation about e = 0, depend on the gains and the reference only,
    not on the robot's parameters;
  - the dynamic gains K_i scaled with the reduced mass matrix: law (18) gives the velocity
    error z = V - V_c the dynamics Mbar z' = -K z (V_z = z^T Mbar z / 2, V_z' = -z^T K z),
    whose rates are K_i / Mbar_ii; so K_i' = K_i Mbar'_ii / Mbar_ii, Mbar and Mbar' the two
    robots' Mbar of (10) (the generated ``reduced_dynamics`` at the robots' defaults;
    Mbar_11 = the total mass, Mbar_22 = the yaw inertia about the axle midpoint plus the
    wheels' spin terms). Off-diagonal terms of Mbar (a payload off the heading axis) are
    left out of the rule.

  On the same robot the factors are 1: the paper's run is unchanged.

* the **limits** of the plant robot's ``[limits]`` (``robot import`` reads them from a URDF's
  ``<limit effort velocity>``): ``torque`` becomes ``sim.tau_max`` and ``wheel_speed``
  ``sim.wheel_speed_max`` where the scenario gives none (0); a limit the scenario sets
  itself is kept, and ``--set`` / keyword overrides, applied after the robot, replace
  either. A wheel speed limit needs a torque limit (the motors' envelope is drawn from
  it): without one it is not applied (an override ``tau_max = 0`` removes the robot's
  wheel speed limit with it), and the run's limit line (:mod:`wmr_sym.run.limits`) still
  says when it is exceeded.

What was done is recorded in the run's settings (``settings['tuning']``).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np

from wmr_sym.model.loader import PAPER_ROBOT, load, manifest, parameters

#: the dynamic gains and the diagonal entry of Mbar whose rate K_i / Mbar_ii each keeps
DYNAMIC = {"K_1": 0, "K_2": 1}

__all__ = ["DYNAMIC", "mbar_diagonal", "robot_gains", "robot_limit_overrides", "tuned"]


@cache
def mbar_diagonal(robot: str) -> tuple[float, float]:
    """(Mbar_11, Mbar_22) of the robot's reduced dynamics (10) at its default parameters
    (kg, kg m^2): the generated ``reduced_dynamics``, at q = 0 (Mbar does not depend on q)."""
    p = list(parameters(robot).values())
    out = load("reduced_dynamics", robot)(q=[0.0, 0.0, 0.0], V=[0.0, 0.0], p=p)
    M = np.asarray(out["Mbar"], dtype=float)
    return float(M[0, 0]), float(M[1, 1])


def _file_gains(robot: str) -> dict[str, float]:
    if str(robot) == PAPER_ROBOT:
        return {}
    return {k: float(v) for k, v in manifest(robot)["robot"].get("gains", {}).items()}


def robot_gains(
    gains: dict[str, float], from_robot: str, to_robot: str
) -> tuple[dict[str, float], dict[str, str]]:
    """The gains ``gains`` (tuned for ``from_robot``) for ``to_robot``, and per gain where its
    value comes from: ``"[gains]"`` (the robot file), ``"scaled x F"`` (a K_i scaled by F,
    the module docstring's rule) or ``"kept"``."""
    own = _file_gains(to_robot)
    out, how = dict(gains), {}
    if str(from_robot) == str(to_robot):
        return out, {}
    M0, M1 = mbar_diagonal(str(from_robot)), mbar_diagonal(str(to_robot))
    for name in gains:
        if name in own:
            out[name], how[name] = own[name], "[gains]"
        elif name in DYNAMIC:
            i = DYNAMIC[name]
            factor = M1[i] / M0[i]
            out[name], how[name] = float(gains[name]) * factor, f"scaled x {factor:.4g}"
        else:
            how[name] = "kept"
    return out, how


def robot_limit_overrides(sim: dict[str, Any], plant_robot: str) -> dict[str, float]:
    """``sim.tau_max`` / ``sim.wheel_speed_max`` from the plant robot's ``[limits]`` where
    ``sim`` gives none (see the module docstring)."""
    if str(plant_robot) == PAPER_ROBOT:
        return {}
    limits = manifest(plant_robot)["robot"].get("limits", {})
    out: dict[str, float] = {}
    if "torque" in limits and not float(sim["tau_max"]):
        out["tau_max"] = float(limits["torque"])
    has_torque = float(sim["tau_max"]) > 0 or "tau_max" in out
    if "wheel_speed" in limits and not float(sim["wheel_speed_max"]) and has_torque:
        out["wheel_speed_max"] = float(limits["wheel_speed"])
    return out


def tuned(
    gains: dict[str, float],
    sim: dict[str, Any],
    from_robot: str,
    to_robot: str | None,
    plant_robot: str,
) -> tuple[dict[str, float], dict[str, Any], dict[str, Any]]:
    """(gains, sim, record) of a scenario moved from ``from_robot`` to controller robot
    ``to_robot`` (None: the controller is unchanged) and plant robot ``plant_robot``;
    ``record`` is what ``settings['tuning']`` shows (empty when nothing changed)."""
    record: dict[str, Any] = {}
    if to_robot is not None:
        gains, how = robot_gains(gains, from_robot, to_robot)
        if how:
            record["gains"] = how
    limits = robot_limit_overrides(sim, plant_robot)
    if limits:
        sim = {**sim, **limits}
        record["limits"] = {k: f"{v:g} from the robot file's [limits]" for k, v in limits.items()}
    return gains, sim, record
