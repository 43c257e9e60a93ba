"""Classes that do not depend on the horizon (issue 29, point 1): a row classed by its
attractor keeps its class when t_final doubles, on the issue's examples and one row per
class the paper's loops reach."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_sym.integrate.compiled import compiler
from wmr_sym.run.batch import batch_for
from wmr_sym.run.sim import prepare
from wmr_sym.studies.basins import reference_at, settle

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def _rows(variant, point, tau, wheel, along, phi_deg, T):
    """Runs from ``along`` m along the reference's heading, heading error ``phi_deg``, at
    rest, for T s, then :func:`settle`d."""
    over = {"sim.t_final": T, "sim.tau_max": tau}
    if wheel:
        over["sim.wheel_speed_max"] = wheel
    sc = prepare("paper", variant, point, over)
    ref = sc.reference
    ph = math.radians(ref["phi0_deg"])
    along = np.asarray(along, float)
    n = along.size
    init = np.column_stack([ref["x0"] + along * math.cos(ph), ref["y0"] + along * math.sin(ph),
                            np.full(n, math.radians(ref["phi0_deg"] - phi_deg)),
                            np.zeros(n), np.zeros(n)])  # fmt: skip
    res = batch_for(sc).run(initial=init)
    ef, xf = res["final_error"], res["final_state"]
    cols = {"run": np.arange(n), "e_x": ef[:, 0], "e_y": ef[:, 1], "e_phi": ef[:, 2],
            "x_f": xf[:, 0], "y_f": xf[:, 1], "phi_f": xf[:, 2], "v_f": xf[:, 3],
            "omega_f": xf[:, 4], "diverged": res["diverged"], "outcome": res["outcome"]}  # fmt: skip
    return settle(cols, variant, point, tau, sc, 1e-3)


CASES = [
    # the examples: Kanayama at C_c, 20 N m / 27 rad/s, 45 deg, 8.5 m and 10 m
    ("kanayama", "com", 20.0, 27.0, [-8.5, -10.0, 8.5, 10.0], 45.0),
    ("kanayama", "axle", 0.0, 0.0, [-2.0, 5.0], 45.0),  # converged
    ("composite", "com", 20.0, 0.0, [-2.0], 45.0),  # offset to C_c's e*
    ("printed", "com", 0.0, 0.0, [-2.0], 45.0),  # limit cycle (period ~2 s)
    ("printed", "axle", 0.0, 0.0, [-2.0], 45.0),  # time constant ~150 s: undetermined
]


@needs_cc
@pytest.mark.slow
def test_doubling_t_final_changes_no_determined_row():
    seen = set()
    for variant, point, tau, wheel, along, phi in CASES:
        a = _rows(variant, point, tau, wheel, along, phi, 30.0)
        b = _rows(variant, point, tau, wheel, along, phi, 60.0)
        for i in range(len(along)):
            if a["outcome"][i] == "undetermined":
                assert np.isnan(a["determined_s"][i])
                continue
            seen.add(a["outcome"][i])
            assert b["outcome"][i] == a["outcome"][i], (variant, point, along[i])
            assert a["determined_s"][i] >= 30.0
            if a["outcome"][i] == "offset":  # the same located e*
                assert a["attractor"][i] == b["attractor"][i]
                assert a["offset_rad"][i] > 1e-3
            if a["outcome"][i] == "limit_cycle":  # the same orbit
                assert a["period_s"][i] == pytest.approx(b["period_s"][i], rel=1e-3)
                assert a["amplitude_rad"][i] == pytest.approx(b["amplitude_rad"][i], rel=1e-2)
    assert {"converged", "offset", "limit_cycle"} <= seen
    # the slow printed law at the axle is in no proven neighbourhood by 2 x 30 s
    assert _rows("printed", "axle", 0.0, 0.0, [-2.0], 45.0, 30.0)["outcome"][0] == "undetermined"


def test_reference_moves_on_its_circle():
    """The unicycle reference's pose after t: on its circle of radius v_r / omega_r, the
    heading turned by omega_r t (a quarter turn: the centre's offset swapped)."""
    ref = {"x0": 0.0, "y0": 0.0, "phi0_deg": 0.0, "v_r": 1.0, "omega_r": 0.5}
    x, y, p = reference_at(ref, math.pi)  # a quarter turn at 0.5 rad/s
    assert (x, y, p) == pytest.approx((2.0, 2.0, 90.0))
    line = {**ref, "omega_r": 0.0, "phi0_deg": 90.0}
    assert reference_at(line, 3.0) == pytest.approx((0.0, 3.0, 90.0), abs=1e-12)


def test_the_roa_study_loops_are_autonomous():
    """Every roa structure with a law that has W is classed by attractor (the study's
    scenarios: a unicycle reference, the controller's robot as plant, no drawn plant)."""
    from wmr_sym.run.sweep import plan
    from wmr_sym.studies.basins import applies
    from wmr_sym.studies.spec import load_study

    study = load_study("roa", small=True)
    assert study.get("basins", False)
    got = {st.variant: applies(st, plan(st.spec).scenario) for st in study.structures}
    assert got == {"printed": True, "kanayama": True, "composite": True}
    mism = load_study("mismatch", small=True)
    drawn = [st for st in mism.structures if any(f.section == "mismatch" for f in st.spec.fields)]
    assert drawn and not any(applies(st, plan(st.spec).scenario) for st in drawn[:4])


def _spinning(tau, T, omega0, v0=-15.0):
    """Kanayama at the axle under ``tau`` N m, the robot at the reference's start pose
    moving at v0 m/s, omega0 rad/s (the velocity plane, past its +-10 m/s), run T s and
    :func:`settle`d; and its final position error (m)."""
    over = {"sim.t_final": T, "sim.tau_max": tau, "reference.x0": 0.0, "reference.y0": 0.0,
            "reference.phi0_deg": 0.0}  # fmt: skip
    sc = prepare("paper", "kanayama", "axle", over)
    res = batch_for(sc).run(initial=np.array([[0.0, 0.0, 0.0, v0, omega0]]))
    ef, xf = res["final_error"], res["final_state"]
    cols = {"run": np.arange(1), "e_x": ef[:, 0], "e_y": ef[:, 1], "e_phi": ef[:, 2],
            "x_f": xf[:, 0], "y_f": xf[:, 1], "phi_f": xf[:, 2], "v_f": xf[:, 3],
            "omega_f": xf[:, 4], "diverged": res["diverged"], "outcome": res["outcome"]}  # fmt: skip
    return settle(cols, "kanayama", "axle", tau, sc, 1e-3), float(np.hypot(*ef[0, :2]))


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("omega0", [-480.0 / 7.0, 480.0 / 7.0])
def test_far_at_the_horizon_is_no_divergence(omega0):
    """A run far from the reference at t_final (error above the study's diverged_error,
    10 m) but inside sim.bound is no attractor: under 0.3 N m the robot launched at
    15 m/s backwards, spinning at +-68.6 rad/s, is 20-80 m away at 30 s and converges
    (an independent CVODES run at rtol 1e-10 over 120 s, 2 x the 60-s horizon, agrees).
    Classed by attractor it is never diverged (the window class at 30 s is): undetermined
    or converged at the 30-s horizon (cap 60 s), converged at the 60-s one. A
    converged <-> diverged boundary drawn on it would be the horizon's."""
    from wmr_sym.run.sim import simulate

    short, far = _spinning(0.3, 30.0, omega0)
    assert far > 10.0 and short["horizon_outcome"][0] == "diverged"
    assert short["outcome"][0] in ("undetermined", "converged")
    if short["outcome"][0] == "undetermined":
        assert np.isnan(short["determined_s"][0])
    long, _ = _spinning(0.3, 60.0, omega0)
    assert long["outcome"][0] == "converged" and long["determined_s"][0] >= 60.0
    ref = simulate("paper", "kanayama", "axle", integrator="cvodes", abstol=1e-10,
                   reltol=1e-10, t_final=120.0, tau_max=0.3,
                   **{"reference.x0": 0.0, "reference.y0": 0.0, "reference.phi0_deg": 0.0,
                      "initial.x0": 0.0, "initial.y0": 0.0, "initial.phi0_deg": 0.0,
                      "initial.v0": -15.0, "initial.omega0": omega0})  # fmt: skip
    assert ref.outcome()["outcome"] == "converged"
