"""Derivatives of the wheel lists' matrices: SymPy's, the same expressions, faster.

:mod:`derive.wheels.dynamics` differentiates M(q) and S(q) entry by entry (the Christoffel
matrix, S'), :mod:`derive.wheels.theory` the Ackermann tie; SymPy's ``Derivative`` spends
most of that time on checks that change nothing of the result (:func:`diff`).
"""

from __future__ import annotations

import sympy as sp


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
    return sp.diff(e, x)


def jacobian(f: sp.Matrix, q: sp.Matrix) -> sp.Matrix:
    """``f.jacobian(q)`` by :func:`diff` (the same matrix)."""
    return sp.Matrix(len(f), len(q), lambda i, j: diff(f[i], q[j]))
