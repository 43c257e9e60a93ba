"""Sign proofs beyond SymPy's assumptions: quadratic forms in state terms (principal minors).

A quantity such as d/dt(W + 1/2 z^T Mbar z) = -k_x e_x^2 - e_x z_v - K_1 z_v^2 - ... is a
quadratic form m^T Q m in *state terms* m (the state symbols and sin of the state angles,
each read as an independent real variable: the form is then checked on a superset, which
is sound). It is >= 0 for all m iff Q is positive semi-definite, iff every principal minor of
Q is >= 0; each minor is proven >= 0 by SymPy's sign assumptions (after a claim's stated
assumptions are substituted, see :mod:`derive.proof.assumptions`). Q splits into blocks (connected
components of its nonzero pattern) so only the minors of each block are formed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import sympy as sp

from derive.algebra.numeric import lambdified
from derive.algebra.trigpoly import factor_once, simplify_once
from derive.proof.assumptions import Assumption, AssumptionError, implied, substitution
from derive.proof.vocabulary import is_state


def _is_state(t: sp.Symbol) -> bool:
    return not isinstance(t, sp.Dummy) and is_state(t)


def state_terms(expr: sp.Expr) -> tuple[sp.Expr, list[sp.Symbol]] | None:
    """expr with each sin(x) of a state x replaced by a real variable, and the variables (the
    state symbols left and those placeholders), or None if a state enters otherwise."""

    def half(u):  # cos u = 1 - 2 sin^2(u/2): 1 - cos u is a square of a state term
        return (
            1 - 2 * sp.sin(u / 2) ** 2 if all(_is_state(t) for t in u.free_symbols) else sp.cos(u)
        )

    expr = sp.expand(sp.expand(expr).replace(sp.cos, half))
    subs = {}
    for node in expr.atoms(sp.sin):
        (arg,) = node.args
        if arg.free_symbols and all(_is_state(t) for t in arg.free_symbols):
            subs[node] = sp.Dummy(f"sin({arg})", real=True)
    out = expr.xreplace(subs)
    states = sorted((t for t in out.free_symbols if _is_state(t)), key=str)
    for node in sp.preorder_traversal(out):  # a state inside any other function: no form
        if isinstance(node, sp.Function) and any(_is_state(t) for t in node.free_symbols):
            return None
    return out, [*states, *sorted(subs.values(), key=str)]


def quadratic_form(expr: sp.Expr, variables: list[sp.Symbol]) -> sp.Matrix | None:
    """Symmetric Q with expr = m^T Q m (m = variables), or None if expr is not such a form."""
    if not variables:
        return None
    try:
        poly = sp.Poly(expr, *variables)
    except sp.PolynomialError:
        return None
    if any(sum(mon) != 2 for mon in poly.monoms()):
        return None
    if any(_is_state(t) for c in poly.coeffs() for t in sp.sympify(c).free_symbols):
        return None
    n = len(variables)
    Q = sp.zeros(n, n)
    for mon, c in zip(poly.monoms(), poly.coeffs(), strict=True):
        idx = [i for i, k in enumerate(mon) for _ in range(k)]
        i, j = idx
        if i == j:
            Q[i, i] += c
        else:
            Q[i, j] += c / 2
            Q[j, i] += c / 2
    return Q


def _blocks(Q: sp.Matrix) -> list[list[int]]:
    n = Q.rows
    seen, out = set(), []
    for i in range(n):
        if i in seen:
            continue
        comp, stack = [], [i]
        while stack:
            k = stack.pop()
            if k in seen:
                continue
            seen.add(k)
            comp.append(k)
            stack += [j for j in range(n) if j not in seen and Q[k, j] != 0]
        out.append(sorted(comp))
    return out


def _nonnegative(m: sp.Expr) -> bool:
    """A minor proven >= 0 by SymPy's assumptions: as it is, factored, or expanded (each
    form built only when the ones before it are not proven)."""
    return bool(m.is_nonnegative or factor_once(m).is_nonnegative or sp.expand(m).is_nonnegative)


def psd_proven(Q: sp.Matrix) -> bool:
    """Every principal minor of every block of Q proven >= 0 (Q positive semi-definite)."""
    for block in _blocks(Q):
        if len(block) > 6:
            return False
        for k in range(1, len(block) + 1):
            for ids in combinations(block, k):
                if not _nonnegative(Q.extract(list(ids), list(ids)).det(method="berkowitz")):
                    return False
    return True


def state_form(expr: sp.Expr) -> tuple[sp.Matrix, list[sp.Symbol]] | None:
    """(Q, m) with expr = m^T Q m over the state terms m (:func:`state_terms`, then
    :func:`quadratic_form`), or None if expr is no quadratic form in them."""
    terms = state_terms(expr)
    if terms is None:
        return None
    Q = quadratic_form(*terms)
    return None if Q is None else (Q, terms[1])


def quadratic_nonnegative(expr: sp.Expr) -> bool | None:
    """True if expr is a quadratic form in state terms with a proven positive semi-definite
    matrix; None if that does not apply or cannot be proven (never False: no refutation)."""
    form = state_form(expr)
    return True if form is not None and psd_proven(form[0]) else None


def inequality(minor: sp.Expr) -> sp.Basic:
    """``minor >= 0`` written as a polynomial inequality: the numerator when the denominator
    is provably positive, the constant moved to the right (4*k_x*K_1 >= 1)."""
    num, den = sp.fraction(factor_once(minor))
    if den.is_positive:  # positive factors of the numerator do not change its sign
        coeff, factors = sp.factor_list(num)
        kept = [b**e for b, e in factors if not (b**e).is_positive]
        g = sp.expand(sp.sign(coeff) * sp.Mul(*kept)) if kept else sp.expand(num)
    else:
        g = sp.expand(minor)
    const, rest = g.as_coeff_Add()
    if rest == 0:
        return sp.GreaterThan(g, 0, evaluate=False)
    return sp.GreaterThan(rest, -const, evaluate=False)


def quadratic_condition(expr: sp.Expr) -> list[sp.Basic] | None:
    """The principal minors of the form's matrix that are not proven >= 0, as inequalities on
    the parameters and gains: with them (and the proven ones) the form is positive
    semi-definite, so expr >= 0. None if expr is no quadratic form in state terms, if no minor
    is open, or if an open minor is proven negative (no condition can help)."""
    form = state_form(expr)
    if form is None:
        return None
    Q = form[0]
    open_: list[sp.Expr] = []
    for block in _blocks(Q):
        if len(block) > 6:
            return None
        for k in range(1, len(block) + 1):
            for ids in combinations(block, k):
                m = factor_once(Q.extract(list(ids), list(ids)).det(method="berkowitz"))
                if _nonnegative(m):
                    continue
                if m.is_negative or factor_once(-m).is_positive or _nonnegative(-m):
                    return None  # m >= 0 cannot hold, or only where m = 0: a degenerate value
                if m.free_symbols and not any(simplify_once(m / o).is_number for o in open_):
                    open_.append(m)
    return _pruned([inequality(m) for m in open_]) or None


def _pruned(conditions: list[sp.Basic]) -> list[sp.Basic]:
    """The conditions less those the others imply (by their parametrization, see
    :mod:`derive.proof.assumptions`): v_r >= 0 goes when 4*K_2*k_phi*k_y*v_r >= 1 is there."""
    out = list(conditions)
    for c in list(out):
        others = [Assumption(str(o), o, k + 1) for k, o in enumerate(out) if o is not c]
        try:
            sub = substitution(others)
        except AssumptionError:
            continue
        rel = c.subs(sub)
        if rel is sp.true or (rel is not sp.false and implied(rel)):
            out.remove(c)
    return out


class Truth:
    """expr >= 0 at given parameter values? The minimum over seeded states: a box, sparse
    points (one or two states nonzero, at 0.02, 0.2 and 1 of either sign: where a term
    linear in a state (d*omega_r*e_y) beats the squares) and the directions of the form's
    smallest eigenvalue mapped back to states (sin x = y), all evaluated on expr itself
    (compiled once, evaluated per parameter point)."""

    def __init__(self, expr: sp.Expr, params: Sequence[sp.Symbol], seed: int, n: int = 256):
        expr = sp.expand(expr)
        self.params = list(params)
        self.states = sorted((t for t in expr.free_symbols if _is_state(t)), key=str)
        self.f = lambdified([*self.params, *self.states], expr)
        rng = np.random.default_rng(seed)
        self.box = np.concatenate(
            [rng.uniform(-1.5, 1.5, (len(self.states), n)), _sparse(len(self.states))], axis=1
        )
        self.Q = self.vars = None
        form = state_form(expr)
        if form is not None:
            self.Q = lambdified(self.params, form[0])
            self.vars = form[1]
            self._where = _direction_entries(self.states, self.vars)

    def directions(self, at: Sequence[float]) -> np.ndarray:
        """States (columns) along the form's smallest eigenvector at the parameters ``at``,
        at three scales, sin x = y mapped back to x (none if expr is no quadratic form)."""
        if self.Q is None:
            return np.zeros((len(self.states), 0))
        with np.errstate(all="ignore"):
            Q = np.asarray(self.Q(*at), dtype=float)
        if not np.all(np.isfinite(Q)):
            return np.zeros((len(self.states), 0))
        v = np.linalg.eigh((Q + Q.T) / 2)[1][:, 0]
        cols = []
        for scale in (0.05, 0.3, 0.9):
            x = v * scale
            cols.append(
                [
                    0.0
                    if k is None
                    else float(np.arcsin(np.clip(x[k], -1, 1)))
                    if arc
                    else float(x[k])
                    for k, arc in self._where
                ]
            )
        return np.array(cols).T

    def __call__(self, at: Sequence[float]) -> bool:
        states = np.concatenate([self.box, self.directions(at)], axis=1)
        with np.errstate(all="ignore"):
            vals = np.asarray(self.f(*at, *states), dtype=float)
        vals = np.broadcast_to(vals, (states.shape[1],))
        if np.isnan(vals).any():  # NaN where expr is undefined: left out of both
            return bool(np.nanmin(vals) >= -1e-12 * (1 + np.nanmax(np.abs(vals))))
        return bool(vals.min() >= -1e-12 * (1 + np.abs(vals).max()))


def _direction_entries(states, variables) -> list[tuple[int | None, bool]]:
    """Where :meth:`Truth.directions` reads each state in the form's eigenvector: (index of
    the variable sin(x), True) for a state x whose sine is a variable (x = asin of it), else
    (index of x itself, False), or (None, False) for a state not among the variables (0)."""
    index = {u.name: k for k, u in enumerate(variables)}  # (a repeated name: the last)
    out = []
    for t in states:
        if f"sin({t.name})" in index:
            out.append((index[f"sin({t.name})"], True))
        else:
            out.append((index.get(t.name), False))
    return out


def _sparse(n: int) -> np.ndarray:
    """States with one or two entries nonzero (0.02, 0.2, 1 of either sign), as columns."""
    mags = [m * sg for m in (0.02, 0.2, 1.0) for sg in (1, -1)]
    cols = []
    for i in range(n):
        for a in mags:
            col = np.zeros(n)
            col[i] = a
            cols.append(col)
        for j in range(i + 1, n):
            for a in mags:
                for b in mags:
                    col = np.zeros(n)
                    col[i], col[j] = a, b
                    cols.append(col)
    return np.array(cols).T if cols else np.zeros((n, 0))


#: A point is on one side of a condition only with this margin: |lhs - rhs| >= MARGIN *
#: (1 + |lhs| + |rhs|) for an inequality, |x| >= MARGIN for x = 0 (off it); closer points are
#: numerically ambiguous (the truth there changes with the tolerance) and not sampled.
MARGIN = 0.02
#: At most this many batches of 40 * per_side admissible points are drawn to fill each side;
#: a condition with fewer points on a side holds (or fails) only on a thin set: degenerate.
BATCHES = 3
#: ... and up to this many while each side has points but one is not yet full: a side that
#: is thin but not empty (a stated condition k_phi >= 4 k_y leaves few unstable gains) is
#: filled rather than called degenerate.
MORE_BATCHES = 8


@dataclass(frozen=True)
class Agreement:
    """How a condition agrees with the claim's truth at sampled points on both sides."""

    on: int  # points where the condition holds (with the margin) and the truth was clear
    off: int  # points where it fails
    agree: int  # points where the truth is what the condition says
    per_side: int  # the points sought per side

    @property
    def points(self) -> int:
        return self.on + self.off

    @property
    def fraction(self) -> float:
        return self.agree / self.points if self.points else 0.0

    @property
    def degenerate(self) -> bool:
        """Too few admissible points on a side: the condition holds, or fails, only on a set
        of (nearly) measure zero (omega_r**2 > 0; k_phi <= 0 for a gain)."""
        return self.on < self.per_side or self.off < self.per_side

    def ok(self, need: float) -> bool:
        return not self.degenerate and self.fraction >= need

    def text(self) -> str:
        if self.degenerate:
            return (
                f"degenerate: {self.on} admissible points where it holds, {self.off} where it fails"
            )
        return f"checked at {self.points} points ({100 * self.fraction:.1f} % agree)"


def _parts(condition: sp.Basic) -> tuple[sp.Expr, sp.Expr, bool]:
    """(lhs, rhs, is_equality) of a relation; an expression c reads c > 0."""
    if isinstance(condition, sp.Equality):
        return condition.lhs, condition.rhs, True
    if isinstance(condition, sp.core.relational.Relational):
        if condition.rel_op in ("<", "<="):
            return condition.rhs, condition.lhs, False
        return condition.lhs, condition.rhs, False
    return sp.sympify(condition), sp.Integer(0), False


def condition_sides(
    conditions: Sequence[sp.Basic], pts: dict[sp.Symbol, np.ndarray], n: int
) -> tuple[np.ndarray, dict[sp.Symbol, np.ndarray], np.ndarray]:
    """(on, points on the condition, off) for a draw of n points: equalities x = 0 are met
    by setting x to 0 (the points on the condition), inequalities by the draw; ``on`` marks
    the points that meet all with the margin, ``off`` those that clearly miss one."""
    on_pts = dict(pts)
    off = np.zeros(n, bool)
    ineqs = []
    for c in conditions:
        lhs, rhs, eq = _parts(c)
        if eq:
            x = lhs - rhs
            if not isinstance(x, sp.Symbol):
                raise ValueError(f"an equality condition must set one symbol to 0: {c}")
            on_pts[x] = np.zeros(n)
            off |= np.abs(pts[x]) >= MARGIN
        else:
            ineqs.append((lhs, rhs))

    def gap(lhs, rhs, where):  # (lhs - rhs, the margin) at the points
        syms = sorted(where, key=str)
        fn = lambdified(syms, [lhs, rhs])
        with np.errstate(all="ignore"):
            a, b = (
                np.broadcast_to(np.asarray(v, float), (n,)) for v in fn(*[where[t] for t in syms])
            )
        return a - b, MARGIN * (1 + np.abs(a) + np.abs(b))

    on = np.ones(n, bool)
    for lhs, rhs in ineqs:
        g, room = gap(lhs, rhs, on_pts)
        on &= g >= room
        g, room = gap(lhs, rhs, pts)
        off |= g <= -room
    return on, on_pts, off


def two_sided(
    conditions: Sequence[sp.Basic],
    draw,
    truth,
    per_side: int = 200,
) -> Agreement:
    """Agreement of 'the conditions hold' with ``truth`` at up to ``per_side`` admissible
    points on each side of them. ``draw(batch, n)`` gives n seeded admissible points (symbol
    -> values, every symbol of the conditions and the claim); ``truth(point)`` is True,
    False or None (numerically ambiguous there: the point is skipped)."""
    counts = {True: 0, False: 0}
    agree = 0
    for batch in range(MORE_BATCHES):
        n = 40 * per_side
        pts = draw(batch, n)
        on, on_pts, off = condition_sides(conditions, pts, n)
        for side, mask, where in ((True, on, on_pts), (False, off, pts)):
            for i in np.flatnonzero(mask):
                if counts[side] >= per_side:
                    break
                t = truth({k: float(v[i]) for k, v in where.items()})
                if t is None:
                    continue
                counts[side] += 1
                agree += bool(t) == side
        if min(counts.values()) >= per_side:
            break
        if batch + 1 >= BATCHES and (batch + 1 >= MORE_BATCHES or not min(counts.values())):
            break
    return Agreement(counts[True], counts[False], agree, per_side)


def sign_truth(expr: sp.Expr, params: Sequence[sp.Symbol], seed: int):
    """``truth(point)`` for :func:`two_sided`: expr >= 0 over the states (:class:`Truth`)."""
    truth = Truth(expr, params, seed)
    return lambda point: truth([point[t] for t in params])


def checked_condition(
    expr: sp.Expr,
    conditions: Sequence[sp.Basic],
    sampler,
    seed: int,
    tag: str,
    per_side: int = 200,
) -> Agreement:
    """Agreement of 'conditions hold' with 'expr >= 0' (:class:`Truth`) at seeded admissible
    parameter points on both sides (:func:`two_sided`). ``sampler(exprs, seed, tag, n)``
    draws parameter points."""
    params = sorted(set().union(*[c.free_symbols for c in conditions], expr.free_symbols), key=str)
    params = [t for t in params if not _is_state(t)]

    def draw(batch: int, n: int):
        return sampler([sp.Mul(*params)], seed, f"{tag}.condition{batch or ''}", n)

    return two_sided(conditions, draw, sign_truth(expr, params, seed), per_side)
