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
from wmr_sym.loop.closed_loop import ENVELOPE_START, NO_LOAD, motor_envelope, plant_dynamics
from wmr_sym.model.loader import load, parameters
from wmr_sym.run.batch import Batch

FAST = {"v_r": 2.0, "t_final": 3.0, "tau_max": 20.0}  # the reference needs 50 rad/s at the wheels
LIMIT = 30.0  # rad/s


@pytest.mark.parametrize("backend", ["vm", "compiled"])
def test_the_limit_holds_where_the_law_commands_more(backend):
    free = simulate("paper", backend=backend, **FAST)
    assert np.abs(free.wheel_speeds).max() > 1.5 * LIMIT  # the law asks for more
    res = simulate("paper", backend=backend, wheel_speed_max=LIMIT, **FAST)
    peak = np.abs(res.wheel_speeds).max()
    assert NO_LOAD * LIMIT < peak <= LIMIT  # past the no-load speed, never the limit
    assert np.abs(res.tau).max() <= 20.0  # braking included
    assert res.settings["wheel_speed_max"] == LIMIT


def test_the_limit_holds_on_the_batch():
    over = {**FAST, "wheel_speed_max": LIMIT}
    xf = Batch("paper", overrides=over).run(n=1)["final_state"][0]
    p = parameters()
    w = np.abs(np.array(load("wheel_speeds")(xf[3:5], list(p.values())))).ravel()
    assert 0.9 * LIMIT < w.max() <= LIMIT  # the robot lags at full speed


def test_the_envelope_is_the_motors_line_clipped_at_tau_max():
    """Per wheel: [-tau_max, tau_max] up to 0.9 W_max; the driving side falls linearly
    to 0 at the no-load speed 0.95 W_max and to -tau_max at W_max; braking is tau_max."""
    w = np.linspace(-1.2, 1.2, 2401)  # W / W_max
    lo, hi = (np.array(v).ravel() for v in motor_envelope(ca.DM(w * 50.0), 20.0, 1 / 50.0))
    assert np.all(np.abs(lo) <= 20.0) and np.all(np.abs(hi) <= 20.0) and np.all(lo <= hi)
    inside = np.abs(w) <= ENVELOPE_START
    assert np.all(hi[inside] == 20.0) and np.all(lo[inside] == -20.0)
    assert np.all(lo[w >= 0] == -20.0) and np.all(hi[w <= 0] == 20.0)  # braking: full
    i = np.argmin(np.abs(w - NO_LOAD))
    assert abs(hi[i]) < 1e-9 and hi[np.argmin(np.abs(w - 1.0))] == -20.0
    slope = np.diff(hi) / np.diff(w * 50.0)  # the line: -40 N m over 0.1 W_max
    band = (w[1:] > ENVELOPE_START + 0.01) & (w[1:] < 0.99)
    np.testing.assert_allclose(slope[band], -40.0 / (0.1 * 50.0), rtol=1e-9)
    np.testing.assert_allclose(lo, -hi[::-1], rtol=0, atol=1e-12)  # symmetric


def test_without_a_limit_the_plant_is_the_forward_dynamics():
    p = list(parameters().values())
    q, V, tau = [0.1, -0.2, 0.3], [1.3, -4.0], [12.0, -7.0]
    Vdot, applied = plant_dynamics("fareh", ca.DM(q), ca.DM(V), ca.DM(tau), ca.DM(p), 0.0, 15.0)
    assert np.array_equal(np.array(applied).ravel(), tau)
    expected = np.array(load("forward_dynamics")(q, V, tau, p)).ravel()
    assert np.array_equal(np.array(Vdot).ravel(), expected)
    _, cut = plant_dynamics("fareh", ca.DM(q), ca.DM(V), ca.DM([30.0, -30.0]), ca.DM(p), 0.0, 15.0)
    assert np.array_equal(np.array(cut).ravel(), [15.0, -15.0])
    # at the limit (omega_R = 25 v + 2.5 omega = 30 rad/s = the limit), the right wheel's
    # motor brakes with the full tau_max whatever the command; the left (35 > 30) too
    at, limit = [1.3, -1.0], 30.0
    for push in ([20.0, 20.0], [-20.0, -20.0], [3.0, -9.0]):
        _, applied = plant_dynamics(
            "fareh", ca.DM(q), ca.DM(at), ca.DM(push), ca.DM(p), 1 / limit, 15.0
        )
        assert np.array_equal(np.array(applied).ravel(), [-15.0, -15.0])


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
        simulate("paper", v0=2.0, wheel_speed_max=30.0, tau_max=20.0)
    assert cli.main(["simulate", "paper", "--set", "wheel_speed_max=-5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sim.wheel_speed_max = -5" in err


def test_sweeps_take_the_limit_and_refuse_starts_beyond_it():
    from wmr_sym.run.sweep import SweepSpecError, parse_spec, plan

    over = {"wheel_speed_max": 30.0, "tau_max": 20.0, "t_final": 1.0}
    ok = plan(parse_spec({"runs": 4, "overrides": over}, "inline"))
    assert ok.scenario.sim["wheel_speed_max"] == 30.0
    fast = {"runs": 4, "overrides": over, "initial": {"v0": {"values": [0.5, 1.5]}}}
    with pytest.raises(SweepSpecError, match=r"run 4 starts at v0 = 1\.5.*wheel_speed_max = 30"):
        plan(parse_spec(fast, "inline")).chunk(0, 8)


LIMITS = {"tau_max": 20.0, "wheel_speed_max": 50.0}  # Section V's start, Kanayama at C_c


def test_braking_never_exceeds_the_torque_limit(monkeypatch):
    """Where a wheel enters the envelope while the other one brakes (t = 3.74 ms from
    Section V's start, Kanayama at C_c, under 20 N m and 50 rad/s) the envelope's braking
    used to apply 20.199 N m. Now the applied torque is the command clipped to the motors'
    line: CVODES at 1e-12 sampled every 0.1 us, the batch (its samples and the kinks it
    solves for, compiled and on the VM) all stay within 20 N m, and the peak is 20 exactly."""
    from wmr_sym.integrate import compiled
    from wmr_sym.run import batch as bm

    fine = simulate("paper", "kanayama", "com", dt=1e-7, t_final=0.0038, integrator="cvodes",
                    abstol=1e-12, reltol=1e-12, **LIMITS)  # fmt: skip
    assert np.abs(fine.tau).max() == 20.0
    over = {**LIMITS, "t_final": 0.5}
    peak = Batch("paper", "kanayama", "com", overrides=over).run(n=1)["peak_torque"][0]
    assert np.array_equal(peak, [20.0, 20.0])
    monkeypatch.setenv("CC", "none")
    monkeypatch.setattr(compiled, "_warned", False)
    with pytest.warns(compiled.CompilerNotFoundWarning):
        vm = bm.Batch("paper", "kanayama", "com", overrides=over)
        np.testing.assert_array_equal(vm.run(n=1)["peak_torque"][0], peak)


def test_a_wheel_limit_needs_a_torque_limit():
    with pytest.raises(
        ScenarioError, match=r"sim\.wheel_speed_max = 30(\.0)?: needs sim\.tau_max > 0"
    ):
        simulate("paper", wheel_speed_max=30.0)
