"""Numeric functions of SymPy expressions: ``sympy.lambdify`` once per expression and process.

Every numeric opinion of the checker (the seeded points of :mod:`derive.compare`, the
eigenvalues and equilibria of :mod:`derive.stability`) evaluates an expression through
``lambdify`` with NumPy. Two of its costs buy nothing here: the docstring it writes holds
``str(expr)`` (a third of its time on the model's matrices; nobody reads it), and the same
expression is compiled again when several claims test it. :func:`lambdified` skips the first
(``docstring_limit=0``) and remembers the function per process, keyed by the arguments and
the expression themselves, so the code it runs, and every number, is what ``lambdify`` gives.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import sympy as sp


def _frozen(obj: Any) -> Any:
    """A hashable stand-in for lambdify's arguments: nested lists, matrices, expressions."""
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(_frozen(o) for o in obj))
    if isinstance(obj, sp.MatrixBase):
        return ("Matrix", obj.shape, tuple(obj))
    return obj


#: (arguments, expression) -> the compiled function, for this process
_MEMO: dict[tuple, Callable] = {}


def lambdified(args: Any, expr: Any) -> Callable:
    """``sympy.lambdify(args, expr, modules="numpy")``, compiled once per process."""
    key = (_frozen(args), _frozen(expr))
    fn = _MEMO.get(key)
    if fn is None:
        fn = _MEMO[key] = sp.lambdify(args, expr, modules="numpy", docstring_limit=0)
    return fn


__all__ = ["lambdified"]
