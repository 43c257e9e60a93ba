"""derive.algebra.simplify.rational_simplify: SymPy's simplify steps on rational functions of
plain atoms, compared tree for tree (srepr) with ``sp.simplify`` itself."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive.algebra import simplify as rs
from derive.algebra import symbols as s
from derive.algebra.simplify import in_class, rational_simplify
from derive.algebra.trigpoly import _COS, _SIN, simplify_once


def _same_as_simplify(e: sp.Expr) -> None:
    out = rational_simplify(e)
    assert out is not None, e
    assert sp.srepr(out) == sp.srepr(sp.simplify(e)), e


def _entries() -> list[sp.Expr]:
    """The inputs ``derive --check`` hands it: S_W of the paper's robot (sines and cosines as
    trigpoly's stand-ins), the reduced accelerations (10), two Jacobian entries at 0 that
    collapse to one term."""
    L, r, d, phi = s.L, s.r, s.d, s.phi
    sw = [
        (L * r * _COS(phi) / 2 + d * r * _SIN(phi) / 2) / L,
        (L * r * _COS(phi) / 2 - d * r * _SIN(phi) / 2) / L,
        (L * r * _SIN(phi) / 2 - d * r * _COS(phi) / 2) / L,
        (L * r * _SIN(phi) / 2 + d * r * _COS(phi) / 2) / L,
    ]
    inertia = s.I_c + 2 * s.I_m + 2 * L**2 * s.m_w + d**2 * s.m_c
    mass = s.m_c + 2 * s.m_w
    acc = [
        (-d * s.m_c * s.omega**2 + s.tau_l / r + s.tau_r / r) / mass,
        (-L * s.tau_l / r + L * s.tau_r / r + d * s.m_c * s.omega * s.v) / inertia,
    ]
    rate = d * s.k_1 * s.v_r
    jac = [
        -s.K_1 / mass - s.k_x * s.m_c / mass - 2 * s.k_x * s.m_w / mass + s.k_x,
        sp.Add(*[rate * t / inertia for t in sp.Add.make_args(inertia)]) - s.K_2 / inertia - rate,
    ]
    return sw + acc + jac


def test_is_simplify_on_the_entries_derive_simplifies():
    for e in _entries():
        _same_as_simplify(e)
    _same_as_simplify(sp.pi - sp.asin(sp.Dummy("t")))  # what solve simplifies for sin x = 0
    _same_as_simplify(sp.asin(sp.Symbol("t")))


def test_is_simplify_on_random_rational_functions():
    """Seeded random sums of fractions of products of atoms (symbols with and without
    assumptions, undefined functions, the stand-ins, inverse trig functions, pi), rational
    coefficients, negative powers, sums in denominators and common factors to cancel."""
    rng = np.random.default_rng(12)
    a, b = sp.symbols("a b", positive=True)
    c, q = sp.Symbol("c", real=True), sp.Symbol("q")
    n = sp.Symbol("n", integer=True, nonzero=True)
    atoms = [a, b, c, q, n, _SIN(c), _COS(c), sp.Function("f")(a, q), sp.atan(q), sp.pi]
    coefficients = [1, -1, 2, -3, sp.Rational(1, 2), sp.Rational(-2, 3)]

    def product() -> sp.Expr:
        picks = rng.integers(0, len(atoms), int(rng.integers(0, 3)))
        powers = [atoms[i] ** int(rng.choice([1, 1, 2, -1])) for i in picks]
        return coefficients[int(rng.integers(0, len(coefficients)))] * sp.Mul(*powers)

    answered = 0
    for _ in range(24):
        terms = []
        for _ in range(int(rng.integers(1, 4))):
            t = product()
            if rng.random() < 0.5:
                t = t / (product() + product())
            terms.append(t)
        e = sp.Add(*terms) * (product() + 1 if rng.random() < 0.3 else 1)
        if not in_class(e) or e.is_Atom:
            continue
        _same_as_simplify(e)
        answered += 1
    assert answered >= 18  # the test's premise: the class is met


@pytest.mark.parametrize("seed", range(3))
def test_cancel_is_canonical_where_the_replay_skips_it(seed):
    """rational_simplify does not run two of simplify's cancels (without pi): cancel of a
    rational function of independent atoms is a function of its value, so cancel of the
    expanded first result, and of any form of the same value (together, factor_terms,
    expand), is the first result. Checked on seeded random functions of the class, with
    rational_simplify against sp.simplify on each."""
    from sympy.simplify.simplify import _mexpand

    rng = np.random.default_rng(40 + seed)
    a, b = sp.symbols("a b", positive=True)
    c, q = sp.Symbol("c", real=True), sp.Symbol("q")
    atoms = [a, b, c, q, _SIN(c), _COS(c), sp.Function("f")(a, q), sp.atan(q)]
    coefficients = [1, -1, 2, -3, sp.Rational(1, 2), sp.Rational(-2, 3), sp.Rational(5, 7)]

    def product() -> sp.Expr:
        picks = rng.integers(0, len(atoms), int(rng.integers(0, 4)))
        powers = [atoms[i] ** int(rng.choice([1, 2, -1, 3])) for i in picks]
        return coefficients[int(rng.integers(0, len(coefficients)))] * sp.Mul(*powers)

    checked = 0
    for _ in range(16):
        terms = [product() / (product() + product()) for _ in range(int(rng.integers(1, 3)))]
        e = sp.Add(*terms, product()) * (product() + 1)
        if not in_class(e) or e.is_Atom:
            continue
        first = sp.srepr(sp.cancel(e))
        for form in (_mexpand(sp.cancel(e)), sp.together(e), sp.factor_terms(e), sp.expand(e)):
            assert sp.srepr(sp.cancel(form)) == first, (e, form)
        _same_as_simplify(e)
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize(
    "e",
    [
        sp.sin(s.phi) + s.L,  # a trig function: trigsimp's business
        sp.Float(0.5) * s.L + s.d,  # a float
        sp.sqrt(s.L) + s.d,  # a power that is no integer
        sp.exp(s.L) + s.d,
        sp.E**2 + s.d,  # exp(2)
        sp.log(s.L) + s.d,
        sp.Function("f")(s.L + 1) + s.d,  # an argument that simplify would simplify
        sp.Function("f")(sp.Symbol("z", zero=True)) + s.d,  # f(z) is f(0) once simplified
        sp.Symbol("A", commutative=False) * s.L + s.d,
        s.L,  # an atom: simplify's own rule
        sp.Eq(s.L, s.d),  # no expression
    ],
)
def test_declines_outside_its_class(e):
    assert rational_simplify(e) is None


def test_declines_on_another_sympy(monkeypatch):
    monkeypatch.setattr(rs, "_SYMPY_1_14", False)
    assert rational_simplify(_entries()[0]) is None


def test_simplify_once_takes_it_without_sympy_simplify(monkeypatch):
    """simplify_once answers a rational function the quick forms do not cover by the
    replica: sp.simplify is not called."""
    e = _entries()[-1]

    def refuse(*args, **kwargs):
        raise AssertionError("sp.simplify called")

    monkeypatch.setattr(sp, "simplify", refuse)
    assert simplify_once.__wrapped__(e) == -s.K_2 / (
        s.I_c + 2 * s.I_m + 2 * s.L**2 * s.m_w + s.d**2 * s.m_c
    )
