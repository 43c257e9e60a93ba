"""A scenario's controller robot and a different plant robot ([plant] robot = ...)."""

from __future__ import annotations

import numpy as np
import pytest

import wmr_sym
from wmr_sym.loop.scenario import ScenarioError, from_dict, load_scenario

REF = {"kind": "unicycle", "v_r": 1.0, "omega_r": 0.3, "x0": 2.0, "y0": 2.0, "phi0_deg": 45.0}


def test_paper_loaded_packs_the_plant_robots_parameters():
    sc = load_scenario("paper_loaded")
    assert sc.robot == "fareh" and sc.plant_robot == "fareh_loaded"
    assert sc.param_names == wmr_sym.PARAM_NAMES and sc.p == list(wmr_sym.parameters().values())
    assert sc.plant_names == tuple(wmr_sym.parameters("fareh_loaded"))
    assert sc.p_plant == list(wmr_sym.parameters("fareh_loaded").values())


def test_plant_overrides_apply_to_the_plant_robot():
    sc = from_dict({"reference": REF, "plant": {"robot": "fareh_loaded", "m_p1": 1.5}}, "t")
    plant = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    assert plant["m_p1"] == 1.5 and plant["I_w"] == wmr_sym.parameters("fareh_loaded")["I_w"]


@pytest.mark.parametrize(
    "doc, expected",
    [
        ({"plant": {"robot": "no_such"}}, "plant.robot = 'no_such': unknown robot"),
        ({"plant": {"robot": 3}}, "plant.robot = 3: must be a string"),
        ({"plant": {"robot": "fareh_loaded", "m_p1": -1.0}}, "plant.m_p1 = -1.0"),
        ({"plant": {"robot": "fareh_loaded", "m_p9": 1.0}}, "plant.m_p9 = 1.0: unknown field"),
    ],
)
def test_bad_plant_robot_is_one_line(doc, expected):
    with pytest.raises(ScenarioError) as info:
        from_dict({"reference": REF, **doc}, "t")
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_vanishing_spin_and_payload_give_the_paper_plant():
    """The plant robot's parameters reach its functions in the right order: with its wheel
    spin inertia at 0 and a payload of 1e-12 kg at C_c, the loaded plant is the paper's."""
    short = {"sim": {"t_final": 3.0}}
    plant = {"robot": "fareh_loaded", "I_w": 0.0, "m_p1": 1e-12, "I_p1": 0.0}
    plant |= {"x_p1": 0.0, "y_p1": 0.0}
    a = wmr_sym.simulate(from_dict({"reference": REF, **short}, "a"))
    b = wmr_sym.simulate(from_dict({"reference": REF, **short, "plant": plant}, "b"))
    assert np.max(np.abs(a.state - b.state)) < 1e-7
    assert b.settings["plant_robot"] == "fareh_loaded" and len(b.settings["plant"]) == 12


@pytest.mark.slow
def test_paper_controller_on_the_loaded_plant():
    """Section V's controller on the plant with spin inertia and payload: it still tracks,
    along a visibly different transient (figures quoted in the issue notes)."""
    a = wmr_sym.simulate("paper")
    b = wmr_sym.simulate("paper_loaded")
    assert np.max(np.abs(b.q - a.q)) > 0.01  # the plant matters
    assert np.all(np.abs(b.final_error()) < 0.01)  # and the loop still converges
    late = b.t > 1.0
    assert np.abs(b.z[late]).max() > np.abs(a.z[late]).max()  # a larger velocity error


def test_sweep_plan_packs_the_plant_robots_parameters():
    """A sweep on paper_loaded varies the loaded plant: its columns are that robot's p."""
    from wmr_sym.run.sweep import parse_spec, plan

    doc = {"base": "paper_loaded", "runs": 4, "seed": 1}
    doc["mismatch"] = {"m_c": {"dist": "uniform", "low": 0.9, "high": 1.1}}
    pl = plan(parse_spec(doc, "t"))
    plant = pl.chunk(0, pl.n).plant  # the plan streams: its runs drawn chunk by chunk
    loaded = wmr_sym.parameters("fareh_loaded")
    assert plant.shape == (4, len(loaded))
    assert np.all(plant[:, list(loaded).index("I_w")] == loaded["I_w"])
    ratio = plant[:, 0] / loaded["m_c"]
    assert np.all((ratio >= 0.9) & (ratio <= 1.1)) and np.ptp(ratio) > 0


def test_controller_designed_on_the_loaded_robot():
    """[params] robot: the controller's model is the loaded robot (its p, its d for the axle)."""
    doc = {"reference": REF, "params": {"robot": "fareh_loaded"}, "sim": {"point": "axle"}}
    sc = from_dict(doc, "t")
    assert sc.robot == "fareh_loaded" and len(sc.p) == len(wmr_sym.parameters("fareh_loaded"))
    assert sc.p_plant == sc.p  # the plant defaults to the controller's robot
    res = wmr_sym.simulate(sc)
    assert np.all(np.abs(res.final_error()) < 0.01)
    assert res.settings["robot"] == res.settings["plant_robot"] == "fareh_loaded"


def test_set_reaches_the_plant_robots_own_parameters():
    sc = load_scenario("paper_loaded").with_overrides({"plant.I_w": "0.001"}, "--set")
    assert dict(zip(sc.plant_names, sc.p_plant, strict=True))["I_w"] == 0.001
    with pytest.raises(ScenarioError, match=r"plant.I_w = -1.0"):
        load_scenario("paper_loaded").with_overrides({"plant.I_w": "-1"}, "--set")
    with pytest.raises(ScenarioError, match="plant.I_w = 0.001: unknown field"):
        load_scenario("paper").with_overrides({"plant.I_w": "0.001"}, "--set")
