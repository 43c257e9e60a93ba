"""Equal comparisons (issue 29): the NMPC's one-period computational delay is modelled,
deterministically, and the laws run as digital controllers with the same sampling and
delay through the same zero-order-hold loop."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from wmr_sym import ScenarioError, simulate
from wmr_sym.studies.spec import StudyError, _check_equal_limits

H = 0.02  # s: the NMPC's default sampling period


def test_the_nmpc_applies_each_command_one_period_late():
    kw = {"variant": "nmpc", "point": "axle", "t_final": 0.2, "tau_max": 20.0}
    late = simulate("paper", **kw, **{"nmpc.delay": 1})
    again = simulate("paper", **kw, **{"nmpc.delay": 1})
    now = simulate("paper", **kw)  # the default: no delay
    assert late.settings["nmpc"]["delay"] == 1 and now.settings["nmpc"]["delay"] == 0
    first = late.t < H - 1e-12
    assert np.all(late.tau[first] == 0.0) and np.any(now.tau[first] != 0.0)  # nothing yet
    # deterministic: the solve times (measured, reported) never enter the result
    assert np.array_equal(late.state, again.state) and np.array_equal(late.tau, again.tau)
    assert late.settings["nmpc"]["solves"] == 10 and "missed" in late.settings["nmpc"]


def test_a_digital_law_holds_its_torque_one_period_late():
    kw = {"variant": "kanayama", "point": "axle", "t_final": 0.2, "tau_max": 20.0}
    cont = simulate("paper", **kw)
    dig = simulate("paper", sampling=H, delay=1, **kw)
    assert dig.settings["digital"]["sampling"] == H and dig.settings["digital"]["delay"] == 1
    assert np.all(dig.tau[dig.t < H - 1e-12] == 0.0)  # the first period: no command yet
    for k in range(1, 9):  # held over each period: the command of the period before
        held = dig.tau[(dig.t >= k * H - 1e-12) & (dig.t < (k + 1) * H - 1e-12)]
        assert np.all(held == held[0])
    # the command applied over [h, 2h) is the law's at the state sampled at t = 0
    assert np.allclose(dig.tau[(dig.t >= H - 1e-12) & (dig.t < 2 * H - 1e-12)][0], cont.tau[0])
    # sampled fast and without delay, the digital law is the continuous one
    fast = simulate("paper", sampling=1e-3, delay=0, **kw)
    np.testing.assert_allclose(fast.state[-1], cont.state[-1], rtol=5e-3)  # (ZOH: 0.14 %)


def test_the_batch_refuses_a_digital_law():
    from wmr_sym.run.batch import Batch

    with pytest.raises(ScenarioError, match=r"sim\.sampling = 0\.02: the batch"):
        Batch("paper", overrides={"sampling": H})
    with pytest.raises(ScenarioError, match=r"sim\.delay = 2.*0 or 1"):
        simulate("paper", sampling=H, delay=2)


def test_a_study_with_nmpc_rows_runs_its_laws_under_the_nmpcs_limits():
    doc = {"nmpc_cases": {"nominal": "paper"}, "limit": 20.0, "wheel_limit": 50.0}
    same = [SimpleNamespace(case="a", tau_max=20.0, wheel_speed_max=50.0)]
    _check_equal_limits(doc, same, "test")  # equal: fine
    other = [*same, SimpleNamespace(case="b", tau_max=0.0, wheel_speed_max=0.0)]
    with pytest.raises(StudyError, match=r"case\.b: tau_max, wheel_speed_max = 0, 0"):
        _check_equal_limits(doc, other, "test")
    _check_equal_limits({"limit": 20.0}, other, "test")  # no NMPC rows: no comparison
