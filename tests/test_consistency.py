"""The claims report and the simulator tell one story (runtime side: reads claims.json only).

The report's linearization of Proposition 2 at Section V's values predicts, per variant and
tracked point, whether and how fast the tracking error decays; the simulation measures it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import wmr_sym
from wmr_sym.model.loader import generated_dir


@pytest.fixture(scope="module")
def claims() -> dict[str, dict]:
    doc = json.loads((generated_dir() / "claims.json").read_text())
    return {c["id"]: c for c in doc["claims"]}


def envelope_rate(res, early=(4.0, 8.0), late=(14.0, 18.0)) -> float:
    """Growth rate (1/s) of the heading error's envelope between two windows."""
    t, e = res.t, np.abs(res.e[:, 2])

    def peak(window):
        return e[(t >= window[0]) & (t < window[1])].max()

    return float(np.log(peak(late) / peak(early)) / (late[0] - early[0]))


def test_printed_law_tracking_com_grows_as_the_report_predicts(claims):
    predicted = claims["prop2.section_v"]["data"][
        "section_v_slowest_mode"
    ]  # at the true equilibrium
    assert predicted > 0  # the report: unstable at Section V's values when tracking C_c
    measured = envelope_rate(wmr_sym.simulate("paper", variant="printed", point="com"))
    assert measured > 0
    assert 0.5 * predicted < measured < 1.5 * predicted  # nonlinearity saturates it somewhat


def test_printed_law_tracking_the_axle_decays_slowly_as_predicted(claims):
    predicted = claims["prop2.section_v"]["data"]["section_v_slowest_mode_d0"]
    assert -0.05 < predicted < 0  # stable, time constant of minutes
    measured = envelope_rate(wmr_sym.simulate("paper", variant="printed", point="axle"))
    assert predicted / 3 > measured > 3 * predicted  # same sign, same order of magnitude


def test_kanayama_converges_only_where_the_origin_is_an_equilibrium(claims):
    # the report: e = 0 is an equilibrium only if d*omega_r = 0, so only the axle point converges
    assert claims["kanayama.stability"]["condition"].startswith("d = 0")
    assert "only if d*omega_r = 0" in claims["kanayama.stability"]["note"]
    assert claims["kanayama.section_v"]["status"] == "fails"
    tau = -1 / claims["kanayama.section_v"]["data"]["section_v_slowest_mode_d0"]
    axle = wmr_sym.simulate("paper", variant="kanayama", point="axle")
    com = wmr_sym.simulate("paper", variant="kanayama", point="com")
    assert tau < 2.0 and np.abs(axle.final_error()).max() < 1e-6  # 20 s is > 10 time constants
    assert np.abs(com.final_error()).max() > 1e-3  # a steady offset, not a slow decay
    late = com.t > 15.0
    assert np.ptp(com.e[late, 1]) < 1e-4  # y~ has settled at its offset


def test_kanayama_at_the_com_settles_at_the_reported_equilibrium(claims):
    """The steady offset is the equilibrium e* the report solves for at Section V's values."""
    data = claims["kanayama.section_v"]["data"]
    star = np.array([data[f"section_v_{n}_star"] for n in ("e_x", "e_y", "e_phi")])
    com = wmr_sym.simulate("paper", variant="kanayama", point="com")
    assert np.abs(com.final_error() - star).max() < 1e-3 * np.abs(star).max()
    assert data["section_v_slowest_mode"] < 0  # and it is exponentially stable there


def test_composite_function_decreases_where_the_report_proves_it(claims):
    assert claims["composite.axle"]["status"] == "conditional"
    assert claims["composite.axle"]["condition"] == "v_r >= 0"
    res = wmr_sym.simulate("paper", variant="composite", point="axle")
    assert np.all(np.diff(res.Wc) <= 1e-9 * (1 + res.Wc[:-1]))
