"""The centre-manifold step: asymptotic stability at a critical Jacobian (numbers only).

At an equilibrium x* of x' = f(x) whose Jacobian J = Df(x*) has eigenvalues on the imaginary
axis and none to its right, the linearization decides nothing; the flow on a centre manifold
does (Carr, *Applications of Centre Manifold Theory*, 1981, Thm. 2; Kuznetsov, *Elements of
Applied Bifurcation Theory*, 3rd ed., 2004, Sections 5.1 and 3.5):

* **one zero eigenvalue** (simple): with x = x* + v u + V w (v spanning ker J, V range J),
  the manifold w = h(u) = a_2 u^2 + a_3 u^3 + ... is solved order by order from the invariance
  equation h'(u) g_c(u, h(u)) = g_s(u, h(u)); the reduced flow u' = c_m u^m + O(u^(m+1)) (its
  first nonzero coefficient) is asymptotically stable iff m is odd and c_m < 0, unstable
  otherwise (m even: one side grows). If it vanishes to the order tried and f = 0 has
  solutions x* + t v + ... for small t (a curve of equilibria), the direction neither grows
  nor decays: not asymptotic.
* **one pair +-i omega** (simple): the first Lyapunov coefficient (Kuznetsov (3.20))
  l_1 = Re(<p, C(q, q, q~)> - 2 <p, B(q, A^-1 B(q, q~))> + <p, B(q~, (2 i omega - A)^-1 B(q, q))>)
  / (2 omega): l_1 < 0 asymptotic, l_1 > 0 unstable; a linear field (B = C = 0) is a centre:
  not asymptotic.
* otherwise (several critical directions, l_1 = 0, a flat reduced flow without a curve of
  equilibria): undecided, with what was tried.

The Taylor coefficients along the manifold are computed by a discrete Cauchy integral of f
on a small circle in the complex u-plane (f is analytic: polynomials, sin, cos, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product

import numpy as np
import sympy as sp

from derive.algebra.numeric import lambdified

#: Highest order of the reduced flow examined in the one-dimensional case.
ORDER = 7
#: Radius and points of the circle for the Taylor coefficients along the manifold.
_RADIUS, _NODES = 0.1, 64
#: Relative tolerance: eigenvalues with |Re| below it (times 1 + max |lambda|) are critical;
#: reduced coefficients or l_1 below it (times the field's scale) are zero.
TOL = 1e-7


@dataclass(frozen=True)
class CentreVerdict:
    status: str  # "asymptotic" | "unstable" | "not asymptotic" | "undecided"
    reason: str


def _field(f: sp.Matrix, state: Sequence[sp.Symbol]):
    free = set().union(*[e.free_symbols for e in f]) - set(state)
    if free:
        raise ValueError(f"the centre-manifold step needs numbers: {sorted(map(str, free))} free")
    fn = lambdified([list(state)], list(f))

    def F(x: np.ndarray) -> np.ndarray:
        out = fn(x)
        return np.array([np.broadcast_to(np.asarray(v, dtype=complex), x.shape[1:]) for v in out])

    return F


def _coefficients(F, x0, v, V, a: list[np.ndarray], order: int) -> np.ndarray:
    """Taylor coefficients (order+1, n) in u of F(x0 + v u + V h(u)), h = sum_k a_k u^k."""
    theta = 2 * np.pi * np.arange(_NODES) / _NODES
    u = _RADIUS * np.exp(1j * theta)
    h = sum((ak[:, None] * u ** (k + 2) for k, ak in enumerate(a)), np.zeros((V.shape[1], 1)))
    x = x0[:, None] + v[:, None] * u + V @ h
    vals = F(x)  # (n, nodes)
    c = np.fft.fft(vals, axis=1) / _NODES  # c_k r^k
    k = np.arange(order + 1)
    return (c[:, : order + 1] / _RADIUS**k).real.T


def _one_zero(F, f, state, x0, J, order: int) -> CentreVerdict:
    """The reduced flow on a one-dimensional centre manifold (simple zero eigenvalue)."""
    n = len(x0)
    u_, sv, vt = np.linalg.svd(J)
    v = vt[-1]  # ker J
    V = u_[:, : n - 1]  # range J: invariant, complementary to ker J (the zero is simple)
    P = np.column_stack([v, V])
    L = np.linalg.inv(P)
    As = (L @ J @ P)[1:, 1:]
    scale = 1.0 + float(np.abs(J).max())
    a: list[np.ndarray] = []
    for k in range(2, order + 1):  # a_k from the order-k terms of h'(u) g_c = g_s
        g = _coefficients(F, x0, v, V, [*a, np.zeros(n - 1)], k) @ L.T  # rows: orders
        gc, gs = g[:, 0], g[:, 1:]
        lhs = np.zeros(n - 1)
        for j in range(2, k):  # order k of h'(u) g_c(u): g_c starts at u^2
            lhs += j * a[j - 2] * gc[k - j + 1]
        a.append(np.linalg.solve(As, lhs - gs[k]))
    gc = (_coefficients(F, x0, v, V, a, order) @ L.T)[:, 0]
    for m in range(2, order + 1):
        c = gc[m]
        if abs(c) > TOL * scale:
            if m % 2 == 0:
                return CentreVerdict(
                    "unstable",
                    f"centre manifold: u' = {c:.3g} u^{m} + ... (even order: one side grows)",
                )
            word = "asymptotic" if c < 0 else "unstable"
            return CentreVerdict(word, f"centre manifold: u' = {c:.3g} u^{m} + ...")
    if _curve_of_equilibria(F, x0, v, V):
        return CentreVerdict(
            "not asymptotic",
            f"centre manifold: u' = 0 to order {order} and f = 0 on a curve through e* along "
            f"[{', '.join(f'{x:.3g}' for x in v)}]^T (that direction neither grows nor decays)",
        )
    return CentreVerdict("undecided", f"centre manifold: u' = 0 to order {order}")


def _curve_of_equilibria(F, x0, v, V) -> bool:
    """Does f = 0 have solutions x0 + t v + V y for t = 0.05 and 0.2?"""
    from scipy.optimize import least_squares

    for t in (0.05, 0.2):

        def res(y, t=t):
            r = F((x0 + t * v + V @ y)[:, None])[:, 0]
            return np.concatenate([r.real, r.imag])

        with np.errstate(all="ignore"):
            sol = least_squares(res, np.zeros(V.shape[1]), xtol=1e-14, ftol=1e-14)
        if not np.abs(res(sol.x)).max() < 1e-10:
            return False
    return True


def _tensors(f: sp.Matrix, state: Sequence[sp.Symbol], x0: np.ndarray):
    """The second and third derivative tensors of f at x0."""
    n = len(state)
    at = dict(zip(state, [sp.Float(x) for x in x0], strict=True))
    B = np.zeros((n, n, n))
    C = np.zeros((n, n, n, n))
    for i in range(n):
        for j, k in product(range(n), repeat=2):
            if k < j:
                B[i, j, k] = B[i, k, j]
                continue
            d2 = sp.diff(f[i], state[j], state[k])
            B[i, j, k] = float(d2.subs(at)) if d2 != 0 else 0.0
            for m in range(n):
                d3 = sp.diff(d2, state[m])
                C[i, j, k, m] = float(d3.subs(at)) if d3 != 0 else 0.0
    for i, j, k, m in product(range(n), repeat=4):  # symmetrize C
        C[i, j, k, m] = C[i, *sorted((j, k, m))]
    return B, C


def _hopf(f, state, x0, J, omega: float) -> CentreVerdict:
    """The first Lyapunov coefficient at a simple pair +-i omega (Kuznetsov (3.20))."""
    ev, vecs = np.linalg.eig(J)
    q = vecs[:, int(np.argmin(np.abs(ev - 1j * omega)))]
    evT, vecsT = np.linalg.eig(J.T)
    p = vecsT[:, int(np.argmin(np.abs(evT + 1j * omega)))]
    p = p / np.conj(np.conj(p) @ q)  # <p, q> = conj(p) . q = 1
    B, C = _tensors(f, state, x0)
    if not B.any() and not C.any():
        return CentreVerdict(
            "not asymptotic",
            f"centre: a linear rotation at +-{omega:.3g}i (its orbits neither grow nor decay)",
        )

    def b(x, y):
        return np.einsum("ijk,j,k->i", B, x, y)

    n = len(x0)
    qb = np.conj(q)
    term = (
        np.conj(p) @ np.einsum("ijkl,j,k,l->i", C, q, q, qb)
        - 2 * np.conj(p) @ b(q, np.linalg.solve(J, b(q, qb)))
        + np.conj(p) @ b(qb, np.linalg.solve(2j * omega * np.eye(n) - J, b(q, q)))
    )
    l1 = float(term.real) / (2 * omega)
    if not np.isfinite(l1):  # a derivative with no value at e*: no sign to read
        return CentreVerdict(
            "undecided",
            f"centre manifold at +-{omega:.3g}i: first Lyapunov coefficient not finite (a "
            "derivative of f is 0/0 at e* by substitution)",
        )
    scale = 1.0 + float(np.abs(B).max() + np.abs(C).max())
    if abs(l1) <= TOL * scale:
        return CentreVerdict(
            "undecided", "first Lyapunov coefficient l_1 = 0 (higher order not tried)"
        )
    word = "asymptotic" if l1 < 0 else "unstable"
    return CentreVerdict(
        word, f"centre manifold at +-{omega:.3g}i: first Lyapunov coefficient l_1 = {l1:.3g}"
    )


def centre_manifold(
    f: sp.Matrix,
    state: Sequence[sp.Symbol],
    x_star: Sequence[float] | None = None,
    order: int = ORDER,
) -> CentreVerdict:
    """Asymptotic stability of x' = f(x) (numbers only, no free parameters) at its equilibrium
    ``x_star`` (default 0) by a centre-manifold reduction (see the module docstring)."""
    state = list(state)
    x0 = np.zeros(len(state)) if x_star is None else np.asarray(x_star, dtype=float)
    F = _field(f, state)
    if np.abs(F(x0[:, None].astype(complex))).max() > 1e-9:
        raise ValueError("the centre-manifold step needs an equilibrium: f(x*) != 0")
    at = dict(zip(state, [sp.Float(x) for x in x0], strict=True))
    J = np.array(f.jacobian(state).subs(at).evalf(), dtype=float)
    ev = np.linalg.eigvals(J)
    tol = TOL * (1.0 + float(np.abs(ev).max()))
    if ev.real.max() > tol:
        return CentreVerdict("unstable", f"an eigenvalue with Re = {ev.real.max():.3g} > 0")
    critical = ev[np.abs(ev.real) <= tol]
    if len(critical) == 0:
        return CentreVerdict("asymptotic", "no critical eigenvalue: exponentially stable")
    if len(critical) == 1 and abs(critical[0]) <= tol:
        return _one_zero(F, f, state, x0, J, order)
    if len(critical) == 2 and abs(critical[0].imag) > tol and abs(critical[0] + critical[1]) <= tol:
        return _hopf(f, state, x0, J, abs(float(critical[0].imag)))
    kinds = ", ".join(f"{z.real:.2g}{z.imag:+.2g}i" for z in critical)
    return CentreVerdict(
        "undecided", f"centre manifold of dimension {len(critical)} ({kinds}): not attempted"
    )
