"""The robot's model derived from first principles (Sections II-IV, eqs. 1-10).

Geometry (Fig. 1): q = [x, y, phi] is the pose of the centre of mass C_c. The axle
midpoint C_0 lies a distance d ahead of C_c along the heading h = [cos phi, sin phi];
the driving wheels sit at C_0 -/+ L n, n = [-sin phi, cos phi] pointing left, so the
right wheel is at C_0 - L n. Each wheel (mass m_w, inertia I_m about a diameter) and
the platform (mass m_c, inertia I_c about C_c) contribute kinetic energy; the spin of
the wheels about their axles is not modelled, as in the paper.

Other robots are described by a robot file (:mod:`derive.model.robot`): rigid payloads fixed to
the platform add their kinetic energy to T(q, qdot). A wheel spin inertia I_w about the axle
needs the wheel angles as coordinates: the model is then derived on
q_f = [x, y, phi, theta_R, theta_L] with the three constraints (no side slip, two rolling
constraints), the wheel torques acting on the wheel angles, and projected on the admissible
motions qdot_f = S_f V, S_f = [S; H] (d'Alembert's principle for nonholonomic constraints:
substituting the rolling constraints into the Lagrangian would be wrong).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.symbols import matmul
from derive.algebra.trigpoly import (
    expanded,
    is_laurent_polynomial,
    linear_trig_form,
    linear_trig_simplified,
    monomial_form,
    polynomial_hessian,
    simplify_once,
)
from derive.model.robot import Payload, Robot, robot

heading = sp.Matrix([sp.cos(s.phi), sp.sin(s.phi)])


def simplified(expr: sp.Expr) -> sp.Expr:
    """``sp.simplify(expr)``, once per distinct expression and process (a symmetric matrix's
    mirrored entries, the same entry in two robots' models are computed once).

    An entry that sin^2 + cos^2 = 1 brings to the form linear in each angle's sine and cosine
    (:func:`derive.algebra.trigpoly.linear_trig_form`, polynomial arithmetic; an angle that cancels,
    as in S^T M S, leaves no trig function at all) is simplified from that form instead of
    through ``trigsimp``'s search on the raw entry: the same result on every entry of the
    paper's robot, fareh_loaded, their error dynamics (13) and the Burger- and Pioneer-like
    test URDFs, 10-15x faster where the angle cancels; where the form keeps sines and cosines
    of the class of :func:`derive.algebra.trigpoly.linear_trig_simplified`, ``simplify`` skips
    ``trigsimp``'s search (the same result on those entries, 5-10x faster)."""
    out = _SIMPLIFIED.get(expr)
    if out is None:
        out = _SIMPLIFIED[expr] = _simplify(expr)
    return out


def _simplify(expr: sp.Expr) -> sp.Expr:
    term = monomial_form(expr)
    if term is not None:
        return term
    if expr.has(sp.sin, sp.cos, sp.tan):
        quick = linear_trig_simplified(expr)
        if quick is not None:
            return quick
        linear = linear_trig_form(expr)
        if linear is not None:
            return simplify_once(linear)
    return simplify_once(expr)


#: expression -> :func:`simplified`
_SIMPLIFIED: dict[sp.Expr, sp.Expr] = {}


def simplified_matrix(m: sp.Matrix) -> sp.Matrix:
    """Every entry :func:`simplified`."""
    return m.applyfunc(simplified)


normal = sp.Matrix([-sp.sin(s.phi), sp.cos(s.phi)])


def point_velocity(position: sp.Matrix) -> sp.Matrix:
    """Planar velocity of a body point given by its position as a function of q."""
    return matmul(s.jacobian(position, s.q), s.qdot)


def axle_midpoint() -> sp.Matrix:
    """Position of C_0, the midpoint between the driving wheels (Section II)."""
    return sp.Matrix([s.x, s.y]) + s.d * heading


def wheel_centres() -> tuple[sp.Matrix, sp.Matrix]:
    """Positions of the right and left wheel centres."""
    c0 = axle_midpoint()
    return c0 - s.L * normal, c0 + s.L * normal


def payload_centre(body: Payload) -> sp.Matrix:
    """Position of a payload's centre: ``ahead`` along the heading, ``left`` along n, from C_c."""
    return sp.Matrix([s.x, s.y]) + body.ahead * heading + body.left * normal


@dataclass(frozen=True)
class Body:
    """A rigid body of the planar model: its centre (a function of q), mass and yaw inertia."""

    name: str
    centre: sp.Matrix
    mass: sp.Expr
    inertia: sp.Expr  # about the vertical through the centre

    def twist_jacobian(self) -> sp.Matrix:
        """J with [v_x, v_y, phidot] of the body = J qdot (the centre's velocity, the yaw rate)."""
        return sp.Matrix.vstack(s.jacobian(self.centre, s.q), sp.Matrix([[0, 0, 1]]))


def bodies(payloads: tuple[Payload, ...] = ()) -> list[Body]:
    """The platform, the right and left wheels, then the payloads: every body of T(q, qdot)."""
    right, left = wheel_centres()
    out = [
        Body("platform", sp.Matrix([s.x, s.y]), s.m_c, s.I_c),
        Body("right wheel", right, s.m_w, s.I_m),
        Body("left wheel", left, s.m_w, s.I_m),
    ]
    out += [
        Body(f"payload {i}", payload_centre(b), b.m, b.inertia)
        for i, b in enumerate(payloads, start=1)
    ]
    return out


def kinetic_energy(payloads: tuple[Payload, ...] = ()) -> sp.Expr:
    """Kinetic energy T(q, qdot) = sum over :func:`bodies` of m |v|^2 / 2 + I phidot^2 / 2."""
    t = sp.Integer(0)
    for body in bodies(payloads):
        vb = point_velocity(body.centre)
        t += sp.Rational(1, 2) * body.mass * matmul(vb.T, vb)[0]
        t += sp.Rational(1, 2) * body.inertia * s.phidot**2
    # linear in sin(phi), cos(phi) once sin^2 + cos^2 = 1 is applied (polynomial arithmetic):
    # the form trigsimp reaches too (it is unique), without trigsimp's search
    linear = linear_trig_form(t)
    return expanded(linear) if linear is not None else sp.expand(sp.trigsimp(sp.expand(t)))


def mass_matrix(t: sp.Expr, qdot: sp.Matrix = s.qdot) -> sp.Matrix:
    """Inertia matrix M(q) of eq. (1): the Hessian of T in qdot (by polynomial arithmetic
    where T is an expanded polynomial, :func:`derive.algebra.trigpoly.polynomial_hessian`)."""
    hess = polynomial_hessian(t, list(qdot))
    return simplified_matrix(sp.hessian(t, qdot) if hess is None else hess)


def christoffel_matrix(M: sp.Matrix, q: sp.Matrix = s.q, qdot: sp.Matrix = s.qdot) -> sp.Matrix:
    """Coriolis/centripetal matrix C(q, qdot) of eq. (1) by Christoffel symbols of the first kind.

    C[k, j] = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qdot_i, the choice that makes
    Mdot - 2C skew-symmetric.
    """
    n = len(q)
    derivatives: dict = {}  # dM_ab/dq_c, each computed once (the sums below ask for each thrice)

    def dM(a: int, b: int, c: int) -> sp.Expr:
        key = (M[a, b], c)
        if key not in derivatives:
            derivatives[key] = s.diff(M[a, b], q[c])
        return derivatives[key]

    C = sp.zeros(n, n)
    for kk in range(n):
        for j in range(n):
            C[kk, j] = sum(
                sp.Rational(1, 2) * (dM(kk, j, i) + dM(kk, i, j) - dM(i, j, kk)) * qdot[i]
                for i in range(n)
            )
    return simplified_matrix(C)


def constraint_matrix() -> sp.Matrix:
    """A(q) of eq. (2), 1x3: the axle midpoint C_0 does not slip sideways."""
    lateral = matmul(point_velocity(axle_midpoint()).T, normal)[0]
    # A qdot = 0 written with the paper's sign convention: x' sin(phi) - y' cos(phi) - ...
    return -simplified_matrix(sp.Matrix([[s.diff(lateral, qd) for qd in s.qdot]]))


def input_matrix() -> sp.Matrix:
    """B(q) of eq. (1), 3x2, from the virtual work of the wheel torques tau = [tau_r, tau_l].

    A torque tau_i on a wheel of radius r pushes the robot forward at the wheel's contact
    point with force tau_i / r along the heading.
    """
    cols = []
    for centre in wheel_centres():
        jac = s.jacobian(centre, s.q)  # virtual displacement of the contact point
        cols.append(simplified_matrix(matmul(jac.T, heading) / s.r))
    return sp.Matrix.hstack(*cols)


def body_velocity_basis() -> sp.Matrix:
    """S(q) of eq. (7): qdot = S V with V = [v, omega], v the forward speed of C_0."""
    vc0 = s.v * heading  # C_0 moves along the heading only
    vc = vc0 - s.d * s.omega * normal  # C_c = C_0 - d h, so v_Cc = v_C0 - d omega n
    qd = sp.Matrix([vc[0], vc[1], s.omega])
    return s.jacobian(qd, s.V)


def wheel_speed_matrix() -> sp.Matrix:
    """H of eq. (6), ordered W = [omega_R, omega_L] (right wheel first, as tau).

    A wheel's ground speed is v plus omega times its signed lateral offset: the right wheel
    sits at -L along n, so its speed is v + L omega.
    """
    speeds = sp.Matrix([s.v + s.L * s.omega, s.v - s.L * s.omega]) / s.r
    return s.jacobian(speeds, s.V)


def wheel_rate_basis(S: sp.Matrix, H: sp.Matrix) -> sp.Matrix:
    """S of eq. (5): qdot = S_W W with W = [omega_R, omega_L], i.e. S_W = S H^-1."""
    return simplified_matrix(matmul(S, H.inv()))


@dataclass(frozen=True)
class FullModel:
    """The model on q_f = [x, y, phi, theta_R, theta_L], wheel angles as coordinates."""

    q: sp.Matrix
    qdot: sp.Matrix
    T: sp.Expr
    M: sp.Matrix
    C: sp.Matrix
    A: sp.Matrix  # 3 x 5: no side slip of C_0, rolling of each wheel
    B: sp.Matrix  # 5 x 2: the wheel torques act on the wheel angles
    S: sp.Matrix  # 5 x 2: qdot_f = S_f V
    Sdot: sp.Matrix


class _Derived:
    """A field of :class:`Model` derived from the others on first use, unless given (a
    descriptor-typed dataclass field: ``Model(C=...)`` and ``dataclasses.replace`` set it,
    and a copy by ``replace`` keeps the original's value, as for any field)."""

    def __init__(self, derive: Callable[[Model], sp.Matrix]) -> None:
        self.derive = derive

    def __set_name__(self, owner: type, name: str) -> None:
        self.key = f"_{name}"

    def __get__(self, model: Model | None, owner: type | None = None):
        if model is None:
            return _LATER  # the field's default: derived on first use
        value = model.__dict__.get(self.key)
        if value is None:
            value = model.__dict__[self.key] = self.derive(model)
        return value

    def __set__(self, model: Model, value) -> None:
        if value is not _LATER:
            model.__dict__[self.key] = value


_LATER = object()  # a derived field's value until its first use


@dataclass(frozen=True, kw_only=True)
class Model:
    """Every object of Sections III-IV that the toolkit derives, keyed by the paper's names.

    C, Cqdot, B, Sdot and S_W are derived on first use when not given (:data:`LAZY_OBJECTS`):
    a robot's exports and model claims read none of them, and with wheel spin inertia
    (Mbar from the full model) not even C, B or Sdot, 0.2 s of simplify for fareh_loaded.
    The paper's robot derives them all before its claims processes fork (every_object)."""

    T: sp.Expr
    M: sp.Matrix
    C: sp.Matrix = _Derived(lambda m: christoffel_matrix(m.M))
    Cqdot: sp.Matrix = _Derived(lambda m: simplified_matrix(matmul(m.C, s.qdot)))
    G: sp.Matrix
    A: sp.Matrix
    B: sp.Matrix = _Derived(lambda m: input_matrix())
    S: sp.Matrix
    Sdot: sp.Matrix = _Derived(lambda m: simplified_matrix(rate_along(m.S, m.kinematics)))
    H: sp.Matrix
    S_W: sp.Matrix = _Derived(lambda m: wheel_rate_basis(m.S, m.H))
    Mbar: sp.Matrix
    Cbar: sp.Matrix
    Bbar: sp.Matrix
    Vdot: sp.Matrix

    # Not dataclass fields, so that field-wise copies (dataclasses.replace) stay what they
    # were: the robot it was derived for, and with wheel spin inertia the full model on
    # [x, y, phi, theta_R, theta_L] (set by derive_model).
    robot = None
    full = None

    def every_object(self) -> Model:
        """This model, with every object derived on first use derived now (so that the
        processes forked after it do not each derive them)."""
        for name in LAZY_OBJECTS:
            getattr(self, name)
        return self

    @property
    def p(self) -> sp.Matrix:
        """The parameter vector p in calling order (the paper's [m_c, m_w, L, r, d, I_c, I_m])."""
        return self.robot.p if self.robot is not None else s.p

    @property
    def kinematics(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution qdot -> S V (eq. 7), for evaluating expressions along the model."""
        return dict(zip(s.qdot, matmul(self.S, s.V), strict=True))

    @property
    def Mbardot(self) -> sp.Matrix:
        """dMbar/dt along the motion qdot = S V (the rate P2, eq. 11, and (21) need)."""
        return sp.Matrix(s.time_derivative(self.Mbar, s.Q_RATES)).subs(self.kinematics)

    @property
    def wheel_rates(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution of the wheel rates [omega_R, omega_L] by H V (eq. 6)."""
        return dict(zip((s.omega_r_w, s.omega_l_w), self.H * s.V, strict=True))


def reduced(S: sp.Matrix, M: sp.Matrix, C: sp.Matrix, B: sp.Matrix, kin: dict):
    """Mbar = S^T M S, Cbar = S^T M Sdot + S^T C S, Bbar = S^T B (eq. 10), along qdot = S V."""
    Sdot = rate_along(S, kin)
    Mbar = simplified_matrix(matmul(matmul(S.T, M), S))
    Cbar = simplified_matrix(matmul(matmul(S.T, M), Sdot) + matmul(matmul(S.T, C.subs(kin)), S))
    Bbar = simplified_matrix(matmul(S.T, B))
    return simplified_matrix(Sdot), Mbar, Cbar, Bbar


def rate_along(S: sp.Matrix, kin: dict) -> sp.Matrix:
    """dS/dt along qdot = S V (S depends on q through phi only), not simplified."""
    return sp.Matrix(s.time_derivative(S, {s.phi: s.phidot})).subs(kin)


def full_model(T: sp.Expr, S: sp.Matrix, H: sp.Matrix, spin: sp.Symbol) -> FullModel:
    """The model with the wheel angles as coordinates (robots with wheel spin inertia).

    T_f = T + I_w (thetadot_R^2 + thetadot_L^2) / 2: a wheel's angular velocity is phidot
    about the vertical plus thetadot about its axle, principal axes of the wheel, so the spin
    adds no cross term. Constraints A_f qdot_f = 0: no side slip of C_0 (2), and each
    wheel's contact point at rest, r thetadot = (velocity of its centre) . heading.
    """
    qf = sp.Matrix([*s.q, s.theta_R, s.theta_L])
    qfdot = sp.Matrix([*s.qdot, s.thetadot_R, s.thetadot_L])
    Tf = T + spin * (s.thetadot_R**2 + s.thetadot_L**2) / 2
    Mf = mass_matrix(expanded(Tf), qfdot)  # the Hessian of Tf (expanded: by polynomials)
    Cf = christoffel_matrix(Mf, qf, qfdot)
    rows = [list(constraint_matrix()) + [0, 0]]
    for i, centre in enumerate(wheel_centres()):
        ahead = matmul(point_velocity(centre).T, heading)[0]
        rolling = ahead - s.r * qfdot[3 + i]
        rows.append([s.diff(rolling, qd) for qd in qfdot])
    Af = sp.Matrix(rows[:1] + list(simplified_matrix(sp.Matrix(rows[1:])).tolist()))
    Bf = sp.Matrix([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1]])
    Sf = sp.Matrix.vstack(S, H)
    kin = dict(zip(s.qdot, matmul(S, s.V), strict=True))
    Sfdot = rate_along(Sf, kin)
    return FullModel(qf, qfdot, Tf, Mf, Cf, Af, Bf, Sf, simplified_matrix(Sfdot))


def reduced_full(f: FullModel) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """Mbar, Cbar, Bbar of eq. (10) projected from the full model: S_f^T M_f S_f, ..."""
    kin = dict(zip(f.qdot, matmul(f.S, s.V), strict=True))
    ST = f.S.T
    Mbar = simplified_matrix(matmul(matmul(ST, f.M), f.S))
    Cbar = simplified_matrix(
        matmul(matmul(ST, f.M), f.Sdot) + matmul(matmul(ST, f.C.subs(kin)), f.S)
    )
    Bbar = simplified_matrix(matmul(ST, f.B))
    return Mbar, Cbar, Bbar


def reduced_acceleration(Mbar: sp.Matrix, rhs: sp.Matrix, payloads: bool) -> sp.Matrix:
    """Vdot = Mbar^-1 (Bbar tau - Cbar V) of eq. (10).

    Without payloads the solution is simplified. With payloads Mbar's entries are
    polynomials in many parameters and simplify's polynomial gcds grow out of reach (four
    payloads: more than 5 minutes), so Vdot = adj(Mbar) rhs / det(Mbar), each factor expanded.
    """
    if not payloads:
        return simplified_matrix(Mbar.LUsolve(rhs))
    det = expanded(_determinant(Mbar))
    return matmul(Mbar.adjugate(), rhs).applyfunc(lambda e: expanded(e) / det)


def _determinant(m: sp.Matrix) -> sp.Expr:
    """det(m) as :func:`expanded` writes it: for a 2 x 2 matrix of Laurent polynomials
    (:func:`derive.algebra.trigpoly.is_laurent_polynomial`) a d - b c, whose expansion is the
    canonical sum of the determinant's terms, the one ``expanded(m.det())`` gives (Bareiss's
    quotients, cancelled, are the same Laurent polynomial) without SymPy's cancellations
    (15x faster on fareh_loaded's Mbar); else ``m.det()``."""
    if m.shape == (2, 2) and all(is_laurent_polynomial(e) for e in m):
        return m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return m.det()


def derive_model(robot_file: str | None = None) -> Model:
    """Run the whole model derivation once per robot (cached); default: the paper's robot.

    ``robot_file``: a built-in robot's name or a robot file's path (see :mod:`derive.model.robot`).
    ``derive_model()`` and ``derive_model(None)`` are one call (the cache's key is the
    argument's value, not how it was passed): the paper's pipeline asks for both (its model,
    and :func:`derive.model.control.derive_control`'s), which derived the model twice.
    """
    return _derive_model(robot_file)


@cache
def _derive_model(robot_file: str | None) -> Model:
    return model_of(robot() if robot_file is None else robot(robot_file))


def model_of(rb: Robot) -> Model:
    """The model derivation for a validated robot description (:func:`derive_model` reads it)."""
    T = kinetic_energy(rb.payloads)
    M = mass_matrix(T)
    S = body_velocity_basis()
    H = wheel_speed_matrix()
    kin = dict(zip(s.qdot, matmul(S, s.V), strict=True))
    full, known = None, {}
    if rb.spin is None:
        known["C"], known["B"] = christoffel_matrix(M), input_matrix()
        known["Sdot"], Mbar, Cbar, Bbar = reduced(S, M, known["C"], known["B"], kin)
    else:  # projected from the full model; the 3-coordinate projection would be discarded
        full = full_model(T, S, H, rb.spin)
        Mbar, Cbar, Bbar = reduced_full(full)
    Vdot = reduced_acceleration(Mbar, matmul(Bbar, s.tau) - matmul(Cbar, s.V), bool(rb.payloads))
    model = Model(
        T=T,
        M=M,
        G=sp.zeros(3, 1),
        A=constraint_matrix(),
        S=S,
        H=H,
        Mbar=Mbar,
        Cbar=Cbar,
        Bbar=Bbar,
        Vdot=Vdot,
        **known,  # the objects derived on first use that are known already
    )
    object.__setattr__(model, "robot", rb)  # frozen: set once, here
    object.__setattr__(model, "full", full)
    return model


#: The objects of :class:`Model` derived on first use.
LAZY_OBJECTS = ("C", "Cqdot", "B", "Sdot", "S_W")
