"""Many closed-loop runs at once: compiled RODAS4, mapped over runs on threads.

One run is the simulator's closed loop (:class:`wmr_sym.loop.ClosedLoop`, the same
parameter layout as :func:`wmr_sym.simulate`) integrated by the L-stable Rosenbrock
method of :mod:`wmr_sym.rosenbrock` on the fixed step schedule of
:func:`wmr_sym.rosenbrock.schedule` (geometric start-up, then equal steps of at most
``step``, default 80 ms, and always shorter than ``SLOTS`` output intervals).
Each step evaluates its dense output at the output times it contains, where the
tracking error (phi~ wrapped) and the applied torque update a running sum of squares and
a running peak. A block of BLOCK chained steps, mapped over a chunk of ``chunk`` runs with OpenMP
(``#pragma omp parallel for`` in the generated C, compiled with ``-fopenmp``), is compiled
once per structure (:func:`wmr_sym.compiled.compile_library`) and called through
preallocated buffers; the time loop over blocks runs in Python. The step sizes, output
times and weights are inputs shared by the runs of a chunk: a new ``t_final`` or output
grid never recompiles. (OpenMP, not CasADi's ``map(n, "thread")``: that one starts new
threads on every call, and the page faults of their fresh stacks cost as much as the
second core gains; measured 1.3x on 2 cores against 1.95x.) Without OpenMP in the
compiler the same blocks run in one thread.

Error estimate (step doubling). Every run is integrated a second time with every step
doubled; ``error_estimate = max |x_f - x_f(2 h)|`` over [x, y, phi, v, omega]. A run whose
estimate exceeds ``tol_error`` (default 1e-6) is redone with every step halved (the
start-up too; up to ``MAX_REFINE`` times); ``step`` records its largest step. A run
that leaves ``sim.bound`` is redone the same way until two step sizes of at most 10 ms
(``rosenbrock.CONFIRM_STEP``) agree on when it
left (then it is ``diverged`` and ``accurate``; its estimate is inf): a blow-up of the
fixed step is not a divergence of the loop. The metrics follow
:class:`wmr_sym.sim.SimResult`: sampled on the output grid, phi~ wrapped into
(-pi, pi], converged = every |final error| < tol.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import threading
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym import PARAM_NAMES
from wmr_sym import rosenbrock as ros
from wmr_sym.loop import GAIN_NAMES, INITIAL_NAMES, N_X

METRICS = (
    "final_state",
    "final_error",
    "rms_error",
    "peak_torque",
    "converged",
    "diverged",
    "error_estimate",
    "accurate",
    "step",
)
DEFAULT_TOL_ERROR = 1e-6  # largest accepted final-state error estimate per run
DEFAULT_CHUNK = 64  # runs per call of the compiled OpenMP map (the last chunk is padded)
MAX_REFINE = 4  # halvings of the step for runs over the tolerance
SLOTS = 8  # output times evaluated per step (a step is shorter than SLOTS output intervals)
BLOCK = 32  # steps per call of a compiled block (the time loop runs over blocks)
_NACC = N_X + 6  # x (8), sum of e^2 (3), peak |tau| (2), time the bound was left (1)
_NOUT = N_X + 3 + 3 + 2 + 1 + 1  # x_f, e_f, sum e^2, peak |tau|, that time, error estimate
_TC = N_X + 8  # column of the time the bound was left (inf: never) in the raw output


def n_cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _wrap(a):
    return ca.atan2(ca.sin(a), ca.cos(a))


def _wrap_floor(a):
    """a wrapped into [-pi, pi) with one floor: the same square as :func:`_wrap` (whose
    range is (-pi, pi]) without the atan2, sin and cos, for the sums of squares."""
    return a - 2 * np.pi * ca.floor((a + np.pi) / (2 * np.pi))


def _e_tau(loop, t, x, p, wrap=_wrap):
    out = loop.outputs(t=t, x=x, p=p)
    e = out["e"]
    return ca.vertcat(e[0], e[1], wrap(e[2])), out["tau"]


def metric_step(loop, name: str) -> ca.Function:
    """``(acc, t, h, w[4 SLOTS], m[SLOTS], tg[SLOTS], p) -> acc``: one RODAS4 step, then the
    metrics at the step's output times (slot j: dense weights w[4j:4j+4], mask m[j], time tg[j]).
    A step with h = 0 leaves acc unchanged (the padding of the last block)."""
    step = ros.step_function(loop.flow, f"{name}_rodas4", loop.beyond)
    acc, t, h = ca.SX.sym("acc", _NACC), ca.SX.sym("t"), ca.SX.sym("h")
    w, m, tg = ca.SX.sym("w", 4 * SLOTS), ca.SX.sym("m", SLOTS), ca.SX.sym("tg", SLOTS)
    p = ca.SX.sym("p", loop.n_p)
    active = h > 0
    x1, coef, _ = step(acc[:N_X], t, h, p)  # (h = 0: x1 = x)
    sq, peak, left = acc[N_X : N_X + 3], acc[N_X + 3 : N_X + 5], acc[N_X + 5]
    left = ca.if_else(loop.beyond(acc[:N_X], p), ca.fmin(left, t), left)
    for j in range(SLOTS):
        x_j = ros.dense_state(w[4 * j : 4 * j + 4], coef, N_X)
        e, tau = _e_tau(loop, tg[j], x_j, p, _wrap_floor)
        sq = sq + ca.if_else(m[j] > 0, e**2, 0)
        peak = ca.if_else(m[j] > 0, ca.fmax(peak, ca.fabs(tau)), peak)
    nxt = ca.if_else(active, ca.vertcat(x1, sq, peak, left), acc)
    names = ["acc", "t", "h", "w", "m", "tg", "p"]
    return ca.Function(name, [acc, t, h, w, m, tg, p], [ca.cse(nxt)], names, ["acc_next"])


def plain_step(loop, name: str) -> ca.Function:
    """``(x, t, h, p) -> x(t + h)``: one RODAS4 step (h = 0: x unchanged)."""
    step = ros.step_function(loop.flow, f"{name}_rodas4", loop.beyond)
    x, t, h, p = ca.SX.sym("x", N_X), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("p", loop.n_p)
    return ca.Function(name, [x, t, h, p], [step(x, t, h, p)[0]], ["x", "t", "h", "p"], ["x1"])


def _blocks(loop, tag: str) -> list[ca.Function]:
    """The two compiled block functions: BLOCK chained steps each (metrics; plain)."""
    ms, ps = metric_step(loop, f"batch_step_{tag}"), plain_step(loop, f"batch_plain_{tag}")
    B = BLOCK
    acc, x, p = ca.MX.sym("acc", _NACC), ca.MX.sym("x", N_X), ca.MX.sym("p", loop.n_p)
    T, Hs = ca.MX.sym("t", 1, B), ca.MX.sym("h", 1, B)
    W, M, TG = ca.MX.sym("w", 4 * SLOTS, B), ca.MX.sym("m", SLOTS, B), ca.MX.sym("tg", SLOTS, B)
    a_end = ms.mapaccum(f"{ms.name()}_acc", B)(acc, T, Hs, W, M, TG, p)[:, -1]
    x_end = ps.mapaccum(f"{ps.name()}_acc", B)(x, T, Hs, p)[:, -1]
    return [
        ca.Function(f"batch_block_{tag}", [acc, T, Hs, W, M, TG, p], [a_end]),
        ca.Function(f"batch_coarse_{tag}", [x, T, Hs, p], [x_end]),
    ]


def _chunk_blocks(loop, tag: str, chunk: int) -> list[ca.Function]:
    """The two blocks mapped over ``chunk`` runs with OpenMP; the schedule inputs (times,
    steps, weights, masks, output times) are shared by the runs, x/acc and p are per run."""
    block, coarse = _blocks(loop, tag)
    with _quiet_stderr():  # CasADi's own VM has no OpenMP and says so; the generated C has
        return [
            block.map(f"{block.name()}_omp{chunk}", "openmp", chunk, [1, 2, 3, 4, 5], []),
            coarse.map(f"{coarse.name()}_omp{chunk}", "openmp", chunk, [1, 2], []),
        ]


@contextlib.contextmanager
def _quiet_stderr():
    """Silence standard error for the duration: CasADi's Python module prints its C++
    warnings through ``sys.stderr``, other builds straight to file descriptor 2."""
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            saved = os.dup(2)
        except OSError:  # no stderr to silence
            yield
            return
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 2)
                yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


OMP_SCHEDULE = "schedule(dynamic, 1)"  # runs handed out one by one: a core that another
# process slows down takes fewer runs instead of holding up the chunk


def _omp_schedule(source: str) -> str:
    """The generated C with the OpenMP loop over runs scheduled by OMP_SCHEDULE."""
    pragma = "#pragma omp parallel for"
    if source.count(pragma) != 2:
        raise ValueError(f"batch: expected two '{pragma}' loops in the generated C")
    return source.replace(pragma, f"{pragma} {OMP_SCHEDULE}")


_GOMP: list[Any] = []


def _set_threads(n: int) -> None:
    """OpenMP threads of this OS thread's next parallel regions (GNU libgomp)."""
    if not _GOMP:
        try:
            _GOMP.append(ctypes.CDLL("libgomp.so.1").omp_set_num_threads)
        except (OSError, AttributeError):
            _GOMP.append(None)
    if _GOMP[0] is not None:
        _GOMP[0](int(n))


class _Call:
    """A compiled function called through preallocated buffers (no DM round trips)."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.buf, self.run = f.buffer()
        self.out = [np.empty(f.nnz_out(i)) for i in range(f.n_out())]
        for i, r in enumerate(self.out):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *args: np.ndarray) -> np.ndarray:
        for i, a in enumerate(args):
            self.buf.set_arg(i, memoryview(a))
        self.run()
        return self.out[0]


def _slots(grid: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step, its output times in (start, end]: weights (4 SLOTS x N), mask, times."""
    starts = ros.step_times(steps)
    ends = starts + steps
    n = steps.size
    W, M, T = np.zeros((n, SLOTS, 4)), np.zeros((n, SLOTS)), np.zeros((n, SLOTS))
    k = np.clip(np.searchsorted(ends, grid[1:] - 1e-12 * max(1.0, grid[-1]), side="left"), 0, n - 1)
    fill = np.zeros(n, dtype=int)
    for i, kk in enumerate(k):  # grid[0] is the initial state (the accumulator's start)
        j = fill[kk]
        if j >= SLOTS:
            raise ValueError("a step holds more output times than SLOTS")
        s = min(1.0, max(0.0, (grid[i + 1] - starts[kk]) / steps[kk]))
        W[kk, j] = ros.dense_weights(np.array([s]))[0]
        M[kk, j], T[kk, j] = 1.0, grid[i + 1]
        fill[kk] += 1
    return W.reshape(n, 4 * SLOTS).T.copy(), M.T.copy(), T.T.copy()


def _split(arrays: list[np.ndarray]) -> list[tuple[np.ndarray, ...]]:
    """Columns (steps) cut into blocks of BLOCK, the last padded with h = 0 (no-op steps)."""
    n = arrays[0].shape[1]
    padded = -(-n // BLOCK) * BLOCK
    out = []
    for lo in range(0, padded, BLOCK):
        part = []
        for a in arrays:
            blk = np.zeros((a.shape[0], BLOCK))
            take = a[:, lo : min(n, lo + BLOCK)]
            blk[:, : take.shape[1]] = take
            part.append(blk)
        out.append(tuple(part))
    return out


@dataclass
class Batch:
    """Compiled batch runner of one scenario structure (variant, point, reference).

    ``Batch("paper").run(initial=..., plant=..., gains=...)`` returns the metrics of every
    run, one row per run; inputs left out take the scenario's values. ``overrides`` are
    scenario fields by name, as for :func:`wmr_sym.simulate` (e.g. ``{"t_final": 5}``).
    ``n_threads``: OpenMP threads (default: the cores this process may use); ``chunk``:
    runs per call of the compiled loop over runs (each chunk size is compiled once, then
    cached); ``step``: the largest RODAS4 step (s); ``tol_error``: the largest accepted
    error estimate per run; ``flags``: the C compiler's flags.
    """

    scenario: Any = "paper"
    variant: str | None = None
    point: str | None = None
    step: float = ros.DEFAULT_STEP
    tol_error: float = DEFAULT_TOL_ERROR
    n_threads: int | None = None
    chunk: int = DEFAULT_CHUNK
    flags: tuple[str, ...] = ("-O2",)
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from wmr_sym.loop import scenario_loop
        from wmr_sym.sim import output_grid, prepare

        self.sc = prepare(self.scenario, self.variant, self.point, dict(self.overrides))
        sim = self.sc.sim
        self.loop, self.ref = scenario_loop(self.sc)
        self.n_p = int(self.loop.n_p)
        self.grid = output_grid(float(sim["t_final"]), float(sim["dt"]))
        self.dt = float(self.grid[1] - self.grid[0])
        self.bound = float(sim["bound"])
        self.n_threads = int(self.n_threads or n_cores())
        self.max_step = min(float(self.step), SLOTS * self.dt * (1 - 1e-6))
        self._fns: tuple[ca.Function, ca.Function] | None = None
        self._runs: dict[Any, Any] = {}
        self._lock = threading.Lock()

    # -- the numbers of runs (the one packing of wmr_sym.loop) ----------------------------
    def inputs(self, initial=None, plant=None, gains=None, params=None, n=None):
        """(X0, P), one row per run, from per-run arrays (None: the scenario's values)."""
        return self.loop.pack_many(self.sc, self.ref, initial, plant, gains, params, n)

    # -- compiled functions -----------------------------------------------------------------
    def functions(self) -> tuple[ca.Function, ca.Function]:
        """(metric block, coarse block) mapped over ``chunk`` runs, compiled once per
        structure and chunk size and cached on disk (OpenMP where the compiler has it)."""
        if self._fns is None:
            import hashlib
            from pathlib import Path

            from wmr_sym.compiled import compile_library

            loop, chunk = self.loop, int(self.chunk)
            tag = f"{loop.variant}_{loop.point}_{loop.ref_key[0]}"
            names = [f"batch_block_{tag}_omp{chunk}", f"batch_coarse_{tag}_omp{chunk}"]
            this = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()  # this module's code
            extra = f"batch {this} {SLOTS} {BLOCK} {chunk} {OMP_SCHEDULE}"
            recipe = ros._recipe(loop.flow, loop.outputs, extra=extra)

            def build(flags):
                return tuple(
                    compile_library(
                        f"wmr_batch_{tag}",
                        recipe,
                        lambda: _chunk_blocks(loop, tag, chunk),
                        flags,
                        names=names,
                        patch=_omp_schedule,
                    )
                )

            # idle OpenMP threads sleep instead of spinning: between two blocks the main
            # thread runs Python, and on a loaded machine a spinning worker takes its core
            # (measured at load 2.4 on 2 cores: 2 threads 350-400 runs/s spinning, 800-1100
            # sleeping). Read by libgomp when the library below first loads it.
            os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
            try:
                self._fns = build((*self.flags, "-fopenmp"))
            except RuntimeError as err:  # a compiler without OpenMP: the same code, serial
                warnings.warn(
                    f"batch: compiling with -fopenmp failed, running on one thread ({err})"[:300],
                    RuntimeWarning,
                    stacklevel=2,
                )
                self._fns = build(tuple(self.flags))
        return self._fns

    def _calls(self) -> tuple[_Call, _Call]:
        calls = self._runs.get("calls")
        if calls is None:
            calls = self._runs["calls"] = tuple(_Call(f) for f in self.functions())
        return calls

    def _schedule(self, level: int) -> tuple[list[tuple], list[tuple]]:
        """Per block, the inputs of the fine (metric) run at refinement ``level`` and of the
        coarse run (every step doubled), flat in CasADi's column-major order."""
        key = ("schedule", level)
        entry = self._runs.get(key)
        if entry is None:
            t_final, H = float(self.grid[-1]), self.max_step
            fine = ros.cached_schedule(t_final, H, level)
            coarse = ros.cached_schedule(t_final, H, level - 1)
            W, M, TG = _slots(self.grid, fine)

            def flat(blocks):
                return [tuple(np.ravel(a, order="F").copy() for a in blk) for blk in blocks]

            entry = self._runs[key] = (
                flat(_split([ros.step_times(fine)[None, :], fine[None, :], W, M, TG])),
                flat(_split([ros.step_times(coarse)[None, :], coarse[None, :]])),
            )
        return entry

    # -- running ------------------------------------------------------------------------
    def _raw(self, X0: np.ndarray, P: np.ndarray, level: int) -> np.ndarray:
        out = np.full((X0.shape[0], _NOUT), np.nan)
        fine, coarse = self._schedule(level)
        t_final, chunk = float(self.grid[-1]), int(self.chunk)
        with self._lock:  # one set of buffers per batch
            block, cblock = self._calls()
            _set_threads(self.n_threads)
            for lo in range(0, X0.shape[0], chunk):
                rows = np.arange(lo, min(lo + chunk, X0.shape[0]))
                n = rows.size
                take = np.concatenate([rows, np.full(chunk - n, rows[-1])])  # pad the last
                x0, p = np.ascontiguousarray(X0[take].T), np.ascontiguousarray(P[take].T)
                pf = np.ravel(p, order="F").copy()
                with np.errstate(all="ignore"):
                    e0, tau0 = self._e_tau0(x0, p)
                    never = np.full((1, chunk), np.inf)  # the time the bound was left
                    acc = np.vstack([x0, e0**2, np.abs(tau0), never])
                    acc = np.ravel(acc, order="F").copy()
                    for args in fine:
                        acc = block(acc, *args, pf).copy()
                    x2 = np.ravel(x0, order="F").copy()
                    for args in coarse:
                        x2 = cblock(x2, *args, pf).copy()
                    acc = acc.reshape(chunk, _NACC).T
                    x2 = x2.reshape(chunk, N_X).T
                    ef, _ = self._e_tau0(np.ascontiguousarray(acc[:N_X]), p, t_final)
                    est = np.max(np.abs(acc[:5] - x2[:5]), axis=0)
                res = np.vstack([acc[:N_X], ef, acc[N_X:], est[None, :]]).T
                out[rows] = res[:n]
        return out

    def _e_tau0(self, x: np.ndarray, p: np.ndarray, t: float = 0.0):
        """e (phi~ wrapped) and tau of many states (columns), on the VM (two calls per chunk)."""
        n = x.shape[1]
        f = self._runs.get(("e_tau", n))
        if f is None:
            tt, xx, pp = ca.SX.sym("t"), ca.SX.sym("x", N_X), ca.SX.sym("p", self.n_p)
            e, tau = _e_tau(self.loop, tt, xx, pp)
            f = self._runs[("e_tau", n)] = ca.Function("e_tau", [tt, xx, pp], [e, tau]).map(n)
        e, tau = f(t, x, p)
        return np.array(e), np.array(tau)

    def run_raw(self, X0: np.ndarray, P: np.ndarray, tol: float = 1e-3) -> dict[str, np.ndarray]:
        """Metrics of runs given as rows of X0 (n x 8) and P (n x np); see :meth:`run`."""
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        P = np.atleast_2d(np.asarray(P, dtype=float))
        if X0.shape != (X0.shape[0], N_X) or P.shape != (X0.shape[0], self.n_p):
            raise ValueError(
                f"X0 is {X0.shape}, P is {P.shape}; expected (n, {N_X}), (n, {self.n_p})"
            )
        out = self._raw(X0, P, 0)
        level = np.zeros(X0.shape[0], dtype=int)
        left_before = np.full(X0.shape[0], np.nan)  # the bound left one level coarser
        for lv in range(1, MAX_REFINE + 1):  # every step halved, the start-up included
            diverged, confirmed = self._divergence(out, level, left_before)
            redo = np.flatnonzero(
                (diverged & ~confirmed) | (~diverged & ~(out[:, -1] <= self.tol_error))
            )
            if redo.size == 0:
                break
            left_before[redo] = np.where(diverged[redo], out[redo, _TC], np.nan)
            out[redo] = self._raw(X0[redo], P[redo], lv)
            level[redo] = lv
        else:  # the finest level's verdicts
            diverged, confirmed = self._divergence(out, level, left_before)
        res = self._metrics(out, tol, confirmed)
        res["step"] = self.max_step / 2.0**level
        return res

    def _divergence(
        self, out: np.ndarray, level: np.ndarray, left_before: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(diverged, confirmed) per row. A divergence is the loop's when the run leaves the
        bound at the same time at two step sizes, the finer at most ros.CONFIRM_STEP; until
        then it may be a blow-up of the fixed step, and is redone like an inaccurate run."""
        diverged = ~self._finite(out)
        h = self.max_step / 2.0**level
        return diverged, diverged & ros.same_crossing(out[:, _TC], left_before, h, self.dt)

    def _finite(self, out: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return np.all(np.isfinite(out[:, :N_X]), axis=1) & np.all(
                np.abs(out[:, :5]) <= self.bound, axis=1
            )

    def _metrics(self, out: np.ndarray, tol: float, confirmed: np.ndarray) -> dict[str, np.ndarray]:
        xf, ef = out[:, :5], out[:, N_X : N_X + 3]
        diverged = ~self._finite(out)
        estimate = np.where(diverged, np.inf, out[:, -1])  # no final state to estimate
        with np.errstate(invalid="ignore"):
            converged = np.all(np.abs(ef) < tol, axis=1) & ~diverged
        return {
            "final_state": xf,
            "final_error": ef,
            "rms_error": np.sqrt(out[:, N_X + 3 : N_X + 6] / self.grid.size),
            "peak_torque": out[:, N_X + 6 : N_X + 8],
            "converged": converged,
            "diverged": diverged,
            "error_estimate": estimate,
            # False: over the tolerance at the finest step, or a divergence not confirmed
            "accurate": np.where(diverged, confirmed, estimate <= self.tol_error),
        }

    def run(
        self,
        initial: np.ndarray | None = None,
        plant: np.ndarray | None = None,
        gains: np.ndarray | None = None,
        params: np.ndarray | None = None,
        n: int | None = None,
        tol: float = 1e-3,
    ) -> dict[str, np.ndarray]:
        """Metrics of n runs; every input is one row per run (None: the scenario's value).

        ``initial``: n x 5 ``[x, y, phi (rad), v, omega]`` of C_c; ``plant``: the plant
        robot's parameters in the order of ``sc.plant_names`` (n x 7 in the order of
        :data:`wmr_sym.PARAM_NAMES` for the paper's robot); ``gains``: n x 5
        ``[k_x, k_y, k_phi, K_1, K_2]``; ``params``: the controller's model (``sc.param_names``).
        Returns arrays with n rows: final_state (5), final_error (3, phi~ wrapped),
        rms_error (3), peak_torque (2, N m), converged and diverged (bool),
        error_estimate (final state; inf for a diverged run), accurate (estimate <=
        tol_error; for a diverged run: confirmed at two step sizes) and step (s).
        """
        X0, P = self.inputs(initial, plant, gains, params, n)
        return self.run_raw(X0, P, tol)


_BATCHES: dict[tuple, Batch] = {}


def batch_for(scenario: Any = "paper", **kwargs: Any) -> Batch:
    """A cached :class:`Batch` (compiled once per process and structure)."""
    key = (str(scenario), tuple(sorted((k, repr(v)) for k, v in kwargs.items())))
    b = _BATCHES.get(key)
    if b is None:
        b = _BATCHES[key] = Batch(scenario, **kwargs)
    return b


def run_batch(
    scenario: Any = "paper", *, tol: float = 1e-3, **kwargs: Any
) -> dict[str, np.ndarray]:
    """One shot: ``run_batch('paper', initial=..., plant=..., gains=...)``; see :meth:`Batch.run`."""
    names = ("initial", "plant", "gains", "params", "n")
    inputs = {k: kwargs.pop(k) for k in names if k in kwargs}
    return batch_for(scenario, **kwargs).run(**inputs, tol=tol)


__all__ = [
    "Batch",
    "GAIN_NAMES",
    "INITIAL_NAMES",
    "METRICS",
    "PARAM_NAMES",
    "batch_for",
    "run_batch",
]
