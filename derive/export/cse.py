"""SymPy's ``cse(exprs, order="canonical")``, the same result with less repeated work.

The export translates ``sympy.cse``'s replacements and reduced expressions into CasADi, so
the files in ``generated/`` follow every detail of that result (which subexpressions are
pulled out, in which order, how each is written). :func:`cse` is SymPy 1.14's algorithm
(``opt_cse``, ``match_common_args``, ``tree_cse``) step for step, for lists of ordinary
expressions (no matrices, no ``ignore``, no pre/postprocessing: what ``to_casadi`` passes);
it returns the same replacements and reduced expressions, node for node
(``tests/test_export_cse.py`` compares the two on every exported function).

What it saves: the per-node results that depend on the node alone (whether it could
extract a minus sign and its negation, the commutative part of a product, the canonical
order of a sum's or product's arguments) are computed once per process, keyed by the
expression itself, instead of once per spec that contains it (the controllers share most
of their subexpressions); the ordered sets of ``match_common_args`` are plain dicts; and
the sort of ``tree_cse``'s canonical order is one stable sort on (node count, sort key),
which is what ``sympy.ordered`` computes with its default keys; the sums and products the
rebuild forms, where SymPy's flatten would only sort their arguments (nothing to collect,
combine or distribute: :func:`derive.algebra.symbols.construct`), are those sorted
arguments.

Anything else (a node type outside :data:`_PLAIN`, or a Float) goes to ``sympy.cse`` itself.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence

import sympy as sp
from sympy.core.exprtools import decompose_power
from sympy.core.parameters import global_parameters
from sympy.core.sorting import default_sort_key
from sympy.utilities.iterables import numbered_symbols

from derive.algebra.symbols import construct as _construct

Add, Mul, Pow, Basic = sp.Add, sp.Mul, sp.Pow, sp.Basic
NEG_ONE = sp.S.NegativeOne

#: the node types :func:`cse` handles itself (functions: sympy.Function applications; no
#: Float, whose equal values need not have equal sort keys)
_PLAIN = (sp.Add, sp.Mul, sp.Pow, sp.Symbol, sp.Number, sp.NumberSymbol, sp.Function)


class Unevaluated:
    """SymPy's ``cse_main.Unevaluated``: a node by its function and arguments, compared by
    identity (two of them are the same subexpression only if they are the same object)."""

    __slots__ = ("func", "args")

    def __init__(self, func, args):
        self.func = func
        self.args = args


# ---- per-process memos, keyed by the expression itself -------------------------------
_NEG: dict = {}  # expr -> its negation (the non-atomic one) if it could extract -1, else None
_POWNEG: dict = {}  # Pow -> Pow(base, -exp) if exp could extract -1, else None
_CNC: dict = {}  # Mul -> (args_cnc(cset=False): c, nc)
_CMUL: dict = {}  # Mul -> Mul(*c)
_ORDER: dict = {}  # Add/Mul -> its arguments in tree_cse's canonical order (a list)
_SORTKEY: dict = {}  # expr -> (_nodes(expr), default_sort_key(expr))
_NODES: dict = {}  # expr -> _nodes(expr)


def _negation(expr):
    try:
        return _NEG[expr]
    except KeyError:
        pass
    neg = None
    if _add_minus(expr) if isinstance(expr, Add) else _arg_minus(expr):
        neg = _negated_sum(expr) if isinstance(expr, Add) else -expr
        if neg.is_Atom:
            neg = None
    _NEG[expr] = neg
    return neg


_NEGSUM: dict = {}  # Add -> Add(*[-t for t in its terms])


def _negated_sum(expr):
    """``Add(*[-t for t in expr.args])`` (by :func:`derive.algebra.symbols.construct`), remembered: also ``-expr``
    when flatten distributes (Add.__neg__ is Mul(-1, expr), which flatten writes
    Add(*[_keep_coeff(-1, t)]), and _keep_coeff(-1, t) is -t)."""
    try:
        return _NEGSUM[expr]
    except KeyError:
        out = _NEGSUM[expr] = _construct(Add, [-t for t in expr.args])
        return out


# ---- Add.could_extract_minus_sign, its sort-key tie-break computed lazily -----------------
def _arg_minus(a) -> bool:
    """``a.could_extract_minus_sign()``; for a product with a nonzero rational coefficient
    (then a != -a) or none at all (then False either way) without forming -a."""
    if a.is_Mul:
        c = a.args[0]
        if c.is_Rational:
            return bool(c.is_extended_negative)
        if not c.is_Number:
            return False
    return a.could_extract_minus_sign()


def _add_minus(expr) -> bool:
    """``expr.could_extract_minus_sign()`` of an Add (SymPy's _could_extract_minus_sign):
    more terms with a minus sign than without, or as many and
    ``expr.sort_key() < (-expr).sort_key()``, compared term by term as the tuples are,
    each term's key computed only when the earlier ones tie."""
    negative = sum(1 for a in expr.args if _arg_minus(a))
    positive = len(expr.args) - negative
    if positive != negative:
        return positive < negative
    if global_parameters.distribute:
        first = _first_term_alone(expr)
        if first is not None:
            # -expr's first term is -first (below), and the two keys differ: decided there
            return bool(_dsk(first) < _dsk(-first))
    other = _negated_sum(expr) if global_parameters.distribute else -expr
    if not isinstance(other, Add):
        return bool(expr.sort_key() < other.sort_key())
    # Expr.sort_key of an Add: (class_key, (n, keys of as_ordered_terms), 1's key, 1), the
    # first and last two alike for both
    mine, theirs = _ordered_terms(expr), _ordered_terms(other)
    if len(mine) != len(theirs):
        return len(mine) < len(theirs)
    for a, b in zip(mine, theirs, strict=True):
        ka, kb = _dsk(a), _dsk(b)
        if ka != kb:
            return bool(ka < kb)
    return False


def _first_term_alone(expr):
    """The first of ``expr.as_ordered_terms()`` (:func:`_ordered_terms`) when no term of
    ``expr`` is a number and no other term has its monomial (Expr.as_terms: the powers of
    the factors that are no numbers), else None.

    Then the first of ``(-expr).as_ordered_terms()`` is ``-first``: -expr's terms are -t for
    the terms t of expr (``_negated_sum``), each with t's monomial and the opposite complex
    coefficient, over the same generators; as_ordered_terms sorts by (monomial, then the
    coefficient), so only terms of one monomial can change places, and -first's monomial
    is the least of all and no other term's. No term is a number, so neither sum is a
    number and a product, the one pair as_ordered_terms does not sort. The sort keys of
    ``first`` and ``-first`` (Expr.sort_key: the class, the parts, the exponent, the
    coefficient) differ in the rational coefficient alone, so :func:`_add_minus`'s term by
    term comparison ends at them; -expr's ordered terms are not needed, nor -expr itself."""
    if any(isinstance(a, _NUMBERS) for a in expr.args):
        return None
    terms = _as_terms(expr)
    least = min(terms, key=_TERM_KEY)
    monom = least[1][1:]
    if sum(1 for _, (_, m, nc) in terms if (m, nc) == monom) != 1:
        return None
    return least[0]


_DSK: dict = {}  # expr -> default_sort_key(expr)
_COMPLEX: dict = {}  # number -> complex(number)
_FACTOR: dict = {}  # factor -> its part in Expr.as_terms
_TERM_KEY = Add._parse_order(None)[0]  # as_ordered_terms' key for order=None
_NUMBERS = (sp.Number, sp.NumberSymbol)


def _dsk(e):
    """``default_sort_key(e)``, remembered per node; for a sum, product, power or function
    application by :func:`_expr_sort_key` (whose parts come from these memos too)."""
    try:
        return _DSK[e]
    except KeyError:
        pass
    if type(e).sort_key is _EXPR_SORT_KEY and not e.is_Atom:
        out = _expr_sort_key(e)
    else:
        out = default_sort_key(e)
    _DSK[e] = out
    return out


_EXPR_SORT_KEY = sp.Expr.sort_key  # a class that does not override it: Expr.sort_key's steps


def _expr_sort_key(e):
    """``Expr.sort_key(e)`` of SymPy 1.14, step for step: (class key of the core, (number
    of its parts, their keys), the exponent's key, the coefficient), the parts of a sum in
    ``as_ordered_terms``' order (:func:`_ordered_terms`), of a product in
    ``as_ordered_factors``' (commutative factors sorted by their keys, then the others),
    each part's key by :func:`_dsk` (SymPy's ``default_sort_key`` of it, remembered)."""
    coeff, expr = e.as_coeff_Mul()
    if expr.is_Pow:
        base, ex = expr.as_base_exp()
        if base is sp.S.Exp1:  # SymPy sorts E**x as exp(x): its own code
            return default_sort_key(e)
        expr = base
    else:
        ex = sp.S.One
    if expr.is_Dummy:
        args = (expr.sort_key(),)
    elif expr.is_Atom:
        args = (str(expr),)
    else:
        if expr.is_Add:
            parts = _ordered_terms(expr)
        elif expr.is_Mul:
            cpart, ncpart = expr.args_cnc()
            cpart.sort(key=_dsk)
            parts = cpart + ncpart
        else:
            parts = expr.args
        args = tuple([_dsk(a) for a in parts])
    return expr.class_key(), (len(args), args), _dsk(ex), coeff


def _complex(n) -> complex:
    try:
        return _COMPLEX[n]
    except KeyError:
        out = _COMPLEX[n] = complex(n)
        return out


def _factor(f):
    """("n", complex(f)) for a number, ("c", base, exp) of decompose_power for a
    commutative factor, ("nc",) otherwise: the steps of as_terms for one factor."""
    try:
        return _FACTOR[f]
    except KeyError:
        pass
    out = None
    if f.is_number:
        try:
            out = ("n", complex(f))
        except (TypeError, ValueError):
            out = None
    if out is None:
        out = ("c", *decompose_power(f)) if f.is_commutative else ("nc",)
    _FACTOR[f] = out
    return out


def _as_terms(expr):
    """``Expr.as_terms()`` of an Add (the same steps, per-factor results remembered)."""
    gens, terms = set(), []
    for term in expr.args:
        coeff, rest = term.as_coeff_Mul()
        coeff = _complex(coeff)
        cpart, ncpart = {}, []
        if rest is not sp.S.One:
            for factor in Mul.make_args(rest):
                part = _factor(factor)
                if part[0] == "n":
                    coeff *= part[1]
                elif part[0] == "c":
                    cpart[part[1]] = part[2]
                    gens.add(part[1])
                else:
                    ncpart.append(factor)
        terms.append((term, ((coeff.real, coeff.imag), cpart, tuple(ncpart))))
    gens = sorted(gens, key=_dsk)
    indices = {g: i for i, g in enumerate(gens)}
    result = []
    for term, (coeff, cpart, ncpart) in terms:
        monom = [0] * len(gens)
        for base, ex in cpart.items():
            monom[indices[base]] = ex
        result.append((term, (coeff, tuple(monom), ncpart)))
    return result


def _ordered_terms(expr) -> list:
    """``expr.as_ordered_terms()`` of an Add (order None; no Order terms here)."""
    add_args = sorted(expr.args, key=lambda x: not isinstance(x, _NUMBERS))
    if len(add_args) == 2 and isinstance(add_args[0], _NUMBERS) and isinstance(add_args[1], Mul):
        mul_args = sorted(Mul.make_args(add_args[1]), key=lambda x: not isinstance(x, _NUMBERS))
        if (
            len(mul_args) == 2
            and isinstance(mul_args[0], sp.Number)
            and add_args[0].is_positive
            and mul_args[0].is_negative
        ):
            return add_args
    return [term for term, _ in sorted(_as_terms(expr), key=_TERM_KEY)]


def _pow_negation(expr):
    try:
        return _POWNEG[expr]
    except KeyError:
        pass
    base, ex = expr.base, expr.exp
    out = Pow(base, -ex) if ex.could_extract_minus_sign() else None
    _POWNEG[expr] = out
    return out


def _cnc(m):
    try:
        return _CNC[m]
    except KeyError:
        out = _CNC[m] = m.args_cnc(cset=False)
        return out


def _c_mul(m, c):
    if c is not None and len(c) == len(m.args) and all(map(operator.is_, c, m.args)):
        return m  # SymPy: m.func(*m.args) == m
    try:
        return _CMUL[m]
    except KeyError:
        out = _CMUL[m] = m.func(*c)
        return out


def _count(e):
    """``sympy.core.sorting._nodes(e)`` (no Floats or Derivatives here), memoized per node."""
    try:
        return _NODES[e]
    except KeyError:
        pass
    args = e.args
    out = 1 + sum(_count(a) for a in args) if args else 1
    _NODES[e] = out
    return out


def _key(e):
    try:
        return _SORTKEY[e]
    except KeyError:
        out = _SORTKEY[e] = (_count(e), _dsk(e))
        return out


def _ordered(seq):
    """``list(sympy.ordered(seq))``: a stable sort on node count, then sort key."""
    if len(seq) < 2:
        return list(seq)
    return sorted(seq, key=_key)


def _canonical_args(expr):
    """The arguments of an Add or Mul in the order tree_cse rebuilds them."""
    try:
        return _ORDER[expr]
    except KeyError:
        pass
    if isinstance(expr, Mul):
        c, nc = expr.args_cnc()
        args = nc if c == [1] else _ordered(c) + nc
    else:
        args = _ordered(expr.args)
    _ORDER[expr] = args
    return args


# ---- opt_cse ---------------------------------------------------------------------------
def _opt_cse(exprs):
    opt_subs = {}
    adds: dict = {}
    muls: dict = {}
    seen = set()
    collapsible = set()

    def find(expr):
        if expr.is_Atom:
            return
        if expr in seen:
            return
        seen.add(expr)
        for a in expr.args:
            find(a)
        neg = _negation(expr)
        if neg is not None:
            opt_subs[expr] = Unevaluated(Mul, (NEG_ONE, neg))
            seen.add(neg)
            expr = neg
        if isinstance(expr, Mul):
            if len(expr.args) == 1:
                collapsible.add(expr)
            else:
                muls[expr] = None
        elif isinstance(expr, Add):
            if len(expr.args) == 1:
                collapsible.add(expr)
            else:
                adds[expr] = None
        elif isinstance(expr, Pow):
            pn = _pow_negation(expr)
            if pn is not None:
                opt_subs[expr] = Unevaluated(Pow, (pn, -1))

    for e in exprs:
        find(e)

    if collapsible:  # never for evaluated expressions; SymPy's topological order otherwise
        from sympy.utilities.iterables import topological_sort

        edges = [(s, s.args[0]) for s in collapsible if s.args[0] in collapsible]
        for e in reversed(topological_sort((collapsible, edges))):
            opt_subs[e] = opt_subs.get(e.args[0], e.args[0])

    commutative_muls: dict = {}
    for m in muls:
        c, nc = _cnc(m)
        if c:
            c_mul = _c_mul(m, c)
            if nc:
                if c_mul == 1:
                    new_obj = m.func(*nc)
                else:
                    new_obj = m.func(c_mul, m.func(*nc), evaluate=False)
                opt_subs[m] = new_obj
            if len(c) > 1:
                commutative_muls[c_mul] = None

    _match_common_args(Add, list(adds), opt_subs)
    _match_common_args(Mul, list(commutative_muls), opt_subs)
    return opt_subs


def _match_common_args(func_class, funcs, opt_subs):
    """SymPy's match_common_args with its FuncArgTracker inlined; ordered sets are dicts
    (insertion-ordered, as SymPy's OrderedSet)."""
    funcs = sorted(funcs, key=lambda f: len(f.args))
    value_numbers: dict = {}
    values: list = []
    arg_to_funcset: list[dict] = []
    func_to_argset: list[dict] = []

    def number(value):
        n = len(value_numbers)
        k = value_numbers.setdefault(value, n)
        if k == n:
            values.append(value)
            arg_to_funcset.append({})
        return k

    for fi, func in enumerate(funcs):
        argset = {}
        for a in func.args:
            k = number(a)
            argset[k] = None
            arg_to_funcset[k][fi] = None
        func_to_argset.append(argset)

    def update(fi, new_args):
        old = func_to_argset[fi]
        for a in old:
            if a not in new_args:
                del arg_to_funcset[a][fi]
        for a in new_args:
            if a not in old:
                arg_to_funcset[a][fi] = None
        func_to_argset[fi] = new_args

    def in_value_order(argset):
        return [values[a] for a in sorted(argset)]

    changed = set()
    for i in range(len(funcs)):
        # functions after i sharing at least two arguments with it, and how many
        argset_i = func_to_argset[i]
        counts: dict = {}
        for a in argset_i:
            for fj in arg_to_funcset[a]:
                if fj > i:
                    counts[fj] = counts.get(fj, 0) + 1
        cands = {
            k: None
            for k in sorted((k for k, v in counts.items() if v >= 2), key=lambda k: (counts[k], k))
        }

        while cands:
            j = next(iter(cands))
            del cands[j]
            set_i, set_j = func_to_argset[i], func_to_argset[j]
            com = {a: None for a in set_i if a in set_j}
            if len(com) <= 1:
                continue
            diff_i = {a: None for a in set_i if a not in com}
            if diff_i:
                com_func = Unevaluated(func_class, in_value_order(com))
                com_num = number(com_func)
                diff_i[com_num] = None
                update(i, diff_i)
                changed.add(i)
            else:
                com_num = number(funcs[i])
            diff_j = {a: None for a in set_j if a not in com}
            diff_j[com_num] = None
            update(j, diff_j)
            changed.add(j)
            # every remaining candidate holding all of com
            it = iter(com)
            first = next(it)
            rest = list(it)
            subset = [
                k
                for k in arg_to_funcset[first]
                if k in cands and all(k in arg_to_funcset[a] for a in rest)
            ]
            for k in subset:
                diff_k = {a: None for a in func_to_argset[k] if a not in com}
                diff_k[com_num] = None
                update(k, diff_k)
                changed.add(k)

        if i in changed:
            opt_subs[funcs[i]] = Unevaluated(func_class, in_value_order(func_to_argset[i]))
        for a in func_to_argset[i]:
            del arg_to_funcset[a][i]


# ---- tree_cse --------------------------------------------------------------------------
def _tree_cse(exprs, opt_subs):
    to_eliminate = set()
    seen = set()
    excluded = set()

    def find(expr):
        if isinstance(expr, Basic):
            if expr.is_Atom:
                if expr.is_Symbol:
                    excluded.add(expr.name)
                return
        elif not isinstance(expr, Unevaluated):
            return
        if expr in seen:
            to_eliminate.add(expr)
            return
        seen.add(expr)
        if expr in opt_subs:
            expr = opt_subs[expr]
        for a in expr.args:
            find(a)

    for e in exprs:
        find(e)

    symbols = (s for s in numbered_symbols(cls=sp.Symbol) if s.name not in excluded)
    replacements = []
    subs = {}

    def rebuild(expr):
        if not isinstance(expr, (Basic, Unevaluated)):
            return expr
        if not expr.args:
            return expr
        if expr in subs:
            return subs[expr]
        orig = expr
        if expr in opt_subs:
            expr = opt_subs[expr]
        if isinstance(expr, (Mul, Add)):
            args = _canonical_args(expr)
        else:
            args = expr.args
        new_args = [rebuild(a) for a in args]
        if isinstance(expr, Unevaluated):
            new_expr = _construct(expr.func, new_args)
        elif args is expr.args and all(map(operator.is_, new_args, args)):
            new_expr = expr  # SymPy: expr.func(*expr.args) == expr
        elif new_args != args:
            new_expr = _construct(expr.func, new_args)
        else:
            new_expr = expr
        if orig in to_eliminate:
            sym = next(symbols)
            subs[orig] = sym
            replacements.append((sym, new_expr))
            return sym
        return new_expr

    return replacements, [rebuild(e) for e in exprs]


#: the SymPy whose ``cse`` this module follows step for step (tests/test_export_cse.py); with
#: any other (pyproject admits 1.13), :func:`cse` is ``sympy.cse`` itself
SYMPY_1_14 = sp.__version__.split(".")[:2] == ["1", "14"]


def plain(exprs) -> bool:
    """Every node an Add, Mul, Pow, function application, symbol or number (no Float):
    what :func:`cse` handles itself. The trees found plain are remembered per process (the
    exported functions share most of their subexpressions: each is walked once)."""
    stack, seen = list(exprs), set()
    while stack:
        e = stack.pop()
        if e in _PLAIN_TREES:
            continue
        if not isinstance(e, _PLAIN) or isinstance(e, sp.Float):
            return False
        if e.args and e not in seen:
            seen.add(e)
            stack.extend(e.args)
    _PLAIN_TREES.update(seen)
    return True


#: the nodes with arguments whose whole tree :func:`plain` found plain
_PLAIN_TREES: set = set()


def cse(
    exprs: Sequence[sp.Expr], is_plain: bool | None = None
) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr]]:
    """``sympy.cse(list(exprs), order="canonical")``: (replacements, reduced expressions).

    ``is_plain``: :func:`plain` of ``exprs`` when the caller knows it."""
    exprs = list(exprs)
    if not SYMPY_1_14 or not (plain(exprs) if is_plain is None else is_plain):
        return sp.cse(exprs, order="canonical")
    return _tree_cse(exprs, _opt_cse(exprs))
