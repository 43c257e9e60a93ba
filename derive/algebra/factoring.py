"""``sympy.factor`` of an expression, without the multivariate factorization where a
polynomial is irreducible by a one-line argument.

``factor`` brings the expression over a common denominator (``together``) and factors each
polynomial of the quotient over the integers (``Poly.factor_list``: Wang's algorithm, tens
of milliseconds for a polynomial of eight terms in thirteen variables, most of the time a
sign claim takes). Factorization over ZZ[x, y, ...] is unique up to signs, so where the
polynomial is provably irreducible its factor list is known without that algorithm:

    p = a*x + b, of degree 1 in some x, with a a single term and gcd(a, b) = 1

(b has, for each variable of a, a term without it; over ZZ the content is taken out
first) is irreducible: a factor of degree 0 in x would divide both a and b. Its list is
then what ``Poly.factor_list`` returns for it: the content with the sign of the leading
coefficient, and the primitive part with a positive one. Everything else (the quotient,
the other polynomials, the product of the factors) is ``factor``'s own code
(:func:`factored` follows ``sympy.polys.polytools._symbolic_factor``, SymPy 1.13 and 1.14,
with ``fraction=True``); any polynomial the argument does not settle, any other kind of
expression, and any exception go to ``sympy.factor`` itself. ``tests/test_factoring.py``
holds it equal to ``sympy.factor``, node for node.
"""

from __future__ import annotations

from collections import defaultdict

import sympy as sp
from sympy.core.evalf import pure_complex
from sympy.core.mul import _keep_coeff
from sympy.polys import polyoptions
from sympy.polys.domains import ZZ
from sympy.polys.orderings import lex
from sympy.polys.polyerrors import PolificationFailed
from sympy.polys.polytools import _factors_product, _poly_from_expr
from sympy.polys.polyutils import _sort_factors
from sympy.polys.rings import PolyRing


def factored(expr: sp.Basic) -> sp.Basic:
    """``sp.factor(expr)`` (see the module docstring)."""
    expr = sp.sympify(expr)
    if not isinstance(expr, sp.Expr) or hasattr(expr, "_eval_factor") or not expr.is_commutative:
        return sp.factor(expr)
    try:
        opt = polyoptions.build_options((), {})
        opt["fraction"] = True
        # a polynomial needs no common denominator: together would only pull out a common
        # factor c * m (a number, a monomial), and the factor list of c m P' is that of the
        # polynomial itself (unique factorization, each factor primitive with a positive
        # leading coefficient in the same order of the generators: the same coefficient
        # and the same factors, whose product Mul writes one way)
        whole = expr if _plain_polynomial(expr) else sp.together(expr, fraction=True)
        coeff, factors = _factor_list(whole, opt)
        return _keep_coeff(coeff, _factors_product(factors))
    except Exception:  # noqa: BLE001 - factor's own handling, message and result
        return sp.factor(expr)


def _plain_polynomial(expr: sp.Expr) -> bool:
    """A sum of rational multiples of products of positive integer powers of symbols and of
    sines and cosines of symbols (generators ``together`` leaves as they are)."""
    for term in sp.Add.make_args(expr):
        for f in sp.Mul.make_args(term):
            if f.is_Rational:
                continue
            if f.is_Pow:
                if not (f.exp.is_Integer and f.exp > 0):
                    return False
                f = f.base
            if not (f.is_Symbol or (isinstance(f, (sp.sin, sp.cos)) and f.args[0].is_Symbol)):
                return False
    return True


def _factor_list(expr: sp.Expr, opt) -> tuple[sp.Expr, list]:
    """``_symbolic_factor_list(expr, opt, "factor")``, each polynomial's list by
    :func:`irreducible_list` where it settles it."""
    coeff, factors = sp.S.One, []
    args = [i._eval_factor() if hasattr(i, "_eval_factor") else i for i in sp.Mul.make_args(expr)]
    for arg in args:
        if arg.is_Number or (isinstance(arg, sp.Expr) and pure_complex(arg)):
            coeff *= arg
            continue
        elif arg.is_Pow and arg.base != sp.S.Exp1:
            base, exp = arg.args
            if base.is_Number and exp.is_Number:
                coeff *= arg
                continue
            if base.is_Number:
                factors.append((base, exp))
                continue
        else:
            base, exp = arg, sp.S.One
        try:
            poly, _ = _poly_from_expr(base, opt)
        except PolificationFailed as exc:
            factors.append((exc.expr, exp))
        else:
            _coeff, _factors = factor_list_of(poly)
            if _coeff is not sp.S.One:
                if exp.is_Integer:
                    coeff *= _coeff**exp
                elif _coeff.is_positive:
                    factors.append((_coeff, exp))
                else:
                    _factors.append((_coeff, sp.S.One))
            if exp is sp.S.One:
                factors.extend(_factors)
            elif exp.is_integer:
                factors.extend([(f, k * exp) for f, k in _factors])
            else:
                other = []
                for f, k in _factors:
                    if f.as_expr().is_positive:
                        factors.append((f, k * exp))
                    else:
                        other.append((f, k))
                factors.append((_factors_product(other), exp))
    collected: dict = defaultdict(int)
    for k, v in factors:
        collected[k] += v
    return coeff, list(collected.items())


def factor_list_of(poly: sp.Poly) -> tuple[sp.Integer, list]:
    """``poly.factor_list()``: by :func:`irreducible_list` or :func:`degree_one_list` where
    they settle it, else SymPy's own."""
    return irreducible_list(poly) or degree_one_list(poly) or poly.factor_list()


def irreducible_list(poly: sp.Poly) -> tuple[sp.Integer, list] | None:
    """``poly.factor_list()`` for a polynomial over ZZ in two or more generators that the
    degree-1 argument of the module docstring shows irreducible, else None."""
    if poly.domain != ZZ or len(poly.gens) < 2:
        return None
    cont, prim = poly.primitive()
    terms = prim.terms()
    if len(terms) < 2:
        return None
    for i in range(len(prim.gens)):
        ones = [m for m, _ in terms if m[i] == 1]
        if len(ones) != 1 or any(m[i] > 1 for m, _ in terms):
            continue
        lead = ones[0]  # the one term of a = dp/dx (x = gens[i])
        rest = [m for m, _ in terms if m[i] == 0]
        if all(any(m[j] == 0 for m in rest) for j, e in enumerate(lead) if e and j != i):
            if prim.LC() < 0:
                return -cont, [(-prim, 1)]
            return cont, [(prim, 1)]
    return None


def degree_one_list(poly: sp.Poly) -> tuple[sp.Integer, list] | None:
    """``poly.factor_list()`` for a polynomial over ZZ in two or more generators of degree 1
    in some x, p = cont (a x + b) with a, b free of x and b != 0, else None.

    The factors of a (a smaller polynomial: its list by :func:`factor_list_of`) are the only
    candidates for a factor free of x: g = prod f^m over a's irreducible factors f, m the
    largest power (at most f's multiplicity in a) dividing b as well, is gcd(a, b) (each f
    divides a / g or b / g no more), so q = p / (cont g) = (a / g) x + b / g has coprime
    coefficients and no integer content (p / cont has none), and is irreducible: a factor
    of q of degree 0 in x divides both coefficients. With unique factorization in
    ZZ[x, y, ...], p's list is then cont with the sign of q's leading coefficient, the
    factors f^m (positive leading coefficients, as factor_list gives them) and q (made
    positive), in factor_list's order (``_sort_factors`` on the dense forms). The
    multivariate factorization SymPy would run on q (square-free part, Wang's algorithm,
    trial division) is not needed; what remains is a's factorization and trial divisions
    of b."""
    if poly.domain != ZZ or len(poly.gens) < 2:
        return None
    cont, prim = poly.primitive()
    terms = prim.terms()
    best = None
    for i in range(len(prim.gens)):
        if any(m[i] > 1 for m, _ in terms):
            continue
        ones = [(m, c) for m, c in terms if m[i] == 1]
        if not ones or len(ones) == len(terms):
            continue  # not of degree 1 in this generator, or b = 0
        if best is None or len(ones) < len(best[1]):
            best = (i, ones)
    if best is None:
        return None
    i, ones = best
    gens, dom = prim.gens, prim.domain
    # the divisions in the sparse ring (Poly.div goes through the dense field arithmetic):
    # over ZZ, in lex order, the remainder is 0 exactly when f divides b
    ring = PolyRing(gens, dom, lex)
    a = sp.Poly.from_dict({m[:i] + (0,) + m[i + 1 :]: c for m, c in ones}, *gens, domain=dom)
    b = ring.from_dict({m: c for m, c in prim.rep.to_dict().items() if m[i] == 0})
    _, a_factors = factor_list_of(a)
    factors, g = [], ring.one
    for f, k in a_factors:
        fr, m = ring.from_dict(f.rep.to_dict()), 0
        while m < k:
            quo, rem = b.div(fr)
            if rem:
                break
            b, m = quo, m + 1
        if m:
            factors.append((f, m))
            g = g * fr**m
    quo, rem = ring.from_dict(prim.rep.to_dict()).div(g)
    if rem:  # pragma: no cover - g divides a and b, so prim
        return None
    q = sp.Poly.from_dict(dict(quo), *gens, domain=dom)
    if q.LC() < 0:
        cont, q = -cont, -q
    factors.append((q, 1))
    order = _sort_factors([(f.rep.to_list(), k) for f, k in factors])
    by_rep = {(repr(f.rep.to_list()), k): (f, k) for f, k in factors}
    return cont, [by_rep[(repr(r), k)] for r, k in order]


__all__ = ["degree_one_list", "factor_list_of", "factored", "irreducible_list"]
