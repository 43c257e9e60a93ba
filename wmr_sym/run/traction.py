"""Traction limits of the ideal model: does a run ask more of the tyres than they can give?

The derived model (1)-(10) assumes the wheels roll without slipping, whatever the torque.
A real tyre transmits at most a longitudinal force mu N, with N the wheel's normal load.
The model of the loads is static: the robot's total mass m (platform, two wheels, every
payload) stands on three supports, the two wheels at (d, +-L) and the caster's contact at
(-caster_behind, 0) in the platform frame (x ahead of C_c, y to the left); the three
normal loads N_R, N_L, N_k balance the weight m g and its moments about the centre of
mass (x_G, y_G):

    N_R + N_L + N_k = m g,   (N_R + N_L) d - N_k caster_behind = m g x_G,
    (N_L - N_R) L = m g y_G.

With ``caster_behind = 0`` there is no caster share: N_R + N_L = m g. The inertial load
transfer under acceleration and the lateral force a turn needs are left out (so the ratio
is a lower bound of the tyre's utilisation), and so is the wheels' own spin inertia.

The ratio of a wheel is |tau_j| / r / (mu N_j), its largest value over a run is in every
result's ``summary()['traction']``; above 1 the model's no-slip assumption fails (its
``warning``, one line, also in the result's repr and printed by ``wmr-sym simulate``). ``simulate(..., traction=True)`` / ``--traction`` clips the torque to the smaller
wheel's friction limit mu N_j r (through ``sim.tau_max``, one limit for both wheels).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from wmr_sym.loop.errors import ScenarioError

G = 9.81  # m/s^2

__all__ = [
    "G",
    "normal_loads",
    "traction_overrides",
    "traction_ratios",
    "traction_summary",
    "traction_warning",
]


def normal_loads(params: Mapping[str, Any], caster_behind: Any = 0.0) -> dict[str, Any]:
    """The static normal loads (N) of the right and left wheel and the caster, and the
    centre of mass, from a robot's parameters (``m_c, m_w, L, d`` and the payloads
    ``m_pK, x_pK, y_pK``; see the module docstring for the model). Numbers give floats;
    arrays (one entry per run, as a sweep's plant columns) give arrays."""
    values = (*params.values(), caster_behind)
    if all(isinstance(v, float | int) or np.ndim(v) == 0 for v in values):
        # one run's numbers as Python floats: the same IEEE operations as numpy's (so the
        # same doubles) at a tenth of the time (every summary() reads them); a division by
        # zero (a degenerate robot) takes numpy's float64, whose inf and nan it gives
        try:
            return _loads({k: float(v) for k, v in params.items()}, float(caster_behind))
        except ZeroDivisionError:
            pass
        with np.errstate(divide="ignore", invalid="ignore"):
            par = {k: np.float64(v) for k, v in params.items()}
            return {k: float(v) for k, v in _loads(par, np.float64(caster_behind)).items()}
    with np.errstate(divide="ignore", invalid="ignore"):
        par = {k: np.asarray(v, dtype=float) for k, v in params.items()}
        return _loads(par, np.asarray(caster_behind, dtype=float))


def _loads(par: Mapping[str, Any], c: Any) -> dict[str, Any]:
    """:func:`normal_loads` of numbers or arrays (``par``, ``c``: the caster's offset)."""
    m_c, m_w, L, d = (par[n] for n in ("m_c", "m_w", "L", "d"))
    bodies = [(m_c, 0.0, 0.0), (m_w, d, L), (m_w, d, -L)]
    for key in par:
        k = _PAYLOAD.fullmatch(key)
        if k:
            i = k.group(1)
            bodies.append((par[key], par.get(f"x_p{i}", 0.0), par.get(f"y_p{i}", 0.0)))
    m = sum(b[0] for b in bodies)
    x_G = sum(b[0] * b[1] for b in bodies) / m
    y_G = sum(b[0] * b[2] for b in bodies) / m
    W = m * G
    if np.ndim(c) == 0:  # np.where's choice, on the one number
        axle = W * (x_G + c) / (d + c) if c > 0 else W
    else:
        axle = np.where(c > 0, W * (x_G + c) / (d + c), W)
    side = W * y_G / L
    return {
        "right": (axle - side) / 2,
        "left": (axle + side) / 2,
        "caster": W - axle,
        "mass": m,
        "x_G": x_G,
        "y_G": y_G,
    }


_PAYLOAD = re.compile(r"m_p(\d+)")


def traction_ratios(
    params: Mapping[str, Any], peak_torque: np.ndarray, mu: float, caster_behind: float = 0.0
) -> np.ndarray:
    """max_j |tau_j| / r / (mu N_j) per run: ``peak_torque`` (n, 2) [right, left], the
    plant parameters as arrays of n (a sweep's ``plant_*`` columns); inf where a wheel
    carries no load."""
    loads = normal_loads(params, caster_behind)
    r = np.asarray(params["r"], dtype=float)
    peak = np.asarray(peak_torque, dtype=float)
    out = []
    for j, w in enumerate(("right", "left")):
        limit = np.maximum(loads[w], 0.0) * mu * r
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(np.where(limit > 0, peak[:, j] / limit, math.inf))
    return np.fmax(out[0], out[1])


def _limits(
    params: Mapping[str, float], mu: float, caster_behind: float, loads: Mapping | None = None
) -> np.ndarray:
    """The friction-limited torque mu N_j r of each wheel [right, left] (N m; 0 for a wheel
    the centre of mass has lifted off); ``loads``: :func:`normal_loads` when known."""
    loads = normal_loads(params, caster_behind) if loads is None else loads
    r = float(params["r"])
    return np.array([max(loads[w], 0.0) * mu * r for w in ("right", "left")])


def traction_summary(settings: Mapping[str, Any], peak_torque: np.ndarray) -> dict[str, Any]:
    """The traction figures of a run: ``max_ratio`` = max over the run and the wheels of
    |tau_j| / r / (mu N_j) (the plant robot's parameters), the loads and limits it used."""
    params = settings["plant"]
    mu, behind = float(settings["mu"]), float(settings.get("caster_behind", 0.0))
    loads = normal_loads(params, behind)
    limit = _limits(params, mu, behind, loads)
    peak = np.asarray(peak_torque, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(limit > 0, peak / limit, math.inf)
    j = int(np.argmax(ratios))
    out = {
        "max_ratio": float(ratios[j]),
        "wheel": ("right", "left")[j],
        "ratio": ratios.tolist(),
        "mu": mu,
        "normal_load": [loads["right"], loads["left"]],
        "caster_load": loads["caster"],
        "caster_behind": behind,
        "limit_torque": limit.tolist(),
        "model": "static loads on the axle and the caster from the centre of mass; "
        "ratio = |tau| / r / (mu N)",
    }
    out["warning"] = traction_warning(out)
    return out


def traction_warning(tr: Mapping[str, Any]) -> str | None:
    """The one-line warning of a run whose wheels would slip (None when the ratio is <= 1)."""
    if not tr["max_ratio"] > 1:
        return None
    j = 0 if tr["wheel"] == "right" else 1
    return (
        f"traction: the {tr['wheel']} wheel's torque reaches {tr['max_ratio']:.3g} x its friction "
        f"limit mu N r = {tr['limit_torque'][j]:.3g} N m (mu = {tr['mu']:g}, N = "
        f"{tr['normal_load'][j]:.3g} N): the no-slip model does not hold; --traction "
        "(traction=True) clips the torque to it"
    )


def traction_overrides(sc: Any) -> dict[str, float]:
    """``{'tau_max': ...}``: the scenario's torque limit lowered to the smaller wheel's
    friction limit mu N_j r (of the plant robot)."""
    params = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    limit = float(np.min(_limits(params, float(sc.sim["mu"]), float(sc.sim["caster_behind"]))))
    if not limit > 0:
        raise ScenarioError(
            f"sim.caster_behind = {sc.sim['caster_behind']!r}: the centre of mass lies outside "
            "the wheels' and the caster's support: a wheel carries no load"
        )
    tau_max = float(sc.sim["tau_max"])
    return {"tau_max": min(tau_max, limit) if tau_max > 0 else limit}
