"""Say what went wrong in a run that did not finish, naming the setting to blame.

A run can stop for reasons that are not divergence: the closed loop is not finite at the
start (an overflowing reference or gain), or the integrator gives up on a finite state
(a loop too stiff for the tolerances). :func:`check_start` catches the first before
integrating; :func:`integrator_failure` words the second.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wmr_sym.loop.errors import DivergenceError, fmt_values
from wmr_sym.loop.scenario import DEFAULTS, TABLE_I, Scenario, ScenarioError

#: a setting this many times larger (or smaller) than the paper's is named as a suspect
SUSPECT_RATIO = 1e4
#: beyond this (m, rad, m/s, rad/s; the default sim.bound) a state is taken as diverging
#: even under a larger user bound
PLAUSIBLE = float(DEFAULTS["sim"]["bound"])
#: typical magnitude of reference fields (SI) for fields the paper gives no default for
_REFERENCE_SCALE = {"v_r": 1.0, "omega_r": 0.3, "a_x": 2.0, "a_y": 2.0, "period": 30.0}

_FLAG_MEANING = {
    "CV_TOO_MUCH_WORK": "more internal steps between two output times than allowed",
    "IDA_TOO_MUCH_WORK": "more internal steps between two output times than allowed",
    "CV_TOO_MUCH_ACC": "the tolerances cannot be met in double precision",
    "CV_ERR_FAILURE": "repeated error-test failures",
    "CV_CONV_FAILURE": "repeated Newton convergence failures",
    "CV_FIRST_RHSFUNC_ERR": "the right-hand side is not finite at the start",
    "CV_RHSFUNC_FAIL": "the right-hand side became non-finite",
    "CV_REPTD_RHSFUNC_ERR": "the right-hand side became non-finite",
}


class IntegratorError(DivergenceError):
    """The integrator gave up on a state that was still finite and inside the bound."""


def suspects(sc: Scenario, limit: int = 2) -> list[str]:
    """Settings far from the paper's values (``'gains.k_x = 1e+12 (paper: 8)'``), worst first."""
    found: list[tuple[float, str]] = []

    def consider(section: str, name: str, value: Any, scale: float) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float) or scale == 0:
            return
        if not math.isfinite(value) or value == 0:
            return
        ratio = abs(value) / abs(scale)
        if ratio > SUSPECT_RATIO or ratio < 1 / SUSPECT_RATIO:
            found.append(
                (abs(math.log10(ratio)), f"{section}.{name} = {value:g} (paper: {scale:g})")
            )

    for section, table in (("params", sc.params), ("plant", sc.plant)):
        for name, value in table.items():
            consider(section, name, value, TABLE_I.get(name, 0.0))
    for name, value in sc.gains.items():
        consider("gains", name, value, DEFAULTS["gains"].get(name, 0.0))
    for name, value in sc.reference.items():
        if name in _REFERENCE_SCALE:
            consider("reference", name, value, _REFERENCE_SCALE[name])
    for name in ("v0", "omega0"):
        value = sc.initial.get(name, 0.0)
        if isinstance(value, int | float) and abs(value) > SUSPECT_RATIO:
            found.append((math.log10(abs(value)), f"initial.{name} = {value:g}"))
    return [text for _, text in sorted(found, reverse=True)[:limit]]


def _blame(sc: Scenario | None) -> str:
    names = suspects(sc) if sc is not None else []
    return f"; suspect: {', '.join(names)}" if names else ""


def check_start(loop: Any, X0: np.ndarray, P: np.ndarray, sc: Scenario) -> None:
    """ScenarioError when the closed loop (:class:`wmr_sym.loop.closed_loop.ClosedLoop`) is not finite at
    t = 0 with initial state ``X0`` and parameter vector ``P`` (before integrating)."""
    outs = loop.outputs(t=0.0, x=X0, p=P)
    outputs = {k: np.array(v, dtype=float) for k, v in outs.items()}
    ode = np.array(loop.rhs(0.0, X0, P), dtype=float)
    if np.all(np.isfinite(ode)) and all(np.all(np.isfinite(v)) for v in outputs.values()):
        return
    candidates = (
        ("V_r", "the reference velocities V_r"),
        ("Vdot_r", "the reference accelerations"),
        ("tau_cmd", "the commanded torque"),
    )
    what, value = next(
        ((w, outputs[n]) for n, w in candidates if not np.all(np.isfinite(outputs[n]))),
        ("the closed loop's right-hand side", ode),
    )
    raise ScenarioError(
        f"{what} = {fmt_values(value)} is not finite at t = 0 s, so the run cannot start{_blame(sc)}"
    )


def integrator_failure(
    sc: Scenario | None,
    plugin: str,
    reason: str,
    t_fail: float,
    state: np.ndarray | None,
    t_state: float,
    bound: float,
) -> DivergenceError:
    """The exception for a failed integration: divergence when the state left the bound or
    stopped being finite, otherwise :class:`IntegratorError` (the integrator gave up)."""
    meaning = _FLAG_MEANING.get(reason, "")
    why = f"{reason}: {meaning}" if meaning else reason
    at = f"{t_fail:.4g} s" if math.isfinite(t_fail) else "an unknown time"
    if state is None:
        return IntegratorError(
            f"integrator {plugin} gave up at t = {at} ({why}); the state before is unavailable"
            f"{_blame(sc)}",
            t_fail,
        )
    plant = np.asarray(state, dtype=float)[:5]
    same = math.isfinite(t_fail) and abs(t_fail - t_state) <= 1e-3 * max(1.0, abs(t_fail))
    shown = f"state = {fmt_values(plant)}" + ("" if same else f" at t = {t_state:.4g} s")
    if not np.all(np.isfinite(plant)) or np.max(np.abs(plant)) > min(bound, PLAUSIBLE):
        return DivergenceError(
            f"diverged at t = {at}: {shown} (integrator {plugin} failed: {why})", t_fail
        )
    hint = (
        "the loop is too stiff or too fast for sim.abstol/sim.reltol"
        if "TOO_MUCH" in reason or "ACC" in reason
        else "the closed loop could not be evaluated"
    )
    return IntegratorError(
        f"integrator {plugin} gave up at t = {at} ({why}), not a divergence: the last "
        f"{shown} is finite and inside sim.bound = {min(bound, PLAUSIBLE):g}; {hint}{_blame(sc)}",
        t_fail,
    )
