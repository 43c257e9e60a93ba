"""RODAS4 (wmr_sym.integrate.rosenbrock): its order, stiff behaviour, dense output and step schedule,
each checked against a closed-form solution or CVODES."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wmr_sym.integrate import rosenbrock as ros

SEED = 20261217


def _run(rhs: ca.Function, x0, t_final: float, steps: np.ndarray, p=()):
    """Chained steps on the VM: (final state, per-step (start, h, coef))."""
    step = ros.step_function(rhs, "test_step")
    x, t, out = np.array(x0, dtype=float), 0.0, []
    for h in steps:
        x1, coef, _ = step(x, t, h, list(p))
        out.append((t, h, np.array(coef).ravel()))
        x, t = np.array(x1).ravel(), t + h
    assert t == pytest.approx(t_final)
    return x, out


def _oscillator() -> ca.Function:
    """x'' = -x - 0.1 x' + sin(2 t) as a first-order system (non-stiff, time-dependent)."""
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("p", 0)
    return ca.Function("osc", [t, x, p], [ca.vertcat(x[1], -x[0] - 0.1 * x[1] + ca.sin(2 * t))])


def _reference(rhs: ca.Function, x0, times) -> np.ndarray:
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", len(x0)), ca.SX.sym("p", 0)
    dae = {"t": t, "x": x, "p": p, "ode": rhs(t, x, p)}
    opts = {"abstol": 1e-13, "reltol": 1e-13, "max_num_steps": 10**6}
    F = ca.integrator("ref", "cvodes", dae, 0.0, list(times), opts)
    return np.array(F(x0=x0)["xf"])


def test_order_four_on_a_smooth_problem():
    rhs, x0, T = _oscillator(), [1.0, 0.0], 4.0
    exact = _reference(rhs, x0, [T])[:, -1]
    errs = [np.abs(_run(rhs, x0, T, np.full(n, T / n))[0] - exact).max() for n in (20, 40, 80)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(3.6 < q < 4.6 for q in orders), (errs, orders)


def test_dense_output_is_third_order_inside_the_steps():
    rhs, x0, T = _oscillator(), [1.0, 0.0], 2.0
    errs = []
    for n in (20, 40):
        _, steps = _run(rhs, x0, T, np.full(n, T / n))
        mids = np.array([t0 + 0.37 * h for t0, h, _ in steps])
        ref = _reference(rhs, x0, mids)
        w = ros.dense_weights(np.array([0.37]))[0]
        got = np.array([coef.reshape(4, 2).T @ w for _, _, coef in steps]).T
        errs.append(np.abs(got - ref).max())
    assert 2.6 < math.log2(errs[0] / errs[1]) < 4.6, errs


def test_l_stable_and_stiffly_accurate():
    """x' = lambda (x - cos t), lambda = -1e6: steps of 0.1 s land on the slow manifold."""
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 1), ca.SX.sym("p", 0)
    rhs = ca.Function("stiff", [t, x, p], [-1e6 * (x - ca.cos(t))])
    xf, _ = _run(rhs, [5.0], 2.0, np.full(20, 0.1))
    slow = math.cos(2.0) + 1e-6 * math.sin(2.0)  # the slow manifold, to first order in 1/lambda
    assert abs(xf[0] - slow) < 1e-8


def test_schedule_start_up_equal_steps_and_landing():
    s = ros.schedule(20.0, 0.08, 2e-6, 1.2, landing=1e-4, h_slow=1e-3, growth_slow=1.08)
    assert s.sum() == pytest.approx(20.0, abs=1e-12)
    start = s[: np.argmax(s >= 0.079)]
    ratio, slow = start[1:] / start[:-1], start[:-1] >= 1e-3
    np.testing.assert_allclose(ratio[~slow], 1.2)  # fast growth below h_slow,
    np.testing.assert_allclose(ratio[slow], 1.08)  # slow from there to H
    assert slow.sum() > 30 and (~slow).sum() > 30
    one = ros.schedule(20.0, 0.08, 2e-6, 1.2, landing=1e-4, h_slow=math.inf)
    np.testing.assert_allclose((r := one[: np.argmax(one >= 0.079)])[1:] / r[:-1], 1.2)
    assert start[0] == 2e-6 and s.max() <= 0.08
    tail = s[-12:]
    assert tail[-1] <= 2e-4 and tail[-1] == pytest.approx(tail[-2])  # halves, then the rest
    np.testing.assert_allclose(tail[-7:-1] / tail[-8:-2], 0.5)
    plain = ros.schedule(20.0, 0.08, 2e-6, 1.2, landing=0.0)
    assert plain[-1] == pytest.approx(plain[-2]) and plain.sum() == pytest.approx(20.0)
    with pytest.raises(ValueError, match="landing=-1"):
        ros.schedule(1.0, landing=-1.0)


def test_cached_levels_halve_every_step():
    base, fine = ros.cached_schedule(20.0, 0.08, 0), ros.cached_schedule(20.0, 0.08, 1)
    np.testing.assert_array_equal(fine, np.repeat(base / 2, 2))
    coarse = ros.cached_schedule(20.0, 0.08, -1)
    assert coarse.sum() == pytest.approx(20.0) and coarse.size == -(-base.size // 2)


def test_landing_removes_the_stiff_offset_that_step_doubling_cannot_see():
    """The paper loop: without the landing the final omega is off by an O(h) offset that the
    doubled run shares, so the estimate is low; with it the estimate bounds the error."""
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.sim import prepare

    sc = prepare("paper", "kanayama", "com", {})
    loop, ref = scenario_loop(sc)
    X0, P = loop.pack(sc, ref)
    block = ros.vm_functions(loop)[0]
    exact = _loop_reference(loop, X0, P, 20.0)
    out = {}
    for landing in (0.0, ros.DEFAULT_LANDING):
        h0, h_slow = ros.DEFAULT_H0, ros.DEFAULT_H_SLOW
        fine = ros.schedule(20.0, 0.08, h0, ros.DEFAULT_GROWTH, landing, h_slow)
        coarse = ros.schedule(20.0, 0.16, 2 * h0, ros.DEFAULT_GROWTH, 2 * landing, 2 * h_slow)
        xf = ros.integrate(loop, X0, P, fine, block).final[:5]
        x2 = ros.integrate(loop, X0, P, coarse, block).final[:5]
        out[landing] = (np.abs(xf - exact).max(), np.abs(xf - x2).max())
    (err0, est0), (err1, est1) = out[0.0], out[ros.DEFAULT_LANDING]
    assert est0 < err0  # the blind spot
    assert err1 < err0 / 5 and err1 <= est1


def _loop_reference(loop, X0, P, T) -> np.ndarray:
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", X0.size), ca.SX.sym("p", P.size)
    dae = {"t": t, "x": x, "p": p, "ode": loop.rhs(t, x, p)}
    opts = {"abstol": 1e-14, "reltol": 1e-14, "max_num_steps": 10**7}
    return np.array(ca.integrator("ref", "cvodes", dae, 0.0, T, opts)(x0=X0, p=P)["xf"]).ravel()[:5]


def test_compiled_runner_chains_the_same_steps_as_the_vm_and_single_steps():
    """The compiled loop over the steps (C, through ctypes) gives the single steps' results
    chained one by one, on the paper loop, for two step counts (no recompilation)."""
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.sim import prepare

    sc = prepare("paper", "kanayama", "com", {})
    loop, ref = scenario_loop(sc)
    X0, P = loop.pack(sc, ref)
    compiled, vm = ros.loop_functions(loop)[0], ros.vm_functions(loop)[0]
    if not isinstance(compiled, ros.CompiledRunner):
        pytest.skip("no C compiler")
    rng = np.random.default_rng(SEED)
    for n in (7, 40):
        steps = rng.uniform(0.001, 0.08, n)
        a, b = compiled(X0, P, steps), vm(X0, P, steps)
        for got, want in ((a.x1, b.x1), (a.coef, b.coef), (a.err, b.err)):
            assert got.shape == want.shape
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(a.starts, ros.step_times(steps))
    step = vm.step  # and the VM chain is the single step applied n times
    x = X0
    for k, h in enumerate(steps):
        x1, coef, _ = (np.array(v).ravel() for v in step(x, a.starts[k], h, P))
        np.testing.assert_allclose(a.x1[k], x1, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(a.coef[k], coef, rtol=1e-13, atol=1e-13)
        x = x1
    with pytest.raises(ValueError, match="x0 has 3 entries"):
        compiled(X0[:3], P, steps)


def test_default_schedule_trajectory_error_is_small_and_bounded_by_step_doubling():
    """The paper run on the default schedule against CVODES at 1e-12 on the output grid:
    within 2e-4 (relative above 1) everywhere, the transient included (one growth ratio 1.2
    to 80 ms gave 1.1e-3), and the doubled run's difference, the batch's trajectory
    estimate, is at least the largest true error (and within the batch's 1e-3)."""
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.sim import prepare, simulate

    ref = simulate("paper", integrator="cvodes", abstol=1e-12, reltol=1e-12)
    sc = prepare("paper", "kanayama", "com", {})
    loop, r = scenario_loop(sc)
    X0, P = loop.pack(sc, r)
    run = ros.loop_functions(loop)[0]
    x = {
        lv: ros.grid_states(loop, ros.integrate(loop, X0, P, ros.cached_schedule(20.0, ros.DEFAULT_STEP, lv), run), ref.t, run)[:, :5]
        for lv in (0, -1)
    }  # fmt: skip
    true = np.max(np.abs(x[0] - ref.state) / np.fmax(1.0, np.abs(ref.state)))
    estimate = np.max(np.abs(x[0] - x[-1]) / np.fmax(1.0, np.abs(x[0])))
    assert true < 2e-4 and true <= estimate < 1e-3, (true, estimate)
