"""The configuration dynamic model of a wheel list, by the paper's Lagrange projection.

Configuration q = [x, y, theta, beta_s, beta_c, phi_1..phi_N] (posture, independent steering
angles, caster angles, wheel spins; Campion et al. 1996, Section V). The kinetic energy is
the platform's, the payloads' and each wheel's: m |v_centre|^2 / 2 + I_diameter (yaw rate)^2
/ 2 + I_spin phi'^2 / 2 (the yaw and spin axes are principal axes of a disc), M(q) its
Hessian in q'. The constraints of :mod:`derive.wheels.theory` leave q' = S(q) nu,
nu = [eta; zeta]: xi' = R^T Sigma eta, beta_s' = zeta, beta_c' and phi' from the casters'
no-slip and the rolling rows. As for the paper's eq. (10) (d'Alembert: the constraint
forces do no work on S nu), projecting M q'' + C q' = E tau on S::

    Mbar nu' + Cbar nu = Bbar tau,  Mbar = S^T M S,  Cbar = S^T (M S' + C S),  Bbar = S^T E

with C(q, q') the Christoffel matrix of M and E the driven wheels' spin and the steering
motors' columns. Every matrix is invariant under the world's rotation (the robot's
symmetry): they are evaluated at theta = 0, which shortens them without simplification.
"""

from __future__ import annotations

from functools import cached_property

import sympy as sp

from derive.algebra.symbols import construct
from derive.wheels.matrices import diff, expanded_sum, jacobian, matmul
from derive.wheels.spec import WheeledRobot
from derive.wheels.theory import Kinematics, rot, theta, xi

Add, Mul, HALF, ZERO = sp.Add, sp.Mul, sp.S.Half, sp.S.Zero
#: R(theta)^T's upper 2 x 2 block: platform-frame -> world directions
_ROT_T = rot(theta).T[:2, :2]


class Dynamics:
    """The reduced dynamics of one wheel list."""

    def __init__(self, rb: WheeledRobot, kin: Kinematics | None = None):
        self.robot = rb
        self.kin = kin or Kinematics(rb)
        self.kin.check()
        # the derivation's own kinematics: an Ackermann-tied angle as one opaque function
        # of the lead angle while M, S and their derivatives are formed, its expression put
        # back in the results (expanding M with the tie written out is what costs)
        self._kin = self.kin.with_opaque_ties()
        n = len(rb.wheels)
        self.phi = sp.Matrix(sp.symbols(f"phi_1:{n + 1}", real=True))
        self.q = sp.Matrix.vstack(xi, self.kin.steering, self.kin.caster_angles, self.phi)
        self.qd = sp.Matrix(sp.symbols(f"qd_1:{len(self.q) + 1}", real=True))

    # -- T and M ---------------------------------------------------------------------
    def _point(self, ahead: sp.Expr, left: sp.Expr) -> sp.Matrix:
        """World position of a platform-frame point."""
        return xi[:2, 0] + matmul(_ROT_T, sp.Matrix([ahead, left]))

    @cached_property
    def _terms(self) -> list[tuple[sp.Expr, sp.Matrix]]:
        """T = 1/2 sum_k m_k |J_k q'|^2: each body's (mass or inertia, J_k) with J_k q' its
        point's world velocity (2 x n) or its yaw or spin rate (1 x n)."""
        rb, kin = self.robot, self._kin
        n = len(self.q)

        def unit(k: int) -> sp.Matrix:
            return sp.eye(n)[k, :]

        def point(ahead: sp.Expr, left: sp.Expr) -> sp.Matrix:
            return jacobian(self._point(ahead, left), self.q)

        out = [(rb.mass, point(0, 0)), (rb.inertia, unit(2))]
        for b in rb.payloads:
            out += [(b.mass, point(b.ahead, b.left)), (b.inertia, unit(2))]
        for i, w in enumerate(rb.wheels):
            sigma = kin.sigma(w)
            ax, ay = w.px, w.py
            if w.kind == "caster":  # B = A - d u, u = (-sin sigma, cos sigma)
                ax, ay = ax + w.d * sp.sin(sigma), ay - w.d * sp.cos(sigma)
            yaw = unit(2) + jacobian(sp.Matrix([sigma]), self.q)
            spin = unit(3 + len(kin.leaders) + len(kin.casters) + i)
            out += [(w.mass, point(ax, ay)), (w.diameter, yaw), (w.spin, spin)]
        return out

    @cached_property
    def kinetic_energy(self) -> sp.Expr:
        half = sp.Rational(1, 2)
        return self._kin.untie(
            sum(
                (half * m * ((J * self.qd).T * (J * self.qd))[0] for m, J in self._terms), sp.S.Zero
            )
        )

    @cached_property
    def _M(self) -> sp.Matrix:
        n = len(self.q)
        out = sp.zeros(n, n)
        for m, J in self._terms:
            out += m * matmul(J.T, J)
        return out.applyfunc(sp.expand)

    @cached_property
    def M(self) -> sp.Matrix:
        """M(q): the Hessian of T in q', sum_k m_k J_k^T J_k (T is quadratic in q')."""
        return self._kin.untie(self._M)

    # -- the admissible motions -------------------------------------------------------
    @cached_property
    def S(self) -> sp.Matrix:
        """q' = S(q) nu."""
        return self._kin.untie(self._S)

    @cached_property
    def _S(self) -> sp.Matrix:
        kin = self._kin
        nu = kin.u
        top = matmul(rot(theta).T, kin.body_velocity())
        parts = [top, kin.zeta, kin.caster_rates(), kin.wheel_rates()]
        qdot = sp.Matrix.vstack(*[p for p in parts if p.rows])
        return jacobian(qdot, nu)

    @property
    def nu(self) -> sp.Matrix:
        return self.kin.u

    @property
    def angles(self) -> sp.Matrix:
        """The angles the reduced matrices depend on: [beta_s; beta_c]."""
        return sp.Matrix.vstack(self.kin.steering, self.kin.caster_angles)

    @cached_property
    def E(self) -> sp.Matrix:
        """Generalized forces of the motors: the driven wheels' spins, then the steering
        motors (each between the platform and its wheel: no work on the platform's yaw)."""
        rb, kin = self.robot, self.kin
        cols = []
        base = 3 + len(kin.leaders) + len(kin.casters)
        for i, w in enumerate(rb.wheels):
            if w.driven:
                cols.append(sp.eye(len(self.q))[:, base + i])
        angle_rows = [*kin.leaders, *kin.casters]
        for j, w in enumerate(angle_rows):
            if w.steer_driven:
                cols.append(sp.eye(len(self.q))[:, 3 + j])
        return sp.Matrix.hstack(*cols) if cols else sp.zeros(len(self.q), 0)

    @property
    def actuators(self) -> list[str]:
        """The names of tau's entries, in order."""
        out = [f"spin of wheel[{w.index}]" for w in self.robot.wheels if w.driven]
        out += [
            f"steering of wheel[{w.index}]"
            for w in (*self.kin.leaders, *self.kin.casters)
            if w.steer_driven
        ]
        return out

    @cached_property
    def _at0(self) -> tuple[sp.Matrix, sp.Matrix]:
        """(M, dM/dtheta) at theta = 0, each entry expanded: the same expressions as
        ``self._M`` (expanded) and its theta-derivative, substituted at theta = 0, formed
        from each body's J_k and dJ_k/dtheta at theta = 0 (sum_k m_k J_k^T J_k and
        sum_k m_k (J_k'^T J_k + J_k^T J_k')), so that no sin(theta), cos(theta) is expanded
        only to vanish. The same expressions: a polynomial's expanded form is unique (SymPy's
        sums and products are canonical), and substituting theta = 0 in an expanded
        polynomial leaves it expanded. M and M' are symmetric: each pair once."""
        at0 = {theta: 0}
        n = len(self.q)
        acc0: dict[tuple[int, int], list] = {}
        acc1: dict[tuple[int, int], list] = {}
        for m, J in self._terms:
            for r in range(J.rows):
                row0, row1 = [], []
                for c in range(J.cols):
                    e = J[r, c]
                    if e is ZERO:  # SymPy's one zero: ``e == 0`` by identity
                        continue
                    if theta in e.free_symbols:
                        e1 = diff(e, theta).xreplace(at0)
                        if e1 is not ZERO:
                            row1.append((c, e1))
                        e = e.xreplace(at0)
                    if e is not ZERO:
                        row0.append((c, e))
                for i, a in row0:
                    for j, b in row0:
                        if i <= j:
                            acc0.setdefault((i, j), []).append((m, a, b))
                for i, a in row1:  # J'^T J + J^T J': (i, j) and (j, i), twice on the diagonal
                    for j, b in row0:
                        key = (i, j) if i <= j else (j, i)
                        acc1.setdefault(key, []).extend([(m, a, b)] * (1 + (i == j)))
        out = []
        for acc in (acc0, acc1):
            entries = {key: expanded_sum(items) for key, items in acc.items()}
            flat = [
                entries.get((min(i, j), max(i, j)), sp.S.Zero) for i in range(n) for j in range(n)
            ]
            out.append(sp.Matrix._new(n, n, flat, copy=False))
        return out[0], out[1]

    # -- the projection ---------------------------------------------------------------
    @cached_property
    def reduced(self) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
        """(Mbar, Cbar, Bbar) at theta = 0 (they do not depend on the posture)."""
        at0 = {theta: 0}
        q = self.q
        S = self._S  # a tied angle opaque (untied at the end)
        S0 = S.xreplace(at0)
        M0, M0_theta = self._at0
        qdot = matmul(S0, self.nu)
        n = len(q)
        # M and S depend on theta and the angles only (not on x, y or the wheel spins):
        # the other partial derivatives are zero; the others entry by entry (SymPy's
        # Matrix.diff goes through its array-derivative machinery, several times slower)
        in_M, in_S = M0.free_symbols, S.free_symbols

        def d(m: sp.Matrix, m0: sp.Matrix, x: sp.Symbol) -> sp.Matrix:
            """dm/dx at theta = 0: for x other than theta, the derivative of m at theta = 0
            (the substitution commutes with it, and m0 is the smaller expression)."""
            if x == theta:
                return m.applyfunc(lambda entry: diff(entry, x)).xreplace(at0)
            return m0.applyfunc(lambda entry: diff(entry, x))

        # dM/dq_k at theta = 0, by k (only the nonzero ones: a zero one adds nothing below)
        dM: dict[int, sp.Matrix] = {}
        for k in range(n):
            if q[k] == theta:
                dk = M0_theta
            elif q[k] in in_M:
                dk = M0.applyfunc(lambda entry, x=q[k]: diff(entry, x))
            else:
                continue
            if any(v is not ZERO for v in dk):
                dM[k] = dk.tolist()
        qd = list(qdot)
        moving = [i for i in range(n) if qd[i] is not ZERO]
        none = [[ZERO] * n for _ in range(n)]
        C_entries = [[ZERO] * n for _ in range(n)]
        for k in range(n):
            dk = dM.get(k, none)
            for j in range(n):
                dj = dM.get(j, none)
                terms = []
                for i in moving:
                    a = dM[i][k][j] if i in dM else ZERO
                    b, c = dj[k][i], dk[i][j]
                    if a is ZERO and b is ZERO and c is ZERO:
                        continue  # (0 + 0 - 0) qdot_i: nothing to the sum
                    # (a + b - c) * qdot_i (construct: SymPy's sum and product); where
                    # a + b - c cancels, 0 * qdot_i is 0 (qdot_i is finite, as in matmul),
                    # which adds nothing to the sum either
                    christoffel = construct(Add, [a, b, -c])
                    if christoffel is not ZERO:
                        terms.append(construct(Mul, [christoffel, qd[i]]))
                if terms:
                    C_entries[k][j] = construct(Mul, [construct(Add, terms), HALF])
        C = sp.Matrix._new(n, n, [e for row in C_entries for e in row], copy=False)
        # S' = sum_k dS/dq_k qdot_k, entry by entry as SymPy's matrix sum and scalar product
        # form it (a zero entry adds nothing)
        Sdot_entries = [[ZERO] * S0.cols for _ in range(S0.rows)]
        for k in range(n):
            if q[k] not in in_S:
                continue
            for r, row in enumerate(d(S, S0, q[k]).tolist()):
                for c, entry in enumerate(row):
                    if entry is not ZERO:
                        term = entry * qd[k]
                        old = Sdot_entries[r][c]
                        Sdot_entries[r][c] = term if old is ZERO else old + term
        Sdot = sp.Matrix._new(
            S0.rows, S0.cols, [e for row in Sdot_entries for e in row], copy=False
        )
        Mbar = matmul(matmul(S0.T, M0), S0)
        Cbar = matmul(S0.T, matmul(M0, Sdot) + matmul(C, S0))
        Bbar = matmul(S0.T, self.E)
        Mbar, Cbar, Bbar = self._kin.untie_all(Mbar, Cbar, Bbar)
        return Mbar, Cbar, Bbar
