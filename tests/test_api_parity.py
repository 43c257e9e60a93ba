"""API parity (issue 35): every option of ``wmr-sym simulate``, ``sweep`` and ``study`` has
its keyword in the Python API (``wmr_sym.simulate``, ``sweep``, ``study``), read off the
argparse parser itself; and ``robot=`` runs the same code as ``--robot``."""

from __future__ import annotations

import argparse
import inspect
import json

import numpy as np
import pytest

import wmr_sym
from wmr_sym.app.cli import build_parser
from wmr_sym.run import mujoco_plant
from wmr_sym.run.car import CarResult
from wmr_sym.run.results import SimResult

#: CLI destinations whose Python counterpart has another name or form
RENAMED = {
    "overrides": "**",  # --set NAME=VALUE: any keyword overrides a field by name
    "no_progress": "progress",  # --no-progress: progress=False
}
#: CLI outputs whose Python counterpart is a method of the result or a function on it
OUTPUTS = {
    "json": (SimResult, "summary"),
    "csv": (SimResult, "to_csv"),
    "gap_plot": (mujoco_plant, "plot_gap"),  # plot_gap(simulate(..., plant="mujoco"), path)
    "plot": (CarResult, "plot"),  # a car-like robot's run: simulate(..., robot=DIR).plot(path)
}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


@pytest.mark.parametrize("command", ["simulate", "sweep", "study"])
def test_every_cli_option_has_its_keyword(command):
    sub = _subparsers(build_parser())[command]
    params = inspect.signature(getattr(wmr_sym, command)).parameters
    kinds = {p.kind for p in params.values()}
    dests = [
        a.dest
        for a in sub._actions
        if not isinstance(a, argparse._HelpAction) and a.dest != argparse.SUPPRESS
    ]
    assert len(dests) >= 6  # the walk found the options (robot, plant_robot, ...)
    missing = []
    for dest in dests:
        name = RENAMED.get(dest, dest)
        if name == "**":
            ok = inspect.Parameter.VAR_KEYWORD in kinds
        elif dest in OUTPUTS:
            cls, method = OUTPUTS[dest]
            ok = callable(getattr(cls, method, None))
        else:
            ok = name in params or (command == "sweep" and dest == "spec" and "spec" in params)
        if not ok:
            missing.append(dest)
    assert not missing, f"wmr-sym {command}: options without a keyword: {missing}"


def test_robot_keyword_runs_the_robot():
    res = wmr_sym.simulate("paper", robot="fareh_loaded", t_final=0.5)
    s = res.settings
    assert s["robot"] == "fareh_loaded" and s["plant_robot"] == "fareh_loaded"
    assert s["params"]["m_p1"] == wmr_sym.parameters("fareh_loaded")["m_p1"]
    paper = wmr_sym.simulate("paper", t_final=0.5)
    assert not np.allclose(res.final_state(), paper.final_state())


def test_robot_keyword_then_overrides_by_bare_name():
    res = wmr_sym.simulate("paper", robot="fareh_loaded", m_p1=0.7, t_final=0.2)
    assert res.settings["params"]["m_p1"] == 0.7


def test_plant_robot_keyword_keeps_the_controller():
    s = wmr_sym.simulate("paper", plant_robot="fareh_loaded", t_final=0.2).settings
    assert (s["robot"], s["plant_robot"]) == ("fareh", "fareh_loaded")


def test_robot_keyword_matches_the_cli(tmp_path):
    from wmr_sym.app.cli import main

    out = tmp_path / "run.json"
    code = main(["simulate", "paper", "--robot", "fareh_loaded", "--set", "t_final=0.5",
                 "--json", str(out)])  # fmt: skip
    assert code == 0
    cli = json.loads(out.read_text())
    api = wmr_sym.simulate("paper", robot="fareh_loaded", t_final=0.5).summary()
    np.testing.assert_allclose(api["final_state"], cli["final_state"], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, names",
    [
        ({"robot": "nosuch"}, "unknown robot"),
        ({"robot": "missing.toml"}, "robot = missing.toml"),
        ({"robot": "missing.urdf"}, "robot = missing.urdf"),
        ({"plant": "bullet"}, "plant = 'bullet'"),
    ],
)
def test_bad_robot_or_plant_is_one_line_error(kwargs, names):
    with pytest.raises(wmr_sym.Error, match=names) as info:
        wmr_sym.simulate("paper", t_final=0.2, **kwargs)
    assert "\n" not in str(info.value)
