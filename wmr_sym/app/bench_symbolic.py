"""The symbolic benchmark: derive, verify and a new robot, as ratios to the textbook derivation.

``wmr-sym bench --symbolic`` times whole commands in fresh processes (what a user waits for
after an edit): ``wmr-sym derive --check``, ``wmr-sym verify --json`` with an empty derive
cache (cold) and again with the cache the cold run filled (warm), ``verify --objects`` and
``verify --symbols`` (cold), and ``wmr-sym derive --robot fareh_loaded`` (wheel spin inertia and a
payload) into a scratch folder, cold. Each round runs the **baseline** first, the textbook
derivation a user would write without the toolkit (:mod:`derive.baseline.textbook`: Lagrange,
Christoffel symbols, projection on S, for the paper's robot), then every task, then the
baseline again, so each task's time is divided by the baseline of its own round (the mean of
its two runs); the median ratio over the rounds is compared with the target. An empty cache is a new ``XDG_CACHE_HOME`` folder (the compiled
libraries keep ``WMR_SYM_CACHE``, untouched). Nothing here imports SymPy: every figure is a
subprocess, as the user runs it.

The ratios are of **CPU time** (user + system of the command's process and of every process
it waited for, e.g. derive's workers: ``getrusage(RUSAGE_CHILDREN)`` around it), not of wall
time. On a shared machine a process waits for a core as long as the load says, and the
wait is no work of the command: measured on this project's 2-core machine at load 12, the
baseline took 11.5 s of wall time for 1.1 s of CPU, ``import sympy`` alone 4.4 s for 0.4
s. A wall-time ratio there measures the queue (and how many cores a task uses against
one for the baseline), so its verdict flips with the load; the CPU ratio is the work, the
same quiet and loaded. The wall times are reported beside it.

The judged commands run in **one process** (``--jobs 1``), as the baseline does. Their
files and reports do not depend on ``--jobs``, but their CPU time does, on a machine whose
cores share one physical core's resources: on this project's 2-core VM, ``derive --check``
took 5.41 s of CPU with its default 2 processes, 4.53 s with ``--jobs 1``, and 4.48 s with
its 2 processes pinned to one core (``taskset -c 0``; medians of 8 interleaved rounds). The
2 processes do the same work; the 19 % is the cores slowing each other down, which a
single-process baseline never pays. How much it is depends on the machine and on what else
runs on it, so a ratio that counted it would flip with them. The default command, all
cores, is timed once per round beside the judged one: its CPU and wall time are shown, not
judged (the wall time is what a user waits for on a quiet machine).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: task -> the target: at most this many times the baseline of the same round
#: (``derive_check``: issue 34's 3x; issue 33's was 4x)
TARGETS: dict[str, float] = {
    "derive_check": 3.0,
    "verify_cold": 3.0,
    "verify_warm": 0.5,
    "verify_objects": 0.3,
    "verify_symbols": 0.3,
    "robot_cold": 2.0,
}
#: shown beside the judged tasks, not judged: the default command on every core
SHOWN = ("derive_check_all_cores",)
#: the judged commands' process count: one, as the baseline (see the module's docstring)
ONE_PROCESS = ["--jobs", "1"]
LABELS = {
    "baseline": "textbook derivation (M, C, S, Mbar, Cbar by Lagrange + Christoffel)",
    "derive_check": "wmr-sym derive --check (cold cache)",
    "verify_cold": "wmr-sym verify --json, the paper's claims (cold cache)",
    "verify_warm": "wmr-sym verify --json again (warm: nothing changed)",
    "verify_objects": "wmr-sym verify --objects (cold cache)",
    "verify_symbols": "wmr-sym verify --symbols (cold cache)",
    "robot_cold": "wmr-sym derive --robot fareh_loaded --out DIR (cold cache)",
    "derive_check_all_cores": "wmr-sym derive --check, default --jobs (cold; shown, not judged)",
}


def _cli() -> list[str]:
    """The ``wmr-sym`` command as this interpreter runs it (checkout or install)."""
    return [sys.executable, "-m", "wmr_sym.app.cli"]


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's terminated, waited-for children."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _run(cmd: list[str], cache: Path) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of ``cmd`` in a fresh process with ``XDG_CACHE_HOME=cache``
    (CPU: the process and every process it waited for; nothing else runs meanwhile)."""
    env = {**os.environ, "XDG_CACHE_HOME": str(cache)}
    cpu0, t0 = _children_cpu(), time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    dt, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if out.returncode != 0:
        tail = " ".join(out.stderr.split()[-30:])
        raise RuntimeError(f"{' '.join(cmd[-4:])} failed (exit {out.returncode}): {tail}")
    return cpu, dt


def _round(scratch: Path, i: int) -> dict[str, tuple[float, float]]:
    """One round: the baseline, every task (each cold task with a new empty cache), the
    baseline again; the round's baseline is the mean of its two runs (see :func:`_mean`)."""
    from wmr_sym.app.tools import derive_package

    cli = _cli()
    one = ONE_PROCESS
    fresh = [scratch / f"r{i}-{n}" for n in ("check", "verify", "robot", "check-all")]
    baseline = [sys.executable, "-m", f"{derive_package()}.baseline.textbook"]
    first = _run(baseline, scratch / f"r{i}-baseline")
    t = {}
    t["derive_check"] = _run([*cli, "derive", "--check", "--quiet", *one], fresh[0])
    t["verify_cold"] = _run([*cli, "verify", "--json", *one], fresh[1])
    t["verify_warm"] = _run([*cli, "verify", "--json", *one], fresh[1])
    # cold: each with an empty derive cache of its own (they read generated/vocabulary.json)
    t["verify_objects"] = _run([*cli, "verify", "--objects"], scratch / f"r{i}-objects")
    t["verify_symbols"] = _run([*cli, "verify", "--symbols"], scratch / f"r{i}-symbols")
    out = scratch / f"r{i}-robot-out"
    t["robot_cold"] = _run(
        [*cli, "derive", "--robot", "fareh_loaded", "--out", str(out), "--quiet", *one], fresh[2]
    )
    t["derive_check_all_cores"] = _run([*cli, "derive", "--check", "--quiet"], fresh[3])
    t["baseline"] = _mean(first, _run(baseline, scratch / f"r{i}-baseline-end"))
    return t


def _mean(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """The (CPU, wall) mean of the baseline's two runs of a round, one before its tasks and
    one after. The baseline is the shortest command of the round (1-1.7 s of CPU), and the
    CPU time of a run that short scattered most: 12 runs in a row on this project's 2-core
    VM, quiet, read 0.95-1.67 s for the same 5.15-5.17 G instructions (cachegrind, hash
    seeds 0 and 1), against 3.21-3.74 s for ``derive --check`` in the same rounds. One
    baseline run per round divided every task of the round by that scatter; the mean of
    two runs that bracket the tasks halves its variance and follows a machine whose speed
    drifts during the round."""
    return (a[0] + b[0]) / 2, (a[1] + b[1]) / 2


def run_symbolic(small: bool = False, progress: bool = False) -> dict[str, Any]:
    """Every figure (seconds and ratios to the baseline), ``rounds`` rounds interleaved."""
    rounds = 1 if small else 3
    load0 = os.getloadavg()
    times: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory(prefix="wmr-sym-bench-") as tmp:
        for i in range(rounds):
            if progress:
                print(f"symbolic round {i + 1}/{rounds} ...", file=sys.stderr, flush=True)
            times.append(_round(Path(tmp), i))
    shown = [*TARGETS, *SHOWN]
    per_round = {k: [t[k][0] / t["baseline"][0] for t in times] for k in shown}
    ratios = {k: statistics.median(v) for k, v in per_round.items()}
    wall = {k: statistics.median(t[k][1] / t["baseline"][1] for t in times) for k in shown}
    return {
        "rounds": rounds,
        "seconds": {k: statistics.median(t[k][0] for t in times) for k in LABELS},  # CPU
        "wall_seconds": {k: statistics.median(t[k][1] for t in times) for k in LABELS},
        "ratios": ratios,  # of CPU time: judged (SHOWN's only shown)
        # the rounds' own ratios, lowest and highest: how far the machine moved the median
        "ratio_range": {k: [min(v), max(v)] for k, v in per_round.items()},
        "wall_ratios": wall,  # of wall time: shown, not judged (it moves with the load)
        "targets": {
            k: {
                "target": f"<= {v:g}x",
                "value": ratios[k],
                "met": ratios[k] <= v,
                # some rounds met it and some did not: the verdict is the machine's noise
                "split": min(per_round[k]) <= v < max(per_round[k]),
            }
            for k, v in TARGETS.items()
        },
        "loadavg_start": list(load0),
        "loadavg_end": list(os.getloadavg()),
        "cores": os.cpu_count(),
    }


def format_symbolic(res: dict[str, Any]) -> str:
    """The figures as plain text: each task's median time, its ratio and its target."""
    s, r, rr = res["seconds"], res["ratios"], res["ratio_range"]
    ws, wr = res["wall_seconds"], res["wall_ratios"]
    lines = [
        f"symbolic side: median of {res['rounds']} round(s), each task in a fresh process "
        "(judged: one process, --jobs 1, as the baseline), its CPU time divided by the "
        "baseline's of its round (the rounds' lowest and highest ratio beside it; wall time "
        "beside that, not judged)",
        f"{'task':<64} {'CPU':>8} {'x base':>7} {'rounds':>11}  {'wall':>8} {'x base':>7}  target",
        f"{LABELS['baseline']:<64} {s['baseline']:>6.2f} s {1:>7.2f} {'':>11}  "
        f"{ws['baseline']:>6.2f} s {1:>7.2f}",
    ]

    def row(k: str) -> str:
        span = f"{rr[k][0]:.2f}-{rr[k][1]:.2f}"
        return (
            f"{LABELS[k]:<64} {s[k]:>6.2f} s {r[k]:>7.2f} {span:>11}  {ws[k]:>6.2f} s "
            f"{wr[k]:>7.2f}  "
        )

    for k, t in res["targets"].items():
        verdict = "met" if t["met"] else "MISSED"
        if t["split"]:
            verdict += " (the rounds fall on both sides: within the machine's noise)"
        lines.append(row(k) + f"{t['target']} {verdict}")
    for k in SHOWN:
        lines.append(row(k) + "shown, not judged")
    lines.append(
        f"load average at start/end: {res['loadavg_start'][0]:.2f} / "
        f"{res['loadavg_end'][0]:.2f} on {res['cores']} cores"
    )
    return "\n".join(lines)
