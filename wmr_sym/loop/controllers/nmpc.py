"""Nonlinear model predictive control (``variant = "nmpc"``) on the generated robot model.

The controller predicts with the same generated functions the Lyapunov laws are built on:
``kinematics`` (7) and ``forward_dynamics`` (10) of the *controller's robot* with the
controller's parameters ``[params]``, the tracked point ``tracked_point`` (a = 0 for
``com``, a = d for ``axle``) and the Kanayama error ``tracking_error`` (12). Each sampling
period h (``nmpc.sampling``) it solves, with IPOPT through CasADi's ``nlpsol``,

    min  sum_{j<N} h [e_j' Q e_j + r_tau |tau_j|^2 + (V_j - V_r,j)' R_V (V_j - V_r,j)]
         + e_N' Q_f e_N
    s.t. X_0 = measured state, X_{j+1} = RK4(X_j, tau_j) (``nmpc.rk4_steps`` steps of h),
         |tau_j| <= tau_max per wheel (``sim.tau_max``; 0 = unbounded),
         |W(X_j)| <= W_max for j = 1..N, W = [omega_R, omega_L] the wheel speeds
         (``wheel_speeds``; ``sim.wheel_speed_max``; 0 = no such constraint),

over N = horizon / h intervals (multiple shooting: the states X_j are decision variables
tied by the equality constraints). e_j is the error of the tracked point against the
reference pose at t + j h, V_r,j the reference velocities there. The NLP is built once per
structure (robot, N, h, RK4 steps, solver options) with every number (state, reference
samples, model parameters, weights) as its parameter vector, and reused at every sample;
each solve is warm-started from the previous solution shifted by one interval (primal and
dual). A solve whose IPOPT status is neither ``Solve_Succeeded`` nor
``Solved_To_Acceptable_Level`` (or whose solution is not finite) counts as a failure, and
the controller applies the previous plan shifted by one interval instead (zero torque when
there is none yet). The applied torque is clipped to +-tau_max (IPOPT may relax a bound by
~1e-8 relative), so |tau| <= tau_max holds exactly.

Between samples the *plant* (the scenario's plant robot with ``[plant]``'s parameters, the
one the simulator integrates, with the reference pose in the state as there) runs open loop
under the zero-order-hold torque (:func:`wmr_sym.loop.controllers.sampled.zoh_loop`, the
digital laws' loop too), integrated from sample to sample and output time to output time
by classical RK4 in steps of at most :data:`PLANT_STEP` (1 ms; without a wheel speed limit
the plant is not stiff), each segment also run in steps twice as long and redone with the
steps halved while the two differ by more than ``PLANT_TOL`` (restarting CVODES at every
segment accumulated ~1e-6 m of error over 10 s); under a wheel speed limit, whose motor
line is stiff, by CVODES, each segment again at looser tolerances. The sum of the
accepted differences, an upper estimate of the error, is
``settings["integrator"]["error_estimate"]``.
``simulate`` makes of it a normal :class:`~wmr_sym.run.results.SimResult` on the scenario's
output grid; its ``settings["nmpc"]`` holds the NMPC settings and solve statistics (see
:func:`run_nmpc`). The controller plugs in through the registry
(:mod:`wmr_sym.loop.controllers`) as :data:`CONTROLLERS`.
The series the Lyapunov laws define (``V_c``, ``z``, ``W``, ``Vz``, ``Wc``) are evaluated
with the scenario's gains as diagnostics, as for the other variants; ``tau_cmd`` is the
NMPC's torque and ``tau`` the one the plant's motors applied: the same, except under
``sim.wheel_speed_max`` where their envelope cuts it near the limit.
The computational delay can be modelled, deterministically (``nmpc.delay`` = 1; the
studies' NMPC rows): the torque computed from the state sampled at t_k acts from t_k + h
to t_k + 2 h (zero torque over the first period), the NLP solved from the state the
controller's model predicts for t_k + h under the torque in force, against the reference
from t_k + h: the standard one-period delay of a digital controller, which gives each
solve a full period. The default, 0, applies each torque at the instant its state was
sampled (no time for the solve).
The statistics count the solves longer than the sampling period (``missed``): a real-time
controller would have missed its deadline there; the simulation waits for each solve, so
the measured solve times are reported beside the result and never enter it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from wmr_sym.loop.closed_loop import ClosedLoop, inverse_limit, rk4_step
from wmr_sym.loop.controllers.base import Controller, SampledRun
from wmr_sym.loop.controllers.sampled import PLANT_STEP, zoh_loop
from wmr_sym.model.interrupt import deferred_interrupt
from wmr_sym.model.loader import load, parameters

if TYPE_CHECKING:
    from wmr_sym.loop.scenario import Scenario

#: IPOPT return statuses that count as a successful solve.
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
N_STATE, N_U = 5, 2  # [x, y, phi, v, omega] of C_c; [tau_r, tau_l]
__all__ = [
    "CONTROLLERS",
    "SUCCESS",
    "NmpcSolver",
    "nmpc_solver",
    "run_nmpc",
    "shift",
    "solve_statistics",
]


# --------------------------------------------------------------------------------------
# The NLP, built once per structure
# --------------------------------------------------------------------------------------
@dataclass
class NmpcSolver:
    """The parametric multiple-shooting NLP of one structure and its IPOPT solver.

    ``n``: intervals of the horizon; ``h``: sampling period (s); ``rk4_steps``: RK4 steps
    per interval in the prediction. The parameter vector is
    ``[x0 (5), q_r (3 x (n+1)), V_r (2 x (n+1)), p (robot), a, Q (3), Q_f (3), r_tau, R_V (2),
    w_inv]`` (column-major blocks, SI units: m, rad, m/s, rad/s; weights as in the module
    docstring; w_inv = 1 / sim.wheel_speed_max). ``wheel_limit``: the NLP has the
    constraints -1 <= w_inv W(X_j) <= 1 (j = 1..n), after the n + 1 state equalities.
    """

    robot: str
    n: int
    h: float
    rk4_steps: int
    max_iter: int
    tol: float
    wheel_limit: bool = False
    n_p: int = 0
    solver: ca.Function | None = field(default=None, repr=False)
    step: ca.Function | None = field(default=None, repr=False)  # (x, tau, p) -> x after h
    build_s: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        t0 = time.perf_counter()
        self.n_p = len(parameters(self.robot))
        kin, dyn = load("kinematics", robot=self.robot), load("forward_dynamics", robot=self.robot)
        point, error = load("tracked_point"), load("tracking_error")
        n, h = self.n, self.h

        x, u, p = ca.SX.sym("x", N_STATE), ca.SX.sym("tau", N_U), ca.SX.sym("p", self.n_p)
        qdot = kin(q=x[0:3], V=x[3:5], p=p)["qdot"]
        vdot = dyn(q=x[0:3], V=x[3:5], tau=u, p=p)["Vdot"]
        f = ca.Function("model", [x, u, p], [ca.vertcat(qdot, vdot)])
        xs, hs = x, h / self.rk4_steps
        for _ in range(self.rk4_steps):
            xs = rk4_step(lambda _t, z, uu, pp: f(z, uu, pp), 0.0, xs, hs, u, p)
        self.step = ca.Function("rk4_interval", [x, u, p], [xs], ["x", "tau", "p"], ["xf"])

        sizes = {"x0": N_STATE, "q_r": 3 * (n + 1), "V_r": 2 * (n + 1), "p": self.n_p}
        sizes.update({"a": 1, "Q": 3, "Qf": 3, "r_tau": 1, "R_V": 2, "w_inv": 1})
        par = {k: ca.SX.sym(k, s) for k, s in sizes.items()}
        P = ca.vertcat(*par.values())
        q_r, V_r = ca.reshape(par["q_r"], 3, n + 1), ca.reshape(par["V_r"], 2, n + 1)
        X, U = ca.SX.sym("X", N_STATE, n + 1), ca.SX.sym("U", N_U, n)

        def err(j: int) -> ca.SX:
            q_p = point(q=X[0:3, j], a=par["a"])["q_P"]
            return error(q=q_p, q_r=q_r[:, j])["e"]

        cost, g = 0, [X[:, 0] - par["x0"]]
        for j in range(n):
            e, dv = err(j), X[3:5, j] - V_r[:, j]
            cost += h * (
                ca.dot(par["Q"] * e, e)
                + par["r_tau"] * ca.dot(U[:, j], U[:, j])
                + ca.dot(par["R_V"] * dv, dv)
            )
            g.append(X[:, j + 1] - self.step(X[:, j], U[:, j], par["p"]))
        e = err(n)
        cost += ca.dot(par["Qf"] * e, e)
        if self.wheel_limit:  # |W(X_j)| <= W_max on the predicted states
            wheels = load("wheel_speeds", robot=self.robot)
            g += [par["w_inv"] * wheels(V=X[3:5, j], p=par["p"])["W"] for j in range(1, n + 1)]
        # w interleaves [X_0, U_0, X_1, U_1, ..., X_N]: a banded KKT system
        w = ca.vertcat(*(ca.vertcat(X[:, j], U[:, j]) for j in range(n)), X[:, n])
        nlp = {"x": w, "p": P, "f": cost, "g": ca.vertcat(*g)}
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": float(self.tol),
            # warm start from the shifted previous solution, primal and dual
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-3,
        }
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        cold = {k: v for k, v in opts.items() if "warm_start" not in k and "mu_init" not in k}
        self._cold_opts = cold
        self._cold: ca.Function | None = None
        self._nlp = nlp
        self.build_s = time.perf_counter() - t0

    def g_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg): 0 for the state equalities, [-1, 1] for the wheel speed rows."""
        n_eq, n_wheel = (self.n + 1) * N_STATE, 2 * self.n if self.wheel_limit else 0
        lo = np.concatenate([np.zeros(n_eq), -np.ones(n_wheel)])
        return lo, np.concatenate([np.zeros(n_eq), np.ones(n_wheel)])

    @property
    def n_w(self) -> int:
        """Number of decision variables, 7 n + 5."""
        return (N_STATE + N_U) * self.n + N_STATE

    def cold_solver(self) -> ca.Function:
        """The same NLP with IPOPT's default (cold) initialisation, for comparison."""
        if self._cold is None:
            self._cold = ca.nlpsol("nmpc_cold", "ipopt", self._nlp, self._cold_opts)
        return self._cold

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(X (5, n+1), U (2, n)) of a decision vector."""
        w = np.asarray(w, dtype=float).ravel()
        body = w[: (N_STATE + N_U) * self.n].reshape(self.n, N_STATE + N_U)
        X = np.vstack([body[:, :N_STATE], w[-N_STATE:]]).T
        return X, body[:, N_STATE:].T

    def pack_w(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The decision vector of (X (5, n+1), U (2, n)), interleaved as the NLP orders it."""
        body = np.hstack([X[:, : self.n].T, U.T]).ravel()
        return np.concatenate([body, X[:, self.n]])


_SOLVERS: dict[tuple, NmpcSolver] = {}
_SOLVERS_LOCK = threading.Lock()


def nmpc_solver(
    robot: str,
    n: int,
    h: float,
    rk4_steps: int,
    max_iter: int,
    tol: float,
    wheel_limit: bool = False,
) -> NmpcSolver:
    """The cached :class:`NmpcSolver` of this structure (built on first use, ~0.1-1 s)."""
    key = (robot, int(n), float(h), int(rk4_steps), int(max_iter), float(tol), bool(wheel_limit))
    with _SOLVERS_LOCK:
        s = _SOLVERS.get(key)
        if s is None:
            s = _SOLVERS[key] = NmpcSolver(robot, *key[1:])
    return s


def shift(s: NmpcSolver, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The plan ``w`` moved one interval on: X_1..X_N, U_1..U_{N-1}, the last control held
    and the last state predicted one more interval with it (model parameters ``p``)."""
    X, U = s.unpack(w)
    x_last = np.array(s.step(X[:, -1], U[:, -1], p)).ravel()
    X2 = np.hstack([X[:, 1:], x_last[:, None]])
    return s.pack_w(X2, np.hstack([U[:, 1:], U[:, -1:]]))


def _shift_multipliers(
    s: NmpcSolver, lam_x: np.ndarray, lam_g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The multipliers of a plan moved one interval on (the last one repeated)."""
    X, U = s.unpack(lam_x)
    lx = s.pack_w(np.hstack([X[:, 1:], X[:, -1:]]), np.hstack([U[:, 1:], U[:, -1:]]))
    lam_g = np.asarray(lam_g, dtype=float)
    n_eq = (s.n + 1) * N_STATE
    G = lam_g[:n_eq].reshape(s.n + 1, N_STATE)
    parts = [G[1:], G[-1:]]
    if s.wheel_limit:  # the wheel speed rows of X_1..X_N
        Wg = lam_g[n_eq:].reshape(s.n, 2)
        parts += [Wg[1:], Wg[-1:]]
    return lx, np.concatenate([a.ravel() for a in parts])


def solve_statistics(
    times_ms: Sequence[float], iterations: Sequence[int], failures: int, period: float = math.nan
) -> dict:
    """Median, 95th percentile and max of the solve times (ms) and iteration counts; with
    the sampling ``period`` (s), ``period_ms`` and ``missed``: how many solves took longer
    than the period (a real-time controller would have missed its deadline there)."""
    t = np.asarray(times_ms, dtype=float)
    it = np.asarray(iterations, dtype=float)
    period_ms = 1e3 * float(period)
    missed = int(np.count_nonzero(t > period_ms)) if math.isfinite(period_ms) else -1
    if t.size == 0:
        nan = math.nan
        return {
            "solves": 0,
            "failures": int(failures),
            "solve_ms": {"median": nan, "p95": nan, "max": nan},
            "period_ms": period_ms,
            "missed": 0,
        }
    return {
        "solves": int(t.size),
        "failures": int(failures),
        "period_ms": period_ms,
        "missed": missed,
        "solve_ms": {
            "median": float(np.median(t)),
            "p95": float(np.percentile(t, 95)),
            "max": float(np.max(t)),
            "total": float(np.sum(t)),
        },
        "iterations": {
            "median": float(np.median(it)),
            "max": int(np.max(it)),
            "total": int(np.sum(it)),
        },
    }


# --------------------------------------------------------------------------------------
# The closed loop: plant between samples, the controller at each sample
# --------------------------------------------------------------------------------------
def _reference_table(ref: Any, sc: Any, h: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference pose (3, count) and velocities (2, count) at the times 0, h, 2h, ...: the
    reference kinematics integrated by the plant's RK4 (steps of at most
    :data:`PLANT_STEP`), as the simulated state integrates them. A csv path ends at its
    last sample: past sim.t_final the reference keeps its final velocities."""
    t, qr, rp = ca.SX.sym("t"), ca.SX.sym("q_r", 3), ca.SX.sym("rp", ref.n)
    t_end = float(sc.sim["t_final"])
    vel = ca.Function("V_r", [t, rp], [ref.build(t, rp)[0]])
    V_r = vel(ca.fmin(t, t_end), rp) if ref.kind == "csv" else vel(t, rp)
    f = ca.Function(
        "reference_ode",
        [t, qr, rp],
        [ca.vertcat(V_r[0] * ca.cos(qr[2]), V_r[0] * ca.sin(qr[2]), V_r[1])],
    )
    m = 2 * max(1, math.ceil(h / (2 * PLANT_STEP) - 1e-9))
    z = ca.SX.sym("z", 4)  # [q_r; t]
    x, hh = z[:3], h / m
    for i in range(m):
        x = rk4_step(f, z[3] + i * hh, x, hh, rp)
    step = ca.Function("reference_step", [z, rp], [ca.vertcat(x, z[3] + h)])
    traj = np.array(step.mapaccum(count - 1)(np.concatenate([ref.pose0, [0.0]]), ref.values))
    pose = np.hstack([ref.pose0[:, None], traj[:3]])
    vel_m = ca.Function("V_r_held", [t, rp], [V_r]).map(count)
    return pose, np.array(vel_m(h * np.arange(count).reshape(1, -1), ref.values))


@dataclass
class _Run:
    """The receding-horizon state of one run: the last plan and its multipliers."""

    solver: NmpcSolver
    warm: bool
    w: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    times_ms: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    failures: int = 0

    def control(self, par: np.ndarray, x0: np.ndarray, p: np.ndarray, bounds) -> np.ndarray:
        """The torque [tau_r, tau_l] (N m) to hold over the next sampling period: one NLP
        solve from the measured state ``x0`` (parameter vector ``par``, model ``p``)."""
        s = self.solver
        lbx, ubx = bounds
        shifted = None
        if self.w is not None:  # the previous plan moved on: the warm start and the fallback
            shifted = (shift(s, self.w, p), *_shift_multipliers(s, self.lam_x, self.lam_g))
        warm = self.warm and shifted is not None
        lbg, ubg = s.g_bounds()
        args = {"p": par, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if warm:
            args.update(x0=shifted[0], lam_x0=shifted[1], lam_g0=shifted[2])
            fn = s.solver
        else:  # cold: the measured state held over the horizon, zero torque
            X = np.tile(np.asarray(x0, dtype=float)[:, None], (1, s.n + 1))
            args["x0"] = s.pack_w(X, np.zeros((N_U, s.n)))
            fn = s.cold_solver()
        # one solve at a time per solver (its stats are per call); Ctrl-C waits for the
        # solve and the copies out of CasADi, then stops the run (IPOPT would swallow it)
        with s.lock, deferred_interrupt():
            t0 = time.perf_counter()
            sol = fn(**args)
            self.times_ms.append(1e3 * (time.perf_counter() - t0))
            st = fn.stats()
            sol = {k: np.array(sol[k], dtype=float).ravel() for k in ("x", "lam_x", "lam_g")}
        status = str(st.get("return_status", "unknown"))
        self.statuses[status] = self.statuses.get(status, 0) + 1
        self.iterations.append(int(st.get("iter_count", -1)))
        w = sol["x"]
        if status in SUCCESS and np.all(np.isfinite(w)):
            self.w, self.lam_x, self.lam_g = w, sol["lam_x"], sol["lam_g"]
        else:  # keep the previous plan, moved on (zero torque when there is none)
            self.failures += 1
            if shifted is None:
                return np.zeros(N_U)
            self.w, self.lam_x, self.lam_g = shifted
        return s.unpack(self.w)[1][:, 0]


def run_nmpc(
    sc: Scenario, loop: ClosedLoop, ref: Any, grid: np.ndarray, X0: np.ndarray, *, warm: bool = True
) -> SampledRun:
    """Run the NMPC closed loop of a validated scenario (``sim.variant = "nmpc"``) on the
    output ``grid`` from the state ``X0``; ``loop`` is the Kanayama loop of the structure
    (its cache holds the plant's RK4 segments; its outputs are the diagnostic series).

    ``simulate`` turns the :class:`~wmr_sym.loop.controllers.base.SampledRun` into a
    :class:`~wmr_sym.run.results.SimResult`, whose ``settings["nmpc"]`` holds the settings
    used (horizon and sampling in s, intervals N, weights, tau_max in N m) and the solve
    statistics: ``solves``, ``failures`` (IPOPT status not in :data:`SUCCESS`, the previous
    plan was applied instead), ``statuses`` (count per IPOPT status), ``solve_ms``
    (``median``, ``p95``, ``max``, ``total``: wall-clock ms per solve) and ``iterations``
    (IPOPT iterations per solve). ``warm=False`` starts every solve cold (the measured
    state repeated, zero torque; for comparison).
    """
    sim, nm = sc.sim, sc.nmpc
    h, t_final = float(nm["sampling"]), float(sim["t_final"])
    n = int(round(float(nm["horizon"]) / h))
    w_inv = inverse_limit(sim["wheel_speed_max"])
    solver = nmpc_solver(
        sc.robot, n, h, int(nm["rk4_steps"]), int(nm["max_iter"]), nm["tol"], w_inv > 0
    )
    n_samples = max(1, int(math.ceil(t_final / h - 1e-9)))
    delay = int(nm.get("delay", 0))
    q_r, V_r = _reference_table(ref, sc, h, n_samples + n + delay)
    p_c = np.asarray(sc.p, dtype=float)
    a = 0.0 if sim["point"] == "com" else float(sc.params["d"])
    weights = np.array(
        [nm["q_x"], nm["q_y"], nm["q_phi"], nm["qf_x"], nm["qf_y"], nm["qf_phi"]]
        + [nm["r_tau"], nm["r_v"], nm["r_omega"]],
        dtype=float,
    )
    tau_max = float(sim["tau_max"]) or math.inf
    lbx, ubx = np.full(solver.n_w, -math.inf), np.full(solver.n_w, math.inf)
    for j in range(n):
        i = j * (N_STATE + N_U) + N_STATE
        lbx[i : i + N_U], ubx[i : i + N_U] = -tau_max, tau_max
    run = _Run(solver, warm)
    t_setup = time.perf_counter()

    def command(k: int, x: np.ndarray, held: np.ndarray) -> np.ndarray:
        # the plan starts where its first torque will act: at t_k, or with the one-period
        # delay at t_k + h, from the state the controller's model predicts for then
        start = x[:5] if not delay else np.array(solver.step(x[:5], held, p_c)).ravel()
        j = k + delay
        par = np.concatenate(
            [start, q_r[:, j : j + n + 1].T.ravel(), V_r[:, j : j + n + 1].T.ravel()]
            + [p_c, [a], weights, [w_inv]]
        )
        return run.control(par, start, p_c, (lbx, ubx))

    X_grid, U_grid, U_cmd, info = zoh_loop(sc, loop, ref, grid, X0, h, delay, command)
    t_done = time.perf_counter()
    stats = solve_statistics(run.times_ms, run.iterations, run.failures, h)
    stats["statuses"] = dict(sorted(run.statuses.items()))
    settings = {
        "law": "nmpc",
        "gains_used": {"k": [*sc.k], "K": sc.K, "note": "diagnostic series only"},
        "nmpc": {
            **{
                k: (int(v) if k in ("max_iter", "rk4_steps", "delay") else float(v))
                for k, v in nm.items()
            },
            "intervals": n,
            "tau_max": float(sim["tau_max"]),
            "wheel_speed_max": float(sim["wheel_speed_max"]),
            "warm_start": bool(warm),
            "solver": "ipopt",
            "build_s": solver.build_s,
            **stats,
        },
    }
    solve_s = stats["solve_ms"]["total"] / 1e3 if run.times_ms else 0.0
    return SampledRun(
        np.ascontiguousarray(X_grid),  # (n, 8): the layout of the closed loop's state
        U_grid,
        "rk4",
        info,
        settings,
        {"solve_s": solve_s},
        t_setup,
        t_done,
        U_cmd,
    )


#: the registry's entry point (:mod:`wmr_sym.loop.controllers`): the NMPC runs its own
#: loop; its diagnostic series come from the Kanayama loop of the same structure
CONTROLLERS = {"nmpc": Controller("nmpc", run=run_nmpc, series_from="kanayama")}
