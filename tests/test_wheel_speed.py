"""sim.wheel_speed_max: the motors' torque-speed envelope keeps |omega_R|, |omega_L| within
the limit on every path (CVODES, compiled RODAS4, the batch, the NMPC's plant), whatever
the law commands; the NMPC also takes it (and tau_max) as constraints of its NLP."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wmr_sym import ScenarioError, simulate
from wmr_sym.app import cli
from wmr_sym.loop.closed_loop import plant_dynamics
from wmr_sym.model.loader import load, parameters
from wmr_sym.run.batch import Batch

FAST = {"v_r": 2.0, "t_final": 3.0}  # the reference needs 50 rad/s at the wheels
LIMIT = 30.0  # rad/s


@pytest.mark.parametrize("backend", ["vm", "compiled"])
def test_the_limit_holds_where_the_law_commands_more(backend):
    free = simulate("paper", backend=backend, **FAST)
    assert np.abs(free.wheel_speeds).max() > 2 * LIMIT  # the law asks for more
    res = simulate("paper", backend=backend, wheel_speed_max=LIMIT, **FAST)
    peak = np.abs(res.wheel_speeds).max()
    assert LIMIT * 0.999 < peak <= LIMIT * (1 + 1e-6)  # reached, never passed
    assert res.settings["wheel_speed_max"] == LIMIT


def test_the_limit_holds_on_the_batch():
    over = {**FAST, "wheel_speed_max": LIMIT}
    xf = Batch("paper", overrides=over).run(n=1)["final_state"][0]
    p = parameters()
    w = np.abs(np.array(load("wheel_speeds")(xf[3:5], list(p.values())))).ravel()
    assert LIMIT * 0.99 < w.max() <= LIMIT * (1 + 1e-6)  # the robot lags at full speed


def test_without_a_limit_the_plant_is_the_forward_dynamics():
    p = list(parameters().values())
    q, V, tau = [0.1, -0.2, 0.3], [1.3, -4.0], [12.0, -7.0]
    Vdot, applied = plant_dynamics("fareh", ca.DM(q), ca.DM(V), ca.DM(tau), ca.DM(p), 0.0)
    assert np.array_equal(np.array(applied).ravel(), tau)
    expected = np.array(load("forward_dynamics")(q, V, tau, p)).ravel()
    assert np.array_equal(np.array(Vdot).ravel(), expected)
    # at the limit (omega_R = 25 v + 2.5 omega = 30), the right wheel cannot speed up, and
    # braking is left alone
    at = [1.3, -1.0]
    w = 1 / 22.0  # limit 22 rad/s: omega_R = 30 is beyond it, omega_L = 35 too
    T = np.array([[25.0, 2.5], [25.0, -2.5]])
    for push, accelerates in (([20.0, 20.0], False), ([-20.0, -20.0], True)):
        Vd, _ = plant_dynamics("fareh", ca.DM(q), ca.DM(at), ca.DM(push), ca.DM(p), w)
        Wdot = T @ np.array(Vd).ravel()
        free = T @ np.array(load("forward_dynamics")(q, at, push, p)).ravel()
        if accelerates:  # braking (negative torque on a forward-turning wheel): untouched
            assert np.allclose(Wdot, free, rtol=1e-12) and np.all(Wdot < 0)
        else:
            assert np.all(free > 0) and np.allclose(Wdot, 0.0, atol=1e-9)


def test_the_nmpc_respects_both_limits():
    kw = {"variant": "nmpc", "point": "axle", "t_final": 0.4, "tau_max": 20.0}
    free = simulate("paper", **kw)
    assert np.abs(free.wheel_speeds).max() > 10 * 40.0  # it spins the wheels up
    res = simulate("paper", wheel_speed_max=40.0, **kw)
    assert np.abs(res.tau_cmd).max() <= 20.0 + 1e-9
    assert np.abs(res.wheel_speeds).max() <= 40.0 * (1 + 1e-9)
    n = res.settings["nmpc"]
    assert n["wheel_speed_max"] == 40.0 and n["failures"] == 0
    assert n["period_ms"] == 20.0 and 0 <= n["missed"] <= n["solves"] == 20


@pytest.mark.parametrize(
    ("value", "message"),
    [(-1.0, "must be >= 0"), (math.nan, "finite"), ("fast", "must be a number")],
)
def test_bad_values_are_one_line(value, message):
    with pytest.raises(ScenarioError) as err:
        simulate("paper", wheel_speed_max=value)
    text = str(err.value)
    assert "wheel_speed_max" in text and message in text and "\n" not in text


def test_a_start_beyond_the_limit_is_refused(capsys):
    with pytest.raises(ScenarioError, match=r"initial\.v0 = 2.*exceed sim\.wheel_speed_max = 30"):
        simulate("paper", v0=2.0, wheel_speed_max=30.0)
    assert cli.main(["simulate", "paper", "--set", "wheel_speed_max=-5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sim.wheel_speed_max = -5" in err


def test_sweeps_take_the_limit_and_refuse_starts_beyond_it():
    from wmr_sym.run.sweep import SweepSpecError, parse_spec, plan

    over = {"wheel_speed_max": 30.0, "t_final": 1.0}
    ok = plan(parse_spec({"runs": 4, "overrides": over}, "inline"))
    assert ok.scenario.sim["wheel_speed_max"] == 30.0
    fast = {"runs": 4, "overrides": over, "initial": {"v0": {"values": [0.5, 1.5]}}}
    with pytest.raises(SweepSpecError, match=r"run 4 starts at v0 = 1\.5.*wheel_speed_max = 30"):
        plan(parse_spec(fast, "inline")).chunk(0, 8)


SPIKE = {"tau_max": 20.0, "wheel_speed_max": 50.0}  # Section V's start, Kanayama at C_c


def test_the_batch_finds_the_envelopes_torque_spike(monkeypatch):
    """The envelope's braking applies up to 20.199 N m (under 20) for ~25 us at t = 3.74
    ms, from where the left wheel enters the envelope to where the right one does (its
    kink). Independent reference: CVODES at 1e-12 sampled every 0.1 us. The batch's
    samples (a quarter step apart) read 20.00 and CVODES sampled every 10 us 20.17; both
    find the kink by bisection (the batch on its dense output, the study's re-run by
    CVODES from the sample before: ``kink_peak``), the VM driver as the compiled one."""
    from wmr_sym.integrate import compiled
    from wmr_sym.run import batch as bm
    from wmr_sym.studies.study import kink_peak

    fine = simulate("paper", "kanayama", "com", dt=1e-7, t_final=0.0038, integrator="cvodes",
                    abstol=1e-12, reltol=1e-12, **SPIKE)  # fmt: skip
    true = np.abs(fine.tau[:, 0]).max()
    assert 20.19 < true < 20.21
    over = {**SPIKE, "t_final": 0.01}
    peak = Batch("paper", "kanayama", "com", overrides=over).run(n=1)["peak_torque"][0]
    assert abs(peak[0] - true) < 1e-3 * true and peak[1] == 20.0
    run = {**over, "dt": 1e-3, "integrator": "cvodes", "abstol": 1e-10, "reltol": 1e-10}
    coarse = simulate("paper", "kanayama", "com", **run)
    assert np.abs(coarse.tau).max() < 20.05  # the samples miss it
    cv = kink_peak("paper", "kanayama", "com", run, coarse)
    assert abs(cv[0] - true) < 1e-4 * true
    monkeypatch.setenv("CC", "none")
    monkeypatch.setattr(compiled, "_warned", False)
    with pytest.warns(compiled.CompilerNotFoundWarning):
        vm = bm.Batch("paper", "kanayama", "com", overrides=over)
        np.testing.assert_allclose(vm.run(n=1)["peak_torque"][0], peak, rtol=1e-12)
