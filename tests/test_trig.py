"""wmr_sym.model.trig: sin/cos of angle differences rebuilt from those of the angles."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wmr_sym.integrate import rosenbrock as ros
from wmr_sym.model.trig import share_angle_differences

SEED = 20261217


def _trig_count(f: ca.Function) -> int:
    ids = [f.instruction_id(k) for k in range(f.n_instructions())]
    return ids.count(ca.OP_SIN) + ids.count(ca.OP_COS)


def _toy() -> ca.Function:
    """sin/cos of a - b next to sin a and cos b (shareable), and of a - c (c has none)."""
    x = ca.SX.sym("x", 3)
    a, b, c = x[0], x[1], x[2]
    d = a - b
    out = ca.vertcat(
        ca.sin(a) * x[2] + ca.cos(b),
        ca.sin(d) * x[2] - 3 * ca.cos(d),
        ca.sin(a - c),
    )
    return ca.Function("toy", [x], [out, ca.sparsify(ca.vertcat(d, 0))], ["x"], ["y", "d"])


def test_shared_differences_give_the_same_values_with_fewer_sines_and_cosines():
    f = _toy()
    g = share_angle_differences(f)
    assert g is not f and g.name() == "toy" and g.name_in() == ["x"]
    assert g.name_out() == ["y", "d"] and g.sparsity_out(1) == f.sparsity_out(1)
    # sin(a - b), cos(a - b) replaced; sin(a), cos(a), sin(b), cos(b) are then needed, and
    # sin(a - c) stays (c has no sine or cosine of its own)
    assert _trig_count(f) == 5 and _trig_count(g) == 5  # cos(a), sin(b) new, two removed
    rng = np.random.default_rng(SEED)
    for x in rng.uniform(-10, 10, (200, 3)):
        for u, v in zip(f(x), g(x), strict=True):
            np.testing.assert_allclose(np.array(v), np.array(u), rtol=0, atol=1e-14)


def test_nothing_to_share_returns_the_function_itself():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.sin(x[0] - x[1]) + x[0]])  # no sin/cos of x[0] or x[1]
    assert share_angle_differences(f) is f
    m = ca.MX.sym("m", 2)
    mx = ca.Function("g", [m], [ca.sin(m[0] - m[1]) * ca.sin(m[0]) * ca.cos(m[1])])
    assert share_angle_differences(mx) is mx  # only SX functions are rewritten


def test_paper_step_takes_a_third_fewer_sincos_and_agrees_along_the_run():
    """The RODAS4 step of the paper loop: 12 sin + 12 cos instead of 18 + 18, and the same
    step (to 1e-13) at the states of the paper run."""
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.sim import prepare

    sc = prepare("paper", "kanayama", "com", {})
    loop, ref = scenario_loop(sc)
    X0, P = loop.pack(sc, ref)
    plain = ros.step_function(loop.flow, "plain", loop.beyond, share_trig=False)
    shared = ros.step_function(loop.flow, "shared", loop.beyond)
    assert _trig_count(plain) == 36 and _trig_count(shared) == 24
    steps = ros.cached_schedule(20.0, ros.DEFAULT_STEP, 0)
    traj = ros.vm_functions(loop)[0](X0, P, steps)
    for k in np.linspace(0, steps.size - 1, 25).astype(int):
        x = traj.x1[k - 1] if k else X0
        args = (x, traj.starts[k], steps[k], P)
        (x1, coef, err), (y1, doef, derr) = plain(*args), shared(*args)
        np.testing.assert_allclose(np.array(y1), np.array(x1), rtol=1e-13, atol=1e-13)
        # the dense-output and error terms are sums of stage increments with coefficients
        # up to 34 (and 1 / h in the stages): their differences are larger, not relative
        np.testing.assert_allclose(np.array(doef), np.array(coef), rtol=0, atol=1e-11)
        np.testing.assert_allclose(np.array(derr), np.array(err), rtol=0, atol=1e-11)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_identity_signs(sign):
    """Both identities, with the difference either way round."""
    x = ca.SX.sym("x", 2)
    a, b = (x[0], x[1]) if sign > 0 else (x[1], x[0])
    f = ca.Function("f", [x], [ca.vertcat(ca.sin(a - b), ca.cos(a - b), ca.sin(a), ca.cos(b))])
    g = share_angle_differences(f)
    assert g is not f
    for x0 in np.random.default_rng(SEED).uniform(-7, 7, (50, 2)):
        np.testing.assert_allclose(np.array(g(x0)), np.array(f(x0)), rtol=0, atol=1e-15 * 4)
