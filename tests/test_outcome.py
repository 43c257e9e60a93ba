"""wmr_sym.run.outcome (issue 20): the outcome classes on trajectories whose class is known
analytically and on the paper's runs, the settling time, and the statistics of fractions
(Wilson intervals, mean +- CI) against textbook values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_sym.run.outcome import (
    DECAY_DROP,
    OUTCOME_COLUMNS,
    OUTCOMES,
    WINDOW_FRACTION,
    WINDOW_OUTCOMES,
    classify,
    classify_trajectory,
    classify_windows,
    mean_ci,
    settling_time,
    wilson,
    window_stats,
)

T = np.linspace(0.0, 30.0, 3001)  # the roa study's grid: 30 s at 10 ms


def _e(x, y=None, phi=None):
    zero = np.zeros_like(T)
    return np.column_stack([x, zero if y is None else y, zero if phi is None else phi])


def _reported(got):
    return {k for k in OUTCOME_COLUMNS if not math.isnan(got[k])}


def test_exponential_decay_is_slow_with_its_rate():
    for lam in (1 / 180, 0.05, 0.15):  # time constants 180 s, 20 s, 6.7 s (|e| > tol at 30 s)
        got = classify_trajectory(T, _e(0.5 * np.exp(-lam * T), phi=-0.2 * np.exp(-lam * T)), 1e-3)
        assert got["outcome"] == "slow"
        assert got["decay_rate"] == pytest.approx(lam, rel=1e-6)
        assert got["time_constant"] == pytest.approx(1 / lam, rel=1e-6)
        assert _reported(got) == {"decay_rate", "time_constant"}


def test_a_decay_below_the_threshold_is_not_slow():
    """The envelope falls by half the threshold over the final window: not decaying."""
    lam = -math.log1p(-DECAY_DROP / 2) / (WINDOW_FRACTION * 30.0)
    got = classify_trajectory(T, _e(0.5 * np.exp(-lam * T)), 1e-3)
    assert got["outcome"] == "offset"


def test_fast_decay_below_tol_converges():
    got = classify_trajectory(T, _e(0.5 * np.exp(-2.0 * T), y=0.1 * np.exp(-T)), 1e-3)
    assert got["outcome"] == "converged" and _reported(got) == set()
    # below tol at t_final but not over the whole last sub-window: still decaying
    lam = math.log(1e3 * 2.0) / 29.0  # |e| = 1e-3 at t = 29 s
    assert classify_trajectory(T, _e(2.0 * np.exp(-lam * T)), 1e-3)["outcome"] == "slow"


def test_sinusoid_is_a_limit_cycle_with_its_amplitude():
    for period in (0.7, 2.0, 4.5):  # up to two sub-windows (2 x 2.25 s)
        w = 2 * np.pi / period
        e = _e(0.02 + 0.15 * np.sin(w * T), 0.05 * np.cos(w * T), 0.45 * np.sin(w * T + 1.0))
        got = classify_trajectory(T, e, 1e-3)
        assert got["outcome"] == "limit_cycle", period
        assert got["amplitude_m"] == pytest.approx(0.15, rel=2e-3)
        assert got["amplitude_rad"] == pytest.approx(0.45, rel=2e-3)
        assert _reported(got) == {"amplitude_m", "amplitude_rad", "decay_rate"}
        assert abs(got["decay_rate"]) * 9.0 < 0.01
    grow = _e(0.1 * (1 + T / 100) * np.sin(4 * T))  # bounded and growing: not decaying
    assert classify_trajectory(T, grow, 1e-3)["outcome"] == "limit_cycle"


def test_constant_offset_reports_its_size():
    got = classify_trajectory(
        T, _e(np.full_like(T, 3e-4), np.full_like(T, 7.1e-3), -5.9e-3 + 0 * T), 1e-3
    )
    assert got["outcome"] == "offset"
    assert got["offset_m"] == pytest.approx(math.hypot(3e-4, 7.1e-3))
    assert got["offset_rad"] == pytest.approx(5.9e-3)
    # settling to the offset with a fast transient: still an offset
    settle = _e(7e-3 + 0.5 * np.exp(-3 * T))
    assert classify_trajectory(T, settle, 1e-3)["outcome"] == "offset"


def test_growing_and_far_runs_are_diverged():
    far = _e(np.exp(T / 10))  # 20 m at t_final
    assert classify_trajectory(T, far, 1e-3)["outcome"] == "diverged"
    nan = _e(np.where(T > 25, np.nan, 0.1))
    assert classify_trajectory(T, nan, 1e-3)["outcome"] == "diverged"
    flagged = classify_trajectory(T, _e(0 * T), 1e-3, diverged=True)
    assert flagged["outcome"] == "diverged" and _reported(flagged) == set()


def test_classify_is_vectorised_over_runs():
    runs = [_e(0 * T), _e(0.1 * np.sin(3 * T)), _e(0.01 + 0 * T), _e(np.exp(-0.05 * T))]
    stats = [window_stats(T, e) for e in runs]
    got = classify(np.array([s[0] for s in stats]), np.array([s[1] for s in stats]), 30.0,
                   np.array([e[-1] for e in runs]), np.zeros(4, bool), 1e-3)  # fmt: skip
    assert got["outcome"].tolist() == ["converged", "limit_cycle", "offset", "slow"]
    assert set(got["outcome"]) <= set(OUTCOMES)


@pytest.mark.parametrize(
    ("variant", "point", "t_final", "expected"),
    [
        ("printed", "com", 30.0, "limit_cycle"),  # issue 20: 0.156 m / 0.487 rad at 150 s
        ("printed", "axle", 30.0, "slow"),  # time constant ~ 150-180 s
        ("printed", "axle", 20.0, "slow"),
        ("kanayama", "com", 20.0, "offset"),  # e* != 0: C_c cannot follow the unicycle
        ("kanayama", "axle", 20.0, "converged"),
    ],
)
def test_the_paper_runs_are_classed_as_the_issue_measured(variant, point, t_final, expected):
    import wmr_sym

    res = wmr_sym.simulate("paper", variant=variant, point=point, t_final=t_final)
    got = res.outcome(1e-3)
    assert got["outcome"] == expected
    if expected == "limit_cycle":
        assert 0.1 < got["amplitude_m"] < 0.16 and 0.4 < got["amplitude_rad"] < 0.5
    if expected == "slow":
        assert 80.0 < got["time_constant"] < 250.0
    if expected == "offset":
        assert 0.005 < got["offset_m"] < 0.01 and 0.004 < got["offset_rad"] < 0.008
    assert res.summary()["outcome"]["outcome"] == expected


def test_settling_time_interpolates_the_last_crossing():
    t = np.linspace(0, 10, 11)
    err = np.array([5, 4, 3, 0.5, 0.005, 0.02, 0.004, 0.003, 0.002, 0.001, 0.0])
    assert settling_time(t, err, 0.01) == pytest.approx(5 + (0.02 - 0.01) / (0.02 - 0.004))
    assert settling_time(t, np.zeros(11), 0.01) == 0.0
    assert np.isnan(settling_time(t, err + 1, 0.01))


def test_wilson_interval_textbook_values():
    """Wilson (1927) score interval at 95 % (z = 1.96): e.g. Brown, Cai & DasGupta (2001)."""
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson(1, 100) == pytest.approx((0.0018, 0.0545), abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))
    with pytest.raises(ValueError, match="k = 11"):
        wilson(11, 10)


def test_mean_ci_student_t():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # mean 3, s = 1.5811, t(0.975, 4) = 2.7764
    m, h = mean_ci(x)
    assert m == 3.0 and h == pytest.approx(2.7764 * 1.5811 / math.sqrt(5), rel=1e-4)
    assert mean_ci(x, z=1.96)[1] == pytest.approx(1.96 * 1.5811 / math.sqrt(5), rel=1e-4)
    assert mean_ci(np.array([2.0, np.nan]))[0] == 2.0 and math.isnan(mean_ci([2.0])[1])


def test_one_run_classifier_equals_the_vectorised_one_to_the_double():
    """classify_windows (one run, Python floats: SimResult.summary) and classify (n runs,
    numpy: the batch) on window statistics of every class, ties, NaNs and infinities."""
    rng = np.random.default_rng(18)
    n = 4000
    scale = 10.0 ** rng.uniform(-6, 1, (n, 1, 1))
    centre = rng.normal(0.0, 1.0, (n, 1, 3)) * scale * rng.integers(0, 2, (n, 1, 1))
    decay = np.exp(-rng.uniform(-0.05, 0.5, (n, 1, 1)) * np.arange(4)[None, :, None])
    half = np.abs(rng.normal(0.0, 1.0, (n, 4, 3))) * scale * decay * rng.integers(0, 2, (n, 1, 1))
    wmax, wmin = centre * decay + half, centre * decay - half
    wmin[:50] = wmax[:50]  # ties: a sub-window of one value
    wmax[50:60, 2, 1], wmin[60:70, 0, 0], wmax[70:80, 3, 2] = np.nan, -np.inf, np.inf
    e_final = (wmax[:, -1] + wmin[:, -1]) / 2.0 * rng.uniform(0.5, 1.5, (n, 3))
    e_final[80:90] *= 1e4  # beyond diverged_error
    e_final[90:95, 1] = np.nan
    diverged = rng.random(n) < 0.02
    t_final, tol = 20.0, 1e-3
    many = classify(wmax, wmin, t_final, e_final, diverged, tol)
    assert set(many["outcome"]) == set(WINDOW_OUTCOMES)
    for j in range(n):
        one = classify_windows(wmax[j], wmin[j], t_final, e_final[j], tol, bool(diverged[j]))
        assert one["outcome"] == many["outcome"][j], j
        for k in OUTCOME_COLUMNS:
            a, b = one[k], float(many[k][j])
            assert a == b or (math.isnan(a) and math.isnan(b)), (j, k, a, b)
