"""The wmr-sym command line: subprocess runs of the console script, and main() in process."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wmr_sym.app import cli

ROOT = Path(__file__).resolve().parent.parent


def _command() -> list[str]:
    script = shutil.which("wmr-sym", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-m", "wmr_sym.app.cli"]


def run(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*_command(), *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=timeout,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("wmr-sym: error: "), lines[0]
    return lines[0]


# --------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------
def test_simulate_paper_json_and_csv(tmp_path):
    out, traj = tmp_path / "paper.json", tmp_path / "paper.csv"
    proc = run("simulate", "paper", "--point", "axle", "--json", str(out), "--csv", str(traj))
    assert proc.returncode == 0, proc.stderr
    assert "converged" in proc.stdout
    doc = json.loads(out.read_text())
    assert set(doc) >= {"final_state", "final_error", "rms_error", "peak_torque", "settings"}
    assert len(doc["final_state"]) == 5 and len(doc["final_error"]) == 3
    assert len(doc["rms_error"]) == 3 and len(doc["peak_torque"]) == 2
    assert max(abs(e) for e in doc["final_error"]) < 1e-6 and doc["converged"] is True
    s = doc["settings"]
    assert s["variant"] == "kanayama" and s["point"] == "axle" and s["t_final"] == 20.0
    assert s["integrator"]["plugin"] == "cvodes" and s["integrator"]["reltol"] == 1e-10
    header = traj.read_text().splitlines()[0].split(",")
    assert header[:6] == ["t", "x", "y", "phi", "v", "omega"] and "tau_r" in header
    assert len(traj.read_text().splitlines()) == 2002


def test_simulate_set_and_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[reference]\nkind = "line"\nv_r = 0.8\n[sim]\nt_final = 4.0\n')
    out = tmp_path / "o.json"
    proc = run(
        "simulate",
        str(path),
        "--set",
        "k_x=5",
        "--set",
        "plant.m_c=2.5",
        "--variant",
        "composite",
        "--json",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    s = json.loads(out.read_text())["settings"]
    assert s["gains"]["k_x"] == 5.0 and s["plant"]["m_c"] == 2.5 and s["params"]["m_c"] == 2.3
    assert s["variant"] == "composite" and s["t_final"] == 4.0 and s["scenario"] == "mine"


BAD_RUNS = [
    (("simulate", "paper", "--set", "k_x"), 2, "expected NAME=VALUE"),
    (("simulate", "paper", "--set", "m_c=-1"), 2, "params.m_c = -1.0: a mass must be > 0"),
    (("simulate", "paper", "--set", "k_x=abc"), 2, "k_x"),
    (("simulate", "paper", "--set", "wheels=3"), 2, "unknown name"),
    (("simulate", "nosuch"), 2, "unknown scenario 'nosuch'"),
    (("simulate", "paper", "--variant", "best"), 2, "invalid choice"),
    (("simulate",), 2, "SCENARIO"),
    (("frobnicate",), 2, "invalid choice"),
    (("simulate", "paper", "--set", "bound=2.5"), 3, "diverged at t = "),
]


@pytest.mark.parametrize("args,code,text", BAD_RUNS, ids=[" ".join(a[0]) for a in BAD_RUNS])
def test_user_mistakes_give_one_line(args, code, text):
    proc = run(*args)
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    line = _one_error_line(proc)
    assert text in line, line


def test_malformed_scenario_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[params\nm_c = 1\n")
    proc = run("simulate", str(bad))
    assert proc.returncode == 2
    assert "malformed TOML" in _one_error_line(proc)
    bad.write_text('[reference]\nkind = "unicycle"\nv_r = 1\nomega_r = 0\n[gains]\nk_x = -8\n')
    proc = run("simulate", str(bad))
    assert proc.returncode == 2
    assert "gains.k_x = -8.0" in _one_error_line(proc)


# --------------------------------------------------------------------------------------
# main() in process: the same contract, quicker
# --------------------------------------------------------------------------------------
def test_main_in_process(capsys, tmp_path):
    assert (
        cli.main(["simulate", "line", "--set", "t_final=2", "--json", str(tmp_path / "l.json")])
        == 0
    )
    assert json.loads((tmp_path / "l.json").read_text())["settings"]["t_final"] == 2.0
    capsys.readouterr()
    assert cli.main(["simulate", "paper", "--set", "t_final=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["wmr-sym: error: sim.t_final = -1.0: the duration must be > 0"]
    (tmp_path / "file").write_text("")
    assert (
        cli.main(["simulate", "line", "--set", "t_final=1", "--json", str(tmp_path / "file" / "x")])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wmr-sym: error: --json ")
    assert err[0].endswith("file is a file, not a folder")
    assert cli.main(["--help"]) == 0


def test_subcommand_registry(capsys):
    assert {"paper", "simulate", "verify"} <= set(cli.SUBCOMMANDS)

    @cli.subcommand("hello")
    def _hello(sub):
        p = sub.add_parser("hello")
        cli.add_scenario_arguments(p)
        p.set_defaults(func=lambda args: print(cli.scenario_from_args(args).gains["k_x"]) or 0)

    try:
        assert cli.main(["hello", "paper", "--set", "k_x=7"]) == 0
        assert capsys.readouterr().out.strip() == "7.0"
    finally:
        del cli.SUBCOMMANDS["hello"]


def test_cli_simulate_does_not_import_sympy():
    code = (
        "import sys\nfrom wmr_sym.app.cli import main\n"
        "assert main(['simulate', 'paper', '--set', 't_final=1']) == 0\n"
        "print('sympy' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False"


def test_derive_and_verify_parse_without_the_simulator():
    """``wmr-sym derive`` / ``verify`` build only their own parser: no scenario, simulator or
    sweep module is imported before derive runs (they cost 0.04-0.07 s of every derive)."""
    code = (
        "import sys\nfrom wmr_sym.app.cli import main\n"
        "codes = [main([c, '--help']) for c in ('derive', 'verify')]\n"
        "loaded = sorted(m for m in sys.modules if m.startswith(('wmr_sym.loop', 'wmr_sym.run')))\n"
        "print(codes, loaded)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "usage: wmr-sym derive" in proc.stdout and "usage: wmr-sym verify" in proc.stdout
    assert proc.stdout.strip().splitlines()[-1] == "[0, 0] []"


def test_one_commands_parser_is_the_whole_parsers():
    """Each subcommand parses and documents its flags alike whether its parser is built alone
    (what a command line builds) or among all of them (``--help``)."""
    whole = cli.build_parser()
    [subs] = [a for a in whole._actions if isinstance(a, cli.argparse._SubParsersAction)]
    for name, full in subs.choices.items():
        [alone] = [
            a.choices[name]
            for a in cli.build_parser(name)._actions
            if isinstance(a, cli.argparse._SubParsersAction)
        ]
        assert alone.format_help() == full.format_help(), name


def test_exit_codes_of_user_mistakes():
    """A user's mistake maps to its exit code by class, looked up in the modules imported."""
    from wmr_sym.loop.scenario import ScenarioError
    from wmr_sym.run.sim import DivergenceError

    assert cli.exit_code(cli.UsageError("x")) == 2
    assert cli.exit_code(ScenarioError("x")) == 2
    assert cli.exit_code(DivergenceError("x")) == 3
    assert cli.exit_code(ValueError("x")) is None
    assert cli.exit_code(KeyError("x")) is None


def test_entry_ends_with_mains_code_and_every_line_flushed():
    """The console script ends the process at once (no interpreter teardown): what the command
    printed, to a pipe (fully buffered), still arrives, and the exit status is main's."""
    run = [sys.executable, "-m", "wmr_sym.app.cli"]
    ok = subprocess.run([*run, "--help"], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.rstrip().splitlines()[0].startswith("usage: wmr-sym")
    assert ok.stdout.endswith("\n") and len(ok.stdout.splitlines()) > 10
    bad = subprocess.run(
        [*run, "simulate", "paper", "--set", "t_final=-1"], capture_output=True, text=True
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("wmr-sym: ")
    assert "t_final" in bad.stderr


# --------------------------------------------------------------------------------------
# paper, verify
# --------------------------------------------------------------------------------------
# `wmr-sym paper --out DIR`'s figures, summary and output: tests/test_readme.py
# (test_paper_writes_figures_and_summary), on the run of the paper tutorial's block, so that
# the suite runs Section V once.


@pytest.mark.slow
def test_verify_json():
    proc = run("verify", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert isinstance(doc["claims"], list) and doc["claims"]
    for claim in doc["claims"]:
        assert {"id", "statement", "derived", "status", "condition", "note"} <= set(claim)
