"""A compiled result computes its states alone on first access to one of them, equal to
the states of the full computation, which later accesses of derived series add."""

from __future__ import annotations

import numpy as np

import wmr_sym

KW = {"variant": "kanayama", "point": "com", "backend": "compiled"}


def test_states_first_equal_the_full_computation():
    states_first = wmr_sym.simulate("paper", **KW)
    state = states_first.state
    assert "e" not in states_first.__dict__, "reading the state must not compute every series"
    everything_first = wmr_sym.simulate("paper", **KW)
    e = everything_first.e
    assert np.array_equal(state, everything_first.state)  # bit for bit, not only close
    assert np.array_equal(states_first.q_r, everything_first.q_r)
    assert np.array_equal(states_first.e, e)
    assert states_first.state is state, "a state series read first keeps its array"
    assert np.array_equal(state[-1], states_first.final_state())


def test_summary_after_the_states_reads_every_series():
    res = wmr_sym.simulate("paper", **KW)
    _ = res.V
    summary = res.summary()
    again = wmr_sym.simulate("paper", **KW).summary()
    assert summary == again


def test_summary_figures_bit_for_bit_the_plain_formulas():
    """summary()'s reductions (peak |tau| by rows of the transposed torques) equal numpy's
    plain column reductions exactly."""
    res = wmr_sym.simulate("paper", **KW)
    summary = res.summary()
    assert summary["peak_torque"] == np.max(np.abs(res.tau), axis=0).tolist()
    e = res.e.copy()
    e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert summary["rms_error"] == np.sqrt(np.mean(e**2, axis=0)).tolist()
    assert summary["final_error"] == e[-1].tolist()


def test_summary_before_the_series_is_computed_without_them_and_equals_it_after():
    """summary() of a compiled RODAS4 result reduces e and tau in one compiled pass that
    keeps no series; its figures are the same doubles as from the series (the headline; a
    refined, saturated run whose grid ends within rounding of the run's end; a limit cycle)."""
    import json

    cases = [
        ("paper", KW),
        ("figure8", {"backend": "compiled"}),
        ("paper", {**KW, "variant": "printed"}),
    ]
    for scenario, kw in cases:
        res = wmr_sym.simulate(scenario, **kw)
        before = res.summary()
        assert "e" not in res.__dict__ and "tau" not in res.__dict__, (scenario, kw)
        _ = res.e  # every series
        after = res.summary()
        assert json.dumps(before) == json.dumps(after), (scenario, kw)
        assert before["final_state"] == res.state[-1].tolist()
