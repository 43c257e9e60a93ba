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

import casadi as ca
import numpy as np

from wmr_sym.loop.errors import ScenarioError
from wmr_sym.loop.sampled_path import load_csv, spline_path
from wmr_sym.loop.scenario import Scenario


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
        pos = spline_path(t, x, y)
        values = np.zeros(0)
        return Reference(
            kind, values, ("csv", digest), _from_path(pos), _heading0(pos, values), pos
        )
    raise ScenarioError(f"reference.kind = {kind!r}: unknown reference kind", sc.source)
