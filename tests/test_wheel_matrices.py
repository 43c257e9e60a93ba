"""derive.wheels.matrices gives SymPy's own derivatives and products (the same expressions,
so generated/ does not change), and the Ackermann tie, opaque while the dynamics are
formed, comes back as SymPy's derivatives of the tie (issue 33's derive time).

The independent route is SymPy itself: ``sp.diff``, ``Matrix.jacobian`` and ``Matrix *``
on the very matrices derive.wheels.dynamics differentiates and multiplies, compared by
``srepr`` (the expression tree, not only its value), on a seeded sample of entries.
"""

from __future__ import annotations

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
    for m in (*dyn.reduced, dyn.M, dyn.S):
        assert not m.atoms(sp.Derivative) and not m.has(angle)
