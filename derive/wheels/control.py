"""A published tracking law for a car-like (1,1) robot, on the path-frame error, with its
Lyapunov claim checked on the model derived from the wheel list.

The rear-wheel position feedback of De Luca, Oriolo and Samson ("Feedback control of a
nonholonomic car-like robot", in Robot Motion Planning and Control, LNCIS 229, 1998, Sec.
4; also Paden et al., IEEE T-IV 1(1), 2016, Sec. V-B): R is the point of the fixed axle's
line next to the steered wheel, l the wheelbase from R to that wheel, delta the steering
angle from the heading. Along a path of curvature kappa, with e the lateral error of R (to
the left) and theta_e the heading error::

    s' = v cos(theta_e) / (1 - kappa e),  e' = v sin(theta_e),  theta_e' = theta' - kappa s'

and the law on the yaw rate theta' = v tan(delta) / l::

    omega = v kappa cos(theta_e) / (1 - kappa e) - k_e v e sin(theta_e) / theta_e
            - k_theta |v| theta_e

makes V = e^2 + theta_e^2 / k_e decrease: V' = -2 k_theta |v| theta_e^2 / k_e <= 0.

What is checked here rather than assumed: that R's velocity, from the derived posture
model xi' = R^T Sigma(beta) eta, has no component across the heading (R rolls like a
unicycle), that theta' = v_R tan(delta) / l on it, and, with these, V' of the law
(:func:`claims`). The steering angle follows delta_d = atan(l omega / v) by the steering
rate zeta = k_s (delta_d - delta) (a servo; at delta = delta_d the claim above holds).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from derive.checker.system_rates import DerivedSystem
from derive.wheels.matrices import diff
from derive.wheels.spec import WheelListError
from derive.wheels.theory import Kinematics

e, th_e, kappa, v = sp.symbols("e theta_e kappa v", real=True)
k_e, k_th, k_s = sp.symbols("k_e k_theta k_s", positive=True)


@dataclass(frozen=True)
class CarGeometry:
    """R's position on the platform, the wheelbase l and the steering angle delta(beta)."""

    ahead: sp.Expr
    left: sp.Expr
    wheelbase: sp.Expr
    delta: sp.Expr  # the lead steered wheel's angle from the heading


def geometry(kin: Kinematics) -> CarGeometry:
    """The rear point R and wheelbase of a (1,1) robot whose fixed axle is across the
    heading (its wheels roll along the heading); one-line error otherwise."""
    rb = kin.robot
    c = kin.cls
    fixed = rb.of("fixed")
    if (c.delta_m, c.delta_s) != (1, 1) or not fixed:
        raise WheelListError(
            f"{rb.name}: the car-like law needs a (1,1) robot with a fixed axle; this is {c.name}"
        )
    if any(sp.simplify(sp.cos(f.sigma)) != 0 for f in fixed):
        raise WheelListError(f"{rb.name}: the car-like law needs the fixed axle across the heading")
    lead = kin.leaders[0]
    return CarGeometry(fixed[0].px, lead.py, lead.px - fixed[0].px, kin.sigma(lead) - sp.pi / 2)


def rear_velocity(kin: Kinematics, geo: CarGeometry) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """R's platform-frame velocity and the yaw rate, per unit eta, from Sigma(beta)."""
    vx, vy, w = kin.Sigma[:, 0]
    return vx - w * geo.left, vy + w * geo.ahead, w


def law_per_speed(sinc=sp.sinc) -> sp.Expr:
    """omega / v of the rear-wheel feedback law (|v| / v = sign(v)); ``sinc``: how
    sin(theta_e) / theta_e is written (sp.sinc for the export, the quotient for the proof)."""
    return kappa * sp.cos(th_e) / (1 - kappa * e) - k_e * e * sinc(th_e) - k_th * sp.sign(v) * th_e


def steering_demand(geo: CarGeometry, sinc=sp.sinc) -> sp.Expr:
    """delta_d = atan(l omega / v): the steering angle at which theta' is the law's omega."""
    return sp.atan(geo.wheelbase * law_per_speed(sinc))


#: The yaw rate, the second input of the path-frame error dynamics (v, R's speed, the first).
omega = sp.Symbol("omega", real=True)


def path_error_rates(kin: Kinematics) -> sp.Matrix:
    """[e', theta_e'] of R's path-frame error, derived: the time derivative of the error
    ``car_control`` computes (:func:`_path_frame`) along the derived posture model, with the
    path point the nearest to R (its along-track error held at 0, which gives s'), written
    in (e, theta_e, kappa) and the inputs v (R's speed along the heading) and omega (the
    yaw rate). R's velocity across the heading is the model's (0 for a car: the ``car.rolls``
    claim), so on a car the result is the unicycle path error of the module docstring,
    e' = v sin(theta_e), theta_e' = omega - kappa v cos(theta_e) / (1 - kappa e)."""
    from derive.wheels.theory import theta, x, y

    geo, _, rear, inputs = _path_frame(kin)
    ref = inputs[1][1]
    x_r, y_r, th_r, k_r = ref
    eta, s_dot = sp.symbols("eta s_dot", real=True)
    across = _exact(rear_velocity(kin, geo)[1]) * eta  # R's velocity across the heading
    # the platform origin's velocity from R's: (v, across) at R, yaw rate omega; R's world
    # velocity by the chain rule through R's place on the platform
    u, w = v + omega * geo.left, across - omega * geo.ahead
    origin = {x: sp.cos(theta) * u - sp.sin(theta) * w, y: sp.sin(theta) * u + sp.cos(theta) * w}
    origin[theta] = omega
    X, Y = sp.symbols("X_R Y_R", real=True)  # R's world position
    rates = {
        X: _exact(sum(diff(rear[0], q) * dq for q, dq in origin.items())),
        Y: _exact(sum(diff(rear[1], q) * dq for q, dq in origin.items())),
        theta: omega,
        x_r: s_dot * sp.cos(th_r),
        y_r: s_dot * sp.sin(th_r),
        th_r: k_r * s_dot,
    }

    def ddt(f: sp.Expr) -> sp.Expr:
        return sum(diff(f, q) * dq for q, dq in rates.items())

    err, along = _errors_of(X, Y, theta, ref)
    # where R is e to the left of the path point and heads theta_r + theta_e
    at = {X: x_r - e * sp.sin(th_r), Y: y_r + e * sp.cos(th_r), theta: th_r + th_e}

    def here(f: sp.Expr) -> sp.Expr:
        return _exact(sp.expand_trig(f.subs(at)))

    # the along-track error's rate is affine in s' (the path point's speed): it is held at 0
    held = here(ddt(along))
    slope = here(diff(held, s_dot))
    if slope == 0 or sp.diff(held, s_dot, 2) != 0:
        raise WheelListError(f"{kin.robot.name}: the path point's rate s' is not unique")
    s_rate = here(-held.subs(s_dot, 0) / slope)
    out = sp.Matrix([ddt(err[e]), ddt(err[th_e])]).subs(s_dot, s_rate)
    return out.applyfunc(here).subs(k_r, kappa)


def _exact(expr: sp.Expr) -> sp.Expr:
    """``expr`` in a short exact form: the trig-polynomial arithmetic's (sin^2 + cos^2 = 1,
    one quotient: :func:`derive.algebra.trigpoly.linear_trig_form`, 0 when it proves the
    expression zero), else ``sp.simplify``'s (several times slower)."""
    from derive.algebra.trigpoly import linear_trig_form, zero_by_trig_polynomials

    if zero_by_trig_polynomials(expr):
        return sp.S.Zero
    form = linear_trig_form(expr)
    return sp.simplify(expr) if form is None else form


def _residual(expr: sp.Expr) -> sp.Expr:
    """A claim's residual: 0 when the trig-polynomial arithmetic proves it zero, else what
    ``sp.simplify`` makes of it (which decides, as before: that arithmetic holds the other
    functions independent, so "not proven" is no "nonzero")."""
    from derive.algebra.trigpoly import zero_by_trig_polynomials

    return sp.S.Zero if zero_by_trig_polynomials(expr) else sp.simplify(expr)


@lru_cache(maxsize=16)
def error_system(robot: str) -> DerivedSystem:
    """The error system a claims file's ``[system]`` may be tied to (kind ``system_rates``):
    R's path-frame error [e, theta_e] of the car-like robot ``robot`` (a built-in name or a
    robot file), parameter kappa, inputs [v, omega], rates :func:`path_error_rates` of its
    derived posture model. Raises :class:`WheelListError` (one line) for a robot that is
    not a car-like (1,1) robot with a fixed axle across the heading."""
    from derive.wheels.spec import wheeled

    kin = Kinematics(wheeled(robot))
    return DerivedSystem(
        (e, th_e),
        (kappa,),
        (v, omega),
        path_error_rates(kin),
        f"path-frame error of R of {kin.robot.name}",
    )


def claims(kin: Kinematics) -> list[dict]:
    """The law's claims on this robot's derived model, each checked by SymPy: R rolls
    along the heading, theta' = v tan(delta) / l, V' = -2 k_theta |v| theta_e^2 / k_e."""
    geo = geometry(kin)
    vx, vy, w = rear_velocity(kin, geo)
    out = []
    lateral = _residual(vy)
    out.append(
        {
            "id": "car.rolls",
            "statement": "R's velocity across the heading is 0",
            "derived": str(lateral),
            "status": "holds" if lateral == 0 else "fails",
        }
    )
    yaw = _residual(w - vx * sp.tan(geo.delta) / geo.wheelbase)
    out.append(
        {
            "id": "car.yaw",
            "statement": "theta' = v_R tan(delta) / l",
            "derived": f"theta' - v_R tan(delta)/l = {yaw}",
            "status": "holds" if yaw == 0 else "fails",
        }
    )
    # V' along the derived error dynamics with theta' = v tan(delta) / l at the steering
    # demand delta = atan(l omega / v)
    delta_d = steering_demand(geo, lambda a: sp.sin(a) / a)  # theta_e != 0 (at 0, V' = 0)
    theta_dot = v * sp.tan(delta_d) / geo.wheelbase
    rates = path_error_rates(kin).subs(omega, theta_dot)
    V = e**2 + th_e**2 / k_e
    Vdot = sp.diff(V, e) * rates[0] + sp.diff(V, th_e) * rates[1]
    rest = _residual((Vdot + 2 * k_th * sp.Abs(v) * th_e**2 / k_e).subs(sp.Abs(v), sp.sign(v) * v))
    out.append(
        {
            "id": "car.lyapunov",
            "statement": "V = e^2 + theta_e^2/k_e, V' = -2 k_theta |v| theta_e^2 / k_e <= 0",
            "derived": f"V' + 2 k_theta |v| theta_e^2 / k_e = {rest}",
            "status": "holds" if rest == 0 else "fails",
        }
    )
    return out


def _errors_of(X: sp.Expr, Y: sp.Expr, heading: sp.Expr, ref: sp.Matrix):
    """R's path-frame error at world position (X, Y) and heading from the path point ref =
    [x_r, y_r, theta_r, ...]: ({e: lateral (to the left), theta_e: heading}, along-track)."""
    dx, dy = X - ref[0], Y - ref[1]
    err = {
        e: -dx * sp.sin(ref[2]) + dy * sp.cos(ref[2]),
        th_e: sp.atan2(sp.sin(heading - ref[2]), sp.cos(heading - ref[2])),
    }
    return err, dx * sp.cos(ref[2]) + dy * sp.sin(ref[2])


def _path_frame(kin: Kinematics):
    """The symbols of the law's inputs and the path-frame error of R they give: one source
    for ``car_control`` and ``car_errors``."""
    from derive.wheels.theory import theta, x, y

    geo = geometry(kin)
    ref = sp.Matrix(sp.symbols("x_r y_r theta_r kappa_r", real=True))
    v_r = sp.Symbol("v_r", real=True)
    gains = sp.Matrix([k_e, k_th, k_s])
    xr = x + sp.cos(theta) * geo.ahead - sp.sin(theta) * geo.left
    yr = y + sp.sin(theta) * geo.ahead + sp.cos(theta) * geo.left
    err = {**_errors_of(xr, yr, theta, ref)[0], kappa: ref[3], v: v_r}
    inputs = [
        ("z", kin.z),
        ("ref", ref),
        ("v_r", sp.Matrix([v_r])),
        ("k", gains),
        ("p", kin.robot.p),
    ]
    return geo, err, sp.Matrix([xr, yr]), inputs


def control_spec(kin: Kinematics):
    """car_control(z, ref, v_r, k, p) -> u = [eta, zeta]: the law on the derived posture
    model. ref = [x_r, y_r, theta_r, kappa_r], the path point nearest R; v_r R's speed;
    k = [k_e, k_theta, k_s]; eta makes R's speed v_r, zeta = k_s (delta_d - delta)."""
    from derive.export.export import FunctionSpec

    geo, err, _, inputs = _path_frame(kin)
    vx_unit = rear_velocity(kin, geo)[0]
    delta_d = steering_demand(geo).xreplace(err)
    u = sp.Matrix([err[v] / vx_unit, k_s * (delta_d - geo.delta)])
    return FunctionSpec(
        "car_control",
        "rear-wheel feedback (De Luca, Oriolo, Samson 1998): u = [eta, zeta] on the "
        "path-frame error of R; V = e^2 + theta_e^2/k_e, V' = -2 k_theta |v| theta_e^2/k_e",
        inputs,
        [("u", u)],
    )


def errors_spec(kin: Kinematics):
    """car_errors(z, ref, v_r, k, p) -> (err, rear): what the runtime reports of a car run,
    from the same expressions as ``car_control``: err = [e, theta_e, delta, delta_d, V]
    (V = e^2 + theta_e^2 / k_e) and R's world position rear = [x_R, y_R]; plus the
    wheelbase l and R's place on the platform, geo = [l, R_ahead, R_left] (for drawing)."""
    from derive.export.export import FunctionSpec

    geo, err, rear, inputs = _path_frame(kin)
    delta_d = steering_demand(geo).xreplace(err)
    out = sp.Matrix([err[e], err[th_e], geo.delta, delta_d, err[e] ** 2 + err[th_e] ** 2 / k_e])
    return FunctionSpec(
        "car_errors",
        "[e, theta_e, delta, delta_d, V] of the car law's path-frame error of R, R's "
        "position and [l, R_ahead, R_left]",
        inputs,
        [("err", out), ("rear", rear), ("geo", sp.Matrix([geo.wheelbase, geo.ahead, geo.left]))],
    )
