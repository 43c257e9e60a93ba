"""Benchmark of ``wmr-sym sweep`` as a whole process: runs/s against issue 34's target.

``wmr-sym bench --sweep`` writes a copy of the built-in ``sweep_paper_mc`` spec with
``runs`` = 100,000 (``--small``: 10,000), runs ``wmr-sym sweep SPEC --out FILE.parquet
--no-progress`` in a fresh Python process (its imports, planning, every chunk, the Parquet
file and the summary line included) after a 200-run warm-up process (which fills the
compiled-library cache, so compiling is not timed), and reports the child's wall time, its
CPU time (user + system, the operating system's accounting of the finished child), runs
per wall second and CPU microseconds per run.

In the same bench the batch that sweep runs is timed in this process too (``Batch.run_raw``
on the spec's first :data:`IN_PROCESS_RUNS` runs, as the sweep plans them, all cores): its
CPU per run is what the process would cost if imports, planning, chunks and the Parquet
file were free. The sweep process and the batch in process take turns, :data:`ROUNDS`
times; the figures are each one's round with the least CPU (on a shared machine one
process's CPU per run moved by a quarter between two rounds at load 7).

The target is a ratio (nothing asserts it): issue 34's 8,000 runs/s on 2 threads is
2 / 8,000 s = 250 us of CPU per run, written where its batch target was 180 us per run, so
the whole process may cost at most 250 / 180 = 1.39x the CPU per run of the batch it runs
(:data:`SWEEP_BATCH_RATIO`), measured here on the same machine. The batch's own speed is
judged by ``wmr-sym bench`` against its floor. The issue's absolute 8,000 runs/s is printed
beside, on the measured wall time; on a shared machine the wall time holds the queue for the
cores, so the bench also prints, labelled as an estimate, the runs/s the same CPU time per
run gives on the machine's cores when nothing else runs: ``cores / (CPU per run)`` (an upper
bound: it takes the sweep's serial parts as overlapped).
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

from wmr_sym.app.bench import judged, verdict_line

SPEC = "sweep_paper_mc"
RUNS = 100_000
SMALL_RUNS = 10_000
WARMUP_RUNS = 200
IN_PROCESS_RUNS = 5_000  # the spec's first runs timed in this process (Batch.run_raw)
ROUNDS = 2  # the sweep process and the batch in process, alternated: the least CPU of each
#: issue 34: 8,000 runs/s on 2 threads = 250 us of CPU per run, beside its batch target of
#: 180 us per run: the process may add 250 / 180 - 1 = 39 % to the batch it runs
SWEEP_BATCH_RATIO = (2 / 8000.0) / 180e-6
TARGETS = {"sweep_cpu_ratio": ("<=", SWEEP_BATCH_RATIO)}
DERIVATION = (
    "issue 34: 8,000 runs/s on 2 threads is 2 / 8,000 s = 250 us of CPU per run, beside its "
    "batch target of 180 us: the whole process <= 250 / 180 = 1.39x the CPU per run of the "
    "batch it runs, timed in the bench's own process on the same machine"
)
ABSOLUTE = {"sweep_runs_per_s": (">=", 8000.0)}  # issue 34, 100k runs, 2 threads, wall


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
        children, batches = [], []
        for k in range(ROUNDS):  # the process and its batch take turns; best of each
            say(f"sweep of {runs:,} runs, whole process (round {k + 1} of {ROUNDS}) ...")
            children.append(_child(spec, folder / "bench.parquet"))
            say(f"the same spec's batch in this process ({min(runs, IN_PROCESS_RUNS):,} runs) ...")
            batches.append(in_process(spec, min(runs, IN_PROCESS_RUNS)))
        load1 = os.getloadavg()
    wall, cpu, line = min(children, key=lambda c: c[1])
    batch = min(batches, key=lambda b: b["cpu_s_per_run"])
    res: dict[str, Any] = {
        "spec": f"{SPEC} with runs = {runs}",
        "rounds": ROUNDS,
        "runs": runs,
        "wall_s": wall,
        "cpu_s": cpu,
        "sweep_runs_per_s": runs / wall,
        "cpu_us_per_run": 1e6 * cpu / runs,
        "estimate_free_cores_runs_per_s": cores * runs / cpu,
        "summary": line,
        "batch_in_process": batch,
        "sweep_cpu_ratio": (cpu / runs) / batch["cpu_s_per_run"],
        "sweep_wall_ratio": (runs / wall) / batch["runs_per_s"],
        "machine": {
            "cores": cores,
            "loadavg_start": list(load0),
            "loadavg_end": list(load1),
        },
    }
    res["targets"] = judged(res, TARGETS)
    res["absolute_targets"] = judged(res, ABSOLUTE)
    return res


def in_process(path: Path, runs: int) -> dict[str, Any]:
    """CPU and wall time of the batch of the sweep spec at ``path`` in this process: its
    first ``runs`` runs as the sweep plans them, through the sweep's batch
    (``Batch.run_raw``, all cores, in the spec's chunks), after a warm-up of 64 runs (loads
    the library)."""
    from wmr_sym.run import sweep as sw
    from wmr_sym.run.batch import batch_for

    spec = sw.load_spec(path)
    pl = sw.plan(spec)
    b = batch_for(pl.scenario, **sw._batch_kwargs(spec))

    def run(lo: int, hi: int) -> None:
        inp = pl.chunk(lo, hi)
        X0, P = b.inputs(inp.initial, inp.plant, inp.gains)
        b.run_raw(X0, P, spec.tol)

    run(0, min(64, runs))
    c0, t0 = time.process_time(), time.perf_counter()
    chunk = max(1, spec.chunk)
    for lo in range(0, runs, chunk):
        run(lo, min(lo + chunk, runs))
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    return {"runs": runs, "cpu_s_per_run": cpu / runs, "runs_per_s": runs / wall}


def format_sweep(res: dict[str, Any]) -> str:
    """The figures as plain text, then the target."""
    m, b = res["machine"], res["batch_in_process"]
    return "\n".join(
        [
            f"wmr-sym sweep, whole process ({res['spec']}, {m['cores']} threads; the round "
            f"with the least CPU of {res['rounds']}): "
            f"{res['wall_s']:.2f} s wall, {res['cpu_s']:.2f} s CPU (user + system) -> "
            f"{res['sweep_runs_per_s']:,.0f} runs/s, {res['cpu_us_per_run']:.0f} us of CPU per run",
            f"estimate, not a measurement: {m['cores']} free cores at this CPU per run give at "
            f"most {res['estimate_free_cores_runs_per_s']:,.0f} runs/s",
            f"the sweep: {res['summary']}",
            f"its batch in this process ({b['runs']:,} of its runs, {m['cores']} threads): "
            f"{1e6 * b['cpu_s_per_run']:.0f} us of CPU per run, {b['runs_per_s']:,.0f} runs/s; "
            f"the whole process {res['sweep_cpu_ratio']:.2f}x its CPU per run, "
            f"{res['sweep_wall_ratio']:.2f}x its runs/s",
            f"load average at start/end: {m['loadavg_start'][0]:.2f} / "
            f"{m['loadavg_end'][0]:.2f} on {m['cores']} cores",
            verdict_line("targets", res["targets"]),
            f"  sweep_cpu_ratio: {DERIVATION}",
            verdict_line(
                "the issue's absolute figure (written on its machine; shown, not judged here)",
                res["absolute_targets"],
            ),
        ]
    )
