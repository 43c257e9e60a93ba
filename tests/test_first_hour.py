"""Issue 21, "nothing breaks in the first hour": each fault a new user met, fed again.

Self-healing compiled-library cache, numbers of any numeric type, one error family,
safe outputs, guarded work, meaningful tolerances, one rule for out-of-bound starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wmr_sym
from wmr_sym.integrate.compiled import compiler
from wmr_sym.run.sweep import parse_spec, run_sweep

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")

# --------------------------------------------------------------------------------------
# 1. the compiled-library cache heals itself
# --------------------------------------------------------------------------------------
_PROBE = """
import warnings
warnings.simplefilter("always")
import wmr_sym
from wmr_sym.run.sweep import parse_spec, run_sweep
res = wmr_sym.simulate("paper", backend="compiled", t_final=1.0)
print("simulate", *res.final_error())
spec = parse_spec({"base": "paper", "runs": 3, "seed": 1, "overrides": {"t_final": 0.5},
                   "initial": {"x0": {"dist": "normal", "mean": 0, "std": 0.05}}})
print("sweep", run_sweep(spec, None, progress=False).num_rows)
"""


def _probe(cache: Path) -> tuple[list[str], str]:
    env = {**os.environ, "WMR_SYM_CACHE": str(cache)}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]  # the old code died of SIGBUS in dlopen
    return out.stdout.splitlines(), out.stderr


@needs_cc
def test_a_corrupt_cache_entry_is_rebuilt_with_one_warning(tmp_path):
    """One library truncated to a third, the other emptied: simulate and a sweep both run,
    with one warning per entry naming it and the real cause."""
    cache = tmp_path / "cache"
    clean, err = _probe(cache)
    assert "corrupt" not in err
    libs = sorted(cache.glob("*.so"))
    assert len(libs) == 2, libs  # the simulate loop's library and the batch's
    for lib, size in zip(libs, (libs[0].stat().st_size // 3, 0), strict=True):
        with open(lib, "r+b") as fh:
            fh.truncate(size)
    healed, err = _probe(cache)
    assert healed == clean  # the same answers, from rebuilt libraries
    warned = [line for line in err.splitlines() if "CorruptCacheWarning" in line]
    assert len(warned) == 2, err  # one per damaged entry, naming it and the real cause
    assert all("corrupt cache entry" in w and "sha256 does not match" in w for w in warned)
    assert {w.split("corrupt cache entry ")[1].split(":")[0] for w in warned} == set(map(str, libs))
    assert "-fopenmp failed" not in err  # the old false diagnosis
    again, err = _probe(cache)
    assert again == clean and "corrupt" not in err  # healed for good
    loop_lib = next(lib for lib in libs if "batch" not in lib.name)
    loop_lib.write_bytes(b"")  # the CLI: one warning line, then the run
    env = {**os.environ, "WMR_SYM_CACHE": str(cache)}
    argv = ["simulate", "paper", "--backend", "compiled", "--set", "t_final=1"]
    cli = [sys.executable, "-m", "wmr_sym.app.cli", *argv]
    out = subprocess.run(cli, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0 and "final error" in out.stdout, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if "warning: traction:" not in ln]
    assert lines == [
        f"wmr-sym: warning: corrupt cache entry {loop_lib}: its sha256 does not match the one "
        "recorded when it was built (0 bytes); deleted and rebuilt"
    ]


# --------------------------------------------------------------------------------------
# 2. numbers are numbers: numpy scalars accepted, bool refused, everywhere a number is read
# --------------------------------------------------------------------------------------
NUMPY_FOUR = [np.int64(4), np.int32(4), np.float32(4), np.float64(4)]


@pytest.mark.parametrize("four", NUMPY_FOUR, ids=lambda v: type(v).__name__)
def test_numpy_scalars_are_numbers_in_simulate(four):
    """The ordinary ``for k in np.arange(...)`` gain loop: the old code said 'must be a number'."""
    res = wmr_sym.simulate("paper", k_x=four, t_final=four / 8, dt=np.float64(0.05))
    assert res.settings["gains"]["k_x"] == 4 and type(res.settings["gains"]["k_x"]) in (int, float)
    assert res.t[-1] == pytest.approx(0.5)
    json.dumps(res.summary(1e-3))  # settings stay plain data


def test_numpy_scalars_are_numbers_in_sweep_specs():
    spec = parse_spec(
        {
            "base": "paper",
            "runs": np.int64(2),
            "seed": np.int64(3),
            "tol": np.float32(1e-3),
            "gains": {"k_x": {"values": [np.int64(4), np.float64(8)]}},
            "initial": {"x0": {"dist": "normal", "mean": np.float32(0), "std": np.float64(0.1)}},
            "mismatch": {"d": {"linspace": [0, np.float64(0.02), np.int64(3)]}},
        }
    )
    assert (spec.runs, spec.seed, spec.n_runs) == (2, 3, 12)
    assert type(spec.runs) is int and type(spec.tol) is float
    json.dumps(spec.canonical())


@pytest.mark.parametrize(
    "call",
    [
        lambda: wmr_sym.simulate("paper", k_x=True),
        lambda: wmr_sym.simulate("paper", t_final=np.bool_(True)),
        lambda: wmr_sym.simulate("paper", accuracy=True, backend="compiled"),
        lambda: parse_spec({"base": "paper", "runs": True}),
        lambda: parse_spec({"base": "paper", "runs": 2, "gains": {"k_x": False}}),
    ],
)
def test_booleans_are_not_numbers(call):
    with pytest.raises(wmr_sym.Error, match="must be"):
        call()


# --------------------------------------------------------------------------------------
# 3. one error family: what the new user got as raw Python/numpy/casadi exceptions
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_run():
    return wmr_sym.simulate("paper", t_final=0.5)


def _one_line(err: pytest.ExceptionInfo, *names: str) -> str:
    text = str(err.value)
    assert "\n" not in text and all(n in text for n in names), text
    return text


def test_the_family_has_one_base():
    from wmr_sym.run.sweep import SweepSpecError
    from wmr_sym.studies.spec import StudyError

    family = [
        wmr_sym.ScenarioError,
        wmr_sym.RobotError,
        wmr_sym.GeneratedFileError,
        wmr_sym.DivergenceError,
        wmr_sym.InputError,
        wmr_sym.OutputError,
        SweepSpecError,
        StudyError,
    ]
    assert all(issubclass(cls, wmr_sym.Error) for cls in family)
    assert issubclass(wmr_sym.ScenarioError, ValueError)  # old ``except ValueError`` still works


def test_result_methods_name_the_bad_argument(short_run, tmp_path):
    with pytest.raises(wmr_sym.Error) as err:
        short_run.to_json(tmp_path)  # a folder: IsADirectoryError before
    _one_line(err, str(tmp_path), "is a folder")
    missing = tmp_path / "no" / "such" / "run.csv"
    with pytest.raises(wmr_sym.OutputError) as err:
        short_run.to_csv(missing)  # FileNotFoundError before
    _one_line(err, str(missing), "does not exist")
    assert not (tmp_path / "no").exists()
    with pytest.raises(wmr_sym.Error) as err:
        short_run.converged("a")  # numpy's TypeError before
    _one_line(err, "tol", "'a'")
    with pytest.raises(wmr_sym.Error):
        short_run.summary(-1.0)


def test_paper_figures_into_an_existing_file(short_run, tmp_path):
    from wmr_sym.run import plots

    f = tmp_path / "taken.txt"
    f.write_text("mine\n")
    with pytest.raises(wmr_sym.Error) as err:
        plots.paper_figures(short_run, f)  # NotADirectoryError/FileExistsError before
    _one_line(err, str(f), "is a file")
    assert f.read_text() == "mine\n"


P = [2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]


@pytest.mark.parametrize(
    "args, names",
    [
        (([0, 0], [1, 0.2], [0.1, 0.2], P), ["input q", "(2,)", "(3,)"]),
        (([0, 0, 0], [1, 0.2], [0.1, 0.2], P[:5]), ["input p", "(5,)", "(7,)"]),
        (([0, 0, 0], np.eye(2), [0.1, 0.2], P), ["input V", "(2, 2)"]),
        (("abc", [1, 0.2], [0.1, 0.2], P), ["input q", "'abc'", "numbers"]),
        (([0, 0, np.nan], [1, 0.2], [0.1, 0.2], P), ["input q", "nan", "finite"]),
        (([0, 0, 0], [1, 0.2], [0.1, 0.2], P, 5), ["takes 4 inputs"]),
    ],
)
def test_loaded_functions_check_their_inputs(args, names):
    fd = wmr_sym.load_numpy("forward_dynamics")
    with pytest.raises(wmr_sym.Error) as err:  # casadi's page-long RuntimeError before
        fd(*args)
    _one_line(err, *names)
    assert fd(np.zeros((3, 1)), [1, 0.2], [0.1, 0.2], np.array([P])).shape == (2,)


# --------------------------------------------------------------------------------------
# 4. safe outputs: nothing created above an output; atomic files; one sweep per output
# --------------------------------------------------------------------------------------
def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    from wmr_sym.app import cli

    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err.strip()


def test_json_into_a_missing_folder_creates_nothing(capsys, tmp_path):
    target = tmp_path / "nonexistent" / "dir" / "x.json"
    code, _, err = _cli(capsys, "simulate", "paper", "--set", "t_final=0.5", "--json", str(target))
    assert code == 2 and err.count("\n") == 0 and "does not exist" in err, err
    assert not (tmp_path / "nonexistent").exists()  # the old code made the whole tree


def test_outputs_are_written_atomically(short_run, tmp_path, monkeypatch):
    """A write that fails half-way leaves the old file whole and no temporary behind."""
    target = tmp_path / "run.json"
    target.write_text("old\n")

    def broken(self, text, *a, **k):
        Path.write_bytes(self, text[:10].encode())
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", broken)
    with pytest.raises(wmr_sym.OutputError, match="No space left"):
        short_run.to_json(target)
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json"]


SMALL_SWEEP = 'base = "paper"\nruns = 2\nseed = 1\n[overrides]\nt_final = 0.5\n'


def test_a_second_sweep_on_the_same_output_is_refused(capsys, tmp_path):
    """While one sweep holds OUT.lock a second is refused in one line, and the first's
    output is untouched; once it is released the same command runs."""
    from wmr_sym.model.checks import exclusive

    spec = tmp_path / "s.toml"
    spec.write_text(SMALL_SWEEP)
    out = tmp_path / "o.parquet"
    with exclusive(out, "--out", "another sweep"):  # the first sweep, mid-run
        code, _, err = _cli(capsys, "sweep", str(spec), "--out", str(out), "--yes")
        assert code == 2 and err.count("\n") == 0, err
        assert "already writing it" in err and f"{out}.lock" in err
        assert not out.exists() and not Path(f"{out}.parts").exists()
    code, _, err = _cli(capsys, "sweep", str(spec), "--out", str(out))
    assert code == 0 and out.is_file(), err
    assert not Path(f"{out}.lock").exists()  # the lock file goes with the lock


def test_the_lock_is_held_across_processes(tmp_path):
    """flock, not a flag in memory: a lock held by another process refuses this one."""
    from wmr_sym.model.checks import exclusive

    out = tmp_path / "o.parquet"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, pathlib; from wmr_sym.model.checks import exclusive\n"
            f"with exclusive(pathlib.Path({str(out)!r})):\n"
            "    print('held', flush=True); sys.stdin.readline()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(wmr_sym.OutputError, match="already writing it"):
            with exclusive(out):
                pass
    finally:
        holder.communicate("\n", timeout=30)
    with exclusive(out):  # released with the process
        pass


# --------------------------------------------------------------------------------------
# 9. animate: the animation's length apart from the time it took
# --------------------------------------------------------------------------------------
def test_animate_reports_its_length_and_its_wall_time(capsys, tmp_path):
    out = tmp_path / "r.gif"
    code, text, err = _cli(
        capsys, "animate", "line", "--set", "t_final=2", "--out", str(out), "--frames", "8",
        "--fps", "4",
    )  # fmt: skip
    assert code == 0 and out.is_file(), err
    assert "8 frames at 4 fps = 2.0 s of animation" in text
    assert "t = 0..2 s of the run" in text and "s of wall time" in text


# --------------------------------------------------------------------------------------
# 5. guarded work: the estimate first, enormous work refused unless --yes
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "body",
    [
        "runs = 1000000000\n",  # 1e9 runs
        "runs = 1\n[initial]\nx0 = {linspace = [0, 1, 100000]}\ny0 = {linspace = [0, 1, 1000000]}\n",
    ],
    ids=["1e9-runs", "1e11-grid"],
)
def test_enormous_sweeps_are_refused_without_yes(capsys, tmp_path, body):
    spec = tmp_path / "big.toml"
    spec.write_text('base = "paper"\nseed = 1\n' + body)
    out = tmp_path / "big.parquet"
    code, _, err = _cli(capsys, "sweep", str(spec), "--out", str(out), "--no-progress")
    assert code == 2 and err.count("\n") == 0, err  # the old code started, silently
    assert "runs, about" in err and "pass --yes" in err
    assert not out.exists() and not Path(f"{out}.parts").exists()


def test_the_estimate_is_printed_and_yes_lifts_the_guard(capsys, tmp_path):
    from wmr_sym.run.sweep import MAX_RUNS, estimate, guard, plan

    spec = tmp_path / "s.toml"
    spec.write_text(SMALL_SWEEP)
    code, _, err = _cli(capsys, "sweep", str(spec), "--out", str(tmp_path / "o.csv"))
    assert code == 0
    assert "sweep: 2 runs x " in err and "steps =" in err and "about" in err
    big = estimate(plan(parse_spec({"base": "paper", "runs": MAX_RUNS + 1})))
    assert big.runs == MAX_RUNS + 1 and big.run_steps > 125 * big.runs  # 20 s at <= 160 ms
    with pytest.raises(wmr_sym.SweepSpecError, match="pass --yes"):
        guard(big, yes=False)
    guard(big, yes=True)  # let through
    long = {"t_final": 1e7, "dt": 100.0}  # 6.25e7 steps per run at 160 ms
    hour = estimate(plan(parse_spec({"base": "paper", "runs": 100, "overrides": long})))
    with pytest.raises(wmr_sym.SweepSpecError, match="h\\) on"):  # 100 runs, hours of steps
        guard(hour, yes=False)


# --------------------------------------------------------------------------------------
# 6. meaningful tolerances
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, name",
    [
        ({"reltol": 1, "abstol": 1}, "sim.abstol = 1"),
        ({"reltol": 1e-2}, "sim.reltol = 0.01"),
        ({"accuracy": 1e-2, "backend": "compiled"}, "accuracy = 0.01"),
    ],
)
def test_tolerances_above_1e_3_are_refused(kw, name):
    with pytest.raises(wmr_sym.ScenarioError) as err:  # centimetre errors without a word before
        wmr_sym.simulate("paper", t_final=0.5, **kw)
    _one_line(err, name, "at most 0.001", "validate=False")


def test_validate_false_lets_loose_tolerances_through():
    res = wmr_sym.simulate("paper", t_final=0.5, reltol=1, abstol=1, validate=False)
    assert res.settings["integrator"]["reltol"] == res.settings["integrator"]["abstol"] == 1.0
    assert res.settings["integrator"]["nsteps"] < 100  # it did run that loosely


def test_a_sweep_refuses_a_loose_accuracy():
    with pytest.raises(wmr_sym.SweepSpecError, match="accuracy: 0.01 must be at most 0.001"):
        parse_spec({"base": "paper", "runs": 1, "accuracy": 1e-2})


# --------------------------------------------------------------------------------------
# 7. one rule for out-of-bound starts: simulate and sweep both refuse them, naming them
# --------------------------------------------------------------------------------------
def test_simulate_refuses_a_start_outside_the_bound():
    with pytest.raises(wmr_sym.ScenarioError) as err:
        wmr_sym.simulate("paper", x0=7, bound=5)
    _one_line(err, "initial.x0 = 7", "sim.bound = 5")


@pytest.mark.parametrize(
    "initial, names",
    [
        ({"x0": {"values": [0.0, 1.0, 7.0]}}, ["initial.x0", "grid value 7", "sim.bound = 5"]),
        ({"v0": {"linspace": [-6.0, 0.0, 4]}}, ["initial.v0", "grid value -6"]),
        ({"y0": {"dist": "uniform", "low": 4.0, "high": 6.0}}, ["initial.y0: run ", "outside"]),
    ],
)
def test_a_sweep_refuses_starts_outside_the_bound(initial, names):
    """The old code recorded each as diverged with error_estimate = inf and accurate = true."""
    spec = parse_spec(
        {
            "base": "paper",
            "runs": 4,
            "seed": 2,
            "overrides": {"t_final": 0.5, "bound": 5.0},
            "initial": initial,
        }
    )
    with pytest.raises(wmr_sym.SweepSpecError) as err:
        run_sweep(spec, None, progress=False)
    _one_line(err, *names)


# --------------------------------------------------------------------------------------
# 8. outputs checked before the work: each refusal comes at once, with nothing written
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, names",
    [
        (["paper", "--out", "{file}"], ["--out", "is a file"]),
        (["study", "roa", "--small", "--out", "{file}"], ["--out", "is a file"]),
        (["sweep", "{spec}", "--out", "{tmp}/no/x.parquet"], ["does not exist"]),
        (["sweep", "{spec}", "--out", "{tmp}/x.txt"], ["unknown extension"]),
        (["animate", "line", "--out", "{tmp}/no/x.gif"], ["does not exist"]),
        (["simulate", "paper", "--csv", "{tmp}"], ["--csv", "is a folder"]),
    ],
)
def test_outputs_are_checked_before_the_work(capsys, tmp_path, argv, names):
    import time

    (tmp_path / "taken").write_text("mine\n")
    (tmp_path / "s.toml").write_text(SMALL_SWEEP)
    fill = {"file": tmp_path / "taken", "spec": tmp_path / "s.toml", "tmp": tmp_path}
    t0 = time.perf_counter()
    code, out, err = _cli(capsys, *(a.format(**fill) for a in argv))
    assert code == 2 and err.count("\n") == 0 and err.startswith("wmr-sym: error: "), err
    assert all(n in err for n in names), err
    assert time.perf_counter() - t0 < 5  # refused before any derivation, run or draw
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml", "taken"]


@pytest.mark.parametrize(
    "call, names",
    [
        (lambda: run_sweep(3, None, progress=False), ["spec = 3"]),
        (lambda: run_sweep("sweep_paper_mc", None, scheduler="foo"), ["--scheduler foo"]),
        (lambda: parse_spec([]), ["spec", "list"]),
        (lambda: wmr_sym.simulate("paper", validate="yes"), ["validate = 'yes'"]),
        (lambda: wmr_sym.load("nosuch"), ["'nosuch'", "available"]),
    ],
)
def test_more_api_arguments_are_named(call, names, tmp_path):
    with pytest.raises(wmr_sym.Error) as err:  # TypeError, ValueError, AttributeError, KeyError
        call()
    _one_line(err, *names)


def test_figures_of_something_else_than_a_result(tmp_path):
    from wmr_sym.run import plots

    with pytest.raises(wmr_sym.Error) as err:
        plots.paper_figures(3, tmp_path / "figs")  # AttributeError before
    _one_line(err, "res = int", "SimResult")


def test_a_second_study_in_the_same_folder_is_refused(capsys, tmp_path):
    from wmr_sym.model.checks import exclusive

    with exclusive(tmp_path / "roa.parquet", "--out", "another study"):
        code, _, err = _cli(capsys, "study", "roa", "--small", "--out", str(tmp_path))
    assert code == 2 and err.count("\n") == 0, err
    assert "another study is already writing it" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing of the second study
