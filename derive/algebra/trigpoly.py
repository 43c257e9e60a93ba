"""A cheap, sound proof that an expression is identically zero: polynomial arithmetic with
sin u and cos u as variables and the relation sin^2 u + cos^2 u = 1.

The expression is rebuilt in SymPy's sparse polynomial ring over QQ (no ``expand``, no gcds):
every sin u / cos u becomes a pair of variables (s_u, c_u) (tan u = s_u / c_u), any other
non-polynomial piece (sqrt, exp, Abs, pi, ...) one free variable, and the whole a quotient
num / den of two ring elements. The numerator is then reduced modulo the relations
s_u^2 + c_u^2 - 1; in lex order with every s_u before every c_u their leading monomials
s_u^2 are pairwise coprime, so the relations are a Groebner basis and the remainder is zero
exactly when num lies in the ideal they generate. A zero remainder (with a denominator that
is not itself zero modulo the relations) proves the expression zero wherever it is defined.

Compound angles are first written in their parts (``expand_trig``: sin(x - y), sin 2x);
it is not complete: angles that stay related (sin(x/2) against sin x) are independent
variables here, and a free variable stands for each other function. Callers
fall back on SymPy's ``simplify`` when this says "not proven".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import sympy as sp
from sympy.core.exprtools import factor_terms
from sympy.core.function import AppliedUndef
from sympy.core.traversal import bottom_up
from sympy.polys.orderings import lex
from sympy.polys.rings import ring
from sympy.simplify.fu import L as _trig_count
from sympy.simplify.trigsimp import _nodes

from derive.algebra.factoring import factored
from derive.algebra.simplify import rational_simplify
from derive.algebra.symbols import construct

_TRIG = (sp.sin, sp.cos, sp.tan)


class _NotPolynomial(Exception):
    """A piece this arithmetic does not cover (a float)."""


def _collect(expr: sp.Basic, angles: dict, others: dict) -> None:
    """The angles of the trig functions and the other atoms, in order of first appearance."""
    if expr.is_Rational:
        return
    if expr.is_Float:
        raise _NotPolynomial
    if isinstance(expr, _TRIG):
        angles.setdefault(expr.args[0], None)
        return
    if expr.is_Add or expr.is_Mul:
        for a in expr.args:
            _collect(a, angles, others)
        return
    if expr.is_Pow and expr.exp.is_Integer:
        _collect(expr.base, angles, others)
        return
    others.setdefault(expr, None)


def _reduced(expr: sp.Basic):
    """(num, den, back, n): ``expr`` = num / den in the ring (variables s_0..s_n-1, then
    c_0..c_n-1, then the other atoms), num and den reduced modulo the relations, ``back``
    turning a ring element into a SymPy expression again, n the number of angles; None when a
    piece is not covered (a float). Remembered per process (the zero proof, the linear and
    the trig-free forms of one expression share it; no caller changes what it returns)."""
    return _reduced_once(sp.sympify(expr))


@lru_cache(maxsize=4096)
def _reduced_once(expr: sp.Basic):
    # compound angles in terms of their parts: sin(a - b), sin(2 a) (an identity, so sound)
    compound = {t: sp.expand_trig(t) for t in expr.atoms(*_TRIG) if not t.args[0].is_Symbol}
    expr = expr.xreplace(compound)
    angles: dict = {}
    others: dict = {}
    try:
        _collect(expr, angles, others)
    except _NotPolynomial:
        return None
    n = len(angles)
    names = [f"s{i}" for i in range(n)] + [f"c{i}" for i in range(n)]
    names += [f"g{i}" for i in range(len(others))]
    R, *gens = ring(",".join(names) or "g", sp.QQ, lex)
    sines, cosines = gens[:n], gens[n : 2 * n]
    index = {u: i for i, u in enumerate(angles)}
    atom = dict(zip(others, gens[2 * n :], strict=False))
    one = R.one

    width = len(R.gens)
    place = {other: 2 * n + j for j, other in enumerate(others)}

    def position(f: sp.Basic) -> int | None:
        """The generator ``f`` is (sin u_i, cos u_i, another atom), else None."""
        if isinstance(f, sp.sin):
            return index[f.args[0]]
        if isinstance(f, sp.cos):
            return n + index[f.args[0]]
        return None if isinstance(f, sp.tan) else place.get(f)

    def monomial(e: sp.Basic):
        """A product of a rational and positive powers of generators as the one term of
        the ring (the polynomial the products below form, without them), else None."""
        exps, c = [0] * width, sp.QQ(1)
        for f in e.args:
            if f.is_Rational:
                c *= sp.QQ(int(f.p), int(f.q))
                continue
            k = 1
            if f.is_Pow and f.exp.is_Integer:
                k = int(f.exp)
                if k <= 0:
                    return None
                f = f.base
            i = position(f)
            if i is None:
                return None
            exps[i] += k
        return R({tuple(exps): c})

    def conv(e: sp.Basic) -> tuple:  # (num, den)
        if e.is_Rational:
            return R.ground_new(sp.QQ(int(e.p), int(e.q))), one
        if isinstance(e, _TRIG):
            i = index[e.args[0]]
            if isinstance(e, sp.sin):
                return sines[i], one
            if isinstance(e, sp.cos):
                return cosines[i], one
            return sines[i], cosines[i]
        if e.is_Add:
            num, den = R.zero, one
            for a in e.args:
                an, ad = conv(a)
                if ad == den:
                    num += an
                elif ad == one:
                    num += an * den
                else:  # over the common multiple: repeated denominators (det M) do not pile up
                    g = den.gcd(ad)
                    num, den = num * (ad.exquo(g)) + an * (den.exquo(g)), den * (ad.exquo(g))
            return num, den
        if e.is_Mul:  # (products by 1 skipped: the same polynomials)
            term = monomial(e)
            if term is not None:
                return term, one
            num, den = one, one
            for a in e.args:
                an, ad = conv(a)
                num = an if num == one else num if an == one else num * an
                if ad != one:
                    den = ad if den == one else den * ad
            return num, den
        if e.is_Pow and e.exp.is_Integer:
            bn, bd = conv(e.base)
            k = int(e.exp)
            return (bn**k, bd**k) if k >= 0 else (bd ** (-k), bn ** (-k))
        return atom[e], one

    num, den = conv(expr)
    relations = [sines[i] ** 2 + cosines[i] ** 2 - 1 for i in range(n)]
    if relations:
        num, den = num.rem(relations), den.rem(relations)
    atoms = [sp.sin(u) for u in angles] + [sp.cos(u) for u in angles] + list(others)

    def back(f) -> sp.Expr:
        return f.as_expr(*atoms) if atoms else f.as_expr()

    return num, den, back, n


def zero_by_trig_polynomials(expr: sp.Basic) -> bool:
    """True when ``expr`` is proven identically zero (see the module's docstring); False means
    only "not proven"."""
    expr = sp.sympify(expr)
    if expr == 0:
        return True
    return _proven_zero(expr)


@lru_cache(maxsize=4096)
def _proven_zero(expr: sp.Basic) -> bool:
    """:func:`zero_by_trig_polynomials` of a nonzero expression, remembered per process (a
    claim's residuals are tested entry by entry by its opinion, its conditions and its
    corrections: the same entries again and again)."""
    parts = _reduced(expr)
    if parts is None:
        return False
    num, den, _, _ = parts
    return num == 0 and den != 0  # den = 0: undefined everywhere, nothing proven


def linear_trig_form(expr: sp.Basic) -> sp.Expr | None:
    """``expr`` with its numerator in the form linear in each angle's sine and cosine
    (a + b sin u + c cos u, a, b, c free of u) when sin^2 + cos^2 = 1 brings it there, and a
    denominator free of trig functions, else None. That form is unique (sin u and cos u are
    independent modulo the relation), so any other simplification that reaches it agrees."""
    linear = _linear(expr)
    return None if linear is None else linear[0]


def _linear(expr: sp.Basic):
    """(:func:`linear_trig_form` of ``expr``, its numerator in the ring, the number n of
    angles, the ring's generators as SymPy expressions: sin u_i, cos u_i, the other atoms),
    or None."""
    parts = _reduced(expr)
    if parts is None:
        return None
    num, den, back, n = parts
    if den == 0 or any(any(m[: 2 * n]) for m in den.monoms()):
        return None
    if any(m[i] + m[n + i] > 1 for m in num.monoms() for i in range(n)):
        return None
    return back(num) / back(den), num, n, [back(g) for g in num.ring.gens]


#: stand-ins for sin and cos that are no trig functions (so ``simplify`` skips ``trigsimp``)
#: but sort, count and print as sin and cos do: SymPy orders functions and counts their
#: operations by the class's name, so every choice ``simplify`` makes between forms is the same
_SIN = sp.Function("sin", real=True, finite=True)
_COS = sp.Function("cos", real=True, finite=True)


def _lops(e: sp.Basic) -> tuple:
    """The measure trigsimp's search minimises (``sympy.simplify.trigsimp._futrig``)."""
    return (_trig_count(e), e.count_ops(), _nodes(e), len(e.args), e.is_Add)


def _pulled_sign(e: sp.Basic) -> sp.Basic:
    """What trigsimp's search makes of a sum with sines or cosines of the class below:
    ``factor_terms`` with the sign pulled out where that measures less (-(a + b) against
    -a - b: fewer nodes)."""
    if e.is_Add and e.has(sp.sin, sp.cos):
        alt = factor_terms(e)
        if _lops(alt) < _lops(e):
            return alt
    return e


def linear_trig_simplified(expr: sp.Basic) -> sp.Basic | None:
    """``sp.simplify(linear_trig_form(expr))`` without ``trigsimp``'s search (5-10x faster),
    for the class where that search finds nothing but a sign to pull out; None outside it
    (and where sin^2 + cos^2 = 1 leaves no trig function: simplify skips trigsimp there).

    The class: the linear form (:func:`linear_trig_form`) with Symbol angles, at most one
    sine or cosine in each term of the numerator (no sin u cos w, which trigsimp could join
    into sin(u + w)), and no sine and cosine of one angle with the same cofactor up to a number
    (a cos u + a sin u, which trigsimp writes sqrt(2) a sin(u + pi/4)), and no atom but
    symbols besides (no sqrt(3), whose ratio trigsimp joins too). There, trigsimp's
    rules have nothing to rewrite (no powers, no products, no tangents, no compound angles);
    its search only factors, and :func:`_pulled_sign` takes what that changes. The sines and
    cosines are simplified as the stand-ins ``_SIN``, ``_COS`` (exact: sin u and cos u are
    then independent symbols) and put back. The result is ``sp.simplify``'s, expression for
    expression, on every entry of the paper's robot, fareh_loaded, their error dynamics (13)
    and the Burger- and Pioneer-like test URDFs (``tests/test_trigpoly.py``); elsewhere it is
    an equal expression, possibly in another of its forms."""
    linear = _linear(expr)
    if linear is None:
        return None
    form, num, n, atoms = linear
    angles = [t.args[0] for t in atoms[:n]]
    plain = all(a.is_Symbol for a in angles + atoms[2 * n :])
    if not form.has(sp.sin, sp.cos) or not plain or not _one_trig_per_term(num, n):
        return None  # without trig functions, simplify skips trigsimp anyway
    stand_in = {}
    for u in angles:
        stand_in[sp.sin(u)] = _SIN(u)
        stand_in[sp.cos(u)] = _COS(u)
    back = {v: k for k, v in stand_in.items()}
    out = bottom_up(simplify_once(form.xreplace(stand_in)).xreplace(back), _pulled_sign)
    return out.func(*out.args) if out.is_Mul else out  # a sign pulled out at the top: -a - b


def _one_trig_per_term(num, n: int) -> bool:
    """Every term of ``num`` has at most one sine or cosine, and no two terms b sin u and
    c cos u have cofactors b, c that differ only by a number (the same exponents)."""
    sines, cosines = set(), set()
    for m in num.monoms():
        trig = [i for i in range(2 * n) if m[i]]
        if len(trig) > 1:
            return False
        if trig:
            i = trig[0]
            (sines if i < n else cosines).add((i % n, m[2 * n :]))
    return not sines & cosines


def monomial_form(expr: sp.Basic) -> sp.Expr | None:
    """``expr`` as one term c * x^a * y^b * ... when sin^2 + cos^2 = 1 brings it there: one
    term over one term, of rationals, symbols and at most one sine or cosine of a symbol (to
    the first power), else None. ``sp.simplify`` leaves such a term as it is (it has nothing
    to cancel, factor, combine or rewrite: ``tests/test_trigpoly.py`` checks it on seeded
    random terms and on every entry of the robots' models), so this is its ``simplify``."""
    if not sp.sympify(expr).is_commutative:
        return None
    parts = _reduced(expr)
    if parts is None:
        return None
    num, den, back, n = parts
    if len(num) != 1 or len(den) != 1:  # 0 has no terms: simplify's own business
        return None
    (m,) = num.monoms()
    (md,) = den.monoms()
    if sum(m[: 2 * n]) > 1 or any(md[: 2 * n]):
        return None
    gens = num.ring.gens
    if not all(back(gens[i]).is_Symbol for i in range(2 * n, len(gens))):
        return None  # sqrt(3), exp(x), ... stand in as atoms: not this class
    if n and not all(back(gens[i]).args[0].is_Symbol for i in range(n)):
        return None
    return back(num) / back(den)


def trig_free_form(expr: sp.Basic) -> sp.Expr | None:
    """``expr`` as num / den without trig functions when sin^2 + cos^2 = 1 removes them all
    (e.g. S^T M S of a robot: its angle cancels), else None."""
    parts = _reduced(expr)
    if parts is None:
        return None
    num, den, back, _ = parts
    if den == 0:
        return None
    out = back(num) / back(den)
    return None if out.has(*_TRIG) else out


def expanded(expr: sp.Basic) -> sp.Basic:
    """``sp.expand(expr)``, by arithmetic in a sparse polynomial ring (3x faster on the
    control laws and the Lyapunov rates, products of sums) where that gives the same
    expression: ``expr`` built from rationals, symbols, sines and cosines of symbols by
    + and * and integer powers, negative ones of symbols and those sines and cosines only.
    Its expansion is then the sum of its Laurent monomials, each a canonical product, and
    SymPy's sum of them is canonical: the same terms, the same expression. Elsewhere
    (floats, a sum in a denominator, other functions) ``sp.expand`` runs."""
    atoms: dict = {}
    try:
        _laurent_atoms(sp.sympify(expr), atoms)
    except _NotPolynomial:
        return sp.expand(expr)
    if not atoms:
        return sp.expand(expr)
    gens_expr = list(atoms)
    n = len(gens_expr)
    R, *gens = ring(",".join(f"g{i}" for i in range(n)), sp.QQ, lex)
    index = {a: i for i, a in enumerate(gens_expr)}
    zero = (0,) * n

    def conv(e: sp.Basic) -> tuple:  # (polynomial p, shift t): e = p / prod(gen_i ** t_i)
        if e.is_Rational:
            return R(e), zero
        i = index.get(e)
        if i is not None:
            return gens[i], zero
        if e.is_Add:
            parts = [conv(a) for a in e.args]
            top = tuple(max(t[i] for _, t in parts) for i in range(n))
            acc = R.zero
            for p, t in parts:
                lift = tuple(a - b for a, b in zip(top, t, strict=True))
                acc += p.mul_monom(lift) if any(lift) else p
            return acc, top
        if e.is_Mul:
            acc, shift = R.one, zero
            for a in e.args:
                p, t = conv(a)
                acc *= p
                shift = tuple(a + b for a, b in zip(shift, t, strict=True))
            return acc, shift
        k = int(e.exp)  # a Pow, by _laurent_atoms
        if k >= 0:
            p, t = conv(e.base)
            return p**k, tuple(k * a for a in t)
        return R.one, tuple(-k if j == index[e.base] else 0 for j in range(n))

    p, shift = conv(expr)
    return _as_sum(p, shift, gens_expr)


def is_laurent_polynomial(expr: sp.Basic) -> bool:
    """In :func:`expanded`'s class (its expansion is then the canonical sum of its Laurent
    monomials, which depends on its value alone)."""
    try:
        _laurent_atoms(sp.sympify(expr), {})
    except _NotPolynomial:
        return False
    return True


def _as_sum(p, shift: tuple, gens_expr: list) -> sp.Expr:
    """The SymPy sum of the Laurent polynomial p / prod(gen_i ** shift_i), term by term."""
    terms = []
    for monom, coeff in p.terms():
        factors = [g ** (m - t) for g, m, t in zip(gens_expr, monom, shift, strict=True) if m != t]
        c = sp.Rational(int(coeff.numerator), int(coeff.denominator))
        terms.append(construct(sp.Mul, [c, *factors]))  # sp.Mul(c, *factors)
    return construct(sp.Add, terms)  # sp.Add(*terms): distinct monomials, sorted


def polynomial_hessian(expr: sp.Basic, variables: Sequence[sp.Symbol]) -> sp.Matrix | None:
    """``sp.hessian(expr, variables)`` by differentiation in a sparse polynomial ring, for
    ``expr`` a polynomial already expanded (``sp.expand(expr) == expr``: a sum of canonical
    terms) in symbols and sines and cosines of symbols, else None. Differentiating a term
    c x^k m (m free of x) gives the one term k c x^(k-1) m, distinct terms give distinct
    terms, so SymPy's ``diff`` of that sum is the sum of those terms: the same expression,
    entry for entry (``tests/test_trigpoly.py``), 5-10x faster on the robots' T(q, qdot)."""
    expr = sp.sympify(expr)
    atoms: dict = {}
    try:
        _laurent_atoms(expr, atoms)
    except _NotPolynomial:
        return None
    if not all(v.is_Symbol for v in variables):
        return None
    for v in variables:
        atoms.setdefault(v, None)
    gens_expr = list(atoms)
    n = len(gens_expr)
    position = {g: i for i, g in enumerate(gens_expr)}
    R, *gens = ring(",".join(f"g{i}" for i in range(n)), sp.QQ, lex)
    coeffs: dict = {}
    for term in sp.Add.make_args(expr):  # expanded: each term c * prod(atom ** k), k > 0
        c, rest = term.as_coeff_Mul()
        if not c.is_Rational:
            return None
        monom = [0] * n
        for factor in () if rest is sp.S.One else sp.Mul.make_args(rest):
            base, k = factor.as_base_exp()
            i = position.get(base)
            if i is None or not (k.is_Integer and k > 0) or monom[i]:
                return None  # a sum, a negative power: not an expanded polynomial
            monom[i] = int(k)
        if tuple(monom) in coeffs:
            return None
        coeffs[tuple(monom)] = sp.QQ(int(c.p), int(c.q))
    p = R.from_dict(coeffs)
    index = [gens_expr.index(v) for v in variables]
    zero = (0,) * n
    out = sp.zeros(len(variables), len(variables))
    for i, vi in enumerate(index):
        di = p.diff(gens[vi])
        for j in range(i, len(variables)):
            out[i, j] = out[j, i] = _as_sum(di.diff(gens[index[j]]), zero, gens_expr)
    return out


def _is_laurent_atom(e: sp.Basic) -> bool:
    return e.is_Symbol or (isinstance(e, (sp.sin, sp.cos)) and e.args[0].is_Symbol)


def _laurent_atoms(e: sp.Basic, atoms: dict) -> None:
    """Collect the atoms of :func:`expanded`'s ring; raise _NotPolynomial outside its class."""
    if e.is_Rational:
        return
    if _is_laurent_atom(e):
        atoms.setdefault(e, None)
        return
    if e.is_Add or e.is_Mul:
        for a in e.args:
            _laurent_atoms(a, atoms)
        return
    if e.is_Pow and e.exp.is_Integer and (e.exp > 0 or _is_laurent_atom(e.base)):
        _laurent_atoms(e.base, atoms)
        return
    raise _NotPolynomial


def is_monomial(expr: sp.Basic) -> bool:
    """Is ``expr`` a product of a rational number and symbols to integer powers (-k_x,
    d*k_y*v_r, 1/k_1), none of which is declared 0? Then ``simplify`` gives ``expr``
    itself: every rewriting it tries (normal, powsimp, cancel, together, factor_terms, the
    sign of a fraction) writes such a product as a product of the same powers, whose
    canonical form is unique, and nothing in it is a function, a sum or a float
    (``tests/test_stability.py`` checks this against ``simplify`` on random products). A
    Jacobian at 0 has many such entries: :func:`simplify_once` answers them at once."""
    if not expr.is_Mul or not expr.is_commutative:
        return False
    for a in expr.args:
        if a.is_Rational:
            continue
        base, exp = a.as_base_exp()
        if not (base.is_Symbol and exp.is_Integer) or base.is_zero:
            return False
    return True


@lru_cache(maxsize=4096)
def simplify_once(expr: sp.Basic) -> sp.Basic:
    """``sp.simplify(expr)``, remembered per process: claims about one loop simplify the same
    pieces (its Jacobian, its equilibrium) again and again. Where ``expr`` is one term
    (:func:`monomial_form`) or a polynomial of :func:`polynomial_simplified`'s class, that
    is its ``simplify`` without simplify's 10-20 ms of rewriting that changes nothing; a
    plain product of powers of symbols (:func:`is_monomial`) is itself, without even the
    polynomial arithmetic. Any other rational function of plain atoms goes through
    :func:`derive.algebra.simplify.rational_simplify` (simplify's own steps without those
    that cannot apply to it, nor the import of ``sympy.physics.units``)."""
    if isinstance(expr, sp.Expr) and not expr.is_Atom:
        if is_monomial(expr):
            return expr
        quick = polynomial_simplified(expr)
        if quick is None:
            quick = monomial_form(expr)
        if quick is not None:
            return quick
        quick = rational_simplify(expr)
        if quick is not None:
            return quick
    return sp.simplify(expr)


def polynomial_simplified(expr: sp.Basic) -> sp.Basic | None:
    """``sp.simplify(expr)`` for two classes of rational functions in plain atoms (symbols,
    undefined functions of symbols such as the stand-ins ``_SIN``, ``_COS``), else None:

    * an expanded polynomial with integer coefficients without a common divisor, a sum of
      at least two terms c * x^a * y^b * ... (a, b, ... positive): with no atom common to
      all terms, ``expr`` itself; with a monomial m common to all terms, m (expr / m) (the
      sign left inside: -x y - x z gives x (-y - z)) where that counts no more operations
      than ``expr``, else ``expr`` (simplify's choice by its measure, ties to the factored
      form). There each step of simplify either leaves the polynomial as it is (normal,
      cancel, expand, powsimp of distinct atoms' integer powers, signsimp) or extracts that
      common factor (together's and factor_terms' gcd_terms), and nothing is left for its
      later steps (no trig, log, special or piecewise function);
    * k * m / P, k an integer, m a monomial as above (or 1) and P such a polynomial with
      positive coefficients and no atom common to its terms: ``expr`` itself (nothing to
      cancel: no monomial divides P, and no sign to move);
    * P / m written as that product, P such a polynomial without a common atom, m a
      monomial: its expansion, the sum of the terms t / m, where that counts fewer
      operations, else ``expr`` (nothing to cancel; simplify's last choice is between the
      product and its expansion, by its measure, the product on a tie).

    ``tests/test_trigpoly.py`` checks both against ``sp.simplify`` tree for tree on seeded
    random expressions and on every entry of the robots' models."""
    if not expr.is_commutative:
        return None
    if expr.is_Mul:
        if _monomial_over_polynomial(expr):
            return expr
        return _polynomial_over_monomial(expr)
    if not expr.is_Add:
        return None
    parts = _integer_terms(expr)
    if parts is None:
        return None
    g, common, _ = parts
    if g != 1:
        return None  # where a common divisor stays inside and where it goes out: counts decide
    if not common:
        return expr
    m = sp.Mul(*[b**k for b, k in common.items()])
    factored = sp.Mul(m, sp.Add(*[t / m for t in expr.args]))
    # simplify's choice between the two, by its measure, the factored form on a tie
    return factored if factored.count_ops() <= expr.count_ops() else expr


def _integer_terms(expr: sp.Expr):
    """(the coefficients' gcd, the monomial common to the terms as {atom: power}, whether
    every coefficient is positive) for an expanded sum of integer multiples of products of
    positive powers of plain atoms, else None."""
    common: dict | None = None
    g = 0
    positive = True
    for t in expr.args:
        c, rest = t.as_coeff_Mul()
        if not c.is_Integer:
            return None
        g = math.gcd(g, int(c))
        positive = positive and c > 0
        powers: dict = {}
        for f in () if rest is sp.S.One else sp.Mul.make_args(rest):
            b, k = (f.base, f.exp) if f.is_Pow else (f, sp.S.One)
            if not (k.is_Integer and k > 0 and _plain_atom(b)) or b in powers:
                return None
            powers[b] = int(k)
        if common is None:
            common = powers
        else:
            common = {b: min(k, powers[b]) for b, k in common.items() if b in powers}
    return g, common, positive


def _polynomial_over_monomial(expr: sp.Expr) -> sp.Expr | None:
    """:func:`polynomial_simplified` of P / m, the third class, else None."""
    sums = [f for f in expr.args if f.is_Add]
    if len(sums) != 1:
        return None
    (top,) = sums
    for f in expr.args:
        if f is not top and not (
            f.is_Pow and f.exp.is_Integer and f.exp < 0 and _plain_atom(f.base)
        ):
            return None
    parts = _integer_terms(top)
    if parts is None or parts[0] != 1 or parts[1]:
        return None
    over = sp.Mul(*[f for f in expr.args if f is not top])
    spread = sp.Add(*[t * over for t in top.args])
    return spread if spread.count_ops() < expr.count_ops() else expr


def _monomial_over_polynomial(expr: sp.Expr) -> bool:
    """``expr`` is k * m / P of :func:`polynomial_simplified`'s second class."""
    c, rest = expr.as_coeff_Mul()
    if not c.is_Integer:
        return False
    denominator = None
    for f in sp.Mul.make_args(rest):
        if f.is_Pow and f.exp == -1 and f.base.is_Add:
            if denominator is not None:
                return False
            denominator = f.base
            continue
        b, k = (f.base, f.exp) if f.is_Pow else (f, sp.S.One)
        if not (k.is_Integer and k > 0 and _plain_atom(b)):
            return False
    if denominator is None:
        return False
    parts = _integer_terms(denominator)
    return parts is not None and parts[0] == 1 and not parts[1] and parts[2]


def _plain_atom(e: sp.Basic) -> bool:
    """A symbol, or an undefined function (no rules of its own) of symbols."""
    return e.is_Symbol or (isinstance(e, AppliedUndef) and all(a.is_Symbol for a in e.args))


@lru_cache(maxsize=1024)
def factor_once(expr: sp.Basic) -> sp.Basic:
    """``sp.factor(expr)``, remembered per process (a sign claim's text and its derived
    object factor the same expression); by :func:`derive.algebra.factoring.factored`, its
    result without Wang's algorithm where a polynomial is irreducible by degree 1."""
    return factored(expr)


def provably_zero(expr: sp.Basic) -> bool:
    """Is ``expr`` identically zero? The cheap proof, else ``simplify(expr) == 0``. For a
    rational function the cheap proof is complete (its numerator over QQ is 0 or not), so
    simplify, which keeps the value, has nothing to add."""
    if zero_by_trig_polynomials(expr):
        return True
    return not is_rational_function(expr) and simplify_once(expr) == 0


def is_rational_function(expr: sp.Basic) -> bool:
    """Built from symbols and rational numbers by + - * / and integer powers only (so every
    canonical form of it, e.g. ``factor``, depends on its value alone)."""
    if expr.is_Symbol or expr.is_Rational:
        return True
    if expr.is_Add or expr.is_Mul:
        return all(is_rational_function(a) for a in expr.args)
    if expr.is_Pow:
        return expr.exp.is_Integer and is_rational_function(expr.base)
    return False


__all__ = [
    "expanded",
    "factor_once",
    "is_laurent_polynomial",
    "is_rational_function",
    "linear_trig_form",
    "linear_trig_simplified",
    "monomial_form",
    "polynomial_hessian",
    "polynomial_simplified",
    "provably_zero",
    "simplify_once",
    "trig_free_form",
    "zero_by_trig_polynomials",
]
