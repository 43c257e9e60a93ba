"""Derivatives and products of the wheel lists' matrices: SymPy's, the same expressions,
faster.

:mod:`derive.wheels.dynamics` differentiates M(q) and S(q) entry by entry (the Christoffel
matrix, S') and multiplies them (S^T M S, ...), :mod:`derive.wheels.theory` differentiates
the Ackermann tie. SymPy spends most of that time on checks that change nothing of the
result: ``Derivative`` asks whether each partial derivative is zero (:func:`diff`), and
the matrix product multiplies every entry by 0 to look for infinities, which asks whether
each factor of it is finite (:func:`matmul`; the entries here are finite expressions).
:func:`diff` and :func:`matmul` live in :mod:`derive.algebra.symbols` (the model's
derivation uses them too: derive.model imports derive.algebra only) and are re-exported.
"""

from __future__ import annotations

import functools
import itertools
import operator

import sympy as sp
from sympy.core.function import AppliedUndef

from derive.algebra.symbols import diff, matmul

__all__ = ["diff", "expanded_sum", "jacobian", "matmul"]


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
