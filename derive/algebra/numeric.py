"""Numeric functions of SymPy expressions: ``sympy.lambdify`` once per expression and process.

Every numeric opinion of the checker (the seeded points of :mod:`derive.proof.compare`, the
eigenvalues and equilibria of :mod:`derive.proof.stability`) evaluates an expression through
``lambdify`` with NumPy. Three of its costs buy nothing here: the docstring it writes holds
``str(expr)`` (a third of its time on the model's matrices; nobody reads it), the same
expression is compiled again when several claims test it, and every call prints its
expression afresh, although the claims' residuals P - D, their sides P and D and the
corrections tried against them share most of their terms. :func:`lambdified` skips the
first (``docstring_limit=0``), remembers the function per process, keyed by the arguments
and the expression themselves, and prints through one :class:`_RememberingPrinter`, which
prints each distinct subexpression once per process: the code it writes is, character for
character, the code ``lambdify``'s own printer writes, so every number is what ``lambdify``
gives.
"""

from __future__ import annotations

import keyword
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import sympy as sp
from sympy.core.expr import Expr
from sympy.core.exprtools import decompose_power
from sympy.core.function import AppliedUndef
from sympy.core.numbers import Number, NumberSymbol
from sympy.core.sorting import default_sort_key
from sympy.core.traversal import iterargs
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import precedence
from sympy.printing.printer import Printer
from sympy.printing.pycode import MpmathPrinter


def _frozen(obj: Any) -> Any:
    """A hashable stand-in for lambdify's arguments: nested lists, matrices, expressions."""
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(_frozen(o) for o in obj))
    if isinstance(obj, sp.MatrixBase):
        return ("Matrix", obj.shape, tuple(obj))
    return obj


#: lambdify's own printer settings, for ``modules="numpy"`` and ``modules="mpmath"`` alike
_LAMBDIFY_SETTINGS = {
    "fully_qualified_modules": False,
    "inline": True,
    "allow_unknown_functions": True,
    "user_functions": {},
}


class _Remembering:
    """What both printers below remember: the text of each compound subexpression (a
    node's text depends on the node alone; see :class:`_RememberingPrinter`) and the order
    of a sum's terms (:func:`ordered_terms`). A node whose printing met a construct the
    printer does not support is printed afresh each time (its note is written each time)."""

    _texts: dict[sp.Basic, str]

    _pieces: dict[tuple, tuple[str, str]]

    def _as_ordered_terms(self, expr, order=None):  # noqa: D102 - the Printer's, remembered
        return ordered_terms(self, expr, order)

    def _print_Add(self, expr, order=None) -> str:  # noqa: N802 - StrPrinter's, remembered
        """``StrPrinter._print_Add`` step for step, with each compound term's sign and text
        in the sum (which depend on the term and the sum's precedence alone, its text being
        remembered) remembered per printer: a sum shares most of its terms with other sums
        printed (a residual P - D with P and D), whose precedence tests cost more than the
        remembered texts."""
        if order is not None:
            return super()._print_Add(expr, order=order)
        terms = self._as_ordered_terms(expr, order=order)
        prec = precedence(expr)
        out: list[str] = []
        for term in terms:
            key = (term, prec)
            piece = self._pieces.get(key) if term.args else None
            if piece is None:
                t = self._print(term)
                if t.startswith("-") and not term.is_Add:
                    sign = "-"
                    t = t[1:]
                else:
                    sign = "+"
                if _precedence(term) < prec or term.is_Add:
                    piece = (sign, f"({t})")
                else:
                    piece = (sign, t)
                if term.args and term in self._texts:  # (printed as every time: remembered)
                    self._pieces[key] = piece
            out.extend(piece)
        sign = out.pop(0)
        if sign == "+":
            sign = ""
        return sign + " ".join(out)

    def parenthesize(self, item, level, strict=False) -> str:  # noqa: D102 - StrPrinter's
        # StrPrinter.parenthesize, with the item's precedence remembered (:func:`_precedence`)
        prec = _precedence(item)
        if (prec < level) or ((not strict) and prec <= level):
            return f"({self._print(item)})"
        return self._print(item)

    def _print(self, expr, **kwargs) -> str:
        if kwargs or not isinstance(expr, sp.Basic) or not expr.args:
            return super()._print(expr, **kwargs)
        text = self._texts.get(expr)
        if text is None:
            if len(self._texts) >= _MEMORY:  # a long run (the mutants): start afresh
                self._texts.clear()
                self._pieces.clear()
            unsupported = len(self._not_supported)
            text = super()._print(expr)
            if len(self._not_supported) == unsupported:
                self._texts[expr] = text
        return text


class _RememberingPrinter(_Remembering, NumPyPrinter):
    """``lambdify``'s NumPy printer (its settings for ``modules="numpy"``) that remembers what
    it printed: each expression handed to :meth:`doprint`, and each compound subexpression.

    A compound node's text depends on the node alone (SymPy's equality is structural and
    tells Float(1.0) from 1 and floats of different precision apart; a float inside a
    compound node is always printed below the top level, where the printer strips its
    trailing zeros), so a remembered text is the text the printer would write again. Atoms
    (symbols, numbers) are printed afresh (a float at the top level keeps its zeros), and
    so is a node whose printing met a construct the printer does not support (its note,
    a comment in the code, is written each time)."""

    def __init__(self) -> None:
        super().__init__(dict(_LAMBDIFY_SETTINGS))
        self._texts = {}
        self._pieces = {}
        self._documents: dict[sp.Basic, str] = {}

    def doprint(self, expr, assign_to=None):  # noqa: D102 - NumPyPrinter.doprint, remembered
        if assign_to is not None or not isinstance(expr, sp.Basic):
            return super().doprint(expr, assign_to)
        text = self._documents.get(expr)
        if text is None:
            if len(self._documents) >= _MEMORY:  # a long run (the mutants): start afresh
                self._documents.clear()
                self._texts.clear()
                self._pieces.clear()
            text = self._documents[expr] = super().doprint(expr)
        return text

    #: set by :func:`_code` for an expression without ``re``: lambdify's printer replaces
    #: ``re(UnevaluatedExpr(x))`` of a real x by x (``_handle_UnevaluatedExpr``), a walk of
    #: the whole expression that, with no ``re`` in it, returns the expression itself
    plain = False

    def _handle_UnevaluatedExpr(self, expr):  # noqa: D102, N802 - the CodePrinter's
        return expr if self.plain else super()._handle_UnevaluatedExpr(expr)


class _RememberingMpmathPrinter(_Remembering, MpmathPrinter):
    """``lambdify``'s mpmath printer (its settings for ``modules="mpmath"``) that remembers
    the text of each compound subexpression, as :class:`_RememberingPrinter` does (an mpmath
    float prints alike at every level), for :mod:`derive.proof.precise`'s Newton functions: a
    loop and its Jacobian share most of their terms."""

    def __init__(self) -> None:
        super().__init__(dict(_LAMBDIFY_SETTINGS))
        self._texts = {}
        self._pieces = {}

    def _handle_UnevaluatedExpr(self, expr):  # noqa: D102, N802 - the CodePrinter's
        if not any(isinstance(node, sp.re) for node in iterargs(expr)):
            return expr  # (its walk rebuilds nothing then: the expression itself)
        return super()._handle_UnevaluatedExpr(expr)


_MPMATH_PRINTER: _RememberingMpmathPrinter | None = None


def mpmath_printer() -> _RememberingMpmathPrinter:
    """The process's printer for ``sympy.lambdify(..., modules="mpmath", printer=...)``:
    the code lambdify's own printer writes, character for character."""
    global _MPMATH_PRINTER
    if _MPMATH_PRINTER is None:
        _MPMATH_PRINTER = _RememberingMpmathPrinter()
    return _MPMATH_PRINTER


#: (sum, order) -> its terms in the order a printer writes them, for this process
_TERMS: dict[tuple, tuple] = {}


def ordered_terms(printer, expr, order=None) -> list:
    """``Printer._as_ordered_terms``: the terms of a sum in the order the printer writes them,
    remembered per process for every printer that asks (this module's code printer and the
    report's text, :func:`derive.proof.reader.fmt`, print many of the same sums). The order
    ``as_ordered_terms`` gives depends on the sum and the order's name alone; the orders that
    do not ask it ('old', 'none') are the Printer's own."""
    order = order or printer.order
    if order in ("old", "none"):
        return Printer._as_ordered_terms(printer, expr, order)
    key = (expr, order)
    terms = _TERMS.get(key)
    if terms is None:
        if len(_TERMS) >= _MEMORY:
            _TERMS.clear()
            _TERM_DATA.clear()
        terms = _TERMS[key] = tuple(as_ordered_terms(expr, order))
    return list(terms)


#: term -> what ``Expr.as_terms`` reads of it (its coefficient, the bases and exponents of
#: its factors, its non-commutative part), for this process
_TERM_DATA: dict[sp.Basic, tuple] = {}


def _term_data(term: sp.Basic) -> tuple:
    """One term's part of ``Expr.as_terms`` (SymPy 1.13-1.14), line for line: the complex
    coefficient as (re, im), {base: exponent} of its commutative factors, their bases in the
    order ``as_terms`` adds them to its set of generators, and its non-commutative factors.
    It depends on the term alone, so it is remembered per term."""
    data = _TERM_DATA.get(term)
    if data is None:
        coeff, rest = term.as_coeff_Mul()
        coeff = _complex(coeff)
        cpart: dict[sp.Basic, Any] = {}
        bases: list[sp.Basic] = []
        ncpart: list[sp.Basic] = []
        if rest is not sp.S.One:
            for factor in sp.Mul.make_args(rest):
                if factor.is_number:
                    try:
                        coeff *= complex(factor)
                    except (TypeError, ValueError):
                        pass
                    else:
                        continue
                if factor.is_commutative:
                    base, exp = decompose_power(factor)
                    cpart[base] = exp
                    bases.append(base)
                else:
                    ncpart.append(factor)
        data = _TERM_DATA[term] = ((coeff.real, coeff.imag), cpart, tuple(bases), tuple(ncpart))
    return data


#: expression -> its printing precedence, for this process
_PRECEDENCE: dict[sp.Basic, int] = {}


def _precedence(item: Any) -> int:
    """``sympy.printing.precedence.precedence(item)``, remembered per process for a compound
    expression (a function of the expression alone: its class, and for a product whether
    it can extract a minus sign, the costly part, asked for every factor printed)."""
    if not isinstance(item, sp.Basic) or not item.args:
        return precedence(item)
    return remembered(_PRECEDENCE, item, precedence)


#: rational coefficient -> complex(it) (SymPy's evalf to 15 digits, then floats), per process
_COMPLEX: dict[sp.Rational, complex] = {}


def _complex(coeff: sp.Basic) -> complex:
    """``complex(coeff)``, remembered per process for a rational (the coefficients of a
    sum's terms repeat: 1, -1, 2, 1/2, ...; SymPy converts each through evalf)."""
    if not isinstance(coeff, sp.Rational):
        return complex(coeff)
    return remembered(_COMPLEX, coeff, complex)


def remembered(table: dict, key: Any, compute: Callable[[Any], Any]) -> Any:
    """``compute(key)``, kept in ``table`` for this process (a table of values never None,
    started afresh at :data:`_MEMORY` entries: a long run, the mutants, does not grow it
    without bound); the per-process memos of the printers and of the claims' sampling."""
    value = table.get(key)
    if value is None:
        if len(table) >= _MEMORY:
            table.clear()
        value = table[key] = compute(key)
    return value


def as_ordered_terms(expr: sp.Basic, order: Any = None) -> list:
    """``expr.as_ordered_terms(order)``: for a sum (of class Add), the same steps as SymPy's
    (1.13-1.14: the special case of a positive number and a negative multiple, then the
    terms sorted by ``Expr._parse_order``'s key over ``as_terms``' monomials), with each
    term's part of ``as_terms`` remembered (:func:`_term_data`); its generators are sorted
    from the same set, filled in the same order, so ties (if any) fall alike. Anything else
    (another class, an Order term): SymPy's own."""
    if type(expr) is not sp.Add:
        return expr.as_ordered_terms(order=order)
    args = sp.Add.make_args(expr)
    if order is None:
        # Spot the special case of Add(Number, Mul(Number, expr)) with the first number
        # positive and the second number negative (as_ordered_terms' own test)
        def key(x):
            return not isinstance(x, (Number, NumberSymbol))

        add_args = sorted(args, key=key)
        if (
            len(add_args) == 2
            and isinstance(add_args[0], (Number, NumberSymbol))
            and isinstance(add_args[1], sp.Mul)
        ):
            mul_args = sorted(sp.Mul.make_args(add_args[1]), key=key)
            if (
                len(mul_args) == 2
                and isinstance(mul_args[0], Number)
                and add_args[0].is_positive
                and mul_args[0].is_negative
            ):
                return add_args
    if any(term.is_Order for term in args):
        return expr.as_ordered_terms(order=order)
    data = [_term_data(term) for term in args]
    gens: set = set()
    for d in data:
        for base in d[2]:
            gens.add(base)
    indices = {g: i for i, g in enumerate(sorted(gens, key=default_sort_key))}
    k = len(indices)
    if order is None or order == "lex":
        # _parse_order's key for lex (monomial_key("lex") is the monomial itself): the
        # negated monomial, the non-commutative factors' sort keys, the coefficient; its
        # entries are integers (decompose_power's exponents), negated here as it negates them
        keyed = []
        for term, ((re, im), cpart, _, ncpart) in zip(args, data, strict=True):
            monom = [0] * k
            for base, exp in cpart.items():
                monom[indices[base]] = -exp
            nc = tuple([e.sort_key(order=order) for e in ncpart])
            keyed.append(((tuple(monom), nc, ((bool(im), im), (re, im))), term))
        return [term for _, term in sorted(keyed, key=_first)]
    sort_key, reverse = Expr._parse_order(order)
    terms = []
    for term, (coeff, cpart, _, ncpart) in zip(args, data, strict=True):
        monom = [0] * k
        for base, exp in cpart.items():
            monom[indices[base]] = exp
        terms.append((term, (coeff, tuple(monom), ncpart)))
    return [term for term, _ in sorted(terms, key=sort_key, reverse=reverse)]


def _first(pair: tuple) -> Any:
    return pair[0]


#: Expressions the printer remembers at most (their subexpressions with them): a process
#: checking many claims (the mutation run) forgets them all and starts afresh.
_MEMORY = 20_000
#: The one printer of :func:`lambdified` in this process, and the globals of the functions it
#: compiles (lambdify's own for ``modules="numpy"``: NumPy and its translations).
_PRINTER: _RememberingPrinter | None = None
_NAMESPACE: dict[str, Any] = {}
#: (arguments, expression) -> the compiled function, for this process
_MEMO: dict[tuple, Callable] = {}
#: Nodes whose code lambdify writes after rewriting the expression (derivatives' Subs,
#: implemented or undefined functions, unevaluated real parts): left to lambdify itself.
_REWRITTEN = (sp.Subs, sp.Derivative, sp.UnevaluatedExpr, AppliedUndef)


def lambdified(args: Any, expr: Any) -> Callable:
    """``sympy.lambdify(args, expr, modules="numpy")``, compiled once per process."""
    global _PRINTER
    key = (_frozen(args), _frozen(expr))
    fn = _MEMO.get(key)
    if fn is None:
        if _PRINTER is None:
            _PRINTER = _RememberingPrinter()
            _NAMESPACE.update(numpy_namespace())
        fn = _MEMO[key] = _compiled(args, expr) or sp.lambdify(
            args, expr, modules="numpy", docstring_limit=0, printer=_PRINTER
        )
    return fn


def numpy_namespace() -> dict[str, Any]:
    """The globals ``lambdify`` gives a function for ``modules="numpy"``, built as its
    ``_import("numpy")`` builds them (``I``; ``import numpy; from numpy import *; from
    numpy.linalg import *``; its translations and ``Abs``; ``builtins`` and ``range``),
    except the submodules numpy imports on first access (``numpy.testing``, ``numpy.f2py``,
    ``ma``, ...: ``from numpy import *`` imports them, 0.045 s of CPU), which no printed
    code names: every other name is bound to the same object."""
    import builtins

    lam = sys.modules["sympy.utilities.lambdify"]  # the module, not the function
    _, default, translations, _ = lam.MODULES["numpy"]
    namespace: dict[str, Any] = {**default, "numpy": np}
    loaded = vars(np)  # a lazily imported submodule is not here until first accessed
    namespace.update({name: loaded[name] for name in np.__all__ if name in loaded})
    namespace.update({name: getattr(np.linalg, name) for name in np.linalg.__all__})
    for sympy_name, numpy_name in translations.items():
        namespace[sympy_name] = namespace[numpy_name]
    namespace.setdefault("Abs", abs)
    namespace.update({"builtins": builtins, "range": range})
    return namespace


def _compiled(args: Any, expr: Any) -> Callable | None:
    """The function ``lambdify`` writes for a list of symbols and lists of symbols (each a
    safe Python name, no Dummy) and expressions built of plain SymPy nodes: the same
    signature, the same unpacking of a vector argument, the same ``return`` line printed by
    the same printer, compiled without lambdify's preprocessing, which changes nothing in
    that case. None: anything else (lambdify then compiles it)."""
    if not isinstance(args, (list, tuple)):
        return None
    params, body = [], []
    for i, arg in enumerate(args):
        if _plain(arg):
            params.append(arg.name)
        elif isinstance(arg, (list, tuple)) and all(_plain(a) for a in arg):
            params.append(f"_arg{i}")
            body.append(f"[{', '.join(a.name for a in arg)}] = _arg{i}")
        else:
            return None
    text = _code(expr)
    if text is None:
        return None
    if "\n" in text:
        text = f"({text})"
    body.append(f"return {text}")
    source = f"def _lambdifygenerated({', '.join(params)}):\n" + "".join(
        f"    {line}\n" for line in body
    )
    for module, names in _PRINTER.module_imports.items():
        for name in names:
            if name not in _NAMESPACE:
                exec(f"from {module} import {name}", {}, _NAMESPACE)  # noqa: S102 - lambdify's own
    local: dict[str, Any] = {}
    exec(compile(source, "<lambdified>", "exec"), _NAMESPACE, local)  # noqa: S102
    return local["_lambdifygenerated"]


def _plain(arg: Any) -> bool:
    return (
        isinstance(arg, sp.Symbol)
        and not isinstance(arg, sp.Dummy)
        and arg.name.isidentifier()
        and not keyword.iskeyword(arg.name)
        and not arg.name.startswith("_")
    )


def _code(expr: Any) -> str | None:
    """lambdify's text of ``expr`` (an expression, a matrix, or lists and tuples of them), or
    None where lambdify would rewrite it first."""
    if isinstance(expr, sp.MatrixBase):
        expr = sp.ImmutableMatrix(expr)
    if isinstance(expr, sp.Basic):
        has_re = False
        for node in iterargs(expr):  # one walk for both questions (has() walks once per call)
            if isinstance(node, _REWRITTEN):
                return None
            has_re = has_re or isinstance(node, sp.re)
        _PRINTER.plain = not has_re
        try:
            return _PRINTER.doprint(expr)
        finally:
            _PRINTER.plain = False
    if isinstance(expr, (list, tuple)):
        if isinstance(expr, tuple) and not expr:
            return "()"
        parts = [_code(e) for e in expr]
        if any(p is None for p in parts):
            return None
        left, right = ("[", "]") if isinstance(expr, list) else ("(", ",)")
        return left + ", ".join(parts) + right
    return None


__all__ = ["lambdified"]


def real_values(values: Any, n: int) -> np.ndarray:
    """Values of lambdified expressions as an (expressions, n) float array: a complex value
    (a sqrt of a negative number spelled with SymPy's I, say) is NaN there, never cast to
    its real part and never compared (the callers read a NaN as "not real or undefined at
    that point", which is evidence of its own)."""
    arr = np.array([np.broadcast_to(np.asarray(v, dtype=complex), (n,)) for v in values])
    arr = arr.reshape(len(values), n)
    return np.where(np.abs(arr.imag) > 1e-12, np.nan, arr.real)
