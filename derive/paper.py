"""The paper as data: what Fareh et al. print, keyed by equation number.

Each entry is transcribed as printed, misprints included (theta for phi, a four-entry G,
y-dot for phi-dot, ...). Nothing here is derived and nothing here says which entries are
wrong: that is for :mod:`derive.compare` to find. ``build`` receives an environment of
the paper's named objects (``S``, ``M``, ``Mbar``, ...) for equations that use them.
"""

from __future__ import annotations

import sympy as sp
from sympy import cos, sin

from derive import symbols as s
from derive.compare import Printed

PAPER = (
    'R. Fareh, M. Saad, S. Khadraoui, T. Rabie, "Lyapunov-Based Tracking Control for '
    'Nonholonomic Wheeled Mobile Robot"'
)

# Definitions printed under eq. (1).
m = s.m_c + 2 * s.m_w
I = s.I_c + 2 * s.m_w * (s.d**2 + s.L**2) + 2 * s.I_m
phi, d, L, r = s.phi, s.d, s.L, s.r

#: An arbitrary vector X of P2 (eq. 11).
X1, X2 = sp.symbols("X_1 X_2", real=True)
X = sp.Matrix([X1, X2])

#: S of eq. (7) as printed.
S7 = sp.Matrix([[cos(phi), d * sin(phi)], [sin(phi), -d * cos(phi)], [0, 1]])
#: S of eq. (5) as printed (wheel-rate form).
S5 = (r / (2 * L)) * sp.Matrix(
    [
        [L * cos(phi) + d * sin(phi), L * cos(phi) - d * sin(phi)],
        [L * sin(phi) - d * cos(phi), L * sin(phi) + d * cos(phi)],
        [1, -1],
    ]
)
#: W as printed after eq. (5): W = [omega_l, omega_r]^T.
W_printed = sp.Matrix([s.omega_l_w, s.omega_r_w])
#: H of eq. (6) as printed.
H6 = sp.Matrix([[1 / r, L / r], [1 / r, -L / r]])
#: A(q) as printed (A^T = [sin phi, -cos phi, -d]^T).
A1 = sp.Matrix([[sin(phi), -cos(phi), -d]])


def _entries(*items: Printed) -> dict[str, Printed]:
    return {it.id: it for it in items}


MODEL = _entries(
    Printed(
        "eq1.M",
        "M(q) = [m, 0, -2 m_w d sin(phi); 0, m, 2 m_w d cos(phi); -2 m_w d sin(phi), "
        "2 m_w d cos(phi), I], m = m_c + 2 m_w, I = I_c + 2 m_w (d^2 + L^2) + 2 I_m",
        lambda env: sp.Matrix(
            [
                [m, 0, -2 * s.m_w * d * sin(phi)],
                [0, m, 2 * s.m_w * d * cos(phi)],
                [-2 * s.m_w * d * sin(phi), 2 * s.m_w * d * cos(phi), I],
            ]
        ),
    ),
    Printed(
        "eq1.Cqdot",
        "C(q, qdot) qdot = [-2 m_w theta'^2 d cos(phi), -2 m_w theta'^2 d sin(phi), 0]^T",
        lambda env: sp.Matrix(
            [
                -2 * s.m_w * s.thetadot**2 * d * cos(phi),
                -2 * s.m_w * s.thetadot**2 * d * sin(phi),
                0,
            ]
        ),
    ),
    Printed("eq1.G", "G = [0, 0, 0, 0]^T (flat terrain)", lambda env: sp.zeros(4, 1)),
    Printed("eq1.A", "A^T = [sin(phi), -cos(phi), -d]^T", lambda env: A1),
    Printed(
        "eq1.B",
        "B(q) = (1/r) [cos(phi), cos(phi); sin(phi), sin(phi); L, -L]",
        lambda env: sp.Matrix([[cos(phi), cos(phi)], [sin(phi), sin(phi)], [L, -L]]) / r,
    ),
    Printed(
        "eq3",
        "x' sin(phi) - y' cos(phi) = 0 (the constraint A(q) qdot = 0 written out)",
        lambda env: sp.Matrix([s.xdot * sin(phi) - s.ydot * cos(phi)]),
    ),
    Printed("eq4", "A(q) S(q) = 0 (S of eq. 7)", lambda env: env["A"] * env["S"]),
    Printed("eq4.S5", "A(q) S(q) = 0 (S of eq. 5)", lambda env: env["A"] * env["S_W"]),
    Printed(
        "eq5",
        "qdot = S W, S = (r/2L)[L cos(phi) + d sin(phi), L cos(phi) - d sin(phi); "
        "L sin(phi) - d cos(phi), L sin(phi) + d cos(phi); 1, -1], W = [omega_l, omega_r]^T",
        lambda env: s.qdot - S5 * W_printed,
    ),
    Printed(
        "eq6",
        "[omega_l, omega_r]^T = [1/r, L/r; 1/r, -L/r] [v, omega]^T",
        lambda env: W_printed - H6 * s.V,
    ),
    Printed(
        "eq7",
        "[x', y', y']^T = [cos(phi), d sin(phi); sin(phi), -d cos(phi); 0, 1] [v, omega]^T = S V",
        lambda env: sp.Matrix([s.xdot, s.ydot, s.ydot]) - S7 * s.V,
    ),
    Printed(
        "eq8",
        "qdot = S V => qddot = Sdot V + S Vdot",
        lambda env: env["Sdot"] * s.V + S7 * s.Vdot,
    ),
    Printed(
        "eq10",
        "Mbar Vdot + Cbar V = taubar with Mbar = S^T M S, Cbar = S^T M Sdot + S^T C S, "
        "taubar = S^T B tau",
        lambda env: (
            (env["S"].T * env["M"] * env["S"]) * s.Vdot
            + (env["S"].T * env["M"] * env["Sdot"] + env["S"].T * env["C"] * env["S"]) * s.V
            - env["S"].T * env["B"] * s.tau
        ),
    ),
    Printed(
        "eq11",
        "X^T (Mbar - 2 Cbar) X = 0 for all X (P2, skew-symmetry)",
        lambda env: X.T * (env["Mbar"] - 2 * env["Cbar"]) * X,
    ),
)


# --------------------------------------------------------------------------------------
# Section IV and the appendix
# --------------------------------------------------------------------------------------
ex, ey, ephi, v, w = s.ex, s.ey, s.ephi, s.v, s.omega
v_d, w_d = s.v_r, s.omega_r  # the paper's v_d, omega_d
xd_dot, yd_dot, phi_d = s.xdot_r, s.ydot_r, s.phi_r
th = s.theta


def _quad(vec: sp.Matrix, mat, other: sp.Matrix | None = None) -> sp.Matrix:
    return vec.T * mat * (vec if other is None else other)


CONTROL = _entries(
    Printed(
        "eq13",
        "x~' = omega y~ - v + v_d cos(phi); y~' = -omega x~ + v_d sin(phi); phi~' = omega_d - omega",
        lambda env: sp.Matrix([w * ey - v + v_d * cos(phi), -w * ex + v_d * sin(phi), w_d - w]),
    ),
    Printed(
        "eq14",
        "V = [k_x x~ + v_d cos(phi~), omega_d + k_1 v_d y~]^T, k_1 > 0, k_x > 0",
        lambda env: sp.Matrix([s.k_x * ex + v_d * cos(ephi), w_d + s.k_1 * v_d * ey]),
    ),
    Printed(
        "eq15",
        "W = x~^2/2 + y~^2/2 + (1 - cos(phi~))/k_1 is a positive Lyapunov function",
        lambda env: sp.Matrix([ex**2 / 2 + ey**2 / 2 + (1 - cos(ephi)) / s.k_1]),
    ),
    Printed(
        "eq16.line2",
        "W' = x~ (omega y~ - v + v_d cos(theta)) + y~ (-omega x~ + v_d sin(theta)) "
        "+ (omega_d - omega) sin(phi~)/k_1",
        lambda env: sp.Matrix(
            [
                ex * (w * ey - v + v_d * cos(th))
                + ey * (-w * ex + v_d * sin(th))
                + (w_d - w) * sin(ephi) / s.k_1
            ]
        ),
    ),
    Printed(
        "eq16.line3",
        "W' = -v x~ - omega sin(phi~)/k_1 + x~ v_d cos(theta) + y~ v_d sin(theta) "
        "+ omega_d sin(phi~)/k_1",
        lambda env: sp.Matrix(
            [
                -v * ex
                - w * sin(ephi) / s.k_1
                + ex * v_d * cos(th)
                + ey * v_d * sin(th)
                + w_d * sin(ephi) / s.k_1
            ]
        ),
    ),
    Printed(
        "eq16", "W'(t) = -k_x x~^2 under the law (14)", lambda env: sp.Matrix([-s.k_x * ex**2])
    ),
    Printed(
        "eq19",
        "Mbar z' + Cbar z + K z = 0 (law (18) inserted in (10))",
        lambda env: env["Mbar"] * s.zdot + env["Cbar"] * s.z + env["K"] * s.z,
    ),
    Printed(
        "eq21",
        "V' = z^T Mbar_11 z' + (1/2) z^T Mbar_11' z",
        lambda env: _quad(s.z, env["Mbar11"], s.zdot) + _quad(s.z, env["Mbardot11"]) / 2,
    ),
    Printed(
        "eq22",
        "V' = z^T [-Cbar z - K z] + (1/2) z^T Mbar_11' z",
        lambda env: (
            s.z.T * (-env["Cbar"] * s.z - env["K"] * s.z) + _quad(s.z, env["Mbardot11"]) / 2
        ),
    ),
    Printed("eq23", "V' = -z^T K z (using P2)", lambda env: -_quad(s.z, env["K"])),
)

#: The appendix (proof of Proposition 1), step by step; d = 0 is assumed in its text.
APPENDIX = _entries(
    Printed(
        "A.24",
        "x' sin(phi) - y' cos(phi) = 0 => x_d' sin(phi_d) - y_d' cos(phi_d) = 0",
        lambda env: sp.Matrix(
            [s.xdot * sin(phi) - s.ydot * cos(phi), xd_dot * sin(phi_d) - yd_dot * cos(phi_d)]
        ),
    ),
    Printed(
        "A.25",
        "[cos(phi), 0; sin(phi), 0; 0, 1]^T qdot = [v, omega]^T",
        lambda env: sp.Matrix([[cos(phi), 0], [sin(phi), 0], [0, 1]]).T * s.qdot - s.V,
    ),
    Printed(
        "A.27",
        "v = x' cos(phi) + y' sin(phi); v_d = x_d' cos(phi_d) + y_d' sin(phi_d)",
        lambda env: sp.Matrix(
            [
                v - (s.xdot * cos(phi) + s.ydot * sin(phi)),
                v_d - (xd_dot * cos(phi_d) + yd_dot * sin(phi_d)),
            ]
        ),
    ),
)

_XD, _YD = s.x_r - s.x, s.y_r - s.y
#: The printed chain of equalities for x~' (ending in (28)) and y~' (ending in (29)).
XDOT_STEPS = (
    (xd_dot - s.xdot) * cos(phi)
    + (yd_dot - s.ydot) * sin(phi)
    - s.phidot * _XD * sin(phi)
    + s.phidot * _YD * cos(phi),
    ey * w - v + xd_dot * cos(phi) + yd_dot * sin(phi),
    ey * w - v + xd_dot * cos(phi_d - ephi) + yd_dot * sin(phi_d - ephi),
    ey * w
    - v
    + xd_dot * (cos(phi_d) * cos(ephi) + sin(phi_d) * sin(ephi))
    + yd_dot * (sin(phi_d) * cos(ephi) - cos(phi_d) * sin(ephi)),
    ey * w
    - v
    + (xd_dot * cos(phi_d) + yd_dot * sin(phi_d)) * cos(ephi)
    + (xd_dot * sin(phi_d) - yd_dot * cos(phi_d)) * sin(ephi),
    ey * w - v + v_d * cos(ephi),
)
YDOT_STEPS = (
    -(xd_dot - s.xdot) * sin(phi)
    + (yd_dot - s.ydot) * cos(phi)
    - s.phidot * _XD * cos(phi)
    - s.phidot * _YD * sin(phi),
    -ex * w + s.xdot * sin(phi) - s.ydot * cos(phi) - xd_dot * sin(phi) + yd_dot * cos(phi),
    -ex * w - xd_dot * sin(phi_d - ephi) + yd_dot * cos(phi_d - ephi),
    -ex * w
    - xd_dot * (sin(phi_d) * cos(ephi) - cos(phi_d) * sin(ephi))
    + yd_dot * (cos(phi_d) * cos(ephi) + sin(phi_d) * sin(ephi)),
    -ex * w
    - (xd_dot * sin(phi_d) - yd_dot * cos(phi_d)) * cos(ephi)
    + (xd_dot * cos(phi_d) + yd_dot * sin(phi_d)) * sin(ephi),
    -ex * w + v_d * sin(ephi),
)
for _n, (_steps, _name, _eq) in enumerate(((XDOT_STEPS, "x~'", "28"), (YDOT_STEPS, "y~'", "29"))):
    for _i, _expr in enumerate(_steps, start=1):
        _id = f"A.{_eq}" if _i == len(_steps) else f"A.{_eq}.step{_i}"
        APPENDIX[_id] = Printed(
            _id, f"{_name} = {sp.sstr(_expr)}", lambda env, _e=_expr: sp.Matrix([_e])
        )
APPENDIX["A.30"] = Printed(
    "A.30", "phi~' = phi_d' - phi' = omega_d - omega", lambda env: sp.Matrix([w_d - w])
)

#: Section V as printed: Table I, the reference velocities and the gains (SI units).
SECTION_V = {
    s.m_c: 2.3,
    s.m_w: 0.28,
    s.L: 0.1,
    s.r: 0.04,
    s.d: 0.02,
    s.I_c: 0.01,
    s.I_m: 0.0021,
    s.v_r: 1.0,
    s.omega_r: 0.3,
    s.k_x: 8.0,
    s.k_y: 10.0,
    s.k_phi: 12.0,
    s.K_1: 25.0,
    s.K_2: 25.0,
}
