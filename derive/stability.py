"""What a Lyapunov argument does not show: equilibria and linearizations of the closed loops.

Used for Propositions 2 and 3. Every result has a numeric second opinion at seeded points:
eigenvalues of a finite-difference Jacobian, residuals of claimed equilibria.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from derive import symbols as s
from derive.compare import evaluate, sample_points

#: A reference with constant velocities (Section V): no acceleration terms.
CONSTANT_REFERENCE = {s.vdot_r: 0, s.omegadot_r: 0}


def origin_residual(closed_loop: sp.Matrix, state: sp.Matrix) -> sp.Matrix:
    """f(0): nonzero entries mean the origin of the error is not an equilibrium."""
    return closed_loop.subs({xi: 0 for xi in state}).applyfunc(sp.simplify)


def hurwitz_conditions(poly: sp.Poly) -> list[sp.Expr]:
    """Routh-Hurwitz conditions (each expression > 0) for a monic polynomial of degree <= 3."""
    c = [poly.coeff_monomial(poly.gen**i) for i in range(poly.degree() + 1)]
    if poly.degree() == 2:
        return [sp.factor(c[1]), sp.factor(c[0])]
    if poly.degree() == 3:
        return [sp.factor(c[2]), sp.factor(c[0]), sp.factor(sp.expand(c[2] * c[1] - c[0]))]
    raise ValueError(f"degree {poly.degree()} not handled")


@dataclass(frozen=True)
class Linearization:
    jacobian: sp.Matrix
    charpoly: sp.Expr
    conditions: list[sp.Expr]  # each must be > 0
    open_conditions: list[sp.Expr]  # those SymPy cannot show positive on its own
    numeric_agrees: bool


def linearize(closed_loop: sp.Matrix, state: sp.Matrix, seed: int, tag: str) -> Linearization:
    """Jacobian at the origin, its characteristic polynomial, and the Hurwitz conditions."""
    J = closed_loop.jacobian(state).subs({xi: 0 for xi in state}).applyfunc(sp.simplify)
    lam = sp.Symbol("lambda")
    poly = sp.Poly(J.charpoly(lam).as_expr(), lam)
    conds = hurwitz_conditions(poly)
    open_ = [c for c in conds if c.is_positive is not True]
    agree = _numeric_hurwitz(closed_loop, state, conds, seed, tag)
    return Linearization(J, sp.factor(poly.as_expr()), conds, open_, agree)


def _numeric_hurwitz(f: sp.Matrix, state: sp.Matrix, conds, seed: int, tag: str) -> bool:
    """At seeded points: finite-difference Jacobian eigenvalues vs the symbolic conditions."""
    n = 16
    params = sample_points([*f, *conds], seed, tag, n)
    params = {k: v for k, v in params.items() if k not in set(state)}
    fn = sp.lambdify([list(state), *params], list(f), modules="numpy")
    cond_vals = evaluate(sp.Matrix(conds), params, n) if conds else np.ones((1, n))
    h = 1e-6
    for i in range(n):
        pv = [params[k][i] for k in params]
        cols = []
        for j in range(len(state)):
            dx = np.zeros(len(state))
            dx[j] = h
            cols.append((np.array(fn(dx, *pv), float) - np.array(fn(-dx, *pv), float)) / (2 * h))
        eig = np.linalg.eigvals(np.array(cols).T)
        stable = bool(np.all(eig.real < -1e-6))
        margin = cond_vals[:, i].min()
        if abs(margin) > 1e-6 and stable != (margin > 0):
            return False
    return True


def equilibria_on_axis(closed_loop: sp.Matrix, seed: int, tag: str) -> list[sp.Expr]:
    """Headings phi~ in (-pi, pi] with x~ = y~ = 0 that are equilibria, checked numerically."""
    f = closed_loop.subs({s.ex: 0, s.ey: 0})
    candidates = set()
    for fi in f:
        fi = sp.simplify(fi)
        if fi.has(s.ephi):
            sol = sp.solveset(fi, s.ephi, sp.Interval.Lopen(-sp.pi, sp.pi))
            if isinstance(sol, sp.FiniteSet):
                candidates |= set(sol)
    out = []
    for c in sorted(candidates, key=lambda t: float(t)):
        res = f.subs(s.ephi, c).applyfunc(sp.simplify)
        pts = sample_points(list(res), seed, tag + str(c))
        numeric_zero = np.abs(evaluate(res, pts, 24)).max() < 1e-9 if res.free_symbols else True
        if res.is_zero_matrix and numeric_zero:
            out.append(c)
    return out


def unstable_point(J: sp.Matrix, seed: int, tag: str) -> dict[str, float] | None:
    """A seeded parameter point where the Jacobian has an eigenvalue with Re >= 0."""
    n = 32
    pts = sample_points(list(J), seed, tag, n)
    vals = evaluate(J, pts, n)
    for i in range(n):
        eig = np.linalg.eigvals(vals[:, i].reshape(J.rows, J.cols))
        if eig.real.max() >= 0:
            return {
                t.name: round(float(v[i]), 6)
                for t, v in sorted(pts.items(), key=lambda kv: kv[0].name)
            }
    return None
