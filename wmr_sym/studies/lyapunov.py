"""A Lyapunov estimate of the region of attraction, beside the simulated one (issue 20, item 3).

For a law with the paper's Lyapunov function W of (15) (``printed``, ``kanayama``,
``composite``) two estimates, each the largest sub-level set {f < c} inside which
df/dt < 0, found by seeded sampling (:func:`largest_level`):

* ``W``: W(e) of (15) along the kinematic loop (V = V_c, z = 0): the paper's argument for
  (14);
* ``Wc``: W + 1/2 z^T Mbar z of (15) + (20) along the real loop V = V_c + z under the
  applied torque, saturated at the panel's ``tau_max`` (the state is (e, z), 5-D), and
  under a wheel speed limit ``wheel_speed_max`` the torque the plant's motors apply
  instead (their torque-speed envelope, :func:`wmr_sym.loop.closed_loop.plant_dynamics`):
  the rate is the real loop's under both limits, so a level set on which it is < 0 is
  invariant and attracted under them.

Every expression is derive's, read from ``generated/`` (``lyapunov``, ``lyapunov_rate``,
``kinematic_control``, the law, ``tracking_error``, ``tracked_point``); nothing here is
typed from the paper. Units: m, rad, m/s, rad/s; W in m^2 (k_y in 1/m^2), Wc in m^2 + J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.closed_loop import inverse_limit, plant_dynamics
from wmr_sym.loop.controllers import controller
from wmr_sym.loop.controllers.base import generated
from wmr_sym.model.interrupt import deferred_interrupt

#: the laws that have the paper's W (the NMPC has none)
LYAPUNOV_LAWS = ("printed", "kanayama", "composite")
#: a sample whose function value is below this is the origin itself (no test of its rate)
ORIGIN_LEVEL = 1e-12
#: rounds of local search around the lowest samples where the rate is >= 0
REFINE_ROUNDS = 3
#: local optimisations (IPOPT) from the lowest of those samples, and the rate they demand
POLISH_STARTS = 6
POLISH_MARGIN = 1e-9


@dataclass(frozen=True)
class Level:
    """The largest level c of a function f with df/dt < 0 on {0 < f < c} among the samples.

    ``limited_by``: ``"origin"`` (df/dt >= 0 arbitrarily near the origin: its gradient there
    is not zero, or its Hessian has a positive eigenvalue; c = 0, no level set),
    ``"rate"`` (a sample with df/dt >= 0 at f = c: the estimate's edge) or
    ``"box"`` (no such sample below the smallest f on the sampled box's faces: the level set
    fills the box, the estimate is the box's). ``n``: samples; ``violations``: samples
    with df/dt >= 0 (origin excluded); ``witness``: the state where f = c with df/dt >= 0
    (None when box-limited)."""

    c: float
    limited_by: str
    n: int
    violations: int
    box_level: float
    witness: tuple[float, ...] | None = None
    flat: bool = False  # the rate's Hessian at 0 is singular: df/dt = 0 on a set (LaSalle)


def rises_near_origin(grad: np.ndarray, hess: np.ndarray, rtol: float = 1e-9) -> bool:
    """True when a rate df/dt with value 0 at the origin is positive at points arbitrarily
    near it: its gradient there is not zero, or its Hessian has a positive eigenvalue
    (relative to the Hessian's largest |eigenvalue|). A semidefinite Hessian (e.g.
    -k_x e_x^2, zero along e_x = 0) is not a rise: LaSalle's case."""
    grad, hess = np.asarray(grad, float).ravel(), np.asarray(hess, float)
    eig = np.linalg.eigvalsh((hess + hess.T) / 2)
    scale = max(float(np.max(np.abs(eig))), 1.0)
    if not (np.all(np.isfinite(grad)) and np.all(np.isfinite(eig))):
        return True
    return bool(np.max(np.abs(grad)) > rtol * scale or eig[-1] > rtol * scale)


def flat_near_origin(hess: np.ndarray, rtol: float = 1e-9) -> bool:
    """True when the Hessian of a rate at the origin has a zero eigenvalue (relative to its
    largest |eigenvalue|): the rate is only <= 0 there, zero along a direction (e.g.
    -k_x e_x^2 along e_x = 0), so its decrease needs LaSalle's argument."""
    eig = np.linalg.eigvalsh((np.asarray(hess, float) + np.asarray(hess, float).T) / 2)
    return bool(np.min(np.abs(eig)) <= rtol * max(float(np.max(np.abs(eig))), 1.0))


def largest_level(
    f: np.ndarray,
    fdot: np.ndarray,
    box_level: float,
    states: np.ndarray | None = None,
    origin_rises: bool = False,
) -> Level:
    """The largest c with fdot < 0 at every sample where 0 < f < c, at most ``box_level``
    (the smallest f on the faces of the sampled box, beyond which the samples say nothing);
    0 when ``origin_rises`` (:func:`rises_near_origin`: no level set at all).

    ``f``, ``fdot``: the function and its rate along the loop at N samples; ``states`` (N, n)
    only to report the witness. Non-finite rates count as violations (unknown is not < 0).
    """
    f, fdot = np.asarray(f, float), np.asarray(fdot, float)
    bad = ~(fdot < 0) & (f > ORIGIN_LEVEL)
    n_bad = int(bad.sum())
    if origin_rises:
        return Level(0.0, "origin", f.size, n_bad, float(box_level))
    if n_bad and float(np.min(f[bad])) < box_level:
        i = int(np.flatnonzero(bad)[np.argmin(f[bad])])
        w = None if states is None else tuple(float(x) for x in states[i])
        return Level(float(f[i]), "rate", f.size, n_bad, float(box_level), w)
    return Level(float(box_level), "box", f.size, n_bad, float(box_level))


@dataclass(frozen=True)
class Box:
    """The sampled box: |e_x|, |e_y| <= e_max (m), e_phi in (-pi, pi] (a circle: no face),
    |z_v| <= zv_max (m/s), |z_omega| <= zw_max (rad/s)."""

    e_max: float
    zv_max: float
    zw_max: float

    @property
    def half_widths(self) -> np.ndarray:
        return np.array([self.e_max, self.e_max, math.pi, self.zv_max, self.zw_max])


def sample_states(box: Box, n: int, seed: int, with_z: bool = True) -> np.ndarray:
    """(n, 5) seeded states (e, z): half uniform in the box, half on rays from the origin at
    radii spread log-uniformly over 1e-5 .. 1 of the box (small levels are resolved too).
    ``with_z = False``: z = 0 (the kinematic loop)."""
    rng = np.random.default_rng(seed)
    h = box.half_widths
    n_box = n // 2
    uni = rng.uniform(-1.0, 1.0, (n_box, 5))
    d = rng.normal(size=(n - n_box, 5))
    d /= np.max(np.abs(d), axis=1, keepdims=True)  # on the unit box's surface
    rays = d * 10.0 ** rng.uniform(-5.0, 0.0, (n - n_box, 1))
    x = np.vstack([uni, rays]) * h
    if not with_z:
        x[:, 3:] = 0.0
    return x


def face_states(states: np.ndarray, box: Box, with_z: bool = True) -> np.ndarray:
    """The samples pushed onto each face of the box in turn (e_x, e_y, and z_v, z_omega when
    ``with_z``), both signs: where the box's smallest level is read."""
    h = box.half_widths
    out = []
    for i in (0, 1, 3, 4) if with_z else (0, 1):
        for sign in (-1.0, 1.0):
            s = states.copy()
            s[:, i] = sign * h[i]
            out.append(s)
    return np.vstack(out)


class ClosedLoopLyapunov:
    """W, Wc and their rates for one law, tracked point and torque limit, as a function of
    the state (e, z) at the reference's constant V_r (the unicycle of the scenario).

    ``sc``: the prepared scenario (its params, gains, reference); ``a``: the tracked point,
    m ahead of C_c (0: C_c, d: the axle); ``tau_max``: N m per wheel, 0 = none;
    ``wheel_speed_max``: rad/s per wheel, 0 = none (the plant is the controller's model).
    """

    def __init__(
        self, variant: str, sc: Any, a: float, tau_max: float, wheel_speed_max: float = 0.0
    ) -> None:
        if variant not in LYAPUNOV_LAWS:
            raise ValueError(
                f"variant = {variant!r}: no Lyapunov function (one of {LYAPUNOV_LAWS})"
            )
        law = controller(variant)
        robot = sc.robot
        k = law.gains_used(sc.k)
        p = list(sc.p)
        V_r = [float(sc.reference["v_r"]), float(sc.reference.get("omega_r", 0.0))]
        e, z = ca.SX.sym("e", 3), ca.SX.sym("z", 2)
        q = pose_from_error(e, a)
        V_c = generated("kinematic_control", robot)(e=e, V_r=V_r, k=k)["V_c"]
        V = V_c + z
        tau = generated(law.law, robot)(
            q=q, V=V, q_r=ca.DM.zeros(3), V_r=V_r, Vdot_r=ca.DM.zeros(2), k=k, K=list(sc.K), p=p,
            a=a,
        )["tau"]  # fmt: skip
        if tau_max > 0:
            tau = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
        if wheel_speed_max > 0:  # the torque the motors' envelope applies (C_c's velocity V)
            Vdot, tau = plant_dynamics(
                robot, q, V, tau, ca.DM(p), inverse_limit(wheel_speed_max), tau_max
            )
        else:
            Vdot = generated("forward_dynamics", robot)(q=q, V=V, tau=tau, p=p)["Vdot"]
        lyap = generated("lyapunov", robot)(e=e, z=z, q=q, k=k, p=p)
        rate = generated("lyapunov_rate", robot)(
            e=e, z=z, tau=tau, q=q, V_r=V_r, Vdot_r=ca.DM.zeros(2), k=k, p=p, a=a
        )
        x = ca.vertcat(e, z)
        outs = [lyap["W"], lyap["Wc"], rate["Wdot"], rate["Wcdot"]]
        # the closed loop's vector field in (e, z): e by the chain rule through (12) at the
        # reference pose q_r = 0 (phi_r = 0: q_r moves at (v_r, 0, omega_r)), z = V - V_c
        qs, qrs = ca.SX.sym("q", 3), ca.SX.sym("q_r", 3)
        err = generated("tracking_error", robot)(
            q=generated("tracked_point", robot)(q=qs, a=a)["q_P"], q_r=qrs
        )["e"]
        jac = ca.Function(
            "error_jacobians", [qs, qrs], [ca.jacobian(err, qs), ca.jacobian(err, qrs)]
        )
        J_q, J_r = jac(q, ca.DM.zeros(3))
        qdot = generated("kinematics", robot)(q=q, V=V, p=p)["qdot"]
        edot = ca.mtimes(J_q, qdot) + ca.mtimes(J_r, ca.DM([V_r[0], 0.0, V_r[1]]))
        Vdot_c = generated("kinematic_control_rate_at", robot)(
            e=e, V=V, V_r=V_r, Vdot_r=ca.DM.zeros(2), k=k, p=p, a=a
        )["Vdot_c"]
        #: symbolic (SX) state, field, functions and rates: what the certificate works on
        self.sym = {
            "x": x, "e": e, "z": z, "F": ca.vertcat(edot, Vdot - Vdot_c),
            "F_kin": ca.substitute(edot, z, ca.DM.zeros(2)),
            "W": lyap["W"], "Wc": lyap["Wc"], "Wdot": rate["Wdot"], "Wcdot": rate["Wcdot"],
            "V_c": V_c,
        }  # fmt: skip
        self.k_y = float(k[1])
        self._f = ca.Function("lyapunov_state", [x], outs)
        Wdot0 = ca.substitute(rate["Wdot"], z, ca.DM.zeros(2))  # the kinematic loop
        hW, gW = ca.hessian(Wdot0, e)
        hc, gc = ca.hessian(rate["Wcdot"], x)
        at0 = ca.Function("origin", [x], [gW, hW, gc, hc])(ca.DM.zeros(5))
        g_w, h_w, g_c, h_c = (np.asarray(v) for v in at0)
        self.origin_rises = {
            "W": rises_near_origin(g_w, h_w),
            "Wc": rises_near_origin(g_c, h_c),
        }
        # W's rate on the kinematic loop does not depend on z: its Hessian there is e's
        self.origin_flat = {"W": flat_near_origin(h_w), "Wc": flat_near_origin(h_c)}
        self.variant, self.a, self.tau_max = variant, a, tau_max
        self.wheel_speed_max = wheel_speed_max

    def __call__(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """W, Wc, Wdot, Wcdot at states (N, 5) = (e_x, e_y, e_phi, z_v, z_omega)."""
        x = np.asarray(states, float).reshape(-1, 5)
        out = self._f.map(x.shape[0])(x.T)
        return {
            k: np.asarray(v).ravel() for k, v in zip(("W", "Wc", "Wdot", "Wcdot"), out, strict=True)
        }

    def levels(
        self, box: Box, n: int = 20000, seed: int = 0, which: tuple[str, ...] = ("W", "Wc")
    ) -> dict[str, Level]:
        """The two estimates: ``W`` on the kinematic loop (z = 0), ``Wc`` on the real loop.
        After the first pass, :data:`REFINE_ROUNDS` rounds of seeded clouds around the
        lowest samples where the rate is >= 0 (each a third the size of the last) look for
        a lower one: the level only goes down (the estimate only gets safer)."""
        out = {}
        rng = np.random.default_rng([seed, 1])
        for name, with_z in (("W", False), ("Wc", True)):
            rate = "Wdot" if name == "W" else "Wcdot"
            if name not in which:
                continue
            if self.origin_rises[name]:  # no level set: nothing to sample
                out[name] = Level(0.0, "origin", 0, 0, math.nan, flat=self.origin_flat[name])
                continue
            x = sample_states(box, n, seed, with_z)
            val = self(x)
            f, fdot = val[name], val[rate]
            faces = self(face_states(x[: max(1, n // 8)], box, with_z))
            box_level = float(np.min(faces[name]))
            lv = largest_level(f, fdot, box_level, x, self.origin_rises[name])
            scale = 0.05
            for _ in range(REFINE_ROUNDS):
                if lv.limited_by != "rate":
                    break
                bad = np.flatnonzero(~(fdot < 0) & (f > ORIGIN_LEVEL))
                seeds = x[bad[np.argsort(f[bad])[:32]]]
                cloud = seeds[None] + rng.normal(size=(n // 64 + 1, *seeds.shape)) * (
                    scale * box.half_widths
                )
                cloud = np.clip(cloud.reshape(-1, 5), -box.half_widths, box.half_widths)
                if not with_z:
                    cloud[:, 3:] = 0.0
                more = self(cloud)
                x = np.vstack([x, cloud])
                f, fdot = np.r_[f, more[name]], np.r_[fdot, more[rate]]
                lv = largest_level(f, fdot, box_level, x, self.origin_rises[name])
                scale /= 3
            if lv.limited_by == "rate":
                lv = self._polish(name, rate, x, f, fdot, lv, box)
            out[name] = replace(lv, flat=self.origin_flat[name])
        return out

    def _polish(self, name: str, rate: str, x, f, fdot, lv: Level, box: Box) -> Level:
        """Lower the level by local optimisation (IPOPT): min f subject to rate >= a small
        margin, from the lowest samples where the rate is >= 0. A solution is taken only if
        the rate, evaluated again at it, is >= 0: the level stays a sampled point's."""
        solver = self._nlp(name, rate)
        bad = np.flatnonzero(~(fdot < 0) & (f > ORIGIN_LEVEL))
        best_c, best_x = lv.c, lv.witness
        lim = box.half_widths.copy()
        if name == "W":
            lim[3:] = 0.0
        for i in bad[np.argsort(f[bad])[:POLISH_STARTS]]:
            try:
                with deferred_interrupt():  # IPOPT would swallow Ctrl-C as a failed solve
                    sol = solver(x0=x[i], lbx=-lim, ubx=lim, lbg=POLISH_MARGIN, ubg=np.inf)
            except RuntimeError:  # a failed solve: keep the sampled level
                continue
            xs = np.asarray(sol["x"]).ravel()
            val = self(xs[None])
            if val[rate][0] >= 0 and ORIGIN_LEVEL < val[name][0] < best_c:
                best_c, best_x = float(val[name][0]), tuple(float(v) for v in xs)
        return Level(best_c, "rate", lv.n, lv.violations, lv.box_level, best_x)

    def _nlp(self, name: str, rate: str):
        """min f(x) s.t. rate(x) >= margin: an IPOPT solver (built once per function)."""
        key = f"_nlp_{name}"
        if not hasattr(self, key):
            xs = ca.SX.sym("x", 5)
            outs = dict(zip(("W", "Wc", "Wdot", "Wcdot"), self._f(xs), strict=True))
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.max_iter": 200, "error_on_fail": False}  # fmt: skip
            nlp = {"x": xs, "f": outs[name], "g": outs[rate]}
            setattr(self, key, ca.nlpsol(f"level_{name}", "ipopt", nlp, opts))
        return getattr(self, key)


def pose_from_error(e: Any, a: float) -> Any:
    """The robot's pose q = [x, y, phi] (C_c) whose tracked point a ahead of C_c has the
    error e (12) against the reference pose q_r = 0: phi = -e_phi, the point at
    -R(phi)^T [e_x, e_y], C_c a behind it (SX or numpy, one state)."""
    phi = -e[2]
    c, s = ca.cos(phi), ca.sin(phi)
    x_p = -(c * e[0] - s * e[1])
    y_p = -(s * e[0] + c * e[1])
    return ca.vertcat(x_p - a * c, y_p - a * s, phi)


def tracked_offset(sc: Any, point: str) -> float:
    """The tracked point's offset ahead of C_c (m): 0 at C_c (``com``), d at the axle."""
    from wmr_sym.model.loader import parameters

    return 0.0 if point == "com" else float(sc.p[list(parameters(sc.robot)).index("d")])


def initial_state(sc: Any, variant: str, a: float, init: dict[str, np.ndarray]) -> np.ndarray:
    """The states (N, 5) = (e, z) at t = 0 of runs with the initial fields ``init`` (x0, y0,
    phi0_deg, v0, omega0 arrays) against the scenario's reference start: e by (12) at the
    tracked point a, z = V0 - V_c(e)."""
    law = controller(variant)
    robot = sc.robot
    ref = sc.reference
    q_r = [float(ref["x0"]), float(ref["y0"]), math.radians(float(ref["phi0_deg"]))]
    V_r = [float(ref["v_r"]), float(ref.get("omega_r", 0.0))]
    q = ca.SX.sym("q", 3)
    V0 = ca.SX.sym("V", 2)
    e = generated("tracking_error", robot)(
        q=generated("tracked_point", robot)(q=q, a=a)["q_P"], q_r=q_r
    )["e"]
    z = V0 - generated("kinematic_control", robot)(e=e, V_r=V_r, k=law.gains_used(sc.k))["V_c"]
    f = ca.Function("state0", [q, V0], [ca.vertcat(e, z)])
    n = len(init["x0"])
    qs = np.vstack([init["x0"], init["y0"], np.radians(init["phi0_deg"])])
    Vs = np.vstack([init["v0"], init["omega0"]])
    x = np.asarray(f.map(n)(qs, Vs)).T
    x[:, 2] = np.angle(np.exp(1j * x[:, 2]))  # e_phi on (-pi, pi]: W is 2 pi periodic
    return x


__all__ = [
    "LYAPUNOV_LAWS",
    "Box",
    "ClosedLoopLyapunov",
    "Level",
    "face_states",
    "flat_near_origin",
    "initial_state",
    "largest_level",
    "pose_from_error",
    "rises_near_origin",
    "sample_states",
    "tracked_offset",
]
