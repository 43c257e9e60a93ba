"""Whether a run asked more of a robot than it can give (one line each, for the summary).

A robot other than the paper's runs the paper's scenario with the paper's gains, which can
ask for torques no motor of that robot gives (155 N m of a 1 kg robot). After a run:

- **motor limits**: the robot file's ``[limits] torque`` (N m per wheel) and ``wheel_speed``
  (rad/s), which ``robot import`` reads from the URDF's ``<limit effort velocity>``; a run
  whose peak exceeds one says so;
- **traction**, when the file gives no torque limit: a wheel cannot push on the ground with
  more than the friction force mu N, N the static load it carries (the caster's share
  included, ``sim.mu``, ``sim.caster_behind``: :mod:`wmr_sym.run.traction`), so a torque
  above mu N r would spin the wheels, which the rolling model (no slip) leaves out (every
  run's settings carry ``mu``: one traction model, :mod:`wmr_sym.run.traction`'s).

The paper's robot runs the paper's scenario as printed: no line (its 152 N m at t = 0 is
Section V's figure).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from wmr_sym.model.loader import PAPER_ROBOT, manifest


def robot_limits(robot: str | None) -> dict[str, float]:
    """The ``[limits]`` of a derived robot's file (empty for none or the paper's robot)."""
    if robot is None or str(robot) == PAPER_ROBOT:
        return {}
    return dict(manifest(robot)["robot"].get("limits", {}))


def limit_warnings(
    settings: dict[str, Any],
    peak_torque: Callable[[], np.ndarray],
    peak_wheel_speed: Callable[[], float],
) -> list[str]:
    """One line per limit the run exceeded on its plant robot (none for the paper's robot).
    The peaks are callables: nothing is computed for the paper's robot, and the wheel speeds
    only for a robot with a wheel speed limit."""
    robot = settings.get("plant_robot")
    if robot is None or str(robot) == PAPER_ROBOT:
        return []
    limits = robot_limits(robot)
    plant = settings.get("plant", {})
    peak = peak_torque()
    tau = float(np.max(peak)) if np.size(peak) else 0.0
    out = []
    if "torque" in limits:
        if tau > limits["torque"] * (1 + 1e-9):
            out.append(
                f"warning: peak torque {tau:.4g} N m exceeds this robot's motor limit "
                f"{limits['torque']:g} N m ([limits] torque): set sim.tau_max = "
                f"{limits['torque']:g} to saturate at it, or lower the gains"
            )
    elif "mu" in settings and {"m_c", "m_w", "L", "d", "r"} <= set(plant):
        from wmr_sym.run.traction import traction_summary  # the loads of every run's summary

        tr = traction_summary(settings, peak)
        if tr["max_ratio"] > 1:
            j = ("right", "left").index(tr["wheel"])
            out.append(
                f"warning: peak torque {float(peak[j]):.4g} N m is {tr['max_ratio']:.3g} x what "
                f"the ground can take ({tr['limit_torque'][j]:.3g} N m at the {tr['wheel']} "
                f"wheel: mu = {tr['mu']:g} times its static load {tr['normal_load'][j]:.3g} N, "
                "the caster's share included): its wheels would slip, which the model leaves "
                "out; give the robot file [limits] torque and set sim.tau_max, or lower the gains"
            )
    speed = peak_wheel_speed() if "wheel_speed" in limits else 0.0
    if "wheel_speed" in limits and speed > limits["wheel_speed"] * (1 + 1e-9):
        out.append(
            f"warning: peak wheel speed {speed:.4g} rad/s exceeds this robot's limit "
            f"{limits['wheel_speed']:g} rad/s ([limits] wheel_speed): set sim.wheel_speed_max"
        )
    return out
