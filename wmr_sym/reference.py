"""Reference trajectories: V_r(t) = [v_r, omega_r], their exact rates, and the initial pose.

Every reference is a unicycle (Section V): the simulator integrates
``x_r' = v_r cos(phi_r)``, ``y_r' = v_r sin(phi_r)``, ``phi_r' = omega_r`` from
:attr:`Reference.pose0`, with ``v_r(t)``, ``omega_r(t)`` given here as CasADi expressions
of the time ``t`` and a numeric parameter vector ``rp`` (so one compiled closed loop
serves every scenario of the same kind).

For a path ``(x(t), y(t))`` (``figure8``, ``csv``) the velocities come from CasADi's
algorithmic differentiation of the closed form with respect to t:
``v_r = |p'|``, ``omega_r = (x' y'' - y' x'') / |p'|^2`` and their time derivatives
(which use p''').
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_sym.scenario import Scenario, ScenarioError

MIN_SPEED = 1e-6  # m/s: a sampled path slower than this somewhere has no defined heading
#: samples closer than this fraction of the median spacing are refused (degenerate spline)
MIN_SPACING = 1e-3
CSV_DEGREE = 5  # B-spline degree: p''' (in omega_r') stays continuous


@dataclass(frozen=True)
class Reference:
    """A reference ready for the closed loop."""

    kind: str
    values: np.ndarray  # numeric parameter vector rp
    key: tuple  # identifies the symbolic structure (cache key of the closed loop)
    build: Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX]] = field(repr=False)
    pose0: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [x_r, y_r, phi_r](0), rad
    #: closed-form position (t, rp) -> [x, y] when the reference is a given path
    path: Callable[[ca.SX, ca.SX], ca.SX] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return int(self.values.size)

    def function(self) -> ca.Function:
        """``reference(t, rp) -> (V_r, Vdot_r)`` as a CasADi function."""
        t, rp = ca.SX.sym("t"), ca.SX.sym("rp", self.n)
        V_r, Vdot_r = self.build(t, rp)
        return ca.Function("reference", [t, rp], [V_r, Vdot_r], ["t", "rp"], ["V_r", "Vdot_r"])

    def velocities(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V_r and Vdot_r sampled at the times ``t`` (N x 2 each)."""
        fn = self.function().map(len(t))
        out = fn(t=np.asarray(t, dtype=float).reshape(1, -1), rp=self.values)
        return np.array(out["V_r"]).T, np.array(out["Vdot_r"]).T


def _constant(v_r: ca.SX, omega_r: ca.SX) -> tuple[ca.SX, ca.SX]:
    return ca.vertcat(v_r, omega_r), ca.SX.zeros(2)


def _from_path(pos: Callable[[ca.SX, ca.SX], ca.SX]):
    """(t, rp) -> (V_r, Vdot_r) of the unicycle that follows the path ``pos(t, rp)``."""

    def build(t: ca.SX, rp: ca.SX) -> tuple[ca.SX, ca.SX]:
        p = pos(t, rp)
        p1 = ca.jacobian(p, t)
        p2 = ca.jacobian(p1, t)
        speed2 = p1[0] ** 2 + p1[1] ** 2
        v_r = ca.sqrt(speed2)
        omega_r = (p1[0] * p2[1] - p1[1] * p2[0]) / speed2
        V_r = ca.vertcat(v_r, omega_r)
        return V_r, ca.jacobian(V_r, t)

    return build


def _heading0(pos: Callable[[ca.SX, ca.SX], ca.SX], rp: np.ndarray) -> np.ndarray:
    t, r = ca.SX.sym("t"), ca.SX.sym("rp", rp.size)
    p = pos(t, r)
    f = ca.Function("pose0", [t, r], [p, ca.jacobian(p, t)])
    xy, dxy = (np.array(v, dtype=float).ravel() for v in f(0.0, rp))
    return np.array([xy[0], xy[1], math.atan2(dxy[1], dxy[0])])


def _figure8(t: ca.SX, rp: ca.SX) -> ca.SX:
    a_x, a_y, period, x_c, y_c = (rp[i] for i in range(5))
    s = 2 * ca.pi * t / period
    return ca.vertcat(x_c + a_x * ca.sin(s), y_c + a_y * ca.sin(s) * ca.cos(s))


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
    spline = _spline_path(t, x, y)
    tt = np.linspace(t[0], t[-1], 20 * len(t) + 1)
    f = _csv_speed_function(spline)
    speed = np.array(f.map(len(tt))(tt.reshape(1, -1))).ravel()
    if not np.all(speed > MIN_SPEED):
        i = int(np.argmin(speed))
        raise ScenarioError(
            f"reference.file = {shown!r}: the fitted path stops (speed {speed[i]:.2g} m/s) "
            f"at t = {tt[i]:.3g} s, where its heading is undefined",
            source,
        )
    return t, x, y


def _spline_path(t: np.ndarray, x: np.ndarray, y: np.ndarray):
    opts = {"degree": [CSV_DEGREE]}
    fx = ca.interpolant("x_r", "bspline", [t.tolist()], x.tolist(), opts)
    fy = ca.interpolant("y_r", "bspline", [t.tolist()], y.tolist(), opts)

    def pos(tt: ca.SX, rp: ca.SX) -> ca.SX:
        del rp
        return ca.vertcat(fx(tt), fy(tt))

    return pos


def _csv_speed_function(pos) -> ca.Function:
    t = ca.SX.sym("t")
    p1 = ca.jacobian(pos(t, ca.SX.sym("rp", 0)), t)
    return ca.Function("speed", [t], [ca.sqrt(p1[0] ** 2 + p1[1] ** 2)])


def make_reference(sc: Scenario) -> Reference:
    """The :class:`Reference` of a validated scenario."""
    ref = sc.reference
    kind = ref["kind"]
    if kind in ("unicycle", "line"):
        omega = float(ref["omega_r"]) if kind == "unicycle" else 0.0
        values = np.array([float(ref["v_r"]), omega])
        pose0 = np.array([float(ref["x0"]), float(ref["y0"]), math.radians(float(ref["phi0_deg"]))])
        return Reference(kind, values, ("unicycle",), lambda t, rp: _constant(rp[0], rp[1]), pose0)
    if kind == "figure8":
        values = np.array([float(ref[k]) for k in ("a_x", "a_y", "period", "x_c", "y_c")])
        return Reference(
            kind, values, ("figure8",), _from_path(_figure8), _heading0(_figure8, values), _figure8
        )
    if kind == "csv":
        path = sc.reference_file()
        t, x, y = load_csv(path, ref["file"], sc.source)
        digest = hashlib.sha256(np.concatenate([t, x, y]).tobytes()).hexdigest()[:16]
        pos = _spline_path(t, x, y)
        values = np.zeros(0)
        return Reference(
            kind, values, ("csv", digest), _from_path(pos), _heading0(pos, values), pos
        )
    raise ScenarioError(f"reference.kind = {kind!r}: unknown reference kind", sc.source)
