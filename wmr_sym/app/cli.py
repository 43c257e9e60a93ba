"""The ``wmr-sym`` command line: ``paper``, ``simulate``, ``verify``, ``sweep``, ``study``, ...

Subcommands live in a registry: to add one (say ``sweep``), write a builder and decorate it::

    @subcommand("sweep")
    def _sweep(sub):
        p = sub.add_parser("sweep", help="...")
        add_scenario_arguments(p)           # SCENARIO, --variant, --point, --set
        p.set_defaults(func=run_sweep)      # run_sweep(args) -> int exit code

(in this module, or in a module listed in :data:`PLUGIN_MODULES`). User mistakes are
raised as exceptions listed in :data:`EXIT_CODES` and reported by :func:`main` as one line
``wmr-sym: error: ...`` on stderr, never as a traceback.
"""

from __future__ import annotations

import os

# The command's own process: numpy's and scipy's OpenBLAS start one thread per core at
# import, which spin for a while before they sleep (0.05-0.1 s of CPU per library on this
# project's 2-core machine; less on a loaded one, so a CPU-time benchmark's verdict moved
# with the load). Nothing the command does is a large BLAS product, so one thread, unless
# the user set it; a library import (``import wmr_sym``) leaves the setting alone.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# SymPy's expression cache (``derive``, ``verify``): 1000 entries by default, which a
# derivation of this size overflows and re-computes; 100,000 cut ``derive --check`` by about
# 5 % of its CPU for some 10 MB more memory. Before anything imports SymPy; a user's setting wins.
os.environ.setdefault("SYMPY_CACHE_SIZE", "100000")

import argparse  # noqa: E402 (after the BLAS setting, before anything imports numpy)
import importlib
import json
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

# Only the light modules at import: each command imports the runtime it runs (scenarios,
# the simulator, sweeps: numpy and CasADi, 0.04-0.07 s of CPU over them), so ``wmr-sym
# derive`` and ``verify`` load derive's modules and not the simulator's
from wmr_sym.model import checks
from wmr_sym.model.checks import InputError

PROG = "wmr-sym"
CONVERGED_TOL = 1e-3  # a run "converges" when |e(t_final)| < this, componentwise


class UsageError(Exception):
    """Bad command line (argparse's complaints, bad --set syntax, unwritable output)."""


#: (module, exception class, exit code); checked in order, the first match wins. A class is
#: looked up only in a module already imported: no exception of a class never imported was
#: raised, and the error path imports nothing.
EXIT_CODES: list[tuple[str, str, int]] = [
    (__name__, "UsageError", 2),
    ("wmr_sym.loop.errors", "ScenarioError", 2),
    ("wmr_sym.model.checks", "InputError", 2),
    ("wmr_sym.loop.errors", "DivergenceError", 3),
    ("wmr_sym.model.loader", "GeneratedFileError", 1),
    ("wmr_sym.model.errors", "Error", 2),  # the rest of the family (RobotError, ...)
]


def exit_code(exc: BaseException) -> int | None:
    """The exit code of a user's mistake ``exc`` (:data:`EXIT_CODES`), None for anything else."""
    for module, name, code in EXIT_CODES:
        mod = sys.modules.get(module)
        if mod is not None and isinstance(exc, getattr(mod, name)):
            return code
    return None


#: name -> builder(subparsers); filled by :func:`subcommand`.
SUBCOMMANDS: dict[str, Callable[[Any], None]] = {}
#: modules imported (if present) before the parser is built, so they can register commands.
PLUGIN_MODULES: list[str] = []


def subcommand(name: str):
    """Register ``builder(subparsers)`` as the builder of subcommand ``name``."""

    def deco(builder: Callable[[Any], None]) -> Callable[[Any], None]:
        SUBCOMMANDS[name] = builder
        return builder

    return deco


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see: {self.prog} --help)")


# --------------------------------------------------------------------------------------
# Shared arguments
# --------------------------------------------------------------------------------------
def add_scenario_arguments(p: argparse.ArgumentParser, positional: bool = True) -> None:
    """SCENARIO (built-in name or TOML path), --variant, --point, --set NAME=VALUE."""
    from wmr_sym.loop.scenario import POINTS, VARIANTS, builtin_names

    if positional:
        p.add_argument(
            "scenario",
            metavar="SCENARIO",
            help=f"built-in scenario ({', '.join(builtin_names())}) or path to a TOML file",
        )
    p.add_argument("--variant", choices=VARIANTS, help="control law (default: the scenario's)")
    p.add_argument("--point", choices=POINTS, help="tracked point (default: the scenario's)")
    add_robot_arguments(p)
    add_set_argument(p)


def add_robot_arguments(p: argparse.ArgumentParser) -> None:
    """--robot and --plant-robot: a built-in name, a derived folder, or a robot file."""
    p.add_argument(
        "--robot",
        metavar="NAME|DIR|FILE",
        help="run on this robot, as the controller's model and the plant: a built-in "
        "(wmr_sym.robots()), a folder written by wmr-sym derive --robot, a robot file "
        "(.toml, derived on first use and cached) or a URDF (.urdf, imported, then derived); "
        "the gains become the robot's [gains] or the scenario's with K scaled by its mass "
        "matrix, its [limits] the run's tau_max and wheel_speed_max (--set overrides)",
    )
    p.add_argument(
        "--plant-robot",
        metavar="NAME|DIR|FILE",
        help="simulate this robot instead (model mismatch; the controller keeps its robot)",
    )


def robot_spec(value: str, flag: str) -> str:
    """A robot name or folder for ``flag``'s value: a robot file (.toml) or a URDF (.urdf)
    is derived (once, into the derive cache) through the tool layer; names and folders pass
    through. The same code as the Python API's ``robot=`` (:func:`wmr_sym.app.api.robot_spec`)."""
    from wmr_sym.app import api

    try:
        return api.robot_spec(value, flag)
    except api.RobotSpecError as exc:
        raise UsageError(str(exc)) from None


def robot_args(args: argparse.Namespace) -> dict[str, str | None]:
    """``robot`` and ``plant_robot`` for a sweep or study, from ``--robot``/``--plant-robot``
    (robot files derived into the cache; names and folders checked when the runs are planned)."""
    names = {"robot": args.robot, "plant_robot": args.plant_robot}
    flags = {"robot": "--robot", "plant_robot": "--plant-robot"}
    return {k: None if v is None else robot_spec(v, flags[k]) for k, v in names.items()}


def with_robot_args(sc, args: argparse.Namespace):
    """The scenario ``sc`` on ``args.robot`` / ``args.plant_robot`` (when given)."""
    from wmr_sym.loop.scenario import ScenarioError

    robot, plant = getattr(args, "robot", None), getattr(args, "plant_robot", None)
    if robot is None and plant is None:
        return sc
    names = {"--robot": robot, "--plant-robot": plant}
    specs = {k: None if v is None else robot_spec(v, k) for k, v in names.items()}
    try:
        return sc.with_robots(specs["--robot"], specs["--plant-robot"])
    except ScenarioError as exc:
        flag = "--plant-robot" if "plant.robot" in str(exc) else "--robot"
        why = str(exc).split(": ", 1)[-1]
        raise UsageError(f"{flag} {names[flag]}: {why}") from None


def _set_help() -> str:
    """The --set help, listing every bare name the scenario schema accepts."""
    from wmr_sym.loop.scenario import SCHEMA, bare_names

    groups = {
        "params": "controller's model, Table I",
        "gains": "gains",
        "sim": "run settings",
        "initial": "robot's initial state",
    }
    names = bare_names()
    parts = [
        f"{' '.join(n for n in SCHEMA[sec] if names.get(n) == sec)} ({what})"
        for sec, what in groups.items()
    ]
    ref = sorted(n for n, sec in names.items() if sec == "reference")
    return (
        "override a field: " + "; ".join(parts) + f"; {' '.join(ref)} (reference); or "
        "SECTION.FIELD (e.g. plant.m_c, reference.x0); angles in degrees (phi0_deg); "
        "repeatable. Every field: docs/scenario-format.md"
    )


def add_yes_argument(p: argparse.ArgumentParser, what: str) -> None:
    """--yes: run a sweep or study above the work guard (1e7 runs or an estimated hour)."""
    p.add_argument(
        "--yes",
        action="store_true",
        help=f"run the {what} even above 1e7 runs or an estimated hour (the estimate is "
        "printed first; without --yes such work is refused)",
    )


def add_set_argument(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """--set NAME=VALUE, repeatable, collected in ``args.overrides`` (``help``: the general
    one, :func:`_set_help`, unless given)."""
    p.add_argument(
        "--set",
        dest="overrides",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help=_set_help() if help is None else help,
    )


def scenario_from_args(args: argparse.Namespace, scenario: str | None = None):
    """The validated Scenario that ``args`` (see :func:`add_scenario_arguments`) describe:
    the scenario on ``--robot``/``--plant-robot``, then ``--set`` (a robot's parameters
    may be named bare, e.g. ``m_p1``), ``--variant`` and ``--point``."""
    from wmr_sym.loop.scenario import parse_set
    from wmr_sym.run.sim import prepare

    base = with_robot_args(prepare(scenario or args.scenario), args)
    overrides = parse_set(args.overrides, base.robot_params)
    return prepare(base, args.variant, args.point, overrides, origin="--set")


def input_files(sc=None, args: argparse.Namespace | None = None) -> list[tuple[str, Any]]:
    """The files a command reads, as (name, path) for :func:`checks.not_an_input`: the
    scenario file and its CSV path (of ``sc``), the robot files of ``--robot`` and
    ``--plant-robot``, a sweep's SPEC."""
    files: list[tuple[str, Any]] = []
    given = getattr(args, "scenario", None)
    if isinstance(given, str) and given.endswith(".toml"):
        files.append(("the scenario file", given))
    if sc is not None:
        files.append(("the scenario file", sc.source or None))
        if sc.reference.get("kind") == "csv":
            files.append(("the reference's CSV file", sc.reference_file()))
    for flag in ("robot", "plant_robot"):
        value = getattr(args, flag, None)
        if value is not None and str(value).endswith(".toml"):
            files.append((f"the --{flag.replace('_', '-')} file", value))
    spec = getattr(args, "spec", None)
    if isinstance(spec, str | Path):
        files.append(("the sweep spec", spec))
    return files


def _fmt(values, digits: int = 4) -> str:
    return "[" + ", ".join(f"{v: .{digits}g}" for v in values) + "]"


def _write(path: Path, text: str, what: str = "path") -> None:
    """Write ``text`` to ``path`` atomically (nothing created above it); ``-`` is standard
    output."""
    if str(path) == checks.STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    checks.write_text(path, text, what)


# --------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------
@subcommand("simulate")
def _simulate_parser(sub) -> None:
    from wmr_sym.run.sim import BACKENDS

    p = sub.add_parser(
        "simulate",
        help="run one scenario",
        description="Integrate the closed loop of one scenario and print its final figures.",
    )
    add_scenario_arguments(p)
    p.add_argument(
        "--json", type=Path, metavar="FILE", help="write the summary as JSON (- : standard output)"
    )
    p.add_argument(
        "--csv", type=Path, metavar="FILE", help="write the trajectory as CSV (- : standard output)"
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="vm",
        help="vm: CasADi's virtual machine; compiled: generated C, compiled once and cached",
    )
    add_plant_arguments(p)
    p.add_argument(
        "--plot",
        type=Path,
        metavar="FILE.png",
        help="a car-like robot's run: the path with the car drawn at a few instants (its "
        "front wheel at the steering angle), the lateral error and the steering angle",
    )
    p.set_defaults(func=run_simulate)


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """--plant ideal|mujoco and --traction (issue 35; wmr_sym.app.api.run_scenario)."""
    from wmr_sym.app.api import PLANTS

    p.add_argument(
        "--plant",
        choices=PLANTS,
        default="ideal",
        help="ideal: the derived no-slip model (default); mujoco: MuJoCo's contact dynamics "
        "of the robot's URDF (--robot FILE.urdf), or of primitive shapes from the robot's "
        "parameters for any other robot (pip install 'wmr-sym[mujoco]')",
    )
    p.add_argument(
        "--traction",
        action="store_true",
        help="clip the torques to the wheels' friction limit mu N r (sim.mu, sim.caster_behind)",
    )
    p.add_argument(
        "--gap-plot",
        type=Path,
        metavar="FILE.png",
        help="with --plant mujoco: the MuJoCo run beside the ideal one (paths, errors, "
        "torques, slip)",
    )


def run_simulate(args: argparse.Namespace) -> int:
    outputs = [(flag, path) for flag, path in (("--json", args.json), ("--csv", args.csv)) if path]
    from wmr_sym.app.api import RobotSpecError, car_folder

    if sum(str(path) == checks.STDOUT for _, path in outputs) > 1:
        raise UsageError("--json - and --csv -: only one output can go to standard output")
    for flag, path in outputs:  # before the robot is derived and run; --json my_scenario.toml:
        checks.writable_file(path, flag)  # the user's file, not an output
        checks.not_an_input(path, input_files(None, args), flag)
    try:
        car = car_folder(getattr(args, "robot", None), "--robot")
    except RobotSpecError as exc:
        raise UsageError(str(exc)) from None
    if car is not None:
        return run_car_simulate(args, car, outputs)
    if getattr(args, "plot", None):
        robot = getattr(args, "robot", None)
        which = f"--robot {robot} is not one" if robot else "no --robot names one"
        raise UsageError(
            f"--plot {args.plot}: draws a car-like robot's run (a derived (1,1) wheel-list "
            f"robot) and {which}; for a two-wheel robot use wmr-sym paper or wmr-sym animate"
        )
    if getattr(args, "gap_plot", None):
        if getattr(args, "plant", "ideal") != "mujoco":
            raise UsageError("--gap-plot: needs --plant mujoco (the ideal run is drawn beside it)")
        checks.writable_file(args.gap_plot, "--gap-plot")
        checks.not_an_input(args.gap_plot, input_files(None, args), "--gap-plot")
    from wmr_sym.app.api import run_scenario

    sc = scenario_from_args(args)
    for flag, path in outputs:  # the scenario's CSV path, known once it is read
        checks.not_an_input(path, input_files(sc, args), flag)
    t0 = time.perf_counter()
    robot = getattr(args, "robot", None)
    urdf = robot if robot is not None and robot.lower().endswith(".urdf") else None
    plant, traction = getattr(args, "plant", "ideal"), getattr(args, "traction", False)
    res = run_scenario(sc, args.backend, plant=plant, traction=traction, urdf=urdf)
    elapsed = time.perf_counter() - t0
    summary = res.summary(CONVERGED_TOL)
    s = res.settings
    # with an output on standard output, the human-readable lines go to stderr
    info = sys.stderr if any(str(p) == checks.STDOUT for _, p in outputs) else sys.stdout
    lines = [
        f"scenario {s['scenario']}: variant {s['variant']}, point {s['point']}, "
        f"t_final {s['t_final']:g} s ({elapsed:.3f} s)",
        f"  final state [x, y, phi, v, omega] = {_fmt(summary['final_state'])}",
        f"  final error [x~, y~, phi~]        = {_fmt(summary['final_error'])}",
        f"  rms error   [x~, y~, phi~]        = {_fmt(summary['rms_error'])}",
        f"  peak torque [right, left] (N m)  = {_fmt(summary['peak_torque'])}",
        f"  converged (|e| < {CONVERGED_TOL:g})         : {'yes' if summary['converged'] else 'no'}",
    ]
    if "nmpc" in s:  # variant nmpc: its solver's figures
        lines.append(_nmpc_line(s["nmpc"]))
    lines += _tuning_lines(s)
    lines += _plant_lines(summary)
    lines += [f"  {w}" for w in summary.get("warnings", [])]
    print("\n".join(lines), file=info)
    warning = (summary.get("traction") or {}).get("warning")
    said = any("would slip" in w for w in summary.get("warnings", []))
    if warning and not said:  # the model's no-slip assumption fails: one line
        print(f"{PROG}: warning: {warning}", file=sys.stderr)
    if args.json:
        _write(args.json, json.dumps(summary, indent=2) + "\n", "--json")
    if args.csv:
        _write(args.csv, res.to_csv(), "--csv")
    if getattr(args, "gap_plot", None):
        from wmr_sym.run.mujoco_plant import plot_gap

        plot_gap(res, args.gap_plot)
    return 0


def car_run(args: argparse.Namespace, car: str, written: list[tuple[str, Any]]):
    """The car-like robot's run that ``args`` describe (``simulate`` and ``animate``): the
    two-wheel options refused in one line naming the flag and its value, ``--set`` as a
    car run takes it, the files in ``written`` checked before it runs."""
    from wmr_sym.run.car import check_options, simulate_car, split_overrides
    from wmr_sym.run.sim import prepare

    given = {"--variant": args.variant, "--point": args.point}
    for flag in ("backend", "plant", "traction", "plant_robot", "gap_plot"):
        given[f"--{flag.replace('_', '-')}"] = getattr(args, flag, None)
    check_options(**given)
    items = {}
    for item in args.overrides or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise UsageError(f"--set {item!r}: expected NAME=VALUE (e.g. --set car.k_s=40)")
        items[name.strip()] = value.strip()
    fields, params, gains = split_overrides(items, car)
    for flag, path in written:
        checks.writable_file(path, flag)
        checks.not_an_input(path, input_files(None, args), flag)
    sc = prepare(prepare(args.scenario), None, None, fields, origin="--set")
    return simulate_car(sc, car, params, gains)


def run_car_simulate(args: argparse.Namespace, car: str, outputs: list) -> int:
    """``wmr-sym simulate SCENARIO --robot DIR`` on a car-like (1,1) robot: the car law
    along the scenario's reference as a path (:mod:`wmr_sym.run.car`); the two-wheel
    options are refused in one line naming the flag and its value."""
    written = [(flag, path) for flag, path in [*outputs, ("--plot", args.plot)] if path]
    t0 = time.perf_counter()
    res = car_run(args, car, written)
    elapsed = time.perf_counter() - t0
    summary = res.summary(CONVERGED_TOL)
    s = res.settings
    info = sys.stderr if any(str(p) == checks.STDOUT for _, p in outputs) else sys.stdout
    k = s["gains"]
    lines = [
        f"scenario {s['scenario']}: car-like robot {s['robot_name']}, {s['law']}, "
        f"{s['path']} path at v_r {s['v_r']:.4g} m/s, t_final {s['t_final']:g} s "
        f"({elapsed:.3f} s)",
        f"  gains k_e {k['k_e']:g}, k_theta {k['k_theta']:g}, k_s {k['k_s']:g}; model "
        + (f"dynamic (K {s['K']:g} 1/s)" if s["model"] == "dynamic" else "kinematic"),
        f"  final state [x, y, theta, beta]    = {_fmt(summary['final_state'])}",
        f"  final error [e, theta_e]           = {_fmt(summary['final_error'])}",
        f"  rms error   [e, theta_e]           = {_fmt(summary['rms_error'])}",
        f"  peak steering |delta| (rad)        = {summary['peak_steering']:.4g}",
        f"  peak steering rate (rad/s)         = {summary['peak_steering_rate']:.4g}",
        f"  V = e^2 + theta_e^2/k_e, start/end = {_fmt(summary['lyapunov'])}",
        *(
            [f"  peak torque {s['tau']} (N m) = {_fmt(summary['peak_torque'])}"]
            if "peak_torque" in summary
            else []
        ),
        f"  converged (|e| < {CONVERGED_TOL:g})          : "
        f"{'yes' if summary['converged'] else 'no'}",
    ]
    print("\n".join(lines), file=info)
    if args.json:
        _write(args.json, json.dumps(summary, indent=2) + "\n", "--json")
    if args.csv:
        _write(args.csv, res.to_csv(), "--csv")
    if args.plot:
        res.plot(args.plot)
    return 0


def _tuning_lines(s: dict) -> list[str]:
    """How --robot fitted the gains and limits to the robot (:mod:`wmr_sym.loop.tuning`)."""
    tuning = s.get("tuning") or {}
    out = []
    gains = {k: v for k, v in tuning.get("gains", {}).items() if v != "kept"}
    if gains:
        parts = [f"{k} = {s['gains'][k]:.4g} ({how})" for k, how in gains.items()]
        from wmr_sym.model.loader import manifest

        name = manifest(s["robot"])["robot"]["name"]
        out.append(f"  gains for robot {name}: " + ", ".join(parts))
    limits = tuning.get("limits", {})
    if limits:
        out.append("  limits: " + ", ".join(f"{k} = {v}" for k, v in limits.items()))
    return out


def _plant_lines(summary: dict) -> list[str]:
    """The traction ratio of every run and, on the MuJoCo plant, its slip and its gap to
    the ideal model (issue 35)."""
    out = []
    tr = summary.get("traction")
    if tr:
        out.append(
            f"  traction max |tau|/(r mu N)       = {tr['max_ratio']:.3g} ({tr['wheel']} wheel; "
            f"mu {tr['mu']:g}, N = {_fmt(tr['normal_load'], 3)} N)"
        )
    mj = summary.get("settings", {}).get("mujoco")
    if mj:
        from wmr_sym.run.mujoco_plant import report_lines

        out += report_lines(mj)
    return out


def _nmpc_line(n: dict) -> str:
    ms = n["solve_ms"]
    return (
        f"  nmpc: {n['solves']} solves, {n['failures']} failed; solve time median "
        f"{ms['median']:.2f} ms, p95 {ms['p95']:.2f} ms, max {ms['max']:.2f} ms, "
        f"{n['missed']} over the {n['period_ms']:g} ms period; IPOPT "
        f"iterations median {n['iterations']['median']:g}, max {n['iterations']['max']}"
    )


# --------------------------------------------------------------------------------------
# animate
# --------------------------------------------------------------------------------------
@subcommand("animate")
def _animate_parser(sub) -> None:
    p = sub.add_parser(
        "animate",
        help="animate one scenario as a GIF or MP4",
        description="Run one scenario and draw the robot (body, wheels, C_c, C_0; a car-like "
        "robot's body, rear wheel and steered front wheel at the steering angle), the "
        "reference and the trail, frame by frame (GIF by Pillow; MP4 needs ffmpeg).",
    )
    add_scenario_arguments(p)
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="robot.gif or robot.mp4")
    p.add_argument("--fps", type=int, default=20, help="frames per second (default: 20)")
    p.add_argument(
        "--frames", type=int, default=150, help="frames, evenly spaced in time (default: 150)"
    )
    p.set_defaults(func=run_animate)


def run_animate(args: argparse.Namespace) -> int:
    from wmr_sym.app.animate import FORMATS, animate, length
    from wmr_sym.run.sim import simulate

    if args.out.suffix.lower() not in FORMATS:
        raise UsageError(f"--out {args.out}: unknown extension; use .gif or .mp4")
    checks.writable_file(args.out, "--out")
    checks.not_an_input(args.out, input_files(None, args))
    from wmr_sym.app.api import RobotSpecError, car_folder

    try:
        car = car_folder(getattr(args, "robot", None), "--robot")
    except RobotSpecError as exc:
        raise UsageError(str(exc)) from None
    t0 = time.perf_counter()
    if car is not None:  # a car-like robot: its own loop, drawn with its steered wheels
        res = car_run(args, car, [("--out", args.out)])
    else:
        sc = scenario_from_args(args)
        checks.not_an_input(args.out, input_files(sc, args))
        t0 = time.perf_counter()
        res = simulate(sc)
    path = animate(res, args.out, fps=args.fps, frames=args.frames)
    n = length(res, args.fps, args.frames)
    print(
        f"{path}: {n['frames']} frames at {n['fps']} fps = {n['seconds']:.1f} s of animation "
        f"showing t = 0..{n['simulated_s']:g} s of the run (simulated and drawn in "
        f"{time.perf_counter() - t0:.1f} s of wall time)"
    )
    return 0


# --------------------------------------------------------------------------------------
# paper
# --------------------------------------------------------------------------------------
@subcommand("paper")
def _paper_parser(sub) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce Section V for every variant and tracked point",
        description="Run the paper scenario for each variant (printed, kanayama, composite, "
        "nmpc) and tracked point (com, axle); write Figs. 3-9, extra figures and summary.json.",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/paper"), help="output folder (default: out/paper)"
    )
    p.add_argument("--scenario", default="paper", help="scenario to run (default: paper)")
    add_set_argument(p, help="override a scenario field (as for simulate)")
    p.add_argument(
        "--no-nmpc",
        action="store_true",
        help="leave out the NMPC variant (its two runs take ~15 s of the total on 2 cores)",
    )
    p.set_defaults(func=run_paper)


PRINTED_DIR = "printed_law"  # paper --out subfolder: Figs. 3-9 with (14) as printed
#: the NMPC's output step in ``paper`` (s): without limits it crosses about 1 m per 10 ms
#: output step at the start, and a path drawn through 10 ms samples is a jagged polyline
NMPC_PATH_DT = 1e-3


def _output_overrides(base, variant: str) -> dict[str, float]:
    """The NMPC's finer output grid (:data:`NMPC_PATH_DT`, when it is finer than the
    scenario's ``dt`` and divides ``t_final``); nothing for the laws."""
    from wmr_sym.loop.scenario import ScenarioError, check_grid

    dt, t_final = float(base.sim["dt"]), float(base.sim["t_final"])
    if variant != "nmpc" or NMPC_PATH_DT >= dt:
        return {}
    try:
        check_grid(t_final, NMPC_PATH_DT)
    except ScenarioError:
        return {}
    return {"dt": NMPC_PATH_DT}


def run_paper(args: argparse.Namespace) -> int:
    from wmr_sym.loop.scenario import POINTS, VARIANTS, parse_set
    from wmr_sym.run import plots
    from wmr_sym.run.sim import prepare, simulate

    out: Path = checks.writable_folder(args.out, "--out")
    base = prepare(args.scenario, overrides=parse_set(args.overrides), origin="--set")
    t_all = time.perf_counter()
    results, rows = {}, []
    skip = args.no_nmpc and base.sim["variant"] != "nmpc"
    variants = [v for v in VARIANTS if not (v == "nmpc" and skip)]
    for variant in variants:
        for point in POINTS:
            t0 = time.perf_counter()
            res = simulate(base, variant=variant, point=point, **_output_overrides(base, variant))
            elapsed = time.perf_counter() - t0
            results[(variant, point)] = res
            row = {"variant": variant, "point": point, **res.summary(CONVERGED_TOL)}
            row["elapsed_s"] = elapsed
            del row["settings"]
            rows.append(row)
    t_runs = time.perf_counter() - t_all
    t0 = time.perf_counter()
    main_key = (base.sim["variant"], base.sim["point"])
    printed_key = ("printed", base.sim["point"])
    figures = plots.paper_figures(results[main_key], out)
    figures += plots.extra_figures(results[main_key], out)
    if printed_key != main_key:  # Figs. 3-9 once more with the law as the paper prints it
        figures += plots.paper_figures(results[printed_key], out / PRINTED_DIR)
    figures += plots.variant_figures(results, out)
    t_plots = time.perf_counter() - t0
    laws = {
        ".": plots.law_label(results[main_key]),
        PRINTED_DIR: plots.law_label(results[printed_key]),
    }
    summary = {
        "scenario": base.name,
        "figures_of": {"variant": main_key[0], "point": main_key[1], "law": laws["."]},
        "printed_law_figures_of": {
            "variant": "printed",
            "point": printed_key[1],
            "law": laws[PRINTED_DIR],
        },
        "converged_tol": CONVERGED_TOL,
        "runs": rows,
        "figures": [str(p.relative_to(out)) for p in figures],
        "settings": {f"{v}/{p}": r.settings for (v, p), r in results.items()},
        "timing_s": {"runs": t_runs, "figures": t_plots},
    }
    _write(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print(_table(rows))
    print(
        f"\n{len(rows)} runs in {t_runs:.2f} s, {len(figures)} figures in {t_plots:.2f} s -> {out}"
    )
    for (variant, point), res in results.items():
        if "nmpc" in res.settings:
            print(f"{variant}/{point}:{_nmpc_line(res.settings['nmpc'])[1:]}")
    print(f"Figs. 3-9 ({out}/fig*.png): {laws['.']}, {main_key[0]}/{main_key[1]}")
    if printed_key != main_key:
        print(f"Figs. 3-9 ({out / PRINTED_DIR}/fig*.png): {laws[PRINTED_DIR]}")
    return 0


def _table(rows: list[dict]) -> str:
    head = (
        "variant",
        "point",
        "final [x, y, phi, v, omega]",
        "final e [x~, y~, phi~]",
        "rms e [x~, y~, phi~]",
        "peak |tau| (N m)",
        "converges",
    )
    body = [
        (
            r["variant"],
            r["point"],
            _fmt(r["final_state"], 4),
            _fmt(r["final_error"], 2),
            _fmt(r["rms_error"], 3),
            _fmt(r["peak_torque"], 4),
            "yes" if r["converged"] else "no",
        )
        for r in rows
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body, strict=True)]
    lines = [
        "  ".join(f"{c:<{w}}" for c, w in zip(row, widths, strict=True)) for row in [head, *body]
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


# --------------------------------------------------------------------------------------
# sweep and bench (the sweeps: wmr_sym.run.sweep; the benchmark: wmr_sym.app.bench)
# --------------------------------------------------------------------------------------
@subcommand("sweep")
def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """``wmr-sym sweep SPEC --out FILE [--scheduler ADDRESS|local] [--no-progress]``."""
    p = subparsers.add_parser(
        "sweep",
        help="many runs from a sweep spec (Monte Carlo or grid) -> Parquet/CSV",
        description="Run every closed loop of a sweep spec (TOML: base scenario, runs, seed, "
        "distributions or grids of initial state, plant mismatch and gains) and write one row "
        "per run (inputs and metrics).",
    )
    p.add_argument(
        "spec",
        metavar="SPEC",
        help="sweep spec TOML (or a built-in: sweep_paper_mc, sweep_gains_grid)",
    )
    p.add_argument(
        "--out", type=Path, required=True, metavar="FILE", help="output .parquet/.pq or .csv"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="run on a Dask cluster: a scheduler address, or 'local' for a 2-worker LocalCluster",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the chunks an interrupted run of the same spec finished (FILE.parts/)",
    )
    add_yes_argument(p, "sweep")
    add_robot_arguments(p)
    p.set_defaults(func=sweep_command)
    return p


def sweep_command(args: argparse.Namespace) -> int:
    from wmr_sym.run.sweep import SweepSpecError, load_spec, run_sweep

    t0 = time.perf_counter()
    out = Path(args.out)
    if out.suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise SweepSpecError(f"--out {out}: unknown extension; use .parquet, .pq or .csv")
    checks.scheduler_address(args.scheduler)  # before the run: a malformed address,
    checks.writable_file(out, "--out")  # an unwritable output
    checks.not_an_input(out, input_files(None, args))  # the spec or a robot file
    resume = bool(getattr(args, "resume", False))
    spec = args.spec
    if args.robot is not None or args.plant_robot is not None:
        from dataclasses import replace

        spec = replace(load_spec(args.spec), **robot_args(args))
    try:
        run_sweep(
            spec,
            out,
            args.scheduler,
            progress=not args.no_progress,
            resume=resume,
            yes=args.yes,
        )
    except OSError as exc:  # a scheduler that cannot be reached, or an unwritable file
        where = f"--scheduler {args.scheduler}" if args.scheduler else f"sweep -> {out}"
        raise SweepSpecError(f"{where}: {exc.strerror or exc}") from None
    n = conv = div = over = 0
    for batch in _read_batches(out, ("converged", "diverged", "accurate")):
        n += batch.num_rows
        conv += batch.column(0).true_count  # not to_numpy: it imports pandas
        div += batch.column(1).true_count
        over += batch.column(2).false_count
    dt = time.perf_counter() - t0
    print(
        f"{n} runs ({conv} converged, {div} diverged, {over} over the error tolerance) "
        f"in {dt:.1f} s -> {out}"
    )
    return 0


def _read_batches(path: Path, columns: tuple[str, ...]):
    """The output file's columns, one record batch at a time (memory stays flat)."""
    if path.suffix.lower() == ".csv":
        import pyarrow.csv as pacsv

        opts = pacsv.ConvertOptions(include_columns=list(columns))
        reader = pacsv.open_csv(str(path), convert_options=opts)
        for b in reader:
            yield b.select(list(columns))
        return
    import pyarrow.parquet as pq

    yield from pq.ParquetFile(str(path)).iter_batches(columns=list(columns))


@subcommand("bench")
def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """``wmr-sym bench [--json] [--small]``."""
    p = subparsers.add_parser(
        "bench",
        help="simulate() vs a scalar numpy + scipy LSODA loop, batch runs/s (targets shown)",
        description="Time the public simulate() of the paper run against the numpy + "
        "solve_ivp loop a user would write, interleaved, at tolerances fixed in advance, and "
        "the batch's Monte-Carlo runs/s at 1 and 2 threads (see wmr_sym.app.bench). About "
        "20 s; --small about 10 s.",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--small", action="store_true", help="fewer repetitions, 512 batch runs")
    p.add_argument(
        "--symbolic",
        action="store_true",
        help="time derive, verify and a new robot against the textbook derivation instead "
        "(3 rounds, a few minutes; --small: 1 round)",
    )
    p.add_argument(
        "--sweep",
        action="store_true",
        help="time `wmr-sym sweep` of 100,000 paper Monte-Carlo runs as a whole process "
        "instead: its CPU per run against its batch's in this process (target <= 1.39x, "
        "from issue 34's 8,000 runs/s), runs/s beside (--small: 10,000 runs)",
    )
    p.set_defaults(func=bench_command)
    return p


def bench_command(args: argparse.Namespace) -> int:
    if args.symbolic and args.sweep:
        raise InputError("bench: --symbolic and --sweep are two benchmarks; give one")
    if args.sweep:
        from wmr_sym.app.bench_sweep import format_sweep as format_table
        from wmr_sym.app.bench_sweep import run_sweep_bench as run_bench
    elif args.symbolic:
        from wmr_sym.app.bench_symbolic import format_symbolic as format_table
        from wmr_sym.app.bench_symbolic import run_symbolic as run_bench
    else:
        from wmr_sym.app.bench import format_table, run_bench

    res = run_bench(small=args.small, progress=not args.json)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(format_table(res))
    return 0


# --------------------------------------------------------------------------------------
# study (issue 12; the studies themselves: wmr_sym.studies.study, wmr_sym/studies/*.toml)
# --------------------------------------------------------------------------------------
STUDY_HELP = {  # --small: measured on 2 quiet cores (docs/how-it-works/studies.md)
    "roa": "region of attraction: outcome, boundaries and Lyapunov estimates over the initial "
    "heading error x along-track and x lateral offset and over (v0, omega0), per law x point, "
    "without a limit and at 20 and 5 N m, and the along-track map under 20 N m and wheel "
    "speed limits of 27 and 50 rad/s (--small ~106 s; full: minutes, not re-timed)",
    "torque": "error and peak torque against the torque limit and the gains, error against the "
    "wheel speed limit, and the laws x criteria table, every law under 20 N m and 50 rad/s, "
    "continuous and digital (--small ~60 s; full: not re-timed)",
    "mismatch": "the controller on the paper robot, fareh_loaded and each parameter x 0.25..4: "
    "final and RMS error per law, where the outcome changes, NMPC rows on drawn plants and "
    "beside each the laws as digital controllers with its period and delay (full not "
    "re-timed; --small ~44 s)",
}


@subcommand("study")
def _study_parser(sub) -> None:
    p = sub.add_parser(
        "study",
        help="built-in studies (roa, torque, mismatch) -> Parquet table, PNG figures, summary.md",
        description="Run a built-in study (a sweep spec per structure in wmr_sym/studies/NAME.toml "
        "plus its figures) and write into DIR its table NAME.parquet, figures (PNG), CSV tables "
        "and summary.md with the headline numbers and the wall time. Studies: "
        + "; ".join(f"{k}: {v}" for k, v in STUDY_HELP.items())
        + ". On a car-like (1,1) robot (--robot DIR) roa and mismatch run the car's version "
        "(wmr_sym.studies.car_study: classes by attractor, the proof of E tried); torque is "
        "refused in one line",
    )
    p.add_argument("name", metavar="NAME", help=f"the study: {', '.join(STUDY_HELP)}")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--small", action="store_true", help="a coarse grid: a quick look (tests)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="run on a Dask cluster: a scheduler address, or 'local' for a 2-worker LocalCluster",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    add_yes_argument(p, "study")
    add_robot_arguments(p)
    p.set_defaults(func=run_study_command)


def run_study_command(args: argparse.Namespace) -> int:
    from wmr_sym.studies.spec import check_name
    from wmr_sym.studies.study import run_study

    check_name(args.name)  # bad input first: one line naming it, exit 2
    checks.scheduler_address(args.scheduler)
    checks.writable_folder(args.out, "--out")
    from wmr_sym.app.api import RobotSpecError, car_folder

    try:  # a wheel-list robot of a class with no loop: refused naming --robot as given
        car_folder(args.robot, "--robot")
    except RobotSpecError as exc:
        raise UsageError(str(exc)) from None
    progress = not args.quiet and sys.stderr.isatty()
    try:
        res = run_study(
            args.name,
            args.out,
            args.small,
            args.scheduler,
            progress=progress,
            yes=args.yes,
            quiet=args.quiet,
            **robot_args(args),
        )
    except OSError as exc:  # a scheduler that cannot be reached, a full disk
        where = f"--scheduler {args.scheduler}" if args.scheduler else f"--out {args.out}"
        raise InputError(f"{where}: {exc.strerror or exc}") from None
    if not args.quiet:
        print(f"{res.n_runs} runs in {res.total_s:.1f} s -> {res.summary}")
    return 0


@subcommand("robot")
def _robot_parser(sub) -> None:
    p = sub.add_parser("robot", help="robot files: import a URDF")
    actions = p.add_subparsers(dest="robot_command", metavar="ACTION", parser_class=_Parser)
    actions.required = True
    imp = actions.add_parser(
        "import",
        help="write a robot file (TOML) from a URDF",
        description=(
            "Read a URDF, as xacro writes it (platform, two driven wheel joints with the "
            "links fixed to them, payloads on fixed joints, passive swivel casters, the wheel "
            "joints' limits), print what it recognised and write a robot file of today's "
            "schema; its header names every choice (README, 'Your robot from a URDF')."
        ),
    )
    imp.add_argument("urdf", metavar="FILE.urdf", help="the URDF (xacro's output, not a .xacro)")
    imp.add_argument(
        "--out", required=True, metavar="FILE.toml", help="the robot file to write ('-': stdout)"
    )
    imp.add_argument(
        "--platform", metavar="LINK", help="platform link (default: the wheels' parent)"
    )
    imp.add_argument("--wheels", metavar="LEFT,RIGHT", help="the two wheel joints, left first")
    imp.add_argument("--wheel-radius", metavar="R", help="radius (m) when a wheel has no cylinder")
    imp.add_argument(
        "--allow-tilt", action="store_true", help="accept wheel axes > 1 deg from the lateral"
    )
    imp.set_defaults(func=run_robot_import)


def _wheel_radius(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < float("inf")):
        raise UsageError(f"--wheel-radius {text}: must be a number > 0 (m)")
    return value


def run_robot_import(args: argparse.Namespace) -> int:
    from wmr_sym.app import tools

    out = checks.writable_file(args.out, "--out")  # before any work; None: standard output
    checks.not_an_input(args.out, [("the URDF", args.urdf)])  # --out X.urdf: the user's URDF
    radius = _wheel_radius(args.wheel_radius)
    t0 = time.perf_counter()
    try:
        text, report = tools.import_urdf(
            args.urdf,
            platform=args.platform,
            wheels=args.wheels,
            wheel_radius=radius,
            allow_tilt=args.allow_tilt,
        )
    except tools.urdf_error() as exc:
        raise UsageError(str(exc)) from None
    if out is None:
        sys.stdout.write(text)
        return 0
    with checks.atomic_output(out, "--out") as tmp:
        tmp.write_text(text, encoding="utf-8")
    print("\n".join(["recognised:", *(f"  {line}" for line in report.recognised())]))
    ms = (time.perf_counter() - t0) * 1e3
    n = len(report.payloads)
    kind = f"{n} payload links, combined into one body" if n > 1 else f"{n} payload"
    print(f"wrote {out} (robot {report.robot}, {kind}) in {ms:.0f} ms")
    return 0


@subcommand("verify")
def _verify_parser(sub) -> None:
    p = sub.add_parser(
        "verify",
        help="check the paper's claims, or your own claims file (needs SymPy)",
        description=(
            "Re-derive the model and check claims against it: the paper's by default, a "
            "claims file of your own with --claims (format: README, 'Writing your own claims')."
        ),
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--seed", type=int, default=None, help="seed of the numeric second opinions (>= 0)"
    )
    p.add_argument(
        "--claims",
        action="append",
        default=[],
        metavar="FILE",
        help="a claims file (TOML) to check instead of the paper's; repeat for several",
    )
    p.add_argument("--with-paper", action="store_true", help="check the paper's claims too, first")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="check afresh: neither read nor fill the derive cache ($XDG_CACHE_HOME/wmr-sym/derive)",
    )
    p.add_argument(
        "--claim-timeout",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="time limit of one claim's check (default 60; 0 or inf: none; at most "
        f"{MAX_CLAIM_TIMEOUT:.0e} s otherwise); a claim that reaches it "
        "reads undecided; with --mutations, CPU seconds per check, past which the mutant is "
        "named and not judged",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress bar (shown on a terminal otherwise)"
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="processes checking claims (or, with --mutations, judging mutants) at once "
        "(default: the number of cores; the report is the same)",
    )
    p.add_argument(
        "--fail-on",
        default="",
        metavar="STATUSES",
        help="exit 1 when a claim has one of these statuses, comma-separated (e.g. fails,undecided)",
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument(
        "--objects", action="store_true", help="list the derived objects a claim may name"
    )
    what.add_argument(
        "--symbols", action="store_true", help="list the symbol names a claim may use"
    )
    what.add_argument(
        "--mutations",
        action="store_true",
        help="mutate the printed forms and stated conditions of the paper's claims (or of "
        "the given files; the paper's too with --with-paper) and print the checker's score "
        "(the paper's: 10 min on 2 shared cores; a line per claim on stderr as it is judged, "
        "unless --quiet)",
    )
    p.set_defaults(func=run_verify)


def _derive_tools():
    """The derive package's ``verify`` module (SymPy is imported only when it derives)."""
    from wmr_sym.app.tools import derive_module

    try:
        return derive_module("pipeline.verify")
    except ImportError as exc:
        raise UsageError(f"verify needs the derive package and SymPy ({exc})") from None


def run_verify(args: argparse.Namespace) -> int:
    verify = _derive_tools()
    seed = verify.SEED if args.seed is None else checks.seed(args.seed, "--seed")
    use_cache = not args.no_cache
    fail_on = _statuses(args.fail_on, verify.STATUSES)
    if args.objects or args.symbols:
        rows = verify.objects(use_cache) if args.objects else verify.symbols(use_cache)
        cols = (
            ("name", "shape", "needs", "meaning")
            if args.objects
            else ("name", "kind", "unit", "meaning")
        )
        print(json.dumps(rows, indent=2) if args.json else verify.table(rows, cols))
        return 0
    jobs = verify.default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: must be at least 1")
    timeout = claim_timeout(args.claim_timeout)
    if args.mutations:

        def progress(cid: str, outcomes: list, cpu: float) -> None:
            print(verify.mutation_progress(cid, outcomes, cpu), file=sys.stderr, flush=True)

        try:
            result = verify.mutation_report(
                seed,
                workers=jobs,
                timeout=timeout or None,
                progress=None if args.quiet else progress,
                paths=args.claims,
                with_paper=args.with_paper,
            )
        except Exception as exc:
            if isinstance(exc, verify.user_errors()):
                raise UsageError(str(exc)) from None
            raise
        if args.json:
            keys = ("mutants", "judged", "wrong", "equivalent", "caught", "caught_fraction")
            keys += ("category_scored", "category_right", "category_fraction")
            doc = {k: result[k] for k in keys}
            # the checks that stopped or timed out, named: (claim, change, {check: note})
            doc["stopped"] = [
                [o.mutant.claim_id, o.mutant.change, o.stopped] for o in result["stopped"]
            ]
            print(json.dumps(doc, indent=2))
        else:
            print(verify.mutation_text(result))
        return 0
    try:
        show = not args.quiet and sys.stderr.isatty()
        rows = verify.report_rows(
            args.claims, args.with_paper, seed, use_cache, timeout or None, show, jobs
        )
    except Exception as exc:
        if isinstance(exc, verify.user_errors()):
            raise UsageError(str(exc)) from None
        raise
    if args.json:
        print(json.dumps({"claims": rows}, indent=2))
    else:
        from wmr_sym.app.tools import derive_module

        table = derive_module("pipeline.report").table
        print(_fit_rule(table(rows, width=report_width())))
    return 1 if any(r["status"] in fail_on for r in rows) else 0


#: the longest finite --claim-timeout (s, 11.6 days): the timers take no more than this
#: safely on every platform (1e12 overflows time_t in setitimer); 0 or inf mean no limit
MAX_CLAIM_TIMEOUT = 1e6


def claim_timeout(value: float) -> float:
    """``--claim-timeout``'s seconds: 0 for no limit (0 or inf given); UsageError for a
    negative value, NaN, or a finite value above :data:`MAX_CLAIM_TIMEOUT`."""
    if value == float("inf"):
        return 0.0
    if not 0 <= value <= MAX_CLAIM_TIMEOUT:  # NaN too
        raise UsageError(
            f"--claim-timeout {value:g}: must be a number of seconds >= 0 and at most "
            f"{MAX_CLAIM_TIMEOUT:.0e} (0 or inf: no limit)"
        )
    return float(value)


def _statuses(text: str, known: tuple[str, ...]) -> set[str]:
    """The statuses of ``--fail-on`` (comma-separated, each one of ``known``)."""
    out = {t.strip() for t in text.split(",") if t.strip()}
    bad = sorted(out - set(known))
    if bad:
        raise UsageError(f"--fail-on: unknown status {bad[0]!r} (one of {', '.join(known)})")
    return out


# --------------------------------------------------------------------------------------
# derive: regenerate generated/ or a robot's folder (issue 18; the flags are derive's own)
# --------------------------------------------------------------------------------------
@subcommand("derive")
def _derive_parser(sub) -> None:
    p = sub.add_parser(
        "derive",
        help="regenerate the generated functions, or derive a robot file (needs SymPy)",
        description=(
            "Derive the model, the control laws and the claims report and write the CasADi "
            "functions, manifest and C controller: generated/ (the built-in robots), or one "
            "robot file's folder with --robot FILE --out DIR. Results are cached by content "
            "(derive sources, robot file, library versions) in $XDG_CACHE_HOME/wmr-sym/derive."
        ),
    )
    from wmr_sym.app.tools import derive_module

    try:
        derive_module("pipeline.main").add_arguments(p)
    except ImportError:  # no derive package: the command says so when run
        pass
    p.set_defaults(func=run_derive)


def run_derive(args: argparse.Namespace) -> int:
    from wmr_sym.app.tools import derive_module

    try:
        main_module = derive_module("pipeline.main")
    except ImportError as exc:
        raise UsageError(f"derive needs the derive package and SymPy ({exc})") from None
    return main_module.run(args)


def _fit_rule(text: str) -> str:
    """Shorten the table's horizontal rule to its longest line (it spans the whole width)."""
    lines = text.splitlines()
    longest = max((len(ln) for ln in lines if set(ln) != {"-"}), default=0)
    return "\n".join("-" * min(len(ln), longest) if ln and set(ln) == {"-"} else ln for ln in lines)


def report_width() -> int:
    """Width of the claims table: $COLUMNS, else the terminal's, else 100 (not a terminal)."""
    import shutil

    return shutil.get_terminal_size((100, 24)).columns


# --------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------
def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``wmr-sym`` parser with every subcommand, or only ``command``'s when it names one
    (what :func:`_run` builds for a command line that starts with it: a builder imports the
    runtime its choices list, e.g. ``simulate``'s back-ends, which ``derive`` never needs;
    the command's own parsing and help are the same either way)."""
    for mod in PLUGIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:  # the plugin exists but is broken: show it
                raise
    parser = _Parser(
        prog=PROG,
        description="Fareh et al.'s two-wheeled robot: simulate, reproduce the paper, verify.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    builders = SUBCOMMANDS if command not in SUBCOMMANDS else {command: SUBCOMMANDS[command]}
    for builder in builders.values():
        builder(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _warning_line(message, category, filename, lineno, line=None) -> str:
    """A warning as the CLI prints it: one line, ``wmr-sym: warning: ...`` (no source line)."""
    return f"{PROG}: warning: {' '.join(str(message).split())}\n"


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by Ctrl-C: a KeyboardInterrupt in its chain of causes
    (numpy reports one raised inside CasADi's ``DM.__array__`` as a SystemError from it)."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``wmr-sym``; returns the exit code. Warnings (a corrupt cache entry
    rebuilt, no compiler, ...) print as one line each while it runs."""
    shown = warnings.formatwarning
    warnings.formatwarning = _warning_line
    try:
        return _main(argv)
    finally:
        warnings.formatwarning = shown


@contextmanager
def _sigint_seen() -> Iterator[list[bool]]:
    """While the command runs, remember every SIGINT (and raise KeyboardInterrupt as
    Python's own handler does): a Ctrl-C that a library swallowed (CasADi inside a call it
    makes of it an error or nothing) still ends the command with exit 130. Python's handler
    only is replaced, in the main thread."""
    seen = [False]
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield seen
        return

    def on_sigint(signum, frame) -> None:
        seen[0] = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _main(argv: list[str] | None) -> int:
    with _sigint_seen() as seen:
        code = _run(argv)
    if seen[0] and code != 130:  # the command went on after a Ctrl-C a library swallowed
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return code


def _run(argv: list[str] | None) -> int:
    try:
        words = sys.argv[1:] if argv is None else argv
        parser = build_parser(words[0] if words else None)
        args = parser.parse_args(words)
        return int(args.func(args) or 0)
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # wmr-sym ... | head: the reader left; as Unix tools, quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error
        return 141  # 128 + SIGPIPE, as a shell reports it
    except Exception as exc:
        if _interrupted(exc):  # Ctrl-C inside a library call, which wrapped it (SystemError)
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130
        code = exit_code(exc)
        if code is None:
            raise
        source = getattr(exc, "source", "")
        where = f"{source}: " if source and source not in str(exc) else ""
        print(f"{PROG}: error: {where}{_one_line(exc)}", file=sys.stderr)
        return code


def _collector_off_for(words: list[str]) -> bool:
    """Does this command line run with the cyclic collector off for the whole process?
    ``derive`` and ``verify``: a bounded symbolic job of acyclic SymPy nodes, which pauses
    it anyway (:mod:`derive.process.collector`); restored after the derivation, the
    collector's first collection walked every object made meanwhile, just before the
    process ends: 0.17 s of CPU in ``derive --check`` (``gc.callbacks``), few instructions
    but a cache miss per object. Not ``verify --mutations``, whose thousands of checks
    leave cycles (a sampled run of 626 mutants peaked at 209 MB without the collector, 124
    MB with it), nor the other commands (simulations, sweeps, studies)."""
    return words[:1] in (["derive"], ["verify"]) and "--mutations" not in words


def entry() -> None:
    """The ``wmr-sym`` command (its console script, ``python -m wmr_sym.app.cli``): :func:`main`,
    then the process ends at once, its output flushed. A derivation leaves millions of SymPy
    nodes and a full cache: the interpreter's own teardown (a last collection over every
    object, then freeing each) cost ``derive --check`` 13 % of its CPU, for a process that
    has written everything and is about to vanish. Every file the commands write is closed
    by then (they write in ``with`` blocks), and their pools and workers have been joined.

    ``derive`` and ``verify`` run with the cyclic collector off from the start
    (:func:`_collector_off_for`)."""
    if _collector_off_for(sys.argv[1:]):
        import gc

        gc.disable()
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed pipe (``wmr-sym verify | head``): Python's own exit status then
        code = code or 120
    os._exit(code)


if __name__ == "__main__":
    entry()
