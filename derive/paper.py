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
    Printed("eq4", "A(q) S(q) = 0 (S of eq. 7)", lambda env: A1 * S7),
    Printed("eq4.S5", "A(q) S(q) = 0 (S of eq. 5)", lambda env: A1 * S5),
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
        lambda env: (env["S"].T * env["M"] * env["S"]) * s.Vdot
        + (env["S"].T * env["M"] * env["Sdot"] + env["S"].T * env["C"] * env["S"]) * s.V
        - env["S"].T * env["B"] * s.tau,
    ),
    Printed(
        "eq11",
        "X^T (Mbar - 2 Cbar) X = 0 for all X (P2, skew-symmetry)",
        lambda env: X.T * (env["Mbar"] - 2 * env["Cbar"]) * X,
    ),
)
