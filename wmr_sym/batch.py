"""Many closed-loop runs at once: a compiled fixed-step RK4 loop, mapped over runs on threads.

One run is the simulator's closed loop (:func:`wmr_sym.sim.closed_loop`: the generated
functions inlined in SX, same parameter layout as :func:`wmr_sym.sim.simulate`)
integrated with classical RK4, ``m`` equal substeps per output interval of the
scenario's grid (``sim.dt``). ``fold`` runs the time loop; at every output time the
tracking error (phi~ wrapped) and the applied torque update a running sum of squares and
a running peak. The run function is compiled to C
(:func:`wmr_sym.compiled.compile_function`) and ``map(n, "thread", n_threads)`` spreads
a chunk of runs over the cores, so Python's overhead is paid once per chunk.

Step size. The loop is stiff: its velocity mode has lambda ~ -K_2 / Mbar_22 (-1207 1/s
for the paper), and RK4 is stable only for ``|lambda| h < 2.785``. Each run's spectral
radius rho of d(ode)/dx at its initial state picks its ``m``: the smallest ``m >= m0``
(``m0`` from ``max_step``) with ``rho h <= stability`` (2.6; above ``2 m0`` rounded up
on a 1.25-geometric ladder, so few variants are compiled).
The first ``startup`` seconds (the initial transient of the fast mode, whose RK4
damping at ``|lambda| h ~ 2.4`` is far from exact) use steps ``<= startup_step``.

Accuracy against CVODES at rtol = atol = 1e-13, with the defaults (h = 2 ms, 0.1 ms for
the first 0.05 s): on the paper run and two perturbed runs (initial pose, +-15 % plant
mismatch, other gains, k_phi = 0) the final state is within 1.0e-8, the final error
within 2.5e-9, the RMS error within 1.1e-8, the peak torque exact (it is at t = 0). The
start-up refinement matters: the error made in the first few ms of the fast transient
is not damped later (it shifts the robot along the path); with 0.5 ms there, one of
those runs ends 7e-6 off, and with plain RK4 at 1 ms throughout 2.4e-4 off. The metrics follow
:class:`wmr_sym.sim.SimResult`: sampled on the output grid, phi~ wrapped into
(-pi, pi], converged = every |final error| < tol.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym import PARAM_NAMES
from wmr_sym.compiled import compile_function

GAIN_NAMES = ("k_x", "k_y", "k_phi", "K_1", "K_2")
INITIAL_NAMES = ("x", "y", "phi", "v", "omega")  # phi in rad
METRICS = ("final_state", "final_error", "rms_error", "peak_torque", "converged", "diverged")
DEFAULT_MAX_STEP = 2e-3  # s: the largest RK4 step
DEFAULT_STARTUP = 0.05  # s integrated with the finer step below (the initial transient)
DEFAULT_STARTUP_STEP = 1e-4  # s
DEFAULT_STABILITY = 2.6  # largest rho * h accepted (RK4's real stability bound is 2.785)
DEFAULT_CHUNK = 256  # runs per call of the compiled, threaded map
MAX_SUBSTEPS = 640  # at most this many RK4 steps per output interval (stiffer runs diverge)
_NX = 8  # [x, y, phi, v, omega, x_r, y_r, phi_r]
_NOUT = 16  # x_f (8), e_f (3), sum of e^2 (3), peak |tau| (2)


def n_cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _wrap(a):
    return ca.atan2(ca.sin(a), ca.cos(a))


def _ladder(m: int, m0: int) -> int:
    """m itself up to 2 m0, else the next of 2 m0 * 1.25^j (capped at MAX_SUBSTEPS)."""
    if m <= 2 * m0:
        return m
    v = 2.0 * m0
    while math.ceil(v - 1e-9) < m:
        v *= 1.25
    return min(int(math.ceil(v - 1e-9)), MAX_SUBSTEPS)


def _substeps(dt: float, step: float) -> int:
    return max(1, int(math.ceil(dt / float(step) - 1e-9)))


@dataclass
class Batch:
    """Compiled batch runner of one scenario structure (variant, point, reference, grid).

    ``Batch("paper").run(initial=..., plant=..., gains=...)`` returns the metrics of every
    run, one row per run; inputs left out take the scenario's values. ``overrides`` are
    scenario fields by name, as for :func:`wmr_sym.simulate` (e.g. ``{"t_final": 5}``).
    """

    scenario: Any = "paper"
    variant: str | None = None
    point: str | None = None
    max_step: float = DEFAULT_MAX_STEP
    startup: float = DEFAULT_STARTUP
    startup_step: float = DEFAULT_STARTUP_STEP
    stability: float = DEFAULT_STABILITY
    n_threads: int | None = None
    chunk: int = DEFAULT_CHUNK
    flags: tuple[str, ...] = ("-O2",)
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from wmr_sym.reference import make_reference
        from wmr_sym.sim import closed_loop, output_grid, prepare

        self.sc = prepare(self.scenario, self.variant, self.point, dict(self.overrides))
        sim = self.sc.sim
        self.ref = make_reference(self.sc)
        self.loop = closed_loop(
            sim["variant"], sim["point"], self.ref, self.sc.robot, self.sc.plant_robot
        )
        self.n_p = int(self.loop.n_p)
        self.grid = output_grid(float(sim["t_final"]), float(sim["dt"]))
        self.dt = float(self.grid[1] - self.grid[0])
        self.substeps = _substeps(self.dt, self.max_step)
        self.n_startup = min(self.grid.size - 1, int(math.ceil(self.startup / self.dt - 1e-9)))
        self.bound = float(sim["bound"])
        self.n_threads = int(self.n_threads or n_cores())
        self._runs: dict[int, ca.Function] = {}
        self._maps: dict[tuple[int, int], ca.Function] = {}
        self._radius: ca.Function | None = None

    # -- the numbers of one run (the simulator's layout) ----------------------------------
    def parameters(self, plant=None, gains=None, params=None, tau_max=None) -> np.ndarray:
        """P = [p_c, p_plant, k, K, tau_max, bound, rp] of one run (sim.simulate's layout)."""
        sc = self.sc
        p_c = np.asarray(sc.p if params is None else params, dtype=float)
        p_pl = np.asarray(sc.p_plant if plant is None else plant, dtype=float)
        g = np.asarray([*sc.k, *sc.K] if gains is None else gains, dtype=float)
        tmax = float(sc.sim["tau_max"]) if tau_max is None else float(tau_max)
        tmax = tmax or math.inf
        return np.concatenate([p_c, p_pl, g, [tmax, self.bound], self.ref.values])

    def initial_state(self, initial=None) -> np.ndarray:
        """X0 = [x, y, phi, v, omega, x_r, y_r, phi_r] of one run."""
        x0 = [*self.sc.q0, *self.sc.V0] if initial is None else initial
        return np.concatenate([np.asarray(x0, dtype=float), self.ref.pose0])

    # -- the compiled functions ----------------------------------------------------------
    def run_function(self, m: int | None = None) -> ca.Function:
        """Compiled ``run(x0[8], p) -> out[16]`` with m RK4 steps per output interval.

        out = x_f (8), e_f (3, phi~ wrapped), sum over the grid of e^2 (3), peak |tau| (2).
        """
        m = int(m or self.substeps)
        fn = self._runs.get(m)
        if fn is None:
            fn = self._runs[m] = compile_function(self._build_run(m), self.flags)
        return fn

    def _build_run(self, m: int) -> ca.Function:
        n = self.grid.size - 1
        n_a = self.n_startup
        m_a = max(m, _substeps(self.dt, self.startup_step))
        X0, P = ca.MX.sym("x0", _NX), ca.MX.sym("p", self.n_p)
        e0, tau0 = self._e_tau(ca.MX(self.grid[0]), X0, P)
        acc = ca.vertcat(X0, e0**2, ca.fabs(tau0))
        t_k = ca.DM(self.grid[:-1]).T
        if n_a > 0:  # the start-up transient, on the finer step
            acc = self._interval(m_a, f"wmr_startup_{m_a}").fold(n_a)(acc, t_k[:, :n_a], P)
        if n_a < n:
            acc = self._interval(m, f"wmr_interval_{m}").fold(n - n_a)(acc, t_k[:, n_a:], P)
        ef, _ = self._e_tau(ca.MX(self.grid[-1]), acc[:_NX], P)
        out = ca.vertcat(acc[:_NX], ef, acc[_NX:])
        return ca.Function(f"wmr_batch_run_{m}", [X0, P], [out], ["x0", "p"], ["out"])

    def _interval(self, m: int, name: str) -> ca.Function:
        """One output interval: m RK4 steps, then the error and torque update the metrics.

        Blocks of up to 5 RK4 steps are inlined in SX (with common subexpressions
        shared); more steps fold such a block, which keeps the C code small.
        """
        loop, nx = self.loop, _NX
        h = self.dt / m
        block = max(b for b in range(1, min(m, 5) + 1) if m % b == 0)
        acc, t, p = ca.SX.sym("acc", nx + 5), ca.SX.sym("t"), ca.SX.sym("p", self.n_p)
        xx = acc[:nx]
        for i in range(block):
            ti = t + i * h
            k1 = loop.rhs(ti, xx, p)
            k2 = loop.rhs(ti + h / 2, xx + h / 2 * k1, p)
            k3 = loop.rhs(ti + h / 2, xx + h / 2 * k2, p)
            k4 = loop.rhs(ti + h, xx + h * k3, p)
            xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if block == m:  # one SX function: the steps and the metrics update
            e, tau = self._e_tau(t + self.dt, xx, p)
            nxt = ca.vertcat(xx, acc[nx : nx + 3] + e**2, ca.fmax(acc[nx + 3 :], ca.fabs(tau)))
            return ca.Function(name, [acc, t, p], [ca.cse(nxt)], ["acc", "t", "p"], ["acc_next"])
        xt = ca.vertcat(acc[:nx], t)
        steps = ca.Function(f"{name}_block", [xt, p], [ca.cse(ca.vertcat(xx, t + block * h))])
        am, tm, pm = ca.MX.sym("acc", nx + 5), ca.MX.sym("t"), ca.MX.sym("p", self.n_p)
        xe = steps.fold(m // block)(ca.vertcat(am[:nx], tm), pm)[:nx]
        e, tau = self._e_tau(tm + self.dt, xe, pm)
        nxt = ca.vertcat(xe, am[nx : nx + 3] + e**2, ca.fmax(am[nx + 3 :], ca.fabs(tau)))
        return ca.Function(name, [am, tm, pm], [nxt], ["acc", "t", "p"], ["acc_next"])

    def _e_tau(self, t, x, p):
        out = self.loop.outputs(t=t, x=x, p=p)
        e = out["e"]
        return ca.vertcat(e[0], e[1], _wrap(e[2])), out["tau"]

    def _map(self, m: int, n: int) -> ca.Function:
        fn = self._maps.get((m, n))
        if fn is None:
            threads = max(1, min(self.n_threads, n))
            fn = self._maps[(m, n)] = self.run_function(m).map(n, "thread", threads)
        return fn

    # -- step selection --------------------------------------------------------------------
    def spectral_radius(self, X0: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Per run, the spectral radius of d(ode)/dx at the initial state (1/s)."""
        if self._radius is None:
            x, p = ca.SX.sym("x", _NX), ca.SX.sym("p", self.n_p)
            jac = ca.jacobian(self.loop.rhs(self.grid[0], x, p), x)
            self._radius = ca.Function("loop_jacobian", [x, p], [jac])
        X0, P = np.atleast_2d(X0), np.atleast_2d(P)
        n = X0.shape[0]
        J = np.array(self._radius.map(n)(X0.T, P.T)).reshape(_NX, n, _NX)
        J = np.transpose(J, (1, 0, 2))  # runs x rows x cols
        with np.errstate(invalid="ignore"):
            good = np.all(np.isfinite(J), axis=(1, 2))
            rho = np.full(n, np.inf)
            if np.any(good):
                rho[good] = np.max(np.abs(np.linalg.eigvals(J[good])), axis=1)
        return rho

    def substeps_for(self, X0: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Per run, the RK4 steps per output interval: the fewest (at least ``m0``) with
        ``rho h <= stability``; above ``2 m0`` rounded up to ``2 m0 1.25^j`` so that few
        distinct functions are compiled."""
        rho = self.spectral_radius(X0, P)
        with np.errstate(invalid="ignore", over="ignore"):
            # a non-finite initial state (rho = inf) runs on m0 and is reported diverged
            need = np.ceil(np.where(np.isfinite(rho), rho * self.dt / self.stability, 0.0))
        m = np.maximum(self.substeps, np.minimum(need, MAX_SUBSTEPS)).astype(int)
        return np.array([_ladder(int(mi), self.substeps) for mi in m], dtype=int)

    # -- running ------------------------------------------------------------------------
    def run_raw(self, X0: np.ndarray, P: np.ndarray, tol: float = 1e-3) -> dict[str, np.ndarray]:
        """Metrics of runs given as rows of X0 (n x 8) and P (n x np); see :meth:`run`."""
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        P = np.atleast_2d(np.asarray(P, dtype=float))
        if X0.shape != (X0.shape[0], _NX) or P.shape != (X0.shape[0], self.n_p):
            raise ValueError(
                f"X0 is {X0.shape}, P is {P.shape}; expected (n, {_NX}), (n, {self.n_p})"
            )
        out = np.full((X0.shape[0], _NOUT), np.nan)
        m = self.substeps_for(X0, P)
        for mj in np.unique(m):
            idx = np.flatnonzero(m == mj)
            for lo in range(0, idx.size, self.chunk):
                rows = idx[lo : lo + self.chunk]
                res = self._map(int(mj), rows.size)(X0[rows].T, P[rows].T)
                out[rows] = np.array(res).T
        res = self._metrics(out, tol)
        res["substeps"] = m
        return res

    def _metrics(self, out: np.ndarray, tol: float) -> dict[str, np.ndarray]:
        xf, ef = out[:, :5], out[:, 8:11]
        with np.errstate(invalid="ignore"):
            diverged = ~np.all(np.isfinite(out[:, :_NX]), axis=1) | np.any(
                np.abs(xf) > self.bound, axis=1
            )
            converged = np.all(np.abs(ef) < tol, axis=1) & ~diverged
        return {
            "final_state": xf,
            "final_error": ef,
            "rms_error": np.sqrt(out[:, 11:14] / self.grid.size),
            "peak_torque": out[:, 14:16],
            "converged": converged,
            "diverged": diverged,
        }

    def inputs(self, initial=None, plant=None, gains=None, params=None, n=None):
        """(X0, P), one row per run, from per-run arrays (None: the scenario's values)."""
        given = [a for a in (initial, plant, gains, params) if a is not None]
        sizes = {np.atleast_2d(a).shape[0] for a in given}
        if n is not None:
            sizes.add(int(n))
        if len(sizes) > 1:
            raise ValueError(f"inputs disagree on the number of runs: {sorted(sizes)}")
        n = sizes.pop() if sizes else 1

        def rows(a, width, name):
            if a is None:
                return [None] * n
            a = np.atleast_2d(np.asarray(a, dtype=float))
            if a.shape[1] != width:
                raise ValueError(f"{name}: expected {width} columns, got {a.shape[1]}")
            return list(a)

        ini, pl = rows(initial, 5, "initial"), rows(plant, len(self.sc.plant_names), "plant")
        ga, pc = rows(gains, 5, "gains"), rows(params, len(self.sc.param_names), "params")
        X0 = np.array([self.initial_state(ini[i]) for i in range(n)])
        P = np.array([self.parameters(pl[i], ga[i], pc[i]) for i in range(n)])
        return X0, P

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

        ``initial``: n x 5 ``[x, y, phi (rad), v, omega]`` of C_c; ``plant``: n x 7 plant
        parameters in the order of :data:`wmr_sym.PARAM_NAMES`; ``gains``: n x 5
        ``[k_x, k_y, k_phi, K_1, K_2]``; ``params``: n x 7, the controller's model.
        Returns arrays with n rows: final_state (5), final_error (3, phi~ wrapped),
        rms_error (3), peak_torque (2, N m), converged and diverged (bool), substeps.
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
