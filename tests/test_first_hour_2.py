"""Issue 28, point 2, "the rest of the first hour": each fault a new user met, fed again.

Each gives one line on stderr (or one ``wmr_sym.Error`` line) and the right exit code, no
traceback, no raw library exception, and nothing the user made is overwritten.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import wmr_sym
from wmr_sym.integrate.compiled import compiler

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "tests" / "data" / "urdf" / "burger.urdf"
P = [2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]
needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")
WMR = [sys.executable, "-m", "wmr_sym.app.cli"]


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    from wmr_sym.app import cli

    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err.strip()


def _robot_file(tmp_path: Path, mass: float = 1.0) -> Path:
    """A small robot file (platform mass ``mass``), as a user writes one."""
    path = tmp_path / "bot.toml"
    path.write_text(
        f'name = "bot"\n[platform]\nmass = {mass!r}\ninertia = 0.02\naxle_ahead = 0.01\n'
        "[wheels]\nradius = 0.033\nhalf_track = 0.08\nmass = 0.1\ninertia_diameter = 1e-5\n"
    )
    return path


# --------------------------------------------------------------------------------------
# 1. derive --out: every unwritable place refused before any derivation
# --------------------------------------------------------------------------------------
def _unwritable(tmp_path: Path, kind: str) -> tuple[Path, str]:
    taken = tmp_path / "taken.txt"
    taken.write_text("mine\n")
    if kind == "proc":
        return Path("/proc/nope"), "cannot write in /proc"
    if kind == "sysfs":  # read-only even to root
        return Path("/sys/nope"), "cannot write in /sys"
    if kind == "file":
        return taken, "exists and is not a folder"
    if kind == "under-a-file":
        return taken / "sub", f"{taken} is a file, not a folder"
    if kind == "missing-parent":
        return tmp_path / "no" / "such" / "dir", "does not exist"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return ro / "out", f"cannot write in {ro}"


KINDS = ["proc", "sysfs", "file", "under-a-file", "missing-parent", "read-only"]


@pytest.mark.parametrize("kind", KINDS)
def test_derive_out_is_checked_before_any_work(capsys, tmp_path, monkeypatch, kind):
    if kind == "read-only" and os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder")
    system = {"proc": Path("/proc"), "sysfs": Path("/sys")}.get(kind)
    if system is not None and not system.is_dir():
        pytest.skip(f"no {system}")
    from wmr_sym.app.tools import derive_module

    main = derive_module("pipeline.main")

    def no_work(*a, **k):
        raise AssertionError("derived before checking --out")

    monkeypatch.setattr(main, "cached_robot_tree", no_work)
    monkeypatch.setattr(main, "build_tree", no_work)
    out, why = _unwritable(tmp_path, kind)
    robot = _robot_file(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = _cli(capsys, "derive", "--robot", robot, "--out", out)
    assert code == 2 and err.count("\n") == 0, err  # a 30-line FileNotFoundError before
    assert err.startswith(f"wmr-sym derive: --out {out}: ") and why in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing made
    assert (tmp_path / "taken.txt").read_text() == "mine\n"
    code = main.main(["--robot", str(robot), "--out", str(out)])  # python -m derive
    assert code == 2 and why in capsys.readouterr().err


def test_python_m_derive_refuses_proc_in_one_line(tmp_path):
    if not Path("/proc").is_dir():
        pytest.skip("no /proc")
    robot = _robot_file(tmp_path)
    cmd = [sys.executable, "-m", "derive", "--robot", str(robot), "--out", "/proc/nope"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2, out.stderr
    assert out.stderr.splitlines() == [
        "python -m derive: --out /proc/nope: cannot write in /proc (No such file or directory)"
    ]


# --------------------------------------------------------------------------------------
# 2 and 4. Ctrl-C: exit 130, one line, workers quiet, NMPC and CVODES included
# --------------------------------------------------------------------------------------
def _children(pid: int) -> set[int]:
    """The processes ``pid`` started (Linux)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    """A process that still runs (an exited one not yet reaped, a zombie, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _interrupt(argv: list[str], ready, env=None, timeout: float = 240) -> tuple[int, str, float]:
    """Run ``argv`` in its own process group, wait until ``ready(pid)``, send SIGINT to the
    whole group (what Ctrl-C does); (exit code, stderr, seconds from SIGINT to exit). Its
    standard output must hold no word of the interrupt (CasADi's console messages)."""
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, **(env or {})}, start_new_session=True,
    )  # fmt: skip
    t_end = time.monotonic() + timeout
    try:
        while not ready(proc.pid):
            assert proc.poll() is None, f"finished before the interrupt: {proc.stderr.read()}"
            assert time.monotonic() < t_end, "never ready"
            time.sleep(0.05)
        workers = _children(proc.pid)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        waited = time.monotonic() - t0
        assert "Interrupt" not in out and "CasADi" not in out, out
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    time.sleep(0.2)
    assert not [w for w in workers if _alive(w)], "a worker outlived Ctrl-C"
    return proc.returncode, err, waited


def _with_workers(pid: int) -> bool:
    """Ready once the command has forked its workers, and then 0.3 s more."""
    kids = _children(pid)
    if kids and not hasattr(_with_workers, "seen"):
        _with_workers.seen = time.monotonic()  # type: ignore[attr-defined]
    seen = getattr(_with_workers, "seen", None)
    if seen is not None and time.monotonic() - seen > 0.3:
        del _with_workers.seen  # type: ignore[attr-defined]
        return True
    return False


pytestmark_linux = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="Linux /proc")


@pytestmark_linux
@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["derive", "--no-cache", "--jobs", "2", "--out", "{out}"],
        ["verify", "--no-cache", "--jobs", "2"],
        ["study", "torque", "--small", "--out", "{out}/study"],
    ],
    ids=["derive", "verify", "study"],
)
def test_ctrl_c_with_forked_workers_is_one_line(tmp_path, argv):
    """The old code: exit 130 plus a traceback from each ForkProcess waiting for a task (a
    study's spawned workers: one from each that was importing)."""
    out = tmp_path / "gen"
    out.mkdir()
    cmd = [*WMR, *(a.format(out=out) for a in argv)]
    code, err, _ = _interrupt(cmd, _with_workers)
    assert code == 130, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("study torque: 87 runs x")]
    assert lines == ["wmr-sym: interrupted"], err  # no worker's traceback


@pytestmark_linux
@pytest.mark.slow
@pytest.mark.parametrize(
    "argv, cpu",
    [
        (["simulate", "paper", "--variant", "nmpc", "--set", "t_final=200"], 3.0),
        (["simulate", "figure8", "--set", "t_final=100000", "--set", "dt=10"], 2.0),
        (["paper", "--out", "{out}"], 2.5),
    ],
    ids=["nmpc", "cvodes", "paper"],
)
def test_ctrl_c_during_casadi_calls_exits_130(tmp_path, argv, cpu):
    """IPOPT swallowed Ctrl-C (one 'failed' solve, exit 0); CVODES made of it an integrator
    failure (exit 3, 'rhs failed: KeyboardInterrupt'). Now: exit 130, one line, no CasADi
    message, within seconds."""
    cmd = [*WMR, *(a.format(out=tmp_path / "paper") for a in argv)]
    code, err, waited = _interrupt(cmd, lambda pid: _cpu_s(pid) >= cpu)
    assert code == 130, err
    assert err.splitlines() == ["wmr-sym: interrupted"], err  # no KeyboardInterruptException
    assert waited < 10  # stopped, not run to its end (each run is ~30 s of CPU)


def test_deferred_interrupt_keeps_ipopt_from_swallowing_it():
    """The mechanism, in process: a SIGINT during an IPOPT solve. Bare, IPOPT swallows it
    (a failed solve, no KeyboardInterrupt); held back, the solve succeeds and the
    interrupt is raised once it has returned."""
    import casadi as ca

    from wmr_sym.model.interrupt import deferred_interrupt

    x = ca.SX.sym("x", 400)
    f = ca.sumsqr(100 * (x[1:] - x[:-1] ** 2)) + ca.sumsqr(1 - x[:-1])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    solver = ca.nlpsol("rosen", "ipopt", {"x": x, "f": f}, opts)
    x0 = np.full(400, -1.2)

    def solve_interrupted(held: bool) -> tuple[str, bool]:
        t0 = time.perf_counter()
        solver(x0=x0)
        took = time.perf_counter() - t0  # how long a solve takes here
        timer = threading.Timer(took / 4, os.kill, (os.getpid(), signal.SIGINT))
        raised = False
        timer.start()
        try:
            if held:
                with deferred_interrupt():
                    solver(x0=x0)
            else:
                solver(x0=x0)
            time.sleep(0.05)  # a late signal lands here, not in the next case
        except KeyboardInterrupt:
            raised = True
        finally:
            timer.join()
        return str(solver.stats()["return_status"]), raised

    status, raised = solve_interrupted(held=True)
    assert raised and status == "Solve_Succeeded"
    status, raised = solve_interrupted(held=False)
    if not raised:  # the signal landed inside IPOPT: swallowed, as the old code was
        assert status != "Solve_Succeeded"


def test_a_broken_pipe_is_quiet():
    """``wmr-sym simulate paper | head -1``: a BrokenPipeError traceback before."""
    cmd = " ".join([*WMR, "simulate", "paper", "--set", "t_final=1"]) + " | head -c 10"
    out = subprocess.run(
        ["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True, cwd=ROOT
    )
    # nothing on stderr but the run's own one-line warnings (the paper's traction ratio)
    others = [ln for ln in out.stderr.splitlines() if not ln.startswith("wmr-sym: warning: ")]
    assert out.stdout == "scenario p" and others == [], out.stderr
    assert out.returncode in (0, 141)  # the reader may leave before or after the write


def test_interruptible_hides_what_casadi_says_of_the_interrupt_only(capsys):
    from wmr_sym.model.interrupt import interruptible

    with pytest.raises(KeyboardInterrupt):
        with interruptible():
            sys.stderr.write("rhs failed: KeyboardInterrupt\n")
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # raised at once, not after the second
    with interruptible():
        sys.stderr.write("a real warning\n")
    assert capsys.readouterr().err == "a real warning\n"


def test_deferred_interrupt_turns_a_library_error_into_the_interrupt():
    from wmr_sym.model.interrupt import deferred_interrupt

    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)  # the handler has run: recorded, not raised
            raise RuntimeError("rhs failed: KeyboardInterrupt")  # what CVODES makes of it
    with pytest.raises(ValueError):  # no interrupt: the error is the error
        with deferred_interrupt():
            raise ValueError("a real error")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


# --------------------------------------------------------------------------------------
# 3. sweep --resume with a damaged chunk
# --------------------------------------------------------------------------------------
SWEEP = (
    'base = "paper"\nruns = 40\nseed = 3\nchunk = 8\n[overrides]\nt_final = 0.5\n'
    '[initial]\nx0 = {dist = "normal", mean = 0.0, std = 0.1}\n'
)


@needs_cc
@pytest.mark.parametrize("damage", ["truncated", "empty", "short"])
def test_resume_reruns_a_damaged_chunk_only(tmp_path, monkeypatch, damage):
    """The old code ran every other chunk, then died of pyarrow's 'Not an Arrow file'."""
    from wmr_sym.run import sweep

    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP)
    whole, part = tmp_path / "whole.parquet", tmp_path / "part.parquet"
    sweep.run_sweep(spec, whole, progress=False)
    real, calls = sweep.compute_chunk, []

    def stop_after_three(pl, lo, hi, n_threads=None):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(lo)
        return real(pl, lo, hi, n_threads)

    monkeypatch.setattr(sweep, "compute_chunk", stop_after_three)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, part, progress=False)
    parts = tmp_path / "part.parquet.parts"
    chunk = parts / "chunk-000000000000008.arrow"
    kept = {p.name: p.read_bytes() for p in parts.glob("chunk-*") if p != chunk}
    if damage == "short":  # a readable file of the wrong chunk: 16 runs where 8 belong
        import pyarrow as pa

        table = pa.ipc.open_file(pa.BufferReader(chunk.read_bytes())).read_all()
        table = pa.concat_tables([table, table])
        with pa.OSFile(str(chunk), "wb") as sink, pa.ipc.new_file(sink, table.schema) as w:
            w.write_table(table)
    else:
        with open(chunk, "r+b") as fh:
            fh.truncate(0 if damage == "empty" else chunk.stat().st_size // 2)
    calls.clear()
    monkeypatch.setattr(
        sweep, "compute_chunk", lambda *a, **k: (calls.append(a[1]), real(*a, **k))[1]
    )
    with pytest.warns(sweep.DamagedChunkWarning) as caught:
        sweep.run_sweep(spec, part, progress=False, resume=True)
    assert calls == [8, 24, 32]  # the damaged chunk and the two never run; 0 and 16 kept
    assert len(caught) == 1
    text = str(caught[0].message)
    assert str(chunk) in text and "runs 8..15" in text and "\n" not in text, text
    assert part.read_bytes() == whole.read_bytes()  # nothing lost, nothing wrong
    assert set(kept) == {"chunk-000000000000000.arrow", "chunk-000000000000016.arrow"}


@needs_cc
def test_resume_names_the_damaged_chunk_in_one_cli_line(tmp_path, monkeypatch):
    from wmr_sym.run import sweep

    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP)
    real, calls = sweep.compute_chunk, []

    def stop_after_two(pl, lo, hi, n_threads=None):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(lo)
        return real(pl, lo, hi, n_threads)

    monkeypatch.setattr(sweep, "compute_chunk", stop_after_two)
    out = tmp_path / "o.csv"
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, out, progress=False)
    chunk = tmp_path / "o.csv.parts" / "chunk-000000000000000.arrow"
    chunk.write_bytes(chunk.read_bytes()[:300])
    cmd = [*WMR, "sweep", str(spec), "--out", str(out), "--resume", "--no-progress"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if not ln.startswith("sweep: 40 runs x")]
    # one line naming the chunk and pyarrow's cause (its first sentence only: the wording
    # after it changed between pyarrow 26 and 27)
    assert len(lines) == 1, res.stderr
    assert re.fullmatch(
        rf"wmr-sym: warning: --resume: {re.escape(str(chunk))} is damaged \(unreadable: "
        r"[^.()]+\); deleted, its runs 0\.\.7 are computed again",
        lines[0],
    ), res.stderr
    assert "40 runs" in res.stdout and out.is_file()
    assert not (tmp_path / "o.csv.parts").exists()


# --------------------------------------------------------------------------------------
# 5. verify --claim-timeout: out-of-range refused up front, inf = no limit
# --------------------------------------------------------------------------------------
@pytest.fixture
def report_rows(monkeypatch):
    """verify's report, replaced by a recorder of the time limit it is given."""
    from wmr_sym.app.tools import derive_module

    verify = derive_module("pipeline.verify")
    seen: list = []
    monkeypatch.setattr(verify, "report_rows", lambda *a, **k: (seen.append(a[4]), [])[1])
    return seen


@pytest.mark.parametrize("value", ["1e12", "1e300", "-1", "nan", "1000001"])
def test_out_of_range_claim_timeouts_are_refused(capsys, report_rows, value):
    code, _, err = _cli(capsys, "verify", "--claim-timeout", value)
    assert code == 2 and err.count("\n") == 0, err  # 58 claims undecided, exit 0, before
    assert err.startswith(f"wmr-sym: error: --claim-timeout {float(value):g}: ")
    assert "at most 1e+06" in err and "inf: no limit" in err
    assert report_rows == []  # refused before any claim


@pytest.mark.parametrize("value, limit", [("inf", None), ("0", None), ("20", 20.0), ("1e6", 1e6)])
def test_claim_timeout_inf_means_no_limit(capsys, report_rows, value, limit):
    code, _, err = _cli(capsys, "verify", "--claim-timeout", value, "--quiet")
    assert code == 0, err
    assert report_rows == [limit]


def test_the_help_says_what_the_timeout_accepts(capsys):
    code, out, _ = _cli(capsys, "verify", "--help")
    assert code == 0
    text = " ".join(out.split())
    assert "0 or inf: none" in text and "at most 1e+06 s" in text


def test_time_limit_of_inf_is_no_limit():
    from derive.process.timelimit import time_limit

    with time_limit(math.inf):  # OverflowError in setitimer before
        time.sleep(0.01)
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


# --------------------------------------------------------------------------------------
# 6. an output that is one of the inputs is refused
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("how", ["same", "dot-slash", "absolute", "symlink", "hardlink"])
def test_robot_import_refuses_to_overwrite_its_urdf(capsys, tmp_path, monkeypatch, how):
    monkeypatch.chdir(tmp_path)
    urdf = tmp_path / "x.urdf"
    shutil.copy(URDF, urdf)
    original = urdf.read_bytes()
    out = {"same": "x.urdf", "dot-slash": "./x.urdf", "absolute": str(urdf)}.get(how)
    if how == "symlink":
        (tmp_path / "link.urdf").symlink_to(urdf)
        out = "link.urdf"
    elif how == "hardlink":
        os.link(urdf, tmp_path / "hard.urdf")
        out = "hard.urdf"
    code, _, err = _cli(capsys, "robot", "import", "x.urdf", "--out", out)
    assert code == 2 and err.count("\n") == 0, err  # the URDF became TOML before
    assert f"--out {out}: is the URDF x.urdf, an input of this command" in err
    assert urdf.read_bytes() == original
    code, _, err = _cli(capsys, "robot", "import", "x.urdf", "--out", "x.toml")
    assert code == 0 and (tmp_path / "x.toml").is_file(), err  # another name is fine


@pytest.mark.parametrize(
    "argv, name",
    [
        (["simulate", "{sc}", "--json", "{sc}"], "the scenario file"),
        (["simulate", "{csv_sc}", "--csv", "{csv}"], "the reference's CSV file"),
        (["simulate", "line", "--robot", "{robot}", "--json", "{robot}"], "the --robot file"),
        (["sweep", "{spec}", "--out", "{spec}"], "the sweep spec"),
    ],
    ids=["scenario", "csv-reference", "robot", "sweep-spec"],
)
def test_other_commands_refuse_an_input_as_output(capsys, tmp_path, argv, name):
    scenarios = Path(wmr_sym.__file__).parent / "scenarios"
    shutil.copy(scenarios / "line.toml", tmp_path / "my.toml")
    shutil.copy(scenarios / "csv_path.toml", tmp_path / "csv_path.toml")
    shutil.copy(scenarios / "csv_path.csv", tmp_path / "csv_path.csv")
    (tmp_path / "spec.csv").write_text(SWEEP)  # a TOML spec with the output's extension
    files = {
        "sc": tmp_path / "my.toml",
        "csv_sc": tmp_path / "csv_path.toml",
        "csv": tmp_path / "csv_path.csv",
        "robot": _robot_file(tmp_path),
        "spec": tmp_path / "spec.csv",
    }
    before = {p: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = _cli(capsys, *(a.format(**files) for a in argv))
    assert code == 2 and err.count("\n") == 0, err
    assert f"is {name}" in err and "an input of this command" in err, err
    assert {p: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_not_an_input_compares_files_not_names(tmp_path):
    from wmr_sym.model.checks import OutputError, not_an_input

    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("1")
    b.write_text("1")  # same content, another file: fine
    not_an_input(b, [("the input", a)])
    not_an_input(tmp_path / "new.txt", [("the input", a)])  # not there yet: fine
    not_an_input("-", [("the input", a)])  # standard output
    with pytest.raises(OutputError, match="is the input"):
        not_an_input(tmp_path / "." / "a.txt", [("the input", a)])


# --------------------------------------------------------------------------------------
# 7. the functions a user imports check p as the simulator does
# --------------------------------------------------------------------------------------
def _bad_values():
    """(index, name, a value its rule refuses) for each paper parameter, from the manifest."""
    out = []
    from wmr_sym.model.loader import parameter_info

    for i, q in enumerate(parameter_info()):
        out.append((i, q["name"], 0.0 if q["check"] == ">0" else -0.01))
        out.append((i, q["name"], -abs(q["default"])))
    return out


@pytest.mark.parametrize("i, name, value", _bad_values())
def test_loaded_functions_refuse_what_the_simulator_refuses(i, name, value):
    """The old load_numpy gave numbers for a negative mass and [inf, -inf] for r = 0."""
    p = list(P)
    p[i] = value
    with pytest.raises(wmr_sym.ScenarioError):  # the simulator's verdict ...
        wmr_sym.simulate("paper", t_final=0.1, **{name: value})
    calls = [
        lambda: wmr_sym.load_numpy("forward_dynamics")([0, 0, 0], [1, 0.2], [0.1, 0.2], p),
        lambda: wmr_sym.load("forward_dynamics")(q=[0, 0, 0], V=[1, 0.2], tau=[0.1, 0.2], p=p),
        lambda: wmr_sym.load("kinematics")([0, 0, 0], [1, 0.2], np.array(p)),
    ]
    for call in calls:  # ... is the loaded functions'
        with pytest.raises(wmr_sym.ParameterError) as err:
            call()
        text = str(err.value)
        assert "\n" not in text and f"p[{i}] = {name} = {value:g}" in text, text
        assert "must be >" in text
    assert issubclass(wmr_sym.ParameterError, wmr_sym.Error)


def test_a_parameter_at_its_bound_is_accepted_by_both():
    """d = 0 (the axle through C_c) is allowed by the rule '>= 0', in both places."""
    p = list(P)
    p[4] = 0.0
    wmr_sym.simulate("paper", t_final=0.1, d=0.0)
    v = wmr_sym.load_numpy("forward_dynamics")([0, 0, 0], [1, 0.2], [0.1, 0.2], p)
    assert v.shape == (2,) and np.all(np.isfinite(v))


def test_the_rule_is_one_function():
    """Scenario's Rule and the loader both call checks.sign_problem (one source of truth)."""
    from wmr_sym.loop.scenario import Rule
    from wmr_sym.model import checks

    for rule, value in ((">0", 0.0), (">0", -1.0), (">=0", -1e-9), (">0", 2.0), (">=0", 0.0)):
        assert (Rule(check=rule, what="x").problem(value) is None) == (
            checks.sign_problem(value, rule, "x") is None
        )
    assert checks.sign_problem(0.0, ">0", "r") == "r must be > 0"


def test_the_docstrings_say_so():
    assert "ParameterError" in wmr_sym.load_numpy.__doc__
    assert "ParameterError" in wmr_sym.load.__doc__


# --------------------------------------------------------------------------------------
# 8. load()'s wrong shapes and SimResult.plot's unknown extension: one wmr_sym.Error line
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, names",
    [
        ({"q": [0, 0], "V": [1, 0.2], "tau": [0.1, 0.2], "p": P}, ["input q", "(2,)", "(3,)"]),
        ({"q": [0, 0, 0], "V": np.eye(2), "tau": [0.1, 0.2], "p": P}, ["input V", "(2, 2)"]),
        ({"q": [0, 0, 0], "V": [1, 0.2], "tau": [0.1, 0.2], "p": P[:5]}, ["input p", "(7,)"]),
        ({"q": [0, 0, 0], "V": [1, 0.2], "taux": [0.1, 0.2], "p": P}, ["no input 'taux'", "tau"]),
        ({"q": "abc", "V": [1, 0.2], "tau": [0.1, 0.2], "p": P}, ["input q", "numbers"]),
    ],
)
def test_load_names_a_wrong_input(kwargs, names):
    f = wmr_sym.load("forward_dynamics")
    with pytest.raises(wmr_sym.Error) as err:  # RuntimeError: Error in Function::call ... before
        f(**kwargs)
    text = str(err.value)
    assert "\n" not in text and text.startswith("forward_dynamics") and "SXFunction" not in text
    assert all(n in text for n in names), text


def test_load_still_is_a_casadi_function():
    import casadi as ca

    f = wmr_sym.load("forward_dynamics")
    assert isinstance(f, ca.Function)
    good = f(q=[0, 0, 0.3], V=[1.0, 0.2], tau=[0.1, 0.2], p=P)["Vdot"]
    again = wmr_sym.load_numpy("forward_dynamics")([0, 0, 0.3], [1.0, 0.2], [0.1, 0.2], P)
    assert np.allclose(np.asarray(good).ravel(), again)
    q = ca.SX.sym("q", 3)
    expr = f(q, [1.0, 0.2], [0.1, 0.2], P)  # symbolic calls build expressions, unchecked
    assert isinstance(expr, ca.SX) and expr.shape == (2, 1)
    with pytest.raises(wmr_sym.Error, match=r"input q has shape \(2, 1\); expected \(3, 1\)"):
        f(ca.SX.sym("q", 2), [1.0, 0.2], [0.1, 0.2], P)
    import pickle

    back = pickle.loads(pickle.dumps(f))
    assert np.allclose(
        np.asarray(back(q=[0, 0, 0.3], V=[1.0, 0.2], tau=[0.1, 0.2], p=P)["Vdot"]).ravel(), again
    )
    with pytest.raises(wmr_sym.ParameterError):
        back([0, 0, 0], [1, 0.2], [0.1, 0.2], [-1, *P[1:]])


def test_plot_names_the_supported_formats(tmp_path):
    res = wmr_sym.simulate("line", t_final=0.5)
    target = tmp_path / "x.unknownext"
    t0 = time.perf_counter()
    with pytest.raises(wmr_sym.Error) as err:  # matplotlib's raw ValueError before
        res.plot(target)
    text = str(err.value)
    assert "\n" not in text and str(target) in text and ".unknownext" in text
    assert ".png" in text and ".pdf" in text and ".svg" in text
    assert time.perf_counter() - t0 < 2  # refused before drawing
    assert list(tmp_path.iterdir()) == []
    res.plot(tmp_path / "x.svg")
    assert (tmp_path / "x.svg").read_text()[:200].lstrip().startswith("<?xml")


# --------------------------------------------------------------------------------------
# 9. 0-d arrays are numbers
# --------------------------------------------------------------------------------------
def test_zero_d_arrays_are_numbers():
    a = wmr_sym.simulate("line", x0=np.array(0.5), t_final=1.0)
    b = wmr_sym.simulate("line", x0=0.5, t_final=1.0)
    assert a.settings["initial"]["x0"] == 0.5 and type(a.settings["initial"]["x0"]) is float
    assert np.array_equal(a.state, b.state)
    c = wmr_sym.simulate("line", t_final=np.array(1.0), k_x=np.array(3))
    assert c.settings["gains"]["k_x"] == 3 and type(c.settings["gains"]["k_x"]) is int


@pytest.mark.parametrize(
    "value, why",
    [
        (np.array(True), "must be a number"),
        (np.array("0.5"), "must be a number"),
        (np.array(np.nan), "must be a finite number"),
        (np.array([0.5]), "must be a number"),
        (np.array(1 + 2j), "must be a number"),
    ],
    ids=["bool", "str", "nan", "1-d", "complex"],
)
def test_zero_d_arrays_that_are_not_numbers_are_refused(value, why):
    with pytest.raises(wmr_sym.ScenarioError, match=why):
        wmr_sym.simulate("line", x0=value)


# --------------------------------------------------------------------------------------
# 10. "deriving ... (cached for later runs)" only for a valid robot file
# --------------------------------------------------------------------------------------
def test_deriving_line_comes_only_for_a_valid_file(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    bad = _robot_file(tmp_path, mass=-1.0)
    code, _, err = _cli(capsys, "simulate", "line", "--robot", bad, "--set", "t_final=0.5")
    assert code == 2
    assert err.splitlines() == [
        f"wmr-sym: error: --robot {bad}: {bad}: platform.mass = -1.0: must be > 0"
    ]  # the "deriving" line came first before
    good = _robot_file(tmp_path, mass=1.5)
    code, _, err = _cli(capsys, "simulate", "line", "--robot", good, "--set", "t_final=0.5")
    assert code == 0, err
    assert err.splitlines() == [f"wmr-sym: deriving {good} (cached for later runs) ..."]
