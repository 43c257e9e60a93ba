"""--robot and --plant-robot on the command line, robot parameters by bare name, and a robot
file derived on first use (into the derive cache) whose C controller compiles strictly."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

import wmr_sym
from tests.test_c_controller import CC, CFLAGS
from tests.test_cli import _one_error_line, run

ROOT = Path(__file__).resolve().parent.parent
SHORT = ("--set", "t_final=1")


def _settings(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "run.json"
    proc = run("simulate", "paper", *SHORT, *args, "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    return json.loads(out.read_text())["settings"]


def test_robot_replaces_the_model_and_the_plant(tmp_path):
    s = _settings(tmp_path, "--robot", "fareh_loaded")
    text = json.dumps(s)
    assert '"robot": "fareh_loaded"' in text and '"plant_robot": "fareh_loaded"' in text
    assert wmr_sym.parameters("fareh_loaded")["m_p1"] == 0.6
    assert '"m_p1": 0.6' in text  # the robot's defaults, not the scenario's Table I


def test_robot_parameters_by_bare_name(tmp_path):
    text = json.dumps(_settings(tmp_path, "--robot", "fareh_loaded", "--set", "m_p1=0.7"))
    assert '"m_p1": 0.7' in text
    refused = run("simulate", "paper", *SHORT, "--set", "m_p1=0.7")  # the paper robot has none
    assert refused.returncode == 2
    assert "--set m_p1: unknown name" in _one_error_line(refused)


def test_plant_robot_keeps_the_controller(tmp_path):
    text = json.dumps(_settings(tmp_path, "--plant-robot", "fareh_loaded"))
    assert '"robot": "fareh"' in text and '"plant_robot": "fareh_loaded"' in text


@pytest.mark.parametrize(
    "args, names",
    [
        (("--robot", "nosuch"), "--robot nosuch: unknown robot"),
        (("--plant-robot", "nosuch"), "--plant-robot nosuch: unknown robot"),
        (("--robot", "missing.toml"), "--robot missing.toml: missing.toml: no such robot file"),
    ],
)
def test_bad_robot_is_one_line(args, names):
    proc = run("simulate", "paper", *SHORT, *args)
    assert proc.returncode == 2
    assert names in _one_error_line(proc)


@pytest.mark.slow
def test_robot_file_is_derived_once_and_its_c_compiles(tmp_path):
    """A robot file of one's own: derived on the first run (into the derive cache), read
    from there on the second, and its generated C compiles under the strict flags."""
    robot = tmp_path / "mine.toml"
    robot.write_text(
        'name = "mine"\nbase = "fareh"\n[[payload]]\nmass = 0.4\ninertia = 0.001\n'
        "ahead = 0.03\nleft = -0.02\n"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "xdg"), "MPLBACKEND": "Agg"}
    cmd = [*run.__globals__["_command"](), "simulate", "paper", *SHORT, "--robot", str(robot)]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert first.returncode == 0, first.stderr
    assert "deriving" in first.stderr
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and "deriving" not in second.stderr, second.stderr

    def figures(out: str) -> list[str]:
        return [ln for ln in out.splitlines() if "error" in ln or "torque" in ln]

    assert figures(first.stdout) == figures(second.stdout) != []
    folders = list((tmp_path / "xdg" / "wmr-sym" / "robots").iterdir())
    assert len(folders) == 1 and (folders[0] / "manifest.json").is_file()
    assert wmr_sym.parameters(str(folders[0]))["m_p1"] == 0.4
    if CC is None:
        pytest.skip("no C compiler")
    c = folders[0] / "c"
    build = subprocess.run(
        [CC, *CFLAGS, "-c", str(c / "wmr_controller.c"), "-o", str(tmp_path / "mine.o")],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr


def test_sweep_runs_on_the_robot(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text(
        'base = "paper"\nruns = 4\nseed = 3\ntol = 1e-2\n[overrides]\nt_final = 2.0\n'
        '[initial]\nx0 = { dist = "uniform", low = -0.2, high = 0.2 }\n'
    )
    out = tmp_path / "tiny.csv"
    proc = run("sweep", str(spec), "--out", str(out), "--robot", "fareh_loaded", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    header = out.read_text().splitlines()[0].replace('"', "").split(",")
    assert "plant_m_p1" in header and "plant_I_w" in header  # fareh_loaded's parameters
    bad = run("sweep", str(spec), "--out", str(tmp_path / "x.csv"), "--robot", "nosuch")
    assert bad.returncode == 2 and "unknown robot" in _one_error_line(bad)


def test_study_cases_run_on_the_robot():
    from wmr_sym.run.sweep import plan
    from wmr_sym.studies.spec import load_study

    study = load_study("mismatch", small=True).on_robots("fareh_loaded")
    assert study.robot == "fareh_loaded"
    for st in study.structures:
        assert st.spec.robot == "fareh_loaded"
    sc = plan(study.structures[0].spec).scenario
    assert sc.robot == "fareh_loaded" and "m_p1" in sc.params
