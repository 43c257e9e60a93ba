"""derive.algebra.factoring: sympy.factor's result, node for node, with a shortcut for
polynomials irreducible by degree 1."""

from __future__ import annotations

import random

import sympy as sp

from derive.algebra.factoring import _plain_polynomial, degree_one_list, factored, irreducible_list

A, B, C, D = sp.symbols("a_f b_f c_f d_f", positive=True)
X, Y = sp.symbols("x_f y_f", real=True)
P = sp.Symbol("p_f")
GENS = (A, B, C, D, X, Y, sp.sin(P), sp.cos(P))


def _term(rng: random.Random) -> sp.Expr:
    c = rng.choice([1, -1, 2, -3, 4, sp.Rational(1, 2), -sp.Rational(3, 4)])
    return c * sp.Mul(*[v ** rng.randint(0, 2) for v in rng.sample(GENS, rng.randint(0, 3))])


def _poly(rng: random.Random) -> sp.Expr:
    return sp.Add(*[_term(rng) for _ in range(rng.randint(1, 5))])


def _expressions(seed: int, n: int) -> list[sp.Expr]:
    """Sums, products, quotients and near-squares of seeded sparse polynomials in symbols
    and sin/cos of one angle, with integer and rational contents of either sign."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        k = rng.random()
        if k < 0.3:
            e = _poly(rng)
        elif k < 0.5:
            e = sp.expand(_poly(rng) * _poly(rng))
        elif k < 0.7:
            e = _poly(rng) / _poly(rng)
        elif k < 0.85:
            e = sp.expand(rng.choice([2, -6, 1]) * _poly(rng) * rng.choice(GENS))
            e += _poly(rng) / rng.choice(GENS)
        else:
            e = sp.expand(_poly(rng) ** 2) - _term(rng)
        out.append(e)
    return out


def test_factored_is_sympy_factor_node_for_node():
    cases = _expressions(20261224, 250) + [
        # a sign claim's W' over its gain: irreducible numerator (degree 1 in K_1)
        -A * X**2 - B * Y**2 + C * D * X * sp.sin(P) - Y * sp.sin(P) / D,
        -(A * X + B * Y) * (A * X - B * Y) / (2 * C),  # reducible: factor's own algorithm
        2 * A * X + 4 * B * Y,  # content 2, then degree 1 with gcd 1
        -3 * A * X - 6 * B,  # negative leading coefficient, content 3
        A * X + A * Y,  # degree 1 in x but a = A divides b: reducible
        X * Y + X,  # a monomial factor
        X + 1,  # one generator: factor's own algorithm
        sp.Integer(6),
        sp.Float(0.5) * X + Y,  # a float coefficient: not over ZZ
        sp.Matrix([[A * X + B]]),  # not an expression: sympy.factor itself
    ]
    hits = polynomials = 0
    for e in cases:
        assert sp.srepr(factored(e)) == sp.srepr(sp.factor(e)), e
        polynomials += isinstance(e, sp.Expr) and _plain_polynomial(e)  # without together
        num = sp.numer(sp.together(e)) if isinstance(e, sp.Expr) else None
        if num is not None and num.free_symbols:
            poly = sp.Poly(num)
            got = irreducible_list(poly)
            if got is not None:
                hits += 1
                assert got == poly.factor_list(), e
    assert hits > 50  # the shortcut is exercised, not only the fallback
    assert polynomials > 50


def test_irreducible_list_settles_only_what_degree_one_proves():
    assert irreducible_list(sp.Poly(A * X + A * Y)) is None  # gcd(a, b) = a
    assert irreducible_list(sp.Poly(X**2 - Y**2)) is None  # no variable of degree 1
    assert irreducible_list(sp.Poly(X**2 + Y)) is not None  # degree 1 in y
    assert irreducible_list(sp.Poly((A + B) * X + A - B)) is None  # each a has two terms
    assert irreducible_list(sp.Poly(X + 1)) is None  # one generator
    coeff, factors = irreducible_list(sp.Poly(-6 * A * X - 4 * B * Y**2))
    assert coeff == -2 and factors == [(sp.Poly(3 * A * X + 2 * B * Y**2), 1)]


def _degree_one_products(seed: int, n: int) -> list[sp.Expr]:
    """Seeded (a x + b) times powers of polynomials free of x, of monomials, of integers of
    either sign, and of other polynomials (then reducible in other ways too), expanded."""
    rng = random.Random(seed)
    gens = [A, B, C, D, X, Y]
    out = []
    for _ in range(n):
        x = rng.choice(gens)
        rest = [v for v in gens if v != x]

        def part(rng=rng, rest=rest):
            return sp.Add(
                *[
                    rng.choice([1, -1, 2, 3, -5])
                    * sp.Mul(*[v ** rng.randint(1, 2) for v in rng.sample(rest, rng.randint(0, 2))])
                    for _ in range(rng.randint(1, 3))
                ]
            )

        e = part() * x + part()
        k = rng.random()
        if k < 0.4:
            e *= part() ** rng.randint(1, 3)
        elif k < 0.6:
            e *= _poly(rng)
        elif k < 0.8:
            e *= rng.choice(rest) ** rng.randint(1, 2) * rng.choice([1, 2, -3])
        out.append(sp.expand(e))
    return out


def test_degree_one_list_is_factor_list():
    hits = 0
    for e in _degree_one_products(20261225, 60):
        if len(e.free_symbols) < 2:
            continue
        poly = sp.Poly(e)
        got = degree_one_list(poly)
        if got is not None:
            hits += 1
            assert got == poly.factor_list(), e  # coefficient, factors and their order
            assert sp.srepr(factored(e)) == sp.srepr(sp.factor(e)), e
    assert hits > 40
    # what the argument does not settle: no generator of degree 1 with b != 0
    assert degree_one_list(sp.Poly(X**2 - Y**2)) is None
    assert degree_one_list(sp.Poly(X * Y**2 + X**2 * Y)) is None
    assert degree_one_list(sp.Poly(X + 1)) is None  # one generator
    poly = sp.Poly(A * X + A * X * Y)  # degree 1 in y: a = a x divides b = a x
    assert degree_one_list(poly) == poly.factor_list()
    poly = sp.Poly(sp.expand(-2 * (A + B) ** 2 * ((A + B) * X + C)))
    coeff, factors = degree_one_list(poly)
    assert (coeff, factors) == poly.factor_list()
    assert coeff == -2 and sorted(k for _, k in factors) == [1, 2]
