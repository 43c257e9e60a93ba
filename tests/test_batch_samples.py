"""The batch's metrics with the law evaluated per step (``IN_LONG_STEP``) and the tracking
error at the output times of a long step interpolated from its nodes, against the law and
e evaluated at every output time (the sampling before it): the peaks, the outcome and the
estimates must not move, the RMS error only by the interpolation (below 1e-8, relative),
and the settling time only by its finer interpolation; and the metrics against an
independent run (scipy's LSODA on the loop typed from the paper, rtol 1e-10)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="needs a C compiler"
)


def _runs(monkeypatch, per_step: bool, scenario_kw: dict, inputs: dict):
    from wmr_sym.run import batch as bm

    if not per_step:  # every output time evaluates the whole metrics function, as before
        monkeypatch.setattr(bm, "IN_LONG_STEP", ())
    b = bm.Batch("paper", **scenario_kw)
    first, _, _, slot, _, full, _ = bm._samples(
        b.grid, bm.ros.cached_schedule(float(b.grid[-1]), b.max_step), bm.IN_STEP,
        bm.IN_LONG_STEP,
    )  # fmt: skip
    return b.run(**inputs), int(np.sum(full == 0)), int(np.sum(slot >= 0))


@needs_cc
@pytest.mark.parametrize(
    "scenario_kw",
    [
        {},  # the paper's Section V run (20 s)
        {"variant": "printed", "point": "com", "overrides": {"t_final": 30.0}},
    ],
)
def test_per_step_law_keeps_every_metric(monkeypatch, scenario_kw):
    from wmr_sym.app.bench import monte_carlo_inputs

    inputs = monte_carlo_inputs(48, seed=11)
    inputs["initial"][:, :2] *= 8.0  # larger starts: longer transients, later peaks
    new, e_only, outputs = _runs(monkeypatch, True, scenario_kw, inputs)
    monkeypatch.undo()
    old, e_only_old, _ = _runs(monkeypatch, False, scenario_kw, inputs)
    assert e_only_old == 0 and e_only > outputs // 2  # most output times: e alone
    for k in ("peak_torque", "peak_wheel_speed", "final_state", "error_estimate"):
        np.testing.assert_array_equal(new[k], old[k], err_msg=k)
    # e interpolated at the output times of the long steps (degree 4 through 5 nodes)
    np.testing.assert_allclose(new["rms_error"], old["rms_error"], rtol=1e-8, atol=1e-12)
    assert np.array_equal(new["outcome"], old["outcome"])
    for k in ("offset_m", "offset_rad"):  # the final window's statistics, interpolated too
        np.testing.assert_allclose(new[k], old[k], rtol=1e-6, atol=1e-10, err_msg=k)
    settled = np.isfinite(old["settling_time"])
    assert np.array_equal(np.isfinite(new["settling_time"]), settled)
    np.testing.assert_allclose(
        new["settling_time"][settled], old["settling_time"][settled], rtol=5e-4
    )


@needs_cc
def test_interpolated_metrics_match_an_independent_lsoda_run():
    """RMS error, final-window offsets and settling time of seeded paper runs against the
    same metrics of scipy's LSODA (rtol 1e-10) on the closed loop typed from the paper
    (:func:`wmr_sym.app.bench.user_rhs`), e on the output grid (phi~ wrapped): the batch
    interpolates e at the output times of its long steps, LSODA evaluates it there."""
    from scipy.integrate import solve_ivp

    from wmr_sym.app.bench import _user_problem
    from wmr_sym.run import outcome
    from wmr_sym.run.batch import Batch

    f, X0, grid = _user_problem()
    rng = np.random.default_rng(34)
    n = 3
    starts = np.column_stack(
        [rng.normal(0, 1.5, n), rng.normal(0, 1.5, n), rng.uniform(-0.8, 0.8, n)]
    )
    b = Batch("paper", n_threads=1)
    res = b.run(initial=np.column_stack([starts, np.tile(X0[3:5], (n, 1))]))
    for i in range(n):
        sol = solve_ivp(
            f, (0.0, grid[-1]), [*starts[i], *X0[3:]], method="LSODA", t_eval=grid,
            rtol=1e-10, atol=1e-12,
        )  # fmt: skip
        x, y, ph, _, _, xr, yr, phr = sol.y
        c, s = np.cos(ph), np.sin(ph)
        e = np.column_stack(
            [c * (xr - x) + s * (yr - y), -s * (xr - x) + c * (yr - y),
             np.arctan2(np.sin(phr - ph), np.cos(phr - ph))]
        )  # fmt: skip
        rms = np.sqrt(np.mean(e**2, axis=0))
        # the integration's own error on the grid (its estimate: 4.6e-4 on the transient
        # of the first run) moves the RMS by 1e-7; the interpolation by 1e-10
        assert np.max(np.abs(res["rms_error"][i] - rms)) < 1e-6
        wmax, wmin = outcome.window_stats(grid, e)  # the final window's statistics
        cls = outcome.classify(wmax[None], wmin[None], grid[-1], e[-1:], np.array([False]), 1e-3)
        assert res["outcome"][i] == cls["outcome"][0]
        for k in outcome.OUTCOME_COLUMNS:
            np.testing.assert_allclose(res[k][i], cls[k][0], rtol=1e-5, atol=1e-7, err_msg=k)
        settle = outcome.settling_time(grid, np.hypot(e[:, 0], e[:, 1]), b.band)
        assert abs(res["settling_time"][i] - settle) < 2e-3  # samples h / 4 apart in steps
