"""The textbook derivation a user would write without this toolkit: the benchmark's baseline.

``python -m derive.baseline.textbook`` (installed: ``python -m wmr_sym._derive.baseline.textbook``) derives the
paper robot's M(q), C(q, qdot), S(q), Mbar and Cbar (eqs. 1, 7, 10) the way a control
textbook does it: kinetic energy of the platform and the two wheels, M as the Hessian of T
in qdot, C by Christoffel symbols of the first kind, S from the no-side-slip constraint,
Mbar = S^T M S and Cbar = S^T M Sdot + S^T C S, each entry simplified. It imports SymPy only
(nothing of derive), so ``wmr-sym bench --symbolic`` can time the toolkit's commands as a
ratio to it in the same run. It prints the derived Mbar and Cbar.
"""

from __future__ import annotations

import sympy as sp


def derive() -> tuple[sp.Matrix, sp.Matrix]:
    """Mbar and Cbar of the paper's robot (Table I's symbols), by Lagrange and projection."""
    x, y, phi = sp.symbols("x y phi")
    xd, yd, phid = sp.symbols("xdot ydot phidot")
    v, w = sp.symbols("v omega")
    m_c, m_w, L, d, I_c, I_m = sp.symbols("m_c m_w L d I_c I_m", positive=True)
    q, qd = sp.Matrix([x, y, phi]), sp.Matrix([xd, yd, phid])
    h = sp.Matrix([sp.cos(phi), sp.sin(phi)])
    n = sp.Matrix([-sp.sin(phi), sp.cos(phi)])
    centre = sp.Matrix([x, y])
    axle = centre + d * h
    bodies = [(m_c, I_c, centre), (m_w, I_m, axle - L * n), (m_w, I_m, axle + L * n)]
    T = 0
    for mass, inertia, point in bodies:
        vel = point.jacobian(q) * qd
        T += (mass * (vel.T * vel)[0] + inertia * phid**2) / 2
    M = sp.hessian(T, qd).applyfunc(sp.simplify)
    C = sp.zeros(3, 3)
    for k in range(3):
        for j in range(3):
            C[k, j] = sum(
                (M[k, j].diff(q[i]) + M[k, i].diff(q[j]) - M[i, j].diff(q[k])) * qd[i] / 2
                for i in range(3)
            )
    S = sp.Matrix([[sp.cos(phi), d * sp.sin(phi)], [sp.sin(phi), -d * sp.cos(phi)], [0, 1]])
    along = dict(zip(qd, S * sp.Matrix([v, w]), strict=True))
    Sdot = (S.diff(phi) * w).applyfunc(sp.simplify)
    Mbar = (S.T * M * S).applyfunc(sp.simplify)
    Cbar = (S.T * M * Sdot + S.T * C.subs(along) * S).applyfunc(sp.simplify)
    return Mbar, Cbar


if __name__ == "__main__":
    Mbar, Cbar = derive()
    print("Mbar =", Mbar)
    print("Cbar =", Cbar)
