"""derive.export.cse is sympy.cse(exprs, order="canonical"), node for node.

The exported files follow every detail of the CSE result, so the faster copy must return
SymPy's replacements and reduced expressions exactly: same symbols, same trees, same
argument order. Compared on every function every built-in robot exports (the paper's
robot, the other two-wheel robots, the wheel lists), and on seeded random expressions of
the node types they use.
"""

from __future__ import annotations

import random

import pytest
import sympy as sp

from derive.algebra.symbols import _product, _sum, construct, flattened_apart
from derive.export import cse as fast


def _same(a, b) -> bool:
    """Structurally identical: the same class at every node, the same arguments in order."""
    if type(a) is not type(b):
        return False
    if not isinstance(a, sp.Basic) or not a.args:
        return a == b and (not isinstance(a, sp.Basic) or sp.srepr(a) == sp.srepr(b))
    return len(a.args) == len(b.args) and all(map(_same, a.args, b.args))


def _check_adds(exprs) -> None:
    """The pieces cse computes itself for every sum (and its negation) in ``exprs``:
    could_extract_minus_sign, and where its terms tie on signs Expr.as_terms and
    as_ordered_terms."""
    adds, stack = set(), list(exprs)
    while stack:
        e = stack.pop()
        if isinstance(e, sp.Add) and e not in adds:
            adds.update(a for a in (e, -e) if isinstance(a, sp.Add))
        stack.extend(a for a in e.args if a.args)
    for e in adds:
        assert fast._add_minus(e) is e.could_extract_minus_sign(), e
        assert _same(fast._negated_sum(e), -e), e
        if 2 * sum(map(fast._arg_minus, e.args)) == len(e.args):
            assert fast._as_terms(e) == e.as_terms()[0]
            assert all(map(_same, fast._ordered_terms(e), e.as_ordered_terms()))


def _check_sort_keys(exprs) -> None:
    """cse's sort key of every node (its own Expr.sort_key steps, remembered) is SymPy's
    default_sort_key."""
    from sympy.core.sorting import default_sort_key

    seen, stack = set(), list(exprs)
    while stack:
        e = stack.pop()
        if e in seen:
            continue
        seen.add(e)
        assert fast._dsk(e) == default_sort_key(e), e
        stack.extend(e.args)


def _check(exprs) -> None:
    if fast.plain(exprs):
        _check_adds(exprs)
    want_r, want_e = sp.cse(list(exprs), order="canonical")
    got_r, got_e = fast.cse(exprs)
    if fast.plain(exprs):
        _check_sort_keys([*exprs, *got_e, *(x for _, x in got_r)])
    assert len(got_r) == len(want_r)
    for (gs, gx), (ws, wx) in zip(got_r, want_r, strict=True):
        assert _same(gs, ws) and _same(gx, wx), (gs, gx, ws, wx)
    assert len(got_e) == len(want_e)
    for g, w in zip(got_e, want_e, strict=True):
        assert _same(g, w), (g, w)


def test_every_exported_function_of_every_robot(monkeypatch):
    """Every spec to_casadi translates while the nine robots' exports are built."""
    import derive.export.export as export
    from derive.model.control import control_for
    from derive.model.model import derive_model
    from derive.model.robot import builtin_robots
    from derive.pipeline.pipeline import export_files, paper_objects
    from derive.wheels.export import tree
    from derive.wheels.spec import read_wheeled, wheel_list_robots

    seen: list[int] = []

    def checked(exprs, is_plain=None):
        _check(exprs)
        seen.append(len(exprs))
        return fast.cse(exprs, is_plain)

    monkeypatch.setattr(export, "cse", checked)
    monkeypatch.setattr(export, "_BUILT", {})  # none remembered from earlier tests
    for name in [None, *builtin_robots()[1:]]:
        model = derive_model(name)
        ctrl = paper_objects(model) if name is None else control_for(model)
        export_files(model, ctrl)
    for name in wheel_list_robots():
        tree(read_wheeled(name))
    assert len(seen) >= 45  # every robot's functions went through the comparison


X = sp.symbols("x0 x1 a b c d", real=True)  # x0, x1: names cse itself would pick


def _random_expr(rng: random.Random, depth: int) -> sp.Expr:
    if depth == 0 or rng.random() < 0.2:
        return rng.choice([*X, sp.Integer(rng.randint(-3, 3)), sp.Rational(rng.randint(-5, 5), 3)])
    kind = rng.choice(["add", "add", "mul", "mul", "pow", "sin", "cos", "neg"])
    if kind in ("add", "mul"):
        args = [_random_expr(rng, depth - 1) for _ in range(rng.randint(2, 4))]
        return sp.Add(*args) if kind == "add" else sp.Mul(*args)
    if kind == "pow":
        return _random_expr(rng, depth - 1) ** rng.choice([2, 3, -1, -2, sp.Rational(1, 2)])
    if kind == "neg":
        return -_random_expr(rng, depth - 1)
    return (sp.sin if kind == "sin" else sp.cos)(_random_expr(rng, depth - 1))


@pytest.mark.parametrize("seed", range(6))
def test_random_expressions(seed):
    """Shared subexpressions, minus signs, negative powers, repeated products and sums."""
    rng = random.Random(seed)
    base = [_random_expr(rng, 3) for _ in range(4)]
    exprs = []
    for _ in range(8):
        a, b = rng.sample(base, 2)
        exprs.append(sp.expand(rng.choice([a * b, a + b, a - b, a**2 * b, sp.sin(a) * b - a])))
    _check(exprs)


def _tied_sum(rng: random.Random) -> sp.Expr:
    """A sum with as many terms with a minus sign as without (could_extract_minus_sign's
    tie), some terms sharing a monomial (x and sqrt(2) x, pi x), some numbers."""
    factors = [*X, sp.sin(X[2]), sp.cos(X[3]) ** 2, X[4] ** -1]
    numbers = [sp.Integer(1), sp.Integer(2), sp.Rational(3, 5), sp.sqrt(2), sp.pi, sp.I]
    while True:
        terms = []
        for _ in range(rng.choice([2, 4, 6])):
            monomial = sp.Mul(*rng.sample(factors, rng.randint(0, 3)))
            terms.append(rng.choice(numbers) * monomial)
        half = len(terms) // 2
        signs = [-1] * half + [1] * (len(terms) - half)
        rng.shuffle(signs)
        e = sp.Add(*[c * t for c, t in zip(signs, terms, strict=True)])
        if isinstance(e, sp.Add) and 2 * sum(map(fast._arg_minus, e.args)) == len(e.args):
            return e


def _add_minus_term_by_term(e: sp.Add) -> bool:
    """_add_minus's comparison of every ordered term of e and of -e (no shortcut)."""
    mine, theirs = fast._ordered_terms(e), fast._ordered_terms(fast._negated_sum(e))
    if len(mine) != len(theirs):
        return len(mine) < len(theirs)
    for a, b in zip(mine, theirs, strict=True):
        if fast._dsk(a) != fast._dsk(b):
            return bool(fast._dsk(a) < fast._dsk(b))
    return False


@pytest.mark.parametrize("seed", range(4))
def test_a_tied_sums_sign_from_its_first_term(seed):
    """_add_minus on a tie decides by the first ordered term alone where that term's
    monomial is no other's (_first_term_alone): SymPy's could_extract_minus_sign, and the
    comparison of all of e's and -e's ordered terms, on seeded sums where it applies and
    where it does not (a shared monomial, a number term)."""
    rng = random.Random(500 + seed)
    alone = declined = 0
    for _ in range(60):
        e = _tied_sum(rng)
        first = fast._first_term_alone(e)
        if first is None:
            declined += 1
        else:
            alone += 1
            assert _same(first, fast._ordered_terms(e)[0]), e
            assert _same(fast._ordered_terms(fast._negated_sum(e))[0], -first), e
        assert fast._add_minus(e) is e.could_extract_minus_sign() is _add_minus_term_by_term(e)
    assert alone >= 10 and declined >= 10  # both routes taken


def test_other_nodes_go_to_sympy():
    """A Float or a Piecewise: SymPy's own cse (the same result by construction)."""
    x, y = X[2], X[3]
    exprs = [sp.Float(1.5) * (x + y) ** 2 + x + y, sp.Piecewise((x + y, x > 0), (y, True))]
    _check(exprs)


def test_another_sympy_gets_sympys_own_cse(monkeypatch):
    """The copy follows SymPy 1.14 only: under any other version cse is sympy.cse itself."""
    x, y = sp.symbols("x_cse_v y_cse_v")
    exprs = [sp.sin(x + y) * (x + y), sp.cos(x + y) + (x + y) ** 2]
    calls = []
    monkeypatch.setattr(fast, "_opt_cse", lambda e: calls.append(e) or {})
    monkeypatch.setattr(fast, "SYMPY_1_14", False)
    assert fast.cse(exprs) == sp.cse(exprs, order="canonical") and not calls
    monkeypatch.setattr(fast, "SYMPY_1_14", True)
    fast.cse(exprs)
    assert calls  # and the copy itself under 1.14


@pytest.mark.parametrize("seed", range(3))
def test_rebuilt_sums_and_products_are_sympys(seed):
    """The rebuild's sums and products (sorted where flatten only sorts, else SymPy's own
    constructor) are Add(*args) and Mul(*args) node for node, on seeded argument lists
    with numbers, nested products and sums, repeated bases and -1 times a sum."""
    rng = random.Random(1000 + seed)
    pool = [_random_expr(rng, 2) for _ in range(12)] + list(X)
    pool += [sp.Integer(-1), sp.Integer(2), sp.Rational(-3, 2), sp.S.One, sp.S.Zero]
    fast_paths = 0
    for _ in range(300):
        args = [rng.choice(pool) for _ in range(rng.randint(1, 4))]
        if rng.random() < 0.2:
            args = [sp.Integer(-1), sp.Add(*rng.sample(pool[:12], 2))]
        for func in (sp.Add, sp.Mul):
            want = func(*args)
            got = construct(func, list(args))
            assert _same(got, want), (func, args, got, want)
            fast_paths += (_sum if func is sp.Add else _product)(list(args)) is not None
    assert fast_paths > 200


def test_construct_leaves_what_flatten_treats_apart_to_sympy():
    """A sum with zoo is zoo (flatten absorbs the other terms), and accumulation bounds are
    flatten's number part: construct declines them and SymPy's constructor builds the node."""
    x, y = sp.symbols("x y", real=True)
    for args in ([x, sp.zoo], [y, x, sp.zoo], [x, sp.AccumBounds(x, x + 1)]):
        for func in (sp.Add, sp.Mul):
            assert sp.srepr(construct(func, args)) == sp.srepr(func(*args)), (func, args)
    assert flattened_apart(sp.zoo) and flattened_apart(sp.AccumBounds(x, x + 1))
    assert not flattened_apart(x) and not flattened_apart(2 * x * y)


def test_compare_key_orders_as_basic_compare():
    """compare_key's order is Basic.compare's on seeded random nodes of the derivation's
    kinds (numbers, symbols of several assumptions, a Dummy, pi, sums, products, powers,
    sin, cos, an undefined function) and on their subexpressions; compare_sorted is
    sorted(key=cmp_to_key(Basic.compare)), and declines (SymPy's sort) a Float."""
    from functools import cmp_to_key

    from derive.algebra.symbols import compare_key, compare_sorted

    rng = random.Random(77)
    extra = [sp.Symbol("x"), sp.Symbol("r", positive=True), sp.Dummy("x"), sp.pi]
    extra += [sp.Function("f")(X[0]), sp.Function("g", real=True)(X[1], X[0])]
    nodes = set(extra)
    for _ in range(60):
        nodes.update(sp.preorder_traversal(_random_expr(rng, 3) + rng.choice(extra)))
    nodes = list(nodes)
    rng.shuffle(nodes)
    assert all(compare_key(n) is not None for n in nodes)
    for _ in range(3000):
        a, b = rng.choice(nodes), rng.choice(nodes)
        ka, kb = compare_key(a), compare_key(b)
        assert (ka > kb) - (ka < kb) == a.compare(b), (a, b)
    for _ in range(200):
        items = rng.sample(nodes, rng.randint(2, 6))
        assert compare_sorted(items) == sorted(items, key=cmp_to_key(sp.Basic.compare))
    floats = [sp.Float(1.5), X[0], sp.Integer(2)]
    assert compare_key(floats[0]) is None
    assert compare_sorted(floats) == sorted(floats, key=cmp_to_key(sp.Basic.compare))
