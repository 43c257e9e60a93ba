"""Sampled reference paths (``reference.kind = "csv"``): the file of samples t, x, y, read
and checked (one-line :class:`~wmr_sym.loop.errors.ScenarioError` naming the line), and the
degree-5 B-spline through them. Scenario validation reads the file here; the reference
(:mod:`wmr_sym.loop.reference`) takes the spline from here."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_sym.loop.errors import ScenarioError

MIN_SPEED = 1e-6  # m/s: a sampled path slower than this somewhere has no defined heading
#: samples closer than this fraction of the median spacing are refused (degenerate spline)
MIN_SPACING = 1e-3
CSV_DEGREE = 5  # B-spline degree: p''' (in omega_r') stays continuous


@lru_cache(maxsize=32)
def _read_csv(path: str, mtime: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    del mtime  # part of the cache key only
    rows: list[tuple[float, float, float]] = []
    lines: list[int] = []  # file line of each sample (for messages)
    with open(path, newline="", encoding="utf-8-sig") as fh:  # a byte-order mark is fine
        import csv

        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader, [])]
        if header[:3] != ["t", "x", "y"] or len(header) != 3:
            raise ValueError(f"header is {','.join(header) or '(empty)'}; expected t,x,y")
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != 3:
                raise ValueError(f"line {lineno}: expected 3 columns t,x,y, got {len(row)}")
            try:
                vals = tuple(float(c) for c in row)
            except ValueError:
                raise ValueError(f"line {lineno}: not a number in {','.join(row)!r}") from None
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"line {lineno}: non-finite value in {','.join(row)!r}")
            rows.append(vals)  # type: ignore[arg-type]
            lines.append(lineno)
    if len(rows) < CSV_DEGREE + 1:
        raise ValueError(
            f"{len(rows)} samples; a degree-{CSV_DEGREE} spline needs at least {CSV_DEGREE + 1}"
        )
    data = np.array(rows)
    t = data[:, 0]
    if t[0] != 0.0:
        raise ValueError(f"the first t is {t[0]}; it must be 0")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ValueError(
            f"t is not strictly increasing (line {lines[i]}: t = {t[i]}, "
            f"line {lines[i + 1]}: t = {t[i + 1]})"
        )
    typical = float(np.median(steps))
    if np.any(steps < MIN_SPACING * typical):
        i = int(np.argmin(steps))
        raise ValueError(
            f"lines {lines[i]} and {lines[i + 1]} are {steps[i]:.3g} s apart (t = {t[i]} and "
            f"{t[i + 1]}), less than {MIN_SPACING:g} of the median spacing {typical:.3g} s: "
            "a spline through them has no usable velocity; drop one of them"
        )
    return t, data[:, 1], data[:, 2]


def load_csv(
    path: Path, shown: str = "", source: str = ""
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples (t, x, y) of a csv reference; ScenarioError (one line) when malformed."""
    shown = shown or str(path)
    try:
        data = _read_csv(str(path), path.stat().st_mtime)
    except FileNotFoundError:
        raise ScenarioError(f"reference.file = {shown!r}: no such file ({path})", source) from None
    except (OSError, UnicodeDecodeError, StopIteration) as exc:
        raise ScenarioError(f"reference.file = {shown!r}: cannot read ({exc})", source) from None
    except ValueError as exc:
        raise ScenarioError(f"reference.file = {shown!r}: malformed CSV: {exc}", source) from None
    t, x, y = data
    # the path must keep moving, or its heading (and omega_r) is undefined
    spline = spline_path(t, x, y)
    tt = np.linspace(t[0], t[-1], 20 * len(t) + 1)
    f = csv_speed_function(spline)
    speed = np.array(f.map(len(tt))(tt.reshape(1, -1))).ravel()
    if not np.all(speed > MIN_SPEED):
        i = int(np.argmin(speed))
        raise ScenarioError(
            f"reference.file = {shown!r}: the fitted path stops (speed {speed[i]:.2g} m/s) "
            f"at t = {tt[i]:.3g} s, where its heading is undefined",
            source,
        )
    return t, x, y


def spline_path(t: np.ndarray, x: np.ndarray, y: np.ndarray):
    opts = {"degree": [CSV_DEGREE]}
    fx = ca.interpolant("x_r", "bspline", [t.tolist()], x.tolist(), opts)
    fy = ca.interpolant("y_r", "bspline", [t.tolist()], y.tolist(), opts)

    def pos(tt: ca.SX, rp: ca.SX) -> ca.SX:
        del rp
        return ca.vertcat(fx(tt), fy(tt))

    return pos


def csv_speed_function(pos) -> ca.Function:
    t = ca.SX.sym("t")
    p1 = ca.jacobian(pos(t, ca.SX.sym("rp", 0)), t)
    return ca.Function("speed", [t], [ca.sqrt(p1[0] ** 2 + p1[1] ** 2)])
