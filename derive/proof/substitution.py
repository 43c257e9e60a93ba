"""Numbers put into expressions exactly as ``subs`` would, without its search.

:func:`substituted` is ``expr.subs(at)`` for a mapping of symbols to numbers: exact
rationals at once by ``xreplace``, floats one symbol at a time in ``subs``'s own order (the
order is part of the rounding the numbers carry), a sum term by term while ``Add``
provably keeps its terms; :func:`expanded_form` is ``sp.expand`` without its walk where
every default hint leaves the expression as it is. The stability checks of
:mod:`derive.proof.stability` and :mod:`derive.checker.stability_claims` put the loops'
numbers in through them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import sympy as sp
from sympy.core.sorting import _nodes, default_sort_key, ordered

from derive.algebra.symbols import flattened_apart


def substituted(expr: sp.Basic, at: Mapping, memos: dict | None = None) -> sp.Basic:
    """``expr.subs(at)``; by ``xreplace`` (no search for subexpressions, several times
    faster) when every key is a symbol and every value a number, where the two give the same
    expression: exact rationals all at once; floats one at a time, in the order ``subs``
    takes them (that order is part of the rounding the numbers carry).

    Each subtree is replaced once per number (:func:`_replaced`), across the terms and the
    entries of ``expr``; ``memos``, a dict the caller keeps, extends that record to several
    calls (a loop at Section V's values and at the same values with d = 0): what replacing
    a symbol by a number makes of a subtree depends on neither the other numbers nor the
    call."""
    pairs = [(k, sp.sympify(v)) for k, v in at.items()]
    if not all(k.is_Symbol and v.is_Number for k, v in pairs):
        return expr.subs(at)
    if all(v.is_Rational for _, v in pairs):
        return expr.xreplace(dict(pairs))
    new = dict(pairs)
    order = list(ordered(new, default=False, keys=(lambda x: -_nodes(x), default_sort_key)))
    if memos is None:
        memos = {}  # per symbol and number, what replacing it made of each subtree
    if isinstance(expr, sp.MatrixBase):
        entries = [_in_turn(e, new, order, memos) for e in expr]
        if all(a is b for a, b in zip(entries, expr, strict=True)):
            return expr
        return expr._new(expr.rows, expr.cols, entries)
    return _in_turn(expr, new, order, memos)


def _in_turn(expr: sp.Basic, new: Mapping, order: Sequence[sp.Symbol], memos: dict) -> sp.Basic:
    """One entry of a matrix with the symbols of ``order`` replaced one after the other (see
    :func:`substituted`; the matrix's ``xreplace`` is its entries'). A key the entry does not
    hold is skipped: replacing a symbol by a number removes symbols and never brings one in,
    so a key absent at the start is absent at its turn, where ``xreplace`` would return the
    entry unchanged after a walk of all of it (and ``has`` would have walked it twice).

    A sum is taken term by term (:func:`_sum_in_turn`) while that is provably the same."""
    held = expr.atoms(sp.Symbol)  # bound symbols too: xreplace replaces those as well
    steps = [(k, new[k]) for k in order if k in held]
    if expr.is_Add:
        out = _sum_in_turn(expr, steps, memos)
        if out is not None:
            return out
    return _steps(expr, steps, memos)


_BASIC_XREPLACE = sp.Basic._xreplace


def _replaced(expr: sp.Basic, rule: Mapping, memo: dict | None = None) -> sp.Basic:
    """``expr.xreplace(rule)``, node for node as SymPy's ``Basic._xreplace`` builds it (a
    node that is a key is its value; else its arguments are replaced, and the node is
    rebuilt by ``node.func(*args)`` exactly where one of them changed), with each distinct
    subtree replaced once: a subtree that occurs again (the denominator of every term of a
    loop's row) is the same expression, and so is what replacing in it gives.

    ``memo`` (subtree -> (replaced, changed)) is that record, passed in to be shared by every
    call with the same ``rule``: :func:`substituted` keeps one per symbol and number for all
    the terms and entries it replaces that symbol in (the mass matrix's determinant in the denominators of
    every row of an (e, z) loop is rebuilt once per number, not once per term)."""
    if expr.is_Atom:
        return expr.xreplace(rule)
    if memo is None:
        memo = {}

    def walk(node):
        hit = memo.get(node)
        if hit is not None:
            return hit
        if node in rule:
            out = (rule[node], True)
        else:
            args, changed = [], False
            for a in node.args:
                if getattr(type(a), "_xreplace", None) is _BASIC_XREPLACE:
                    a, hit = walk(a)
                    changed |= hit
                elif getattr(a, "_xreplace", None) is not None:  # a class of its own
                    a, hit = a._xreplace(rule)
                    changed |= hit
                args.append(a)
            out = (node.func(*args), True) if changed else (node, False)
        memo[node] = out
        return out

    return walk(expr)[0]


def _sum_in_turn(expr: sp.Add, steps: Sequence[tuple], memos: dict) -> sp.Basic:
    """The sum ``expr`` with the steps' symbols replaced one after the other: each step term
    by term, the sum rebuilt only where that may change its terms.

    ``Add(*terms)`` keeps its terms as they are (sorted; ``Add.flatten``) when there are at
    least two, each commutative and none a number, a sum, an Order, a matrix or tensor
    expression or a power of a number (those flatten merges, splits or evaluates), and no
    two share their non-numeric part (those it merges into one term: their coefficients
    summed in the order of its arguments, which the rounding of floats depends on). While
    that holds, the sum rebuilt at a step has exactly the terms replaced so far, and the
    next step replaces in each of them independently (``xreplace`` of a sum is the sum of
    its arguments' ``xreplace``), so the sum need not be built. A step after which it does
    not hold is taken as before on the sum of the terms it started from (the sum the
    step-by-step replacement holds there), and the next steps go on from its result.
    A sum's constructor postprocessors are those of its arguments' classes (matrix and
    tensor expressions), which no such term is; unevaluated construction keeps the
    step-by-step way throughout."""
    from sympy.core.parameters import global_parameters

    if not global_parameters.evaluate:
        return _steps(expr, steps, memos)
    current: sp.Basic = expr  # the sum as built, while terms is None
    terms = None
    for n, (k, v) in enumerate(steps):
        if terms is None:
            if not (current.is_Add and _plain_terms(current.args)):
                return _steps(current, steps[n:], memos)
            terms = list(current.args)
            holds = [t.atoms(sp.Symbol) for t in terms]
        rule, memo = {k: v}, _memo(memos, k, v)
        replaced = [
            _replaced(t, rule, memo) if k in h else t for t, h in zip(terms, holds, strict=True)
        ]
        if _plain_terms(replaced):
            terms = replaced
            continue
        before = sp.Add(*terms)  # the sum the step-by-step way holds before this step
        if not (before.is_Add and set(before.args) == set(terms)):
            return None
        current, terms = _replaced(before, rule, memo), None
    if terms is None:
        return current
    if all(a is b for a, b in zip(terms, expr.args, strict=True)):
        return expr
    out = sp.Add(*terms)
    return out if out.is_Add and set(out.args) == set(terms) else None


def _steps(expr: sp.Basic, steps: Sequence[tuple], memos: dict) -> sp.Basic:
    """``expr`` with each step's symbol replaced in turn, in the whole expression."""
    for k, v in steps:
        expr = _replaced(expr, {k: v}, _memo(memos, k, v))
    return expr


def _memo(memos: dict, k: sp.Symbol, v: sp.Number) -> dict:
    """The record of :func:`_replaced` for replacing k by v (a Float by its value and its
    precision: SymPy's ``==`` tells Float('0.5', 15) from Float('0.5', 30), and a Float
    from an Integer by its type)."""
    return memos.setdefault((k, type(v), v), {})


def _plain_terms(terms: Sequence[sp.Basic]) -> bool:
    """Do the terms satisfy :func:`_sum_in_turn`'s conditions (Add keeps them as they are)?"""
    if len(terms) < 2:
        return False
    seen = set()
    for t in terms:
        if t.is_Number or t.is_Add or flattened_apart(t):
            return False
        if t.is_Pow:
            b, e = t.as_base_exp()
            if b.is_Number:
                return False
        rest = t.as_coeff_Mul()[1] if t.is_Mul else t
        if rest in seen:
            return False
        seen.add(rest)
    return True


def expanded_form(expr: sp.Basic) -> sp.Basic:
    """``sp.expand(expr)``; ``expr`` itself, without expand's walk, where every hint that
    ``expand`` applies by default leaves each node equal to itself (:func:`_expands_to_itself`),
    so that ``Expr._expand_hint`` returns ``expr`` unchanged: the rows of a loop, already
    expanded, and those rows at numbers."""
    if _expands_to_itself(expr):
        return expr
    return sp.expand(expr)


def _expands_to_itself(expr: sp.Basic) -> bool:
    """Is ``expr`` an atom, or a sum of terms (or one term) that ``expand`` leaves as they
    are? A term is a product of a number (a float, a rational; an integer where there is a
    denominator sum), symbols and sin/cos of symbols to integer powers, and at most one
    1/P, P a sum of integer multiples of products of symbols to positive powers; with 1/P
    no other negative power. Then, node by node (SymPy 1.13-1.14): ``_eval_expand_mul``
    splits the term by ``fraction`` into n/d with d = P or a product of powers of symbols
    and sin/cos (n/d rebuilds the term; a rational's denominator would join P as 2*P and be
    distributed: excluded), and finds no sum among the factors; ``_eval_expand_multinomial``
    changes P**-1 only for exponents below -1; power_base and power_exp need a product base
    or a sum exponent; log needs a log; P's own terms are such products. The atoms are
    numbers, symbols, sin and cos of symbols, which define none of these hints."""
    if expr.is_Atom:
        return True
    terms = expr.args if expr.is_Add else (expr,)
    return all(_term_expands_to_itself(t) for t in terms)


def _term_expands_to_itself(t: sp.Basic) -> bool:
    factors = sp.Mul.make_args(t)
    sums = [f for f in factors if f.is_Pow and f.base.is_Add]
    if len(sums) > 1:
        return False
    if sums:
        den = sums[0]
        if den.exp != -1 or not all(_integer_monomial(m) for m in den.base.args):
            return False
    for f in factors:
        if sums and f is sums[0]:
            continue
        if f.is_Number:
            if not (f.is_Float or f.is_Rational) or (sums and not (f.is_Float or f.is_Integer)):
                return False
            continue
        b, k = f.as_base_exp()
        plain = b.is_Symbol or (isinstance(b, (sp.sin, sp.cos)) and b.args[0].is_Symbol)
        if not (plain and k.is_Integer) or (sums and k < 0):
            return False
    return True


def _integer_monomial(m: sp.Basic) -> bool:
    """An integer times symbols to positive integer powers (a term of a denominator sum)."""
    for f in sp.Mul.make_args(m):
        if f.is_Integer:
            continue
        b, k = f.as_base_exp()
        if not (b.is_Symbol and k.is_Integer and k > 0):
            return False
    return True
