"""Benchmark of ``wmr-sym sweep`` as a whole process: runs/s against issue 34's target.

``wmr-sym bench --sweep`` writes a copy of the built-in ``sweep_paper_mc`` spec with
``runs`` = 100,000 (``--small``: 10,000), runs ``wmr-sym sweep SPEC --out FILE.parquet
--no-progress`` in a fresh Python process (its imports, planning, every chunk, the Parquet
file and the summary line included) after a 200-run warm-up process (which fills the
compiled-library cache, so compiling is not timed), and reports the child's wall time, its
CPU time (user + system, the operating system's accounting of the finished child), runs
per wall second and CPU microseconds per run.

The target (issue 34: at least 8,000 runs/s for 100k runs on 2 threads) is judged on the
measured wall-time runs/s; nothing asserts it. On a shared machine the wall time holds the
queue for the cores, so the bench also prints, labelled as an estimate, the runs/s the same
CPU time per run gives on the machine's cores when nothing else runs:
``cores / (CPU per run)`` (an upper bound: it takes the sweep's serial parts as overlapped).
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SPEC = "sweep_paper_mc"
RUNS = 100_000
SMALL_RUNS = 10_000
WARMUP_RUNS = 200
TARGETS = {"sweep_runs_per_s": (">=", 8000.0)}  # issue 34, 100k runs, 2 threads


def _spec_text(runs: int) -> str:
    """The built-in spec with ``runs`` replaced (everything else as shipped)."""
    from wmr_sym.run.sweep import builtin_spec_dir

    text = (builtin_spec_dir() / f"{SPEC}.toml").read_text()
    new, count = re.subn(r"(?m)^runs = \d+", f"runs = {int(runs)}", text)
    if count != 1:
        raise RuntimeError(f"bench --sweep: {SPEC}.toml has no single 'runs = N' line")
    return new


def _child(spec: Path, out: Path) -> tuple[float, float, str]:
    """(wall s, CPU s, its summary line) of one ``wmr-sym sweep`` process."""
    cmd = [sys.executable, "-m", "wmr_sym.app.cli", "sweep", str(spec), "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([*cmd, "--no-progress"], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"bench --sweep: {' '.join(cmd)} failed: {done.stderr.strip()[-300:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout.strip().splitlines()[-1].split(" -> ")[0]


def run_sweep_bench(
    small: bool = False, progress: bool = False, runs: int | None = None
) -> dict[str, Any]:
    """The whole-process figures of one sweep of ``runs`` runs (default :data:`RUNS`,
    ``small``: :data:`SMALL_RUNS`); a JSON-serialisable dict."""
    from wmr_sym.run.batch import n_cores

    runs = int(runs or (SMALL_RUNS if small else RUNS))
    say = (lambda *a: print(*a, file=sys.stderr, flush=True)) if progress else (lambda *a: None)
    cores = n_cores()
    with tempfile.TemporaryDirectory(prefix="wmr-bench-sweep-") as tmp:
        folder = Path(tmp)
        warm, spec = folder / "warmup.toml", folder / "bench.toml"
        warm.write_text(_spec_text(WARMUP_RUNS))
        spec.write_text(_spec_text(runs))
        say(f"sweep warm-up ({WARMUP_RUNS} runs, compiles if the cache is cold) ...")
        _child(warm, folder / "warmup.parquet")
        load0 = os.getloadavg()
        say(f"sweep of {runs:,} runs, whole process ...")
        wall, cpu, line = _child(spec, folder / "bench.parquet")
        load1 = os.getloadavg()
    res: dict[str, Any] = {
        "spec": f"{SPEC} with runs = {runs}",
        "runs": runs,
        "wall_s": wall,
        "cpu_s": cpu,
        "sweep_runs_per_s": runs / wall,
        "cpu_us_per_run": 1e6 * cpu / runs,
        "estimate_free_cores_runs_per_s": cores * runs / cpu,
        "summary": line,
        "machine": {
            "cores": cores,
            "loadavg_start": list(load0),
            "loadavg_end": list(load1),
        },
    }
    res["targets"] = {
        k: {"target": f"{op} {v:g}", "value": res[k], "met": res[k] >= v}
        for k, (op, v) in TARGETS.items()
    }
    return res


def format_sweep(res: dict[str, Any]) -> str:
    """The figures as plain text, then the target."""
    m = res["machine"]
    return "\n".join(
        [
            f"wmr-sym sweep, whole process ({res['spec']}, {m['cores']} threads): "
            f"{res['wall_s']:.2f} s wall, {res['cpu_s']:.2f} s CPU (user + system) -> "
            f"{res['sweep_runs_per_s']:,.0f} runs/s, {res['cpu_us_per_run']:.0f} us of CPU per run",
            f"estimate, not a measurement: {m['cores']} free cores at this CPU per run give at "
            f"most {res['estimate_free_cores_runs_per_s']:,.0f} runs/s",
            f"the sweep: {res['summary']}",
            f"load average at start/end: {m['loadavg_start'][0]:.2f} / "
            f"{m['loadavg_end'][0]:.2f} on {m['cores']} cores",
            "targets: "
            + "; ".join(
                f"{k} {t['target']}: {t['value']:.4g} {'met' if t['met'] else 'MISSED'}"
                for k, t in res["targets"].items()
            ),
        ]
    )
