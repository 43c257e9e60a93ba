"""Benchmark: time-to-solution of the paper run at final-state accuracy 1e-6, and throughput.

Paths, all on the paper scenario (variant kanayama, point com, 2001-point output grid),
all against the same tight reference (CVODES, rtol = atol = 1e-12, on the VM):

* **A**, what one writes without this toolkit: the closed loop lambdified from derive's
  SymPy expressions (one fused ``sympy.lambdify(..., modules="math", cse=True)``) and
  ``scipy.integrate.solve_ivp`` with ``t_eval`` on the grid. Measured for the default
  method (RK45) and for LSODA (the fastest scipy method here: the loop is stiff), each at
  the loosest rtol (= atol) of :data:`TOLERANCES` that reaches the accuracy.
* **B**, the generated functions on the CasADi VM: CVODES on the SX closed loop of
  :mod:`wmr_sym.sim`, at the loosest tolerance that reaches the accuracy.
* **C**, compiled (:func:`wmr_sym.compiled.compiled_closed_loop`): CVODES calling the
  compiled right-hand side and Jacobian, and the fully compiled fixed-step RK4; the
  faster of the two is C.

``ratio_vm = A / B`` and ``ratio_compiled = A / C`` use A = solve_ivp's default method
(RK45); the ``*_lsoda`` ratios use A = LSODA. Times are the best of several
repetitions after a warm-up run. Also: Monte-Carlo runs per second of
:mod:`wmr_sym.batch` on all cores, ``import wmr_sym`` and ``python -m derive`` wall
times in subprocesses.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

ACCURACY = 1e-6  # max |x_f - x_ref| over [x, y, phi, v, omega] at t_final
TOLERANCES = (
    1e-3,
    3e-4,
    1e-4,
    3e-5,
    1e-5,
    3e-6,
    1e-6,
    3e-7,
    1e-7,
    3e-8,
    1e-8,
    3e-9,
    1e-9,
    1e-10,
    1e-11,
    1e-12,
)
RK4_STEPS = (2e-3, 1e-3, 5e-4, 2.5e-4)
TARGETS = {
    "ratio_compiled": (">=", 100.0),
    "ratio_vm": (">=", 10.0),
    "batch_runs_per_s": (">=", 500.0),
    "import_s": ("<", 0.5),
    "derive_s": ("<", 30.0),
}


def _best(fn: Callable[[], Any], reps: int) -> tuple[float, Any]:
    """Best wall time of ``reps`` calls after one warm-up call, and the last result."""
    out = fn()
    best = math.inf
    for _ in range(max(1, reps)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


class _Problem:
    """The paper run: closed loop, grid, initial state, parameters, reference answer."""

    def __init__(self, t_final: float | None):
        from wmr_sym.reference import make_reference
        from wmr_sym.sim import closed_loop, output_grid, prepare

        over = {} if t_final is None else {"t_final": t_final}
        self.sc = sc = prepare("paper", "kanayama", "com", over)
        self.ref = make_reference(sc)
        self.loop = closed_loop("kanayama", "com", self.ref)
        self.grid = output_grid(float(sc.sim["t_final"]), float(sc.sim["dt"]))
        tau_max = float(sc.sim["tau_max"]) or math.inf
        bound = float(sc.sim["bound"])
        self.P = np.concatenate([sc.p, sc.p_plant, sc.k, sc.K, [tau_max, bound], self.ref.values])
        self.X0 = np.concatenate([sc.q0, sc.V0, self.ref.pose0])
        self.x_ref = self.final(self.vm_integrator(1e-12))

    def vm_integrator(self, tol: float) -> ca.Function:
        t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", self.loop.n_p)
        dae = {"t": t, "x": x, "p": p, "ode": self.loop.rhs(t, x, p)}
        opts = {"abstol": tol, "reltol": tol, "max_num_steps": 100_000}
        return ca.integrator("bench_vm", "cvodes", dae, 0.0, self.grid.tolist(), opts)

    def final(self, integ: ca.Function) -> np.ndarray:
        return np.array(integ(x0=self.X0, p=self.P)["xf"])[:5, -1]

    def error(self, x_final: np.ndarray) -> float:
        return float(np.max(np.abs(np.asarray(x_final)[:5] - self.x_ref)))


# --------------------------------------------------------------------------------------
# Path A: SymPy lambdify + scipy solve_ivp
# --------------------------------------------------------------------------------------
def sympy_rhs() -> tuple[Callable, float]:
    """The closed loop as one lambdified function ``f(*X, *V_r, *k, *K, *p)`` (and its build time).

    Built from derive's SymPy expressions (the same specs that are exported): tau from
    ``dynamic_control`` (Vdot_r = 0) substituted into ``forward_dynamics``, with
    ``kinematics`` and the unicycle reference. SymPy is imported here only.
    """
    t0 = time.perf_counter()
    import sympy as sp

    from wmr_sym.tools import derive_module

    derive_control = derive_module("control").derive_control
    functions = derive_module("functions")
    control_functions, model_functions = functions.control_functions, functions.model_functions
    derive_model = derive_module("model").derive_model
    model = derive_model()
    specs = {s.name: s for s in model_functions(model) + control_functions(model, derive_control())}
    kin, fd, dc = specs["kinematics"], specs["forward_dynamics"], specs["dynamic_control"]
    ins = dict(dc.inputs)
    q, V, q_r, V_r, Vdot_r, k, K, p = (
        ins[n] for n in ("q", "V", "q_r", "V_r", "Vdot_r", "k", "K", "p")
    )
    tau = dc.outputs[0][1].xreplace({Vdot_r[0]: 0, Vdot_r[1]: 0})
    tau_sym = dict(fd.inputs)["tau"]
    Vdot = fd.outputs[0][1].xreplace(dict(zip(list(tau_sym), list(tau), strict=True)))
    ref = [V_r[0] * sp.cos(q_r[2]), V_r[0] * sp.sin(q_r[2]), V_r[1]]
    exprs = [*kin.outputs[0][1], *Vdot, *ref]
    args = [*q, *V, *q_r, *V_r, *k, *K, *p]
    f = sp.lambdify(args, exprs, modules="math", cse=True)
    return f, time.perf_counter() - t0


def _path_a(pb: _Problem, f: Callable, method: str, reps: int) -> dict[str, Any]:
    from scipy.integrate import solve_ivp

    sc = pb.sc
    consts = [*pb.ref.values, *sc.k, *sc.K, *sc.p]  # controller and plant are equal here

    def fun(t, y):
        return f(*y, *consts)

    def solve(tol):
        sol = solve_ivp(
            fun, (pb.grid[0], pb.grid[-1]), pb.X0, method=method, t_eval=pb.grid, rtol=tol, atol=tol
        )
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        return sol

    for tol in TOLERANCES:
        sol = solve(tol)
        err = pb.error(sol.y[:5, -1])
        if err <= ACCURACY:
            t, sol = _best(lambda tol=tol: solve(tol), reps)
            return {
                "method": f"scipy solve_ivp {method}",
                "rtol": tol,
                "atol": tol,
                "time_s": t,
                "error": pb.error(sol.y[:5, -1]),
                "nfev": int(sol.nfev),
            }
    raise RuntimeError(
        f"solve_ivp {method}: no tolerance down to {TOLERANCES[-1]} reaches {ACCURACY}"
    )


# --------------------------------------------------------------------------------------
# Paths B and C
# --------------------------------------------------------------------------------------
def _scan(
    pb: _Problem, make: Callable[[float], ca.Function], values, reps: int, label: str, key: str
):
    for v in values:
        integ = make(v)
        err = pb.error(pb.final(integ))
        if err <= ACCURACY:
            t, xf = _best(lambda integ=integ: pb.final(integ), reps)
            stats = {}
            try:
                if "nsteps" in integ.stats():
                    stats = {"nsteps": int(integ.stats()["nsteps"])}
            except RuntimeError:  # externals have no integrator statistics
                pass
            return {"method": label, key: v, "time_s": t, "error": pb.error(xf), **stats}
    raise RuntimeError(f"{label}: nothing in {values} reaches {ACCURACY}")


def _path_b(pb: _Problem, reps: int) -> dict[str, Any]:
    return _scan(
        pb, pb.vm_integrator, TOLERANCES, reps, "CasADi VM, cvodes (SX closed loop)", "tol"
    )


def _path_c(pb: _Problem, reps: int) -> dict[str, Any]:
    from wmr_sym.compiled import compiled_closed_loop

    def cvodes(tol):
        return compiled_closed_loop(
            pb.loop.rhs, pb.grid, "cvodes", abstol=tol, reltol=tol, max_num_steps=100_000
        )

    def rk4(h):
        return compiled_closed_loop(pb.loop.rhs, pb.grid, "rk4", max_step=h)

    c_cv = _scan(pb, cvodes, TOLERANCES, reps, "compiled rhs + Jacobian, cvodes", "tol")
    c_rk = _scan(pb, rk4, RK4_STEPS, reps, "compiled fixed-step RK4 (mapaccum)", "max_step")
    best = c_cv if c_cv["time_s"] <= c_rk["time_s"] else c_rk
    return {"best": best, "cvodes": c_cv, "rk4": c_rk}


# --------------------------------------------------------------------------------------
# Batch, import, derive
# --------------------------------------------------------------------------------------
def monte_carlo_inputs(n: int, seed: int = 2024) -> dict[str, np.ndarray]:
    """Perturbed paper runs: initial pose ~ N(0, 0.5 m), U(+-30 deg); m_c, I_c within +-10 %."""
    from wmr_sym.scenario import TABLE_I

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


def _batch(pb: _Problem, n: int, reps: int) -> dict[str, Any]:
    from wmr_sym.batch import Batch

    b = Batch(pb.sc)
    one = b.run()  # compiles (or loads from the cache)
    inputs = monte_carlo_inputs(n)
    b.run(**{k: v[: min(n, 2 * b.chunk * b.n_threads)] for k, v in inputs.items()})  # warm-up
    t, res = _best(lambda: b.run(**inputs), reps)
    # the same runs on the VM (uncompiled), a few, for scale
    n_vm = min(n, 8)
    X0, P = b.inputs(**{k: v[:n_vm] for k, v in inputs.items()})
    vm = b._build_run(b.substeps).map(n_vm, "thread", b.n_threads)
    t_vm, _ = _best(lambda: vm(X0.T, P.T), 1)
    return {
        "runs": n,
        "threads": b.n_threads,
        "time_s": t,
        "runs_per_s": n / t,
        "vm_runs_per_s": n_vm / t_vm,
        "error_paper_run": pb.error(one["final_state"][0]),
        "substeps": {
            str(int(m)): int(c)
            for m, c in zip(*np.unique(res["substeps"], return_counts=True), strict=True)
        },
        "converged": int(np.sum(res["converged"])),
        "diverged": int(np.sum(res["diverged"])),
    }


def _subprocess_time(args: list[str], reps: int, cwd: str | None = None) -> float:
    best = math.inf
    env = {**os.environ}
    for _ in range(max(1, reps)):
        t0 = time.perf_counter()
        out = subprocess.run(args, capture_output=True, text=True, cwd=cwd, env=env, timeout=600)
        dt = time.perf_counter() - t0
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} failed:\n{out.stderr[-2000:]}")
        best = min(best, dt)
    return best


def import_time(reps: int = 5) -> float:
    """Best wall time of ``python -c "import wmr_sym"`` in a fresh interpreter."""
    return _subprocess_time([sys.executable, "-c", "import wmr_sym"], reps)


def derive_time() -> float:
    """Wall time of ``python -m derive --out <tmpdir>`` (one run)."""
    with tempfile.TemporaryDirectory() as tmp:
        from wmr_sym.tools import derive_command

        return _subprocess_time([*derive_command(), "--out", tmp], 1)


# --------------------------------------------------------------------------------------
# The benchmark
# --------------------------------------------------------------------------------------
def run_bench(small: bool = False, progress: bool = False) -> dict[str, Any]:
    """Measure every figure; returns a JSON-serialisable dict (see the module docstring).

    ``small``: a 5 s paper run, few repetitions, 200 batch runs, no derive timing; for
    tests (the answers are checked, the times mean little).
    """
    say = (lambda *a: print(*a, file=sys.stderr, flush=True)) if progress else (lambda *a: None)
    reps = 2 if small else 5
    load0 = os.getloadavg()
    pb = _Problem(5.0 if small else None)
    say("A: sympy.lambdify + scipy solve_ivp ...")
    f, a_setup = sympy_rhs()
    a_rk45 = _path_a(pb, f, "RK45", 1 if small else 3)
    a_lsoda = _path_a(pb, f, "LSODA", reps)
    say("B: CasADi VM ...")
    b = _path_b(pb, reps)
    say("C: compiled ...")
    c = _path_c(pb, reps)
    say("batch ...")
    batch = _batch(pb, 200 if small else 10_000, 1 if small else 2)
    say("import, derive ...")
    imp = import_time(2 if small else 5)
    der = None if small else derive_time()
    tA, tL, tB, tC = a_rk45["time_s"], a_lsoda["time_s"], b["time_s"], c["best"]["time_s"]
    res: dict[str, Any] = {
        "ratio_vm": tA / tB,
        "ratio_compiled": tA / tC,
        "ratio_vm_lsoda": tL / tB,
        "ratio_compiled_lsoda": tL / tC,
        "batch_runs_per_s": batch["runs_per_s"],
        "import_s": imp,
        "derive_s": der,
        "times_s": {"A_rk45": tA, "A_lsoda": tL, "B_vm": tB, "C_compiled": tC},
        "errors": {
            "A_rk45": a_rk45["error"],
            "A_lsoda": a_lsoda["error"],
            "B_vm": b["error"],
            "C_cvodes": c["cvodes"]["error"],
            "C_rk4": c["rk4"]["error"],
            "batch_paper_run": batch["error_paper_run"],
        },
        "paths": {"A_rk45": a_rk45, "A_lsoda": a_lsoda, "B_vm": b, "C": c},
        "batch": batch,
        "setup_s": {"A_sympy_lambdify": a_setup},
        "accuracy_target": ACCURACY,
        "reference": "CasADi cvodes on the VM, abstol = reltol = 1e-12",
        "scenario": {"name": "paper", "variant": "kanayama", "point": "com",
                     "t_final": float(pb.grid[-1]), "n_points": int(pb.grid.size)},
        "small": small,
        "machine": {"cores": os.cpu_count(), "loadavg_start": list(load0), "loadavg_end": list(os.getloadavg())},
        "versions": _versions(),
    }  # fmt: skip
    res["targets"] = {
        k: {"target": f"{op} {v:g}", "met": None if res[k] is None else _meets(res[k], op, v)}
        for k, (op, v) in TARGETS.items()
    }
    return res


def _meets(x: float, op: str, v: float) -> bool:
    return x >= v if op == ">=" else x < v


def _versions() -> dict[str, str]:
    import scipy

    return {
        "python": sys.version.split()[0],
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def format_table(res: dict[str, Any]) -> str:
    """The results as a plain-text table."""
    p = res["paths"]
    c = p["C"]
    rows = [
        ("A  sympy.lambdify + solve_ivp RK45 (default)", p["A_rk45"]["time_s"], p["A_rk45"]["error"], f"rtol=atol={p['A_rk45']['rtol']:g}"),
        ("A' sympy.lambdify + solve_ivp LSODA", p["A_lsoda"]["time_s"], p["A_lsoda"]["error"], f"rtol=atol={p['A_lsoda']['rtol']:g}"),
        ("B  CasADi VM, cvodes", p["B_vm"]["time_s"], p["B_vm"]["error"], f"tol={p['B_vm']['tol']:g}"),
        ("C1 compiled rhs, cvodes", c["cvodes"]["time_s"], c["cvodes"]["error"], f"tol={c['cvodes']['tol']:g}"),
        ("C2 compiled RK4", c["rk4"]["time_s"], c["rk4"]["error"], f"h<={c['rk4']['max_step']:g} s"),
    ]  # fmt: skip
    sc = res["scenario"]
    lines = [
        f"paper run ({sc['variant']}, {sc['point']}, {sc['t_final']:g} s, {sc['n_points']} output points), "
        f"final-state accuracy {res['accuracy_target']:g} vs {res['reference']}",
        f"{'path':<46} {'time':>10} {'error':>9}  setting",
    ]
    lines += [f"{n:<46} {t * 1e3:>7.2f} ms {e:>9.2e}  {s}" for n, t, e, s in rows]
    bt = res["batch"]
    der = "skipped" if res["derive_s"] is None else f"{res['derive_s']:.2f} s"
    lines += [
        "",
        f"ratio_vm       = A/B  = {res['ratio_vm']:8.1f}   (vs LSODA: {res['ratio_vm_lsoda']:.1f})",
        f"ratio_compiled = A/C  = {res['ratio_compiled']:8.1f}   (vs LSODA: {res['ratio_compiled_lsoda']:.1f})",
        f"batch          = {bt['runs_per_s']:.0f} runs/s ({bt['runs']} Monte-Carlo runs, {bt['threads']} threads; "
        f"uncompiled VM: {bt['vm_runs_per_s']:.1f} runs/s)",
        f"import wmr_sym = {res['import_s']:.3f} s",
        f"python -m derive = {der}",
        "",
        "targets: "
        + ", ".join(
            f"{k} {t['target']}: {'n/a' if t['met'] is None else ('met' if t['met'] else 'MISSED')}"
            for k, t in res["targets"].items()
        ),
        f"load average at start/end: {res['machine']['loadavg_start'][0]:.2f} / {res['machine']['loadavg_end'][0]:.2f} "
        f"on {res['machine']['cores']} cores",
    ]
    return "\n".join(lines)


if __name__ == "__main__":  # python -m wmr_sym.bench [--small] [--json]
    import json

    small = "--small" in sys.argv
    out = run_bench(small=small, progress=True)
    print(json.dumps(out, indent=2) if "--json" in sys.argv else format_table(out))
