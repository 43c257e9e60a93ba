"""``wmr-sym robot import``: the URDF importer from the command line (one line, exit 2, on
a bad URDF or --out; the file it writes loads as a robot)."""

from __future__ import annotations

from pathlib import Path

import pytest

from derive.model.robot import read_robot
from wmr_sym.app.cli import main

DATA = Path(__file__).parent / "data" / "urdf"


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main(["robot", "import", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_import_writes_a_loadable_robot_file(tmp_path, capsys):
    out = tmp_path / "burger.toml"
    code, stdout, err = _run(capsys, DATA / "burger.urdf", "--out", out)
    assert code == 0 and err == ""
    assert "tilted 0.046 deg" in stdout and f"wrote {out}" in stdout
    rb = read_robot(out)
    assert rb.name == "turtlebot3_burger_like" and rb.combined_count == 2
    assert out.read_text().startswith("# Imported from burger.urdf")


def test_import_to_stdout(capsys):
    code, stdout, _ = _run(capsys, DATA / "pioneer.urdf", "--out", "-")
    assert code == 0 and 'name = "pioneer3dx_like"' in stdout


@pytest.mark.parametrize(
    ("urdf", "extra", "needle"),
    [
        ("four_wheels.urdf", [], "a skid-steer robot"),
        ("carlike.urdf", [], "the two-wheel schema has no steered wheels"),
        ("burger_xacro.urdf.xacro", [], "run xacro first"),
        (
            "burger.urdf",
            ["--wheels", "wheel_right_joint,wheel_left_joint"],
            "left wheel's joint first",
        ),
        ("burger.urdf", ["--platform", "nope"], "--platform nope: no such link"),
        ("burger.urdf", ["--wheel-radius", "-1"], "--wheel-radius -1: must be a number > 0"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, urdf, extra, needle):
    out = tmp_path / "r.toml"
    code, stdout, err = _run(capsys, DATA / urdf, "--out", out, *extra)
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith("wmr-sym: error: ") and needle in err
    assert not out.exists()


def test_out_is_checked_before_any_work(tmp_path, capsys):
    """A folder, or a path under a file, is refused even when the URDF itself is bad."""
    code, _, err = _run(capsys, DATA / "four_wheels.urdf", "--out", tmp_path)
    assert code == 2 and "is a folder" in err
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    code, _, err = _run(capsys, DATA / "four_wheels.urdf", "--out", blocker / "r.toml")
    assert code == 2 and "is a file, not a folder" in err


def test_import_into_a_missing_folder_is_refused_first(tmp_path, capsys):
    """Nothing is created above an output file (issue 21): one line, exit 2."""
    out = tmp_path / "missing" / "burger.toml"
    code, _, err = _run(capsys, DATA / "burger.urdf", "--out", out)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "missing" in err
    assert not (tmp_path / "missing").exists()


def test_import_prints_what_it_recognised(tmp_path, capsys):
    """Driven wheels, the passive caster, the links merged into the wheels, the payloads
    combined, the limits read and the tilt bound, one line each (issue 31)."""
    code, stdout, _ = _run(capsys, DATA / "p3dx_caster.urdf", "--out", tmp_path / "p.toml")
    assert code == 0
    lines = stdout.splitlines()
    assert lines[0] == "recognised:"
    assert "driven wheels: left_wheel_joint (left), right_wheel_joint (right)" in lines[1]
    assert "passive caster: base_swivel_joint (swivel)" in lines[2] and "0.3 kg" in lines[2]
    assert "p3dx_left_hubcap -> left_wheel_joint" in lines[3]
    assert "3 links" in lines[4] and "combined into one rigid body: 0.3 kg" in lines[4]
    assert "torque 1.2 N m, wheel_speed 12 rad/s" in lines[5]
    assert lines[6].startswith("  tilt bound: wheel axes tilted 0.000 deg")
    code, stdout, _ = _run(capsys, DATA / "kobuki.urdf", "--out", tmp_path / "k.toml")
    assert "axle midpoint 0.01 m behind C_c" in stdout and "limits read: none" in stdout
