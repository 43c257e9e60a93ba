"""``simulate`` for a car-like (1,1) wheel-list robot: the loop of :mod:`wmr_sym.loop.car`
integrated by SUNDIALS CVODES, its result (:class:`CarResult`: summary, CSV, figure).

What a two-wheel run's options mean does not carry over (the law is De Luca, Oriolo and
Samson's rear-wheel feedback, not the paper's; the plant is the posture kinematic model):
``variant``, ``point``, ``backend='compiled'``, ``plant='mujoco'``, ``traction``,
``plant_robot`` and the two-wheel gains are refused in one line (:func:`check_options`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.car import (
    CAR_GAINS,
    CAR_MODELS,
    CarLoopError,
    car_geometry,
    car_loop,
    car_path,
)
from wmr_sym.loop.errors import DivergenceError, fmt_values
from wmr_sym.loop.scenario import Scenario
from wmr_sym.model.loader import manifest, parameters

#: scenario sections whose fields a car run uses (others are the two-wheel loop's)
CAR_FIELDS = {"reference": None, "initial": ("x0", "y0", "phi0_deg"), "sim": ("t_final", "dt")}
#: the dynamic extension's rate K (1/s) on both velocities: nu' = K (u_d - nu)
DEFAULT_K = 30.0
#: integrator tolerances (CVODES)
TOLERANCES = {"abstol": 1e-11, "reltol": 1e-11}


def check_options(**given: Any) -> None:
    """One-line refusal of an option that has no meaning for a car-like robot; ``given``
    maps an option's name (as the user spelled it: ``variant`` or ``--variant``) to its
    value, None (or the default) meaning not given."""
    defaults = {"backend": "vm", "--backend": "vm", "plant": "ideal", "--plant": "ideal"}
    for name, value in given.items():
        if value is None or value is False or value == defaults.get(name):
            continue
        raise CarLoopError(
            f"{name} = {value!r}: does not apply to a car-like robot (it runs the rear-wheel "
            "feedback law car_control, wmr_sym.run.car)"
        )


def split_overrides(
    overrides: dict[str, Any], robot: str
) -> tuple[dict[str, Any], dict[str, float], dict[str, float]]:
    """(scenario fields, robot parameters, car gains) of ``--set``/keyword overrides: a
    robot parameter by bare name, a gain as ``car.k_e`` / ``k_e`` (``k_theta``, ``k_s``),
    ``reference.*``, ``initial.x0|y0|phi0_deg``, ``sim.t_final|dt`` (or bare ``t_final``,
    ``dt``); anything else is
    refused in one line."""
    names = parameters(robot)
    fields, params, gains = {}, {}, {}
    for key, value in overrides.items():
        bare = key.removeprefix("car.")
        if bare == "model":  # the plant: the posture kinematic model or the dynamic one
            if value not in CAR_MODELS:
                raise CarLoopError(f"{key} = {value!r}: expected one of {', '.join(CAR_MODELS)}")
            gains["model"] = value
            continue
        if bare in CAR_GAINS or bare == "K":
            gains[bare] = _number(key, value)
            continue
        if key in names:
            params[key] = _number(key, value)
            continue
        if key in CAR_FIELDS["sim"]:  # t_final, dt: unique names, given bare as for a scenario
            key = f"sim.{key}"
        section, _, name = key.partition(".")
        allowed = CAR_FIELDS.get(section, ())
        if name and (allowed is None or name in allowed):
            fields[key] = value
            continue
        raise CarLoopError(
            f"{key} = {value!r}: does not apply to a car-like robot (it takes "
            f"car.k_e, car.k_theta, car.k_s, car.model, car.K, reference.*, "
            "initial.x0/y0/phi0_deg, "
            f"sim.t_final, sim.dt and its own parameters: {', '.join(names)})"
        )
    for name, value in gains.items():
        if name != "model" and not value > 0:
            raise CarLoopError(f"car.{name} = {value:g}: must be > 0")
    return fields, params, gains


def _number(key: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise CarLoopError(f"{key} = {value!r}: expected a number") from None
    if not math.isfinite(out):
        raise CarLoopError(f"{key} = {value!r}: expected a finite number")
    return out


@dataclass
class CarResult:
    """A car-like robot's run: time, X = [z; sigma] and what the law saw along it."""

    t: np.ndarray
    z: np.ndarray  # N x n_z: [x, y, theta, beta_s...] (m, m, rad, rad)
    err: np.ndarray  # N x 5: [e, theta_e, delta, delta_d, V]
    u: np.ndarray  # N x 2: [eta, zeta] (zeta = the steering rate, rad/s)
    ref: np.ndarray  # N x 4: [x_r, y_r, theta_r, kappa_r] nearest R
    rear: np.ndarray  # N x 2: R's position
    settings: dict = field(default_factory=dict)
    path_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    #: the dynamic model's torques (N x n_tau, N m; None on the kinematic model) and state s
    tau: np.ndarray | None = None
    s: np.ndarray | None = None

    def final_error(self) -> np.ndarray:
        """[e, theta_e] at the end (m, rad)."""
        return self.err[-1, :2].copy()

    def rms_error(self) -> np.ndarray:
        """RMS of [e, theta_e] over the run (m, rad)."""
        return np.sqrt(np.mean(self.err[:, :2] ** 2, axis=0))

    def converged(self, tol: float = 1e-3) -> bool:
        """|e| and |theta_e| below ``tol`` at the end."""
        return bool(np.all(np.abs(self.final_error()) < tol))

    def summary(self, tol: float = 1e-3) -> dict[str, Any]:
        """The figures ``wmr-sym simulate --json`` writes for a car-like run."""
        return {
            "loop": "car",
            "final_state": self.z[-1].tolist(),
            "final_error": self.final_error().tolist(),
            "rms_error": self.rms_error().tolist(),
            "peak_steering": float(np.max(np.abs(self.err[:, 2]))),
            "peak_steering_rate": float(np.max(np.abs(self.u[:, 1]))),
            "lyapunov": [float(self.err[0, 4]), float(self.err[-1, 4])],
            **(
                {"peak_torque": np.max(np.abs(self.tau), axis=0).tolist()}
                if self.tau is not None
                else {}
            ),
            "converged": self.converged(tol),
            "converged_tol": tol,
            "settings": self.settings,
        }

    def columns(self) -> dict[str, np.ndarray]:
        """Every series by CSV column name."""
        cols = {"t": self.t}
        names = ["x", "y", "theta"] + [f"beta_s{i + 1}" for i in range(self.z.shape[1] - 3)]
        cols.update({n: self.z[:, i] for i, n in enumerate(names)})
        for block, labels in (
            (self.err, ("e", "theta_e", "delta", "delta_d", "V")),
            (self.u, ("eta", "zeta")),
            (self.ref, ("x_r", "y_r", "theta_r", "kappa_r")),
            (self.rear, ("x_R", "y_R")),
        ):
            cols.update({n: block[:, i] for i, n in enumerate(labels)})
        return cols

    def to_csv(self, path: str | Path | None = None) -> str:
        """The run as CSV (header row, one row per time); written to ``path`` if given."""
        cols = self.columns()
        rows = np.column_stack(list(cols.values()))
        text = ",".join(cols) + "\n" + "\n".join(",".join(f"{v:.12g}" for v in r) for r in rows)
        text += "\n"
        if path is not None:
            Path(path).write_text(text)
        return text

    def plot(self, path: str | Path, instants: int = 6) -> Path:
        """The path and R's trail with the car drawn at ``instants`` times (rear wheel
        along the heading, front wheel at the steering angle delta), beside e(t) and
        delta(t), delta_d(t); written to ``path`` (PNG, PDF or SVG by its suffix)."""
        from wmr_sym.run.car_plot import car_figure

        return car_figure(self, Path(path), instants)

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"CarResult({s.get('scenario', '?')}: {s.get('path', '?')} path, robot "
            f"{s.get('robot_name', '?')}, t = 0..{self.t[-1]:g} s in {len(self.t)} points; "
            f"final [e, theta_e] = {fmt_values(self.final_error())}, "
            f"converged(1e-3) = {self.converged()})"
        )


def simulate_car(
    sc: Scenario,
    robot: str,
    params: dict[str, float] | None = None,
    gains: dict[str, float] | None = None,
    plant_params: dict[str, float] | None = None,
) -> CarResult:
    """Run the car law along ``sc``'s reference as a path (:func:`wmr_sym.loop.car.car_path`)
    from ``sc``'s [initial] pose (of the platform's origin P, steering straight), for
    ``sim.t_final`` s sampled every ``sim.dt`` s, on ``robot``'s posture kinematic model
    z' = B(z) u (Campion et al. eq. (18)-(19)); CVODES at 1e-11. ``plant_params``: the
    plant's parameters that differ from the law's (a model mismatch: the law keeps
    ``params``); the start's R and the errors are then the law's view."""
    base = parameters(robot)
    unknown = set(params or {}).union(plant_params or {}) - set(base)
    if unknown:
        raise CarLoopError(f"{sorted(unknown)[0]}: not a parameter of this robot")
    p = [float((params or {}).get(n, v)) for n, v in base.items()]
    q = None
    if plant_params:
        q = [float(plant_params.get(n, v)) for n, v in zip(base, p, strict=True)]
    k = {**CAR_GAINS, **(gains or {})}
    model, K = str(k.pop("model", "kinematic")), float(k.pop("K", DEFAULT_K))
    path = car_path(sc.reference, sc.source)
    loop = car_loop(robot, path, k, model, K, q)
    ini = sc.initial
    z0 = np.zeros(loop.n_state)  # at rest: nu = 0 on the dynamic model
    z0[:3] = [float(ini["x0"]), float(ini["y0"]), math.radians(float(ini["phi0_deg"]))]
    l_, ahead, left = car_geometry(robot, p)
    th = z0[2]
    rear0 = z0[:2] + [
        ahead * math.cos(th) - left * math.sin(th),
        ahead * math.sin(th) + left * math.cos(th),
    ]
    X0 = np.append(z0, path.start(rear0))
    t_final, dt = float(sc.sim["t_final"]), float(sc.sim["dt"])
    grid = np.linspace(0.0, t_final, int(round(t_final / dt)) + 1)
    X, pp = ca.SX.sym("X", X0.size), ca.SX.sym("p", len(p))
    dae = {"x": X, "p": pp, "ode": loop.ode(X, pp)}
    integ = ca.integrator("car", "cvodes", dae, 0.0, grid[1:].tolist(), TOLERANCES)
    try:
        xf = np.array(integ(x0=X0, p=p)["xf"])
    except RuntimeError as exc:
        raise DivergenceError(
            f"car loop: the integrator stopped ({str(exc).splitlines()[0]})"
        ) from None
    traj = np.column_stack([X0, xf])
    if not np.all(np.isfinite(traj)):
        raise DivergenceError("car loop: non-finite state")
    out = loop.outputs.map(grid.size)(traj, p)
    err, u, ref, rear = (np.array(o).T for o in out[:4])
    tau = np.array(out[5]).T if model == "dynamic" else None
    name = manifest_name(robot)
    settings = {
        "scenario": sc.name,
        "loop": "car",
        "law": "rear-wheel feedback (De Luca, Oriolo, Samson 1998)",
        "robot": str(robot),
        "robot_name": name,
        "path": path.kind,
        "v_r": path.v_r,
        "gains": k,
        "model": model,
        **(
            {"K": K, "tau": manifest(robot)["robot"]["wheel_list"]["tau"]}
            if tau is not None
            else {}
        ),
        "p": dict(zip(base, p, strict=True)),
        **({"p_plant": dict(zip(base, q, strict=True))} if q is not None else {}),
        "t_final": t_final,
        "dt": dt,
        "wheelbase": l_,
        "rear_point": [ahead, left],
        "integrator": {"plugin": "cvodes", **TOLERANCES},
    }
    s_all = np.array(out[4]).ravel()
    span = path.sigma_range if path.kind != "line" else (s_all.min() - 1.0, s_all.max() + 1.0)
    return CarResult(
        grid, traj[: loop.n_z].T, err, u, ref, rear, settings,
        path.sample(np.linspace(*span, 1500)), tau, traj[: loop.n_state].T,
    )  # fmt: skip


def manifest_name(robot: str) -> str:
    """The robot's name in its manifest."""
    return manifest(robot)["robot"]["name"]


#: the sweep spec sections a car sweep draws (its starts); the others are the two-wheel loop's
CAR_SWEEP_FIELDS = ("initial.x0", "initial.y0", "initial.phi0_deg")


def car_sweep_rows(
    spec: Any,
    draw: Callable[[Any], dict[str, np.ndarray]],
    progress: bool = True,
    scheduler: str | None = None,
    resume: bool = False,
) -> dict[str, np.ndarray]:
    """The rows of a sweep over starts for a car-like robot (:func:`wmr_sym.run.sweep.run_sweep`
    writes them): the spec's [initial] x0, y0, phi0_deg, drawn by ``draw(spec)`` (the sweep's
    own seeded plan, given the spec without its overrides and robot) for ``spec.robot``, each run
    :func:`simulate_car` with the spec's [overrides] (as ``--set`` for a car run). One row
    per run: the start, [e, theta_e] at the end and their RMS, peak steering and rate, V at
    the start and end, converged (``spec.tol``)."""
    from dataclasses import replace

    from wmr_sym.run.sim import prepare

    robot = spec.robot
    for name, value in (("scheduler", scheduler), ("resume", resume or None)):
        if value is not None:
            raise CarLoopError(
                f"{name} = {value!r}: a car-like robot's sweep runs here, in one piece"
            )
    for name in ("variant", "point", "plant_robot"):
        if getattr(spec, name) is not None:
            raise CarLoopError(
                f"{name} = {getattr(spec, name)!r}: does not apply to a car-like robot"
            )
    for f in spec.fields:
        if f.label not in CAR_SWEEP_FIELDS:
            raise CarLoopError(f"{f.label}: a car sweep draws only {', '.join(CAR_SWEEP_FIELDS)}")
    try:
        fields, params, gains = split_overrides(dict(spec.overrides), robot)
    except CarLoopError as exc:
        raise CarLoopError(f"[overrides]: {exc}") from None
    starts = draw(replace(spec, overrides={}, robot=None))
    base = prepare(prepare(spec.base), None, None, fields, origin="[overrides]")
    names = ("final_e", "final_theta_e", "rms_e", "rms_theta_e", "peak_steering",
             "peak_steering_rate", "V_start", "V_end")  # fmt: skip
    rows: dict[str, list] = {n: [] for n in (*names, "converged")}
    n = len(starts["run"])
    for i in range(n):
        start = {f"initial.{k}": float(starts[k][i]) for k in ("x0", "y0", "phi0_deg")}
        res = simulate_car(base.with_overrides(start), robot, params, gains)
        s = res.summary(spec.tol)
        values = (*s["final_error"], *s["rms_error"], s["peak_steering"],
                  s["peak_steering_rate"], *s["lyapunov"])  # fmt: skip
        for name, v in zip(names, values, strict=True):
            rows[name].append(v)
        rows["converged"].append(s["converged"])
        if progress and (i + 1) % max(1, n // 10) == 0:
            print(f"car sweep: {i + 1}/{n} runs", file=sys.stderr)
    return {
        "run": starts["run"],
        **{k: starts[k] for k in ("x0", "y0", "phi0_deg")},
        **{k: np.asarray(v, dtype=float) for k, v in rows.items() if k != "converged"},
        "converged": np.asarray(rows["converged"], dtype=bool),
        "diverged": np.zeros(n, dtype=bool),  # CVODES stops with an error instead
        "accurate": np.ones(n, dtype=bool),  # CVODES at 1e-11
    }
