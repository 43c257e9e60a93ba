"""A cheap, sound proof that an expression is identically zero: polynomial arithmetic with
sin u and cos u as variables and the relation sin^2 u + cos^2 u = 1.

The expression is rebuilt in SymPy's sparse polynomial ring over QQ (no ``expand``, no gcds):
every sin u / cos u becomes a pair of variables (s_u, c_u) (tan u = s_u / c_u), any other
non-polynomial piece (sqrt, exp, Abs, pi, ...) one free variable, and the whole a quotient
num / den of two ring elements. The numerator is then reduced modulo the relations
s_u^2 + c_u^2 - 1; in lex order with every s_u before every c_u their leading monomials
s_u^2 are pairwise coprime, so the relations are a Groebner basis and the remainder is zero
exactly when num lies in the ideal they generate. A zero remainder (with a denominator that
is not itself zero modulo the relations) proves the expression zero wherever it is defined.

Compound angles are first written in their parts (``expand_trig``: sin(x - y), sin 2x);
it is not complete: angles that stay related (sin(x/2) against sin x) are independent
variables here, and a free variable stands for each other function. Callers
fall back on SymPy's ``simplify`` when this says "not proven".
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp
from sympy.polys.orderings import lex
from sympy.polys.rings import ring

_TRIG = (sp.sin, sp.cos, sp.tan)


class _NotPolynomial(Exception):
    """A piece this arithmetic does not cover (a float)."""


def _collect(expr: sp.Basic, angles: dict, others: dict) -> None:
    """The angles of the trig functions and the other atoms, in order of first appearance."""
    if expr.is_Rational:
        return
    if expr.is_Float:
        raise _NotPolynomial
    if isinstance(expr, _TRIG):
        angles.setdefault(expr.args[0], None)
        return
    if expr.is_Add or expr.is_Mul:
        for a in expr.args:
            _collect(a, angles, others)
        return
    if expr.is_Pow and expr.exp.is_Integer:
        _collect(expr.base, angles, others)
        return
    others.setdefault(expr, None)


def _reduced(expr: sp.Basic):
    """(num, den, back, n): ``expr`` = num / den in the ring (variables s_0..s_n-1, then
    c_0..c_n-1, then the other atoms), num and den reduced modulo the relations, ``back``
    turning a ring element into a SymPy expression again, n the number of angles; None when a
    piece is not covered (a float)."""
    expr = sp.sympify(expr)
    # compound angles in terms of their parts: sin(a - b), sin(2 a) (an identity, so sound)
    compound = {t: sp.expand_trig(t) for t in expr.atoms(*_TRIG) if not t.args[0].is_Symbol}
    expr = expr.xreplace(compound)
    angles: dict = {}
    others: dict = {}
    try:
        _collect(expr, angles, others)
    except _NotPolynomial:
        return None
    n = len(angles)
    names = [f"s{i}" for i in range(n)] + [f"c{i}" for i in range(n)]
    names += [f"g{i}" for i in range(len(others))]
    R, *gens = ring(",".join(names) or "g", sp.QQ, lex)
    sines, cosines = gens[:n], gens[n : 2 * n]
    index = {u: i for i, u in enumerate(angles)}
    atom = dict(zip(others, gens[2 * n :], strict=False))
    one = R.one

    def conv(e: sp.Basic) -> tuple:  # (num, den)
        if e.is_Rational:
            return R(e), one
        if isinstance(e, _TRIG):
            i = index[e.args[0]]
            if isinstance(e, sp.sin):
                return sines[i], one
            if isinstance(e, sp.cos):
                return cosines[i], one
            return sines[i], cosines[i]
        if e.is_Add:
            num, den = R.zero, one
            for a in e.args:
                an, ad = conv(a)
                if ad == den:
                    num += an
                else:
                    num, den = num * ad + an * den, den * ad
            return num, den
        if e.is_Mul:
            num, den = one, one
            for a in e.args:
                an, ad = conv(a)
                num, den = num * an, den * ad
            return num, den
        if e.is_Pow and e.exp.is_Integer:
            bn, bd = conv(e.base)
            k = int(e.exp)
            return (bn**k, bd**k) if k >= 0 else (bd ** (-k), bn ** (-k))
        return atom[e], one

    num, den = conv(expr)
    relations = [sines[i] ** 2 + cosines[i] ** 2 - 1 for i in range(n)]
    if relations:
        num, den = num.rem(relations), den.rem(relations)
    atoms = [sp.sin(u) for u in angles] + [sp.cos(u) for u in angles] + list(others)

    def back(f) -> sp.Expr:
        return f.as_expr(*atoms) if atoms else f.as_expr()

    return num, den, back, n


def zero_by_trig_polynomials(expr: sp.Basic) -> bool:
    """True when ``expr`` is proven identically zero (see the module's docstring); False means
    only "not proven"."""
    if sp.sympify(expr) == 0:
        return True
    parts = _reduced(expr)
    if parts is None:
        return False
    num, den, _, _ = parts
    return num == 0 and den != 0  # den = 0: undefined everywhere, nothing proven


def linear_trig_form(expr: sp.Basic) -> sp.Expr | None:
    """``expr`` with its numerator in the form linear in each angle's sine and cosine
    (a + b sin u + c cos u, a, b, c free of u) when sin^2 + cos^2 = 1 brings it there, and a
    denominator free of trig functions, else None. That form is unique (sin u and cos u are
    independent modulo the relation), so any other simplification that reaches it agrees."""
    parts = _reduced(expr)
    if parts is None:
        return None
    num, den, back, n = parts
    if den == 0 or any(any(m[: 2 * n]) for m in den.monoms()):
        return None
    if any(m[i] + m[n + i] > 1 for m in num.monoms() for i in range(n)):
        return None
    return back(num) / back(den)


def trig_free_form(expr: sp.Basic) -> sp.Expr | None:
    """``expr`` as num / den without trig functions when sin^2 + cos^2 = 1 removes them all
    (e.g. S^T M S of a robot: its angle cancels), else None."""
    parts = _reduced(expr)
    if parts is None:
        return None
    num, den, back, _ = parts
    if den == 0:
        return None
    out = back(num) / back(den)
    return None if out.has(*_TRIG) else out


@lru_cache(maxsize=4096)
def simplify_once(expr: sp.Basic) -> sp.Basic:
    """``sp.simplify(expr)``, remembered per process: claims about one loop simplify the same
    pieces (its Jacobian, its equilibrium) again and again."""
    return sp.simplify(expr)


@lru_cache(maxsize=1024)
def factor_once(expr: sp.Basic) -> sp.Basic:
    """``sp.factor(expr)``, remembered per process (a sign claim's text and its derived
    object factor the same expression)."""
    return sp.factor(expr)


def provably_zero(expr: sp.Basic) -> bool:
    """Is ``expr`` identically zero? The cheap proof, else ``simplify(expr) == 0``. For a
    rational function the cheap proof is complete (its numerator over QQ is 0 or not), so
    simplify, which keeps the value, has nothing to add."""
    if zero_by_trig_polynomials(expr):
        return True
    return not is_rational_function(expr) and simplify_once(expr) == 0


def is_rational_function(expr: sp.Basic) -> bool:
    """Built from symbols and rational numbers by + - * / and integer powers only (so every
    canonical form of it, e.g. ``factor``, depends on its value alone)."""
    if expr.is_Symbol or expr.is_Rational:
        return True
    if expr.is_Add or expr.is_Mul:
        return all(is_rational_function(a) for a in expr.args)
    if expr.is_Pow:
        return expr.exp.is_Integer and is_rational_function(expr.base)
    return False


__all__ = [
    "factor_once",
    "is_rational_function",
    "linear_trig_form",
    "provably_zero",
    "simplify_once",
    "trig_free_form",
    "zero_by_trig_polynomials",
]
