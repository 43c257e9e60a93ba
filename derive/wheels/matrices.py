"""Derivatives and products of the wheel lists' matrices: SymPy's, the same expressions,
faster.

:mod:`derive.wheels.dynamics` differentiates M(q) and S(q) entry by entry (the Christoffel
matrix, S') and multiplies them (S^T M S, ...), :mod:`derive.wheels.theory` differentiates
the Ackermann tie. SymPy spends most of that time on checks that change nothing of the
result: ``Derivative`` asks whether each partial derivative is zero (:func:`diff`), and
the matrix product multiplies every entry by 0 to look for infinities, which asks whether
each factor of it is finite (:func:`matmul`; the entries here are finite expressions).
"""

from __future__ import annotations

import functools
import itertools
import operator

import sympy as sp
from sympy.core.function import AppliedUndef, ArgumentIndexError, DefinedFunction

from derive.algebra.symbols import matmul


def diff(e: sp.Expr, x: sp.Symbol) -> sp.Expr:
    """``sp.diff(e, x)``, the same expression (SymPy's own rules: the sum of the
    derivatives of a sum's terms, the Leibniz sum of a product's, ``sp.diff`` itself on
    every other node that holds ``x``), 3x faster on the matrices here: SymPy's
    ``Derivative`` asks whether each partial result is zero (a walk of the assumptions
    through it) and rebuilds it, at every node of a sum or product, which changes nothing
    of the result."""
    if e.is_Add:
        return sp.Add(*[diff(a, x) for a in e.args])
    if e.is_Mul:
        args = e.args
        terms = []
        for i, a in enumerate(args):
            d = diff(a, x)
            if d is not sp.S.Zero:
                terms.append(sp.Mul(*args[:i], d, *args[i + 1 :]))
        return sp.Add(*terms)
    if e.is_Symbol:
        return sp.S.One if e == x else sp.S.Zero
    if e.is_Number or x not in e.free_symbols:
        return sp.S.Zero
    f = type(e)
    if f in _GENERIC or _generic(f):
        # Function._eval_derivative (sin, cos, atan2, ...): the sum over the arguments of
        # fdiff(i) * (the argument's derivative), leaving out those whose derivative is zero
        terms = []
        for i, a in enumerate(e.args, 1):
            da = diff(a, x)
            if da.is_zero:
                continue
            try:
                df = e.fdiff(i)
            except ArgumentIndexError:
                df = sp.Function.fdiff(e, i)
            terms.append(df * da)
        return _as_derivative_returns(sp.Add(*terms))
    if e.is_Pow and e.exp.is_Number:
        # Pow._eval_derivative with dexp = 0: self * (0 * log(base) + dbase * exp / base),
        # 0 * log(base) being 0 when log(base) is finite (a finite base not known to be 0)
        b = e.base
        if b.is_finite is True and b.is_zero is not True:
            return _as_derivative_returns(e * (sp.S.Zero + diff(b, x) * e.exp / b))
    return sp.diff(e, x)


__all__ = ["diff", "expanded_sum", "jacobian", "matmul"]

_GENERIC: set[type] = set()


def _generic(f: type) -> bool:
    """True for a defined function (not an undefined one) whose derivative SymPy forms by
    ``Function._eval_derivative``, one order at a time (``Basic._eval_derivative_n_times``)."""
    ok = (
        issubclass(f, DefinedFunction)
        and f._eval_derivative is sp.Function._eval_derivative
        and f._eval_derivative_n_times is sp.Basic._eval_derivative_n_times
    )
    if ok:
        _GENERIC.add(f)
    return ok


def _as_derivative_returns(obj: sp.Expr) -> sp.Expr:
    """What ``Derivative(expr, x)`` returns when ``expr._eval_derivative(x)`` is ``obj``:
    ``obj`` itself when it is zero, else with each ``Derivative`` in it canonical."""
    if not obj.has(sp.Derivative) or obj.is_zero:
        return obj
    return obj.replace(lambda u: isinstance(u, sp.Derivative), lambda u: u.canonical)


def jacobian(f: sp.Matrix, q: sp.Matrix) -> sp.Matrix:
    """``f.jacobian(q)`` by :func:`diff` (the same matrix)."""
    free = [e.free_symbols for e in f]  # once per entry: the other columns are 0
    flat = [diff(e, x) if x in s else sp.S.Zero for e, s in zip(f, free, strict=True) for x in q]
    return sp.Matrix._new(len(f), len(q), flat, copy=False)


def expanded_sum(products: list[tuple[sp.Expr, ...]]) -> sp.Expr:
    """``sp.expand(sp.Add(*[a * b * ... for each product]))``, the same expression: when
    every factor is a sum of monomials in atoms that ``expand`` leaves as they are
    (:func:`_monomials`), the sum of the products of their terms (the expanded form of a
    polynomial is unique: SymPy's sums and products are canonical, so it does not depend on
    the order the monomials are formed in), else ``sp.expand`` itself."""
    terms = []
    for factors in products:
        parts = [_monomials(f) for f in factors]
        if any(p is None for p in parts):
            return sp.expand(sp.Add(*[functools.reduce(operator.mul, f) for f in products]))
        terms.extend(sp.Mul(*combo) for combo in itertools.product(*parts))
    return sp.Add(*terms)


def _monomials(e: sp.Expr) -> tuple[sp.Expr, ...] | None:
    """The terms of ``e`` when each is a product of factors ``expand`` leaves as they are
    and that are no sums, else None."""
    terms = e.args if e.is_Add else (e,)
    for t in terms:
        for f in t.args if t.is_Mul else (t,):
            if f.is_Add or not _expand_stable(f):
                return None
    return terms


#: the functions whose expansion (with expand's default hints) only expands their arguments
_PLAIN_FUNCTIONS = (sp.sin, sp.cos, sp.tan)


def _expand_stable(e: sp.Expr) -> bool:
    """True when ``sp.expand(e)`` is ``e`` by construction: numbers and symbols; sums of
    such terms; products without a sum among their factors; powers of a stable base that
    is no sum or product, to a number; sin, cos, tan, undefined functions and their
    derivatives, of stable arguments."""
    if e.is_Atom:
        return True
    if e.is_Add:
        return all(_expand_stable(a) for a in e.args)
    if e.is_Mul:
        return all(not a.is_Add and _expand_stable(a) for a in e.args)
    if e.is_Pow:
        b = e.base
        return e.exp.is_Number and not (b.is_Add or b.is_Mul) and _expand_stable(b)
    if isinstance(e, (*_PLAIN_FUNCTIONS, AppliedUndef)):
        return all(_expand_stable(a) for a in e.args)
    if isinstance(e, sp.Derivative):
        return all(v.is_Symbol for v in e.variables) and _expand_stable(e.expr)
    return False
