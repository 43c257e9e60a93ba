"""The batch's metrics with the law evaluated per step (``IN_LONG_STEP``) against the law
evaluated at every output time (the sampling before it): the output times of a long step
only need the tracking error, so the peaks, the RMS error, the outcome and the estimates
must not move, and the settling time only by its finer interpolation."""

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
    first, _, _, slot, _, full = bm._samples(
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
    for k in ("peak_torque", "peak_wheel_speed", "rms_error", "final_state", "error_estimate"):
        np.testing.assert_array_equal(new[k], old[k], err_msg=k)
    assert np.array_equal(new["outcome"], old["outcome"])
    settled = np.isfinite(old["settling_time"])
    assert np.array_equal(np.isfinite(new["settling_time"]), settled)
    np.testing.assert_allclose(
        new["settling_time"][settled], old["settling_time"][settled], rtol=5e-4
    )
