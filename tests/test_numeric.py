"""derive.algebra.numeric: the functions lambdified compiles are lambdify's, printed once."""

from __future__ import annotations

import inspect
import re

import numpy as np
import sympy as sp

from derive.algebra import numeric
from derive.algebra.numeric import lambdified

# symbols of this file only, so nothing below is in the process's memo yet
a, b, x1, x2 = sp.symbols("a_num b_num x1_num x2_num", real=True)
k = sp.Symbol("k_num", positive=True)


def _return_line(fn) -> str:
    """The ``return`` line of a function lambdify wrote (its unpacking names differ)."""
    src = inspect.getsource(fn)
    return next(line.strip() for line in src.splitlines() if line.strip().startswith("return"))


CASES = [
    ([a, b], [sp.sin(a) * b + sp.Rational(1, 3) * a**2, b / (1 + a**2) - sp.cos(b) ** 3]),
    ([[x1, x2], k], [k * x1 + 0.3 * x2**2 - 1.25, sp.sqrt(k) * sp.exp(-x1) + sp.pi]),
    ([[x1, x2], a], sp.Matrix([[a * x1, x2 - a], [sp.sinc(x1), 2.5]])),
    ([a], sp.Float(0.5)),  # a float at the top level keeps its zeros
    ([a, b], (a + b, [a * b, (a - b) ** -2])),
    ([a, b], sp.Abs(a) <= b),
]


def test_the_code_is_lambdifys_own_and_the_numbers_too():
    rng = np.random.default_rng(7)
    for args, expr in CASES:
        fn = lambdified(args, expr)
        ref = sp.lambdify(args, expr, modules="numpy")
        # printed twice: the second text comes from the printer's memory
        assert numeric._code(expr) == numeric._code(expr)
        assert _return_line(ref) == "return " + numeric._code(expr)
        vals = [
            rng.uniform(0.2, 2.0, len(t)).tolist() if isinstance(t, list) else rng.uniform(0.2, 2.0)
            for t in args
        ]
        assert repr(fn(*vals)) == repr(ref(*vals))  # the same doubles


def test_other_arguments_go_through_lambdify():
    lam = sp.Symbol("lambda")  # a Python keyword: lambdify renames it
    d = sp.Dummy("d")
    assert numeric._compiled([lam, a], lam * a) is None
    assert numeric._compiled([d, a], d + a) is None
    assert numeric._compiled([a], sp.Derivative(sp.Function("g")(a), a)) is None
    assert lambdified([lam, a], lam * a)(2.0, 3.0) == 6.0
    assert lambdified([d, a], d + a)(2.0, 3.0) == 5.0


def test_a_subexpression_is_printed_once():
    shared = sp.sin(a) * b**3 + sp.cos(b) / a
    lambdified([a, b], [sp.exp(shared), a**5])
    assert shared in numeric._PRINTER._texts
    assert re.search(r"sin\(a_num\)", numeric._PRINTER._texts[shared])


def _source(fn) -> str:
    """A lambdified function's code, its argument's dummy name aside."""
    return re.sub(r"_Dummy_\d+", "_D", inspect.getsource(fn))


def test_remembered_printers_write_lambdifys_and_sstrs_text():
    """The remembered order of a sum's terms and the mpmath printer give lambdify's own code
    (for numpy and for mpmath, a sum printed by one printer and then by the others) and
    sstr's text, also for an expression with re() of an unevaluated real, and a wrong
    remembered order would show."""
    from derive.proof.reader import fmt

    w = sp.Symbol("w_num")  # complex: re(w) stays
    exprs = [
        sp.Float("0.3") * a**2 - sp.Rational(5, 3) * b * a + sp.sin(a + b) - 2.5,
        (a + b) ** 2 / (k + a) - sp.cos(sp.Float("1.25") * b),
        sp.re(w) * b + a,
        sp.re(sp.UnevaluatedExpr(a)) * b + a,
    ]
    for e in exprs:
        args = [[a, b, k, w]]
        ref = sp.lambdify(args, [e, [e.diff(b), e * b]], modules="mpmath")
        printer = numeric.mpmath_printer()
        got = sp.lambdify(args, [e, [e.diff(b), e * b]], modules="mpmath", printer=printer)
        assert _source(got) == _source(ref)
        assert fmt(e) == sp.sstr(e)
        if e.has(sp.UnevaluatedExpr):  # left to lambdify itself
            assert numeric._code(e) is None
            continue
        assert numeric._code(e) == numeric._code(e)
        ref = sp.lambdify([a, b, k, w], e, modules="numpy")
        assert _return_line(ref) == "return " + numeric._code(e)
    s = exprs[0]
    key = (s, numeric._PRINTER.order)
    saved = numeric._TERMS[key]
    try:  # the printers do read the memory
        numeric._TERMS[key] = saved[::-1]
        numeric._PRINTER._texts.pop(s, None)
        numeric._PRINTER._documents.pop(s, None)
        assert numeric._code(s) != _return_line(sp.lambdify([a, b], s))[len("return ") :]
    finally:
        numeric._TERMS[key] = saved
        numeric._PRINTER._texts.pop(s, None)
        numeric._PRINTER._documents.pop(s, None)


def test_the_namespace_is_lambdifys_but_the_lazy_submodules():
    """Every name lambdify's numpy globals bind is bound here to the same object, except
    the numpy submodules imported on first access (which no printed code names); and
    building it imports none of them (run in a fresh interpreter, where none is loaded)."""
    import subprocess
    import sys
    import types

    ours = numeric.numpy_namespace()
    theirs = sp.lambdify([], 0, modules="numpy").__globals__
    assert set(ours) <= set(theirs)
    assert all(ours[n] is theirs[n] for n in ours)
    left_out = set(theirs) - set(ours) - {"__builtins__"}
    assert all(isinstance(theirs[n], types.ModuleType) for n in left_out)  # none once loaded
    assert {"sin", "cos", "sqrt", "arctan2", "Abs", "Heaviside", "inv", "I"} <= set(ours)
    code = (
        "import sys\n"
        "from derive.algebra.numeric import numpy_namespace\n"
        "ns = numpy_namespace()\n"
        "print(sorted(m for m in ('numpy.testing', 'numpy.f2py', 'numpy.ma') "
        "if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _random_sum(rng: np.random.Generator, atoms: list) -> sp.Expr:
    """A seeded random sum of products of powers, functions and numbers (floats, rationals,
    negative and complex coefficients), the kinds of terms the claims' residuals hold."""
    numbers = [sp.Integer(-3), sp.Rational(-1, 2), sp.Rational(5, 3), sp.Float("0.25"), sp.I, 2]
    terms = []
    for _ in range(int(rng.integers(1, 9))):
        factors = [numbers[int(rng.integers(len(numbers)))]]
        for _ in range(int(rng.integers(0, 4))):
            f = atoms[int(rng.integers(len(atoms)))]
            factors.append(f ** int(rng.integers(-2, 4)))
        terms.append(sp.Mul(*factors))
    if rng.random() < 0.3:
        terms.append(numbers[int(rng.integers(len(numbers)))])
    return sp.Add(*terms)


def test_ordered_terms_and_sums_are_sympys_own_on_random_sums():
    """The remembered order of a sum's terms (numeric.as_ordered_terms, its terms' parts
    remembered) is SymPy's as_ordered_terms, and a sum printed through the remembered pieces
    of its terms is NumPyPrinter's text, on seeded random sums whose terms recur across sums
    (the remembered parts are used); a wrong part would show."""
    from sympy.printing.numpy import NumPyPrinter

    lambdified([a, b], a - b)  # (the process's printer, when this test runs alone)
    rng = np.random.default_rng(11)
    atoms = [a, b, k, x1, sp.sin(a), sp.cos(b), sp.sqrt(k), sp.exp(x2), a + b]
    sums = [_random_sum(rng, atoms) for _ in range(80)]
    sums += [s1 - s2 for s1, s2 in zip(sums[::2], sums[1::2], strict=True)]
    sums += [3 - 2 * a, sp.Rational(1, 2) - k * x1, 1 + 2 * a]  # the special case, and not
    for e in sums:
        for order in (None, "lex", "grlex", "rev-lex"):
            assert numeric.as_ordered_terms(e, order) == e.as_ordered_terms(order=order)
        fresh = NumPyPrinter(dict(numeric._LAMBDIFY_SETTINGS))
        assert numeric._code(e) == fresh.doprint(e)
    t = sp.Mul(-3, a, b**2)
    data = numeric._term_data(t)
    try:  # the order does read the remembered parts
        numeric._TERM_DATA[t] = ((-3.0, 0.0), {a: 9, b: 2}, (a, b), ())
        e = t + a**4 * b
        assert numeric.as_ordered_terms(e) != e.as_ordered_terms()
    finally:
        numeric._TERM_DATA[t] = data
