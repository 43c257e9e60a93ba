"""Benchmark: the public ``simulate()`` against the loop a user would write, and batch throughput.

Everything is measured in one run, the paths interleaved (A, headline, A, headline, ...),
at tolerances fixed here in advance, on the paper scenario (Section V: variant kanayama,
point com, 20 s, 2001 output points), every answer checked against one reference
(CVODES on the VM at rtol = atol = 1e-12):

* **A**, what a user writes without this toolkit: the closed loop as a scalar numpy/math
  right-hand side typed from the paper's equations (reduced dynamics (10), kinematics (7),
  Kanayama's law and (18)) and ``scipy.integrate.solve_ivp`` with ``t_eval`` on the grid:
  LSODA (the loop is stiff) and, second line, the default RK45, both at rtol = atol = 1e-9.
* **headline**: ``wmr_sym.simulate('paper', variant='kanayama', point='com',
  backend='compiled').state``, the whole public call (scenario, compiled RODAS4, its error
  estimate) plus the trajectory on the output grid, which the result computes on first
  access and which path A produces too; the call alone (lazy) and the call followed by
  ``summary()`` (its figures, reduced from e and tau on the grid) are reported beside it.
* **VM**: ``simulate('paper')`` (CVODES on the CasADi VM, tol 1e-10), the whole call.
* first call in a fresh process with a warm compile cache, and ``import wmr_sym``.
* **NMPC**: its solve times against its sampling period in this one process (nothing
  else of the bench runs then): ``simulate('paper', variant='nmpc', point='axle')``
  under |tau| <= 20 N m and wheel speeds <= 50 rad/s (:data:`NMPC`), median, p95, max of
  the solve time and the solves longer than the period (missed periods).
* **batch**: Monte-Carlo runs per second of :mod:`wmr_sym.run.batch` (RODAS4 with its per-run
  error estimate) at 1 and 2 threads on the 20 s paper run, and the final-state error of
  a sample of its rows against CVODES at 1e-12.
* **batch against its floor**: ``Batch.run``'s CPU per run on one thread at t_final 20 s and
  80 s against the same compiled RODAS4 steps run alone in their C loop, one run at a time
  (fine run; fine and step-doubled run), interleaved, CPU time of this process
  (:func:`floor_figures`); the floor's final states must equal the batch's (the batch
  takes the same steps 8 (AVX-512) or 4 (AVX2) runs at once, :mod:`wmr_sym.integrate.lanes`,
  each lane bit for bit the scalar step, so it can run below this floor).

The speed targets are printed with the figures; nothing here asserts them. The batch's
and the summary's are ratios to a figure measured in the same rounds (:data:`DERIVATIONS`
says how each follows from the issue's absolute one, :data:`ABSOLUTE` holds those, printed
beside): an absolute time written on another machine is met or missed with that machine's
speed, a ratio to this machine's own floor is not.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

ACCURACY = 1e-6  # max |x_f - x_ref| over [x, y, phi, v, omega] at t_final
TOL_A = 1e-9  # rtol = atol of the user's solve_ivp loop, fixed in advance
HEADLINE = {"variant": "kanayama", "point": "com", "backend": "compiled"}
#: the NMPC run whose solve times the bench measures (t_final: 4 s, --small 1 s)
NMPC = {"variant": "nmpc", "point": "axle", "tau_max": 20.0, "wheel_speed_max": 50.0}
#: issue 34's batch targets were written on its machine, where hand-written C taking the
#: batch's fine steps without metrics ran in 146 us (t_final 20 s): 180 us there is
#: 180 / 146 = 1.23x that floor. At 80 s ("cost growing with steps") the same ratio. Here
#: they are judged against the floor this bench measures in the same rounds (the same
#: compiled fine steps alone, :func:`floor_figures`), so they mean the same on any machine.
BATCH_FLOOR_RATIO = 180.0 / 146.0
#: issue 18's 0.2 ms for what summary() adds was met (0.19 ms) when the call alone took
#: 0.262 ms on that machine: 0.2 / 0.262 = 0.76x the call alone, timed in the same rounds.
SUMMARY_CALL_RATIO = 0.2 / 0.262
TARGETS = {
    "headline_ms": ("<=", 1.0),
    "summary_added_ratio": ("<=", SUMMARY_CALL_RATIO),  # summary()'s added time / the call
    "ratio_lsoda": (">=", 60.0),
    "headline_error": ("<=", ACCURACY),
    "first_call_ms": ("<=", 50.0),
    "batch_runs_per_s_2threads": (">=", 2500.0),
    "batch_max_error": ("<=", ACCURACY),
    "batch_tfinal_scaling": (">=", 1.0),  # runs/s x t_final at 40 s over that at 10 s
    "batch_floor_ratio_20s": ("<=", BATCH_FLOOR_RATIO),  # Batch.run / fine floor, 1 thread
    "batch_floor_ratio_80s": ("<=", BATCH_FLOOR_RATIO),
}
#: how each ratio target is derived (printed with the verdicts)
DERIVATIONS = {
    "summary_added_ratio": (
        "issue 18: summary() adds <= 0.2 ms, met at 0.19 ms beside a 0.262 ms call alone "
        "on its machine: <= 0.2 / 0.262 = 0.76x the call alone timed in the same rounds"
    ),
    "batch_floor_ratio_20s": (
        "issue 34: Batch.run <= 180 us per run where hand-written C took the same fine "
        "steps in 146 us: <= 180 / 146 = 1.23x the fine-step floor measured in the same rounds"
    ),
    "batch_floor_ratio_80s": (
        "issue 34: at 80 s cost grows with steps, not samples: the same 1.23x of the floor"
    ),
}
#: the issues' absolute figures, written on their machines: printed beside the ratios,
#: not this machine's verdict (this machine's floor is not theirs)
ABSOLUTE = {
    "summary_added_ms": ("<=", 0.2),  # issue 18
    "batch_cpu_us_20s": ("<=", 180.0),  # issue 34 (its floor: 146 us)
    "batch_cpu_us_80s": ("<=", 560.0),
}
MOONSHOT_FLOOR_RATIO = 1.0  # issue 34's moonshot: the fine-step floor itself (146 us there)


# --------------------------------------------------------------------------------------
# Path A: the scalar loop a user would write (paper values, reference with constant speeds)
# --------------------------------------------------------------------------------------
def user_rhs(p, k, K, v_r, w_r) -> Callable[[float, np.ndarray], list[float]]:
    """x' of the closed loop [x, y, phi, v, w, x_r, y_r, phi_r], typed from the paper.

    Reduced dynamics (10) Mbar V' = Bbar tau - Cbar V with Mbar = diag(m, I), m = m_c + 2 m_w,
    I = I_c + 2 I_m + 2 L^2 m_w + m_c d^2, Cbar = [[0, m_c d w], [-m_c d w, 0]],
    Bbar = (1/r) [[1, 1], [L, -L]]; kinematics (7) of C_c; Kanayama's V_c of the error (12)
    of C_c and the torque (18) taubar = Mbar V_c' + Cbar V_c - K (V - V_c).
    """
    m_c, m_w, L, r, d, I_c, I_m = p
    kx, ky, kph = k
    m = m_c + 2 * m_w
    inertia = I_c + 2 * I_m + 2 * L**2 * m_w + m_c * d**2
    cos, sin = math.cos, math.sin

    def f(t, X):
        x, y, ph, v, w, xr, yr, phr = X
        c, s = cos(ph), sin(ph)
        dx, dy = xr - x, yr - y
        ex, ey, eph = c * dx + s * dy, -s * dx + c * dy, phr - ph
        ce, se = cos(eph), sin(eph)
        vc = kx * ex + v_r * ce
        wc = w_r + v_r * (ky * ey + kph * se)
        exd = w * ey - v + v_r * ce
        eyd = -w * ex + v_r * se + d * w
        ephd = w_r - w
        vcd = kx * exd - v_r * se * ephd
        wcd = v_r * (ky * eyd + kph * ce * ephd)
        cc = m_c * d * w
        tb1 = m * vcd + cc * wc - K[0] * (v - vc)
        tb2 = inertia * wcd - cc * vc - K[1] * (w - wc)
        # tau = Bbar^-1 taubar, then Bbar tau = taubar: the plant sees taubar directly
        return [
            v * c + d * w * s,
            v * s - d * w * c,
            w,
            (tb1 - cc * w) / m,
            (tb2 + cc * v) / inertia,
            v_r * cos(phr),
            v_r * sin(phr),
            w_r,
        ]

    return f


def _user_problem():
    from wmr_sym.run.sim import output_grid, prepare

    sc = prepare("paper", "kanayama", "com")
    ref = sc.reference
    f = user_rhs(sc.p, sc.k, sc.K, float(ref["v_r"]), float(ref["omega_r"]))
    X0 = [*sc.q0, *sc.V0, float(ref["x0"]), float(ref["y0"]), math.radians(ref["phi0_deg"])]
    return f, np.array(X0), output_grid(float(sc.sim["t_final"]), float(sc.sim["dt"]))


def path_a(method: str) -> Callable[[], np.ndarray]:
    """A user's run: solve_ivp(method) of :func:`user_rhs` on the grid; returns x_f."""
    from scipy.integrate import solve_ivp

    f, X0, grid = _user_problem()

    def run() -> np.ndarray:
        sol = solve_ivp(f, (0.0, grid[-1]), X0, method=method, t_eval=grid, rtol=TOL_A, atol=TOL_A)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method}: {sol.message}")
        return sol.y[:5, -1]

    return run


# --------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------
def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def interleaved(paths: dict[str, tuple[Callable[[], Any], int]], rounds: int) -> dict[str, dict]:
    """Best time of each path, the paths taking turns; each gets ``reps`` calls per round."""
    best = {k: math.inf for k in paths}
    last: dict[str, Any] = {}
    for name, (fn, _) in paths.items():  # warm-up (compiles, loads, caches)
        last[name] = fn()
    for _ in range(rounds):
        for name, (fn, reps) in paths.items():
            for _ in range(reps):
                dt, last[name] = _timed(fn)
                best[name] = min(best[name], dt)
    return {k: {"time_s": best[k], "result": last[k]} for k in paths}


def _subprocess_time(code: str, reps: int) -> float:
    """Best of ``reps``: the figure a fresh interpreter prints after running ``code``.

    The interpreters run as Python does by default, writing the bytecode of the modules
    they import (``PYTHONDONTWRITEBYTECODE`` is dropped from their environment), and one
    untimed run goes first: a checkout's stale or missing bytecode is not what a first
    call of an installed package costs (that would add some 20-30 ms of compiling).
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    best = math.inf
    for rep in range(max(1, reps) + 1):
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env
        )
        if out.returncode != 0:
            raise RuntimeError(f"{code!r} failed:\n{out.stderr[-2000:]}")
        if rep:
            best = min(best, float(out.stdout.strip().splitlines()[-1]))
    return best


def import_time(reps: int = 3, numerics: bool = False) -> float:
    """``import wmr_sym`` in a fresh interpreter, seconds (``numerics``: with
    :data:`NUMERICS`, what a first call loads)."""
    extra = "".join(f", {m}" for m in NUMERICS) if numerics else ""
    code = (
        f"import time; t = time.perf_counter(); import wmr_sym{extra}; "
        "print(time.perf_counter() - t)"
    )
    return _subprocess_time(code, reps)


#: what ``import wmr_sym`` loaded before its loader's names were lazy: the first call's
#: figure starts its clock after them, so it times the call's own work as it always did
#: (``import wmr_sym`` itself now takes a few ms; :func:`import_time` shows both)
NUMERICS = ("numpy", "casadi")


def first_call_time(reps: int = 3) -> float:
    """The first headline call in a fresh interpreter after ``import wmr_sym`` and the
    numerics it loads on first use (:data:`NUMERICS`; warm cache), s."""
    args = ", ".join(f"{k}={v!r}" for k, v in HEADLINE.items())
    code = (
        f"import time, wmr_sym, {', '.join(NUMERICS)}; t = time.perf_counter(); "
        f"wmr_sym.simulate('paper', {args}); print(time.perf_counter() - t)"
    )
    return _subprocess_time(code, reps)


def monte_carlo_inputs(n: int, seed: int = 2024) -> dict[str, np.ndarray]:
    """Perturbed paper runs: initial pose ~ N(0, 0.5 m), U(+-30 deg); m_c, I_c within +-10 %."""
    from wmr_sym.loop.scenario import TABLE_I

    rng = np.random.default_rng(seed)
    initial = np.column_stack(
        [
            rng.normal(0, 0.5, n),
            rng.normal(0, 0.5, n),
            np.radians(rng.uniform(-30, 30, n)),
            np.zeros(n),
            np.zeros(n),
        ]
    )
    plant = np.tile([TABLE_I[k] for k in ("m_c", "m_w", "L", "r", "d", "I_c", "I_m")], (n, 1))
    plant[:, 0] *= rng.uniform(0.9, 1.1, n)
    plant[:, 5] *= rng.uniform(0.9, 1.1, n)
    return {"initial": initial, "plant": plant}


def batch_figures(n: int, rounds: int, sample: int) -> dict[str, Any]:
    """Runs/s at 1 and 2 threads (interleaved) and a sample's error against CVODES 1e-12."""
    from wmr_sym.run.batch import Batch
    from wmr_sym.run.sim import simulate

    inputs = monte_carlo_inputs(n)
    b1, b2 = Batch("paper", n_threads=1), Batch("paper", n_threads=2)
    t = interleaved(
        {"1": (lambda: b1.run(**inputs), 1), "2": (lambda: b2.run(**inputs), 1)}, rounds
    )
    res = t["2"]["result"]
    cpu0, wall0 = time.process_time(), time.perf_counter()  # every thread of the process
    b2.run(**inputs)
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    horizon = {  # throughput against t_final: (runs/s) x t_final should not fall
        T: Batch("paper", n_threads=2, overrides={"t_final": T}) for T in (10.0, 40.0)
    }
    short = {k: v[: max(64, n // 8)] for k, v in inputs.items()}
    th = interleaved({str(T): (lambda b=b: b.run(**short), 1) for T, b in horizon.items()}, 2)
    per_horizon = {T: len(short["initial"]) / th[str(T)]["time_s"] for T in horizon}
    errors = []
    for i in np.linspace(0, n - 1, sample).astype(int):
        x, y, phi = inputs["initial"][i, :3]
        plant = dict(
            zip(("m_c", "m_w", "L", "r", "d", "I_c", "I_m"), inputs["plant"][i], strict=True)
        )
        ref = simulate(
            "paper", integrator="cvodes", abstol=1e-12, reltol=1e-12, x0=x, y0=y,
            phi0_deg=math.degrees(phi), **{f"plant.{k}": v for k, v in plant.items()},
        )  # fmt: skip
        errors.append(float(np.max(np.abs(res["final_state"][i] - ref.final_state()))))
    return {
        "runs": n,
        "runs_per_s_1thread": n / t["1"]["time_s"],
        "runs_per_s_2threads": n / t["2"]["time_s"],
        # one more 2-thread run: its CPU (user + sys) per run, and the cores it had on
        # average (CPU / wall): below 2 on a loaded machine the 2-thread figure is bounded
        # by the CPU the machine gave, not by the code
        "cpu_ms_per_run_2threads": 1e3 * cpu_s / n,
        "cores_used_2threads": cpu_s / wall_s,
        "runs_per_s_by_t_final": {f"{T:g}": v for T, v in per_horizon.items()},
        "t_final_scaling": per_horizon[40.0] * 40.0 / (per_horizon[10.0] * 10.0),
        "sample_errors": errors,
        "sample_estimates": [
            float(res["error_estimate"][i]) for i in np.linspace(0, n - 1, sample).astype(int)
        ],
        "sample_final_estimates": [  # the estimates of the errors measured above
            float(res["final_error_estimate"][i]) for i in np.linspace(0, n - 1, sample).astype(int)
        ],
        "max_error_estimate": float(np.max(res["error_estimate"])),
        "over_tolerance": int(np.sum(~res["accurate"])),
        "redone": int(np.sum(res["step"] < b2.max_step * 0.99)),
        "diverged": int(np.sum(res["diverged"])),
    }


FLOOR_HORIZONS = (20.0, 80.0)  # s: the batch's per-run CPU against its floor at these t_final
FLOOR_AGREE = 1e-12  # the floor's final states equal the batch's (same steps) to this


def _fine_floor(b, X0: np.ndarray, P: np.ndarray, level: int = 0) -> np.ndarray:
    """The floor of a batch run: the compiled RODAS4 steps of the batch's loop alone, in
    their C loop (:class:`wmr_sym.integrate.rosenbrock.CompiledRunner`, one ctypes call
    per run), on the schedule of ``level`` (0: the fine run; -1: the coarse, every step
    doubled); no metrics, no estimate, no refinement. Returns the final states."""
    from wmr_sym.integrate import rosenbrock as ros

    run, _ = ros.loop_functions(b.loop)
    steps = ros.cached_schedule(float(b.grid[-1]), b.max_step, level)
    return np.array([run(X0[i], P[i], steps).final for i in range(X0.shape[0])])


def lanes_width() -> str:
    """How the batch groups its runs on this machine, e.g. ``8 (vector)``."""
    from wmr_sym.run.batch import batch_for

    width, vector = batch_for("paper").functions().lanes
    how = "in vector lanes" if vector else "on the scalar step, one lane after another"
    return f"{width} runs at once {how}"


def floor_figures(n: int, rounds: int) -> dict[str, Any]:
    """The batch's CPU per run on one thread against its floor, at each of
    ``FLOOR_HORIZONS``, the paths interleaved in every round (CPU time of this process:
    ``time.process_time``; the best round of each path).

    Paths at each horizon: ``batch`` (``Batch.run``, 1 thread: steps, metrics on the
    output grid, the step-doubled run, refinement), ``fine`` (the same compiled fine steps
    alone, :func:`_fine_floor`) and ``fine+coarse`` (the fine and the doubled run alone:
    the floor of a step-doubled estimate). Every path runs the same ``n`` Monte-Carlo
    inputs; the floor's final states must equal the batch's to ``FLOOR_AGREE`` (on the
    runs the batch did not refine) and the batch's final estimates stay within its
    tolerance: checked and reported, not assumed."""
    from wmr_sym.run.batch import Batch

    inputs = monte_carlo_inputs(n, seed=7)
    out: dict[str, Any] = {"runs": n, "rounds": rounds, "lanes": lanes_width()}
    batches = {T: Batch("paper", n_threads=1, overrides={"t_final": T}) for T in FLOOR_HORIZONS}
    paths: dict[str, Callable[[], Any]] = {}
    for T, b in batches.items():
        X0, P = b.inputs(**inputs)
        paths[f"batch {T:g}"] = lambda b=b: b.run(**inputs)
        paths[f"fine {T:g}"] = lambda b=b, X0=X0, P=P: _fine_floor(b, X0, P)
        paths[f"fine+coarse {T:g}"] = lambda b=b, X0=X0, P=P: (
            _fine_floor(b, X0, P),
            _fine_floor(b, X0, P, -1),
        )
    best = {k: math.inf for k in paths}
    last = {k: fn() for k, fn in paths.items()}  # warm-up: compiles, loads, caches
    for _ in range(rounds):
        for k, fn in paths.items():
            c0 = time.process_time()
            last[k] = fn()
            best[k] = min(best[k], time.process_time() - c0)
    for T, b in batches.items():
        res, fine = last[f"batch {T:g}"], last[f"fine {T:g}"]
        kept = res["step"] >= b.max_step * 0.99  # not refined: the floor's very steps
        agree = float(np.max(np.abs(res["final_state"][kept] - fine[kept, :5]), initial=0.0))
        us = {k.split()[0]: 1e6 * best[k] / n for k in paths if k.endswith(f" {T:g}")}
        out[f"{T:g}"] = {
            "cpu_us_per_run": us,
            "ratio_to_fine": us["batch"] / us["fine"],
            "ratio_to_fine_coarse": us["batch"] / us["fine+coarse"],
            "floor_agreement": agree,
            "floor_agrees": agree <= FLOOR_AGREE,
            "refined": int(np.sum(~kept)),
            "max_final_estimate": float(np.max(res["final_error_estimate"])),
            "accurate": int(np.sum(res["accurate"])),
        }
    return out


def run_bench(small: bool = False, progress: bool = False) -> dict[str, Any]:
    """Every figure in one run; returns a JSON-serialisable dict (see the module docstring).

    ``small``: fewer repetitions and 512 batch runs (about 10 s on 2 cores); the full run
    (2000 batch runs, more repetitions) about 20 s (both measured at load average 2-4).
    """
    from wmr_sym.integrate.compiled import compiler
    from wmr_sym.run.sim import simulate  # wmr_sym.simulate, the public call

    say = (lambda *a: print(*a, file=sys.stderr, flush=True)) if progress else (lambda *a: None)
    load0 = os.getloadavg()
    say("reference: CVODES at 1e-12 ...")
    x_ref = simulate(
        "paper", integrator="cvodes", abstol=1e-12, reltol=1e-12, variant="kanayama", point="com"
    ).final_state()

    def headline():
        return simulate("paper", **HEADLINE)

    paths = {
        "A_lsoda": (path_a("LSODA"), 1),
        "headline": (lambda: headline().state, 20),
        "headline_lazy": (lambda: headline().final_state(), 20),
        "headline_summary": (lambda: headline().summary(), 10),
        "vm": (lambda: simulate("paper").final_state(), 3),
    }
    say("A (LSODA) vs simulate(), interleaved ...")
    t = interleaved(paths, 2 if small else 5)
    say("A (RK45) ...")
    rk45 = interleaved({"A_rk45": (path_a("RK45"), 1)}, 1)["A_rk45"]
    say("fresh processes ...")
    first = first_call_time(2 if small else 3)
    imp = import_time(2 if small else 3)
    imp_numerics = import_time(2 if small else 3, numerics=True)
    say("NMPC ...")
    nm = simulate("paper", t_final=1.0 if small else 4.0, **NMPC).settings["nmpc"]
    nmpc = {k: nm[k] for k in ("solves", "failures", "solve_ms", "period_ms", "missed")}
    nmpc["t_final"] = 1.0 if small else 4.0
    say("batch ...")
    batch = batch_figures(512 if small else 2000, 1 if small else 2, 2 if small else 4)
    say("batch against its floor (1 thread, CPU time, interleaved) ...")
    floor = floor_figures(128 if small else 512, 2 if small else 3)
    head = headline()
    runs = [headline().timing for _ in range(20)]
    phases = {k: min(r[k] for r in runs) * 1e3 for k in runs[0]}  # best of 20, per phase

    def err(x) -> float:
        return float(np.max(np.abs(np.asarray(x)[:5] - x_ref)))

    tA, tH = t["A_lsoda"]["time_s"], t["headline"]["time_s"]
    res: dict[str, Any] = {
        "headline_ms": tH * 1e3,
        "headline_lazy_ms": t["headline_lazy"]["time_s"] * 1e3,
        "headline_summary_ms": t["headline_summary"]["time_s"] * 1e3,
        "summary_added_ms": (t["headline_summary"]["time_s"] - t["headline_lazy"]["time_s"]) * 1e3,
        "summary_added_ratio": (t["headline_summary"]["time_s"] - t["headline_lazy"]["time_s"])
        / t["headline_lazy"]["time_s"],
        "ratio_lsoda": tA / tH,
        "ratio_rk45": rk45["time_s"] / tH,
        "headline_error": err(head.final_state()),
        "headline_error_estimate": head.settings["integrator"]["error_estimate"],
        "headline_timing_ms": phases,
        "first_call_ms": first * 1e3,
        "import_ms": imp * 1e3,
        "import_numerics_ms": imp_numerics * 1e3,
        "batch_runs_per_s_1thread": batch["runs_per_s_1thread"],
        "batch_runs_per_s_2threads": batch["runs_per_s_2threads"],
        "batch_max_error": max(batch["sample_errors"]),
        "batch_tfinal_scaling": batch["t_final_scaling"],
        "batch_cpu_us_20s": floor["20"]["cpu_us_per_run"]["batch"],
        "batch_cpu_us_80s": floor["80"]["cpu_us_per_run"]["batch"],
        "batch_floor_ratio_20s": floor["20"]["ratio_to_fine"],
        "batch_floor_ratio_80s": floor["80"]["ratio_to_fine"],
        "floor": floor,
        "times_ms": {
            "A_lsoda": tA * 1e3,
            "A_rk45": rk45["time_s"] * 1e3,
            "headline": tH * 1e3,
            "vm": t["vm"]["time_s"] * 1e3,
        },
        "errors": {
            "A_lsoda": err(t["A_lsoda"]["result"]),
            "A_rk45": err(rk45["result"]),
            "headline": err(head.final_state()),
            "vm": err(t["vm"]["result"]),
        },
        "batch": batch,
        "nmpc": nmpc,
        "settings": {
            "A": f"scalar numpy RHS, scipy solve_ivp, rtol = atol = {TOL_A:g}, t_eval = grid",
            "headline": f"simulate('paper', {', '.join(f'{k}={v!r}' for k, v in HEADLINE.items())})",
            "headline_integrator": head.settings["integrator"],
            "reference": "CVODES on the VM, abstol = reltol = 1e-12",
            "accuracy": ACCURACY,
        },
        "small": small,
        "compiler": None if compiler() is None else compiler()[0],
        "machine": {
            "cores": os.cpu_count(),
            "loadavg_start": list(load0),
            "loadavg_end": list(os.getloadavg()),
        },
        "versions": _versions(),
    }
    res["targets"] = judged(res, TARGETS)
    res["absolute_targets"] = judged(res, ABSOLUTE)
    return res


def judged(res: dict[str, Any], targets: dict[str, tuple[str, float]]) -> dict[str, dict]:
    """Each target's figure in ``res`` against it: ``{key: {target, value, met}}``."""
    return {
        k: {"target": f"{op} {v:.4g}", "value": res[k], "met": _meets(res[k], op, v)}
        for k, (op, v) in targets.items()
    }


def verdict_line(head: str, targets: dict[str, dict]) -> str:
    """``head: key <= v: value met; ...`` (MISSED where not met)."""
    return f"{head}: " + "; ".join(
        f"{k} {t['target']}: {t['value']:.3g} {'met' if t['met'] else 'MISSED'}"
        for k, t in targets.items()
    )


def _meets(x: float, op: str, v: float) -> bool:
    return x >= v if op == ">=" else x <= v


def _versions() -> dict[str, str]:
    import casadi as ca
    import scipy

    return {
        "python": sys.version.split()[0],
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def format_table(res: dict[str, Any]) -> str:
    """The results as plain text: the figures, then the targets."""
    tm, er, b = res["times_ms"], res["errors"], res["batch"]
    lines = [
        "paper run (kanayama, com, 20 s, 2001 output points); errors: max |x_f - x_ref| over "
        f"[x, y, phi, v, omega] vs {res['settings']['reference']}",
        f"{'path':<58} {'time':>10} {'error':>9}",
        f"{'A  scalar numpy + solve_ivp LSODA (rtol=atol=1e-9)':<58} {tm['A_lsoda']:>7.2f} ms {er['A_lsoda']:>9.2e}",
        f"{'A2 scalar numpy + solve_ivp RK45 (rtol=atol=1e-9)':<58} {tm['A_rk45']:>7.1f} ms {er['A_rk45']:>9.2e}",
        f"{'simulate(..., backend=compiled).state  [rodas4]':<58} {tm['headline']:>7.3f} ms {er['headline']:>9.2e}",
        f"{'  the call alone (the trajectory not yet computed)':<58} {res['headline_lazy_ms']:>7.3f} ms",
        f"{'  the call + summary() (RMS, peaks, outcome on the grid)':<58} {res['headline_summary_ms']:>7.3f} ms",
        f"{'simulate(paper)  [VM, cvodes tol 1e-10]':<58} {tm['vm']:>7.2f} ms {er['vm']:>9.2e}",
        "",
        f"headline: {res['ratio_lsoda']:.0f}x the LSODA loop ({res['ratio_rk45']:.0f}x RK45); "
        f"error estimate {res['headline_error_estimate']:.1e}; phases (ms, best of 20): "
        + ", ".join(f"{k} {v:.3f}" for k, v in res["headline_timing_ms"].items()),
        f"first call in a fresh process (warm cache): {res['first_call_ms']:.1f} ms after "
        f"import wmr_sym ({res['import_ms']:.0f} ms; with {' and '.join(NUMERICS)}, which the "
        f"first call loads, {res['import_numerics_ms']:.0f} ms; bytecode cached, as Python does "
        "by default)",
        f"batch (RODAS4 + error estimate, {b['runs']} Monte-Carlo runs of 20 s): "
        f"{b['runs_per_s_1thread']:.0f} runs/s on 1 thread, {b['runs_per_s_2threads']:.0f} on 2 "
        f"({b['cpu_ms_per_run_2threads']:.3f} ms CPU per run, {b['cores_used_2threads']:.2f} "
        "cores busy on average); "
        f"sample errors vs CVODES 1e-12: max {max(b['sample_errors']):.1e}, their final-state "
        f"estimates max {max(b['sample_final_estimates']):.1e} (bounding "
        f"{sum(e <= f for e, f in zip(b['sample_errors'], b['sample_final_estimates'], strict=True))}"
        f" of {len(b['sample_errors'])}; trajectory estimates max "
        f"{max(b['sample_estimates']):.1e}); {b['redone']} runs redone with a "
        f"smaller step, {b['over_tolerance']} over the tolerance, {b['diverged']} diverged",
        f"NMPC (axle, |tau| <= 20 N m, wheel speed <= 50 rad/s, {res['nmpc']['t_final']:g} s, "
        f"this process): {res['nmpc']['solves']} solves, median "
        f"{res['nmpc']['solve_ms']['median']:.1f} ms, p95 {res['nmpc']['solve_ms']['p95']:.1f} "
        f"ms, max {res['nmpc']['solve_ms']['max']:.1f} ms against its {res['nmpc']['period_ms']:g} "
        f"ms period: {res['nmpc']['missed']} missed",
        "batch against t_final (2 threads): "
        + ", ".join(f"{v:.0f} runs/s at {T} s" for T, v in b["runs_per_s_by_t_final"].items())
        + f"; (runs/s x t_final) at 40 s / at 10 s = {b['t_final_scaling']:.2f}",
        *_floor_lines(res["floor"]),
        "",
        verdict_line("targets", res["targets"]),
        *(f"  {k}: {why}" for k, why in DERIVATIONS.items()),
        verdict_line(
            "the issues' absolute figures (written on their machines; shown, not judged here)",
            res["absolute_targets"],
        ),
        f"load average at start/end: {res['machine']['loadavg_start'][0]:.2f} / "
        f"{res['machine']['loadavg_end'][0]:.2f} on {res['machine']['cores']} cores",
    ]
    return "\n".join(lines)


def _floor_lines(f: dict[str, Any]) -> list[str]:
    """The batch against its floor, one line per horizon."""
    lines = [
        f"batch against its floor (1 thread, CPU per run, best of {f['rounds']} interleaved "
        f"rounds, {f['runs']} Monte-Carlo runs; floor: the same compiled RODAS4 steps alone, "
        f"one run at a time, scalar; the batch takes them {f['lanes']}, bit for bit the same):"
    ]
    for T in FLOOR_HORIZONS:
        g = f[f"{T:g}"]
        us = g["cpu_us_per_run"]
        lines.append(
            f"  t_final {T:g} s: Batch.run {us['batch']:.0f} us, fine steps alone "
            f"{us['fine']:.0f} us ({g['ratio_to_fine']:.2f}x; target <= {BATCH_FLOOR_RATIO:.2f}x, "
            f"moonshot <= {MOONSHOT_FLOOR_RATIO:.2f}x), fine + doubled run "
            f"{us['fine+coarse']:.0f} us ({g['ratio_to_fine_coarse']:.2f}x); same final "
            f"states {'yes' if g['floor_agrees'] else 'NO'} ({g['floor_agreement']:.1e}), "
            f"{g['accurate']} of {f['runs']} accurate, final estimates max "
            f"{g['max_final_estimate']:.1e}"
        )
    return lines


if __name__ == "__main__":  # python -m wmr_sym.app.bench [--small] [--json]
    import json

    out = run_bench(small="--small" in sys.argv, progress=True)
    print(json.dumps(out, indent=2) if "--json" in sys.argv else format_table(out))
