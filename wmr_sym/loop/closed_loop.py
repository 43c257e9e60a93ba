"""The closed loop of a scenario: the one place that packs its numbers and builds its functions.

The state is ``X = [x, y, phi, v, omega, x_r, y_r, phi_r]``: the pose of the centre of
mass C_c and the body velocity (the plant), then the reference pose, integrated from
its unicycle kinematics. :class:`ClosedLoop` is built once per structure (variant,
tracked point, reference kind, controller robot, plant robot) from the generated functions
called on SX symbols:

* plant: ``kinematics`` (7) and ``forward_dynamics`` (10) of the *plant robot* with the
  plant parameters;
* controller: the torque of the variant's registered law (:mod:`wmr_sym.loop.controllers`:
  ``dynamic_control_at`` for ``printed``, with k_phi = 0, and ``kanayama``;
  ``composite_control_at`` for ``composite``) on the *controller's robot*
  with the controller's parameters, tracking the point a = 0 (``com``, C_c) or a = d
  (``axle``, C_0; d is the controller robot's parameter of that name) ahead of C_c; the
  torque applied is the command clipped to what the plant's motors can give: +-tau_max,
  and under ``sim.wheel_speed_max`` their torque-speed line (:func:`plant_dynamics`).

Every scenario number enters through the parameter vector ``P`` (layout :func:`p_layout`,
block sizes read from each robot's manifest), so one built loop (and
one compiled integrator) serves every scenario of the same structure. :meth:`ClosedLoop.pack`
is the only code that fills ``P`` and ``X0``; simulate, the batch, the sweeps, the bench
and the tests all call it. :func:`rk4_step` and :func:`cvodes_options` are the runtime's
one RK4 step and one SUNDIALS options builder.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.controllers import Controller, controller
from wmr_sym.loop.controllers.base import generated
from wmr_sym.loop.errors import ScenarioError
from wmr_sym.loop.scenario import GAIN_BLOCKS, GAIN_NAMES
from wmr_sym.model.loader import PAPER_ROBOT, GeneratedFileError, parameters, signature

STATE_NAMES = ("x", "y", "phi", "v", "omega")  # the plant part of X
X_NAMES = (*STATE_NAMES, "x_r", "y_r", "phi_r")
N_X = len(X_NAMES)
INITIAL_NAMES = ("x", "y", "phi", "v", "omega")  # phi in rad
MAX_NUM_STEPS = 10_000  # CVODES/IDAS steps per output interval (the SUNDIALS default)

#: The outputs of :meth:`ClosedLoop.outputs`, in the order of the stacked column.
OUTPUT_NAMES = (
    "q_p",
    "e",
    "V_c",
    "z",
    "tau",
    "tau_cmd",
    "wheel_speeds",
    "W",
    "Vz",
    "Wc",
    "constraint",
    "V_r",
    "Vdot_r",
)


def _input_size(fn: str, name: str, robot: str = PAPER_ROBOT) -> int:
    """Number of entries of input ``name`` of ``fn``, as ``robot``'s manifest records it."""
    try:
        inputs = signature(fn, robot=robot)["inputs"]
    except KeyError:
        raise GeneratedFileError(
            f"the generated function {fn!r} does not exist yet; regenerate with: wmr-sym derive"
        ) from None
    rows, cols = next(i["shape"] for i in inputs if i["name"] == name)
    return int(rows) * int(cols)


def p_layout(n_ref: int, robot: str = PAPER_ROBOT, plant: str = "") -> tuple[tuple[str, int], ...]:
    """Blocks of P: (name, size); the sizes of p, k, K are the generated functions' inputs
    (p of the controller's ``robot``, p_plant of the ``plant`` robot, "" = the same)."""
    law = controller("kanayama").law  # every law has the inputs of dynamic_control_at
    return (
        ("p_c", _input_size(law, "p", robot)),  # the controller's model (its robot's order)
        ("p_plant", _input_size("forward_dynamics", "p", plant or robot)),  # the simulated robot
        ("k", _input_size(law, "k", robot)),
        ("K", _input_size(law, "K", robot)),
        ("tau_max", 1),  # inf: no saturation
        ("wheel_speed_inv", 1),  # 1 / sim.wheel_speed_max; 0: no wheel speed limit
        ("bound", 1),  # divergence bound on |x|, |y|, |phi|, |v|, |omega|
        ("rp", n_ref),  # the reference's numbers
    )


#: the motors' torque-speed line (:func:`motor_envelope`): full torque up to this fraction
#: of sim.wheel_speed_max, no torque at NO_LOAD (the no-load speed), full braking at the limit
ENVELOPE_START = 0.9
NO_LOAD = 0.95


def inverse_limit(limit: Any) -> float:
    """1 / limit as the loop takes a limit (``sim.wheel_speed_max``): 0 for 0 (none)."""
    limit = float(limit)
    return 1.0 / limit if limit > 0 else 0.0


def motor_envelope(W: Any, tau_max: Any, wheel_speed_inv: Any) -> tuple[Any, Any]:
    """(lowest, highest) torque each wheel's motor can apply at wheel speeds ``W``
    (rad/s; SX, DM or numbers): its torque-speed line clipped at the current limit tau_max.

    A DC motor at full voltage gives tau_stall (1 - omega / omega_0) (omega_0: its no-load
    speed), at full reverse voltage -tau_stall (1 + omega / omega_0), and its driver
    limits the current to |tau| <= tau_max. Here omega_0 = NO_LOAD x wheel_speed_max and
    tau_stall = 19 tau_max, so per wheel: |tau| <= tau_max everywhere, the full tau_max
    up to ENVELOPE_START x wheel_speed_max, 0 at the no-load speed and -tau_max (full
    braking: the back-EMF beats the supply) at wheel_speed_max:
    highest = tau_max clip((NO_LOAD - W / W_max) / (1 - NO_LOAD), -1, 1), lowest the same
    line for -W. Without a wheel speed limit (``wheel_speed_inv`` = 0) the box
    [-tau_max, tau_max]. Continuous (Lipschitz) in W, as the integrators need."""
    span = 1 - NO_LOAD
    hi = tau_max * ca.fmin(1, ca.fmax(-1, (NO_LOAD - W * wheel_speed_inv) / span))
    lo = -tau_max * ca.fmin(1, ca.fmax(-1, (NO_LOAD + W * wheel_speed_inv) / span))
    return lo, hi


def _wheel_speeds(plant: str) -> ca.Function:
    """(V, p) -> W = [omega_R, omega_L] of the plant robot (``wheel_speeds``)."""
    V = ca.SX.sym("V", 2)
    p = ca.SX.sym("p", _input_size("forward_dynamics", "p", plant))
    W = generated("wheel_speeds", plant)(V=V, p=p)["W"]
    return ca.Function("wheel_speeds", [V, p], [W])


def plant_dynamics(
    plant: str, q: ca.SX, V: ca.SX, tau: ca.SX, p: ca.SX, wheel_speed_inv: ca.SX, tau_max: ca.SX
) -> tuple[ca.SX, ca.SX]:
    """(Vdot (10), tau applied) of the plant robot under the commanded torque ``tau``,
    the torque limit ``tau_max`` (inf: none) and the wheel speed limit
    1 / ``wheel_speed_inv`` (0: none).

    The applied torque is the command clipped to what the motors can give at the wheel
    speeds W = T V (``wheel_speeds``): :func:`motor_envelope`, their torque-speed line
    clipped at tau_max. So |tau_applied| <= tau_max at every instant, braking included.
    At |W_j| = W_max the motor brakes with -tau_max sign(W_j), which keeps the wheel
    within the limit while that braking outweighs what the other wheel and the motion
    add to its acceleration (T (F + G tau)): with T G = [[520, -83], [-83, 520]] on the
    paper robot, while |T F|_j < 437 tau_max (rad/s^2, tau_max in N m)."""
    saturated = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
    if isinstance(wheel_speed_inv, (int, float)) and wheel_speed_inv == 0:
        applied = saturated  # no speed-dependent term
    else:  # (if_else drops the line's inf * 0 where tau_max is inf and there is no limit)
        lo, hi = motor_envelope(_wheel_speeds(plant)(V, p), tau_max, wheel_speed_inv)
        applied = ca.if_else(wheel_speed_inv > 0, ca.fmin(ca.fmax(saturated, lo), hi), saturated)
    Vdot = generated("forward_dynamics", plant)(q=q, V=V, tau=applied, p=p)["Vdot"]
    return Vdot, applied


#: the kinks of the applied torque under a wheel speed limit (:func:`envelope_kinks`)
N_KINKS = 8


def envelope_kinks(
    plant: str, q: ca.SX, V: ca.SX, tau_cmd: ca.SX, tau_max: ca.SX, p: ca.SX, wheel_speed_inv: ca.SX
) -> ca.SX:
    """``N_KINKS`` functions of the state whose zeros are the kinks of the torque
    :func:`plant_dynamics` applies under a wheel speed limit, per wheel j: where the
    torque-speed line starts to cut (|W_j| / W_max = ENVELOPE_START), where the command
    crosses the line from above and below (tau_cmd_j = highest_j, = lowest_j) and where
    it saturates (|tau_cmd_j| = tau_max). Between them the applied torque is smooth; its
    peak may lie at a crossing (the command rising while the line falls). All 1 (no
    zero) without a wheel speed limit."""
    W = _wheel_speeds(plant)(V, p)
    lo, hi = motor_envelope(W, tau_max, wheel_speed_inv)
    ratio = ca.fabs(W) * wheel_speed_inv
    kinks = ca.vertcat(
        ratio - ENVELOPE_START, tau_cmd - hi, tau_cmd - lo, ca.fabs(tau_cmd) - tau_max
    )
    return ca.if_else(wheel_speed_inv > 0, kinks, ca.SX.ones(N_KINKS))


def rk4_step(f: Callable, t, x, h, *args):
    """One classical RK4 step of ``x' = f(t, x, *args)`` (numbers, numpy, SX or MX)."""
    k1 = f(t, x, *args)
    k2 = f(t + h / 2, x + h / 2 * k1, *args)
    k3 = f(t + h / 2, x + h / 2 * k2, *args)
    k4 = f(t + h, x + h * k3, *args)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def cvodes_options(
    abstol: float, reltol: float, max_num_steps: int = MAX_NUM_STEPS, **extra: Any
) -> dict[str, Any]:
    """The options every CVODES/IDAS integrator of the runtime gets."""
    return {
        "abstol": float(abstol),
        "reltol": float(reltol),
        "max_num_steps": int(max_num_steps),
        "show_eval_warnings": False,
        "disable_internal_warnings": True,
        **extra,
    }


@dataclass
class ClosedLoop:
    """The closed loop of one structure: right-hand side, outputs, and the P/X0 packing."""

    variant: str
    point: str
    ref_key: tuple
    n_ref: int
    rhs: ca.Function  # (t, x, p) -> ode
    outputs: ca.Function  # (t, x, p) -> the named outputs of OUTPUT_NAMES
    stacked: ca.Function  # (t, x, p) -> every output in one column
    slices: dict[str, slice]  # name -> rows of the stacked column
    layout: tuple[tuple[str, int], ...]
    flow: ca.Function | None = None  # (t, x, p) -> ode without the freeze at the bound
    build_s: float = 0.0
    robot: str = PAPER_ROBOT  # the controller's robot
    plant: str = PAPER_ROBOT  # the simulated robot
    cache: dict[Any, Any] = field(default_factory=dict, repr=False)  # integrators, maps, ...
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def n_p(self) -> int:
        return sum(n for _, n in self.layout)

    @property
    def controller(self) -> Controller:
        """The registered controller of :attr:`variant`."""
        return controller(self.variant)

    @property
    def law(self) -> str:
        return self.controller.law

    def beyond(self, x: ca.SX, p: ca.SX) -> ca.SX:
        """1 where the state lies outside the divergence bound (or is not a number): the
        freeze of ``rhs``, for integrators that apply it per step to ``flow``."""
        row = 0
        for name, size in self.layout:
            if name == "bound":
                break
            row += size
        return ca.logic_not(ca.mmax(ca.fabs(x[0:5])) <= p[row])

    # -- the numbers of a run ---------------------------------------------------------
    def pack(
        self,
        sc: Any,
        ref: Any,
        *,
        initial: Sequence[float] | None = None,
        plant: Sequence[float] | None = None,
        gains: Sequence[float] | None = None,
        params: Sequence[float] | None = None,
        tau_max: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(X0, P) of one run of scenario ``sc`` (reference ``ref``); arguments replace
        the scenario's initial state [x, y, phi (rad), v, omega], plant and controller
        parameters (each robot's order, ``sc.param_names`` / ``sc.plant_names``) and gains
        [k_x, k_y, k_phi, K_1, K_2]."""
        x0 = [*sc.q0, *sc.V0] if initial is None else initial
        X0 = np.concatenate([np.asarray(x0, dtype=float), ref.pose0])
        g = [*sc.k, *sc.K] if gains is None else gains
        tmax = float(sc.sim["tau_max"]) if tau_max is None else float(tau_max)
        blocks = {
            "p_c": sc.p if params is None else params,
            "p_plant": sc.p_plant if plant is None else plant,
            "k": g[: len(GAIN_BLOCKS["k"])],
            "K": g[len(GAIN_BLOCKS["k"]) :],
            "tau_max": [tmax or math.inf],
            "wheel_speed_inv": [inverse_limit(sc.sim["wheel_speed_max"])],
            "bound": [float(sc.sim["bound"])],
            "rp": ref.values,
        }
        P = np.concatenate(
            [np.asarray(blocks[name], dtype=float).ravel() for name, _ in self.layout]
        )
        if X0.size != N_X or P.size != self.n_p:
            raise ValueError(f"X0 has {X0.size} entries, P {P.size}; expected {N_X}, {self.n_p}")
        return X0, P

    def pack_many(
        self,
        sc: Any,
        ref: Any,
        initial: np.ndarray | None = None,
        plant: np.ndarray | None = None,
        gains: np.ndarray | None = None,
        params: np.ndarray | None = None,
        n: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(X0, P) with one row per run, from per-run arrays (None: the scenario's value)."""
        given = {"initial": initial, "plant": plant, "gains": gains, "params": params}
        off = self.offsets()
        n_c, n_pl = off["p_c"].stop - off["p_c"].start, off["p_plant"].stop - off["p_plant"].start
        widths = {"initial": 5, "plant": n_pl, "gains": len(GAIN_NAMES), "params": n_c}
        arrays = {
            k: np.atleast_2d(np.asarray(v, dtype=float)) for k, v in given.items() if v is not None
        }
        sizes = {a.shape[0] for a in arrays.values()}
        if n is not None:
            sizes.add(int(n))
        if len(sizes) > 1:
            raise ValueError(f"inputs disagree on the number of runs: {sorted(sizes)}")
        for k, a in arrays.items():
            if a.shape[1] != widths[k]:
                raise ValueError(f"{k}: expected {widths[k]} columns, got {a.shape[1]}")
        n = sizes.pop() if sizes else 1
        X1, P1 = self.pack(sc, ref)
        X0, P = np.tile(X1, (n, 1)), np.tile(P1, (n, 1))
        if "initial" in arrays:
            X0[:, :5] = arrays["initial"]
        if "params" in arrays:
            P[:, off["p_c"]] = arrays["params"]
        if "plant" in arrays:
            P[:, off["p_plant"]] = arrays["plant"]
        if "gains" in arrays:
            n_k = len(GAIN_BLOCKS["k"])
            P[:, off["k"]] = arrays["gains"][:, :n_k]
            P[:, off["K"]] = arrays["gains"][:, n_k:]
        return X0, P

    def kinks(self, t: Any, x: Any, p: Any) -> Any:
        """:func:`envelope_kinks` of state ``x`` (the zeros of N_KINKS functions: the
        applied torque's kinks under a wheel speed limit; all 1 without one); SX or numbers."""
        f = self.cache.get("kinks")
        if f is None:
            tt, xx, pp = ca.SX.sym("t"), ca.SX.sym("x", N_X), ca.SX.sym("p", self.n_p)
            off = self.offsets()
            tau_cmd = self.outputs(t=tt, x=xx, p=pp)["tau_cmd"]
            kink = envelope_kinks(
                self.plant, xx[0:3], xx[3:5], tau_cmd, pp[off["tau_max"]], pp[off["p_plant"]],
                pp[off["wheel_speed_inv"]],
            )  # fmt: skip
            f = self.cache["kinks"] = ca.Function("kinks", [tt, xx, pp], [kink])
        return f(t, x, p)

    def offsets(self) -> dict[str, slice]:
        """Rows of P holding each block of :attr:`layout`."""
        out, i = {}, 0
        for name, size in self.layout:
            out[name] = slice(i, i + size)
            i += size
        return out


_LOOPS: dict[tuple, ClosedLoop] = {}
_LOOPS_LOCK = threading.Lock()


def closed_loop(
    variant: str, point: str, ref: Any, robot: str = PAPER_ROBOT, plant: str = ""
) -> ClosedLoop:
    """The cached :class:`ClosedLoop` of this structure (built on first use); ``robot``:
    the controller's robot, ``plant``: the simulated robot ("" = the same)."""
    if controller(variant).run is not None:  # not a law: it runs its own loop in simulate()
        raise ScenarioError(
            f"sim.variant = {variant!r}: {variant.upper()} has no closed-form law, so the batch "
            f"and sweeps cannot run it; run it with simulate(..., variant={variant!r})"
        )
    plant = plant or robot
    key = (variant, point, ref.key)
    if (robot, plant) != (PAPER_ROBOT, PAPER_ROBOT):
        key += (robot, plant)
    with _LOOPS_LOCK:
        loop = _LOOPS.get(key)
        if loop is None:
            loop = _LOOPS[key] = _build(variant, point, ref, robot, plant)
    return loop


def _build(variant: str, point: str, ref: Any, robot: str, plant: str) -> ClosedLoop:
    ctrl = controller(variant)
    import time

    t0 = time.perf_counter()
    layout = p_layout(ref.n, robot, plant)
    t, X = ca.SX.sym("t"), ca.SX.sym("x", N_X)
    blocks = {name: ca.SX.sym(name, size) for name, size in layout}
    P = ca.vertcat(*(blocks[name] for name, _ in layout))
    p_c, p_pl, k, K = blocks["p_c"], blocks["p_plant"], blocks["k"], blocks["K"]
    tau_max, bound = blocks["tau_max"], blocks["bound"]
    q, V, q_r = X[0:3], X[3:5], X[5:8]

    V_r, Vdot_r = ref.build(t, blocks["rp"])
    a = ca.SX(0.0) if point == "com" else p_c[list(parameters(robot)).index("d")]
    k_eff = ctrl.gains_symbolic(k)

    tau_cmd = ctrl.torque(
        robot, q=q, V=V, q_r=q_r, V_r=V_r, Vdot_r=Vdot_r, k=k_eff, K=K, p=p_c, a=a
    )
    Vdot, tau = plant_dynamics(plant, q, V, tau_cmd, p_pl, blocks["wheel_speed_inv"], tau_max)
    qdot = generated("kinematics", plant)(q=q, V=V, p=p_pl)["qdot"]
    qrdot = ca.vertcat(V_r[0] * ca.cos(q_r[2]), V_r[0] * ca.sin(q_r[2]), V_r[1])
    flow = ca.vertcat(qdot, Vdot, qrdot)
    # Beyond the divergence bound the state freezes: the run is reported as diverged at
    # the first output time past the bound, and the integrator never chases a blow-up.
    # (The fixed-step RODAS4 freezes per step instead, on ``flow``: see ``beyond``.)
    ode = ca.if_else(ca.mmax(ca.fabs(X[0:5])) > bound, ca.SX.zeros(N_X), flow)

    q_p = generated("tracked_point")(q=q, a=a)["q_P"]
    e = generated("tracking_error")(q=q_p, q_r=q_r)["e"]
    V_c = generated("kinematic_control")(e=e, V_r=V_r, k=k_eff)["V_c"]
    z = V - V_c
    lyap = generated("lyapunov", plant)(e=e, z=z, q=q, k=k_eff, p=p_pl)
    outs = {
        "q_p": q_p,
        "e": e,
        "V_c": V_c,
        "z": z,
        "tau": tau,
        "tau_cmd": tau_cmd,
        "wheel_speeds": generated("wheel_speeds", plant)(V=V, p=p_pl)["W"],
        "W": lyap["W"],
        "Vz": lyap["Vz"],
        "Wc": lyap["Wc"],
        "constraint": generated("constraint", plant)(q=q, qdot=qdot, p=p_pl)["residual"],
        "V_r": V_r,
        "Vdot_r": Vdot_r,
    }
    names = ["t", "x", "p"]
    rhs = ca.Function("closed_loop", [t, X, P], [ode], names, ["ode"])
    flow_fn = ca.Function("closed_loop_flow", [t, X, P], [flow], names, ["ode"])
    outputs = ca.Function(
        "closed_loop_outputs", [t, X, P], [outs[n] for n in OUTPUT_NAMES], names, list(OUTPUT_NAMES)
    )
    slices, i = {}, 0
    for n in OUTPUT_NAMES:
        size = int(outs[n].numel())
        slices[n] = slice(i, i + size)
        i += size
    col = ca.cse(ca.vertcat(*(outs[n] for n in OUTPUT_NAMES)))
    stacked = ca.Function("closed_loop_stacked", [t, X, P], [col], names, ["out"])
    return ClosedLoop(
        variant,
        point,
        tuple(ref.key),
        ref.n,
        rhs,
        outputs,
        stacked,
        slices,
        layout,
        flow=flow_fn,
        build_s=time.perf_counter() - t0,
        robot=robot,
        plant=plant,
    )


def scenario_loop(sc: Any) -> tuple[ClosedLoop, Any]:
    """(closed loop, reference) of a validated scenario."""
    from wmr_sym.loop.reference import make_reference

    ref = make_reference(sc)
    loop = closed_loop(sc.sim["variant"], sc.sim["point"], ref, sc.robot, sc.plant_robot)
    return loop, ref
