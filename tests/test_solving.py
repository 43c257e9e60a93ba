"""derive.algebra.solving: the equations derive solves without sp.solve.

``principal_zeros`` is ``sp.solve``'s list on its class, for every assumption a symbol can
carry that changes it; ``linear_solution`` is a solution of the equation (its residual
cancels to 0), the value ``sp.solve`` finds, with the common factors cancelled."""

from __future__ import annotations

import random

import pytest
import sympy as sp

from derive.algebra.solving import linear_solution, principal_zeros

ASSUMPTIONS = [
    {},
    {"real": True},
    {"positive": True},
    {"negative": True},
    {"nonzero": True},
    {"nonnegative": True},
    {"integer": True},
    {"extended_real": True},
    {"zero": True},
]


@pytest.mark.parametrize("assumptions", ASSUMPTIONS, ids=str)
def test_principal_zeros_are_sp_solves_list(assumptions):
    x = sp.Symbol("x", **assumptions)
    for eq in (x, x**2, x**3, sp.sin(x)):
        got = principal_zeros(eq, x)
        if x.is_zero:  # the equation is 0 = 0 or x = 0 with x known: sp.solve's business
            assert got is None
            continue
        assert got == sp.solve(eq, x), (eq, assumptions)


def test_principal_zeros_decline_other_equations():
    x, y = sp.symbols("x y", real=True)
    for eq in (2 * x, x**2 - 1, sp.cos(x), sp.sin(2 * x), x * y, sp.sin(x) + 1, x**sp.S.Half):
        assert principal_zeros(eq, x) is None


def test_linear_solutions_solve_their_equation_as_sp_solve_does():
    """Seeded random a k + b (a and b polynomials in real and positive symbols and a sine):
    one solution, which makes the equation 0, equal in value to sp.solve's."""
    rng = random.Random(12)
    syms = [*sp.symbols("a b c", real=True), *sp.symbols("p q", positive=True)]
    atoms = [*syms, sp.sin(syms[0])]
    k = sp.Symbol("k", real=True)

    def poly():
        out = sp.S.Zero
        for _ in range(rng.randint(1, 3)):
            term = sp.Rational(rng.choice([1, 2, -1, -3]), rng.choice([1, 2]))
            for _ in range(rng.randint(0, 2)):
                term *= rng.choice(atoms)
            out += term
        return out

    checked = 0
    for _ in range(60):
        eq = sp.expand(poly() * k + poly())
        got = linear_solution([sp.S.Zero, eq], [k])
        if not eq.has(k):
            assert got is None
            continue
        (sol,) = got
        assert sp.cancel(eq.subs(sol)) == 0
        (ref,) = sp.solve([sp.S.Zero, eq], [k], dict=True)
        assert sp.cancel(ref[k] - sol[k]) == 0
        checked += 1
    assert checked > 40


def test_linear_solution_drops_what_the_unknowns_assumptions_exclude_and_declines_the_rest():
    k, x = sp.Symbol("k", positive=True), sp.Symbol("x", real=True)
    assert linear_solution([k + 1], [k]) == [] == sp.solve([k + 1], [k], dict=True)
    assert linear_solution([k - x], [k]) == [{k: x}] == sp.solve([k - x], [k], dict=True)
    for eqs, unknowns in (
        ([k**2 - x], [k]),  # degree two
        ([1 / k - x], [k]),  # k in a denominator
        ([sp.sin(k) - x], [k]),  # k in a function
        ([k - x, k - 1], [k]),  # two equations
        ([k - x], [k, x]),  # two unknowns
        ([x], [k]),  # no k
    ):
        assert linear_solution(eqs, unknowns) is None, eqs
