"""Limits that hold (issue 29): under a torque and a wheel speed limit no study row applies
more than tau_max (braking included) or turns a wheel faster than the limit, and the
peaks are the continuous solution's: a CVODES re-run of a row's ``rerun`` at 1e-11
reproduces its peak torque and RMS error within 0.5 %."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="needs a C compiler"
)

TAU, WHEEL = 20.0, 50.0
#: a small roa-like grid under both limits: behind and ahead of the reference, heading
#: errors up to 180 deg (roa --small's hardest rows start at (-10, 0, -180 deg))
GRID = {"x0": {"values": [-10.0, -2.0, 6.0]}, "phi0_deg": {"values": [-180.0, 45.0, 135.0]}}
OVER = {"t_final": 30.0, "reference.x0": 0.0, "reference.y0": 0.0, "reference.phi0_deg": 0.0,
        "wheel_speed_max": WHEEL, "tau_max": TAU}  # fmt: skip


_ROWS: dict[tuple, dict[str, np.ndarray]] = {}


def _rows(variant: str, point: str, **extra: float) -> dict[str, np.ndarray]:
    """The study rows of the grid (batch, then the CVODES check of the rows it flags)."""
    key = (variant, point, tuple(sorted(extra.items())))
    if key not in _ROWS:
        _ROWS[key] = _compute_rows(variant, point, {**OVER, **extra})
    return _ROWS[key]


def _compute_rows(variant: str, point: str, over: dict[str, float]) -> dict[str, np.ndarray]:
    from wmr_sym.run.sweep import compute_chunk, parse_spec, plan
    from wmr_sym.studies.spec import Structure, load_study
    from wmr_sym.studies.study import confirm_runs, study_columns

    study = load_study("roa", True)
    spec = parse_spec({"base": "paper", "runs": 1, "tol": study.tol, "accuracy": 1e-4,
                       "overrides": over, "initial": GRID})  # fmt: skip
    spec = replace(spec, variant=variant, point=point)
    pl = plan(spec)
    t = compute_chunk(pl, 0, pl.n)
    cols = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    st = Structure("wheel", "wheel", variant, point, over["tau_max"], spec)
    return study_columns(confirm_runs(cols, st, pl.scenario, study), st, pl.scenario, study)


@needs_cc
@pytest.mark.parametrize(("variant", "point"), [("kanayama", "com"), ("composite", "axle")])
def test_no_row_exceeds_the_limits_and_cvodes_reproduces_the_peaks(variant, point):
    from wmr_sym.studies.study import rerun

    rows = _rows(variant, point)
    assert rows["run"].size == 9 and not np.any(rows["diverged"])
    assert np.all(rows["peak_tau"] <= TAU * (1 + 1e-9))
    assert np.all(rows["peak_wheel_speed"] <= WHEEL * (1 + 1e-9))
    assert np.any(rows["peak_wheel_speed"] > 0.9 * WHEEL)  # the envelope acts
    # the hardest rows: the fastest wheels, and the start (-10, 0, -180 deg)
    hard = set(np.argsort(-rows["peak_wheel_speed"])[:2].tolist())
    hard |= set(np.flatnonzero((rows["x0"] == -10.0) & (rows["phi0_deg"] == -180.0)).tolist())
    for i in sorted(hard):
        kw = json.loads(rows["rerun"][i])
        assert kw["tau_max"] == TAU and kw["wheel_speed_max"] == WHEEL
        tight = {"integrator": "cvodes", "abstol": 1e-11, "reltol": 1e-11}
        ref = rerun(rows["rerun"][i], **tight)  # the row's output grid: its RMS
        fine = rerun(rows["rerun"][i], dt=2e-4, **tight)  # the continuous maxima
        assert np.abs(fine.tau).max() <= TAU and np.abs(fine.wheel_speeds).max() <= WHEEL
        peak = np.abs(fine.tau).max(axis=0)
        np.testing.assert_allclose([rows["peak_tau_r"][i], rows["peak_tau_l"][i]], peak, rtol=5e-3)
        w = np.abs(fine.wheel_speeds).max()
        np.testing.assert_allclose(rows["peak_wheel_speed"][i], w, rtol=5e-3)
        rms = ref.rms_error()
        ours = [rows["rms_e_x"][i], rows["rms_e_y"][i], rows["rms_e_phi"][i]]
        np.testing.assert_allclose(ours, rms, rtol=5e-3, atol=1e-6)


STATE = ("x_f", "y_f", "phi_f", "v_f", "omega_f")


@needs_cc
@pytest.mark.parametrize(
    ("variant", "point", "extra"),
    [("kanayama", "com", {}), ("kanayama", "axle", {"tau_max": 5.0, "wheel_speed_max": 0.0})],
)
def test_each_rows_estimate_bounds_its_error(variant, point, extra):
    """Saturated and kinked rows: the estimate a row carries (the batch's step doubling, or
    for a row the batch flagged, the CVODES re-run's own) is at least its error against
    CVODES at 1e-12: at t_final for every row, over the whole output grid for the re-run
    rows (reproduced by their ``rerun``); ``accurate`` says estimate <= tol."""
    from wmr_sym.studies.study import rerun

    rows = _rows(variant, point, **extra)
    tol = 1e-3
    for i in range(rows["run"].size):
        est = rows["error_estimate"][i]
        assert rows["accurate"][i] == (est <= tol)
        ref = rerun(rows["rerun"][i], integrator="cvodes", abstol=1e-12, reltol=1e-12)
        d = np.array([rows[k][i] for k in STATE]) - ref.state[-1]
        d[2] = np.angle(np.exp(1j * d[2]))  # the same heading (a start at 180 deg may turn
        # either way: 2 pi apart)
        assert np.max(np.abs(d) / np.fmax(1.0, np.abs(ref.state[-1]))) <= est
        if rows["checked"][i]:  # the re-run's trajectory, against the reference's
            own = rerun(rows["rerun"][i], integrator="cvodes")
            diff = np.abs(own.state - ref.state)
            diff[:, 2] = np.abs(np.angle(np.exp(1j * (own.state[:, 2] - ref.state[:, 2]))))
            assert np.max(diff / np.fmax(1.0, np.abs(ref.state))) <= est
            assert est < 1e-2  # its own estimate: the batch's was not kept
