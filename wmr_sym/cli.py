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

import argparse
import importlib
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from wmr_sym import checks
from wmr_sym._load import GeneratedFileError
from wmr_sym.checks import InputError
from wmr_sym.scenario import (
    POINTS,
    SCHEMA,
    VARIANTS,
    ScenarioError,
    bare_names,
    builtin_names,
    parse_set,
)
from wmr_sym.sim import BACKENDS, DivergenceError
from wmr_sym.sweep import add_bench_parser, add_sweep_parser

PROG = "wmr-sym"
CONVERGED_TOL = 1e-3  # a run "converges" when |e(t_final)| < this, componentwise


class UsageError(Exception):
    """Bad command line (argparse's complaints, bad --set syntax, unwritable output)."""


#: exception class -> exit code; checked in order, the first match wins.
EXIT_CODES: list[tuple[type[BaseException], int]] = [
    (UsageError, 2),
    (ScenarioError, 2),
    (InputError, 2),
    (DivergenceError, 3),
    (GeneratedFileError, 1),
]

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
    if positional:
        p.add_argument(
            "scenario",
            metavar="SCENARIO",
            help=f"built-in scenario ({', '.join(builtin_names())}) or path to a TOML file",
        )
    p.add_argument("--variant", choices=VARIANTS, help="control law (default: the scenario's)")
    p.add_argument("--point", choices=POINTS, help="tracked point (default: the scenario's)")
    add_set_argument(p)


def _set_help() -> str:
    """The --set help, listing every bare name the scenario schema accepts."""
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


SET_HELP = _set_help()


def add_set_argument(p: argparse.ArgumentParser, help: str = SET_HELP) -> None:
    """--set NAME=VALUE, repeatable, collected in ``args.overrides``."""
    p.add_argument(
        "--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[], help=help
    )


def scenario_from_args(args: argparse.Namespace, scenario: str | None = None):
    """The validated Scenario that ``args`` (see :func:`add_scenario_arguments`) describe."""
    from wmr_sym.sim import prepare

    overrides = parse_set(args.overrides)
    return prepare(scenario or args.scenario, args.variant, args.point, overrides, origin="--set")


def _fmt(values, digits: int = 4) -> str:
    return "[" + ", ".join(f"{v: .{digits}g}" for v in values) + "]"


def _write(path: Path, text: str) -> None:
    """Write ``text`` to ``path``; ``-`` is standard output."""
    if str(path) == checks.STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


# --------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------
@subcommand("simulate")
def _simulate_parser(sub) -> None:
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
    p.set_defaults(func=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    from wmr_sym.sim import simulate

    outputs = [(flag, path) for flag, path in (("--json", args.json), ("--csv", args.csv)) if path]
    if sum(str(path) == checks.STDOUT for _, path in outputs) > 1:
        raise UsageError("--json - and --csv -: only one output can go to standard output")
    for flag, path in outputs:  # before the run, not after it
        checks.writable_file(path, flag)
    sc = scenario_from_args(args)
    t0 = time.perf_counter()
    res = simulate(sc, backend=args.backend)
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
    print("\n".join(lines), file=info)
    if args.json:
        _write(args.json, json.dumps(summary, indent=2) + "\n")
    if args.csv:
        _write(args.csv, res.to_csv())
    return 0


def _nmpc_line(n: dict) -> str:
    ms = n["solve_ms"]
    return (
        f"  nmpc: {n['solves']} solves, {n['failures']} failed; solve time median "
        f"{ms['median']:.2f} ms, p95 {ms['p95']:.2f} ms, max {ms['max']:.2f} ms; IPOPT "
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
        description="Run one scenario and draw the robot (body, wheels, C_c, C_0), the "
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
    from wmr_sym.animate import FORMATS, animate
    from wmr_sym.sim import simulate

    if args.out.suffix.lower() not in FORMATS:
        raise UsageError(f"--out {args.out}: unknown extension; use .gif or .mp4")
    checks.writable_file(args.out, "--out")
    sc = scenario_from_args(args)
    t0 = time.perf_counter()
    res = simulate(sc)
    path = animate(res, args.out, fps=args.fps, frames=args.frames)
    print(f"{path} ({args.frames} frames at {args.fps} fps, {time.perf_counter() - t0:.1f} s)")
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


def run_paper(args: argparse.Namespace) -> int:
    from wmr_sym import plots
    from wmr_sym.sim import prepare, simulate

    out: Path = checks.writable_folder(args.out, "--out")
    base = prepare(args.scenario, overrides=parse_set(args.overrides), origin="--set")
    t_all = time.perf_counter()
    results, rows = {}, []
    skip = args.no_nmpc and base.sim["variant"] != "nmpc"
    variants = [v for v in VARIANTS if not (v == "nmpc" and skip)]
    for variant in variants:
        for point in POINTS:
            t0 = time.perf_counter()
            res = simulate(base, variant=variant, point=point)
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
# verify
# --------------------------------------------------------------------------------------
subcommand("sweep")(add_sweep_parser)
subcommand("bench")(add_bench_parser)


# --------------------------------------------------------------------------------------
# study (issue 12; the studies themselves: wmr_sym.study, wmr_sym/studies/*.toml)
# --------------------------------------------------------------------------------------
STUDY_HELP = {  # measured on 2 cores, empty compiled-library cache (README, "Studies")
    "roa": "region of attraction: outcome over the initial heading error x along-track and x "
    "lateral offset, per law x point, with and without a 20 N m limit (full ~100 s, --small "
    "~25 s)",
    "torque": "error and peak torque against the torque limit and the gains, and the laws x "
    "criteria table (full ~65 s, --small ~25 s)",
    "mismatch": "the controller on the paper robot, fareh_loaded and +-10/20 % parameter "
    "error: final and RMS error per law (full ~45 s, --small ~45 s)",
}


@subcommand("study")
def _study_parser(sub) -> None:
    p = sub.add_parser(
        "study",
        help="built-in studies (roa, torque, mismatch) -> Parquet table, PNG figures, summary.md",
        description="Run a built-in study (a sweep spec per structure in wmr_sym/studies/NAME.toml "
        "plus its figures) and write into DIR its table NAME.parquet, figures (PNG), CSV tables "
        "and summary.md with the headline numbers and the wall time. Studies: "
        + "; ".join(f"{k}: {v}" for k, v in STUDY_HELP.items()),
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
    p.set_defaults(func=run_study_command)


def run_study_command(args: argparse.Namespace) -> int:
    from wmr_sym.study import check_name, run_study

    check_name(args.name)  # bad input first: one line naming it, exit 2
    checks.scheduler_address(args.scheduler)
    checks.writable_folder(args.out, "--out")
    progress = not args.quiet and sys.stderr.isatty()
    try:
        res = run_study(args.name, args.out, args.small, args.scheduler, progress=progress)
    except OSError as exc:  # a scheduler that cannot be reached, a full disk
        where = f"--scheduler {args.scheduler}" if args.scheduler else f"--out {args.out}"
        raise InputError(f"{where}: {exc.strerror or exc}") from None
    if not args.quiet:
        print(f"{res.n_runs} runs in {res.total_s:.1f} s -> {res.summary}")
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
        help="mutate the paper's printed forms and print the checker's score (a few minutes)",
    )
    p.set_defaults(func=run_verify)


def run_verify(args: argparse.Namespace) -> int:
    from wmr_sym.tools import derive_module

    try:
        verify = derive_module("verify")
        ClaimCheckError = derive_module("checker").ClaimCheckError  # noqa: N806
        ClaimFileError = derive_module("claimfile").ClaimFileError  # noqa: N806
        ExpressionError = derive_module("reader").ExpressionError  # noqa: N806
    except ImportError as exc:
        raise UsageError(f"verify needs the derive package and SymPy ({exc})") from None

    seed = verify.SEED if args.seed is None else checks.seed(args.seed, "--seed")
    fail_on = _statuses(args.fail_on, derive_module("checker").ORDER)
    if args.objects or args.symbols:
        rows = verify.objects() if args.objects else verify.symbols()
        cols = (
            ("name", "shape", "needs", "meaning")
            if args.objects
            else ("name", "kind", "unit", "meaning")
        )
        print(json.dumps(rows, indent=2) if args.json else verify.table(rows, cols))
        return 0
    if args.mutations:
        result = verify.mutation_report(seed, workers=min(2, os.cpu_count() or 1))
        if args.json:
            keys = ("mutants", "wrong", "equivalent", "caught", "caught_fraction")
            keys += ("category_scored", "category_right", "category_fraction")
            print(json.dumps({k: result[k] for k in keys}, indent=2))
        else:
            print(verify.mutation_text(result))
        return 0
    try:
        claims = verify.report(args.claims, args.with_paper, seed)
    except (ClaimFileError, ExpressionError, ClaimCheckError) as exc:
        raise UsageError(str(exc)) from None
    rows = [c.as_dict() for c in claims]
    if args.json:
        print(json.dumps({"claims": rows}, indent=2))
    else:
        table = derive_module("report").table

        print(_fit_rule(table(rows, width=report_width())))
    return 1 if any(r["status"] in fail_on for r in rows) else 0


def _statuses(text: str, known: tuple[str, ...]) -> set[str]:
    """The statuses of ``--fail-on`` (comma-separated, each one of ``known``)."""
    out = {t.strip() for t in text.split(",") if t.strip()}
    bad = sorted(out - set(known))
    if bad:
        raise UsageError(f"--fail-on: unknown status {bad[0]!r} (one of {', '.join(known)})")
    return out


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
def build_parser() -> argparse.ArgumentParser:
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
    for builder in SUBCOMMANDS.values():
        builder(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``wmr-sym``; returns the exit code."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        for cls, code in EXIT_CODES:
            if isinstance(exc, cls):
                source = getattr(exc, "source", "")
                where = f"{source}: " if source and source not in str(exc) else ""
                print(f"{PROG}: error: {where}{_one_line(exc)}", file=sys.stderr)
                return code
        raise


if __name__ == "__main__":
    sys.exit(main())
