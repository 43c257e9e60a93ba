"""Two equations derive solves on every run, without ``sp.solve``.

``sp.solve`` checks its solutions with ``checksol``, which imports ``sympy.physics.units``
on every call (0.15 s of CPU the first time, 5 % of ``derive --check``), and runs its
general machinery on equations whose solutions are known in closed form:

- :func:`principal_zeros`: ``var**n = 0`` and ``sin(var) = 0``, LaSalle's equations on the
  boundaries of the error states (:func:`derive.proof.stability.solve_on_branch`):
  ``sp.solve``'s own list, [0] and [0, pi], with the solutions ``sp.solve`` drops for the
  symbol's assumptions dropped too (``check_assumptions`` False);
- :func:`linear_solution`: one equation a k + b = 0, linear in one unknown k, the gain maps
  of :func:`derive.checker.checker.gain_map_claim`: k = cancel(-b / a), each common factor
  of a and b cancelled (``sp.solve`` writes some such quotients as sums of fractions over
  the common denominator: the same value, its own form).

Anything else returns None and the caller asks ``sp.solve``.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp
from sympy.core.assumptions import check_assumptions


def principal_zeros(eq: sp.Expr, var: sp.Symbol) -> list[sp.Expr] | None:
    """``sp.solve(eq, var)`` for ``eq`` = ``var**n`` (n a positive integer, n = 1 included)
    or ``sin(var)``: [0], resp. [0, pi], without the values ``var``'s assumptions exclude
    (as ``sp.solve`` filters them); None for any other equation, or a ``var`` known to be 0
    (``sp.solve`` finds the equation trivially true there)."""
    if not var.is_Symbol or var.is_zero is True:
        return None
    if eq == var or (eq.is_Pow and eq.base == var and eq.exp.is_Integer and eq.exp > 0):
        candidates = [sp.S.Zero]
    elif isinstance(eq, sp.sin) and eq.args[0] == var:
        candidates = [sp.S.Zero, sp.pi]
    else:
        return None
    return [c for c in candidates if check_assumptions(c, **var.assumptions0) is not False]


def linear_solution(
    eqs: Sequence[sp.Expr], unknowns: Sequence[sp.Symbol]
) -> list[dict[sp.Symbol, sp.Expr]] | None:
    """The solution of ``eqs`` = 0 for one unknown k when every equation but one is 0 and
    that one is a polynomial of degree one in k, a k + b with a not 0: ``[{k: cancel(-b /
    a)}]``, or ``[]`` when the unknown's assumptions exclude that value (``check_assumptions``
    False, as ``sp.solve`` filters); None for anything else (more unknowns or equations, k
    in a denominator or a function, a higher degree)."""
    if len(unknowns) != 1:
        return None
    k = unknowns[0]
    rest = [e for e in eqs if e != 0]
    if len(rest) != 1 or not k.is_Symbol:
        return None
    try:
        poly = sp.Poly(rest[0], k)
    except sp.PolynomialError:
        return None
    if poly.degree() != 1 or any(c.has(k) for c in poly.all_coeffs()):
        return None
    a, b = poly.all_coeffs()
    if a.is_zero:
        return None
    value = sp.cancel(-b / a)
    if check_assumptions(value, **k.assumptions0) is False:
        return []
    return [{k: value}]


__all__ = ["linear_solution", "principal_zeros"]
