"""The closed loop of a car-like (1,1) wheel-list robot, built from its generated functions
only (``car_control``, ``car_errors``, ``kinematics``; no SymPy at run time).

derive writes these for a (1,1) robot whose fixed axle lies across the heading
(``python -m derive --robot bicycle --out DIR``; :mod:`derive.wheels.control`): the rear-wheel
position feedback of De Luca, Oriolo and Samson (1998, Sec. 4) on the path-frame error of
the rear point R, with V = e^2 + theta_e^2 / k_e and V' = -2 k_theta |v| theta_e^2 / k_e.
The law follows a *path*: it needs the path point nearest R, its heading theta_r and its
curvature kappa_r. This module turns a scenario's reference into such a path (the paper's
shapes: a line, the circle of a unicycle reference with omega_r != 0, the figure-eight of
Gerono) and writes the closed loop as one CasADi ODE in

    X = [z; sigma],  z = [x, y, theta, beta_s] (the posture of Campion et al.'s eq. (18)),

where sigma is the path parameter of R's nearest point: sigma' = s' dsigma/ds with
s' = (R' . t) / (1 - kappa e), the arc-length rate of the law's error dynamics (R' from the
plant's motion: v_r cos(theta_e) / (1 - kappa e) when R moves at v_r);
each evaluation refines sigma to the nearest point by Newton's method, so the loop keeps
the branch it is on where the figure-eight crosses itself.

Which loop a robot runs is read off its manifest (:func:`loop_kind`): one source of truth,
the manifest derive writes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from wmr_sym.loop.errors import ScenarioError
from wmr_sym.model.loader import load, manifest

#: the generated functions a car-like robot folder holds (derive/wheels/export.py)
CAR_FUNCTIONS = ("car_control", "car_errors", "kinematics")
#: the car law's gains k = [k_e, k_theta, k_s] and their defaults (tests/test_wheels.py's)
CAR_GAINS = {"k_e": 4.0, "k_theta": 2.0, "k_s": 20.0}
#: the reference kinds the car loop can follow as a path
PATH_KINDS = ("line", "unicycle", "figure8")
#: Newton steps per evaluation from the integrated sigma to the nearest point
NEWTON_STEPS = 4


class CarLoopError(ScenarioError):
    """An option or a reference that does not apply to a car-like robot (one line)."""


def runs_car_loop(robot: str | None) -> bool:
    """Whether ``robot`` runs the car-like loop (its manifest says so: :func:`loop_kind`); a
    name that is no robot is the caller's to report."""
    if robot is None:
        return False
    from wmr_sym.model.errors import Error

    try:
        return loop_kind(robot) == "car"
    except CarLoopError:
        raise
    except Error:
        return False


def loop_kind(robot: str | None) -> str:
    """``'car'`` for a car-like (1,1) wheel-list robot (its folder has ``car_control``),
    ``'differential'`` for a two-wheel robot (no ``wheel_list`` in its manifest); another
    wheel-list class has no closed loop yet and is refused in one line."""
    m = manifest(robot)
    wl = m["robot"].get("wheel_list")
    if wl is None:
        return "differential"
    if all(name in m["functions"] for name in CAR_FUNCTIONS):
        return "car"
    cls = tuple(wl["class"])
    raise CarLoopError(
        f"robot = {robot!r}: class {cls} wheel-list robot {m['robot']['name']!r} has no closed "
        "loop in simulate yet (only car-like (1,1) robots, whose folder holds car_control, run)"
    )


@dataclass(frozen=True)
class CarPath:
    """A path for the car law: ``pos(sigma)`` -> [x, y] (CasADi), sigma increasing along the
    direction of travel, and R's speed v_r along it (m/s)."""

    kind: str
    v_r: float
    pos: Callable[[ca.SX], ca.SX] = field(repr=False)
    sigma_range: tuple[float, float] = (0.0, 2 * math.pi)  # where the start's search looks
    closed_form: bool = False  # line and circle: the nearest point in one step

    def nearest(self, point: ca.SX, sigma: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        """(ref = [x_r, y_r, theta_r, kappa_r], sigma*, dsigma/ds) of the point nearest
        ``point``, by Newton's method on (p(sigma) - point) . p'(sigma) = 0 from ``sigma``."""
        s = ca.SX.sym("s")
        p = self.pos(s)
        d1 = ca.jacobian(p, s)
        d2 = ca.jacobian(d1, s)
        f = ca.Function("path", [s], [p, d1, d2])
        for _ in range(1 if self.closed_form else NEWTON_STEPS):
            pp, p1, p2 = f(sigma)
            g = ca.dot(pp - point, p1)
            sigma = sigma - g / (ca.dot(p1, p1) + ca.dot(pp - point, p2))
        pp, p1, p2 = f(sigma)
        speed = ca.norm_2(p1)
        kappa = (p1[0] * p2[1] - p1[1] * p2[0]) / speed**3
        ref = ca.vertcat(pp[0], pp[1], ca.atan2(p1[1], p1[0]), kappa)
        return ref, sigma, 1 / speed

    def start(self, point: np.ndarray) -> float:
        """The parameter of the path point nearest ``point`` (a search on a grid of the
        range, which the loop's Newton steps then refine)."""
        s = ca.SX.sym("s")
        f = ca.Function("pos", [s], [self.pos(s)])
        grid = np.linspace(*self.sigma_range, 2001)
        xy = np.array(f.map(grid.size)(grid.reshape(1, -1)))
        return float(grid[np.argmin(np.hypot(xy[0] - point[0], xy[1] - point[1]))])

    def sample(self, sigma: np.ndarray) -> np.ndarray:
        """The path's points at ``sigma`` (N x 2), for drawing."""
        s = ca.SX.sym("s")
        f = ca.Function("pos", [s], [self.pos(s)])
        return np.array(f.map(len(sigma))(np.reshape(sigma, (1, -1)))).T


def car_path(reference: dict, source: str = "") -> CarPath:
    """The path of a scenario's ``[reference]`` (``source``: its file, for the one-line
    errors): ``line`` (through (x0, y0) along phi0),
    ``unicycle`` (the circle it drives, radius v_r / omega_r; a line when omega_r = 0),
    ``figure8`` (Gerono's lemniscate x_c + a_x sin s, y_c + a_y sin s cos s, one lap per
    period: R's speed is the lap's length over the period)."""
    kind = reference.get("kind")
    if kind not in PATH_KINDS:
        raise CarLoopError(
            f"reference.kind = {kind!r}: the car-like loop follows a path of kind "
            f"{', '.join(PATH_KINDS)}",
            source,
        )
    if kind == "figure8":
        a_x, a_y, period, x_c, y_c = (
            float(reference[k]) for k in ("a_x", "a_y", "period", "x_c", "y_c")
        )

        def eight(s: ca.SX) -> ca.SX:
            return ca.vertcat(x_c + a_x * ca.sin(s), y_c + a_y * ca.sin(s) * ca.cos(s))

        s = ca.SX.sym("s")
        speed = ca.Function("speed", [s], [ca.norm_2(ca.jacobian(eight(s), s))])
        grid = np.linspace(0.0, 2 * math.pi, 4001)
        length = float(
            np.trapezoid(np.array(speed.map(grid.size)(grid.reshape(1, -1))).ravel(), grid)
        )
        return CarPath(kind, length / period, eight)
    v_r = float(reference["v_r"])
    x0, y0 = float(reference["x0"]), float(reference["y0"])
    phi0 = math.radians(float(reference["phi0_deg"]))
    omega = float(reference.get("omega_r", 0.0)) if kind == "unicycle" else 0.0
    if v_r <= 0:
        raise CarLoopError(
            f"reference.v_r = {v_r:g}: the car-like loop drives forward (v_r > 0)", source
        )
    if omega == 0:
        c, s_ = math.cos(phi0), math.sin(phi0)
        return CarPath(
            "line", v_r, lambda s: ca.vertcat(x0 + s * c, y0 + s * s_), (-50.0, 50.0), True
        )
    rho = v_r / omega  # signed radius: > 0 turns left
    cx, cy = x0 - rho * math.sin(phi0), y0 + rho * math.cos(phi0)
    a0 = phi0 - math.copysign(math.pi / 2, rho)  # the start's angle seen from the centre
    R, sgn = abs(rho), math.copysign(1.0, rho)

    def circle(s: ca.SX) -> ca.SX:
        return ca.vertcat(cx + R * ca.cos(a0 + sgn * s / R), cy + R * ca.sin(a0 + sgn * s / R))

    return CarPath("circle", v_r, circle, (0.0, 2 * math.pi * R))


@dataclass(frozen=True)
class CarLoop:
    """The closed loop's ODE and its outputs, for one robot folder, path and gains."""

    ode: ca.Function  # (X, p) -> X'
    outputs: ca.Function  # (X, p) -> (err, u, ref, rear, sigma, tau) along the run
    n_z: int  # the posture z = X[:n_z]
    n_state: int  # the plant's state X[:n_state] (z, or state_rate's s); X[n_state] = sigma


#: the plant models a car run can integrate
CAR_MODELS = ("kinematic", "dynamic")


def car_loop(
    robot: str,
    path: CarPath,
    gains: dict[str, float],
    model: str = "kinematic",
    K: float = 30.0,
    p_plant: list[float] | None = None,
) -> CarLoop:
    """The closed loop X' = f(X, p) of the car law, from the folder's generated functions.

    ``kinematic``: the law's u = [eta, zeta] on the posture kinematic model z' = B(z) u
    (``kinematics``; Campion et al. eq. (18)-(19)), X = [z; sigma].
    ``dynamic``: the configuration dynamic model s' = state_rate(s, tau) with
    s = [x, y, theta, beta_s, beta_c, nu], driven by the dynamic extension
    tau = car_dynamic_control(b, nu, u_d, K, p) = Bbar^+ (Mbar K (u_d - nu) + Cbar nu)
    through the derived reduced dynamics, u_d the law's u; X = [s; sigma].
    ``p_plant``: the plant's parameters when they differ from the law's ``p`` (a model
    mismatch; default: the same); the errors are then those the law sees."""
    if model not in CAR_MODELS:
        raise CarLoopError(f"car.model = {model!r}: expected one of {', '.join(CAR_MODELS)}")
    ctrl, errs, kine = (load(name, robot) for name in CAR_FUNCTIONS)
    n_z, n_p = kine.size1_in(0), kine.size1_in(2)
    if model == "dynamic":
        dyn, rate = load("car_dynamic_control", robot), load("state_rate", robot)
        n_state, n_b, n_nu = rate.size1_in(0), dyn.size1_in(0), dyn.size1_in(1)
    else:
        n_state = n_z
    X, p = ca.SX.sym("X", n_state + 1), ca.SX.sym("p", n_p)
    z, sigma = X[:n_z], X[n_state]
    q = p if p_plant is None else ca.DM(p_plant)  # the plant's parameters
    k = ca.DM([gains[n] for n in CAR_GAINS])
    v_r = path.v_r
    rear = errs(z, ca.DM.zeros(4), v_r, k, p)[1]
    ref, sigma_star, dsig_ds = path.nearest(rear, sigma)
    u = ctrl(z, ref, v_r, k, p)
    err = errs(z, ref, v_r, k, p)[0]
    if model == "dynamic":
        b, nu = X[3 : 3 + n_b], X[3 + n_b : n_state]
        tau = dyn(b, nu, u, ca.DM.ones(n_nu) * K, p)
        plant, shown = rate(X[:n_state], tau, q), nu
    else:
        tau = ca.SX.zeros(0, 1)
        plant, shown = kine(z, u, q), u
    # the arc-length rate of R's nearest point from R's own velocity (= v_r cos theta_e /
    # (1 - kappa e) when R moves at v_r; under a model mismatch or the dynamic model's lag
    # it does not, and sigma would drift from the nearest point)
    rear_dot = ca.jtimes(rear, z, plant[:n_z])
    tangent = ca.vertcat(ca.cos(ref[2]), ca.sin(ref[2]))
    s_dot = ca.dot(rear_dot, tangent) / (1 - ref[3] * err[0])
    rhs = ca.vertcat(plant, s_dot * dsig_ds)
    ode = ca.Function("car_loop", [X, p], [rhs], ["X", "p"], ["Xdot"])
    out = ca.Function(
        "car_outputs", [X, p], [err, shown, ref, rear, sigma_star, tau, u], ["X", "p"],
        ["err", "u", "ref", "rear", "sigma", "tau", "u_d"],
    )  # fmt: skip
    return CarLoop(ode, out, n_z, n_state)


def car_geometry(robot: str, p: list[float]) -> tuple[float, float, float]:
    """[l, R_ahead, R_left]: the wheelbase and R's place on the platform (for drawing)."""
    errs = load("car_errors", robot)
    n_z = errs.size1_in(0)
    geo = errs(ca.DM.zeros(n_z), ca.DM.zeros(4), 1.0, ca.DM(list(CAR_GAINS.values())), p)[2]
    return tuple(float(v) for v in np.array(geo).ravel())


@dataclass(frozen=True)
class CarErrorField:
    """The car loop in its path-frame error x = [e, beta, theta_e] on a path of constant
    curvature (a line or a circle), where the error dynamics are autonomous. The error is
    the law's own (:func:`car_loop`'s ``err``): of the rear point R placed with the law's
    parameters, on the path's normal at sigma = 0 (so that point is R's nearest), e along
    the normal (left > 0); the heading theta_r(0) + theta_e; the steering angle beta.
    ``F`` is x' written from the folder's generated functions only (``car_control`` and
    ``car_errors`` on the law's parameters, ``kinematics`` on the plant's), by the Frenet
    relations

        e' = R' . n,   theta_e' = theta' - kappa (R' . t) / (1 - kappa e),   beta' = zeta;

    ``f`` is the law's own function V = e^2 + theta_e^2 / k_e. theta_e is x[2], the angle
    :func:`wmr_sym.studies.certify.equilibria` wraps."""

    x: ca.SX
    F: ca.SX
    f: ca.SX
    kappa: float
    n: int = 3

    @property
    def Ff(self) -> ca.Function:
        return ca.Function("car_field", [self.x], [self.F, ca.jacobian(self.F, self.x)])


def car_error_field(
    robot: str,
    path: CarPath,
    gains: dict[str, float],
    p: list[float],
    p_plant: list[float] | None = None,
) -> CarErrorField:
    """:class:`CarErrorField` of ``robot``'s kinematic car loop on ``path`` (a line or a
    circle), the law on parameters ``p``, the plant on ``p_plant`` (default ``p``)."""
    if path.kind not in ("line", "circle"):
        raise CarLoopError(
            f"path {path.kind!r}: the error dynamics are autonomous only on a line or a circle"
        )
    ctrl, _, kine = (load(name, robot) for name in CAR_FUNCTIONS)
    q = list(p if p_plant is None else p_plant)
    k = ca.DM([gains[n] for n in CAR_GAINS])
    s = ca.SX.sym("s")
    pos = path.pos(s)
    d1 = ca.jacobian(pos, s)
    d2 = ca.jacobian(d1, s)
    p0, v1, v2 = (np.array(ca.Function("at0", [s], [w])(0.0)).ravel() for w in (pos, d1, d2))
    speed = float(np.hypot(*v1))
    t0 = v1 / speed
    kappa = float((v1[0] * v2[1] - v1[1] * v2[0]) / speed**3)
    n0 = np.array([-t0[1], t0[0]])
    theta_r = math.atan2(t0[1], t0[0])
    x = ca.SX.sym("x", 3)
    e, beta, th_e = x[0], x[1], x[2]
    theta = theta_r + th_e
    _, ahead, left = car_geometry(robot, p)  # R where the law puts it

    def rot(a: ca.SX, v: list[float]) -> ca.SX:
        return ca.vertcat(ca.cos(a) * v[0] - ca.sin(a) * v[1], ca.sin(a) * v[0] + ca.cos(a) * v[1])

    rear = ca.DM(p0) + e * ca.DM(n0)
    z = ca.vertcat(rear - rot(theta, [ahead, left]), theta, beta)
    ref = ca.DM([p0[0], p0[1], theta_r, kappa])  # R's nearest point: sigma = 0
    u = ctrl(z, ref, path.v_r, k, p)
    zd = kine(z, u, q)
    rear_dot = zd[:2] + zd[2] * rot(theta + math.pi / 2, [ahead, left])
    F = ca.vertcat(
        ca.dot(rear_dot, ca.DM(n0)),
        zd[3],
        zd[2] - kappa * ca.dot(rear_dot, ca.DM(t0)) / (1 - kappa * e),
    )
    return CarErrorField(x, F, e**2 + th_e**2 / float(gains["k_e"]), kappa)
