"""A new user's mistakes: each bad input gives one line naming the setting and an exit code.

Every test feeds the bad input to ``wmr-sym`` (in process, through :func:`cli.main`, or as
a subprocess where the console script itself matters) and checks the line and the code.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wmr_sym.app import cli
from wmr_sym.integrate.compiled import compiler
from wmr_sym.model import checks

ROOT = Path(__file__).resolve().parent.parent
CSV = ROOT / "wmr_sym" / "scenarios" / "csv_path.csv"


def _main(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    if code != 0:
        assert len(lines) == 1 and lines[0].startswith("wmr-sym: error: "), err
        assert "Traceback" not in err
    return code, out, lines[0] if lines else ""


def _sweep_spec(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text('base = "paper"\n' + body)
    return path


FAST_SPEC = "runs = 2\nseed = 1\n[overrides]\nt_final = 0.5\n"


# --------------------------------------------------------------------------------------
# seeds, scheduler, cache
# --------------------------------------------------------------------------------------
def test_verify_negative_seed(capsys):
    code, _, err = _main(capsys, "verify", "--seed", "-1")
    assert code == 2 and err == "wmr-sym: error: --seed = -1: must be an integer >= 0"


def test_sweep_spec_negative_seed(capsys, tmp_path):
    spec = _sweep_spec(tmp_path, "runs = 2\nseed = -1\n")
    code, _, err = _main(capsys, "sweep", str(spec), "--out", str(tmp_path / "o.csv"))
    assert code == 2 and err.endswith("seed: -1 must be an integer >= 0")


@pytest.mark.parametrize("address", ["foo", "tcp://host", "host:99999", "tcp://a b:1"])
def test_sweep_bad_scheduler_address(capsys, tmp_path, address):
    spec = _sweep_spec(tmp_path, FAST_SPEC)
    code, _, err = _main(
        capsys, "sweep", str(spec), "--out", str(tmp_path / "o.csv"), "--scheduler", address
    )
    assert code == 2 and err.startswith(f"wmr-sym: error: --scheduler {address}: expected 'local'")
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("address", ["local", "tcp://10.0.0.5:8786", "myhost:8786", None])
def test_good_scheduler_addresses_pass(address):
    assert checks.scheduler_address(address) == address


needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


@pytest.fixture
def fresh_process_caches(monkeypatch):
    """No closed loop, compiled library or batch loaded yet, as in a new process (where
    WMR_SYM_CACHE is read on the first compile)."""
    from wmr_sym.integrate import compiled
    from wmr_sym.loop import closed_loop as loop
    from wmr_sym.run import batch

    monkeypatch.setattr(loop, "_LOOPS", {})
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(batch, "_BATCHES", {})


@needs_cc
def test_cache_variable_pointing_at_a_file(capsys, tmp_path, monkeypatch, fresh_process_caches):
    (tmp_path / "cachefile").write_text("")
    monkeypatch.setenv("WMR_SYM_CACHE", str(tmp_path / "cachefile"))
    spec = _sweep_spec(tmp_path, FAST_SPEC)
    code, _, err = _main(
        capsys, "sweep", str(spec), "--out", str(tmp_path / "o.csv"), "--no-progress"
    )
    assert code == 2
    assert f"WMR_SYM_CACHE = {tmp_path / 'cachefile'}: is a file, not a folder" in err
    assert "--scheduler" not in err
    code, _, err = _main(capsys, "simulate", "line", "--set", "t_final=1", "--backend", "compiled")
    assert code == 2 and "WMR_SYM_CACHE" in err and "is a file" in err


@needs_cc
def test_cache_variable_unwritable(capsys, tmp_path, monkeypatch, fresh_process_caches):
    target = tmp_path / "ro"
    target.mkdir()
    real = os.access
    monkeypatch.setattr(
        checks.os, "access", lambda p, mode: False if Path(p) == target else real(p, mode)
    )
    monkeypatch.setenv("WMR_SYM_CACHE", str(target / "cache"))
    spec = _sweep_spec(tmp_path, FAST_SPEC)
    code, _, err = _main(
        capsys, "sweep", str(spec), "--out", str(tmp_path / "o.csv"), "--no-progress"
    )
    assert code == 2 and "WMR_SYM_CACHE" in err and "permission denied" in err
    assert "--scheduler" not in err


# --------------------------------------------------------------------------------------
# runs that stop: say what happened
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("setting", "field", "shown"),
    [("x0=1e12", "initial.x0", "1e+12"), ("phi0_deg=1e6", "initial.phi0_deg", "17453.3 rad")],
)
def test_initial_state_outside_the_bound(capsys, setting, field, shown):
    code, _, err = _main(capsys, "simulate", "paper", "--set", setting)
    assert code == 2 and err.startswith(f"wmr-sym: error: {field} = ")
    assert f"the initial state ({shown}) lies outside sim.bound = 10000" in err
    assert "diverged" not in err


def test_integrator_giving_up_is_not_called_divergence(capsys):
    code, _, err = _main(capsys, "simulate", "paper", "--set", "k_x=1e12")
    assert code == 3
    assert "integrator cvodes gave up at t = " in err and "CV_TOO_MUCH_WORK" in err
    assert "not a divergence" in err and "diverged" not in err
    assert "suspect: gains.k_x = 1e+12 (paper: 8)" in err
    assert err.count("at t =") == 1


def test_non_finite_reference_names_the_field(capsys):
    code, _, err = _main(capsys, "simulate", "paper", "--set", "reference.v_r=1e308")
    assert code == 2 and "is not finite at t = 0 s" in err
    assert "suspect: reference.v_r = 1e+308" in err and "CV_" not in err


def test_validate_false_with_dt_zero_is_one_line_error():
    import wmr_sym

    with pytest.raises(
        wmr_sym.ScenarioError, match=r"^sim\.dt = 0(\.0)?: must be a finite number > 0$"
    ):
        wmr_sym.simulate("paper", validate=False, dt=0)


def test_dt_that_does_not_divide_t_final(capsys):
    code, _, err = _main(capsys, "simulate", "paper", "--set", "dt=0.013")
    assert code == 2 and err.startswith("wmr-sym: error: sim.dt = 0.013: does not divide")
    assert "use e.g. dt = 0.0129955 or 0.0130039" in err
    code, _, _ = _main(capsys, "simulate", "line", "--set", "t_final=1", "--set", "dt=0.02")
    assert code == 0


# --------------------------------------------------------------------------------------
# output paths and sizes
# --------------------------------------------------------------------------------------
def test_json_dash_is_standard_output():
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_sym.app.cli", "simulate", "line", "--set", "t_final=1"]
        + ["--json", "-"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # only the JSON on stdout
    assert doc["settings"]["t_final"] == 1.0 and len(doc["final_state"]) == 5
    assert "final state" in proc.stderr  # the human summary moved to stderr
    assert not (ROOT / "-").exists()


def test_csv_dash_and_both_dashes(capsys):
    code, out, _ = _main(capsys, "simulate", "line", "--set", "t_final=1", "--csv", "-")
    assert code == 0 and out.splitlines()[0].startswith("t,x,y,phi,v,omega")
    assert len(out.splitlines()) == 102
    code, _, err = _main(capsys, "simulate", "line", "--json", "-", "--csv", "-")
    assert code == 2 and "only one output can go to standard output" in err


def test_output_under_a_regular_file_fails_before_running(capsys, tmp_path):
    (tmp_path / "f").write_text("")
    bad = str(tmp_path / "f" / "run.json")
    code, out, err = _main(capsys, "simulate", "paper", "--json", bad)
    assert (
        code == 2
        and err == f"wmr-sym: error: --json {bad}: {tmp_path / 'f'} is a file, not a folder"
    )
    assert out == ""  # nothing ran
    code, out, err = _main(capsys, "paper", "--out", str(tmp_path / "f" / "paper"))
    assert code == 2 and "is a file, not a folder" in err and out == ""
    spec = _sweep_spec(tmp_path, FAST_SPEC)
    code, out, err = _main(capsys, "sweep", str(spec), "--out", str(tmp_path / "f" / "o.csv"))
    assert code == 2 and "is a file, not a folder" in err and out == ""


def test_output_folder_given_as_file(capsys, tmp_path):
    code, _, err = _main(capsys, "simulate", "line", "--csv", str(tmp_path))
    assert code == 2 and err.endswith("is a folder; give a file name")


# --------------------------------------------------------------------------------------
# files handed in
# --------------------------------------------------------------------------------------
def _csv_scenario(tmp_path: Path, text: str | bytes) -> Path:
    data = tmp_path / "path.csv"
    data.write_bytes(text if isinstance(text, bytes) else text.encode())
    toml = tmp_path / "s.toml"
    toml.write_text('[reference]\nkind = "csv"\nfile = "path.csv"\n[sim]\nt_final = 10.0\n')
    return toml


def test_csv_with_byte_order_mark_is_accepted(capsys, tmp_path):
    toml = _csv_scenario(tmp_path, b"\xef\xbb\xbf" + CSV.read_bytes())
    code, out, _ = _main(capsys, "simulate", str(toml))
    assert code == 0 and "converged" in out


def test_toml_with_byte_order_mark_is_accepted(capsys, tmp_path):
    toml = tmp_path / "bom.toml"
    toml.write_bytes(b'\xef\xbb\xbf[reference]\nkind = "line"\nv_r = 1.0\n[sim]\nt_final = 1.0\n')
    code, _, _ = _main(capsys, "simulate", str(toml))
    assert code == 0


def test_csv_samples_too_close_are_refused_with_line_numbers(capsys, tmp_path):
    lines = CSV.read_text().splitlines()
    lines.insert(4, "1.000000001,0.6000001,0.75")  # right after t = 1 (file line 4)
    toml = _csv_scenario(tmp_path, "\n".join(lines) + "\n")
    code, _, err = _main(capsys, "simulate", str(toml))
    assert code == 2 and "malformed CSV: lines 4 and 5 are 1e-09 s apart" in err
    assert "median spacing 0.5 s" in err


# --------------------------------------------------------------------------------------
# help
# --------------------------------------------------------------------------------------
def test_set_help_lists_every_bare_name(capsys):
    from wmr_sym.loop.scenario import bare_names, resolve_name

    names = bare_names()
    for name, section in names.items():
        assert resolve_name(name) == (section, name)
        assert f" {name} " in " " + cli._set_help().replace("(", " ").replace(";", " ") + " ", name
    for name in ("variant", "point", "bound", "integrator", "abstol", "reltol"):
        assert name in names


def test_paper_help_shows_the_out_default(capsys):
    code = cli.main(["paper", "--help"])
    out = capsys.readouterr().out
    assert code == 0 and "(default: out/paper)" in " ".join(out.split())


def test_report_width_follows_the_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")
    assert cli.report_width() == 400
    monkeypatch.delenv("COLUMNS")
    # not a terminal under pytest's capture: 100 columns (the table wraps, issue 17)
    assert cli.report_width() == 100 or os.isatty(sys.__stdout__.fileno())


def test_claims_table_rule_fits_its_lines():
    text = "a  b  why\n" + "-" * 10_000 + "\nx  y  a long reason here\n"
    lines = cli._fit_rule(text).splitlines()
    assert lines[1] == "-" * len("x  y  a long reason here")
