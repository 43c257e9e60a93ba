"""wmr_sym.to_dompc (issue 35): the robot as a do-mpc model with the project's NMPC problem;
do-mpc's closed loop matches the project's NMPC within 1 mm after the saturated start."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import wmr_sym

MATCH_AFTER = 1.0  # s: the torque is saturated at the start (20 N m), the runs then agree
MATCH_TOL = 1e-3  # m


def test_without_do_mpc_one_line_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "do_mpc", None)
    with pytest.raises(wmr_sym.ScenarioError, match="pip install do-mpc") as info:
        wmr_sym.to_dompc("paper", t_final=1)
    assert "\n" not in str(info.value)


do_mpc = pytest.importorskip("do_mpc")


def test_the_model_has_the_states_input_and_reference():
    d = wmr_sym.to_dompc("paper", point="axle", tau_max=20, t_final=1)
    m = d.model
    assert m.model_type == "discrete"
    assert (m.n_x, m.n_u, m.n_tvp) == (5, 2, 5)
    assert d.n_horizon == 50 and d.h == pytest.approx(0.02) and d.steps == 50
    # the reference samples are the scenario's: q_r(0) = [2, 2, 45 deg], v_r = 1 m/s
    np.testing.assert_allclose(d.q_r[:, 0], [2.0, 2.0, np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(d.V_r[:, 5], [1.0, 0.3], atol=1e-12)
    assert d.q_r.shape[1] >= d.steps + d.n_horizon


@pytest.mark.slow
def test_do_mpc_closed_loop_matches_the_project_nmpc():
    T = 2.0
    d = wmr_sym.to_dompc("paper", point="axle", tau_max=20, t_final=T)
    mpc, sim = d.mpc(), d.simulator()
    x = d.x0.reshape(-1, 1)
    mpc.x0 = sim.x0 = x
    mpc.set_initial_guess()
    xs = [x.ravel()]
    for _ in range(d.steps):
        x = sim.make_step(mpc.make_step(x))
        xs.append(np.asarray(x).ravel())
    xs = np.array(xs)
    ours = wmr_sym.simulate("paper", variant="nmpc", point="axle", tau_max=20, t_final=T, dt=d.h)
    assert xs.shape == ours.state.shape
    gap = np.hypot(*(xs[:, :2] - ours.state[:, :2]).T)
    after = ours.t >= MATCH_AFTER
    assert gap[after].max() < MATCH_TOL
    assert gap.max() > gap[after].max()  # the start differs more (what the tolerance skips)
    assert np.abs(xs[-1, :2] - xs[0, :2]).max() > 1.0  # the robot went somewhere
