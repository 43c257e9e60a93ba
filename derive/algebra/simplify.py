"""``sp.simplify`` for rational functions of plain atoms, by SymPy's own steps.

For an expression built from rationals and *plain atoms* (symbols, and undefined functions
of symbols such as :mod:`derive.algebra.trigpoly`'s stand-ins for sin and cos) by + and *
and integer powers, :func:`rational_simplify` runs the steps of SymPy 1.14's
``simplify`` (``sympy/simplify/simplify.py``) in their order, with simplify's own helpers
and its default options (ratio 1.7, ``count_ops``, no rationalising, no inverses, doit).
It leaves out only the steps whose guard cannot hold on that class, each with the reason
in a comment below; every step that can change the expression runs as simplify runs it.
So the result is simplify's, expression for expression, by construction. What it saves:
the guarded steps' work, the helpers' work on an input simplify already gave them
(:class:`_Steps`; 9 % of simplify's instructions on the entries ``derive --check``
simplifies), and the import of ``sympy.physics.units`` (0.08 s) that simplify does on its
first call to test ``expr.has(Quantity)`` (``derive --check`` imports it all the same:
``sp.solve``'s ``checksol`` does, on every call).

The class is checked before the guards, on the expression the steps have made by then
(cancel, together and factor_terms build rational functions of the same atoms, but the
check does not rely on that): anything outside it, or another SymPy version, returns None
and the caller runs ``sp.simplify``. ``tests/test_simplify_replica.py`` compares the two
on seeded random inputs of the class and on the entries derive simplifies.
"""

from __future__ import annotations

import importlib

import sympy as sp
from sympy.core.function import AppliedUndef
from sympy.functions.elementary.exponential import ExpBase

#: the module of ``simplify`` (``sympy.simplify.simplify`` the attribute is the function)
_ss = importlib.import_module("sympy.simplify.simplify")

#: the step sequence below is SymPy 1.14's; on another version simplify runs itself
_SYMPY_1_14 = sp.__version__.split(".")[:2] == ["1", "14"]

#: what simplify's deep step leaves to its own rules (``handled`` in simplify)
_HANDLED = (sp.Add, sp.Mul, sp.Pow, ExpBase)


#: functions simplify's guards do not see (an inverse trig function is no
#: TrigonometricFunction) and its steps treat as atoms, as long as their argument is a symbol
_OPAQUE = (sp.asin, sp.acos, sp.atan, sp.acot, sp.asec, sp.acsc)


def in_class(expr: sp.Basic) -> bool:
    """Is ``expr`` a commutative rational function of plain atoms: rationals, pi, symbols,
    undefined functions of symbols and inverse trig functions of a symbol (no argument known
    to be 0), by + * and integer powers? (No float, no E, whose powers are exp, no other
    function.)"""
    if expr.is_Symbol:
        return expr.is_commutative is True
    if expr.is_Rational or expr is sp.pi:
        return True
    if expr.is_Add or expr.is_Mul:
        return all(in_class(a) for a in expr.args)
    if expr.is_Pow:
        return expr.exp.is_Integer and in_class(expr.base)
    if isinstance(expr, (AppliedUndef, *_OPAQUE)):
        # simplify's deep step simplifies each argument: a symbol is then itself
        # (Atom._eval_simplify) unless it is known to be zero
        return all(a.is_Symbol and in_class(a) and a.is_zero is not True for a in expr.args)
    return False


class _Steps:
    """simplify's helpers for one call, each result remembered by the helper, its options
    and its input: simplify applies some to an expression it already gave them (together
    to expr and to expr1 when cancel changed nothing, cancel and powsimp again to the
    expression factor_terms left as it was), and ``shorter`` counts the same choices again
    and again. The helpers are deterministic functions of the expression (SymPy's ``==``
    is structural: equal inputs are the same tree), so a remembered result is the one the
    call would give."""

    def __init__(self) -> None:
        self._memo: dict = {}

    def __call__(self, name: str, e: sp.Basic, **options) -> sp.Basic:
        key = (name, tuple(sorted(options.items())), e)
        out = self._memo.get(key)
        if out is None:
            out = self._memo[key] = getattr(_ss, name)(e, **options)
        return out

    def ops(self, e: sp.Basic) -> int:
        """simplify's measure, ``count_ops``."""
        return self("count_ops", e)

    def shorter(self, *choices: sp.Basic) -> sp.Basic:
        """simplify's ``shorter``: the choice with the fewest ops, the first on a tie."""
        if not _ss.has_variety(choices):
            return choices[0]
        return min(choices, key=self.ops)

    def done(self, e: sp.Basic) -> sp.Basic:
        """simplify's ``done`` with doit=True."""
        rv = e.doit()
        return self.shorter(rv, self("collect_abs", rv))


def rational_simplify(expr: sp.Basic) -> sp.Basic | None:
    """``sp.simplify(expr)`` for ``expr`` of :func:`in_class`'s class, else None (see the
    module's docstring). The statements follow simplify's, line for line.

    Two of simplify's three calls of ``cancel`` are known without running it: cancel writes
    a rational function of its generators (here the atoms, held independent) as c * P/Q,
    P and Q coprime in ZZ[gens] (their content included) and Q's leading coefficient
    positive (PolyElement.cancel over ZZ, or over QQ with the denominators cleared and
    their gcd taken out), the one such form of its value; a generator that does not occur
    changes neither P, Q nor their terms. Every step before it keeps the value (signsimp,
    normal, powsimp, together, factor_terms on integer powers of independent atoms), so
    ``cancel`` of the expanded first result, and of ``short``, is that first result. Not
    with pi, a coefficient there: its domain (EX) has no gcd, and cancel is no canonical
    form."""
    if not _SYMPY_1_14 or not isinstance(expr, sp.Expr) or not in_class(expr):
        return None
    if expr.is_zero:
        return sp.S.Zero if not expr.is_Number else expr
    if getattr(expr, "_eval_simplify", None) is not None:
        return None  # an atom: simplify hands it to its own rule
    step = _Steps()
    original_expr = expr = step("collect_abs", step("signsimp", expr))
    if not expr.args:
        return expr
    # inverse=False: no inversecombine.
    # The deep step (expr.replace(non-handled node -> node.func(*simplified args))): the
    # only non-handled nodes with args in the class are the functions of a symbol (checked
    # again here, as signsimp has run), whose arguments simplify to themselves (in_class:
    # none is known to be zero), so replace finds nothing to change.
    if not in_class(expr):
        return None
    if not isinstance(expr, _HANDLED):
        return step.done(expr)
    # commutative (in_class): no nc_simplify; rational=False: no nsimplify of floats
    expr = _ss._bottom_up(expr, lambda w: getattr(w, "normal", lambda: w)())
    expr = sp.Mul(*step("powsimp", expr).as_content_primitive())
    _e = step("cancel", expr)
    # cancel writes p/q canonically (below): cancel(_mexpand(_e)), of _e's value, is _e
    canonical = not expr.has(sp.pi)
    expr1 = _e if canonical else step.shorter(_e, step("cancel", step("_mexpand", _e)))
    expr2 = step.shorter(step("together", expr, deep=True), step("together", expr1, deep=True))
    expr = step.shorter(expr2, expr1, expr)  # ratio 1.7, not oo
    expr = step("factor_terms", expr, sign=False)
    if not in_class(expr):
        return None
    # In the class (checked just above) there is no function but undefined and inverse
    # trig ones, so none of the following guards holds: expr.has(sign) (no rewrite to Abs), has(Piecewise),
    # has(KroneckerDelta), has(BesselBase), has(TrigonometricFunction,
    # HyperbolicFunction) (no trigsimp), has(log), has(CombinatorialFunction, gamma) (no
    # combsimp), has(Sum), has(Integral), has(Product), and has(Quantity) (a Quantity is
    # an atom other than a symbol or a rational). hyperexpand(expr) replaces only hyper
    # and meijerg nodes (expr.replace(hyper, ...).replace(meijerg, ...)): with none,
    # replace rebuilds nothing and returns expr itself.
    short = step.shorter(
        step("powsimp", expr, combine="exp", deep=True), step("powsimp", expr), expr
    )
    short = step.shorter(short, _e if canonical else step("cancel", short))
    short = step.shorter(
        short, step("factor_terms", short), _ss.expand_power_exp(_ss.expand_mul(short))
    )
    if not in_class(short):
        return None
    # short.has(TrigonometricFunction, HyperbolicFunction, ExpBase, exp) fails in the
    # class (checked just above): no exptrigsimp
    hollow_mul = _ss.Transform(
        lambda x: sp.Mul(*x.args),
        lambda x: (
            x.is_Mul
            and len(x.args) == 2
            and x.args[0].is_Number
            and x.args[1].is_Add
            and x.is_commutative
        ),
    )
    expr = short.xreplace(hollow_mul)
    numer, denom = expr.as_numer_denom()
    if denom.is_Add:
        n, d = _ss.fraction(_ss.radsimp(1 / denom, symbolic=False, max_terms=1))
        if n is not sp.S.One:
            expr = (numer * n).expand() / d
    if expr.could_extract_minus_sign():
        n, d = _ss.fraction(expr)
        if d != 0:
            expr = step("signsimp", -n / (-d))
    if step.ops(expr) > 1.7 * step.ops(original_expr):
        expr = original_expr
    # rational=False: no floats to restore
    return step.done(expr)


__all__ = ["in_class", "rational_simplify"]
