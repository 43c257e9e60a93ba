"""Classes that do not depend on the horizon: a run is classed by where it goes (issue 29).

The window classifier (:mod:`wmr_sym.run.outcome`) reads the last 30 % of a run, so its
``offset`` / ``slow`` / ``limit_cycle`` can change with t_final (a run still settling at
30 s reads ``limit_cycle`` there and ``offset`` at 60 s). Here each row of a study whose
loop is autonomous in the error (a Lyapunov law, a unicycle reference at constant
V_r, the controller's own robot as plant) is classed by its attractor:

=================== ======================================================================
``converged``       the state (e, z) lies in a proven attracting neighbourhood of e = 0:
                    the core of the linearization's Lyapunov ellipsoid
                    (:func:`wmr_sym.studies.certify.core_level`: V_P decreases on it, so it is
                    invariant and every start in it reaches e = 0)
``offset``          the same about a stable equilibrium e* != 0 (C_c's own e* when
                    d omega_r != 0); ``offset_m``, ``offset_rad`` are e*'s, ``attractor``
                    names it
``limit_cycle``     a located periodic orbit: from the state at the cap the loop is run on
                    in the error coordinates and its returns to the section e_i = mean
                    (the component with the largest swing, upwards) agree to
                    ``CYCLE_TOL`` x the amplitude over the last two periods; ``period_s``,
                    ``amplitude_m`` / ``amplitude_rad`` reported
``diverged``        the run left sim.bound or went non-finite (the batch's flag, CVODES's on a
                    re-run row): it cannot come back. A final error above the study's
                    diverged_error alone is not an attractor (a run 15 m/s off at 0.3 N m
                    is 38 m away at 60 s and converged by 120 s): such a run is extended
                    like an undetermined one, and is ``undetermined`` if still far at the cap
``undetermined``    none of these by the cap: the run is extended (from its final state,
                    the reference moved on) by t_final at a time up to ``CAP`` x t_final,
                    and if it is still in no proven neighbourhood and on no located cycle,
                    the row says so (``determined_s`` NaN); a loop with no proven core at
                    all (no smooth one: the printed law at the axle, loops under a wheel
                    speed limit) is not extended, its cap is t_final
=================== ======================================================================

``horizon_outcome`` keeps the window class at t_final, ``determined_s`` the time (s) at
which the class was decided. A determined class cannot change with t_final: the
neighbourhoods are invariant, and a run is deterministic.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

#: the run is extended up to this many times t_final
CAP = 2
#: a located cycle: successive returns agree to this fraction of its amplitude
CYCLE_TOL = 2e-3
#: the cycle search: periods sampled after the cap, and samples per second
CYCLE_SPAN_S = 12.0
CYCLE_RATE = 50
#: a neighbourhood's margin: V_P <= (1 - MARGIN) r_0
MARGIN = 1e-3
#: e* this close to e = 0 (sup norm of e) is e = 0: converged
ZERO_E = 1e-9


class Neighbourhoods:
    """The proven attracting neighbourhoods of one loop: per stable equilibrium x* with a
    core, (x*, P, r_0); and the loop's field to run it on (from
    :class:`~wmr_sym.studies.lyapunov.ClosedLoopLyapunov`)."""

    def __init__(self, L: Any, half: np.ndarray) -> None:
        from scipy.linalg import solve_continuous_lyapunov

        from wmr_sym.studies.certify import LoopProblem, core_level, equilibria

        P = LoopProblem(L, "Wc")
        self.L, self.P = L, P
        self.eqs = equilibria(P, np.asarray(half, float))
        self.cores: list[tuple[np.ndarray, np.ndarray, float]] = []
        for q in self.eqs:
            if not q.stable:
                continue
            xs = np.array(q.x)
            J = np.asarray(P.Ff(xs)[1])
            Pm = solve_continuous_lyapunov(J.T, -np.eye(5))
            Pm = (Pm + Pm.T) / 2
            r0, _ = core_level(P, Pm, xs)
            if r0 > 0:
                self.cores.append((xs, Pm, r0))
        self.V_c = ca.Function("V_c", [L.sym["e"]], [L.sym["V_c"]])

    def state(self, e: np.ndarray, V: np.ndarray) -> np.ndarray:
        """(N, 5) states (e, z = V - V_c(e)) from final errors and velocities."""
        e = np.asarray(e, float).reshape(-1, 3)
        Vc = np.asarray(self.V_c.map(e.shape[0])(e.T)).T
        x = np.column_stack([e, np.asarray(V, float).reshape(-1, 2) - Vc])
        x[:, 2] = np.angle(np.exp(1j * x[:, 2]))
        return x

    def which(self, x: np.ndarray) -> np.ndarray:
        """Index of the core holding each state (-1: none)."""
        out = np.full(x.shape[0], -1)
        for j, (xs, Pm, r0) in enumerate(self.cores):
            d = x - xs
            d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
            inside = np.einsum("ni,ij,nj->n", d, Pm, d) <= (1 - MARGIN) * r0
            out[(out < 0) & np.isfinite(d).all(axis=1) & inside] = j
        return out

    def cycle(self, x0: np.ndarray) -> dict[str, float] | None:
        """A located periodic orbit through the run from ``x0`` (module docstring), or
        None: its period (s) and amplitudes (m, rad)."""
        n = int(CYCLE_SPAN_S * CYCLE_RATE)
        t = np.linspace(0.0, CYCLE_SPAN_S, n + 1)
        key = "_integrator"
        if not hasattr(self, key):
            dae = {"x": self.P.x, "ode": self.P.F}
            opts = {"abstol": 1e-10, "reltol": 1e-10, "max_num_steps": 200000}
            setattr(self, key, ca.integrator("cycle", "cvodes", dae, 0.0, t[1:], opts))
        try:
            xs = np.asarray(getattr(self, key)(x0=x0)["xf"]).T
        except RuntimeError:
            return None
        xs = np.vstack([x0, xs])
        xs[:, 2] = np.unwrap(xs[:, 2])
        tail = xs[n // 2 :]
        swing = (tail.max(axis=0) - tail.min(axis=0)) / 2
        i = int(np.argmax(swing[:3]))
        if not np.all(np.isfinite(xs)) or swing[i] <= 0:
            return None
        s = xs[:, i] - (tail[:, i].max() + tail[:, i].min()) / 2
        up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
        if up.size < 4:
            return None
        w = -s[up] / (s[up + 1] - s[up])
        tc = t[up] + w * (t[1] - t[0])
        xc = xs[up] + w[:, None] * (xs[up + 1] - xs[up])
        amp = max(float(np.max(swing[:3])), 1e-12)
        if (
            np.max(np.abs(xc[-1] - xc[-2])) > CYCLE_TOL * amp
            or np.max(np.abs(xc[-2] - xc[-3])) > CYCLE_TOL * amp
        ):
            return None
        period = float(tc[-1] - tc[-2])
        last = xs[up[-2] : up[-1] + 2]
        half_pp = (last.max(axis=0) - last.min(axis=0)) / 2
        return {"period_s": period, "amplitude_m": float(max(half_pp[0], half_pp[1])),
                "amplitude_rad": float(half_pp[2])}  # fmt: skip


def reference_at(ref: dict[str, Any], t: float) -> tuple[float, float, float]:
    """The unicycle reference's pose (x m, y m, phi deg) at time t (s) from its start."""
    v, w = float(ref["v_r"]), float(ref.get("omega_r", 0.0))
    x0, y0, p0 = float(ref["x0"]), float(ref["y0"]), math.radians(float(ref["phi0_deg"]))
    p = p0 + w * t
    if abs(w) < 1e-12:
        return x0 + v * t * math.cos(p0), y0 + v * t * math.sin(p0), math.degrees(p)
    x = x0 + v / w * (math.sin(p) - math.sin(p0))
    y = y0 - v / w * (math.cos(p) - math.cos(p0))
    return x, y, math.degrees(math.atan2(math.sin(p), math.cos(p)))


def applies(st: Any, sc: Any) -> bool:
    """True when the row's loop is autonomous in (e, z): a law with W, a unicycle
    reference, the controller's robot as plant and no drawn plant parameters."""
    from wmr_sym.studies.lyapunov import LYAPUNOV_LAWS

    mismatch = any(f.section == "mismatch" for f in st.spec.fields)
    return (
        st.variant in LYAPUNOV_LAWS
        and sc.reference.get("kind") == "unicycle"
        and (sc.plant_robot in (None, "", sc.robot))
        and not mismatch
    )


def settle_structure(
    cols: dict[str, np.ndarray], st: Any, sc: Any, tol: float
) -> dict[str, np.ndarray]:
    """:func:`settle` of a study structure's chunk (unchanged, with empty columns, where
    the loop is not autonomous: :func:`applies`)."""
    if not applies(st, sc):
        n = len(cols["run"])
        cols = dict(cols)
        cols["horizon_outcome"] = np.asarray(cols["outcome"], dtype=object).copy()
        cols["determined_s"] = np.full(n, np.nan)
        cols["period_s"] = np.full(n, np.nan)
        cols["attractor"] = np.full(n, "", dtype=object)
        return cols
    return settle(cols, st.variant, st.point, st.tau_max, sc, tol)


def settle(
    cols: dict[str, np.ndarray],
    variant: str,
    point: str,
    tau_max: float,
    sc: Any,
    tol: float,
) -> dict[str, np.ndarray]:
    """``cols`` (a batch's or sweep chunk's columns: run, e_x, e_y, e_phi, x_f .. omega_f,
    diverged, outcome) of runs of ``variant`` tracking ``point`` under ``tau_max`` in the
    prepared scenario ``sc`` (its t_final, reference and wheel speed limit), with
    ``outcome`` and its quantities replaced by the horizon-independent class (module
    docstring), and ``horizon_outcome`` (the window class at t_final), ``determined_s``,
    ``period_s`` and ``attractor`` added."""
    from wmr_sym.run.batch import batch_for
    from wmr_sym.run.outcome import OUTCOME_COLUMNS
    from wmr_sym.studies.lyapunov import ClosedLoopLyapunov, tracked_offset

    n = len(cols["run"])
    cols = dict(cols)
    cols["horizon_outcome"] = np.asarray(cols["outcome"], dtype=object).copy()
    T = float(sc.sim["t_final"])
    L = ClosedLoopLyapunov(variant, sc, tracked_offset(sc, point), tau_max,
                           float(sc.sim.get("wheel_speed_max", 0.0)))  # fmt: skip
    e = np.column_stack([cols["e_x"], cols["e_y"], cols["e_phi"]]).astype(float)
    V = np.column_stack([cols["v_f"], cols["omega_f"]]).astype(float)
    q = np.column_stack([cols["x_f"], cols["y_f"], cols["phi_f"], cols["v_f"], cols["omega_f"]])
    half = np.maximum(1.0, 1.05 * np.nanmax(np.abs(np.column_stack([e, V])), axis=0))
    nb = Neighbourhoods(L, np.r_[half[:3], 3.0, 8.0])
    x = nb.state(e, V)
    out = {k: np.full(n, np.nan) for k in OUTCOME_COLUMNS}
    outcome = np.full(n, "undetermined", dtype=object)
    attractor = np.full(n, "", dtype=object)
    determined = np.full(n, np.nan)
    period = np.full(n, np.nan)
    # diverged: left sim.bound or non-finite; far (error > diverged_error) is not a class
    diverged = np.asarray(cols["diverged"], bool) | ~np.isfinite(e).all(axis=1)
    outcome[diverged] = "diverged"
    determined[diverged] = T

    def mark(idx: np.ndarray, xx: np.ndarray, t_now: float) -> None:
        j = nb.which(xx)
        for k in np.flatnonzero(j >= 0):
            xs = nb.cores[j[k]][0]
            i = idx[k]
            if np.max(np.abs(xs[:3])) <= ZERO_E:
                outcome[i] = "converged"
                attractor[i] = "e = 0"
            else:
                outcome[i] = "offset"
                out["offset_m"][i] = math.hypot(xs[0], xs[1])
                out["offset_rad"][i] = abs(xs[2])
                attractor[i] = "e* = (" + ", ".join(f"{v:.4g}" for v in xs[:3]) + ")"
            determined[i] = t_now

    def cycles(idx: np.ndarray, t_now: float) -> None:
        for i in idx:
            if outcome[i] != "undetermined" or not np.all(np.isfinite(x[i])):
                continue
            cyc = nb.cycle(x[i])
            if cyc is not None:
                outcome[i] = "limit_cycle"
                period[i] = cyc["period_s"]
                out["amplitude_m"][i] = cyc["amplitude_m"]
                out["amplitude_rad"][i] = cyc["amplitude_rad"]
                determined[i] = t_now
                attractor[i] = f"cycle: period {cyc['period_s']:.4g} s"

    open_ = np.flatnonzero(~diverged)
    mark(open_, x[open_], T)
    # a run the window reads as a cycle is tested at once (on it already: no extension)
    cycles(np.flatnonzero(cols["horizon_outcome"] == "limit_cycle"), T)
    t_now = T
    state = q.astype(float).copy()
    # a loop with no proven core cannot reach converged or offset: its runs are not
    # extended (their cap is t_final), only tested for a cycle
    for _ in range(CAP - 1 if nb.cores else 0):
        todo = np.flatnonzero((outcome == "undetermined") & np.isfinite(state).all(axis=1))
        if todo.size == 0:
            break
        xr, yr, pr = reference_at(sc.reference, t_now)
        b = batch_for(sc, overrides={"reference.x0": xr, "reference.y0": yr,
                                     "reference.phi0_deg": pr})  # fmt: skip
        res = b.run(initial=state[todo], tol=tol)
        t_now += T
        state[todo] = res["final_state"]
        ef = res["final_error"]
        bad = res["diverged"] | ~np.isfinite(ef).all(axis=1)
        outcome[todo[bad]] = "diverged"
        determined[todo[bad]] = t_now
        ok = todo[~bad]
        xx = nb.state(ef[~bad], res["final_state"][~bad, 3:])
        x[ok] = xx
        mark(ok, xx, t_now)
    cycles(np.flatnonzero(outcome == "undetermined"), t_now)
    cols["outcome"] = outcome
    for k in OUTCOME_COLUMNS:
        cols[k] = out[k]
    cols["determined_s"] = determined
    cols["period_s"] = period
    cols["attractor"] = attractor
    cols["converged"] = outcome == "converged"
    cols["by_attractor"] = np.ones(n, bool)  # study_columns: diverged_error marks no row
    return cols


__all__ = ["CAP", "Neighbourhoods", "applies", "reference_at", "settle", "settle_structure"]
