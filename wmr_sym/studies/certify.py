"""Certified regions of attraction: level sets proven by interval branch and bound (issue 29).

A sampled level set (:mod:`wmr_sym.studies.lyapunov`) is an estimate; what is printed as a
region of attraction is one of these, a proof checked by interval arithmetic
(:mod:`wmr_sym.studies.interval`, on the CasADi graph of the loop's expressions):

1. **Equilibria.** Every equilibrium of the loop in the state box, found by Newton's
   method from a grid of starts (:func:`equilibria`), with its Jacobian's eigenvalues.
   The attractor is the stable equilibrium x* nearest e = 0 (e = 0 itself at the axle;
   at C_c with omega_r != 0, e = 0 is no equilibrium, and x* is the loop's own e*).
2. **The linearization's ellipsoid** E = {(x - x*)^T P (x - x*) <= c_P}, P from
   A^T P + P A = -I (A the Jacobian at x*). Its core {V_P <= r_0}: the interval Hessian
   of dV_P/dt over the core's bounding box is negative definite (Rohn's test: lambda_max
   of the midpoint + the Frobenius norm of the radius < 0), and dV_P/dt(x*) = 0 with
   |grad| = 2 |P F(x*)| enclosed, so dV_P/dt < 0 on the core outside a ball of radius
   ``core_floor`` (~1e-13) about x*; on {r_0 <= V_P <= c_P}, dV_P/dt < 0 by branch and
   bound. E is invariant and every start in it reaches that ball.
3. **The level set** S = {f <= c} of f = W (kinematic loop) or Wc = W + 1/2 z^T Mbar z
   (real loop): branch and bound over the box holding S proves, box by box, one of
   inf f > c (outside S), sup V_P <= c_P (inside E) or sup df/dt < 0. Then from any start
   in S, f decreases strictly until the run enters E (S \\ E is compact), so S is in the
   basin of x*. c is capped strictly below f at every other equilibrium (they cannot be
   in S: df/dt = 0 there), and lowered until the proof closes.

A certificate keeps its leaves (boxes and reasons): :func:`recheck` re-verifies them in a
second interval library (``mpmath.iv``) and checks that they tile the starting box.
Units: m, rad, m/s, rad/s; W in m^2, Wc in m^2 + J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.studies.interval import IntervalFunction

#: branch and bound: boxes evaluated at most per proof, and per batch
MAX_BOXES = 12000
BATCH = 8192
#: a box narrower than this (relative to the start box, every side) is not split again
MIN_REL_WIDTH = 2.0**-24
#: tries of c per function (each DOWN times the last), then bisections towards the failure
TRIES = 6
DOWN = 0.25
BISECT = 2
#: c is capped this far (relative) below f at the nearest other equilibrium
CAP_MARGIN = 1e-3
#: Newton: starts per axis of the grid, iterations, and the residual an equilibrium needs
GRID, GRID_5 = 5, 3
NEWTON_ITERS = 40
EQ_TOL = 1e-10

#: pieces per axis of the core's box (3-D and 5-D states)
CORE_SPLIT, CORE_SPLIT_5 = 8, 3
#: tries of the core's level r_0 (each a quarter of the last)
CORE_TRIES = 6

REASONS = ("outside", "inner", "decreasing")


@dataclass(frozen=True)
class Equilibrium:
    """An equilibrium x* of the loop: the state (e, z or e alone), the largest real part
    of its Jacobian's eigenvalues (1/s; < 0: locally exponentially stable) and the
    function's value there."""

    x: tuple[float, ...]
    re_max: float
    value: float

    @property
    def stable(self) -> bool:
        return self.re_max < 0


@dataclass
class Certificate:
    """A proven level set {f <= c} in the basin of ``attractor``, or why there is none.

    ``c``: the certified level (0: none); ``status``: ``"certified"`` or the reason
    there is no certificate; ``cap``: the level of the nearest other equilibrium (inf:
    none found); ``ellipsoid``: (P, c_P, x*) of the inner set E (None: none);
    ``leaves``: (lo, hi, reason code) of the final proof (for :func:`recheck`);
    ``start``: its start box; ``boxes``: boxes evaluated over every try."""

    function: str
    c: float
    status: str
    attractor: tuple[float, ...] | None
    equilibria: list[Equilibrium]
    cap: float
    ellipsoid: tuple[np.ndarray, float, np.ndarray] | None = None
    core: float = 0.0
    core_floor: float = math.nan
    boxes: int = 0
    start: tuple[np.ndarray, np.ndarray] | None = None
    leaves: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    #: the ellipsoid's own proof beyond its core (start box, leaves; None: E is the core)
    ellipsoid_start: tuple[np.ndarray, np.ndarray] | None = None
    ellipsoid_leaves: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(
        default=None, repr=False
    )

    @property
    def fitted(self) -> tuple[float, str]:
        """The fitted function V_P = (x - x*)^T P (x - x*) (P from the Jacobian at x* under
        the loop's limits, A^T P + P A = -I): its proven level c_P and how it was proven
        (0 and why when there is no ellipsoid). E = {V_P <= c_P} is invariant and in x*'s
        basin: the loop's own region of attraction, whatever W does."""
        if self.ellipsoid is None:
            return 0.0, self.status
        cP = float(self.ellipsoid[1])
        how = "branch and bound" if self.ellipsoid_leaves is not None else "core, Rohn's test"
        return cP, how


class LoopProblem:
    """The loop's expressions for one function: state x (3: e; 5: e, z), field F(x), the
    function f(x) and its rate along F, as SX (from
    :class:`~wmr_sym.studies.lyapunov.ClosedLoopLyapunov`'s ``sym``)."""

    def __init__(self, L: Any, which: str) -> None:
        S = L.sym
        if which == "W":
            x = S["e"]
            F = S["F_kin"]
            f = S["W"]
            rate = ca.substitute(S["Wdot"], S["z"], ca.DM.zeros(2))
            self.M = None
        else:
            x, F, f, rate = S["x"], S["F"], S["Wc"], S["Wcdot"]
            Hz = ca.Function("hz", [x], [ca.hessian(S["Wc"], S["z"])[0]])
            rng = np.random.default_rng(0)
            Ms = [np.asarray(Hz(v)) for v in rng.normal(size=(4, 5))]
            self.M = Ms[0]
            if not all(np.allclose(m, self.M, rtol=1e-12, atol=1e-14) for m in Ms):
                raise ValueError("Wc's z^T Mbar z is not constant in the state: no box bound")
        self.which, self.x, self.F, self.f, self.rate = which, x, F, f, rate
        self.n = x.numel()
        self.k_y = L.k_y
        self.Ff = ca.Function("field", [x], [F, ca.jacobian(F, x)])
        self.fun = ca.Function("fun", [x], [f, rate])

    def level_box(self, c: float) -> tuple[np.ndarray, np.ndarray]:
        """A box holding {f <= c}: |e_x|, |e_y| <= sqrt(2c), |e_phi| <= acos(1 - k_y c)
        (all of (-pi, pi] from c >= 2 / k_y), |z_i| <= sqrt(2 c (Mbar^-1)_ii)."""
        r = math.sqrt(2 * c) * (1 + 1e-12)
        ph = math.pi if self.k_y * c >= 2 else math.acos(1 - self.k_y * c) * (1 + 1e-9) + 1e-15
        hw = [r, r, min(ph, math.pi)]
        if self.M is not None:
            Minv = np.linalg.inv(self.M)
            hw += [math.sqrt(2 * c * Minv[i, i]) * (1 + 1e-9) for i in range(2)]
        hw = np.array(hw)
        return -hw, hw


def _wrap(x: np.ndarray) -> np.ndarray:
    x = np.array(x, float)
    x[..., 2] = np.angle(np.exp(1j * x[..., 2]))
    return x


def equilibria(P: LoopProblem, half: np.ndarray) -> list[Equilibrium]:
    """Every equilibrium Newton's method finds from a grid of :data:`GRID` (5-D: ``GRID_5``) starts per axis
    over the box |x_i| <= half_i (e_phi over all of (-pi, pi]), polished to |F| <
    :data:`EQ_TOL`, e_phi wrapped, duplicates merged; sorted by distance from 0."""
    g = GRID if P.n <= 3 else GRID_5
    axes = [np.linspace(-h, h, g) for h in half]
    axes[2] = np.linspace(-math.pi, math.pi, 2 * g, endpoint=False) + math.pi / (2 * g)
    axes[2] = np.r_[axes[2], math.pi, 0.0]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, P.n)
    X = np.vstack([X, np.zeros(P.n), np.eye(P.n)[2] * math.pi])  # e = 0 and (0, 0, pi)
    fm = P.Ff.map(X.shape[0])
    for _ in range(NEWTON_ITERS):
        Fv, Jv = fm(X.T)
        Fv = np.asarray(Fv).T
        Jv = np.asarray(Jv).reshape(P.n, X.shape[0], P.n).transpose(1, 0, 2)
        with np.errstate(all="ignore"):
            good = np.all(np.isfinite(Jv), axis=(1, 2)) & np.all(np.isfinite(Fv), axis=1)
            Jv[~good], Fv[~good] = np.eye(P.n), 0.0
            try:
                step = np.linalg.solve(Jv, Fv[..., None])[..., 0]
            except np.linalg.LinAlgError:  # a singular Jacobian somewhere: least squares
                step = (np.linalg.pinv(Jv) @ Fv[..., None])[..., 0]
        step = np.nan_to_num(step, nan=0.0, posinf=0.0, neginf=0.0)
        norm = np.max(np.abs(step) / np.maximum(half, 1e-9), axis=1, keepdims=True)
        X = _wrap(X - step / np.maximum(1.0, 4 * norm))  # damped: at most a quarter box
        X = np.clip(X, -4 * half, 4 * half)
    Fv, Jv = fm(X.T)
    res = np.max(np.abs(np.asarray(Fv)), axis=0)
    ok = np.isfinite(res) & (res < EQ_TOL)
    found: list[np.ndarray] = []
    for x in X[ok]:
        if not any(np.max(np.abs(_wrap(x - y))) < 1e-6 for y in found):
            found.append(x)
    out = []
    fun = ca.Function("fval", [P.x], [P.f])
    for x in sorted(found, key=lambda v: float(np.linalg.norm(v))):
        J = np.asarray(P.Ff(x)[1])
        out.append(Equilibrium(tuple(float(v) for v in x), float(np.max(np.linalg.eigvals(J).real)),
                               float(fun(x))))  # fmt: skip
    return out


def branch_and_bound(
    I: IntervalFunction,
    lo: np.ndarray,
    hi: np.ndarray,
    c: float,
    inner: float,
    max_boxes: int = MAX_BOXES,
) -> tuple[bool, int, Any]:
    """Prove, over the box [lo, hi], that every sub-box has inf f > c, or sup V_P <=
    ``inner``, or sup rate < 0; ``I`` evaluates (f, rate, V_P) on boxes. Returns (proved,
    boxes evaluated, leaves (lo, hi, reason) when proved, else the failing box)."""
    width0 = hi - lo
    queue = [(lo[None].copy(), hi[None].copy())]
    leaves_lo, leaves_hi, reasons = [], [], []
    n_eval = 0
    while queue:
        qlo = np.vstack([q[0] for q in queue])
        qhi = np.vstack([q[1] for q in queue])
        queue = []
        for s in range(0, qlo.shape[0], BATCH):
            blo, bhi = qlo[s : s + BATCH], qhi[s : s + BATCH]
            n_eval += blo.shape[0]
            if n_eval > max_boxes:
                return False, n_eval, ("budget", blo[0], bhi[0])
            out = I(blo, bhi)
            (flo, fhi), (rlo, rhi), (plo, phi) = ((o[0][:, 0], o[1][:, 0]) for o in out[:3])
            rhi = np.minimum(rhi, _centred_hi(I, blo, bhi, out[3]))
            code = np.full(blo.shape[0], -1)
            code[rhi < 0] = 2
            code[phi <= inner] = 1
            code[flo > c] = 0
            done = code >= 0
            leaves_lo.append(blo[done])
            leaves_hi.append(bhi[done])
            reasons.append(code[done])
            rest_lo, rest_hi = blo[~done], bhi[~done]
            if rest_lo.shape[0]:
                rel = (rest_hi - rest_lo) / width0
                if np.any(np.max(rel, axis=1) < MIN_REL_WIDTH):
                    i = int(np.argmin(np.max(rel, axis=1)))
                    return False, n_eval, ("stuck", rest_lo[i], rest_hi[i])
                j = np.argmax(rel, axis=1)
                mid = (rest_lo[np.arange(j.size), j] + rest_hi[np.arange(j.size), j]) / 2
                a_hi = rest_hi.copy()
                a_hi[np.arange(j.size), j] = mid
                b_lo = rest_lo.copy()
                b_lo[np.arange(j.size), j] = mid
                queue += [(rest_lo, a_hi), (b_lo, rest_hi)]
    return True, n_eval, (np.vstack(leaves_lo), np.vstack(leaves_hi), np.concatenate(reasons))


def _centred_hi(I: IntervalFunction, lo: np.ndarray, hi: np.ndarray, grad: Any) -> np.ndarray:
    """The centred form's upper bound of the rate on each box: rate(m) + sum_i
    sup(g_i(B) (B_i - m_i)), m the box's midpoint and g(B) the gradient's enclosure."""
    m = (lo + hi) / 2
    (_, _), (rm_lo, rm_hi), *_ = I(m, m)
    glo, ghi = grad
    d_lo, d_hi = lo - m, hi - m  # d_lo <= 0 <= d_hi
    term = np.maximum(np.maximum(glo * d_lo, glo * d_hi), np.maximum(ghi * d_lo, ghi * d_hi))
    total = rm_hi[:, 0] + np.sum(term, axis=1)
    # the sum's rounding: (n + 2) eps of the sum of magnitudes, outward (each product's
    # own rounding is half an ulp of it)
    mag = np.abs(rm_hi[:, 0]) + np.sum(np.abs(term), axis=1)
    return total + (lo.shape[1] + 2) * 2.3e-16 * mag


def _triple(P: LoopProblem, Pm: np.ndarray, xs: np.ndarray, which: str) -> ca.Function:
    """(f, rate, V_P) of the problem as one SX function; ``which = "P"``: (V_P,
    dV_P/dt, V_P)."""
    d = P.x - ca.DM(xs)
    vp = ca.mtimes([d.T, ca.DM(Pm), d])
    vrate = 2 * ca.mtimes([d.T, ca.DM(Pm), P.F])
    if which == "P":
        return ca.Function("triple_p", [P.x], [vp, vrate, vp, ca.gradient(vrate, P.x)])
    return ca.Function("triple_f", [P.x], [P.f, P.rate, vp, ca.gradient(P.rate, P.x)])


def _ellipsoid_box(Pm: np.ndarray, xs: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    h = np.sqrt(c * np.diag(np.linalg.inv(Pm))) * (1 + 1e-9) + 1e-300
    return xs - h, xs + h


def core_level(P: LoopProblem, Pm: np.ndarray, xs: np.ndarray) -> tuple[float, float]:
    """(r_0, floor): the largest tried r_0 on which the interval Hessian of dV_P/dt over
    the bounding box of {V_P <= r_0} is negative definite (Rohn) with no kink inside, and
    the radius of the ball about x* outside which dV_P/dt < 0 on the core; (0, nan): none."""
    d = P.x - ca.DM(xs)
    vrate = 2 * ca.mtimes([d.T, ca.DM(Pm), P.F])
    H = ca.hessian(vrate, P.x)[0]
    IH = IntervalFunction(ca.Function("hess_rate", [P.x], [H]))
    IF = IntervalFunction(ca.Function("field_at", [P.x], [P.F]))
    ((flo, fhi),) = IF(xs[None], xs[None])
    fmax = float(np.max(np.maximum(np.abs(flo), np.abs(fhi))))
    gnorm = 2 * float(np.linalg.norm(Pm, 2)) * fmax * math.sqrt(P.n) * (1 + 1e-9)
    r = 1e-1 / float(np.max(np.linalg.eigvalsh(np.linalg.inv(Pm))))  # |x - x*| ~ 0.3
    m = CORE_SPLIT if P.n <= 3 else CORE_SPLIT_5
    for _ in range(CORE_TRIES):
        lo, hi = _ellipsoid_box(Pm, xs, r)
        # the box cut into m pieces per axis: the Hessian's enclosure per piece
        edges = [np.linspace(lo[i], hi[i], m + 1) for i in range(P.n)]
        idx = np.stack(np.meshgrid(*[np.arange(m)] * P.n, indexing="ij"), -1).reshape(-1, P.n)
        plo = np.column_stack([edges[i][idx[:, i]] for i in range(P.n)])
        phi = np.column_stack([edges[i][idx[:, i] + 1] for i in range(P.n)])
        phi[:, :] = np.where(idx == m - 1, hi, phi)
        ((hlo, hhi),) = IH(plo, phi)
        hlo, hhi = hlo.reshape(-1, P.n, P.n), hhi.reshape(-1, P.n, P.n)
        if not (np.all(np.isfinite(hlo)) and np.all(np.isfinite(hhi))):
            r /= 4
            continue
        Hc, Hr = (hlo + hhi) / 2, (hhi - hlo) / 2
        lam = np.max(np.linalg.eigvalsh((Hc + Hc.transpose(0, 2, 1)) / 2), axis=1)
        rad = np.linalg.norm(Hr, 2, axis=(1, 2))  # the spectral norm bounds rho(radius)
        bound = float(np.max(lam + rad * (1 + 1e-9) + 1e-12 * np.abs(lam)))
        if bound < 0 and not IH.kinked.any() and np.all(np.isfinite(hlo)):
            return r, 2 * gnorm / -bound
        r /= 4
    return 0.0, math.nan


def certify(
    L: Any,
    which: str,
    c_hint: float,
    half: np.ndarray,
    max_boxes: int = MAX_BOXES,
    tries: int = TRIES,
) -> Certificate:
    """The certified level of ``which`` (``"W"``: kinematic loop, e; ``"Wc"``: real loop,
    (e, z)) for the loop ``L`` (:class:`~wmr_sym.studies.lyapunov.ClosedLoopLyapunov`),
    starting from ``c_hint`` (the sampled estimate) capped below every other equilibrium;
    ``half``: the state box searched for equilibria (5 half widths)."""
    P = LoopProblem(L, which)
    half = np.asarray(half, float)[: P.n]
    eqs = equilibria(P, half)
    if not eqs:
        return Certificate(which, 0.0, "no equilibrium found in the box", None, [], math.inf)
    cand = [q for q in eqs if q.stable]
    if not cand:
        return Certificate(
            which, 0.0, "no stable equilibrium: nothing attracts", None, eqs, math.inf
        )
    star = cand[0]  # the stable one nearest 0
    xs = np.array(star.x)
    others = [q.value for q in eqs if q is not star]
    cap = min(others, default=math.inf)
    base = dict(function=which, attractor=star.x, equilibria=eqs, cap=cap)
    if math.sqrt(sum(v * v for v in star.x[:3])) > 0.05:
        return Certificate(
            c=0.0, status="the stable equilibrium nearest 0 is far from e = 0", **base
        )
    # the inner ellipsoid
    J = np.asarray(P.Ff(xs)[1])
    from scipy.linalg import solve_continuous_lyapunov

    Pm = solve_continuous_lyapunov(J.T, -np.eye(P.n))
    Pm = (Pm + Pm.T) / 2
    r0, floor = core_level(P, Pm, xs)
    if r0 <= 0:
        return Certificate(c=0.0, status="no core: dV_P/dt not provably < 0 near x*", **base)
    Ip = IntervalFunction(_triple(P, Pm, xs, "P"))
    vp_others = [_vp(Pm, xs, np.array(q.x)) for q in eqs if q is not star]
    cP_hint = min([_sampled_vp(P, Pm, xs, half, r0), *(v * (1 - CAP_MARGIN) for v in vp_others)])

    def prove_p(c: float):
        lo, hi = _ellipsoid_box(Pm, xs, c)
        ok, n, res = branch_and_bound(Ip, lo, hi, c, r0, max_boxes)
        return ok, n, (lo, hi, res)

    cP, n_boxes, proof_p = _largest(max(cP_hint, r0), r0, prove_p, tries)
    e_start = e_leaves = None
    if proof_p is not None and cP > r0:
        e_start, e_leaves = proof_p[:2], proof_p[2]
    cP = max(cP, r0)
    ell = {"ellipsoid_start": e_start, "ellipsoid_leaves": e_leaves}
    If = IntervalFunction(_triple(P, Pm, xs, "f"))

    def prove_f(c: float):
        lo, hi = P.level_box(c)
        ok, n, res = branch_and_bound(If, lo, hi, c, cP, max_boxes)
        return ok, n, (lo, hi, res)

    c0 = min(c_hint, cap * (1 - CAP_MARGIN)) if math.isfinite(cap) else c_hint
    c, n, proof = _largest(c0, 0.0, prove_f, tries)
    n_boxes += n
    if c > 0:
        return Certificate(c=c, status="certified", ellipsoid=(Pm, cP, xs), core=r0,
                           core_floor=floor, boxes=n_boxes, start=proof[:2], leaves=proof[2],
                           **base, **ell)  # fmt: skip
    return Certificate(c=0.0, status=f"not proven down to c = {c0 * DOWN ** (tries - 1):.3g}",
                       ellipsoid=(Pm, cP, xs), core=r0, core_floor=floor, boxes=n_boxes,
                       **base, **ell)  # fmt: skip


def _vp(Pm: np.ndarray, xs: np.ndarray, x: np.ndarray) -> float:
    d = _wrap(x - xs)
    return float(d @ Pm @ d)


def _sampled_vp(
    P: LoopProblem, Pm: np.ndarray, xs: np.ndarray, half: np.ndarray, r0: float
) -> float:
    """A sampled guess of the ellipsoid's largest level: the least V_P among seeded
    samples of the box with dV_P/dt >= 0 (outside the core)."""
    rng = np.random.default_rng(0)
    n = 20000
    hw = np.asarray(half, float).copy()
    hw[2] = math.pi
    pts = np.vstack([rng.uniform(-1, 1, (n // 2, P.n)) * hw,
                     rng.uniform(-1, 1, (n // 2, P.n)) * hw * 10.0 ** rng.uniform(-3, 0, (n // 2, 1))])  # fmt: skip
    d = pts - xs
    vrate = ca.Function("vrate", [P.x], [2 * ca.mtimes([(P.x - ca.DM(xs)).T, ca.DM(Pm), P.F])])
    r = np.asarray(vrate.map(n)(pts.T)).ravel()
    v = np.einsum("ni,ij,nj->n", d, Pm, d)
    bad = ~(r < 0) & (v > r0)
    return float(np.min(v[bad])) if bad.any() else float(np.max(v))


def _largest(c0: float, floor: float, prove, tries: int = TRIES) -> tuple[float, int, Any]:
    """The largest level that ``prove`` closes: c0, else c0 DOWN^k (k < TRIES), then
    :data:`BISECT` bisections (in log) towards the last failure. (0, boxes, None): none."""
    n_boxes, c, fail = 0, c0, None
    for _ in range(tries):
        if c <= floor:
            break
        ok, n, proof = prove(c)
        n_boxes += n
        if ok:
            break
        fail, c = c, c * DOWN
    else:
        return 0.0, n_boxes, None
    if c <= floor:
        return 0.0, n_boxes, None
    good = (c, proof)
    for _ in range(BISECT if fail is not None else 0):
        mid = math.sqrt(good[0] * fail)
        ok, n, proof = prove(mid)
        n_boxes += n
        if ok:
            good = (mid, proof)
        else:
            fail = mid
    return good[0], n_boxes, good[1]


def fitted_certificate(cert: Certificate) -> Certificate | None:
    """The fitted function's certificate (``function = "VP"``) from a real-loop one
    (``"Wc"``): V_P = (x - x*)^T P (x - x*), P from A^T P + P A = -I with A the Jacobian
    at x* under the loop's limits (a quadratic fitted to the saturated loop, not the
    paper's W), certified at c_P (:attr:`Certificate.fitted`: its core by Rohn's test, or
    branch and bound beyond it), capped below V_P at every other equilibrium; the
    equilibria's values are V_P's. None when there is no ellipsoid (no core)."""
    if cert.ellipsoid is None:
        return None
    Pm, cP, xs = cert.ellipsoid
    cP, how = cert.fitted
    eqs = [Equilibrium(q.x, q.re_max, _vp(Pm, xs, np.array(q.x))) for q in cert.equilibria]
    others = [q.value for q in eqs if q.x != cert.attractor]
    return replace(cert, function="VP", c=cP, status=f"certified ({how})", equilibria=eqs,
                   cap=min(others, default=math.inf), start=cert.ellipsoid_start,
                   leaves=cert.ellipsoid_leaves)  # fmt: skip


def fitted_values(cert: Certificate, x: np.ndarray) -> np.ndarray:
    """V_P of a certificate's ellipsoid at states x (N, n) (the heading difference wrapped)."""
    Pm, _, xs = cert.ellipsoid
    d = _wrap(np.asarray(x, float)[:, : xs.size] - xs)
    return np.einsum("ni,ij,nj->n", d, Pm, d)


def recheck(L: Any, cert: Certificate, n_leaves: int | None = 400, seed: int = 0) -> dict[str, Any]:
    """Re-verify a certificate independently: the start box holds {f <= c} (``covers``),
    the leaves tile it (their volumes sum to its volume and each lies inside it), and ``n_leaves`` of them (seeded; None:
    all) re-evaluated in ``mpmath.iv`` prove their reasons again. Returns counts."""
    P = LoopProblem(L, cert.function)
    Pm, cP, xs = cert.ellipsoid
    I = IntervalFunction(_triple(P, Pm, xs, "f"))
    return _recheck_leaves(I, cert.leaves, cert.start, cert.c, cP, P.level_box(cert.c),
                           n_leaves, seed)  # fmt: skip


def recheck_ellipsoid(
    L: Any, cert: Certificate, n_leaves: int | None = 400, seed: int = 0
) -> dict[str, Any]:
    """Re-verify the fitted function's level (:attr:`Certificate.fitted`) independently:
    its core's Rohn test with the Hessian of dV_P/dt re-enclosed in ``mpmath.iv`` on
    ``n_leaves`` of its pieces (seeded; None: all), and, when E was proven beyond the core,
    its branch and bound leaves as :func:`recheck` does (the start box holds E, the leaves
    tile it, each proves its reason again). Returns counts (``failed``: leaves and pieces
    that did not prove again)."""
    P = LoopProblem(L, "Wc" if cert.function == "VP" else cert.function)
    Pm, cP, xs = cert.ellipsoid
    core = _recheck_core(P, Pm, xs, cert.core, n_leaves, seed)
    if cert.ellipsoid_leaves is None:
        return {"tiles": True, "covers": True, "volume": 1.0, **core}
    I = IntervalFunction(_triple(P, Pm, xs, "P"))
    out = _recheck_leaves(I, cert.ellipsoid_leaves, cert.ellipsoid_start, cP, cert.core,
                          _ellipsoid_box(Pm, xs, cP), n_leaves, seed)  # fmt: skip
    return out | {"checked": out["checked"] + core["checked"],
                  "failed": out["failed"] + core["failed"]}  # fmt: skip


def _recheck_core(
    P: LoopProblem, Pm: np.ndarray, xs: np.ndarray, r0: float, n: int | None, seed: int
) -> dict[str, int]:
    """:func:`core_level`'s Rohn test at r_0 again, the interval Hessian of dV_P/dt on the
    core box's pieces enclosed in ``mpmath.iv`` (``n`` seeded pieces; None: all)."""
    d = P.x - ca.DM(xs)
    vrate = 2 * ca.mtimes([d.T, ca.DM(Pm), P.F])
    fn = ca.Function("hess_rate", [P.x], [ca.hessian(vrate, P.x)[0]])
    IH = IntervalFunction(fn)
    sp = fn.sparsity_out(0)
    rows, cols = np.array(sp.get_triplet()[0]), np.array(sp.get_triplet()[1])
    m = CORE_SPLIT if P.n <= 3 else CORE_SPLIT_5
    lo, hi = _ellipsoid_box(Pm, xs, r0)
    edges = [np.linspace(lo[i], hi[i], m + 1) for i in range(P.n)]
    idx = np.stack(np.meshgrid(*[np.arange(m)] * P.n, indexing="ij"), -1).reshape(-1, P.n)
    if n is not None and n < idx.shape[0]:
        idx = idx[np.random.default_rng(seed).choice(idx.shape[0], n, replace=False)]
    failed = 0
    for k in idx:
        plo = np.array([edges[i][k[i]] for i in range(P.n)])
        phi = np.array([hi[i] if k[i] == m - 1 else edges[i][k[i] + 1] for i in range(P.n)])
        ((*nz,),) = IH.mpmath(plo, phi)
        hlo, hhi = np.zeros((P.n, P.n)), np.zeros((P.n, P.n))
        for (a, b), r, c in zip(nz, rows, cols, strict=True):
            hlo[r, c], hhi[r, c] = a, b
        Hc, Hr = (hlo + hhi) / 2, (hhi - hlo) / 2
        lam = float(np.max(np.linalg.eigvalsh((Hc + Hc.T) / 2)))
        bound = lam + float(np.linalg.norm(Hr, 2)) * (1 + 1e-9) + 1e-12 * abs(lam)
        failed += not (bound < 0 and np.all(np.isfinite(hlo)) and np.all(np.isfinite(hhi)))
    return {"checked": int(idx.shape[0]), "failed": int(failed)}


def _recheck_leaves(
    I: IntervalFunction,
    leaves: tuple[np.ndarray, np.ndarray, np.ndarray],
    start: tuple[np.ndarray, np.ndarray],
    c: float,
    inner: float,
    need: tuple[np.ndarray, np.ndarray],
    n_leaves: int | None,
    seed: int,
) -> dict[str, Any]:
    """The leaves of a branch and bound proof (of ``c`` with inner level ``inner``) over
    ``start`` re-verified: they tile it, ``n_leaves`` of them prove their reasons again in
    ``mpmath.iv``, and ``start`` holds the box ``need`` of the proven set."""
    lo, hi, why = leaves
    slo, shi = start
    inside = bool(np.all(lo >= slo) and np.all(hi <= shi))
    vol = float(np.sum(np.prod((hi - lo) / (shi - slo), axis=1)))
    idx = np.arange(lo.shape[0])
    if n_leaves is not None and n_leaves < idx.size:
        idx = np.random.default_rng(seed).choice(idx, n_leaves, replace=False)
    bad = 0
    for i in idx:
        f, r, p, g = I.mpmath(lo[i], hi[i])
        m = (lo[i] + hi[i]) / 2
        r_mid = I.mpmath(m, m)[1][0]
        # the centred form in mpmath: rate(m) + sum sup(g_i(B) (B_i - m_i))
        from mpmath import iv

        iv.prec = 80
        cen = iv.mpf(list(r_mid))
        for j, (ga, gb) in enumerate(g):
            cen += iv.mpf([ga, gb]) * (iv.mpf([float(lo[i][j]), float(hi[i][j])]) - float(m[j]))
        r_hi = min(r[0][1], float(cen.b))
        ok = {0: f[0][0] > c, 1: p[0][1] <= inner, 2: r_hi < 0}[int(why[i])]
        bad += not ok
    blo, bhi = need  # the start box must hold the whole proven set
    covers = bool(np.all(slo <= blo) and np.all(bhi <= shi))
    return {"tiles": inside and abs(vol - 1.0) < 1e-9, "covers": covers, "volume": vol,
            "checked": int(idx.size), "failed": bad}  # fmt: skip


__all__ = ["Certificate", "Equilibrium", "LoopProblem", "branch_and_bound", "certify",
           "core_level", "equilibria", "fitted_certificate", "fitted_values", "recheck",
           "recheck_ellipsoid"]  # fmt: skip


#: the proof's budget on the real loop's 5-D state (boxes per try, tries)
MAX_BOXES_5 = 4000
TRIES_5 = 1


def certified_levels(L: Any, half: np.ndarray, hints: dict[str, float]) -> dict[str, Certificate]:
    """:func:`certify` of each function in ``hints`` (name -> the sampled level, 0 or NaN:
    none, then 1 m^2 capped by the equilibria), the 5-D real loop on a smaller budget."""
    out = {}
    for name, hint in hints.items():
        c0 = float(hint) if math.isfinite(hint) and hint > 0 else 1.0
        if name == "Wc":
            out[name] = certify(L, name, c0, half, MAX_BOXES_5, TRIES_5)
        else:
            out[name] = certify(L, name, c0, half)
    return out


def equilibria_words(cert: Certificate) -> str:
    """The equilibria in words: each state (e_x m, e_y m, e_phi rad[, z]) and its stability."""
    parts = []
    for q in cert.equilibria:
        x = ", ".join(f"{v:.3g}" if abs(v) > 1e-12 else "0" for v in q.x)  # 0 to 1e-12
        parts.append(
            f"({x}) {'stable' if q.stable else 'unstable'}, {cert.function} = {q.value:.3g}"
        )
    return "; ".join(parts) if parts else "none found"


__all__ += ["certified_levels", "equilibria_words"]
