"""Digital control: a controller sampled every period h, its torque held (zero-order hold)
on the plant in between, with an optional one-period computational delay.

:func:`zoh_loop` is the one sampled closed loop: the NMPC (:mod:`.nmpc`) and the laws run
as digital controllers (``sim.sampling`` > 0, :func:`run_digital`) both go through it, so
a study compares them under the same sampling, delay, plant and limits. Between samples
the *plant* (the scenario's plant robot with ``[plant]``'s parameters, its motors'
torque-speed line clipped at tau_max, :func:`~wmr_sym.loop.closed_loop.plant_dynamics`)
runs open loop under the held torque, integrated from sample to sample and output time to
output time by classical RK4 in steps of at most :data:`PLANT_STEP`, each segment also run
in steps twice as long and redone with the steps halved while the two differ by more than
:data:`PLANT_TOL`; the sum of the accepted differences is the run's error estimate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from wmr_sym.loop.closed_loop import cvodes_options, inverse_limit, plant_dynamics, rk4_step
from wmr_sym.loop.controllers.base import SampledRun, generated
from wmr_sym.loop.errors import DivergenceError, fmt_values
from wmr_sym.model.interrupt import deferred_interrupt

if TYPE_CHECKING:
    from wmr_sym.loop.scenario import Scenario

load = generated

#: largest step (s) of the plant's RK4 between two output or sampling times
PLANT_STEP = 1e-3
#: largest accepted |fine - coarse| of a segment, relative to 1 + |state| (SI units);
#: beyond, the steps are halved (down to PLANT_STEP / 2**MAX_HALVINGS)
PLANT_TOL = 1e-12
MAX_HALVINGS = 8


def _plant_ode(loop: Any, ref: Any) -> ca.Function:
    """``(t, x, tau, p) -> xdot`` of the plant under the held torque ``tau``: ``x`` (8:
    plant and reference pose, as the simulator's state), ``p`` = [p_plant, rp, bound,
    1 / wheel_speed_max, tau_max] (the plant's motors: their torque-speed line clipped at
    tau_max, :func:`~wmr_sym.loop.closed_loop.plant_dynamics`); frozen beyond the bound."""
    f = loop.cache.get("zoh_plant_ode")
    if f is not None:
        return f
    n_pl = _p_size(loop)
    X, t = ca.SX.sym("x", 8), ca.SX.sym("t")
    tau, p = ca.SX.sym("tau", 2), ca.SX.sym("p", n_pl + ref.n + 3)
    p_pl, rp, bound = p[:n_pl], p[n_pl : n_pl + ref.n], p[n_pl + ref.n]
    q, V, q_r = X[0:3], X[3:5], X[5:8]
    V_r, _ = ref.build(t, rp)
    qdot = load("kinematics", robot=loop.plant)(q=q, V=V, p=p_pl)["qdot"]
    Vdot = plant_dynamics(loop.plant, q, V, tau, p_pl, p[n_pl + ref.n + 1], p[n_pl + ref.n + 2])[0]
    qrdot = ca.vertcat(V_r[0] * ca.cos(q_r[2]), V_r[0] * ca.sin(q_r[2]), V_r[1])
    ode = ca.vertcat(qdot, Vdot, qrdot)
    ode = ca.if_else(ca.mmax(ca.fabs(X[0:5])) > bound, ca.SX.zeros(8), ode)  # as the loop
    f = loop.cache["zoh_plant_ode"] = ca.Function("plant_ode", [t, X, tau, p], [ode])
    return f


def _plant_step(loop: Any, ref: Any, m: int) -> ca.Function:
    """The plant over one segment of zero-order-hold torque: ``m`` classical RK4 steps
    (``m`` even) of :func:`_plant_ode`, and the same segment in ``m / 2`` steps of twice
    the length (the local error estimate). Inputs ``(x, t0, dur, tau, p)``; outputs
    (fine, coarse)."""
    key = ("nmpc_plant_rk4", int(m))
    fn = loop.cache.get(key)
    if fn is not None:
        return fn
    f = _plant_ode(loop, ref)
    n_p = f.size1_in(3)
    X, t, tau, p = ca.SX.sym("x", 8), ca.SX.sym("t"), ca.SX.sym("tau", 2), ca.SX.sym("p", n_p)
    hh = ca.SX.sym("h")
    one = ca.Function(  # one RK4 step of z = [X; t] by hh (not unrolled: folded m times)
        "plant_rk4",
        [ca.vertcat(X, t), ca.vertcat(hh, tau, p)],
        [ca.vertcat(rk4_step(f, t, X, hh, tau, p), t + hh)],
    )
    x0, t0, dur = ca.MX.sym("x0", 8), ca.MX.sym("t0"), ca.MX.sym("dur")
    tau_m, p_m = ca.MX.sym("tau", 2), ca.MX.sym("p", n_p)

    def steps(count: int) -> ca.MX:
        args = ca.repmat(ca.vertcat(dur / count, tau_m, p_m), 1, count)
        return one.fold(count)(ca.vertcat(x0, t0), args)[:8]

    fn = ca.Function(
        "nmpc_plant",
        [x0, t0, dur, tau_m, p_m],
        [steps(m), steps(m // 2)],
        ["x", "t0", "dur", "tau", "p"],
        ["xf", "xf_coarse"],
    )
    loop.cache[key] = fn
    return fn


#: under a wheel speed limit the motors' torque-speed line makes the plant stiff (a wheel
#: on the line relaxes at ~4000 1/s on the paper robot, beyond RK4's stability at 1 ms):
#: the segments are integrated by CVODES (BDF) at ``sim.abstol``/``reltol`` instead, and
#: again at LOOSE times looser tolerances for the segment's error estimate
LOOSE = 100.0


def _plant_cvodes(loop: Any, ref: Any, abstol: float, reltol: float) -> ca.Function:
    """``(x0, p = [t0, dur, tau, p]) -> xf``: one segment of :func:`_plant_ode` by CVODES
    (time scaled to [0, 1])."""
    key = ("zoh_plant_cvodes", float(abstol), float(reltol))
    fn = loop.cache.get(key)
    if fn is not None:
        return fn
    f = _plant_ode(loop, ref)
    n_p = f.size1_in(3)
    x, s = ca.SX.sym("x", 8), ca.SX.sym("s")
    t0, dur, tau, p = ca.SX.sym("t0"), ca.SX.sym("dur"), ca.SX.sym("tau", 2), ca.SX.sym("p", n_p)
    dae = {
        "x": x,
        "t": s,
        "p": ca.vertcat(t0, dur, tau, p),
        "ode": dur * f(t0 + s * dur, x, tau, p),
    }
    opts = cvodes_options(abstol, reltol)
    fn = loop.cache[key] = ca.integrator("zoh_plant", "cvodes", dae, 0.0, 1.0, opts)
    return fn


def _p_size(loop: Any) -> int:
    off = loop.offsets()["p_plant"]
    return off.stop - off.start


def zoh_loop(
    sc: Scenario,
    loop: Any,
    ref: Any,
    grid: np.ndarray,
    X0: np.ndarray,
    h: float,
    delay: int,
    command: Callable[[int, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict[str, Any]]:
    """The sampled closed loop on the output ``grid`` from ``X0``: at every t_k = k h the
    controller ``command(k, x_k, held)`` (the state sampled at t_k, the torque in force)
    gives a torque, clipped to +-tau_max; with ``delay`` = 1 it acts from t_{k+1} (zero
    torque over the first period), with 0 from t_k. Returns (X (grid x 8), applied torque
    U (grid x 2), the commanded torque where the motors' envelope applied another (None
    without a wheel speed limit), the integrator's info). Deterministic: the solve time
    never enters the result."""
    sim = sc.sim
    t_final = float(sim["t_final"])
    n_samples = max(1, int(math.ceil(t_final / h - 1e-9)))
    w_inv = inverse_limit(sim["wheel_speed_max"])
    tau_max = float(sim["tau_max"]) or math.inf
    p_plant = np.concatenate([sc.p_plant, ref.values, [float(sim["bound"]), w_inv, tau_max]])
    bound = float(sim["bound"])
    stiff = w_inv > 0  # the motors' line: CVODES segments (see LOOSE)
    tol = (float(sim["abstol"]), float(sim["reltol"]))
    cvodes = [_plant_cvodes(loop, ref, *tol)] if stiff else []
    cvodes += [_plant_cvodes(loop, ref, *(min(1e-3, v * LOOSE) for v in tol))] if stiff else []
    X_grid = np.empty((grid.size, 8))
    U_grid = np.empty((grid.size, 2))
    X_grid[0] = X0
    x, gi = np.asarray(X0, dtype=float), 1
    steps: dict[int, ca.Function] = {}
    estimate, largest = 0.0, 0  # sum over segments of |fine - coarse|; most RK4 steps
    held = np.zeros(2)  # the torque in force (none before the first command)
    for k in range(n_samples):
        # Ctrl-C is held to the end of the sample: CasADi's calls swallow a KeyboardInterrupt
        # raised inside them (IPOPT as a failed solve, a numpy argument as nothing at all)
        with deferred_interrupt():
            t_k, t_next = k * h, min((k + 1) * h, t_final)
            new = np.clip(command(k, x, held), -tau_max, tau_max)
            u, held = (held, new) if delay else (new, new)
            # integrate through the output times in (t_k, t_next], then to t_next
            t_cur = t_k
            stops = grid[gi : int(np.searchsorted(grid, t_next + 1e-12, side="right"))].tolist()
            targets = stops if stops and abs(stops[-1] - t_next) <= 1e-12 else [*stops, t_next]
            for t_stop in targets:
                if t_stop - t_cur > 1e-15 and stiff:
                    seg = np.concatenate([[t_cur, t_stop - t_cur], u, p_plant])
                    fine = np.array(cvodes[0](x0=x, p=seg)["xf"]).ravel()
                    coarse = np.array(cvodes[1](x0=x, p=seg)["xf"]).ravel()
                    local = float(np.max(np.abs(fine[:5] - coarse[:5])))
                    x = fine
                    estimate += local if math.isfinite(local) else math.inf
                elif t_stop - t_cur > 1e-15:
                    m = 2 * max(1, math.ceil((t_stop - t_cur) / (2 * PLANT_STEP) - 1e-9))
                    for _ in range(MAX_HALVINGS + 1):
                        step = steps.get(m) or steps.setdefault(m, _plant_step(loop, ref, m))
                        fine, coarse = step(x, t_cur, t_stop - t_cur, u, p_plant)
                        fine = np.array(fine).ravel()
                        local = float(np.max(np.abs(fine[:5] - np.array(coarse).ravel()[:5])))
                        if local <= PLANT_TOL * (1.0 + float(np.max(np.abs(fine[:5])))):
                            break
                        m *= 2
                    x, largest = fine, max(largest, m)
                    estimate += local if math.isfinite(local) else math.inf
                t_cur = t_stop
                if gi < grid.size and abs(grid[gi] - t_stop) <= 1e-12:
                    X_grid[gi] = x
                    gi += 1
            if not (np.all(np.isfinite(x)) and np.all(np.abs(x[:5]) <= bound)):
                raise DivergenceError(
                    f"diverged at t = {t_next:.4g} s: state = {fmt_values(x[:5])}", t_next
                )
            U_grid[(grid >= t_k - 1e-12) & (grid < t_next - 1e-12)] = u
    U_grid[-1] = u
    U_cmd = None
    if w_inv > 0:  # the torque the motors applied: the command, through their envelope
        U_cmd, U_grid = (
            U_grid,
            _applied_torque(loop, X_grid, U_grid, p_plant[: _p_size(loop)], w_inv, tau_max),
        )

    info = {
        "segments": "cvodes" if stiff else "rk4",
        "step": PLANT_STEP,
        "segment_tol": PLANT_TOL,
        "max_steps_per_segment": largest,
        "error_estimate": estimate,
        "zero_order_hold": h,
        "delay_periods": int(delay),
    }
    return X_grid, U_grid, U_cmd, info


def _applied_torque(
    loop: Any, X: np.ndarray, U: np.ndarray, p_plant: np.ndarray, w_inv: float, tau_max: float
) -> np.ndarray:
    """The torque the plant's motors apply (rows: grid times) for the commanded ``U`` at the
    states ``X``, through their torque-speed line clipped at ``tau_max`` (:func:`plant_dynamics`)."""
    x, u = ca.SX.sym("x", 8), ca.SX.sym("tau", 2)
    p, wi, tm = ca.SX.sym("p", p_plant.size), ca.SX.sym("w_inv"), ca.SX.sym("tau_max")
    tau = plant_dynamics(loop.plant, x[0:3], x[3:5], u, p, wi, tm)[1]
    f = ca.Function("applied_torque", [x, u, p, wi, tm], [tau]).map(X.shape[0])
    return np.array(f(X.T, U.T, p_plant, w_inv, tau_max)).T


def run_digital(sc: Scenario, loop: Any, ref: Any, grid: np.ndarray, X0: np.ndarray) -> SampledRun:
    """A law run as a digital controller (``sim.sampling`` = h > 0): its torque (the
    closed loop's ``tau_cmd``) evaluated from the state sampled at t_k = k h, held over a
    period, from t_{k+1} with ``sim.delay`` = 1 (the NMPC's default ``nmpc.delay``) or
    from t_k with 0: the same sampled loop as the NMPC (:func:`zoh_loop`). The law's
    evaluation time per sample is measured and reported (``settings["digital"]``), never
    used."""
    sim = sc.sim
    h, delay = float(sim["sampling"]), int(sim["delay"])
    _, P = loop.pack(sc, ref)
    t, x = ca.SX.sym("t"), ca.SX.sym("x", X0.size)
    law = ca.Function("law_torque", [t, x], [loop.outputs(t=t, x=x, p=P)["tau_cmd"]])
    times: list[float] = []

    def command(k: int, xk: np.ndarray, held: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        out = np.array(law(k * h, xk)).ravel()
        times.append(1e3 * (time.perf_counter() - t0))
        return out

    t_setup = time.perf_counter()
    X, U, U_cmd, info = zoh_loop(sc, loop, ref, grid, X0, h, delay, command)
    t_done = time.perf_counter()
    ms = np.asarray(times)
    settings = {
        "digital": {
            "sampling": h,
            "delay": delay,
            "samples": int(ms.size),
            "law_ms": {"median": float(np.median(ms)), "max": float(np.max(ms))},
        }
    }
    return SampledRun(X, U, "rk4", info, settings, {}, t_setup, t_done, U_cmd)
