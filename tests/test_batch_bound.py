"""Bounds that bound (issue 29, item 4): a batch row's trajectory error estimate is at
least its true error over the whole trajectory, saturated and kinked rows included, and
``accurate`` holds only when that estimate is within the tolerance.

The reference is an independent integrator: CVODES (adaptive BDF, its own step and error
control) at abstol = reltol = 1e-11, against the batch's own fine run (the same RODAS4
steps at the row's reported step, rebuilt here and checked against the row's final state)
at every output time (the trajectory the batch's metrics and estimate are taken on; 10 ms
on these maps). Between output times the dense output across a kink can be further off
(``DENSE`` > 1 shows it: 1.1e-3 against an estimate of 4.9e-4 on the listed start
(-3 m, -150 deg) under 27 rad/s): the estimate does not cover it.
"""

from __future__ import annotations

import math
import shutil
import zlib

import numpy as np
import pytest

needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="needs a C compiler"
)

T_FINAL, TOL = 30.0, 1e-3
DENSE = 1  # reference samples per output interval
OVER = {"t_final": T_FINAL, "reference.x0": 0.0, "reference.y0": 0.0, "reference.phi0_deg": 0.0}
#: (variant, point, tau_max, wheel_speed_max, starts (x0 m, phi0 deg) that one step
#: doubling alone did not bound (found on the ROA grid: true error up to 3.9x the estimate))
STRUCTURES = [
    ("kanayama", "com", 20.0, 0.0, [(10.0, -50.0), (-2.0, 130.0)]),
    ("composite", "axle", 20.0, 50.0, [(-2.0, 0.0)]),
    ("kanayama", "com", 20.0, 27.0, [(-3.0, -150.0), (-5.0, -10.0)]),
    ("kanayama", "axle", 5.0, 0.0, []),
    ("kanayama", "com", 0.0, 0.0, []),  # no limit: smooth, one doubling suffices
]
N_DRAWN = 10  # seeded starts per structure besides the listed ones


def _starts(seed: int, listed: list[tuple[float, float]]) -> np.ndarray:
    """Seeded starts of the ROA along-track map (x0 in [-10, 10] m, phi0 in [-180, 170]
    deg, y0 = v0 = omega0 = 0) and the listed ones, as rows [x, y, phi (rad), v, omega]."""
    rng = np.random.default_rng(seed)
    x0 = rng.choice(np.linspace(-10.0, 10.0, 21), N_DRAWN)
    ph = rng.choice(np.linspace(170.0, -180.0, 36), N_DRAWN)
    pts = np.array([*zip(x0, ph, strict=True), *listed])
    z = np.zeros(len(pts))
    return np.column_stack([pts[:, 0], z, np.radians(pts[:, 1]), z, z])


def _batch(variant: str, point: str, tau: float, wheel: float, **kw):
    from wmr_sym.run.batch import Batch

    over = OVER | {"tau_max": tau, "wheel_speed_max": wheel}
    return Batch("paper", variant=variant, point=point, overrides=over, tol_error=1e-4, **kw)


def _true_errors(b, init: np.ndarray, res: dict, variant: str, point: str, tau, wheel):
    """Each row's largest |x - x_ref| / max(1, |x_ref|) over [x, y, phi, v, omega] on the
    dense grid (phi compared mod 2 pi, as a heading); NaN for a diverged row."""
    from wmr_sym.integrate import rosenbrock as ros
    from wmr_sym.run.sim import output_grid, simulate

    X0, P = b.inputs(initial=init)
    run, _ = ros.loop_functions(b.loop)
    dense = output_grid(T_FINAL, float(b.dt) / DENSE)
    out = np.full(init.shape[0], np.nan)
    for i in range(init.shape[0]):
        if res["diverged"][i]:
            continue
        level = round(math.log2(b.max_step / res["step"][i]))
        traj = ros.integrate(b.loop, X0[i], P[i], ros.cached_schedule(T_FINAL, b.max_step, level))
        ours = ros.grid_states(b.loop, traj, dense, run)[:, :5]
        # the run rebuilt here is the row's: its final state to rounding
        np.testing.assert_allclose(ours[-1], res["final_state"][i], rtol=1e-9, atol=1e-9)
        ref = simulate(
            "paper", variant, point, tau_max=tau, wheel_speed_max=wheel, integrator="cvodes",
            abstol=1e-11, reltol=1e-11, dt=float(b.dt) / DENSE, **OVER,
            **{"initial.x0": float(init[i, 0]), "initial.phi0_deg": math.degrees(init[i, 2])},
        )  # fmt: skip
        R = np.asarray(ref.state)[:, :5]
        assert R.shape == ours.shape
        d = np.abs(ours - R)
        d[:, 2] = np.abs(np.angle(np.exp(1j * (ours[:, 2] - R[:, 2]))))
        out[i] = float(np.max(d / np.fmax(1.0, np.abs(R))))
    return out


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize(("variant", "point", "tau", "wheel", "listed"), STRUCTURES)
def test_every_rows_estimate_bounds_its_trajectory_error(variant, point, tau, wheel, listed):
    b = _batch(variant, point, tau, wheel)
    init = _starts(zlib.crc32(f"{variant} {point} {tau} {wheel}".encode()), listed)
    res = b.run(initial=init, tol=TOL)
    true = _true_errors(b, init, res, variant, point, tau, wheel)
    ok = ~res["diverged"]
    assert ok.sum() >= init.shape[0] - 1
    est = res["error_estimate"]
    # accurate: the row's own estimate within the tolerance (and its final one)
    within = (est[ok] <= TOL) & (res["final_error_estimate"][ok] <= 1e-4)
    assert np.array_equal(res["accurate"][ok], within)
    acc = ok & res["accurate"]
    assert np.all(true[acc] <= est[acc]), (true[acc], est[acc])
    assert np.all(true[acc] <= TOL)
    # a flagged row (its fixed steps may have gone anywhere at 10 ms) is re-run by the
    # studies, with its own estimate (tests/test_limits.py); here it is flagged
    assert not np.any(res["accurate"][ok & ~within_all(res)])
    X0, P = b.inputs(initial=init)
    kinked = b.kinked(_raw_peaks(res), P)
    if tau > 0:  # the saturated structures: their rows are kinked, refined at least once
        assert np.any(kinked[ok])
        assert np.all(res["step"][kinked & ok] < b.max_step)
        if (variant, wheel) != ("composite", 50.0):  # there every row here is flagged
            assert np.any(kinked & acc)  # some accurate: the bound is checked on them
    else:
        assert not np.any(kinked)


def within_all(res: dict) -> np.ndarray:
    return (res["error_estimate"] <= TOL) & (res["final_error_estimate"] <= 1e-4)


def _raw_peaks(res: dict) -> np.ndarray:
    """Rows in :meth:`Batch._raw`'s layout holding only what :meth:`Batch.kinked` reads."""
    from wmr_sym.run import batch as B

    raw = np.full((res["peak_torque"].shape[0], B._NOUT), np.nan)
    raw[:, B._SQ + 3 : B._SQ + 5] = res["peak_torque"]
    raw[:, B._PW] = raw[:, B._PW + 1] = res["peak_wheel_speed"]
    return raw


@needs_cc
@pytest.mark.slow
def test_one_doubling_alone_is_not_a_bound_on_kinked_rows(monkeypatch):
    """The rule has teeth: with the kinked rows' rule switched off (one doubling per row,
    as before), a listed start's estimate falls below its true error on a row that then
    says accurate, or is true > tol."""
    from wmr_sym.run.batch import Batch

    variant, point, tau, wheel, listed = STRUCTURES[0]
    monkeypatch.setattr(Batch, "kinked", lambda self, out, P: np.zeros(out.shape[0], bool))
    b = _batch(variant, point, tau, wheel, step=0.16)
    init = _starts(7, listed)[N_DRAWN:]
    res = b.run(initial=init, tol=TOL)
    true = _true_errors(b, init, res, variant, point, tau, wheel)
    acc = res["accurate"] & ~res["diverged"]
    assert np.any(true[acc] > res["error_estimate"][acc])
