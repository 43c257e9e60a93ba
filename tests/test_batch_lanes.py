"""The batch's lanes (wmr_sym.integrate.lanes): 8 runs at once in AVX-512, 4 in AVX2, or the
scalar step one lane after another give the same doubles, and the same as the scalar step
run alone (the bench's floor); sin and cos of one angle are paired only where both read
the same value of it."""

from __future__ import annotations

import numpy as np
import pytest

from wmr_sym.integrate.compiled import DEFAULT_FLAGS, compiler

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")

#: the widths a test can ask for: the machine's own (8 with AVX-512, else 4), AVX2's 4,
#: and the scalar functions once per lane
WIDTHS = {"machine": (), "avx2": ("-DWMR_LANES=4",), "scalar": ("-DWMR_SCALAR_LANES",)}
OVER = {"t_final": 3.0}
#: no limit (smooth), a torque limit the starts saturate, and a wheel speed limit (the
#: kink search, each run's scalar law); 11 runs: a group not full (its lanes repeat a run)
LIMITS = [{}, {"tau_max": 2.0}, {"tau_max": 20.0, "wheel_speed_max": 8.0}]
N = 11


def _initial(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.normal(0, 1.0, N), rng.normal(0, 1.0, N), rng.uniform(-2.5, 2.5, N),
         rng.normal(0, 0.3, N), np.zeros(N)]
    )  # fmt: skip


@pytest.fixture(scope="module")
def runs():
    """Every metric of each width on each limit set (one library per width)."""
    from wmr_sym.run.batch import Batch

    out = {}
    for name, extra in WIDTHS.items():
        for i, limits in enumerate(LIMITS):
            b = Batch("paper", overrides=OVER | limits, flags=(*DEFAULT_FLAGS, *extra))
            out[name, i] = (b.run(initial=_initial(40 + i)), b)
    return out


@needs_cc
@pytest.mark.slow
def test_every_width_gives_the_same_doubles(runs):
    for i in range(len(LIMITS)):
        ref, _ = runs["machine", i]
        for name in ("avx2", "scalar"):
            res, _ = runs[name, i]
            for k, v in ref.items():
                if v.dtype == object:
                    np.testing.assert_array_equal(res[k], v, err_msg=f"{name} {i} {k}")
                else:  # bit for bit, NaN where NaN
                    assert np.array_equal(res[k], v, equal_nan=True), (name, i, k)
    # the limits did what they are here for: saturated and wheel-limited rows, refined ones
    sat = runs["machine", 1][0]["peak_torque"].max(axis=1)
    assert np.sum(sat >= 2.0 * (1 - 1e-6)) >= N // 2
    assert np.any(runs["machine", 2][0]["peak_wheel_speed"] >= 0.85 * 8.0)
    assert any(np.any(runs["machine", i][0]["step"] < 0.16 * 0.99) for i in range(3))


@needs_cc
@pytest.mark.slow
def test_lanes_equal_the_scalar_step_run_alone(runs):
    """Every run's final state equals the compiled scalar step chained one run at a time
    on the run's reported step (the bench's floor, CompiledRunner: no lanes), to the last
    bit."""
    import math

    from wmr_sym.app.bench import _fine_floor

    for i in range(len(LIMITS)):
        res, b = runs["machine", i]
        X0, P = b.inputs(initial=_initial(40 + i))
        levels = np.array([round(math.log2(b.max_step / h)) for h in res["step"]])
        for level in np.unique(levels):
            rows = levels == level
            alone = _fine_floor(b, X0[rows], P[rows], int(level))[:, :5]
            assert np.array_equal(alone, res["final_state"][rows]), (i, level)


@needs_cc
@pytest.mark.slow
def test_the_width_is_the_machines(runs):
    """8 lanes in vector registers where the compiler targets AVX-512F, 4 with AVX2 only;
    forced to 4 or to the scalar loop by the flags."""
    from wmr_sym.integrate.compiled import _host_cpu

    flags = _host_cpu().split("flags=")[-1].split()
    avx512, avx2 = "avx512f" in flags, "avx2" in flags
    assert runs["machine", 0][1].functions().lanes == ((8, True) if avx512 else (4, avx2))
    assert runs["avx2", 0][1].functions().lanes == (4, avx2)
    assert runs["scalar", 0][1].functions().lanes[1] is False


def test_sin_and_cos_pair_only_on_the_same_value():
    from wmr_sym.integrate.lanes import sincos_pairs

    lines = [
        "a1=cos(a0);",  # 0: pairs with 2
        "a2=(a1*a3);",
        "a4=sin(a0);",  # 2
        "a5=sin(a3);",  # 3: a3 is overwritten before its cos
        "a3=(a3+a2);",
        "a6=cos(a3);",  # 5: another value of a3; pairs with 7
        "a7=(a6-a5);",
        "a3=sin(a3);",  # 7: overwrites a3 itself, after reading it
        "a8=cos(a8);",  # 8: overwrites its own angle: the next sin reads another value
        "a9=sin(a8);",
    ]
    assert sincos_pairs(lines) == {0: 2, 5: 7}


def test_the_heading_errors_sines_come_from_the_headings():
    """The batch's law at a sample takes sin and cos of the two headings (the reference's is
    shared by a group's lanes), none of their difference, and gives the law written
    directly (sin of the difference) to rounding at random samples."""
    import casadi as ca

    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.model import trig
    from wmr_sym.run import batch as bm
    from wmr_sym.run.sim import prepare

    sc = prepare("paper")
    loop, ref = scenario_loop(sc)
    ours = bm.output_metrics(loop, "m")
    saved = bm.share_angle_differences
    try:  # the same function without the rewrite
        bm.share_angle_differences = lambda f, either=False: f
        direct = bm.output_metrics(loop, "m_direct")
    finally:
        bm.share_angle_differences = saved
    assert saved is trig.share_angle_differences

    def trig_of_differences(f: ca.Function) -> tuple[int, int]:
        """(sin and cos instructions, those of them whose angle is a difference)"""
        n = f.n_instructions()
        ops = [f.instruction_id(k) for k in range(n)]
        args = [f.instruction_input(k) for k in range(n)]
        dest = [f.instruction_output(k) for k in range(n)]
        producer = trig._producers(ops, args, dest)
        calls = [k for k in range(n) if ops[k] in (ca.OP_SIN, ca.OP_COS)]
        return len(calls), sum(ops[producer[k][0]] == ca.OP_SUB for k in calls)

    assert trig_of_differences(ours) == (4, 0)  # the heading's and the reference heading's
    assert trig_of_differences(direct) == (4, 2)  # the heading's and the difference's
    _, P = loop.pack(sc, ref)
    rng = np.random.default_rng(5)
    for _ in range(20):
        coef = rng.normal(size=4 * 8) * 3.0
        w, t = rng.uniform(-0.2, 1.0, 4), rng.uniform(0, 20)
        a = np.concatenate([v.full().ravel() for v in ours(coef, w, t, P)])
        b = np.concatenate([v.full().ravel() for v in direct(coef, w, t, P)])
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


@needs_cc
@pytest.mark.slow
def test_summarys_grid_pass_is_the_same_at_every_width():
    """summary()'s compiled pass over the output grid (e and tau at up to WMR_LANES times of
    one step at once, the step's coefficients shared by the lanes) gives the same doubles at
    the machine's width, at AVX2's and on the scalar loop, on a saturated run."""
    from wmr_sym.integrate import rosenbrock as ros
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.outcome import N_SUBWINDOWS, subwindow
    from wmr_sym.run.sim import output_grid, prepare

    sc = prepare("paper", overrides={"tau_max": 2.0, "t_final": 6.0})
    loop, ref = scenario_loop(sc)
    X0, P = loop.pack(sc, ref)
    grid = output_grid(6.0, float(sc.sim["dt"]))
    sub = subwindow(grid, 6.0)
    got = []
    for extra in WIDTHS.values():
        run, _ = ros.loop_functions(loop, flags=(*DEFAULT_FLAGS, *extra))
        traj = run(X0, P, ros.cached_schedule(6.0, ros.DEFAULT_STEP, 1))
        red = ros.grid_reductions(loop, traj, grid, P, run, sub, N_SUBWINDOWS)
        assert red is not None
        got.append(np.concatenate([np.ravel(v) for v in red.values()]))
    assert np.any(got[0][3:5] >= 2.0 * (1 - 1e-9))  # the torque saturated
    assert all(np.array_equal(g, got[0]) for g in got[1:])
