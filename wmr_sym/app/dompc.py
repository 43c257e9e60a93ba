"""do-mpc on the generated model (issue 35): :func:`to_dompc` returns a ready do-mpc model
of a scenario's robot, and the project's NMPC problem set up on it, so that do-mpc's closed
loop is a dozen lines::

    d = wmr_sym.to_dompc("paper", point="axle", tau_max=20)
    mpc, sim = d.mpc(), d.simulator()
    x = d.x0
    mpc.x0 = sim.x0 = x
    mpc.set_initial_guess()
    for _ in range(d.steps):
        x = sim.make_step(mpc.make_step(x))

The model is discrete (``model_type = "discrete"``): states ``q = [x, y, phi]`` (C_c) and
``V = [v, omega]``, input ``tau = [tau_R, tau_L]``, the next state one sampling period
``nmpc.sampling`` on by ``nmpc.rk4_steps`` classical RK4 steps of the generated
``kinematics`` (7) and ``forward_dynamics`` (10), the controller robot's parameters filled
in as numbers; the reference pose ``q_r`` and velocities ``V_r`` are time-varying
parameters (``tvp``), read off the scenario's reference integrated over the run and the
horizon after it. The expression ``e`` is the Kanayama error (12) of the tracked point.
:meth:`DompcSetup.mpc` sets the objective, horizon and torque bound of the project's NMPC
(:mod:`wmr_sym.loop.controllers.nmpc`: the same stage cost times h, terminal cost and
``|tau| <= sim.tau_max``; the wheel speed bound is not carried over); IPOPT's tolerance
and iteration limit are the scenario's. do-mpc is optional: ``pip install do-mpc``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.app.api import with_robots
from wmr_sym.loop.closed_loop import cvodes_options, rk4_step
from wmr_sym.loop.errors import ScenarioError
from wmr_sym.loop.reference import make_reference
from wmr_sym.loop.scenario import Scenario
from wmr_sym.model.loader import load
from wmr_sym.run.sim import prepare

INSTALL = "to_dompc needs do-mpc: pip install do-mpc"

__all__ = ["INSTALL", "DompcSetup", "to_dompc"]


def _do_mpc():
    try:
        import do_mpc
    except ImportError:
        raise ScenarioError(INSTALL) from None
    return do_mpc


@dataclass
class DompcSetup:
    """A do-mpc model of a scenario and the project's NMPC on it (see the module)."""

    model: Any  # do_mpc.model.Model, set up
    scenario: Scenario
    h: float  # sampling period (s)
    n_horizon: int
    x0: np.ndarray  # [x, y, phi, v, omega](0), the do-mpc state's order
    q_r: np.ndarray = field(repr=False)  # (3, samples): the reference pose every h
    V_r: np.ndarray = field(repr=False)  # (2, samples)

    @property
    def steps(self) -> int:
        """Sampling periods in the scenario's ``t_final``."""
        return max(1, int(math.ceil(float(self.scenario.sim["t_final"]) / self.h - 1e-9)))

    def _index(self, t_now: Any) -> int:
        return int(round(float(np.asarray(t_now).ravel()[0]) / self.h))

    def mpc(self) -> Any:
        """A ``do_mpc.controller.MPC`` with the project's NMPC problem, set up."""
        do_mpc = _do_mpc()
        nm, sim = self.scenario.nmpc, self.scenario.sim
        mpc = do_mpc.controller.MPC(self.model)
        mpc.settings.n_horizon = self.n_horizon
        mpc.settings.t_step = self.h
        mpc.settings.state_discretization = "discrete"
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": 0,
            "ipopt.tol": float(nm["tol"]),
            "ipopt.max_iter": int(nm["max_iter"]),
        }
        m = self.model
        e = m.aux["e"]
        Q = ca.DM([nm["q_x"], nm["q_y"], nm["q_phi"]])
        Qf = ca.DM([nm["qf_x"], nm["qf_y"], nm["qf_phi"]])
        R_V = ca.DM([nm["r_v"], nm["r_omega"]])
        dv = m.x["V"] - m.tvp["V_r"]
        tau = m.u["tau"]
        stage = ca.dot(Q * e, e) + float(nm["r_tau"]) * ca.dot(tau, tau) + ca.dot(R_V * dv, dv)
        mpc.set_objective(lterm=self.h * stage, mterm=ca.dot(Qf * e, e))
        mpc.set_rterm(tau=0.0)
        tau_max = float(sim["tau_max"])
        if tau_max > 0:
            mpc.bounds["lower", "_u", "tau"] = -tau_max
            mpc.bounds["upper", "_u", "tau"] = tau_max
        template = mpc.get_tvp_template()
        last = self.q_r.shape[1] - 1

        def tvp(t_now):
            k = self._index(t_now)
            for j in range(self.n_horizon + 1):
                i = min(k + j, last)
                template["_tvp", j, "q_r"] = self.q_r[:, i]
                template["_tvp", j, "V_r"] = self.V_r[:, i]
            return template

        mpc.set_tvp_fun(tvp)
        mpc.setup()
        return mpc

    def simulator(self) -> Any:
        """A ``do_mpc.simulator.Simulator`` of the same discrete model (the reference as
        its time-varying parameters), set up."""
        do_mpc = _do_mpc()
        sim = do_mpc.simulator.Simulator(self.model)
        sim.set_param(t_step=self.h)
        template = sim.get_tvp_template()
        last = self.q_r.shape[1] - 1

        def tvp(t_now):
            i = min(self._index(t_now), last)
            template["q_r"] = self.q_r[:, i]
            template["V_r"] = self.V_r[:, i]
            return template

        sim.set_tvp_fun(tvp)
        sim.setup()
        return sim


def to_dompc(
    scenario: str | Path | Scenario = "paper",
    point: str | None = None,
    *,
    robot: str | Path | None = None,
    **overrides: Any,
) -> DompcSetup:
    """The scenario's robot as a do-mpc model and the project's NMPC on it
    (:class:`DompcSetup`; the module docstring has the closed loop). ``robot`` and the
    overrides as in :func:`wmr_sym.simulate` (``tau_max=20``, ``horizon=0.5``, ...);
    ``point`` the tracked point (``com`` | ``axle``)."""
    do_mpc = _do_mpc()
    sc = scenario
    if robot is not None:
        sc = with_robots(prepare(scenario), robot)
    sc = prepare(sc, None, point, overrides)
    nm = sc.nmpc
    h = float(nm["sampling"])
    n = int(round(float(nm["horizon"]) / h))
    rk4 = int(nm["rk4_steps"])
    p = np.asarray(sc.p, dtype=float)
    a = 0.0 if sc.sim["point"] == "com" else float(sc.params["d"])

    # the reference every h over the run and one horizon after it
    count = int(math.ceil(float(sc.sim["t_final"]) / h - 1e-9)) + n + 1
    q_r, V_r = _reference_samples(sc, h, count)

    model = do_mpc.model.Model("discrete", "SX")
    q = model.set_variable("_x", "q", (3, 1))
    V = model.set_variable("_x", "V", (2, 1))
    tau = model.set_variable("_u", "tau", (2, 1))
    qr = model.set_variable("_tvp", "q_r", (3, 1))
    model.set_variable("_tvp", "V_r", (2, 1))
    kin, dyn = load("kinematics", robot=sc.robot), load("forward_dynamics", robot=sc.robot)

    def f(_t, z, u):
        qdot = kin(q=z[0:3], V=z[3:5], p=p)["qdot"]
        vdot = dyn(q=z[0:3], V=z[3:5], tau=u, p=p)["Vdot"]
        return ca.vertcat(qdot, vdot)

    z = ca.vertcat(q, V)
    for _ in range(rk4):
        z = rk4_step(f, 0.0, z, h / rk4, tau)
    q_p = load("tracked_point")(q=q, a=a)["q_P"]
    model.set_expression("e", load("tracking_error")(q=q_p, q_r=qr)["e"])
    model.set_rhs("q", z[0:3])
    model.set_rhs("V", z[3:5])
    model.setup()
    x0 = np.array([*sc.q0, *sc.V0], dtype=float)
    return DompcSetup(model, sc, h, n, x0, q_r, V_r)


def _reference_samples(sc: Scenario, h: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference pose (3, count) and velocities (2, count) at t = 0, h, 2h, ...: its
    unicycle kinematics integrated by CVODES at the scenario's tolerances."""
    ref = make_reference(sc)
    t, qr, rp = ca.SX.sym("t"), ca.SX.sym("q_r", 3), ca.SX.sym("rp", ref.n)
    V = ref.build(t, rp)[0]
    ode = ca.vertcat(V[0] * ca.cos(qr[2]), V[0] * ca.sin(qr[2]), V[1])
    times = h * np.arange(count)
    opts = cvodes_options(sc.sim["abstol"], sc.sim["reltol"])
    dae = {"t": t, "x": qr, "p": rp, "ode": ode}
    F = ca.integrator("reference", "cvodes", dae, 0.0, times[1:].tolist(), opts)
    traj = np.array(F(x0=ref.pose0, p=ref.values)["xf"])
    pose = np.hstack([np.asarray(ref.pose0, dtype=float)[:, None], traj])
    vel = ca.Function("V_r", [t, rp], [V]).map(count)
    return pose, np.array(vel(times.reshape(1, -1), ref.values))
