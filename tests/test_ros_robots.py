"""Real ROS robots end to end (issue 31): a TurtleBot3-Burger-like file as xacro writes it
(comments included), a Pioneer 3-DX-like file with its swivel caster, hubcaps and motor
limits, and a Kobuki-like file (the axle behind C_c) import, derive, simulate, sweep, and
say when a run asks more than the robot can give."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import numpy as np
import pytest
from test_urdf import DATA, KOBUKI, P3DX  # noqa: E402

from derive.model.urdf import import_urdf
from wmr_sym.app.cli import main
from wmr_sym.app.tools import robot_folder
from wmr_sym.run.sim import prepare, simulate
from wmr_sym.run.sweep import load_spec, plan, run_sweep

pytestmark = pytest.mark.slow  # three robots derived, ~4 s each

ROBOTS = {"burger": DATA / "burger_expanded.urdf", "p3dx": P3DX, "kobuki": KOBUKI}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Each robot imported and derived as `--robot FILE.toml` does (an empty cache)."""
    tmp = tmp_path_factory.mktemp("ros")
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp / "cache"))
    out = {}
    for name, urdf in ROBOTS.items():
        text, _ = import_urdf(urdf)
        path = tmp / f"{name}.toml"
        path.write_text(text)
        out[name] = robot_folder(str(path))
    yield out
    mp.undo()


def _claims(folder: str) -> dict:
    from pathlib import Path

    doc = json.loads((Path(folder) / "claims.json").read_text())
    return {c["id"]: c["status"] for c in doc["claims"]}


def test_each_robot_derives_with_its_claims_holding(folders):
    for name, folder in folders.items():
        assert _claims(folder) == {"P1": "holds", "P2": "holds", "energy": "holds"}, name


def test_simulate_and_the_limit_lines(folders):
    """The paper's scenario on each: it runs; the Pioneer's 1.2 N m and 12 rad/s motors are
    exceeded and the run says so; the Kobuki (no limits in its file) is told that its wheels
    would slip; the paper's robot gets no line."""
    for name, folder in folders.items():
        res = simulate(prepare("paper").with_robots(folder, None))
        assert np.all(np.isfinite(res.final_state())), name
        warnings = res.summary().get("warnings", [])
        if name == "p3dx":
            assert len(warnings) == 2
            assert "exceeds this robot's motor limit 1.2 N m" in warnings[0]
            assert "exceeds this robot's limit 12 rad/s" in warnings[1]
        else:
            assert len(warnings) == 1 and "its wheels would slip" in warnings[0], name
    assert "warnings" not in simulate(prepare("paper")).summary()


def test_within_the_limits_no_line(folders):
    """Saturated at the motor limit (sim.tau_max = 1.2, as the line says), the Pioneer's run
    asks no more torque than its motors give: no torque line."""
    sc = prepare("paper").with_robots(folders["p3dx"], None)
    sc = sc.with_overrides({"tau_max": 1.2}, "test")
    res = simulate(sc)
    assert float(np.max(res.peak_torque())) <= 1.2 + 1e-9
    assert not any("torque" in w for w in res.summary().get("warnings", []))


def test_cli_simulate_prints_the_line(folders, capsys):
    code = main(["simulate", "paper", "--robot", folders["p3dx"]])
    out = capsys.readouterr().out
    assert code == 0
    assert out.count("warning:") == 2 and "set sim.tau_max = 1.2" in out


def test_sweep_runs_on_each_robot(folders, tmp_path):
    """The Monte-Carlo spec's kind of draws (initial pose, mass mismatch) on each robot: the
    payload positions behind C_c and on the heading axis are no longer refused."""
    spec = tmp_path / "mc.toml"
    spec.write_text(
        textwrap.dedent(
            """
            base = "paper"
            runs = 4
            seed = 3
            [overrides]
            t_final = 2.0
            [initial]
            x0 = { dist = "normal", mean = 0.0, std = 0.1 }
            [mismatch]
            m_c = { dist = "uniform", low = 0.9, high = 1.1 }
            """
        )
    )
    for name, folder in folders.items():
        s = dataclasses.replace(load_spec(spec), robot=folder)
        assert plan(s).n == 4
        out = run_sweep(s, tmp_path / f"{name}.parquet", progress=False)
        import pyarrow.parquet as pq

        table = pq.read_table(out)
        assert table.num_rows == 4, name
        assert np.all(np.isfinite(table.column("x_f").to_numpy())), name


def test_study_times_the_law_of_the_robot_it_runs_on(folders):
    """`study torque --robot` timed the paper robot's control law with the other robot's
    longer p (a CasADi shape error after the sweeps): the law is the controller robot's."""
    from wmr_sym.studies.study import _law_call_s

    for folder in folders.values():
        sc = prepare("paper").with_robots(folder, None)
        assert 0 < _law_call_s("kanayama", sc) < 1.0
