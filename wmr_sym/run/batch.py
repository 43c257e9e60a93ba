"""Many closed-loop runs at once: compiled RODAS4, mapped over runs on threads.

One run is the simulator's closed loop (:class:`wmr_sym.loop.closed_loop.ClosedLoop`, the same
parameter layout as :func:`wmr_sym.simulate`) integrated by the L-stable Rosenbrock
method of :mod:`wmr_sym.integrate.rosenbrock` on the fixed step schedule of
:func:`wmr_sym.integrate.rosenbrock.schedule` (geometric start-up, then equal steps of at most
``step``, default 160 ms; the start-up grows by 1.2 to 1 ms, then by 1.08).
Each step evaluates its dense output at the output times it contains, where the
tracking error (phi~ wrapped) updates a running sum of squares and the final window's
statistics of :mod:`wmr_sym.run.outcome` (largest and smallest e per sub-window), and at
``IN_STEP`` of every step and at the output times of the steps shorter than four output
intervals, where the applied torque and the wheel speeds update their running peaks. In
a longer step nothing is evaluated at the output times: e there is the polynomial
(degree 4) through e at the step's start and at ``IN_LONG_STEP`` (its nodes,
:func:`interpolation_nodes`; interpolation error about 1e-9 m on the paper's 160 ms
steps, below the integration's own), the state the dense output's sum; the law (e, the
torque, the wheel speeds) is evaluated at the nodes, for a group of runs at once (lanes, below):
the cost of the metrics grows with the steps, and per output sample is a few
multiply-adds. The position error updates the settling time at
every sample: the metrics of the continuous solution.
A small C driver (``_DRIVER``), compiled with the two SX steps into one
library per structure (:func:`wmr_sym.integrate.compiled.build_library`, ``-fopenmp``) and called
through ctypes, hands out groups of runs to OpenMP threads (``#pragma omp for``; each
thread's buffers allocated once) and, in each group, loops over the steps, each step
reading and writing two local buffers in turn: no calls back into CasADi per step. A
group is as wide as the machine's vectors (``WMR_LANES``: 8 runs in AVX-512, else 4 in
AVX2, else the scalar step once per lane; :mod:`wmr_sym.integrate.lanes`, every lane the
scalar step bit for bit): it takes its fine run's steps, the law at its long steps' nodes
and its states at the output times together, then each run's metrics over them, then its
coarse run, compared with the fine one in lanes too. The step sizes, output times and weights are inputs
shared by the runs: a new ``t_final`` or output grid never recompiles. (OpenMP, not
CasADi's ``map(n, "thread")``: that one starts new threads on every call, and the page
faults of their fresh stacks cost as much as the second core gains; measured 1.3x on 2
cores against 1.95x.) Without OpenMP in the compiler the same driver runs in one thread;
without a compiler the same steps run on CasADi's VM.

Error estimate (step doubling). Every run is integrated a second time with every step
doubled, and the two dense outputs are compared at every output time:
``error_estimate = max_t max_i |x_i(t) - x_i(t; 2 h)| / max(1, |x_i(t)|)`` over [x, y,
phi, v, omega] (the whole trajectory: the metrics come from it, not from the final state
alone), ``final_error_estimate = max |x_f - x_f(2 h)|``. A run whose final estimate
exceeds ``tol_error`` (default 1e-6) or whose trajectory estimate exceeds
``tol_trajectory`` (default: the outcome tolerance ``tol``) is redone with every step
halved (the start-up too; up to ``MAX_REFINE`` times); ``step`` records its largest step.
On a run whose applied torque has kinks (it reaches tau_max, or a wheel nears its speed
limit: :meth:`Batch.kinked`) one doubling is not a bound (a step across a kink has an
error set by where the kink falls in it), so there both estimates are ``KINKED_FACTOR``
times the larger of the last two doublings, d(h) and d(2 h) (:meth:`Batch._bounded`; such
a run is refined at least once). ``accurate`` is true only when the estimates the row
reports are within the tolerances.
A run that leaves ``sim.bound`` is redone the same way until two step sizes of at most
10 ms (``rosenbrock.CONFIRM_STEP``) agree on when it
left (then it is ``diverged`` and ``accurate``; its estimate is inf): a blow-up of the
fixed step is not a divergence of the loop. The metrics follow
:class:`wmr_sym.run.sim.SimResult`: RMS on the output grid, phi~ wrapped into
(-pi, pi]; outcome by :func:`wmr_sym.run.outcome.classify` (converged = its class).
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.integrate import lanes
from wmr_sym.integrate import rosenbrock as ros
from wmr_sym.integrate.compiled import DEFAULT_FLAGS, CompileError, c_function, work_sizes
from wmr_sym.integrate.lanes import LANES, lanes_source
from wmr_sym.loop.closed_loop import INITIAL_NAMES, N_KINKS, N_X
from wmr_sym.loop.scenario import GAIN_NAMES
from wmr_sym.model.loader import PARAM_NAMES
from wmr_sym.model.trig import share_angle_differences
from wmr_sym.run import outcome
from wmr_sym.run.batch_c import DRIVER_C as _DRIVER

METRICS = (
    "final_state",
    "final_error",
    "rms_error",
    "peak_torque",
    "peak_wheel_speed",
    "settling_time",
    "converged",
    "diverged",
    "outcome",
    *outcome.OUTCOME_COLUMNS,
    "error_estimate",
    "final_error_estimate",
    "accurate",
    "step",
)
DEFAULT_TOL_ERROR = 1e-6  # largest accepted final-state error estimate per run
DEFAULT_CHUNK = 1024  # runs per call of the compiled driver (bounds its working memory)
MAX_REFINE = 4  # halvings of the step for runs over the tolerance
#: a kinked run (:meth:`Batch.kinked`): its applied torque reached tau_max within this
#: (relative), or a wheel came within KINKED_WHEEL x its speed limit
KINKED_TAU = 1e-6
KINKED_WHEEL = 0.85
#: a kinked run's error estimate: this times the larger of its last two step doublings
KINKED_FACTOR = 4.0
_NWIN = 3 * outcome.N_SUBWINDOWS  # window max (and min) of e: sub-window x component
#: accumulator of a run: x (8), sum of e^2 (3), peak |tau| (2), time the bound was left (1),
#: settling time (1; inf: not settled), the previous sample's position error (1), the
#: window max and min of e (2 x _NWIN), peak |wheel speed| (2)
_NACC = N_X + 10 + 2 * _NWIN
#: raw output of a run: x_f, e_f, the accumulator after x, the final-state estimate and the
#: trajectory estimate (largest difference at the output times)
_NOUT = N_X + 3 + (_NACC - N_X) + 2
_SQ = N_X + 3  # raw columns: sum of e^2 (3), peak |tau| (2), then
_TC = N_X + 8  # the time the bound was left (inf: never),
_SETTLE = N_X + 9  # the settling time (inf: not settled),
_WIN = N_X + 11  # the window max (_NWIN), then min (_NWIN)
_PW = _WIN + 2 * _NWIN  # the peak |omega_R|, |omega_L|
DEFAULT_BAND = outcome.SETTLE_BAND  # m: settled once the position error stays below it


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


def run_step(loop, name: str) -> ca.Function:
    """``(x, t, h, p) -> (x1, coef, beyond)``: one RODAS4 step (its dense output ``coef``)
    and whether its start is past the divergence bound (1.0) or not (0.0)."""
    step = ros.step_function(loop.flow, f"{name}_rodas4", loop.beyond)
    x, t, h, p = ca.SX.sym("x", N_X), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("p", loop.n_p)
    x1, coef, _ = step(x, t, h, p)
    beyond = ca.if_else(loop.beyond(x, p), 1.0, 0.0)
    outs = ca.vertsplit(ca.cse(ca.vertcat(x1, coef, beyond)), [0, N_X, 5 * N_X, 5 * N_X + 1])
    return ca.Function(name, [x, t, h, p], outs, ["x", "t", "h", "p"], ["x1", "coef", "beyond"])


def output_metrics(loop, name: str, kinks: bool = True) -> ca.Function:
    """``(coef, w, t, p) -> (e, abs_tau, x, kink, abs_w)`` at one sample time inside a step: the
    dense output ``x`` (weights ``w``, :func:`wmr_sym.integrate.rosenbrock.dense_weights`;
    its [x, y, phi, v, omega]), the tracking error e there (phi~ wrapped), |tau| and the
    functions whose zeros are the applied torque's kinks under a wheel speed limit
    (:meth:`wmr_sym.loop.closed_loop.ClosedLoop.kinks`; all 1 without one, and always
    with ``kinks=False``: the driver's function for runs without a wheel speed limit,
    which then costs no more than before the kinks were searched) and |wheel speeds|."""
    coef, w = ca.SX.sym("coef", 4 * N_X), ca.SX.sym("w", 4)
    t, p = ca.SX.sym("t"), ca.SX.sym("p", loop.n_p)
    x = ros.dense_state(w, coef, N_X)
    e, tau = _e_tau(loop, t, x, p, _wrap_floor)
    kink = loop.kinks(t, x, p) if kinks else ca.SX.ones(N_KINKS)
    wheels = loop.outputs(t=t, x=x, p=p)["wheel_speeds"]
    outs = ca.vertcat(e, ca.fabs(tau), x[:5], kink, ca.fabs(wheels))
    outs = ca.vertsplit(ca.cse(outs), [0, 3, 5, 10, 10 + N_KINKS, 12 + N_KINKS])
    names = ["e", "abs_tau", "x", "kink", "abs_w"]
    f = ca.Function(name, [coef, w, t, p], outs, ["coef", "w", "t", "p"], names)
    return share_angle_differences(f, either=True)


def output_error(loop, name: str) -> ca.Function:
    """``(coef, w, t, p) -> (e, x)``: the tracking error e (phi~ wrapped) and the dense output
    ``x`` ([x, y, phi, v, omega]) at one sample time, the same expressions as
    :func:`output_metrics` without the torque, the kinks and the wheel speeds: the driver's
    function at the output times where only e is needed (the RMS sums, the final window's
    statistics, the settling time), a fraction of the law's operations and sines."""
    coef, w = ca.SX.sym("coef", 4 * N_X), ca.SX.sym("w", 4)
    t, p = ca.SX.sym("t"), ca.SX.sym("p", loop.n_p)
    x = ros.dense_state(w, coef, N_X)
    e, _ = _e_tau(loop, t, x, p, _wrap_floor)
    wheels = loop.outputs(t=t, x=x, p=p)["wheel_speeds"]
    outs = ca.vertsplit(ca.cse(ca.vertcat(e, x[:5], ca.fabs(wheels))), [0, 3, 8, 10])
    f = ca.Function(name, [coef, w, t, p], outs, ["coef", "w", "t", "p"], ["e", "x", "abs_w"])
    return share_angle_differences(f, either=True)


OMP_SCHEDULE = "schedule(dynamic, 1)"  # runs handed out one by one: a core that another
# process slows down takes fewer runs instead of holding up the others


def driver_source(
    step: ca.Function, metric: ca.Function, metric_k: ca.Function, metric_e: ca.Function,
    name: str, inv: int,
) -> str:  # fmt: skip
    """The C of the batch driver ``name`` (``_DRIVER``) calling the compiled step and
    :func:`output_metrics` without the kinks (``metric``, for runs without a wheel speed
    limit) and with them (``metric_k``); ``inv``: the row of P holding 1 / wheel_speed_max."""
    nodes, interp = interpolation_nodes()
    den = [1.0 / math.prod(a - b for b in nodes if b != a) for a in nodes]
    return _DRIVER.format(
        name=name,
        step=step.name(),
        metric=metric.name(),
        metric_k=metric_k.name(),
        metric_e=metric_e.name(),
        schedule=OMP_SCHEDULE,
        nacc=_NACC,
        nx=N_X,
        ncoef=4 * N_X,
        lanes=LANES,
        lanes_fn=f"{name}_lanes",
        lblock=f"{LANES} * {4 * N_X + 1}",
        bsize=4 * N_X + 1,
        mlanes_fn=f"{name}_mlanes",
        nodesz=7 * (len(nodes) - 1),
        nwin=_NWIN,
        np=step.size1_in(3),
        nk=N_KINKS,
        inv=inv,
        margin=repr(KINK_MARGIN),
        band=repr(KINK_BAND),
        kink_iter=KINK_ITER,
        kink_tol=repr(KINK_TOL),
        nn=len(nodes),
        interp_on=int(interp),
        lagrange_nodes=", ".join(repr(float(v)) for v in nodes),
        lagrange_den=", ".join(repr(float(v)) for v in den),
        pi=repr(math.pi),
        two_pi=repr(2 * math.pi),
        **work_sizes(step, metric, metric_k, metric_e),
    )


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


class _Driver:
    """The compiled batch driver through ctypes (releases the GIL while it runs)."""

    def __init__(self, lib, name: str):
        ll, ptr = ctypes.c_longlong, ctypes.c_void_p
        self._lib, self._fn = c_function(lib, name, [ll] * 4 + [ptr] * 19)  # library kept
        width = int(c_function(lib, f"{name}_width", [])[1]())
        #: (runs per group, whether in vector registers)
        self.lanes: tuple[int, bool] = (abs(width), width > 0)

    def __call__(
        self, acc0: np.ndarray, p: np.ndarray, fine, coarse, band: float
    ) -> tuple[np.ndarray, np.ndarray]:
        n = acc0.shape[0]
        acc, x2 = np.empty((n, _NACC)), np.empty((n, N_X + 1))
        arrays = (acc0, p, *fine, *coarse, np.array([band], float), acc, x2)
        assert all(a.flags.c_contiguous for a in arrays)
        assert all(fine[i].dtype == np.int64 for i in (2, 5, 6, 7)) and coarse[2].dtype == np.int64
        n_slots = int(fine[5].max(initial=-1)) + 1
        rc = self._fn(n, fine[0].size, coarse[0].size, n_slots, *(a.ctypes.data for a in arrays))
        if rc:
            raise RuntimeError(f"batch: the compiled step failed (code {rc})")
        return acc, x2


class _VMDriver:
    """The driver's work on CasADi's VM (no compiler; same answers, slower), step by step."""

    lanes = (1, False)  # one run at a time

    def __init__(
        self, step: ca.Function, metric: ca.Function, metric_k: ca.Function,
        metric_e: ca.Function, inv: int,
    ):  # fmt: skip
        self.step, self.metric, self.metric_k, self.inv = step, metric, metric_k, inv
        self.metric_e = metric_e

    def _at(self, coef, w, t, p, kinks: bool = True) -> list[np.ndarray]:
        f = self.metric_k if kinks else self.metric
        return [np.array(v).ravel() for v in f(coef, w, t, p)]

    def _kink(self, coef, tk, hk, p, m, sa, sb, ga, gb):
        """``_kink`` of the C driver: the peak at kink m between fractions sa and sb."""

        def at(c):
            s = sa + c * (sb - sa)
            _, abs_tau, _, kink, _ = self._at(coef, ros.dense_weights([s])[0], tk + s * hk, p)
            return abs_tau, kink

        return illinois(at, m, ga, gb)

    def _fine(self, a: np.ndarray, p: np.ndarray, fine, band: float):
        t, h, first, w, tg, slot, win, full, _ = fine
        x, sq, peak, left = a[:N_X], a[N_X : N_X + 3], a[N_X + 3 : N_X + 5], a[N_X + 5]
        settle, prev_err, prev_t = a[N_X + 6], a[N_X + 7], 0.0
        wmax, wmin = (
            a[N_X + 8 : N_X + 8 + _NWIN].copy(),
            a[N_X + 8 + _NWIN : N_X + 8 + 2 * _NWIN].copy(),
        )
        peakw = a[N_X + 8 + 2 * _NWIN :].copy()
        xs = np.zeros((int(slot.max(initial=-1)) + 1, 5))
        envelope, carried, kprev, tprev = p[self.inv] > 0, False, None, None
        for k in range(t.size):
            x1, coef, beyond = self.step(x, t[k], h[k], p)
            if float(beyond) != 0 and t[k] < left:
                left = t[k]
            sprev = 0.0
            if envelope and not carried:
                _, tprev, _, kprev, _ = self._at(coef, [1.0, 0.0, 0.0, 0.0], t[k], p)
            carried = False
            for j in range(first[k], first[k + 1]):
                if not envelope and not full[j]:  # e alone: an output time of a long step
                    e, xd, _ = (np.array(v).ravel() for v in self.metric_e(coef, w[j], tg[j], p))
                else:
                    e, abs_tau, xd, kink, abs_w = self._at(coef, w[j], tg[j], p, envelope)
                    peak = np.fmax(peak, abs_tau)
                    peakw = np.fmax(peakw, abs_w)
                if envelope:
                    s = w[j][1]
                    for m in kinks_to_solve(kprev, kink, tprev, abs_tau, peak):
                        kp = self._kink(coef, t[k], h[k], p, m, sprev, s, kprev[m], kink[m])
                        peak = np.fmax(peak, kp)
                    kprev, tprev, sprev, carried = kink, abs_tau, s, s == 1.0
                err = math.sqrt(e[0] * e[0] + e[1] * e[1])
                if not err <= band:
                    settle = math.inf
                elif not prev_err <= band:
                    settle = prev_t + (tg[j] - prev_t) * (prev_err - band) / (prev_err - err)
                prev_err, prev_t = err, tg[j]
                if slot[j] < 0:
                    continue
                sq = sq + e**2
                xs[slot[j]] = xd
                if win[j] >= 0:
                    m = slice(3 * win[j], 3 * win[j] + 3)
                    wmax[m], wmin[m] = np.fmax(wmax[m], e), np.fmin(wmin[m], e)
            x = np.array(x1).ravel()
        acc = np.concatenate([x, sq, peak, [left, settle, prev_err], wmax, wmin, peakw])
        return acc, xs

    def __call__(
        self, acc0: np.ndarray, p: np.ndarray, fine, coarse, band: float
    ) -> tuple[np.ndarray, np.ndarray]:
        acc, x2 = np.empty((acc0.shape[0], _NACC)), np.empty((acc0.shape[0], N_X + 1))
        tc, hc, firstc, wc, slotc = coarse
        for r in range(acc0.shape[0]):
            acc[r], xs = self._fine(acc0[r], p[r], fine, band)
            x, diff = acc0[r, :N_X], 0.0
            for k in range(tc.size):
                x1, coef, _ = self.step(x, tc[k], hc[k], p[r])
                c = np.array(coef).ravel().reshape(4, N_X)[:, :5]
                for j in range(firstc[k], firstc[k + 1]):
                    d = np.max(
                        np.abs(wc[j] @ c - xs[slotc[j]]) / np.fmax(1.0, np.abs(xs[slotc[j]]))
                    )
                    diff = d if (d > diff or d != d) else diff
                x = np.array(x1).ravel()
            x2[r] = np.concatenate([x, [diff]])
        return acc, x2


#: fractions of each fine step where the peak torque and the settling time are sampled
#: besides the output times (dense output): maxima within steps, at any step size. Only in
#: steps shorter than len(IN_STEP) output intervals: in a longer step the output times are
#: the denser samples, so the samples are never further apart than min(dt, h / 4) either way
IN_STEP = (0.25, 0.5, 0.75, 1.0)
#: fractions of each longer step (len(IN_STEP) output intervals or more) where the applied
#: torque and the wheel speeds are evaluated for their peaks: there the output times only
#: evaluate the tracking error e (:func:`output_error`, for the RMS, the final window and
#: the settling time), so the law's cost grows with the steps, not with the output samples
IN_LONG_STEP = IN_STEP


def interpolation_nodes() -> tuple[tuple[float, ...], bool]:
    """(nodes, used): the fractions of a long step where the driver knows the tracking
    error e, the step's start (the previous step's end, s = 1 of it) and ``IN_LONG_STEP``;
    used when ``IN_LONG_STEP`` ends at the step's end (1.0), so that every long step
    starts where the previous one evaluated e. e at the output times of a long step is
    then the polynomial through e at the nodes (degree len(IN_LONG_STEP), see
    :data:`IN_LONG_STEP`), phi~ unwrapped along the nodes and wrapped again."""
    fracs = tuple(float(v) for v in IN_LONG_STEP)
    used = (
        bool(fracs)
        and fracs[-1] == 1.0
        and all(a < b for a, b in zip((0.0, *fracs), fracs, strict=False))
    )
    return (0.0, *fracs), used


#: the kinks of the applied torque under a wheel speed limit
#: (:func:`wmr_sym.loop.closed_loop.envelope_kinks`) between two samples that
#: :func:`kinks_to_solve` picks are solved for (:func:`illinois`, and its copy in
#: ``_DRIVER``), with at most KINK_ITER points each, to KINK_TOL of the samples' interval
#: (1 ns in 10 ms): the peak at the kink itself (where the command crosses the motors'
#: falling line, the applied torque peaks between samples)
KINK_ITER = 30
KINK_TOL = 1e-7
KINK_MARGIN = 0.05  # of W_max (kinks_to_solve)
KINK_BAND = 0.1  # of the peak so far (kinks_to_solve)


def kinks_to_solve(k_a: np.ndarray, k_b: np.ndarray, tau_a, tau_b, peak) -> np.ndarray:
    """The kink functions to solve for between two samples (values ``k_a``, ``k_b``; |tau|
    ``tau_a``, ``tau_b``; ``peak``: the peak |tau| so far): those that change sign there,
    where a wheel enters the motors' line (rows 0, 1: |W_j| / W_max - ENVELOPE_START)
    always; the others (the command crossing the line from above or below, its
    saturation) only where a wheel's speed is within KINK_MARGIN x W_max of the line and
    a wheel's |tau| within KINK_BAND of its peak at either sample (a wheel held on the
    line in steady state crosses it hundreds of times, far below its peak)."""
    change = np.flatnonzero(k_a * k_b < 0)
    near = max(k_a[0], k_a[1], k_b[0], k_b[1]) > -KINK_MARGIN
    high = np.any(np.fmax(tau_a, tau_b) >= (1 - KINK_BAND) * np.asarray(peak))
    return change if near and high else change[change < 2]


def illinois(f, m: int, ga: float, gb: float) -> np.ndarray:
    """The peak |tau| at the zero of kink function ``m`` between fractions 0 and 1 of a
    sample interval (values ``ga``, ``gb``; ``f(c) -> (|tau|, kinks)`` at fraction c) and at
    every point tried: the Illinois variant of regula falsi, to KINK_TOL of the interval or
    ``KINK_ITER`` points (the kink functions are smooth: it converges superlinearly)."""
    a, b, side, peak, last = 0.0, 1.0, 0, np.zeros(2), -1.0
    for _ in range(KINK_ITER):
        c = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
        c = c if a < c < b else 0.5 * (a + b)
        tau, kink = f(c)
        peak = np.fmax(peak, tau)
        gc = float(kink[m])
        if gc == 0 or b - a < KINK_TOL or abs(c - last) < KINK_TOL:
            break
        last = c
        if (gc < 0) == (gb < 0):
            b, gb = c, gc
            ga, side = (ga / 2 if side == -1 else ga), -1
        else:
            a, ga = c, gc
            gb, side = (gb / 2 if side == 1 else gb), 1
    return peak


def _outputs(grid: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each output time grid[1:] (grid[0] is the initial state, the accumulator's
    start): the step it lies in and its fraction s of that step."""
    starts = ros.step_times(steps)
    ends = starts + steps
    n = steps.size
    out = grid[1:]
    k = np.clip(np.searchsorted(ends, out - 1e-12 * max(1.0, grid[-1]), side="left"), 0, n - 1)
    return k, np.clip((out - starts[k]) / steps[k], 0.0, 1.0)


def _samples(
    grid: np.ndarray,
    steps: np.ndarray,
    in_step: tuple[float, ...] = (),
    in_long: tuple[float, ...] = (),
) -> tuple[np.ndarray, ...]:
    """The sample times of a run on ``steps``, in time order: the output times grid[1:]
    (their slot 0, 1, ...), per step shorter than ``len(in_step)`` output intervals the
    fractions ``in_step`` and per longer step the fractions ``in_long`` (slot -1). Returns
    ``first`` (N + 1 offsets: step k holds samples first[k] <= j < first[k + 1]), the dense
    weights (rows), the times, the slots, the final-window sub-window of each output
    time (-1: none, or not an output time) and ``full`` (1: evaluate the torque and the
    wheel speeds there too; 0: e alone, the output times of a long step when ``in_long``
    samples it)."""
    starts = ros.step_times(steps)
    k_out, s_out = _outputs(grid, steps)
    slots = np.arange(k_out.size, dtype=np.int64)
    short = steps < len(in_step) * float(np.min(np.diff(grid))) if in_step else None
    if in_step:  # in the steps where they are denser than the output times
        k_parts, s_parts = [k_out], [s_out]
        for mask, fracs in ((short, in_step), (~short, in_long)):
            ks = np.flatnonzero(mask)
            if fracs and ks.size:
                k_parts.append(np.repeat(ks, len(fracs)))
                s_parts.append(np.tile(np.asarray(fracs, float), ks.size))
        k_all, s_all = np.concatenate(k_parts), np.concatenate(s_parts)
        slot = np.concatenate([slots, np.full(k_all.size - slots.size, -1, dtype=np.int64)])
        order = np.lexsort((s_all, k_all))
        k_all, s_all, slot = k_all[order], s_all[order], slot[order]
    else:
        k_all, s_all, slot = k_out, s_out, slots
    tg = np.where(slot >= 0, grid[1:][np.maximum(slot, 0)], starts[k_all] + s_all * steps[k_all])
    win = np.where(slot >= 0, outcome.subwindow(tg, float(grid[-1])), -1).astype(np.int64)
    first = np.searchsorted(k_all, np.arange(steps.size + 1), side="left").astype(np.int64)
    full = np.ones(k_all.size, dtype=np.int64)
    if in_step and in_long:
        full[(slot >= 0) & ~short[k_all]] = 0
    c = np.ascontiguousarray
    nodes = np.asarray(interpolation_nodes()[0])
    lag = np.ones((s_all.size, nodes.size))  # the nodes' Lagrange weights at each sample
    for m, a in enumerate(nodes):
        for b in np.delete(nodes, m):
            lag[:, m] *= (s_all - b) / (a - b)
    return first, c(ros.dense_weights(s_all)), c(tg), c(slot), c(win), c(full), c(lag)


@dataclass
class Batch:
    """Compiled batch runner of one scenario structure (variant, point, reference).

    ``Batch("paper").run(initial=..., plant=..., gains=...)`` returns the metrics of every
    run, one row per run; inputs left out take the scenario's values. ``overrides`` are
    scenario fields by name, as for :func:`wmr_sym.simulate` (e.g. ``{"t_final": 5}``).
    ``n_threads``: OpenMP threads (default: the cores this process may use); ``chunk``:
    runs per call of the compiled driver (any size; nothing is compiled per size);
    ``step``: the largest RODAS4 step (s); ``tol_error``: the largest accepted error
    estimate per run at t_final; ``tol_trajectory``: the largest accepted estimate over
    the whole trajectory (``|dx| / max(1, |x|)`` at every output time; None: the outcome
    tolerance ``tol`` of :meth:`run`: no outcome judged at ``tol`` rests on the
    integration error);
    ``band``: the settling band in m (default :data:`wmr_sym.run.outcome.SETTLE_BAND`,
    1 cm): ``settling_time`` is when the position error |(x~, y~)| enters it for good;
    ``flags``: the C compiler's flags.
    """

    scenario: Any = "paper"
    variant: str | None = None
    point: str | None = None
    step: float = ros.DEFAULT_STEP
    tol_error: float = DEFAULT_TOL_ERROR
    band: float = DEFAULT_BAND
    tol_trajectory: float | None = None
    n_threads: int | None = None
    chunk: int = DEFAULT_CHUNK
    flags: tuple[str, ...] = DEFAULT_FLAGS
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from wmr_sym.loop.closed_loop import scenario_loop
        from wmr_sym.run.sim import output_grid, prepare

        self.sc = prepare(self.scenario, self.variant, self.point, dict(self.overrides))
        sim = self.sc.sim
        if float(sim.get("sampling", 0.0)) > 0:
            from wmr_sym.loop.errors import ScenarioError

            raise ScenarioError(
                f"sim.sampling = {sim['sampling']!r}: the batch and sweeps run continuous laws; "
                "run a digital law with simulate(..., sampling=...)"
            )
        self.loop, self.ref = scenario_loop(self.sc)
        self.n_p = int(self.loop.n_p)
        self.grid = output_grid(float(sim["t_final"]), float(sim["dt"]))
        self.dt = float(self.grid[1] - self.grid[0])
        self.bound = float(sim["bound"])
        self.n_threads = int(self.n_threads or n_cores())
        self.max_step = float(self.step)
        self._fns: _Driver | _VMDriver | None = None
        self._runs: dict[Any, Any] = {}
        self._lock = threading.Lock()

    # -- the numbers of runs (the one packing of wmr_sym.loop.closed_loop) ----------------------------
    def inputs(self, initial=None, plant=None, gains=None, params=None, n=None):
        """(X0, P), one row per run, from per-run arrays (None: the scenario's values)."""
        return self.loop.pack_many(self.sc, self.ref, initial, plant, gains, params, n)

    # -- compiled functions -----------------------------------------------------------------
    def functions(self) -> _Driver | _VMDriver:
        """The compiled driver (``_DRIVER``) with its two steps, compiled once per structure
        and cached on disk (OpenMP where the compiler has it)."""
        if self._fns is None:
            import hashlib
            from pathlib import Path

            from wmr_sym.integrate.compiled import build_library

            loop = self.loop
            tag = f"{loop.variant}_{loop.point}_{loop.ref_key[0]}"
            names = [f"batch_step_{tag}", f"batch_metrics_{tag}", f"batch_metrics_k_{tag}",
                     f"batch_error_{tag}"]  # fmt: skip
            driver = f"batch_run_{tag}"
            # this module's code, the driver's C (wmr_sym.run.batch_c) and the lanes' transform
            code = Path(__file__).read_bytes() + _DRIVER.encode()
            this = hashlib.sha256(code + Path(lanes.__file__).read_bytes()).hexdigest()
            # the driver's C depends on this module and on the window layout (run.outcome)
            recipe = ros._recipe(
                loop.flow,
                loop.outputs,
                extra=f"batch {this} nwin {_NWIN} nodes {IN_LONG_STEP}",
            )

            inv = loop.offsets()["wheel_speed_inv"].start

            def steps() -> list[ca.Function]:
                return [run_step(loop, names[0]), output_metrics(loop, names[1], kinks=False),
                        output_metrics(loop, names[2]), output_error(loop, names[3])]  # fmt: skip

            def build(flags):
                fns, lib = build_library(
                    f"wmr_batch_{tag}",
                    recipe,
                    steps,
                    flags,
                    names=names,
                    patch=lambda source, built: (
                        source
                        + lanes_source(source, built[0], f"{driver}_lanes")
                        + lanes_source(source, built[1], f"{driver}_mlanes")
                        + driver_source(*built, driver, inv)
                    ),
                )
                return _VMDriver(*fns, inv) if lib is None else _Driver(lib, driver)

            # idle OpenMP threads sleep instead of spinning: between two calls the main
            # thread runs Python, and on a loaded machine a spinning worker takes its core
            # (measured at load 2.4 on 2 cores: 2 threads 350-400 runs/s spinning, 800-1100
            # sleeping). Read by libgomp when the library below first loads it.
            os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

            try:
                self._fns = build((*self.flags, "-fopenmp"))
            except CompileError as err:  # a compiler without OpenMP: the same code, serial
                warnings.warn(
                    f"batch: compiling with -fopenmp failed, running on one thread ({err})"[:300],
                    RuntimeWarning,
                    stacklevel=2,
                )
                self._fns = build(tuple(self.flags))
        return self._fns

    def _schedule(self, level: int) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """The driver's inputs at refinement ``level``: (t, h, first, w, tg, slot, win, full) of
        the fine (metrics) run (:func:`_samples`, output times, ``IN_STEP``, ``IN_LONG_STEP``) and (t, h,
        first, w, slot) of the coarse one (every step doubled; its output times only)."""
        key = ("schedule", level)
        entry = self._runs.get(key)
        if entry is None:
            t_final, H = float(self.grid[-1]), self.max_step
            fine = ros.cached_schedule(t_final, H, level)
            coarse = ros.cached_schedule(t_final, H, level - 1)
            c = np.ascontiguousarray
            first_c, w_c, _, slot_c, _, _, _ = _samples(self.grid, coarse)
            entry = self._runs[key] = (
                (
                    c(ros.step_times(fine)),
                    c(fine, dtype=float),
                    *_samples(self.grid, fine, IN_STEP, IN_LONG_STEP),
                ),
                (c(ros.step_times(coarse)), c(coarse, dtype=float), first_c, w_c, slot_c),
            )
        return entry

    # -- running ------------------------------------------------------------------------
    def _raw(self, X0: np.ndarray, P: np.ndarray, level: int) -> np.ndarray:
        out = np.full((X0.shape[0], _NOUT), np.nan)
        fine, coarse = self._schedule(level)
        t_final, chunk = float(self.grid[-1]), max(1, int(self.chunk))
        with self._lock:  # one thread count per batch
            driver = self.functions()
            _set_threads(self.n_threads)
            for lo in range(0, X0.shape[0], chunk):
                rows = slice(lo, min(lo + chunk, X0.shape[0]))
                x0, p = X0[rows], np.ascontiguousarray(P[rows], dtype=float)
                n = x0.shape[0]
                with np.errstate(all="ignore"):
                    e0, tau0, w0 = self._e_tau0(
                        np.ascontiguousarray(x0.T), np.ascontiguousarray(p.T)
                    )
                    err0 = np.hypot(e0[0], e0[1])[:, None]
                    settle0 = np.where(err0 <= self.band, 0.0, np.inf)
                    never = np.full((n, 1), np.inf)  # the time the bound was left
                    acc0 = np.hstack(
                        [x0, (e0**2).T, np.abs(tau0).T, never, settle0, err0,
                         np.full((n, _NWIN), -np.inf), np.full((n, _NWIN), np.inf),
                         np.abs(w0).T]
                    )  # fmt: skip
                    acc, x2 = driver(np.ascontiguousarray(acc0), p, fine, coarse, self.band)
                    xf = np.ascontiguousarray(acc[:, :N_X].T)
                    ef, _, _ = self._e_tau0(xf, np.ascontiguousarray(p.T), t_final)
                    est = np.max(np.abs(acc[:, :5] - x2[:, :5]), axis=1)
                    traj = np.fmax(x2[:, N_X], est)  # NaN only when both are
                    traj = np.where(np.isnan(x2[:, N_X]), np.nan, traj)
                out[rows] = np.hstack(
                    [acc[:, :N_X], ef.T, acc[:, N_X:], est[:, None], traj[:, None]]
                )
        return out

    def _e_tau0(self, x: np.ndarray, p: np.ndarray, t: float = 0.0):
        """e (phi~ wrapped), tau and the wheel speeds of many states (columns), on the VM
        (two calls per chunk)."""
        n = x.shape[1]
        f = self._runs.get(("e_tau", n))
        if f is None:
            tt, xx, pp = ca.SX.sym("t"), ca.SX.sym("x", N_X), ca.SX.sym("p", self.n_p)
            e, tau = _e_tau(self.loop, tt, xx, pp)
            w = self.loop.outputs(t=tt, x=xx, p=pp)["wheel_speeds"]
            f = ca.Function("e_tau", [tt, xx, pp], [e, tau, w]).map(n)
            self._runs[("e_tau", n)] = f
        e, tau, w = f(t, x, p)
        return np.array(e), np.array(tau), np.array(w)

    def run_raw(self, X0: np.ndarray, P: np.ndarray, tol: float = 1e-3) -> dict[str, np.ndarray]:
        """Metrics of runs given as rows of X0 (n x 8) and P (n x np); see :meth:`run`."""
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        P = np.atleast_2d(np.asarray(P, dtype=float))
        if X0.shape != (X0.shape[0], N_X) or P.shape != (X0.shape[0], self.n_p):
            raise ValueError(
                f"X0 is {X0.shape}, P is {P.shape}; expected (n, {N_X}), (n, {self.n_p})"
            )
        raw = self._raw(X0, P, 0)
        level = np.zeros(X0.shape[0], dtype=int)
        left_before = np.full(X0.shape[0], np.nan)  # the bound left one level coarser
        before = np.full((X0.shape[0], 2), np.nan)  # the doubling differences one level coarser
        out = self._bounded(raw, before, P)
        for lv in range(1, MAX_REFINE + 1):  # every step halved, the start-up included
            diverged, confirmed = self._divergence(out, level, left_before)
            redo = np.flatnonzero((diverged & ~confirmed) | (~diverged & ~self._within(out, tol)))
            if redo.size == 0:
                break
            left_before[redo] = np.where(diverged[redo], out[redo, _TC], np.nan)
            before[redo] = raw[redo, -2:]
            raw[redo] = self._raw(X0[redo], P[redo], lv)
            out[redo] = self._bounded(raw[redo], before[redo], P[redo])
            level[redo] = lv
        else:  # the finest level's verdicts
            diverged, confirmed = self._divergence(out, level, left_before)
        res = self._metrics(out, tol, confirmed)
        res["accurate"] &= res["diverged"] | self._within(out, tol)
        res["step"] = self.max_step / 2.0**level
        return res

    def kinked(self, out: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Rows whose applied torque has kinks: it reached ``tau_max`` (within KINKED_TAU,
        relative) or a wheel came within KINKED_WHEEL x its limit (the motors' line starts at
        ENVELOPE_START = 0.9 of it, and the peak is sampled). Their step doubling is not a
        bound on its own (:meth:`_bounded`)."""
        offsets = self.loop.offsets()
        tau_max = P[:, offsets["tau_max"].start]
        inv = P[:, offsets["wheel_speed_inv"].start]
        with np.errstate(invalid="ignore"):
            peak_tau = np.max(out[:, _SQ + 3 : _SQ + 5], axis=1)
            peak_w = np.max(out[:, _PW : _PW + 2], axis=1)
            saturated = np.isfinite(tau_max) & (peak_tau >= (1 - KINKED_TAU) * tau_max)
            near_line = (inv > 0) & (peak_w * inv >= KINKED_WHEEL)
        return saturated | near_line

    def _bounded(self, raw: np.ndarray, before: np.ndarray, P: np.ndarray) -> np.ndarray:
        """``raw`` (rows of :meth:`_raw`) with its two error estimates (final, trajectory)
        made bounds on the kinked rows (:meth:`kinked`).

        Step doubling estimates the error of the fine run h by its difference d(h) to the
        run at 2 h; that is an upper bound where the error shrinks at least like h (RODAS4
        is of order 4 where the loop is smooth: e(h) = d(h) / (2^p - 1) <= d(h)). Where the
        applied torque has kinks (saturation, the motors' line) a step across one has a
        local error set by where in it the kink falls, so e(h) need not shrink from one
        level to the next, and a short event both runs step over is seen by neither (the
        error stalls over three levels, then drops). On 297 seeded kinked rows of the ROA
        maps (20 N m, 5 N m, wheel limits 27 and 50 rad/s) that ended accurate, d(h) was
        below the true error (CVODES at 1e-11) on 16; ``max(d(h), d(2 h))`` on one (1.2x),
        and on another row elsewhere twice that was 0.87x of it. So the estimate of a kinked
        row is ``KINKED_FACTOR x max(d(h), d(2 h))``: two consecutive levels must agree that
        the error is small (a kinked row refines at least once to have d(2 h)), and the
        factor 4 left every true error below 0.16 of it on those rows
        (tests/test_batch_bound.py checks rows of each kind)."""
        out = raw.copy()
        kinked = self.kinked(raw, P)
        if np.any(kinked):
            with np.errstate(invalid="ignore"):
                both = KINKED_FACTOR * np.fmax(raw[kinked, -2:], before[kinked])
            both[np.isnan(before[kinked])] = np.inf  # no coarser level yet: refine
            both[np.isnan(raw[kinked, -2:])] = np.nan  # a NaN difference stays NaN
            out[kinked, -2:] = both
        return out

    def _within(self, out: np.ndarray, tol: float) -> np.ndarray:
        """Both error estimates within their tolerances (final state: tol_error; every
        output time: tol_trajectory, default tol)."""
        traj_tol = tol if self.tol_trajectory is None else float(self.tol_trajectory)
        return (out[:, -2] <= self.tol_error) & (out[:, -1] <= traj_tol)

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
        estimate = np.where(diverged, np.inf, out[:, -1])  # no trajectory to estimate
        final_estimate = np.where(diverged, np.inf, out[:, -2])
        n = out.shape[0]
        wmax = out[:, _WIN : _WIN + _NWIN].reshape(n, outcome.N_SUBWINDOWS, 3)
        wmin = out[:, _WIN + _NWIN : _WIN + 2 * _NWIN].reshape(n, outcome.N_SUBWINDOWS, 3)
        cls = outcome.classify(wmax, wmin, float(self.grid[-1]), ef, diverged, tol)
        settle = out[:, _SETTLE]
        return {
            "final_state": xf,
            "final_error": ef,
            "rms_error": np.sqrt(out[:, _SQ : _SQ + 3] / self.grid.size),
            "peak_torque": out[:, _SQ + 3 : _SQ + 5],
            "peak_wheel_speed": np.max(out[:, _PW : _PW + 2], axis=1),
            "settling_time": np.where(np.isfinite(settle) & ~diverged, settle, np.nan),
            "converged": cls["outcome"] == "converged",
            "diverged": diverged,
            "outcome": cls["outcome"],
            **{k: cls[k] for k in outcome.OUTCOME_COLUMNS},
            "error_estimate": estimate,
            "final_error_estimate": final_estimate,
            # False: over a tolerance at the finest step, or a divergence not confirmed
            "accurate": np.where(diverged, confirmed, True),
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
        rms_error (3, on the output grid), peak_torque (2, N m; at ``IN_STEP`` of every
        step and at the output times of the steps shorter than four output intervals;
        under a wheel speed limit at every output time too, and at its kinks), settling_time (s:
        the position error within
        ``band`` from then on, interpolated between samples; NaN: never), outcome and its
        reported quantities (:func:`wmr_sym.run.outcome.classify` at ``tol``), converged
        (outcome converged) and diverged (bool), error_estimate (the largest difference
        of the fine and coarse runs over [x, y, phi, v, omega] at every output time; inf
        for a diverged run), final_error_estimate (at t_final only), accurate (final
        estimate <= tol_error and error_estimate <= tol_trajectory; for a diverged run:
        confirmed at two step sizes) and step (s).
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
