"""A run's outcome from its trajectory, and the statistics of fractions (issue 20).

One classifier for every path: the batch (:mod:`wmr_sym.run.batch` accumulates the window
statistics below at every output time, in its compiled driver) and single runs
(:meth:`wmr_sym.run.results.SimResult.outcome`, from the sampled e). The classes, their
thresholds and the reported quantities are defined here only.

The final window is the last ``WINDOW_FRACTION`` of the run (t >= (1 - f) t_final), cut
into ``N_SUBWINDOWS`` equal sub-windows. Per sub-window k and error component i
(x~, y~, phi~ wrapped) the statistics are the largest and smallest value, ``wmax[k, i]``
and ``wmin[k, i]``; from them

- the envelope ``env_k = max_i max(|wmax|, |wmin|)`` (sup-norm of e over the sub-window),
- the oscillation ``amp_i = (max_k wmax - min_k wmin) / 2`` (half the peak-to-peak over
  the final window) and the level ``(wmax + wmin) / 2`` of the last sub-window,
- the decay rate ``lambda`` (1/s): minus the least-squares slope of ``log env_k`` over the
  sub-windows' centre times.

Classes, in this order:

=============== ===========================================================================
``diverged``    the batch's flag (sim.bound left), a non-finite error, or a final
                position error above ``diverged_error`` (m)
``converged``   the envelope of the last sub-window below ``tol``: e = 0 to the tolerance
``slow``        still decaying: the envelope falls by at least ``DECAY_DROP`` (1 %) over
                the final window (``lambda * T_window >= -log(1 - DECAY_DROP)``);
                reported: ``decay_rate`` = lambda (1/s), ``time_constant`` = 1 / lambda (s)
``limit_cycle`` not decaying, and oscillating by at least ``tol`` (the largest half
                peak-to-peak within a sub-window: a drift across the window is not an
                oscillation); reported: ``amplitude_m`` (largest of x~, y~, m) and
                ``amplitude_rad`` (phi~), ``amp_i`` over the whole final window
``offset``      not decaying, nearly constant (oscillation below ``tol``) at e* != 0;
                reported: ``offset_m`` = |(x~*, y~*)| and ``offset_rad`` = |phi~*| (the
                levels of the last sub-window)
=============== ===========================================================================

The envelope of a sub-window is an oscillation's amplitude when the sub-window holds at
least half its period (|e| peaks twice a period): at t_final = 20 s the sub-windows are
1.5 s long, so periods up to 3 s (4.5 s at 30 s) are resolved; a slower oscillation can
read as ``slow`` or ``limit_cycle`` by the phase at which the window cuts it. (The loops
here oscillate with a 2 s period.)

A quantity not reported for a class is NaN (``decay_rate`` is reported for every bounded
run that is not converged, ``time_constant`` only for ``slow``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: the window classes below, and ``undetermined``: a study's horizon-independent class of a
#: run in no proven neighbourhood and on no located cycle by its cap
#: (:mod:`wmr_sym.studies.basins`, which replaces ``slow`` and the window's reading of
#: ``offset`` / ``limit_cycle`` with where the run goes)
OUTCOMES = ("converged", "offset", "limit_cycle", "slow", "diverged", "undetermined")
#: the classes :func:`classify` gives (every one but ``undetermined``)
WINDOW_OUTCOMES = OUTCOMES[:5]
WINDOW_FRACTION = 0.3  # the final window: the last 30 % of the run
N_SUBWINDOWS = 4  # sub-windows of the final window (envelope samples of the decay fit)
DECAY_DROP = 0.01  # slow: the envelope falls by >= 1 % over the final window
DEFAULT_DIVERGED_ERROR = 10.0  # m
#: m: a run has settled once its position error |(x~, y~)| stays within this band; the one
#: default of the batch (Batch.band), sweeps (settle_band) and studies (settle_band)
SETTLE_BAND = 0.01
#: the reported quantities (NaN where the class does not report them)
OUTCOME_COLUMNS = (
    "offset_m",
    "offset_rad",
    "amplitude_m",
    "amplitude_rad",
    "decay_rate",
    "time_constant",
)
Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile (two-sided 95 %)


def subwindow(t: np.ndarray, t_final: float) -> np.ndarray:
    """Sub-window index of each time in ``t`` (-1: before the final window)."""
    t = np.asarray(t, dtype=float)
    start, width = _window(t_final)
    k = np.floor((t - start) / width + 1e-9).astype(np.int64)
    return np.where(t >= start - 1e-9 * max(1.0, t_final), np.clip(k, 0, N_SUBWINDOWS - 1), -1)


def _window(t_final: float) -> tuple[float, float]:
    """(start of the final window, width of one sub-window), s."""
    length = WINDOW_FRACTION * float(t_final)
    return float(t_final) - length, length / N_SUBWINDOWS


def centres(t_final: float) -> np.ndarray:
    """Centre times (s) of the sub-windows."""
    start, width = _window(t_final)
    return start + width * (np.arange(N_SUBWINDOWS) + 0.5)


def window_stats(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wmax, wmin), each (N_SUBWINDOWS, 3), of a sampled error ``e`` (N x 3, phi~ wrapped)
    at times ``t`` (the run's output grid, t[-1] = t_final): the statistics the batch
    accumulates in its driver."""
    t, e = np.asarray(t, float), np.asarray(e, float)
    k, ends = _blocks(t)
    wmax = np.full((N_SUBWINDOWS, 3), -np.inf)
    wmin = np.full((N_SUBWINDOWS, 3), np.inf)
    if ends is None:  # times out of order
        for s in range(N_SUBWINDOWS):
            rows = e[k == s]
            if rows.size:
                wmax[s], wmin[s] = rows.max(axis=0), rows.min(axis=0)
        return wmax, wmin
    full = np.flatnonzero(ends[1:] > ends[:-1])  # the sub-windows holding samples
    if full.size:  # consecutive blocks of rows up to the last one: one reduceat each
        rows, at = e[ends[0] :], ends[full] - ends[0]
        wmax[full], wmin[full] = np.maximum.reduceat(rows, at), np.minimum.reduceat(rows, at)
    return wmax, wmin


_BLOCKS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray | None]] = {}


def _blocks(t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Sub-window of each time, and where each sub-window's rows start (N_SUBWINDOWS + 1
    offsets; None when the times are out of order). Remembered for read-only time arrays
    (the simulator's cached grids) by identity: the entry keeps the array alive."""
    if not t.flags.writeable:
        hit = _BLOCKS.get(id(t))
        if hit is not None and hit[0] is t:
            return hit[1], hit[2]
    k = subwindow(t, float(t[-1]))
    ends = None
    if k.size < 2 or bool(np.all(k[1:] >= k[:-1])):
        ends = np.searchsorted(k, np.arange(N_SUBWINDOWS + 1), side="left")
    if not t.flags.writeable:
        if len(_BLOCKS) > 64:
            _BLOCKS.clear()
        _BLOCKS[id(t)] = (t, k, ends)
    return k, ends


def classify(
    wmax: np.ndarray,
    wmin: np.ndarray,
    t_final: float,
    e_final: np.ndarray,
    diverged: np.ndarray,
    tol: float,
    diverged_error: float = DEFAULT_DIVERGED_ERROR,
) -> dict[str, np.ndarray]:
    """Outcome of n runs (module docstring) from their window statistics ``wmax``/``wmin``
    (n x N_SUBWINDOWS x 3; one run: N_SUBWINDOWS x 3), final errors ``e_final`` (n x 3: m,
    m, rad wrapped) and divergence flags. Returns ``outcome`` (str array) and the
    :data:`OUTCOME_COLUMNS` (float arrays, NaN where not reported)."""
    wmax = np.asarray(wmax, float).reshape(-1, N_SUBWINDOWS, 3)
    wmin = np.asarray(wmin, float).reshape(-1, N_SUBWINDOWS, 3)
    e_final = np.asarray(e_final, float).reshape(-1, 3)
    n = e_final.shape[0]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        bad = np.asarray(diverged, bool).reshape(n) | ~np.all(np.isfinite(e_final), axis=1)
        bad |= ~np.all(np.isfinite(wmax) & np.isfinite(wmin), axis=(1, 2))
        bad |= np.hypot(e_final[:, 0], e_final[:, 1]) > diverged_error
        env = np.max(np.maximum(np.abs(wmax), np.abs(wmin)), axis=2)  # n x K
        level = (wmax + wmin) / 2.0
        c = centres(t_final)
        x = c - c.mean()
        logs = np.log(np.maximum(env, 1e-300))
        rate = -np.sum(x * (logs - logs.mean(axis=1, keepdims=True)), axis=1) / np.sum(x * x)
        length = WINDOW_FRACTION * float(t_final)
        converged = ~bad & (env[:, -1] < tol)
        slow = ~bad & ~converged & (rate * length >= -math.log1p(-DECAY_DROP))
        last_amp = (np.max(wmax, axis=1) - np.min(wmin, axis=1)) / 2.0  # the whole window
        swing = np.max((wmax - wmin) / 2.0, axis=(1, 2))  # within a sub-window: not a drift
        cycle = ~bad & ~converged & ~slow & (swing >= tol)
        offset = ~bad & ~converged & ~slow & ~cycle
    outcome = np.full(n, "offset", dtype=object)
    for name, mask in (("converged", converged), ("slow", slow), ("limit_cycle", cycle)):
        outcome[mask] = name
    outcome[bad] = "diverged"
    nan = np.full(n, np.nan)
    return {
        "outcome": outcome,
        "offset_m": np.where(offset, np.hypot(level[:, -1, 0], level[:, -1, 1]), nan),
        "offset_rad": np.where(offset, np.abs(level[:, -1, 2]), nan),
        "amplitude_m": np.where(cycle, np.max(last_amp[:, :2], axis=1), nan),
        "amplitude_rad": np.where(cycle, last_amp[:, 2], nan),
        "decay_rate": np.where(~bad & ~converged, rate, nan),
        "time_constant": np.where(slow, 1.0 / np.where(slow, rate, 1.0), nan),
    }


def classify_trajectory(
    t: np.ndarray,
    e: np.ndarray,
    tol: float,
    diverged: bool = False,
    diverged_error: float = DEFAULT_DIVERGED_ERROR,
) -> dict[str, object]:
    """:func:`classify` of one sampled run (``e``: N x 3, phi~ wrapped, at times ``t``):
    ``outcome`` (str) and the reported quantities (float, NaN where not reported)."""
    wmax, wmin = window_stats(t, e)
    return classify_windows(wmax, wmin, float(t[-1]), np.asarray(e)[-1], tol, diverged,
                            diverged_error)  # fmt: skip


def classify_windows(
    wmax: np.ndarray,
    wmin: np.ndarray,
    t_final: float,
    e_final: np.ndarray,
    tol: float,
    diverged: bool = False,
    diverged_error: float = DEFAULT_DIVERGED_ERROR,
) -> dict[str, object]:
    """:func:`classify_trajectory` of one run from its window statistics (:func:`window_stats`)
    and final error, as its compiled reductions give them (SimResult.summary).

    :func:`classify`'s arithmetic on one run in Python floats, the same doubles (its sums
    of four terms in the same order; log and hypot are numpy's): a fifth of its time on
    one run (~65 us, forty numpy calls on arrays of 4 x 3). tests/test_outcome.py holds
    the two equal on every class, NaNs and ties included."""
    hi = np.asarray(wmax, float).reshape(N_SUBWINDOWS, 3).tolist()
    lo = np.asarray(wmin, float).reshape(N_SUBWINDOWS, 3).tolist()
    ef = np.asarray(e_final, float).reshape(3).tolist()
    got = dict.fromkeys(OUTCOME_COLUMNS, math.nan)
    level = [(a + b) / 2.0 for a, b in zip(hi[-1], lo[-1], strict=True)]
    radii = np.hypot([ef[0], level[0]], [ef[1], level[1]]).tolist()
    cells = [*ef, *(v for row in hi for v in row), *(v for row in lo for v in row)]
    if diverged or not all(map(math.isfinite, cells)) or radii[0] > diverged_error:
        return {"outcome": "diverged", **got}
    env = [max(map(abs, h + m)) for h, m in zip(hi, lo, strict=True)]
    if env[-1] < tol:
        return {"outcome": "converged", **got}
    c = _centres_list(float(t_final))
    mean = _sum(c) / N_SUBWINDOWS
    x = [ck - mean for ck in c]
    logs = np.log([max(v, 1e-300) for v in env]).tolist()
    mlog = _sum(logs) / N_SUBWINDOWS
    rate = -_sum([a * (b - mlog) for a, b in zip(x, logs, strict=True)]) / _sum([a * a for a in x])
    got["decay_rate"] = rate
    if rate * (WINDOW_FRACTION * float(t_final)) >= -math.log1p(-DECAY_DROP):
        got["time_constant"] = 1.0 / rate
        return {"outcome": "slow", **got}
    swing = max(
        [(a - b) / 2.0 for h, m in zip(hi, lo, strict=True) for a, b in zip(h, m, strict=True)]
    )
    if swing >= tol:
        amp = [(max([h[i] for h in hi]) - min([m[i] for m in lo])) / 2.0 for i in range(3)]
        got["amplitude_m"], got["amplitude_rad"] = max(amp[0], amp[1]), amp[2]
        return {"outcome": "limit_cycle", **got}
    got["offset_m"], got["offset_rad"] = radii[1], abs(level[2])
    return {"outcome": "offset", **got}


@functools.lru_cache(maxsize=64)
def _centres_list(t_final: float) -> tuple[float, ...]:
    """:func:`centres` as floats, remembered per ``t_final`` (3 us of 20 per run)."""
    return tuple(centres(t_final).tolist())


def _sum(values: list[float] | tuple[float, ...]) -> float:
    """numpy's sum of a few doubles (below eight: in order, from the first)."""
    total = values[0]
    for v in values[1:]:
        total += v
    return total


def grid_subwindows(t: np.ndarray) -> np.ndarray:
    """:func:`subwindow` of each time of ``t`` (an output grid, t[-1] = t_final; remembered
    for read-only arrays)."""
    return _blocks(np.asarray(t, float))[0]


def settling_time(t: np.ndarray, position_error: np.ndarray, band: float) -> float:
    """First time (s) after which the position error (m) stays within ``band`` (m), linearly
    interpolated between the samples around the last crossing (the batch's driver does the
    same at its samples); 0 when always within; NaN when outside at the end."""
    t, err = np.asarray(t, float), np.asarray(position_error, float)
    above = ~(err <= band)
    if above[-1]:
        return math.nan
    idx = np.flatnonzero(above)
    if idx.size == 0:
        return float(t[0])
    j = idx[-1]
    return float(t[j] + (t[j + 1] - t[j]) * (err[j] - band) / (err[j] - err[j + 1]))


def mark_diverged(cls: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """``cls`` (:func:`classify`'s result) with the runs of ``mask`` made ``diverged`` and
    their reported quantities NaN (a study's own ``diverged_error``)."""
    mask = np.asarray(mask, bool)
    out = {k: np.array(v, copy=True) for k, v in cls.items()}
    out["outcome"] = np.asarray(out["outcome"], dtype=object)
    out["outcome"][mask] = "diverged"
    for k in OUTCOME_COLUMNS:
        out[k] = np.where(mask, np.nan, np.asarray(out[k], float))
    return out


# --------------------------------------------------------------------------------------
# Statistics of fractions and Monte-Carlo means (issue 20, item 7)
# --------------------------------------------------------------------------------------
def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (default 95 %) of a fraction k / n; (nan, nan) for n = 0.

    centre (k + z^2/2) / (n + z^2), half-width z sqrt(k (n - k) / n + z^2/4) / (n + z^2)
    (Wilson 1927; e.g. 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634])."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"wilson: k = {k} is not within 0..n = {n}")
    z2 = z * z
    centre = (k + z2 / 2) / (n + z2)
    half = z * math.sqrt(k * (n - k) / n + z2 / 4) / (n + z2)
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci(values: np.ndarray, z: float | None = None) -> tuple[float, float]:
    """(mean, half-width of its 95 % confidence interval) of Monte-Carlo samples: Student's
    t with n - 1 degrees of freedom times s / sqrt(n) (``z`` given: the normal's instead);
    NaNs are left out; half-width NaN below two samples."""
    x = np.asarray(values, float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return (math.nan, math.nan)
    if x.size < 2:
        return (float(x[0]), math.nan)
    if z is None:
        from scipy.stats import t as student

        z = float(student.ppf(0.975, x.size - 1))
    return (float(x.mean()), float(z * x.std(ddof=1) / math.sqrt(x.size)))


__all__ = [
    "DECAY_DROP",
    "N_SUBWINDOWS",
    "OUTCOMES",
    "OUTCOME_COLUMNS",
    "WINDOW_OUTCOMES",
    "SETTLE_BAND",
    "WINDOW_FRACTION",
    "centres",
    "classify",
    "classify_trajectory",
    "classify_windows",
    "grid_subwindows",
    "mark_diverged",
    "mean_ci",
    "settling_time",
    "subwindow",
    "wilson",
    "window_stats",
]
