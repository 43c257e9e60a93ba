"""derive.wheels.matrices gives SymPy's own derivatives and products (the same expressions,
so generated/ does not change), and the Ackermann tie, opaque while the dynamics are
formed, comes back as SymPy's derivatives of the tie (issue 33's derive time).

The independent route is SymPy itself: ``sp.diff``, ``Matrix.jacobian`` and ``Matrix *``
on the very matrices derive.wheels.dynamics differentiates and multiplies, compared by
``srepr`` (the expression tree, not only its value), on a seeded sample of entries.
"""

from __future__ import annotations

import functools
import operator
import random

import numpy as np
import pytest
import sympy as sp

from derive.wheels.dynamics import Dynamics
from derive.wheels.matrices import diff, jacobian, matmul
from derive.wheels.spec import wheeled
from derive.wheels.theory import theta


@pytest.fixture(scope="module", params=["twosteer12", "ackermann"])
def dyn(request) -> Dynamics:
    """A (1,2) robot (two steered wheels, S rich in sines and cosines) and the Ackermann car
    (its follower's angle an opaque function of the lead angle)."""
    return Dynamics(wheeled(request.param))


def test_diff_is_sympys_expression_for_expression(dyn):
    rng = random.Random(33)
    M, S = dyn._M, dyn._S
    entries = [e for m in (M, S, M.xreplace({theta: 0})) for e in m if e != 0]
    checked = 0
    for e in rng.sample(entries, min(40, len(entries))):
        for x in dyn.q:
            got, want = diff(e, x), sp.diff(e, x)
            assert sp.srepr(got) == sp.srepr(want), (e, x)
            checked += want != 0
    assert checked > 10  # many pairs differentiate something
    assert sp.srepr(jacobian(S[:, :1], dyn.q)) == sp.srepr(S[:, :1].jacobian(dyn.q))


def test_matmul_is_sympys_product(dyn):
    S0, M0 = dyn._S.xreplace({theta: 0}), dyn._M.xreplace({theta: 0})
    for a, b in ((S0.T, M0), (matmul(S0.T, M0), S0), (S0, dyn.nu), (S0.T, dyn.E)):
        got, want = matmul(a, b), a * b
        assert got.shape == want.shape
        assert [sp.srepr(u) for u in got] == [sp.srepr(v) for v in want]
    with pytest.raises(ValueError, match="shapes"):
        matmul(S0, M0)


def test_the_untied_derivatives_are_the_ties():
    """The opaque tied angle beta_4(beta_3) and its first two derivatives, untied, are the
    Ackermann expression and SymPy's derivatives of it, at seeded angles (and no opaque
    function is left in what the dynamics export)."""
    dyn = Dynamics(wheeled("ackermann"))
    kin = dyn._kin
    ((angle, tie),) = kin.opaque.items()
    lead = kin.leaders[0].state
    rng = np.random.default_rng(34)
    vals = dyn.robot.defaults
    for order in (1, 2):
        got = kin.untie(sp.Derivative(angle, (lead, order)))
        want = sp.diff(tie, lead, order)
        for b in rng.uniform(-1.2, 1.2, 4):
            at = {**vals, lead: b}
            assert abs(float(got.xreplace(at)) - float(want.xreplace(at))) < 1e-12
    assert kin.untie(angle) == tie
    # untie_all (the subexpressions the matrices share replaced once) is untie, matrix by matrix
    both = kin.untie_all(dyn._M, dyn._S)
    assert [sp.srepr(u) for m in both for u in m] == [
        sp.srepr(u) for m in (kin.untie(dyn._M), kin.untie(dyn._S)) for u in m
    ]
    for m in (*dyn.reduced, dyn.M, dyn.S):
        assert not m.atoms(sp.Derivative) and not m.has(angle)


def test_M_at_theta_0_is_the_expanded_M_substituted(dyn):
    """Dynamics._at0 forms M and dM/dtheta at theta = 0 from the bodies' J at theta = 0:
    the very expressions of expanding M(q) (sin, cos theta in it), differentiating it
    (SymPy's sp.diff) and substituting theta = 0."""
    M0, M1 = dyn._at0
    full = dyn._M
    want0 = full.xreplace({theta: 0})
    want1 = full.applyfunc(lambda e: sp.diff(e, theta)).xreplace({theta: 0})
    assert [sp.srepr(u) for u in M0] == [sp.srepr(v) for v in want0]
    assert [sp.srepr(u) for u in M1] == [sp.srepr(v) for v in want1]
    assert any(v != 0 for v in M1)  # theta's derivative is not all zero


def test_expanded_sum_is_sympys_expand():
    """expanded_sum of products of sums of monomials (roots among the coefficients, powers
    of sines, an undefined function and its derivative) is sp.expand's expression; factors
    expand would rewrite (a power of a sum, log of a product of positives, exp of a sum)
    go to sp.expand itself."""
    from derive.wheels.matrices import expanded_sum

    a, b, m = sp.symbols("a b m", real=True)
    p, s = sp.symbols("p s", positive=True)
    u = sp.Function("u", real=True)(b)
    pool = [
        a,
        -b,
        sp.sqrt(2) / 2 * a - b * sp.sin(b),
        a * sp.cos(b) ** 2 + sp.sin(b + sp.pi / 6),
        sp.Derivative(u, b) * m + 3,
        sp.sqrt(3) * sp.cos(u) - sp.Rational(1, 2) * a / p,
        sp.Integer(2),
    ]
    odd = [(a + b) ** 2, sp.log(p * s), sp.exp(a + b), sp.sin(2 * (a + b) * m)]
    rng = random.Random(35)
    for trial in range(40):
        items = []
        for _ in range(rng.randint(1, 4)):
            pick = pool + (odd if trial % 4 == 3 else [])
            items.append(tuple(rng.choice(pick) for _ in range(rng.randint(1, 3))))
        want = sp.expand(sp.Add(*[functools.reduce(operator.mul, f) for f in items]))
        assert sp.srepr(expanded_sum(items)) == sp.srepr(want), items


@pytest.mark.parametrize("deg", [0, -0.0, 45, -90, 120, 240.0, 22.5, 7.5, -33.3, 1e7])
def test_degrees_are_nsimplifys_multiples_of_pi(deg):
    """A wheel file's angle (remembered by value, a whole number of degrees taken as that
    integer) is what nsimplify makes of it, times pi/180."""
    from derive.wheels.spec import degrees

    want = sp.nsimplify(float(deg), rational=True) * sp.pi / 180
    assert sp.srepr(degrees("wheel[1].alpha", deg)) == sp.srepr(want)


def test_christoffel_terms_that_cancel_add_nothing():
    """Dynamics.reduced leaves out a Christoffel term (a + b - c) qdot_i whose a + b - c
    cancels: SymPy's product 0 * qdot_i is 0 for a finite qdot_i (flatten's test for an
    infinite factor), on every wheel-list robot's qdot = S(theta = 0) nu."""
    from derive.wheels.spec import wheel_list_robots

    for name in wheel_list_robots():
        d = Dynamics(wheeled(name))
        qdot = matmul(d._S.xreplace({theta: 0}), d.nu)
        for q in qdot:
            assert sp.Mul(sp.S.Zero, q) is sp.S.Zero, (name, q)
            assert sp.Add(sp.Mul(sp.S.Zero, q), q) == q
