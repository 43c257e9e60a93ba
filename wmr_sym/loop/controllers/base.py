"""The interface every controller implements (:class:`Controller`), and what a controller
that runs its own loop hands back (:class:`SampledRun`).

A controller is either a **law**, a torque tau(q, V, q_r, V_r, Vdot_r, k, K, p, a) in
CasADi that :func:`wmr_sym.loop.closed_loop.closed_loop` puts into the closed loop (the
batch, the sweeps and every integrator then run it), or it **runs its own loop**
(:attr:`Controller.run`, e.g. the NMPC: a solver at each sample, the plant integrated in
between) and returns the states and torques on the output grid; ``simulate`` wraps either
into a :class:`~wmr_sym.run.results.SimResult`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.model.loader import PAPER_ROBOT, GeneratedFileError, load


def generated(name: str, robot: str = PAPER_ROBOT) -> ca.Function:
    """The generated CasADi function ``name`` of ``robot`` (GeneratedFileError when absent)."""
    try:
        return load(name, robot=robot)
    except KeyError:
        raise GeneratedFileError(
            f"the generated function {name!r} does not exist yet; regenerate with: wmr-sym derive"
        ) from None


@dataclass
class SampledRun:
    """What a controller that runs its own loop returns: the closed loop's state ``X``
    (grid points x 8, the layout of :data:`wmr_sym.loop.closed_loop.X_NAMES`) and the
    applied torque ``U`` (grid points x 2) on the output grid, the integrator's ``info``
    (``settings["integrator"]``) and its name ``plugin``, settings that replace or extend
    simulate's (``law``, ``gains_used``, its own section), extra timing phases, and the
    wall-clock instants the set-up and the integration ended; ``U_cmd``: the commanded
    torque where the plant applied another (its motors' envelope, ``sim.wheel_speed_max``),
    None when it applied ``U``."""

    X: np.ndarray
    U: np.ndarray
    plugin: str
    info: dict[str, Any]
    settings: dict[str, Any]
    timing: dict[str, float]
    t_setup: float
    t_done: float
    U_cmd: np.ndarray | None = None


@dataclass(frozen=True)
class Controller:
    """A controller ``simulate`` can run, registered by ``name`` (``sim.variant``).

    ``law``: the generated function whose torque the closed loop applies (its inputs are
    those of ``dynamic_control_at``); ``k_phi``: whether the law sees the gain k_phi
    (False: it is held at 0, as the printed law (14)). A controller with ``run`` runs its
    own loop instead; ``series_from`` names the law whose closed loop evaluates its derived
    series (V_c, z, W, ...) as diagnostics.
    """

    name: str
    law: str = "dynamic_control_at"
    k_phi: bool = True
    run: Callable[..., SampledRun] | None = field(default=None, repr=False)
    series_from: str = ""

    @property
    def loop_variant(self) -> str:
        """The controller whose closed loop ``simulate`` builds for this one."""
        return self.series_from or self.name

    def gains_used(self, k: Sequence[float]) -> list[float]:
        """[k_x, k_y, k_phi] as the law sees them (numbers)."""
        return [float(k[0]), float(k[1]), float(k[2]) if self.k_phi else 0.0]

    def gains_symbolic(self, k: ca.SX) -> ca.SX:
        """[k_x, k_y, k_phi] as the law sees them (the closed loop's SX gains)."""
        return k if self.k_phi else ca.vertcat(k[0], k[1], 0.0)

    def torque(self, robot: str, **args: ca.SX) -> ca.SX:
        """The commanded torque [tau_r, tau_l] of the law on ``robot``'s model; ``args``:
        q, V, q_r, V_r, Vdot_r, k (as the law sees them), K, p, a."""
        return generated(self.law, robot)(**args)["tau"]
