"""Closed-loop simulation of the robot with the generated CasADi functions (no SymPy).

The state is ``X = [x, y, phi, v, omega, x_r, y_r, phi_r]``: the pose of the centre of
mass C_c and the body velocity (the plant), then the reference pose, integrated from
its unicycle kinematics. The right-hand side is assembled once per (variant, point,
reference structure, backend) from the generated functions called on SX symbols:

* plant: ``kinematics`` and ``forward_dynamics`` with the *plant* parameters;
* controller: ``dynamic_control_at`` (variants ``printed``, with k_phi = 0, and
  ``kanayama``) or ``composite_control_at`` (``composite``) with the *controller's*
  parameters, tracking the point a = 0 (``com``, C_c) or a = d (``axle``, C_0) ahead of
  C_c; the torque is saturated per wheel with ``fmin``/``fmax``.

Every scenario number (parameters, gains, limits, reference constants) enters as the
integrator's parameter vector, so repeated runs reuse the compiled loop and integrator.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym import load, parameters
from wmr_sym._load import GeneratedFileError
from wmr_sym.reference import Reference, make_reference
from wmr_sym.scenario import POINTS, VARIANTS, Scenario, ScenarioError, load_scenario

BACKENDS = ("vm", "compiled")
STATE_NAMES = ("x", "y", "phi", "v", "omega")
MAX_NUM_STEPS = 10_000  # CVODES/IDAS steps per output interval (the SUNDIALS default)


class DivergenceError(RuntimeError):
    """The closed loop diverged: non-finite state, integrator failure, or the bound exceeded."""

    def __init__(self, message: str, t: float = math.nan):
        super().__init__(message)
        self.t = t


def _fn(name: str, robot: str | None = None) -> ca.Function:
    """The generated CasADi function ``name`` (GeneratedFileError when it is not generated)."""
    try:
        return load(name, robot=robot)
    except KeyError:
        raise GeneratedFileError(
            f"the generated function {name!r} does not exist yet; regenerate with: python -m derive"
        ) from None


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _fmt(values) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.ravel(values)) + "]"


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------
@dataclass
class SimResult:
    """A closed-loop trajectory on the output grid (time along the first axis).

    Units: m, rad, m/s, rad/s, N m. ``e`` is the Kanayama error (12) of the tracked point
    (raw phi~ = phi_r - phi, not wrapped); the summary metrics wrap phi~ into (-pi, pi].
    """

    t: np.ndarray  # (N,) s
    state: np.ndarray  # (N, 5) [x, y, phi, v, omega] of C_c
    q: np.ndarray  # (N, 3) pose of C_c
    V: np.ndarray  # (N, 2) [v, omega]
    q_p: np.ndarray  # (N, 3) pose of the tracked point (C_c or C_0)
    q_r: np.ndarray  # (N, 3) reference pose
    V_r: np.ndarray  # (N, 2) reference velocities
    Vdot_r: np.ndarray  # (N, 2)
    e: np.ndarray  # (N, 3) [x~, y~, phi~]
    V_c: np.ndarray  # (N, 2) kinematic (velocity) command
    z: np.ndarray  # (N, 2) V - V_c
    tau: np.ndarray  # (N, 2) applied torques [tau_r, tau_l] (after saturation)
    tau_cmd: np.ndarray  # (N, 2) commanded torques (before saturation)
    wheel_speeds: np.ndarray  # (N, 2) [omega_R, omega_L], rad/s
    W: np.ndarray  # (N,) eq. (15) with k_y
    Vz: np.ndarray  # (N,) eq. (20), 1/2 z^T Mbar z with the plant's Mbar
    Wc: np.ndarray  # (N,) W + Vz
    constraint: np.ndarray  # (N,) A(q) qdot along the trajectory
    settings: dict[str, Any] = field(default_factory=dict)
    #: wall-clock seconds of the run's phases (not part of summary/to_dict: not reproducible)
    timing: dict[str, float] = field(default_factory=dict, repr=False)

    def final_state(self) -> np.ndarray:
        """[x, y, phi, v, omega] at t_final."""
        return self.state[-1].copy()

    def final_error(self) -> np.ndarray:
        """[x~, y~, phi~] at t_final (phi~ wrapped into (-pi, pi])."""
        e = self.e[-1].copy()
        e[2] = _wrap(e[2])
        return e

    def rms_error(self) -> np.ndarray:
        """Root mean square of [x~, y~, phi~] over the output grid (phi~ wrapped)."""
        e = self.e.copy()
        e[:, 2] = _wrap(e[:, 2])
        return np.sqrt(np.mean(e**2, axis=0))

    def peak_torque(self) -> np.ndarray:
        """max |tau| per wheel [right, left] of the applied torque, N m."""
        return np.max(np.abs(self.tau), axis=0)

    def converged(self, tol: float = 1e-3) -> bool:
        """Whether every component of the final tracking error is below ``tol``."""
        return bool(np.all(np.abs(self.final_error()) < tol))

    def summary(self, tol: float = 1e-3) -> dict[str, Any]:
        """The figures `wmr-sym simulate --json` writes."""
        return {
            "final_state": self.final_state().tolist(),
            "final_error": self.final_error().tolist(),
            "rms_error": self.rms_error().tolist(),
            "peak_torque": self.peak_torque().tolist(),
            "converged": self.converged(tol),
            "converged_tol": tol,
            "settings": self.settings,
        }

    _SERIES = (
        ("state", STATE_NAMES),
        ("q_p", ("x_p", "y_p", "phi_p")),
        ("q_r", ("x_r", "y_r", "phi_r")),
        ("V_r", ("v_r", "omega_r")),
        ("Vdot_r", ("vdot_r", "omegadot_r")),
        ("e", ("e_x", "e_y", "e_phi")),
        ("V_c", ("v_c", "omega_c")),
        ("z", ("z_v", "z_omega")),
        ("tau", ("tau_r", "tau_l")),
        ("tau_cmd", ("tau_cmd_r", "tau_cmd_l")),
        ("wheel_speeds", ("omega_R", "omega_L")),
        ("W", ("W",)),
        ("Vz", ("Vz",)),
        ("Wc", ("Wc",)),
        ("constraint", ("constraint",)),
    )

    def columns(self) -> dict[str, np.ndarray]:
        """Every series as named 1-D columns (the CSV layout)."""
        cols = {"t": self.t}
        for attr, names in self._SERIES:
            arr = np.asarray(getattr(self, attr)).reshape(len(self.t), -1)
            cols.update({n: arr[:, i] for i, n in enumerate(names)})
        return cols

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable: the summary plus every series as lists."""
        out = self.summary()
        out["series"] = {k: v.tolist() for k, v in self.columns().items()}
        return out

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    def to_csv(self, path: str | Path | None = None) -> str:
        """The trajectory as CSV (header line, full double precision); written if ``path``."""
        cols = self.columns()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for row in zip(*cols.values(), strict=True):
            w.writerow([repr(float(v)) for v in row])
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text


# --------------------------------------------------------------------------------------
# The closed loop, built once per structure
# --------------------------------------------------------------------------------------
@dataclass
class _Loop:
    rhs: ca.Function  # (t, x, p) -> ode
    outputs: ca.Function  # (t, x, p) -> named outputs
    n_p: int
    integrators: dict[tuple, ca.Function] = field(default_factory=dict)
    maps: dict[int, ca.Function] = field(default_factory=dict)
    rhs_compiled: ca.Function | None = None
    build_s: float = 0.0


_LOOPS: dict[tuple, _Loop] = {}
_OUTPUT_NAMES = (
    "q_p",
    "e",
    "V_c",
    "z",
    "tau",
    "tau_cmd",
    "wheel_speeds",
    "W",
    "Vz",
    "Wc",
    "constraint",
    "V_r",
    "Vdot_r",
)


def _law_name(variant: str) -> str:
    return "composite_control_at" if variant == "composite" else "dynamic_control_at"


def _build_loop(
    variant: str, point: str, ref: Reference, robot: str = "fareh", plant: str = "fareh"
) -> _Loop:
    """``robot``: the controller's robot (its model in the law); ``plant``: the simulated one."""
    t0 = time.perf_counter()
    t = ca.SX.sym("t")
    X = ca.SX.sym("x", 8)
    names_c = list(parameters(robot))
    p_c, p_pl = ca.SX.sym("p_c", len(names_c)), ca.SX.sym("p_plant", len(parameters(plant)))
    k, K = ca.SX.sym("k", 3), ca.SX.sym("K", 2)
    tau_max, bound = ca.SX.sym("tau_max"), ca.SX.sym("bound")
    rp = ca.SX.sym("rp", ref.n)
    P = ca.vertcat(p_c, p_pl, k, K, tau_max, bound, rp)
    q, V, q_r = X[0:3], X[3:5], X[5:8]

    V_r, Vdot_r = ref.build(t, rp)
    a = ca.SX(0.0) if point == "com" else p_c[names_c.index("d")]
    k_eff = ca.vertcat(k[0], k[1], 0.0) if variant == "printed" else k

    law = _fn(_law_name(variant), robot)
    tau_cmd = law(q=q, V=V, q_r=q_r, V_r=V_r, Vdot_r=Vdot_r, k=k_eff, K=K, p=p_c, a=a)["tau"]
    tau = ca.fmin(ca.fmax(tau_cmd, -tau_max), tau_max)
    qdot = _fn("kinematics", plant)(q=q, V=V, p=p_pl)["qdot"]
    Vdot = _fn("forward_dynamics", plant)(q=q, V=V, tau=tau, p=p_pl)["Vdot"]
    qrdot = ca.vertcat(V_r[0] * ca.cos(q_r[2]), V_r[0] * ca.sin(q_r[2]), V_r[1])
    ode = ca.vertcat(qdot, Vdot, qrdot)
    # Beyond the divergence bound the state freezes: the run is reported as diverged at
    # the first output time past the bound, and the integrator never chases a blow-up.
    ode = ca.if_else(ca.mmax(ca.fabs(X[0:5])) > bound, ca.SX.zeros(8), ode)

    q_p = _fn("tracked_point")(q=q, a=a)["q_P"]
    e = _fn("tracking_error")(q=q_p, q_r=q_r)["e"]
    V_c = _fn("kinematic_control")(e=e, V_r=V_r, k=k_eff)["V_c"]
    z = V - V_c
    lyap = _fn("lyapunov", plant)(e=e, z=z, q=q, k=k_eff, p=p_pl)
    outs = {
        "q_p": q_p,
        "e": e,
        "V_c": V_c,
        "z": z,
        "tau": tau,
        "tau_cmd": tau_cmd,
        "wheel_speeds": _fn("wheel_speeds", plant)(V=V, p=p_pl)["W"],
        "W": lyap["W"],
        "Vz": lyap["Vz"],
        "Wc": lyap["Wc"],
        "constraint": _fn("constraint", plant)(q=q, qdot=qdot, p=p_pl)["residual"],
        "V_r": V_r,
        "Vdot_r": Vdot_r,
    }
    rhs = ca.Function("closed_loop", [t, X, P], [ode], ["t", "x", "p"], ["ode"])
    outputs = ca.Function(
        "closed_loop_outputs",
        [t, X, P],
        [outs[n] for n in _OUTPUT_NAMES],
        ["t", "x", "p"],
        list(_OUTPUT_NAMES),
    )
    return _Loop(rhs, outputs, int(P.numel()), build_s=time.perf_counter() - t0)


def closed_loop(
    variant: str, point: str, ref: Reference, robot: str = "fareh", plant: str = ""
) -> _Loop:
    """The cached closed loop of this structure (built on first use); ``robot``: the
    controller's robot, ``plant``: the simulated robot ("" = the same)."""
    plant = plant or robot
    key = (variant, point, ref.key)
    if (robot, plant) != ("fareh", "fareh"):
        key += (robot, plant)
    loop = _LOOPS.get(key)
    if loop is None:
        loop = _LOOPS[key] = _build_loop(variant, point, ref, robot, plant)
    return loop


def _integrator_options(sim: Mapping[str, Any], backend: str) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "abstol": float(sim["abstol"]),
        "reltol": float(sim["reltol"]),
        "max_num_steps": MAX_NUM_STEPS,
        "show_eval_warnings": False,
        "disable_internal_warnings": True,
    }
    del backend
    return opts


def _dae(loop: _Loop, backend: str) -> dict:
    """The DAE dict of the integrator: SX (inlined, VM) or MX calling the compiled loop."""
    if backend == "compiled":
        if loop.rhs_compiled is None:  # C, cached on disk by content hash (wmr_sym.compiled)
            from wmr_sym.compiled import compile_function

            loop.rhs_compiled = compile_function(loop.rhs, derivatives=True)
        t, X, P = ca.MX.sym("t"), ca.MX.sym("x", 8), ca.MX.sym("p", loop.n_p)
        return {"t": t, "x": X, "p": P, "ode": loop.rhs_compiled(t, X, P)}
    t, X, P = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", loop.n_p)
    return {"t": t, "x": X, "p": P, "ode": loop.rhs(t, X, P)}


def _integrator(loop: _Loop, plugin: str, grid: np.ndarray, opts: dict, backend: str):
    key = (plugin, backend, json.dumps(opts, sort_keys=True), grid.size, float(grid[-1]))
    integ = loop.integrators.get(key)
    if integ is None:
        integ = ca.integrator("closed_loop", plugin, _dae(loop, backend), 0.0, grid.tolist(), opts)
        loop.integrators[key] = integ
    return integ


def output_grid(t_final: float, dt: float) -> np.ndarray:
    """The output times: ``linspace(0, t_final, ceil(t_final / dt) + 1)`` (spacing <= dt)."""
    n = max(1, int(math.ceil(t_final / dt - 1e-9)))
    return np.linspace(0.0, t_final, n + 1)


# --------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------
def prepare(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    validate: bool = True,
    origin: str = "override",
) -> Scenario:
    """The scenario a run would use: loaded, overridden, validated.

    ``origin`` names where the overrides came from in error messages (``--set``).
    """
    if isinstance(scenario, Scenario) and not validate:
        sc = scenario
    else:
        sc = load_scenario(scenario)
    extra = dict(overrides or {})
    if variant is not None:
        extra["sim.variant"] = variant
    if point is not None:
        extra["sim.point"] = point
    if extra:
        sc = sc.with_overrides(extra, origin) if validate else _unchecked(sc, extra)
    return sc


def _unchecked(sc: Scenario, extra: Mapping[str, Any]) -> Scenario:
    from dataclasses import replace

    from wmr_sym.scenario import SECTIONS, resolve_name

    sections = {s: dict(getattr(sc, s)) for s in SECTIONS}
    for name, value in extra.items():
        section, fld = resolve_name(name)
        sections[section][fld] = value
    return replace(sc, **sections)


def simulate(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    backend: str = "vm",
    *,
    validate: bool = True,
    **overrides: Any,
) -> SimResult:
    """Integrate the closed loop of a scenario; returns a :class:`SimResult`.

    ``scenario`` is a built-in name (``'paper'``, ``'line'``, ``'figure8'``, ``'csv_path'``),
    a TOML path or a :class:`~wmr_sym.scenario.Scenario`. ``variant`` (``printed`` |
    ``kanayama`` | ``composite``) and ``point`` (``com`` | ``axle``) override the
    scenario's. Other fields are overridden by name, e.g. ``simulate('paper', k_x=4,
    t_final=5)`` or ``simulate('paper', **{'plant.m_c': 2.6})``. ``backend``: ``'vm'``
    (CasADi's virtual machine) or ``'compiled'`` (the closed loop and its Jacobian compiled to C
    by the system compiler, cached; falls back to the VM with one warning if there is none).
    ``validate=False`` skips the checks (for deliberately non-physical experiments).

    Raises :class:`~wmr_sym.scenario.ScenarioError` before integrating when the scenario is
    invalid, and :class:`DivergenceError` when the loop diverges.
    """
    if backend not in BACKENDS:
        raise ScenarioError(
            f"backend = {backend!r}: unknown backend; expected one of {', '.join(BACKENDS)}"
        )
    sc = prepare(scenario, variant, point, overrides, validate)
    sim = sc.sim
    if sim["variant"] not in VARIANTS:
        raise ScenarioError(f"sim.variant = {sim['variant']!r}: unknown variant")
    if sim["point"] not in POINTS:
        raise ScenarioError(f"sim.point = {sim['point']!r}: unknown point")
    ref = make_reference(sc)
    loop = closed_loop(sim["variant"], sim["point"], ref, sc.robot, sc.plant_robot)
    grid = output_grid(float(sim["t_final"]), float(sim["dt"]))
    opts = _integrator_options(sim, backend)
    plugin = sim["integrator"]
    t_setup = time.perf_counter()
    integ = _integrator(loop, plugin, grid, opts, backend)
    t_start = time.perf_counter()
    tau_max = float(sim["tau_max"]) or math.inf
    bound = float(sim["bound"])
    P = np.concatenate([sc.p, sc.p_plant, sc.k, sc.K, [tau_max, bound], ref.values])
    X0 = np.concatenate([sc.q0, sc.V0, ref.pose0])
    try:
        xf = np.array(integ(x0=X0, p=P)["xf"])
    except RuntimeError as exc:
        _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P)
    t_done = time.perf_counter()
    _check_divergence(grid, xf, bound)

    n = grid.size
    fmap = loop.maps.get(n)
    if fmap is None:
        fmap = loop.maps[n] = loop.outputs.map(n)
    out = {k: np.array(v).T for k, v in fmap(t=grid.reshape(1, -1), x=xf, p=P).items()}
    for name in ("W", "Vz", "Wc", "constraint"):
        out[name] = out[name].ravel()
    bad = [k for k, v in out.items() if not np.all(np.isfinite(v))]
    if bad:
        j = int(np.argmax(~np.all(np.isfinite(out[bad[0]].reshape(n, -1)), axis=1)))
        raise DivergenceError(
            f"diverged at t = {grid[j]:.4g} s: state = {_fmt(xf[:5, j])} ({bad[0]} not finite)",
            float(grid[j]),
        )
    stats = integ.stats()
    settings = {
        "scenario": sc.name,
        "source": sc.source,
        "variant": sim["variant"],
        "point": sim["point"],
        "tracked_point_offset_a": 0.0 if sim["point"] == "com" else float(sc.params["d"]),
        "reference": dict(sc.reference),
        "params": dict(sc.params),
        "plant": dict(zip(sc.plant_names, sc.p_plant, strict=True)),
        "robot": sc.robot,
        "plant_robot": sc.plant_robot or sc.robot,
        "gains": dict(sc.gains),
        "gains_used": {
            "k": [sc.k[0], sc.k[1], 0.0 if sim["variant"] == "printed" else sc.k[2]],
            "K": sc.K,
        },
        "initial": dict(sc.initial),
        "t_final": float(sim["t_final"]),
        "dt": float(grid[1] - grid[0]),
        "n_points": int(n),
        "tau_max": float(sim["tau_max"]),
        "bound": bound,
        "integrator": {
            "plugin": plugin,
            "abstol": opts["abstol"],
            "reltol": opts["reltol"],
            "max_num_steps": opts["max_num_steps"],
            "backend": backend,
            "casadi": ca.__version__,
            "nsteps": int(stats.get("nsteps", -1)),
            "nfevals": int(stats.get("nfevals", -1)),
        },
        "law": _law_name(sim["variant"]),
    }
    timing = {
        "integrator_setup_s": t_start - t_setup,
        "integrate_s": t_done - t_start,
        "outputs_s": time.perf_counter() - t_done,
    }
    return SimResult(
        t=grid,
        state=xf[:5].T.copy(),
        q=xf[0:3].T.copy(),
        V=xf[3:5].T.copy(),
        q_p=out["q_p"],
        q_r=xf[5:8].T.copy(),
        V_r=out["V_r"],
        Vdot_r=out["Vdot_r"],
        e=out["e"],
        V_c=out["V_c"],
        z=out["z"],
        tau=out["tau"],
        tau_cmd=out["tau_cmd"],
        wheel_speeds=out["wheel_speeds"],
        W=out["W"],
        Vz=out["Vz"],
        Wc=out["Wc"],
        constraint=out["constraint"],
        settings=settings,
        timing=timing,
    )


def _check_divergence(grid: np.ndarray, xf: np.ndarray, bound: float) -> None:
    plant = xf[:5]
    ok = np.all(np.isfinite(xf), axis=0) & np.all(np.abs(plant) <= bound, axis=0)
    if not np.all(ok):
        j = int(np.argmax(~ok))
        why = (
            "non-finite state"
            if not np.all(np.isfinite(xf[:, j]))
            else f"|state| > bound {bound:g}"
        )
        raise DivergenceError(
            f"diverged at t = {grid[j]:.4g} s: state = {_fmt(plant[:, j])} ({why})", float(grid[j])
        )


def _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P):
    """Turn an integrator failure into a DivergenceError naming the time and last state."""
    t_fail = float(integ.stats().get("tcur", math.nan))
    flag = re.search(r'"((?:CV|IDA)_[A-Z_]+)"', str(exc))
    lines = [ln for ln in str(exc).splitlines() if ln.strip()]
    reason = flag.group(1) if flag else (lines[-1] if lines else type(exc).__name__)
    before = grid[grid < t_fail] if math.isfinite(t_fail) else grid[:1]
    state = f"{_fmt(X0[:5])} at t = 0 s"
    if before.size >= 2:  # re-run to the last output time before the failure
        try:
            dae = _dae(loop, backend)
            short = ca.integrator("closed_loop_part", plugin, dae, 0.0, before.tolist(), opts)
            xs = np.array(short(x0=X0, p=P)["xf"])
            state = f"{_fmt(xs[:5, -1])} at t = {before[-1]:.4g} s"
        except RuntimeError:
            state = "unavailable"
    raise DivergenceError(
        f"diverged at t = {t_fail:.4g} s: state = {state} (integrator {plugin} failed: {reason})",
        t_fail,
    ) from None
