"""Scenarios: the built-ins, validation (one-line messages naming field and value), --set."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from wmr_sym.loop.scenario import (
    Scenario,
    ScenarioError,
    builtin_names,
    load_scenario,
    load_toml,
    parse_set,
    resolve_name,
)

MINIMAL = '[reference]\nkind = "unicycle"\nv_r = 1.0\nomega_r = 0.3\n'


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(ScenarioError) as exc:
        load_toml(_write(tmp_path, text))
    msg = str(exc.value)
    assert "\n" not in msg and msg.strip() == msg, repr(msg)
    return msg


# --------------------------------------------------------------------------------------
# Built-ins
# --------------------------------------------------------------------------------------
def test_builtins_are_listed_and_load():
    names = builtin_names()
    assert {"paper", "line", "figure8", "csv_path"} <= set(names)
    kinds = {load_scenario(n).reference["kind"] for n in names}
    assert kinds >= {"unicycle", "line", "figure8", "csv"}


def test_paper_scenario_is_section_V():
    sc = load_scenario("paper")
    assert sc.p == [2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]  # Table I
    assert sc.p_plant == sc.p
    assert sc.k == [8.0, 10.0, 12.0] and sc.K == [25.0, 25.0]
    ref = sc.reference
    assert (ref["kind"], ref["v_r"], ref["omega_r"]) == ("unicycle", 1.0, 0.3)
    assert (ref["x0"], ref["y0"], ref["phi0_deg"]) == (2.0, 2.0, 45.0)
    assert sc.q0 == [0.0, 0.0, 0.0] and sc.V0 == [0.0, 0.0]
    s = sc.sim
    assert (s["t_final"], s["variant"], s["point"], s["tau_max"]) == (20.0, "kanayama", "com", 0.0)


def test_user_file_takes_paper_defaults(tmp_path):
    sc = load_scenario(_write(tmp_path, MINIMAL + "[gains]\nk_x = 3\n", "mine.toml"))
    assert sc.name == "mine" and sc.gains["k_x"] == 3.0 and isinstance(sc.gains["k_x"], float)
    assert sc.p == load_scenario("paper").p and sc.sim["t_final"] == 20.0
    assert load_scenario(str(tmp_path / "mine.toml")).gains == sc.gains


def test_d_may_be_zero(tmp_path):
    sc = load_toml(_write(tmp_path, MINIMAL + "[params]\nd = 0.0\n"))
    assert sc.params["d"] == 0.0


def test_angles_are_degrees(tmp_path):
    sc = load_toml(_write(tmp_path, MINIMAL + "[initial]\nphi0_deg = 90\n"))
    assert sc.q0[2] == pytest.approx(math.pi / 2)


# --------------------------------------------------------------------------------------
# Bad input: ScenarioError, one line, naming field and value
# --------------------------------------------------------------------------------------
BAD = [
    ("[params]\nm_c = -1.0\n", ["params.m_c = -1.0", "a mass must be > 0"]),
    ("[params]\nm_w = 0\n", ["params.m_w = 0.0", "mass"]),
    ("[params]\nL = 0.0\n", ["params.L = 0.0", "a length must be > 0"]),
    ("[params]\nr = -0.04\n", ["params.r = -0.04", "radius"]),
    ("[params]\nd = -0.02\n", ["params.d = -0.02", ">= 0"]),
    ("[params]\nI_c = 0.0\n", ["params.I_c = 0.0", "an inertia must be > 0"]),
    ("[params]\nI_m = -0.0021\n", ["params.I_m = -0.0021", "inertia"]),
    ("[plant]\nm_c = -3.0\n", ["plant.m_c = -3.0", "mass"]),
    ("[params]\nm_c = nan\n", ["params.m_c = nan", "finite"]),
    ("[gains]\nk_x = inf\n", ["gains.k_x = inf", "finite"]),
    ('[gains]\nk_y = "ten"\n', ["gains.k_y = 'ten'", "must be a number"]),
    ("[gains]\nK_1 = true\n", ["gains.K_1 = True", "must be a number"]),
    ("[gains]\nK_2 = 0.0\n", ["gains.K_2 = 0.0", "> 0"]),
    ("[gains]\nk_phi = -1.0\n", ["gains.k_phi = -1.0", ">= 0"]),
    ("[initial]\nv0 = [1, 2]\n", ["initial.v0 = [1, 2]", "must be a number"]),
    ("[sim]\nt_final = 0.0\n", ["sim.t_final = 0.0", "> 0"]),
    ("[sim]\nt_final = -5.0\n", ["sim.t_final = -5.0", "> 0"]),
    ("[sim]\ndt = 30.0\n", ["sim.dt = 30.0", "t_final"]),
    ('[sim]\nvariant = "paper"\n', ["sim.variant = 'paper'", "printed, kanayama, composite"]),
    ('[sim]\npoint = "wheel"\n', ["sim.point = 'wheel'", "com, axle"]),
    ('[sim]\nintegrator = "euler"\n', ["sim.integrator = 'euler'", "cvodes"]),
    ("[sim]\ntau_max = -1.0\n", ["sim.tau_max = -1.0", ">= 0"]),
    ("[params]\nmass = 2.0\n", ["params.mass = 2.0", "unknown field", "m_c"]),
    ("[sim]\nduration = 20.0\n", ["sim.duration = 20.0", "unknown field", "t_final"]),
    ("[control]\nk = 1.0\n", ["control", "unknown section"]),
    ("[params]\nm_c = 2.3\nm_c = 2.4\n", ["malformed TOML"]),
]


@pytest.mark.parametrize("extra,expected", BAD, ids=[e[0].strip() for e in BAD])
def test_bad_field_is_named_with_its_value(tmp_path, extra, expected):
    msg = _error(tmp_path, MINIMAL + extra)
    for part in expected:
        assert part in msg, msg


BAD_REFERENCE = [
    (
        '[reference]\nkind = "spiral"\n',
        ["reference.kind = 'spiral'", "unicycle, line, figure8, csv"],
    ),
    ('[reference]\nkind = "unicycle"\nv_r = 1.0\n', ["reference.omega_r", "missing"]),
    (
        '[reference]\nkind = "line"\nv_r = 1.0\nomega_r = 0.3\n',
        ["reference.omega_r = 0.3", "unknown field"],
    ),
    (
        '[reference]\nkind = "figure8"\na_x = 1\na_y = 1\nperiod = 0\n',
        ["reference.period = 0.0", "> 0"],
    ),
    (
        '[reference]\nkind = "unicycle"\nv_r = "fast"\nomega_r = 0\n',
        ["reference.v_r = 'fast'", "number"],
    ),
    ("[sim]\nt_final = 3.0\n", ["[reference]", "missing"]),
]


@pytest.mark.parametrize("text,expected", BAD_REFERENCE, ids=[e[0].strip() for e in BAD_REFERENCE])
def test_bad_reference(tmp_path, text, expected):
    msg = _error(tmp_path, text)
    for part in expected:
        assert part in msg, msg


def test_unknown_top_level_field(tmp_path):
    msg = _error(tmp_path, "speed = 3\n" + MINIMAL)
    assert "speed = 3" in msg and "unknown top-level field" in msg


def test_malformed_toml(tmp_path):
    msg = _error(tmp_path, "[params\nm_c = 2.3\n")
    assert "malformed TOML" in msg and "s.toml" in msg


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'.*paper"):
        load_scenario("nope")


CSV_HEAD = '[reference]\nkind = "csv"\nfile = "path.csv"\n[sim]\nt_final = 5.0\n'
GOOD_ROWS = "".join(f"{t},{0.5 * t},{0.1 * t * t}\n" for t in range(0, 11))
BAD_CSV = [
    ("t,x\n0,0\n", ["reference.file = 'path.csv'", "malformed CSV", "expected t,x,y"]),
    ("t,x,y\n" + GOOD_ROWS.replace("3,1.5", "3,abc"), ["malformed CSV", "line 5", "not a number"]),
    ("t,x,y\n" + GOOD_ROWS.replace("4,2.0", "2,2.0"), ["not strictly increasing"]),
    ("t,x,y\n0,0,0\n1,1,0\n", ["malformed CSV", "needs at least"]),
    ("t,x,y\n" + GOOD_ROWS.replace("0,0.0,0", "1e-3,0.0,0", 1), ["the first t"]),
    ("t,x,y\n" + "".join(f"{t},1.0,2.0\n" for t in range(11)), ["stops", "heading is undefined"]),
    ("t,x,y\n" + GOOD_ROWS.replace("5,2.5", "5,nan"), ["non-finite"]),
]


@pytest.mark.parametrize("rows,expected", BAD_CSV, ids=range(len(BAD_CSV)))
def test_bad_csv(tmp_path, rows, expected):
    (tmp_path / "path.csv").write_text(rows)
    msg = _error(tmp_path, CSV_HEAD)
    for part in expected:
        assert part in msg, msg


def test_csv_checks(tmp_path):
    msg = _error(tmp_path, CSV_HEAD)  # no path.csv
    assert "reference.file = 'path.csv'" in msg and "no such file" in msg
    (tmp_path / "path.csv").write_text("t,x,y\n" + GOOD_ROWS)
    assert load_toml(_write(tmp_path, CSV_HEAD)).reference_file() == tmp_path / "path.csv"
    msg = _error(tmp_path, CSV_HEAD.replace("t_final = 5.0", "t_final = 12.0"))
    assert "sim.t_final = 12.0" in msg and "last t = 10.0" in msg


def test_scenario_object_validates(tmp_path):
    sc = load_scenario("paper")
    from dataclasses import replace

    bad = replace(sc, params={**sc.params, "r": 0.0})
    with pytest.raises(ScenarioError, match=r"params\.r = 0\.0"):
        bad.validate()
    with pytest.raises(ScenarioError, match=r"params\.r = 0\.0"):
        load_scenario(bad)
    assert isinstance(load_scenario(sc), Scenario)


# --------------------------------------------------------------------------------------
# --set
# --------------------------------------------------------------------------------------
def test_parse_set():
    assert parse_set(["k_x=3", "plant.m_c = 2.5", "variant=composite"]) == {
        "k_x": "3",
        "plant.m_c": "2.5",
        "variant": "composite",
    }


@pytest.mark.parametrize("item", ["k_x", "=3", "k_x=", ""])
def test_parse_set_syntax(item):
    with pytest.raises(ScenarioError, match=r"--set .*expected NAME=VALUE"):
        parse_set([item])


def test_parse_set_unknown_names():
    with pytest.raises(ScenarioError, match=r"--set foo: unknown name.*m_c"):
        parse_set(["foo=1"])
    with pytest.raises(ScenarioError, match=r"phi0_deg"):
        parse_set(["phi0=10"])
    with pytest.raises(ScenarioError, match=r"unknown section 'plnt'"):
        parse_set(["plnt.m_c=1"])
    with pytest.raises(ScenarioError, match=r"unknown field of \[plant\]"):
        parse_set(["plant.k_x=1"])


def test_resolve_names():
    assert resolve_name("m_c") == ("params", "m_c")
    assert resolve_name("K_2") == ("gains", "K_2")
    assert resolve_name("t_final") == ("sim", "t_final")
    assert resolve_name("x0") == ("initial", "x0")  # the robot, not the reference
    assert resolve_name("reference.x0") == ("reference", "x0")
    assert resolve_name("omega_r") == ("reference", "omega_r")
    assert resolve_name("plant.I_m") == ("plant", "I_m")


def test_overrides_convert_and_validate():
    sc = load_scenario("paper")
    new = sc.with_overrides(
        parse_set(["k_x=4", "t_final=5", "phi0_deg=30", "plant.m_c=2.6"]), "--set"
    )
    assert new.gains["k_x"] == 4.0 and new.sim["t_final"] == 5.0
    assert new.initial["phi0_deg"] == 30.0 and new.p_plant[0] == 2.6 and new.p[0] == 2.3
    assert sc.gains["k_x"] == 8.0  # the original is untouched
    for item, expected in [
        ("m_c=-1", "params.m_c = -1.0: a mass must be > 0"),
        ("k_x=abc", "--set k_x='abc': must be a number"),
        ("t_final=0", "sim.t_final = 0.0"),
        ("d=nan", "params.d = nan"),
        ("variant=best", "sim.variant = 'best'"),
        ("reference.v_r=inf", "reference.v_r = inf"),
    ]:
        with pytest.raises(ScenarioError) as exc:
            sc.with_overrides(parse_set([item]), "--set")
        assert expected in str(exc.value) and "\n" not in str(exc.value)


def test_override_reference_kind():
    sc = load_scenario("paper")
    line = sc.with_overrides({"reference.kind": "line"})  # omega_r is dropped, the rest kept
    assert line.reference == {"kind": "line", "v_r": 1.0, "x0": 2.0, "y0": 2.0, "phi0_deg": 45.0}
    with pytest.raises(
        ScenarioError, match=r"reference\.a_x: missing \(required by kind 'figure8'\)"
    ):
        sc.with_overrides({"reference.kind": "figure8"})
    fig8 = sc.with_overrides(
        {"reference.kind": "figure8", "a_x": 1.0, "a_y": 1.0, "reference.period": 20.0}
    )
    assert fig8.reference["x_c"] == 0.0
