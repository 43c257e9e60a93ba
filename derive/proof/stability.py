"""What a Lyapunov argument does not show: equilibria and linearizations of the closed loops.

Pure SymPy (numpy for numeric second opinions), independent of the claims machinery:

- :func:`equilibrium` solves f(x*) = 0 on the branch through the origin (the branch that
  tends to 0 as the offset parameters, e.g. d, tend to 0), with its existence conditions;
- :func:`linearize_at` takes the Jacobian at that x* (not at 0), splits it into cascade
  blocks, and gives the characteristic polynomial and Routh-Hurwitz conditions;
- :func:`verdict` reports exponential stability, instability (with a seeded counterexample)
  and the boundary (eigenvalues on the imaginary axis) separately; on the boundary a
  supplied Lyapunov function W is used for a mechanical LaSalle step (:func:`lasalle`).

Every result has a numeric second opinion at seeded admissible points: residuals of the
equilibrium, eigenvalues of a finite-difference Jacobian. Results are data (SymPy
expressions, floats, dicts), not prose.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.numeric import lambdified, real_values
from derive.algebra.solving import principal_zeros
from derive.algebra.trigpoly import (
    factor_once,
    is_rational_function,
    provably_zero,
    simplify_once,
    zero_by_trig_polynomials,
)
from derive.process.timelimit import TimeLimit, inner_limit
from derive.proof.compare import full_angles
from derive.proof.substitution import substituted

#: CPU seconds LaSalle's restriction may take inside a check (whose own limit, in the
#: mutation run, is 60 s): past it the claim reads undecided with that reason.
LASALLE_CPU = 20.0

#: A reference with constant velocities (Section V): no acceleration terms.
CONSTANT_REFERENCE = {s.vdot_r: 0, s.omegadot_r: 0}

#: The eigenvalue variable of characteristic polynomials.
lam = sp.Symbol("lambda")

#: Sampling ranges of the admissible set: physical parameters and gains > 0 (their SymPy
#: assumptions), except d >= 0 (d = 0 is the axle point, a boundary value), a forward
#: reference v_r > 0, angles in (-pi, pi], other reals in [-1.5, 1.5].
DEFAULT_DOMAINS: dict[sp.Symbol, tuple[float, float]] = {s.v_r: (0.2, 2.0), s.d: (0.0, 2.0)}

NUMERIC_POINTS = 24


# --------------------------------------------------------------------------------------
# Seeded admissible points
# --------------------------------------------------------------------------------------
def _rng(seed: int, tag: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(tag.encode())])


def domain(sym: sp.Symbol, domains: Mapping | None = None) -> tuple[float, float]:
    """Sampling interval of one symbol (see :data:`DEFAULT_DOMAINS`)."""
    table = {**DEFAULT_DOMAINS, **(domains or {})}
    if sym in table:
        return table[sym]
    if sym.is_positive:
        return (0.2, 2.0)
    if sym.is_nonnegative:
        return (0.0, 2.0)
    if "phi" in sym.name:
        return (-math.pi, math.pi)
    return (-1.5, 1.5)


def admissible_points(
    exprs: Iterable[sp.Basic],
    seed: int,
    tag: str,
    n: int = NUMERIC_POINTS,
    *,
    domains: Mapping | None = None,
    conditions: Sequence[sp.Basic] = (),
    exclude: Iterable[sp.Symbol] = (),
) -> dict[sp.Symbol, np.ndarray]:
    """Seeded points (symbol -> n values) of the free symbols of ``exprs`` and ``conditions``
    (except ``exclude``) inside their domains, keeping only points where every relational in
    ``conditions`` holds. Fewer than n points are returned if few satisfy them."""
    exprs = list(exprs)
    conds = [c for c in conditions if c is not sp.true]
    syms = set().union(*[sp.sympify(e).free_symbols for e in [*exprs, *conds]]) - set(exclude)
    syms = sorted(syms, key=lambda t: t.name)
    rng = _rng(seed, tag)
    draw = 8 * n if conds else n
    pts = {t: rng.uniform(*domain(t, domains), draw) for t in syms}
    keep = np.ones(draw, bool)
    for c in conds:
        fn = lambdified(syms, c)
        with np.errstate(all="ignore"):
            keep &= np.broadcast_to(np.asarray(fn(*[pts[t] for t in syms]), bool), (draw,))
    idx = np.flatnonzero(keep)[:n]
    return {t: v[idx] for t, v in pts.items()}


def _n_points(points: Mapping) -> int:
    return len(next(iter(points.values()))) if points else 1


def evaluate(exprs: Sequence[sp.Basic], points: Mapping[sp.Symbol, np.ndarray]) -> np.ndarray:
    """Every expression at every point: an (expressions, points) float array (nan if undefined)."""
    n = _n_points(points)
    syms = sorted(points, key=lambda t: t.name)
    f = lambdified(syms, list(exprs))
    with np.errstate(all="ignore"):
        vals = f(*[points[t] for t in syms])
    return real_values(vals, n)


def point_at(points: Mapping[sp.Symbol, np.ndarray], i: int) -> dict[sp.Symbol, float]:
    """The i-th of a set of seeded points, as a substitution."""
    return {t: float(v[i]) for t, v in points.items()}


def named(point: Mapping[sp.Symbol, float]) -> dict[str, float]:
    """A point keyed by symbol names, rounded for reports."""
    return {t.name: round(float(v), 6) for t, v in sorted(point.items(), key=lambda kv: kv[0].name)}


# --------------------------------------------------------------------------------------
# Removable singularities
# --------------------------------------------------------------------------------------
def _one_minus_cos(b: sp.Expr) -> sp.Expr | None:
    """u if b is 1 - cos(u), else None."""
    if not b.is_Add or len(b.args) != 2 or sp.S.One not in b.args:
        return None
    other = next(a for a in b.args if a != 1)
    if other.is_Mul and len(other.args) == 2 and other.args[0] == -1:
        c = other.args[1]
        if isinstance(c, sp.cos):
            return c.args[0]
    return None


def _ratio(c: sp.Expr, u: sp.Expr) -> sp.Expr | None:
    """c / u if it is a nonzero number, else None. A rational function of symbols is
    constant exactly when ``cancel`` writes it as a number, and that number (a Rational) is
    what ``simplify`` gives too: there ``cancel`` decides, at a fraction of simplify's cost
    (a sine's argument against each factor of a product, for every product of a loop)."""
    if not c.free_symbols or not u.free_symbols:
        return None
    return _ratio_once(c, u)


@lru_cache(maxsize=1024)  # the loop at a zero set holds the products of the loop itself
def _ratio_once(c: sp.Expr, u: sp.Expr) -> sp.Expr | None:
    q = c / u
    r = sp.cancel(q) if is_rational_function(q) else simplify_once(q)
    return r if r.is_number and r != 0 else None


def _smooth_mul(m: sp.Expr) -> sp.Expr:
    """One product with sin(u)/(r u) -> sinc(u)/r, (r u)/sin(u) -> r/sinc(u) and
    (1 - cos u)/(r u)^2 -> sinc(u/2)^2/(2 r^2) (1 - cos u = 2 sin^2(u/2))."""
    factors = [list(f.as_base_exp()) for f in sp.Mul.make_args(m)]
    for f in factors:  # 1 - cos(u) over a power of u: the half-angle form
        u = _one_minus_cos(f[0])
        if u is not None and f[1].is_Integer and f[1] > 0:
            if any(g[1].is_negative and _ratio(g[0], u) for g in factors):
                f[0] = 2 * sp.sin(u / 2) ** 2
    flat: list[list] = []
    for b, e in factors:
        if b.is_Mul and e.is_Integer:
            flat += [[bb, ee * e] for bb, ee in (g.as_base_exp() for g in b.args)]
        else:
            flat.append([b, e])
    changed = False
    for f in flat:
        if not isinstance(f[0], sp.sin) or not f[1].is_Integer or f[1] == 0:
            continue
        u = f[0].args[0]
        for g in flat:
            if g is f or not g[1].is_Integer or (g[1] > 0) == (f[1] > 0):
                continue
            r = _ratio(g[0], u)
            if r is None:
                continue
            n = min(abs(f[1]), abs(g[1]))
            sign = 1 if f[1] > 0 else -1  # sin over u, or u over sin
            f[1] -= sign * n
            g[1] += sign * n
            flat.append([sp.sinc(u) / r, sign * n])
            changed = True
            break
    if not changed:
        return m
    return sp.Mul(*[b**e for b, e in flat])


def removable(expr):
    """``expr`` with its removable singularities at 0 written smoothly (sin x/x as sinc x, x/sin x
    as 1/sinc x, (1 - cos x)/x^2 as sinc(x/2)^2/2), so the origin can be substituted."""
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(removable)
    expr = sp.sympify(expr)
    if not expr.has(sp.sin, sp.cos):
        return expr
    return expr.replace(lambda e: e.is_Mul, _smooth_mul)


def at_point(expr, at: Mapping):
    """``expr`` at ``at``; where plain substitution is undefined (0/0), the limit, one symbol
    at a time (the expression is analytic there once removable singularities are smoothed)."""
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(lambda e: at_point(e, at))
    return _value_at(sp.sympify(expr), at)


def jacobian_at(f: sp.Matrix, state: Sequence[sp.Symbol], at: Mapping) -> sp.Matrix:
    """``at_point(f.jacobian(state), at)``, remembered per process (a loop's Jacobian at its
    equilibrium serves the linearization, the truth of its Hurwitz conditions and its
    boundaries).

    At the origin of the state (every state variable exactly 0) of a loop without floats,
    the entry df_i/dx_j is differentiated from f_i with the other state variables already
    0: every term that holds one of them vanishes before the product rule runs, and what
    is left is the same exact expression of the parameters (SymPy's sums and products are
    canonical; checked equal to the whole Jacobian's on every loop of the paper's claims and
    in ``tests/test_stability.py``), which :func:`at_point` then takes as before. Of f_i on
    the axis, only the terms whose derivative can be nonzero there are differentiated
    (:func:`_flat_at_zero`). An entry undefined there (0/0) is taken from the whole
    derivative, as before. Floats stay on the whole derivative: their sums are rounded in
    the order they are added."""
    f = sp.Matrix(f)
    return sp.Matrix(_jacobian_remembered(f.shape, tuple(f), tuple(state), tuple(at.items())))


@lru_cache(maxsize=1024)  # the mutation run checks thousands of loops in one process
def _jacobian_remembered(shape, entries, state, at) -> sp.ImmutableMatrix:
    f = sp.Matrix(*shape, entries)
    return sp.ImmutableMatrix(_jacobian_at(f, list(state), dict(at)))


def _jacobian_at(f: sp.Matrix, state: list[sp.Symbol], at: Mapping) -> sp.Matrix:
    origin = set(at) == set(state) and all(sp.sympify(v) is sp.S.Zero for v in at.values())
    if not origin or any(e.has(sp.Float) for e in f):
        return at_point(s.jacobian(f, state), at)

    def entry(fi: sp.Expr, xj: sp.Symbol) -> sp.Expr:
        on_axis = fi.xreplace({xk: sp.S.Zero for xk in state if xk != xj})
        if on_axis.has(sp.nan, sp.zoo):  # 0/0 off the axis (d nan/dx is 0: not a value)
            return at_point(sp.diff(fi, xj), at)
        kept = [t for t in sp.Add.make_args(on_axis) if t.has(xj) and not _flat_at_zero(t, xj)]
        val = simplified_value(substituted(s.diff(sp.Add(*kept), xj), at))
        if val.has(sp.nan, sp.zoo):
            return at_point(sp.diff(fi, xj), at)
        return val

    return sp.Matrix(len(f), len(state), lambda i, j: entry(f[i], state[j]))


def _flat_at_zero(term: sp.Expr, x: sp.Symbol) -> bool:
    """Is d(term)/dx exactly 0 at x = 0 by its form: a product whose factors in x are all
    x**k or sin(x)**k (k a positive integer), of total order at least 2, the other factors
    free of x? Each product of the rule then keeps a factor x or sin(x), which is 0 at 0,
    times factors finite there (cos x and the rest), so that term of the derivative is 0
    at x = 0 as SymPy writes it, and so is any term of the whole derivative it merges
    with (they share its factors in x): leaving it out leaves the value there as it was."""
    order = 0
    for factor in sp.Mul.make_args(term):
        if not factor.has(x):
            continue
        base, k = factor.as_base_exp()
        if not (k.is_Integer and k > 0):
            return False
        if base == x or (isinstance(base, sp.sin) and base.args[0] == x):
            order += int(k)
        else:
            return False
    return order >= 2


# --------------------------------------------------------------------------------------
# Equilibria
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Equilibrium:
    """x* with f(x*) = 0 on the branch through the origin."""

    state: sp.Matrix
    point: sp.Matrix  # x*, column of the same size as state
    existence: list[sp.Basic]  # relationals under which x* is real and defined
    nonzero: list[sp.Expr]  # state-free factors divided out while solving (assumed != 0)
    residual: float  # max |f(x*)| at the seeded admissible points
    points_checked: int
    #: (variable, solution) in the order solved, each in the variables solved after it
    order: tuple = ()

    @property
    def subs(self) -> dict[sp.Symbol, sp.Expr]:
        return dict(zip(self.state, self.point, strict=True))

    @property
    def at_origin(self) -> bool:
        """True if x* = 0 identically."""
        return all(provably_zero(xi) for xi in self.point)


def _core(expr: sp.Expr, state: Sequence[sp.Symbol]) -> tuple[sp.Expr, list[sp.Expr]]:
    """Numerator of expr with the state-free factors divided out (returned separately).
    Remembered per process (LaSalle's restriction sorts its pending equations by the degree
    of their cores, then takes the core of the one it solves, on every boundary)."""
    core, dropped = _core_once(sp.sympify(expr), tuple(state))
    return core, list(dropped)


@lru_cache(maxsize=1024)  # keyed by the expression and the state themselves
def _core_once(expr: sp.Expr, state: tuple) -> tuple[sp.Expr, tuple]:
    core, dropped = _core_of(expr, state)
    return core, tuple(dropped)


def _core_of(expr: sp.Expr, state: Sequence[sp.Symbol]) -> tuple[sp.Expr, list[sp.Expr]]:
    num = sp.numer(sp.together(sp.expand(expr)))
    try:
        coeff, factors = sp.factor_list(num)
    except sp.PolificationFailed:
        return (sp.Integer(0), []) if simplify_once(num) == 0 else (num, [])
    keep, dropped = [], [] if coeff in (1, -1) else [coeff]
    for base, mult in factors:
        (keep if base.has(*state) else dropped).append(base**mult if base.has(*state) else base)
    return sp.Mul(*keep), dropped


def _degree(expr: sp.Expr, var: sp.Symbol) -> float:
    try:
        return sp.Poly(expr, var).degree()
    except sp.PolynomialError:
        return math.inf


def _vanishes(expr: sp.Expr, seed: int, tag: str, domains: Mapping | None, conds=()) -> bool:
    """expr == 0, symbolically or at seeded admissible points (|.| < 1e-9 at all of them)."""
    expr = sp.sympify(expr)
    if expr == 0 or provably_zero(expr):
        return True
    if expr.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
        return False
    pts = admissible_points([expr], seed, tag, 12, domains=domains, conditions=conds)
    vals = evaluate([expr], pts)
    return bool(np.all(np.isfinite(vals)) and np.abs(vals).max() < 1e-9)


def simplified_value(expr: sp.Expr) -> sp.Expr:
    """``simplify(expr)`` (:func:`derive.algebra.trigpoly.simplify_once`), with an identically zero
    rational function (symbols, rationals, + - * / and integer powers) answered 0 at once by
    the polynomial arithmetic of :func:`derive.algebra.trigpoly.zero_by_trig_polynomials`: that is
    simplify's own answer (its ``cancel`` step reaches 0, and no form is shorter), at a
    fraction of its cost (the Jacobian of the (e, z) loop at 0 has many such entries)."""
    if is_rational_function(expr) and zero_by_trig_polynomials(expr):
        return sp.S.Zero
    return simplify_once(expr)


def _value_at(expr: sp.Expr, at: Mapping) -> sp.Expr:
    """expr at ``at``; where plain substitution is undefined (0/0 at a removable singularity),
    at numbers the value in 60 digits (:func:`_numeric_value`), else symbol by symbol
    (:func:`_value_by_steps`: the series' constant term, a limit only where that fails).
    No value depends on ``sp.limit`` succeeding (it has no leading term of ``sinc``, the
    smooth form of sin x/x that :func:`removable` writes, and leaves some limits unevaluated).

    Remembered per process, keyed by the expression and by ``at`` in its order, each value
    with its type and precision (Float equality ignores the precision, and a Float is not
    an Integer): f(0) and J(0) of one loop are asked for by its origin check, its branches,
    its equilibrium and its boundaries. A ValueError is raised again each time."""
    try:
        key = (expr, tuple((k, type(v), v, getattr(v, "_prec", None)) for k, v in at.items()))
        hash(key)
    except TypeError:  # an unhashable value: not remembered
        return _value_of(expr, at)
    val = _VALUES.get(key)
    if val is None:
        val = _VALUES[key] = _value_of(expr, at)
        if len(_VALUES) > _VALUES_MAX:  # the mutation run checks thousands of loops
            _VALUES.pop(next(iter(_VALUES)))
    return val


#: :func:`_value_at`'s values, oldest first (at most :data:`_VALUES_MAX`)
_VALUES: dict = {}
_VALUES_MAX = 8192


def _value_of(expr: sp.Expr, at: Mapping) -> sp.Expr:
    val = simplified_value(substituted(expr, at))
    if not val.has(sp.nan, sp.zoo):
        return val
    numeric = _numeric_value(expr, at)  # at numbers: no limit (slow on long float forms)
    if numeric is not None:
        return numeric
    return _value_by_steps(expr, at)


def _value_by_steps(expr: sp.Expr, at: Mapping) -> sp.Expr:
    """expr at ``at`` without ``sinc`` (sin u/u): first every symbol whose substitution is
    defined, then each remaining one by the constant term of the series there (a limit only
    if the series stops or keeps the symbol). Raises ValueError if that gives no value."""
    val = expr.replace(sp.sinc, lambda u: sp.sin(u) / u)
    pending = dict(at)
    try:
        while pending:
            for t, v in list(pending.items()):
                step = substituted(val, {t: v})
                if not step.has(sp.nan, sp.zoo):
                    val = step
                    del pending[t]
            if not pending:
                break
            t, v = next(iter(pending.items()))
            try:
                step = sp.series(val, t, v, 1).removeO()
            except (NotImplementedError, ValueError, TypeError, AttributeError):
                step = None
            if step is None or step.has(t, sp.Order, sp.nan, sp.zoo):
                step = sp.limit(val, t, v)
            val = step
            del pending[t]
        val = simplify_once(val)
        if not val.has(sp.Limit, sp.nan, sp.zoo):
            return val
    except (NotImplementedError, ValueError, TypeError, AttributeError, RecursionError):
        pass
    raise ValueError(f"no value of {str(expr)[:60]} at {dict(at)}")


def _numeric_value(expr: sp.Expr, at: Mapping) -> sp.Expr | None:
    """At numbers (every free symbol in ``at``): the mean of expr at ``at`` +- h (h = 1e-20,
    60 digits), the value of a removable singularity to far below the tolerances that read
    it, if both sides are finite and agree; else None."""
    free = expr.free_symbols
    if not free <= set(at) or not all(sp.sympify(v).is_number for v in at.values()):
        return None
    import mpmath

    keys = sorted(free, key=str)
    fn = sp.lambdify(
        keys, expr.replace(sp.sinc, lambda u: sp.sin(u) / u), "mpmath", docstring_limit=0
    )
    sides = []
    with mpmath.workdps(60):
        h = mpmath.mpf("1e-20")
        for sign in (1, -1):
            try:
                x = fn(*[mpmath.mpf(str(at[t])) + sign * h / (k + 1) for k, t in enumerate(keys)])
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                return None
            if not mpmath.isfinite(x):
                return None
            sides.append(mpmath.mpmathify(x))
        mean = (sides[0] + sides[1]) / 2
        if abs(sides[0] - sides[1]) >= mpmath.mpf("1e-15") * (1 + abs(mean)):
            return None
        if abs(mpmath.im(mean)) > mpmath.mpf("1e-30") * (1 + abs(mean)):
            return sp.Float(str(mpmath.re(mean)), 30) + sp.I * sp.Float(str(mpmath.im(mean)), 30)
        return sp.Float(str(mpmath.re(mean)), 30)


def solve_on_branch(
    eq: sp.Expr,
    var: sp.Symbol,
    through: Mapping[sp.Symbol, sp.Expr],
    target: sp.Expr,
    *,
    seed: int,
    tag: str,
    domains: Mapping | None = None,
) -> sp.Expr | None:
    """The solution var = h(...) of eq = 0 with h(through) = target, or None.

    ``through`` fixes the other variables (and offsets) at the point the branch must pass."""
    sols = _solutions(eq, var)
    if sols is None:
        return None
    for sol in sols:
        if sol.has(sp.I):
            continue
        try:
            value = _value_at(sol, through)
        except ValueError:  # no value on the branch point: not this branch
            continue
        if _vanishes(value - target, seed, tag, domains):
            return sol
    return None


@lru_cache(maxsize=256)
def _solutions(eq: sp.Expr, var: sp.Symbol) -> tuple[sp.Expr, ...] | None:
    """``sp.solve(eq, var)``, remembered per process (LaSalle solves sin(phi~) = 0 on every
    boundary of every loop), or None where SymPy cannot solve it. The equations
    :func:`derive.algebra.solving.principal_zeros` knows take its list, ``sp.solve``'s own,
    without ``sp.solve`` (nor the import of ``sympy.physics.units`` it makes)."""
    known = principal_zeros(eq, var)
    if known is not None:
        return tuple(known)
    try:
        return tuple(sp.solve(eq, var))
    except (NotImplementedError, ValueError):
        return None


def existence_conditions(exprs: Iterable[sp.Expr]) -> list[sp.Basic]:
    """Where the expressions are real and defined: |asin/acos argument| <= 1, sqrt argument
    >= 0, log argument > 0, denominators != 0."""
    out: list[sp.Basic] = []
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if isinstance(node, (sp.asin, sp.acos)):
                out.append(sp.Abs(node.args[0]) <= 1)
            elif isinstance(node, sp.Pow) and node.exp.is_Rational and not node.exp.is_integer:
                out.append(node.base >= 0)
            elif isinstance(node, sp.log):
                out.append(node.args[0] > 0)
        den = sp.denom(sp.together(e))
        if den.free_symbols:
            out.append(sp.Ne(den, 0))
    uniq: list[sp.Basic] = []
    for c in out:
        if c is not sp.true and c not in uniq:
            uniq.append(c)
    return uniq


def equilibrium(
    f: sp.Matrix,
    state: sp.Matrix,
    *,
    offsets: Sequence[sp.Symbol] = (s.d,),
    seed: int,
    tag: str,
    domains: Mapping | None = None,
) -> Equilibrium:
    """Solve f(x*) = 0 for the branch through the origin, one equation and one variable at a
    time: each solution must tend to 0 when the remaining state and the ``offsets`` do.

    Prefers the variable of lowest polynomial degree. Raises ValueError if f(0) != 0 at
    offsets = 0 (no branch through the origin) or if an equation cannot be solved."""
    state_l = list(state)
    zero0 = {**{xi: 0 for xi in state_l}, **{o: 0 for o in offsets}}
    if not all(_vanishes(_value_at(fi, zero0), seed, tag + ".f0", domains) for fi in f):
        raise ValueError("the origin is not an equilibrium when the offsets vanish")
    solved: dict[sp.Symbol, sp.Expr] = {}
    order: list[tuple[sp.Symbol, sp.Expr]] = []
    nonzero: list[sp.Expr] = []
    free = list(state_l)
    at0 = at_point(f, {xi: 0 for xi in state_l})
    if all(provably_zero(r) for r in at0):  # the origin itself, whatever the offsets
        solved, free = {xi: sp.Integer(0) for xi in state_l}, []
    for _ in range(len(state_l) if free else 0):
        eqs = []
        for fi in f:
            g, dropped = _core(fi.subs(solved), state_l)
            if g.has(*free):
                eqs.append((g, dropped))
        if not eqs:
            break
        options = sorted(
            (_degree(g, v), len(g.free_symbols & set(free)), i, str(v), v)
            for i, (g, _) in enumerate(eqs)
            for v in free
            if g.has(v)
        )
        for *_, i, _name, v in options:
            through = {**{xi: 0 for xi in free if xi != v}, **{o: 0 for o in offsets}}
            sol = solve_on_branch(eqs[i][0], v, through, 0, seed=seed, tag=tag, domains=domains)
            if sol is not None:
                break
        else:
            raise ValueError(f"no equation of {[g for g, _ in eqs]} solved on the branch")
        nonzero += [t for t in eqs[i][1] if t not in nonzero]
        solved = {k: simplify_once(e.subs(v, sol)) for k, e in solved.items()}
        solved[v] = simplify_once(sol)
        order.append((v, solved[v]))
        free.remove(v)
    point = sp.Matrix([solved.get(xi, xi) for xi in state_l])
    if point.free_symbols & set(free):
        raise ValueError(f"a continuum of equilibria in {free}")
    exist = existence_conditions(list(point))
    residual, n = equilibrium_residual(f, state, point, exist, seed, tag, domains)
    return Equilibrium(state, point, exist, nonzero, residual, n, tuple(order))


def equilibrium_at(
    f: sp.Matrix,
    eq: Equilibrium,
    values: Mapping[sp.Symbol, sp.Expr],
    *,
    seed: int,
    tag: str,
    domains: Mapping | None = None,
) -> tuple[sp.Matrix, Equilibrium]:
    """The loop and its equilibrium branch at some parameter values (e.g. a numeric point, or a
    boundary such as omega_r = 0): x* is substituted, not re-solved, so the branch is kept.

    Raises ValueError if an existence condition of x* fails at the values."""
    fv = substituted(f, values)
    exist = []
    for c in eq.existence:
        cv = substituted(c, values)
        if cv is sp.false:
            raise ValueError(f"the equilibrium does not exist: {c} fails")
        if cv is not sp.true:
            exist.append(cv)
    point = eq.point.subs(values).applyfunc(simplify_once)
    residual, n = equilibrium_residual(fv, eq.state, point, exist, seed, tag, domains)
    nonzero = [substituted(t, values) for t in eq.nonzero]
    order = tuple((v, h.subs(values)) for v, h in eq.order)
    return fv, Equilibrium(eq.state, point, exist, nonzero, residual, n, order)


def equilibrium_residual(
    f: sp.Matrix, state: sp.Matrix, point: sp.Matrix, conditions, seed: int, tag: str, domains
) -> tuple[float, int]:
    """max |f(x*)| at seeded admissible points where x* exists (numeric second opinion)."""
    res = list(substituted(f, dict(zip(state, point, strict=True))))
    pts = admissible_points(
        [*res, *point], seed, tag + ".residual", domains=domains, conditions=conditions
    )
    vals = evaluate(res, pts)
    return float(np.abs(vals).max()) if vals.size else math.nan, _n_points(pts)


def origin_residual(closed_loop: sp.Matrix, state: sp.Matrix) -> sp.Matrix:
    """f(0): nonzero entries mean the origin of the error is not an equilibrium."""
    zero = {xi: sp.S.Zero for xi in state}
    return sp.Matrix(closed_loop).applyfunc(lambda e: _value_at(e, zero))


# --------------------------------------------------------------------------------------
# Linearization at the equilibrium
# --------------------------------------------------------------------------------------
def hurwitz_conditions(poly: sp.Poly) -> list[sp.Expr]:
    """Routh-Hurwitz conditions (each expression > 0) of a monic polynomial.

    Degree 1: [a_1]; 2: [a_1, a_2]; 3: [a_1, a_3, a_1 a_2 - a_3]; higher: the Hurwitz
    determinants Delta_1 .. Delta_(n-1) and a_n (Delta_n = a_n Delta_(n-1)), where
    p = lambda^n + a_1 lambda^(n-1) + ... + a_n. Remembered per process (a Poly is
    immutable; the blocks of one loop on its branches and boundaries share polynomials)."""
    return list(_hurwitz_once(poly))


@lru_cache(maxsize=1024)
def _hurwitz_once(poly: sp.Poly) -> tuple[sp.Expr, ...]:
    return tuple(_hurwitz_of(poly))


def _hurwitz_of(poly: sp.Poly) -> list[sp.Expr]:
    n = poly.degree()
    a = [sp.expand(poly.coeff_monomial(poly.gen ** (n - i))) for i in range(n + 1)]
    if n == 1:
        return [factor_once(a[1])]
    if n == 2:
        return [factor_once(a[1]), factor_once(a[2])]
    if n == 3:
        return [factor_once(a[1]), factor_once(a[3]), factor_once(sp.expand(a[1] * a[2] - a[3]))]

    def coef(k: int) -> sp.Expr:
        return a[k] if 0 <= k <= n else sp.Integer(0)

    H = sp.Matrix(n, n, lambda i, j: coef(2 * (j + 1) - (i + 1)))
    deltas = [factor_once(sp.expand(H[:k, :k].det(method="berkowitz"))) for k in range(1, n)]
    return [*deltas, factor_once(a[n])]


def cascade_blocks(J: sp.Matrix, state: Sequence[sp.Symbol]) -> list[list[sp.Symbol]]:
    """Strongly connected components of x_i' <- x_j (J_ij != 0), upstream blocks first.

    Ordering the state by these blocks makes J block-triangular: a block is driven only by
    the blocks before it (a cascade), so the spectrum is the union of the blocks' spectra."""
    n = len(state)
    dep = [[j for j in range(n) if j != i and not provably_zero(J[i, j])] for i in range(n)]
    reach = [set(row) for row in dep]
    for _ in range(n):
        for i in range(n):
            reach[i] |= set().union(*[reach[j] for j in reach[i]]) if reach[i] else set()
    comps: list[list[int]] = []
    seen: set[int] = set()
    for i in range(n):
        if i not in seen:
            comp = [j for j in range(n) if j == i or (j in reach[i] and i in reach[j])]
            seen |= set(comp)
            comps.append(comp)
    # upstream first: a block that depends on fewer others comes earlier
    comps.sort(key=lambda c: len(reach[c[0]] - set(c)))
    return [[state[j] for j in c] for c in comps]


@dataclass(frozen=True)
class LinearizationAt:
    """Jacobian at the equilibrium x*, its cascade blocks and Routh-Hurwitz conditions.

    The factored characteristic polynomials, which no verdict or note reads, are factored
    when first read (the numeric opinion is not deferred: where the loop is not real or
    finite near x*, its numbers raise, and the claim reads the loop singular)."""

    jacobian: sp.Matrix
    blocks: list[list[sp.Symbol]]  # cascade blocks, upstream first
    #: each block's characteristic polynomial in lambda (sp.Poly), as computed
    polys: list[sp.Poly]
    conditions: list[sp.Expr]  # each > 0 for a Hurwitz Jacobian
    open_conditions: list[sp.Expr]  # those not shown positive (under x*'s existence)
    numeric: dict = field(default_factory=dict)  # second opinion, see numeric_opinion
    #: the same in sin/cos of the last-solved angle x* (see compact_form), or {}
    compact: dict = field(default_factory=dict)

    @property
    def block_triangular(self) -> bool:
        return len(self.blocks) > 1

    @cached_property
    def block_charpolys(self) -> list[sp.Expr]:
        """In lambda, one per block, factored."""
        return [factor_once(p.as_expr()) for p in self.polys]

    @cached_property
    def charpoly(self) -> sp.Expr:
        """The product of the blocks' polynomials."""
        return sp.Mul(*self.block_charpolys)


def provably_positive(expr: sp.Expr, domains: Mapping | None = None) -> bool:
    """True if SymPy shows expr > 0, with every symbol whose domain is positive read as
    positive (e.g. v_r) and every sqrt(.) read as a positive quantity (the strict existence
    condition of the equilibrium, e.g. cos(phi~*) = sqrt(1 - sin^2) > 0). Remembered per
    process (the claims about one loop ask it of the same Hurwitz conditions)."""
    return _provably_positive(
        expr, None if domains is None else tuple(sorted(domains.items(), key=str))
    )


@lru_cache(maxsize=1024)
def _provably_positive(expr: sp.Expr, domain_items: tuple | None) -> bool:
    domains = None if domain_items is None else dict(domain_items)
    expr = factor_once(expr)
    if expr.is_positive:
        return True
    pos = {
        t: sp.Dummy(t.name, positive=True) for t in expr.free_symbols if domain(t, domains)[0] > 0
    }
    roots = {p for p in expr.atoms(sp.Pow) if p.exp == sp.Rational(1, 2)}
    dummies = {p: sp.Dummy(positive=True) for p in roots}
    return bool(factor_once(expr.xreplace(dummies).xreplace(pos)).is_positive)


#: A block whose characteristic polynomial has degree >= 4 and more operations than this in
#: its coefficients gets no symbolic Hurwitz determinants: those of a dense 5 x 5 (e, z)
#: block (a dynamic law whose z is driven by e) run to tens of thousands of operations and
#: take minutes, and no condition of that size could be stated. The loop is then decided
#: from its eigenvalues at seeded points (:func:`sampled_spectrum`).
HURWITZ_OPS = 150


class HurwitzTooLarge(ValueError):
    """The Hurwitz conditions of a block are too large to derive (see :data:`HURWITZ_OPS`)."""

    def __init__(self, block: Sequence[sp.Symbol], degree: int, ops: int):
        self.block, self.degree, self.ops = list(block), degree, ops
        names = ", ".join(t.name for t in block)
        super().__init__(
            f"the Hurwitz conditions of the block ({names}) are not derived: its characteristic "
            f"polynomial of degree {degree} has {ops} operations in its coefficients"
        )


def sampled_spectrum(
    f: sp.Matrix, state: sp.Matrix, seed: int, tag: str, *, domains: Mapping | None = None
) -> tuple[int, dict | None]:
    """The Jacobian at x = 0 (f(0) = 0) at seeded admissible points: (points, the first point
    with an eigenvalue Re > 0 as {"point", "eigenvalue": [re, im]}, or None)."""
    J = jacobian_at(f, list(state), dict.fromkeys(state, 0))
    pts = admissible_points([*J], seed, tag + ".spectrum", 64, domains=domains)
    m = _n_points(pts)
    Js = evaluate(list(J), pts)
    n = len(state)
    for i in range(m):
        ev = np.linalg.eigvals(Js[:, i].reshape(n, n))
        k = int(np.argmax(ev.real))
        if ev[k].real > 1e-6 * (1 + np.abs(ev).max()):
            point = named(point_at(pts, i))
            return m, {"point": point, "eigenvalue": [float(ev[k].real), float(ev[k].imag)]}
    return m, None


def linearize_at(
    f: sp.Matrix,
    state: sp.Matrix,
    eq: Equilibrium,
    seed: int,
    tag: str,
    *,
    domains: Mapping | None = None,
) -> LinearizationAt:
    """Jacobian of f at x* (cos(asin u) = sqrt(1 - u^2) on the branch through 0), its cascade
    blocks, characteristic polynomials (factored when read) and Hurwitz conditions, with a
    numeric opinion."""
    J = jacobian_at(f, state, eq.subs)
    blocks = cascade_blocks(J, list(state))
    index = {xi: i for i, xi in enumerate(state)}
    polys, conds = [], []
    for b in blocks:
        ids = [index[xi] for xi in b]
        Jb = J.extract(ids, ids)
        p = sp.Poly(sp.expand(Jb.charpoly(lam).as_expr()), lam)
        ops = sum(sp.count_ops(c) for c in p.all_coeffs())
        if p.degree() >= 4 and ops > HURWITZ_OPS:
            raise HurwitzTooLarge(b, p.degree(), ops)
        polys.append(p)
        conds += [c for c in hurwitz_conditions(p) if c != 1]
    open_ = [c for c in conds if not provably_positive(c, domains)]
    lin = LinearizationAt(J, blocks, polys, conds, open_)
    opinion = numeric_opinion(f, state, eq, lin, seed, tag, domains=domains)
    compact = compact_form(f, state, eq, blocks)
    return LinearizationAt(J, blocks, polys, conds, open_, opinion, compact)


def compact_form(f: sp.Matrix, state: sp.Matrix, eq: Equilibrium, blocks) -> dict:
    """Jacobian and Hurwitz conditions written with S = sin(x*), C = cos(x*) of the angle
    solved last (when its x* is an asin or acos), the other coordinates of x* expressed by S.

    Returns {} when there is no such angle; else 'S', 'C' (symbols), 'values' {S: ..., C: ...}
    (on the branch through 0, C = sqrt(1 - S^2) > 0 for an asin), 'jacobian', 'conditions'."""
    if not eq.order:
        return {}
    last, value = eq.order[-1]
    if not value.has(sp.asin, sp.acos):
        return {}
    S, C = sp.Symbol(f"sin_{last.name}_star", real=True), sp.Symbol(f"cos_{last.name}_star")
    back: dict[sp.Symbol, sp.Expr] = {}
    for v, h in reversed(eq.order[:-1]):
        back[v] = h.subs(back)
    J = f.jacobian(state).subs(back)
    J = J.subs({sp.sin(last): S, sp.cos(last): C}).applyfunc(simplify_once)
    if J.has(last):
        return {}
    index = {xi: i for i, xi in enumerate(state)}
    conds = []
    for b in blocks:
        ids = [index[xi] for xi in b]
        p = sp.Poly(sp.expand(J.extract(ids, ids).charpoly(lam).as_expr()), lam)
        conds += [c for c in hurwitz_conditions(p) if c != 1]
    values = {S: simplify_once(sp.sin(value)), C: simplify_once(sp.cos(value))}
    return {"S": S, "C": C, "values": values, "jacobian": J, "conditions": conds}


def across_zeros(fn, eta: float = 1e-7):
    """fn(x), or where that is not finite (0/0 at a removable singularity such as
    (cos u - sin u/u)/u at u = 0), the mean of fn at x +- eta in x's zero coordinates."""

    def g(x, *args):
        with np.errstate(all="ignore"):
            y = np.asarray(fn(x, *args), float)
            if np.all(np.isfinite(y)):
                return y
            x = np.asarray(x, float)
            dx = np.where(x == 0, eta, 0.0)
            return (np.asarray(fn(x + dx, *args), float) + np.asarray(fn(x - dx, *args), float)) / 2

    return g


def fd_jacobian(fn, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of a numeric map fn(x) at x."""
    cols = []
    for j in range(len(x)):
        dx = np.zeros(len(x))
        dx[j] = h
        cols.append((np.asarray(fn(x + dx), float) - np.asarray(fn(x - dx), float)) / (2 * h))
    return np.array(cols).T


def numeric_opinion(
    f: sp.Matrix,
    state: sp.Matrix,
    eq: Equilibrium,
    lin: LinearizationAt,
    seed: int,
    tag: str,
    *,
    domains: Mapping | None = None,
    n: int = 16,
) -> dict:
    """At seeded admissible points: |f(x*)|, the finite-difference Jacobian's eigenvalues vs
    the symbolic Jacobian's, and 'all Re < 0' vs 'all Hurwitz conditions > 0'."""
    pts = admissible_points(
        [*f, *eq.point, *lin.conditions],
        seed,
        tag + ".numeric",
        n,
        domains=domains,
        conditions=eq.existence,
        exclude=list(state),
    )
    m = _n_points(pts)
    syms = sorted(pts, key=lambda t: t.name)
    fn = across_zeros(lambdified([list(state), *syms], list(f)))
    xs = evaluate(list(eq.point), pts)
    Js = evaluate(list(lin.jacobian), pts)
    margins = evaluate(lin.conditions, pts).min(axis=0) if lin.conditions else np.ones(m)
    agree, eig_diff, residual = True, 0.0, 0.0
    for i in range(m):
        pv = [pts[t][i] for t in syms]
        x = xs[:, i]
        residual = max(residual, float(np.abs(fn(x, *pv)).max()))
        J_fd = fd_jacobian(lambda y, pv=pv: fn(y, *pv), x)
        ev_fd = np.sort_complex(np.linalg.eigvals(J_fd))
        ev = np.sort_complex(np.linalg.eigvals(Js[:, i].reshape(J_fd.shape)))
        eig_diff = max(eig_diff, float(np.abs(ev_fd - ev).max()))
        stable = bool(np.all(ev_fd.real < -1e-6))
        if abs(margins[i]) > 1e-6 and stable != (margins[i] > 0):
            agree = False
    return {
        "points": m,
        "residual_max": residual,
        "eigenvalue_diff_max": eig_diff,
        "hurwitz_agrees": agree,
    }


def eigenvalues(J: sp.Matrix, values: Mapping) -> np.ndarray:
    """Eigenvalues of a Jacobian at numeric values of its symbols."""
    return np.linalg.eigvals(np.array(substituted(J, values).evalf(), dtype=complex))


def slowest_mode(J: sp.Matrix, values: Mapping) -> float:
    """Largest real part of the eigenvalues of a Jacobian at numeric values (1/s)."""
    return float(eigenvalues(J, values).real.max())


# --------------------------------------------------------------------------------------
# LaSalle on the boundary
# --------------------------------------------------------------------------------------
def nonpositive_terms(Wdot: sp.Expr) -> list[sp.Expr]:
    """W' split into terms each <= 0 (then W' = 0 iff every term is 0), else [W']."""
    terms = sp.Add.make_args(sp.expand(Wdot))
    if len(terms) > 1 and all((-t).is_nonnegative for t in terms):
        return list(terms)
    return [Wdot]


@lru_cache(maxsize=256)  # W of one loop on each of its boundaries and at values
def _hessian_once(W: sp.Expr, xs: tuple) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(sp.hessian(W, list(xs)))


def _hessian(W: sp.Expr, xs: tuple) -> sp.Matrix:
    """``sp.hessian(W, xs)``, remembered per process (a new mutable copy each call)."""
    return sp.Matrix(_hessian_once(W, xs))


def lasalle(
    f: sp.Matrix,
    state: sp.Matrix,
    eq: Equilibrium,
    W: sp.Expr,
    *,
    seed: int,
    tag: str,
    domains: Mapping | None = None,
    radius: float = 0.3,
) -> dict:
    """LaSalle's invariance principle, mechanically, near x*.

    Checks W(x*) = 0, grad W(x*) = 0, Hessian of W at x* positive definite and W' <= 0 at
    seeded points near x*; then restricts {W' = 0} successively: each equation is solved for
    one free variable on the branch through x*, and once all vanish, the flow is required to
    stay on the set (d/dt (x_i - h_i) = 0 for every fixed x_i = h_i). If only x* is left the
    equilibrium is asymptotically stable. Returns a dict with 'status' ('asymptotic' or
    'undecided'), 'Wdot', 'steps' [(variable, h)], 'free' variables left, 'reason'."""
    xs = list(state)
    at = eq.subs
    # expanded, even products of half angles in full angles (2 sin(x/2) cos(x/2) - sin x: 0)
    Wdot = full_angles(sum(s.diff(W, xi) * fi for xi, fi in zip(xs, f, strict=True)))
    out: dict = {"status": "undecided", "Wdot": Wdot, "steps": [], "free": xs, "reason": ""}
    hess = at_point(_hessian(W, tuple(xs)), at)
    checks = [at_point(W, at), *at_point(sp.Matrix([W]).jacobian(xs), at)]
    if not all(_vanishes(c, seed, tag + ".W0", domains, eq.existence) for c in checks):
        out["reason"] = "W or grad W nonzero at the equilibrium"
        return out
    bad = _near_violation(hess, Wdot, state, eq, seed, tag, domains, radius)
    if bad:
        out["reason"] = bad["what"]
        out["counterexample"] = bad["point"]
        return out
    try:
        with inner_limit(LASALLE_CPU):
            return _restrict_to_invariant_set(out, f, xs, at, eq, Wdot, seed, tag, domains)
    except TimeLimit:  # a reason, not a time-out of the whole check
        out["reason"] = (
            f"the restriction of {{W' = 0}} not finished within {LASALLE_CPU:g} s of CPU"
        )
        return out


def _restrict_to_invariant_set(out, f, xs, at, eq, Wdot, seed, tag, domains) -> dict:
    """LaSalle's restriction: fix one variable at a time from W' = 0 and the flow until none
    is free (the invariant point) or no step solves; ``out`` filled and returned."""
    fixed: dict[sp.Symbol, sp.Expr] = {}
    free = list(xs)
    pending = nonpositive_terms(Wdot)
    for _ in range(4 * len(xs) + 4):
        pending = [
            c
            for c in (simplify_once(p.subs(fixed)) for p in pending)
            if not _vanishes(c, seed, tag + ".c", domains, eq.existence)
        ]
        if not pending:
            pending = [
                simplify_once(
                    f[xs.index(v)].subs(fixed)
                    - sum(sp.diff(h, xj) * f[xs.index(xj)].subs(fixed) for xj in free)
                )
                for v, h in fixed.items()
            ]
            pending = [
                c for c in pending if not _vanishes(c, seed, tag + ".c", domains, eq.existence)
            ]
            if not pending:
                break
        if not free:
            break
        step = _restrict(pending, free, at, seed, tag, domains, xs)
        if step is None:
            out.update(free=free, reason=f"cannot solve {pending} on the branch through x*")
            return out
        v, h = step
        fixed = {k: simplify_once(e.subs(v, h)) for k, e in fixed.items()}
        fixed[v] = h
        free.remove(v)
        out["steps"].append((v, h))
    out["free"] = free
    if free:
        out["reason"] = f"{{W' = 0}} holds an invariant set with {free} free"
        return out
    if not all(_vanishes(fixed[xi] - at[xi], seed, tag + ".x", domains, eq.existence) for xi in xs):
        out["reason"] = "the invariant point is not the equilibrium"
        return out
    out["status"] = "asymptotic"
    return out


def _restrict(pending, free, at, seed, tag, domains, xs):
    """One (variable, h) solving one pending equation on the branch through x*."""
    options = sorted(
        (_degree(_core(c, xs)[0], v), str(v), i, v)
        for i, c in enumerate(pending)
        for v in free
        if c.has(v)
    )
    for _deg, _name, i, v in options:
        g = _core(pending[i], xs)[0]
        through = {xi: at[xi] for xi in free if xi != v}
        h = solve_on_branch(g, v, through, at[v], seed=seed, tag=tag, domains=domains)
        if h is not None:
            return v, simplify_once(h)
    return None


def _near_violation(hess, Wdot, state, eq, seed, tag, domains, radius) -> dict | None:
    """A seeded point where the Hessian of W at x* is not positive definite, or W' > 0 near x*."""
    pts = admissible_points(
        [*hess, Wdot, *eq.point],
        seed,
        tag + ".near",
        64,
        domains=domains,
        conditions=eq.existence,
        exclude=list(state),
    )
    m = _n_points(pts)
    H = evaluate(list(hess), pts)
    xstar = evaluate(list(eq.point), pts)
    rng = _rng(seed, tag + ".offsets")
    n = len(state)
    for i in range(m):
        if np.linalg.eigvalsh(H[:, i].reshape(n, n)).min() <= 0:
            return {"what": "Hessian of W at x* not positive definite", "point": point_at(pts, i)}
    dx = rng.uniform(-radius, radius, (m, n))
    near = {**pts, **{xi: xstar[j] + dx[:, j] for j, xi in enumerate(state)}}
    wd = evaluate([Wdot], near)[0]
    i = int(np.nanargmax(wd)) if m else 0
    if m and wd[i] > 1e-9:
        return {"what": "W' > 0 near x*", "point": point_at(near, i)}
    return None


# --------------------------------------------------------------------------------------
# The verdict
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """Local stability of x*, by region of the admissible parameters.

    status: 'exponential' (all Hurwitz conditions proven > 0), 'conditional' (exponential
    exactly where the conditions hold; unstable or boundary elsewhere), 'unstable' (no
    admissible point satisfies them, a counterexample exists), 'asymptotic' (eigenvalues on
    the imaginary axis for all admissible values, LaSalle decides), 'undecided'.

    ``surfaces`` are the conditions that change sign inside the admissible set: on the
    hypersurface where one vanishes, eigenvalues cross the imaginary axis (a Hopf or fold
    point); what decides stability there is a centre-manifold reduction, not attempted."""

    status: str
    exponential: dict  # conditions (> 0), proven, witness point where all hold (or None)
    unstable: dict | None  # point, eigenvalue [re, im] with re > 0, violated condition
    boundary: list[dict]  # per zero set: at, eigenvalues, status, lasalle result
    numeric: dict
    surfaces: list[dict] = field(default_factory=list)  # condition, positive/negative point


def _zero_sets(
    cond: sp.Expr, seed: int, tag: str, domains: Mapping | None, conditions=()
) -> list[dict]:
    """Admissible substitutions that zero cond: one or two symbols whose domain holds 0
    (e.g. omega_r, or d >= 0) set to 0, smallest sets first."""
    cands = sorted(
        (t for t in cond.free_symbols if domain(t, domains)[0] <= 0 <= domain(t, domains)[1]),
        key=lambda u: u.name,
    )
    sets = [[t] for t in cands] + [[t, u] for i, t in enumerate(cands) for u in cands[i + 1 :]]
    out: list[dict] = []
    for ts in sets:
        z = {t: sp.Integer(0) for t in ts}
        if any(set(prev) <= set(z) for prev in out):
            continue
        rest = [c for c in conditions if c.subs(z) not in (sp.true, sp.false)]
        if _vanishes(cond.subs(z), seed, tag + str(ts), domains, [c.subs(z) for c in rest]):
            out.append(z)
    return out


def verdict(
    f: sp.Matrix,
    state: sp.Matrix,
    eq: Equilibrium,
    lin: LinearizationAt,
    *,
    W: sp.Expr | None = None,
    seed: int,
    tag: str,
    domains: Mapping | None = None,
) -> Verdict:
    """Exponential stability, instability and the boundary of x*, reported separately.

    On the boundary (a Hurwitz quantity zero at admissible values: eigenvalues on the
    imaginary axis) the loop and x* are taken at those values and, if W is given, LaSalle is
    tried (:func:`lasalle`); otherwise that boundary reads 'undecided'."""
    conds = lin.conditions
    identically_zero = [c for c in conds if provably_zero(c)]
    proven = not lin.open_conditions
    pts = admissible_points(
        [*f, *eq.point, *conds],
        seed,
        tag + ".verdict",
        64,
        domains=domains,
        conditions=eq.existence,
        exclude=list(state),
    )
    m = _n_points(pts)
    C = evaluate(conds, pts) if conds else np.ones((1, m))
    Js = evaluate(list(lin.jacobian), pts)
    n = len(state)
    witness, unstable = None, None
    for i in range(m):
        if witness is None and np.all(C[:, i] > 1e-9):
            witness = named(point_at(pts, i))
        if unstable is None and np.any(C[:, i] < -1e-9):
            ev = np.linalg.eigvals(Js[:, i].reshape(n, n))
            k = int(np.argmax(ev.real))
            if ev[k].real > 0:
                j = int(np.argmin(C[:, i]))
                unstable = {
                    "point": named(point_at(pts, i)),
                    "eigenvalue": [float(ev[k].real), float(ev[k].imag)],
                    "violated": conds[j],
                }
    boundary = []
    zero_sets = [{}] if identically_zero else []
    for c in [] if identically_zero else conds:
        zs = _zero_sets(c, seed, tag + ".zero", domains, eq.existence)
        zero_sets += [z for z in zs if z not in zero_sets]
    for z in zero_sets:
        boundary.append(_boundary(f, state, eq, W, z, seed, tag, domains))
    surfaces = []
    for j, c in enumerate(conds):
        pos, neg = np.flatnonzero(C[j] > 1e-9), np.flatnonzero(C[j] < -1e-9)
        if len(pos) and len(neg):
            surfaces.append(
                {
                    "condition": c,
                    "positive_at": named(point_at(pts, int(pos[0]))),
                    "negative_at": named(point_at(pts, int(neg[0]))),
                    "status": "undecided",
                    "tried": ["centre manifold: not attempted"],
                }
            )
    if identically_zero:
        status = boundary[0]["status"]
    elif proven:
        status = "exponential"
    elif witness is None and unstable is not None:
        status = "unstable"
    elif witness is not None and (unstable is not None or boundary):
        status = "conditional"
    else:
        status = "undecided"
    return Verdict(
        status,
        {"conditions": conds, "open": lin.open_conditions, "proven": proven, "witness": witness},
        unstable,
        boundary,
        lin.numeric,
        surfaces,
    )


def analyse(
    f: sp.Matrix,
    state: sp.Matrix,
    *,
    W: sp.Expr | None = None,
    offsets: Sequence[sp.Symbol] = (s.d,),
    seed: int,
    tag: str,
    domains: Mapping | None = None,
) -> tuple[Equilibrium, LinearizationAt, Verdict]:
    """equilibrium, linearize_at and verdict in one call."""
    eq = equilibrium(f, state, offsets=offsets, seed=seed, tag=tag, domains=domains)
    lin = linearize_at(f, state, eq, seed, tag, domains=domains)
    return eq, lin, verdict(f, state, eq, lin, W=W, seed=seed, tag=tag, domains=domains)


def _boundary(f, state, eq, W, z, seed, tag, domains) -> dict:
    """The loop at a zero set z of a Hurwitz quantity: eigenvalues, and LaSalle if W is given."""
    tagz = tag + ".boundary" + str(sorted(z.items(), key=str))
    try:
        fz, eqz = equilibrium_at(f, eq, z, seed=seed, tag=tagz, domains=domains)
    except ValueError as err:
        return {"at": z, "status": "undecided", "tried": [f"equilibrium: {err}"]}
    J = jacobian_at(fz, state, eqz.subs)
    pts = admissible_points(
        [*J, *eqz.point], seed, tagz, 8, domains=domains, conditions=eqz.existence
    )
    Js = evaluate(list(J), pts)
    n = len(state)
    ev = [np.linalg.eigvals(Js[:, i].reshape(n, n)) for i in range(_n_points(pts))]
    re_max = float(max(e.real.max() for e in ev))
    out = {"at": z, "equilibrium": eqz.point, "jacobian": J, "max_re_eigenvalue": re_max}
    if re_max > 1e-9:
        out.update(status="unstable", tried=["eigenvalues"])
        return out
    if W is None:
        out.update(status="undecided", tried=["LaSalle: no W given", "centre manifold: not tried"])
        return out
    res = lasalle(fz, state, eqz, substituted(W, z), seed=seed, tag=tagz, domains=domains)
    out.update(status=res["status"], lasalle=res, tried=["LaSalle"])
    return out


# --------------------------------------------------------------------------------------
# Kept unchanged for today's claims (linearization at the origin, derive.proof.compare's sampling)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Linearization:
    jacobian: sp.Matrix
    charpoly: sp.Expr
    conditions: list[sp.Expr]  # each must be > 0
    open_conditions: list[sp.Expr]  # those SymPy cannot show positive on its own
    numeric_agrees: bool


def linearize(closed_loop: sp.Matrix, state: sp.Matrix, seed: int, tag: str) -> Linearization:
    """Jacobian at the origin, its characteristic polynomial, and the Hurwitz conditions.

    Meaningful only where the origin is an equilibrium; see :func:`linearize_at`."""
    J = closed_loop.jacobian(state).subs({xi: 0 for xi in state}).applyfunc(simplify_once)
    poly = sp.Poly(J.charpoly(lam).as_expr(), lam)
    conds = hurwitz_conditions(poly)
    open_ = [c for c in conds if c.is_positive is not True]
    agree = _numeric_hurwitz(closed_loop, state, conds, seed, tag)
    return Linearization(J, factor_once(poly.as_expr()), conds, open_, agree)


def _numeric_hurwitz(f: sp.Matrix, state: sp.Matrix, conds, seed: int, tag: str) -> bool:
    """At seeded points: finite-difference Jacobian eigenvalues vs the symbolic conditions."""
    from derive.proof.compare import evaluate as c_evaluate
    from derive.proof.compare import sample_points

    n = 16
    params = sample_points([*f, *conds], seed, tag, n)
    params = {k: v for k, v in params.items() if k not in set(state)}
    fn = lambdified([list(state), *params], list(f))
    cond_vals = c_evaluate(sp.Matrix(conds), params, n) if conds else np.ones((1, n))
    for i in range(n):
        pv = [params[k][i] for k in params]
        eig = np.linalg.eigvals(fd_jacobian(lambda y, pv=pv: fn(y, *pv), np.zeros(len(state))))
        stable = bool(np.all(eig.real < -1e-6))
        margin = cond_vals[:, i].min()
        if abs(margin) > 1e-6 and stable != (margin > 0):
            return False
    return True


def equilibria_on_axis(closed_loop: sp.Matrix, seed: int, tag: str) -> list[sp.Expr]:
    """Headings phi~ in (-pi, pi] with x~ = y~ = 0 that are equilibria, checked numerically."""
    from derive.proof.compare import evaluate as c_evaluate
    from derive.proof.compare import sample_points

    f = closed_loop.subs({s.ex: 0, s.ey: 0})
    candidates = set()
    for fi in f:
        fi = simplify_once(fi)
        if fi.has(s.ephi):
            sol = _headings(fi)
            if isinstance(sol, sp.FiniteSet):
                candidates |= set(sol)
    out = []
    for c in sorted(candidates, key=lambda t: float(t)):
        res = f.subs(s.ephi, c).applyfunc(simplify_once)
        pts = sample_points(list(res), seed, tag + str(c))
        numeric_zero = np.abs(c_evaluate(res, pts, 24)).max() < 1e-9 if res.free_symbols else True
        if res.is_zero_matrix and numeric_zero:
            out.append(c)
    return out


def _headings(fi: sp.Expr) -> sp.Set:
    """``solveset(fi, phi~, (-pi, pi])``, remembered per process (a SymPy set: immutable).

    A product c * g with c a product of symbols and nonzero rationals free of phi~ (v_r,
    -k_phi*v_r) is solved as g: solveset's own first step on a product is
    ``as_independent(phi~, as_Add=False)``, which leaves g, and its final check of the
    solutions strips c from the equation the same way (SymPy 1.13-1.14, ``_solveset``);
    c has nothing that its earlier rewriting (Abs, Piecewise) touches. So the loops of
    several laws, v_r*sin(phi~) and -k_phi*v_r*sin(phi~), share one solveset of sin(phi~)."""
    if fi.is_Mul:
        coeff, rest = fi.as_independent(s.ephi, as_Add=False)
        plain = all(a.is_Symbol or (a.is_Rational and a != 0) for a in sp.Mul.make_args(coeff))
        if plain and rest.has(s.ephi):
            fi = rest
    return _headings_once(fi)


@lru_cache(maxsize=256)
def _headings_once(fi: sp.Expr) -> sp.Set:
    """sin(phi~) itself (the heading row of every kinematic loop) is solveset's own {0, pi},
    the zeros k*pi of sin in (-pi, pi] (phi~ real), without its trigonometric solver (0.04 s)."""
    if fi == sp.sin(s.ephi) and s.ephi.is_real:
        return sp.FiniteSet(sp.S.Zero, sp.pi)
    return sp.solveset(fi, s.ephi, sp.Interval.Lopen(-sp.pi, sp.pi))


def unstable_point(J: sp.Matrix, seed: int, tag: str) -> dict[str, float] | None:
    """A seeded parameter point where the Jacobian has an eigenvalue with Re >= 0."""
    from derive.proof.compare import evaluate as c_evaluate
    from derive.proof.compare import sample_points

    n = 32
    pts = sample_points(list(J), seed, tag, n)
    vals = c_evaluate(J, pts, n)
    for i in range(n):
        eig = np.linalg.eigvals(vals[:, i].reshape(J.rows, J.cols))
        if eig.real.max() >= 0:
            return {
                t.name: round(float(v[i]), 6)
                for t, v in sorted(pts.items(), key=lambda kv: kv[0].name)
            }
    return None
