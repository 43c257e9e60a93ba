"""The robot's model derived from first principles (Sections II-IV, eqs. 1-10).

Geometry (Fig. 1): q = [x, y, phi] is the pose of the centre of mass C_c. The axle
midpoint C_0 lies a distance d ahead of C_c along the heading h = [cos phi, sin phi];
the driving wheels sit at C_0 -/+ L n, n = [-sin phi, cos phi] pointing left, so the
right wheel is at C_0 - L n. Each wheel (mass m_w, inertia I_m about a diameter) and
the platform (mass m_c, inertia I_c about C_c) contribute kinetic energy; the spin of
the wheels about their axles is not modelled, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from derive import symbols as s

heading = sp.Matrix([sp.cos(s.phi), sp.sin(s.phi)])
normal = sp.Matrix([-sp.sin(s.phi), sp.cos(s.phi)])


def point_velocity(position: sp.Matrix) -> sp.Matrix:
    """Planar velocity of a body point given by its position as a function of q."""
    return position.jacobian(s.q) * s.qdot


def axle_midpoint() -> sp.Matrix:
    """Position of C_0, the midpoint between the driving wheels (Section II)."""
    return sp.Matrix([s.x, s.y]) + s.d * heading


def wheel_centres() -> tuple[sp.Matrix, sp.Matrix]:
    """Positions of the right and left wheel centres."""
    c0 = axle_midpoint()
    return c0 - s.L * normal, c0 + s.L * normal


def kinetic_energy() -> sp.Expr:
    """Kinetic energy T(q, qdot) of platform and two driving wheels."""
    vc = point_velocity(sp.Matrix([s.x, s.y]))
    t = sp.Rational(1, 2) * s.m_c * (vc.T * vc)[0] + sp.Rational(1, 2) * s.I_c * s.phidot**2
    for centre in wheel_centres():
        vw = point_velocity(centre)
        t += sp.Rational(1, 2) * s.m_w * (vw.T * vw)[0] + sp.Rational(1, 2) * s.I_m * s.phidot**2
    return sp.expand(sp.trigsimp(sp.expand(t)))


def mass_matrix(t: sp.Expr) -> sp.Matrix:
    """Inertia matrix M(q) of eq. (1): the Hessian of T in qdot."""
    return sp.hessian(t, s.qdot).applyfunc(sp.simplify)


def christoffel_matrix(M: sp.Matrix) -> sp.Matrix:
    """Coriolis/centripetal matrix C(q, qdot) of eq. (1) by Christoffel symbols of the first kind.

    C[k, j] = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qdot_i, the choice that makes
    Mdot - 2C skew-symmetric.
    """
    n = len(s.q)
    C = sp.zeros(n, n)
    for kk in range(n):
        for j in range(n):
            C[kk, j] = sum(
                sp.Rational(1, 2)
                * (
                    sp.diff(M[kk, j], s.q[i])
                    + sp.diff(M[kk, i], s.q[j])
                    - sp.diff(M[i, j], s.q[kk])
                )
                * s.qdot[i]
                for i in range(n)
            )
    return C.applyfunc(sp.simplify)


def constraint_matrix() -> sp.Matrix:
    """A(q) of eq. (2), 1x3: the axle midpoint C_0 does not slip sideways."""
    lateral = (point_velocity(axle_midpoint()).T * normal)[0]
    # A qdot = 0 written with the paper's sign convention: x' sin(phi) - y' cos(phi) - ...
    return -sp.Matrix([[sp.diff(lateral, qd) for qd in s.qdot]]).applyfunc(sp.simplify)


def input_matrix() -> sp.Matrix:
    """B(q) of eq. (1), 3x2, from the virtual work of the wheel torques tau = [tau_r, tau_l].

    A torque tau_i on a wheel of radius r pushes the robot forward at the wheel's contact
    point with force tau_i / r along the heading.
    """
    cols = []
    for centre in wheel_centres():
        jac = centre.jacobian(s.q)  # virtual displacement of the contact point
        cols.append((jac.T * heading / s.r).applyfunc(sp.simplify))
    return sp.Matrix.hstack(*cols)


def body_velocity_basis() -> sp.Matrix:
    """S(q) of eq. (7): qdot = S V with V = [v, omega], v the forward speed of C_0."""
    vc0 = s.v * heading  # C_0 moves along the heading only
    vc = vc0 - s.d * s.omega * normal  # C_c = C_0 - d h, so v_Cc = v_C0 - d omega n
    qd = sp.Matrix([vc[0], vc[1], s.omega])
    return qd.jacobian(s.V)


def wheel_speed_matrix() -> sp.Matrix:
    """H of eq. (6), ordered W = [omega_R, omega_L] (right wheel first, as tau).

    A wheel's ground speed is v plus omega times its signed lateral offset: the right wheel
    sits at -L along n, so its speed is v + L omega.
    """
    speeds = sp.Matrix([s.v + s.L * s.omega, s.v - s.L * s.omega]) / s.r
    return speeds.jacobian(s.V)


def wheel_rate_basis(S: sp.Matrix, H: sp.Matrix) -> sp.Matrix:
    """S of eq. (5): qdot = S_W W with W = [omega_R, omega_L], i.e. S_W = S H^-1."""
    return (S * H.inv()).applyfunc(sp.simplify)


@dataclass(frozen=True)
class Model:
    """Every object of Sections III-IV that the toolkit derives, keyed by the paper's names."""

    T: sp.Expr
    M: sp.Matrix
    C: sp.Matrix
    Cqdot: sp.Matrix
    G: sp.Matrix
    A: sp.Matrix
    B: sp.Matrix
    S: sp.Matrix
    Sdot: sp.Matrix
    H: sp.Matrix
    S_W: sp.Matrix
    Mbar: sp.Matrix
    Cbar: sp.Matrix
    Bbar: sp.Matrix
    Vdot: sp.Matrix

    @property
    def kinematics(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution qdot -> S V (eq. 7), for evaluating expressions along the model."""
        return dict(zip(s.qdot, self.S * s.V, strict=True))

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
    Sdot = sp.Matrix(s.time_derivative(S, {s.phi: s.phidot})).subs(kin)
    Mbar = (S.T * M * S).applyfunc(sp.simplify)
    Cbar = (S.T * M * Sdot + S.T * C.subs(kin) * S).applyfunc(sp.simplify)
    Bbar = (S.T * B).applyfunc(sp.simplify)
    return Sdot.applyfunc(sp.simplify), Mbar, Cbar, Bbar


@cache
def derive_model() -> Model:
    """Run the whole model derivation once (cached)."""
    T = kinetic_energy()
    M = mass_matrix(T)
    C = christoffel_matrix(M)
    S = body_velocity_basis()
    H = wheel_speed_matrix()
    kin = dict(zip(s.qdot, S * s.V, strict=True))
    Sdot, Mbar, Cbar, Bbar = reduced(S, M, C, input_matrix(), kin)
    tau_bar = Bbar * s.tau
    Vdot = (Mbar.LUsolve(tau_bar - Cbar * s.V)).applyfunc(sp.simplify)
    return Model(
        T=T,
        M=M,
        C=C,
        Cqdot=(C * s.qdot).applyfunc(sp.simplify),
        G=sp.zeros(3, 1),
        A=constraint_matrix(),
        B=input_matrix(),
        S=S,
        Sdot=Sdot,
        H=H,
        S_W=wheel_rate_basis(S, H),
        Mbar=Mbar,
        Cbar=Cbar,
        Bbar=Bbar,
        Vdot=Vdot,
    )
