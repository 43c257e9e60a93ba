"""wmr_sym.app.bench: the user's loop is right, the figures are all there (no timing asserts)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wmr_sym.integrate.compiled import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def test_user_loop_is_the_closed_loop():
    """Path A's hand-written RHS equals the generated closed loop at random states."""
    from wmr_sym.app.bench import user_rhs
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.sim import prepare

    sc = prepare("paper")
    loop, ref = scenario_loop(sc)
    _, P = loop.pack(sc, ref)
    f = user_rhs(sc.p, sc.k, sc.K, 1.0, 0.3)
    rng = np.random.default_rng(3)
    for _ in range(20):
        X = rng.normal(size=8)
        np.testing.assert_allclose(
            f(0.0, X), np.array(loop.rhs(0.0, X, P)).ravel(), rtol=1e-12, atol=1e-12
        )


@pytest.fixture(scope="module")
def small():
    from wmr_sym.app.bench import run_bench

    return run_bench(small=True)


@pytest.mark.slow
def test_small_bench_has_every_figure_and_checks_the_answers(small):
    from wmr_sym.app.bench import ABSOLUTE, DERIVATIONS, TARGETS, format_table

    assert set(TARGETS) == set(small["targets"]) and set(ABSOLUTE) == set(small["absolute_targets"])
    for key, t in (*small["targets"].items(), *small["absolute_targets"].items()):
        op, v = TARGETS.get(key) or ABSOLUTE[key]
        assert t["met"] == (t["value"] <= v if op == "<=" else t["value"] >= v), key
    # the batch's targets are ratios to the floor measured in the same rounds (issue 34's
    # 180 us against its 146 us floor), the summary's to the call alone (issue 18's 0.2 ms
    # against its 0.262 ms call); the absolute figures are the issues', printed beside
    assert TARGETS["batch_floor_ratio_20s"] == ("<=", 180.0 / 146.0)
    for T in ("20", "80"):
        assert small[f"batch_floor_ratio_{T}s"] == small["floor"][T]["ratio_to_fine"]
    assert small["summary_added_ratio"] == pytest.approx(
        small["summary_added_ms"] / small["headline_lazy_ms"]
    )
    assert small["errors"]["headline"] <= 1e-6 and small["errors"]["vm"] <= 1e-6
    assert small["errors"]["A_lsoda"] < 1e-5  # the user's loop at rtol 1e-9 is right too
    assert small["headline_error_estimate"] <= 1e-6
    assert all(e <= 1e-6 for e in small["batch"]["sample_errors"])
    b = small["batch"]  # every estimate bounds the error it estimates, on the sample
    assert all(e <= f for e, f in zip(b["sample_errors"], b["sample_final_estimates"], strict=True))
    assert small["errors"]["headline"] <= small["headline_error_estimate"]
    assert small["batch"]["diverged"] == 0
    assert 0.0 < b["cpu_ms_per_run_2threads"] < 1e3 and 0.0 < b["cores_used_2threads"] <= 2.2
    assert all(math.isfinite(v) and v > 0 for v in small["times_ms"].values())
    json.dumps(small)
    text = format_table(small)
    assert "LSODA" in text and "runs/s" in text and "targets" in text
    assert all(f"  {k}: {why}" in text for k, why in DERIVATIONS.items())
    assert "the issues' absolute figures" in text and "batch_cpu_us_20s <= 180" in text
    # the batch against its floor: the same fine steps (same final states); the batch takes
    # them in lanes of four runs, so it may run below the one-run-at-a-time floor
    for T in ("20", "80"):
        g = small["floor"][T]
        assert g["floor_agrees"] and g["floor_agreement"] <= 1e-12, T
        us = g["cpu_us_per_run"]
        assert 0 < us["fine"] < us["fine+coarse"] and us["batch"] > 0, (T, us)
        assert g["max_final_estimate"] <= 1e-6 and g["accurate"] == small["floor"]["runs"]
        assert f"t_final {T} s: Batch.run" in text
    assert small["batch_cpu_us_20s"] == small["floor"]["20"]["cpu_us_per_run"]["batch"]
    nm = small["nmpc"]  # 1 s at a 20 ms period: 50 solves, each timed against the period
    assert nm["solves"] == 50 and nm["period_ms"] == 20.0 and 0 <= nm["missed"] <= 50
    assert nm["solve_ms"]["median"] <= nm["solve_ms"]["p95"] <= nm["solve_ms"]["max"]
    assert f"{nm['missed']} missed" in text


def test_runtime_never_imports_sympy_or_scipy_to_simulate(python):
    code = (
        "import sys, wmr_sym, wmr_sym.integrate.compiled, wmr_sym.run.batch, wmr_sym.run.sweep, wmr_sym.app.bench; "
        "wmr_sym.simulate('paper', t_final=1.0); "
        "assert 'sympy' not in sys.modules, 'sympy imported'; "
        "assert 'scipy' not in sys.modules, 'scipy imported'"
    )
    out = python("-c", code)
    assert out.returncode == 0, out.stderr
