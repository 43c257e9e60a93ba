"""Closed-loop simulation of the robot with the generated CasADi functions (no SymPy).

The closed loop itself (state, right-hand side, outputs, the parameter vector P) is
:mod:`wmr_sym.loop`, built once per structure. :func:`simulate` integrates it with

* ``rodas4`` (the default with ``backend="compiled"``): the L-stable Rosenbrock method of
  :mod:`wmr_sym.rosenbrock` compiled to C with the loop, fixed steps (a geometric
  start-up, then equal steps of at most 80 ms), its accuracy checked on every call by the
  same run with every step doubled: the final-state difference is the run's error
  estimate, and a run whose estimate exceeds ``accuracy`` (default 1e-6) is redone with
  every step halved;
* ``cvodes`` / ``idas`` (the default on the VM): SUNDIALS at ``sim.abstol``/``reltol``.

Every series of the result (states and derived outputs on the output grid) comes from
one stacked compiled function evaluated straight into a numpy array, on first access.
"""

from __future__ import annotations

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

from wmr_sym.loop import (
    STATE_NAMES,
    ClosedLoop,
    closed_loop,
    cvodes_options,
    gains_used,
    law_name,
)
from wmr_sym.reference import make_reference
from wmr_sym.scenario import POINTS, VARIANTS, Scenario, ScenarioError, load_scenario

BACKENDS = ("vm", "compiled")
DEFAULT_ACCURACY = 1e-6  # rodas4: largest accepted final-state error estimate
MAX_REFINE = 6  # rodas4: at most this many halvings of the step
__all__ = ["BACKENDS", "DivergenceError", "SimResult", "output_grid", "prepare", "simulate"]


class DivergenceError(RuntimeError):
    """The closed loop diverged: non-finite state, integrator failure, or the bound exceeded."""

    def __init__(self, message: str, t: float = math.nan):
        super().__init__(message)
        self.t = t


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

    @classmethod
    def lazy(
        cls, t: np.ndarray, fill, settings: dict, timing: dict, final: np.ndarray | None = None
    ) -> SimResult:
        """A result whose series are computed together by ``fill()`` on first access
        (``final``: the state at t_final, when known without them)."""
        res = object.__new__(cls)
        res.__dict__.update(t=t, settings=settings, timing=timing, _fill=fill)
        if final is not None:
            res.__dict__["_final"] = np.asarray(final, dtype=float)
        return res

    def __getattr__(self, name: str) -> Any:
        fill = self.__dict__.get("_fill")
        if fill is None or name not in _SERIES_FIELDS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        self.__dict__.update(fill())
        self.__dict__["_fill"] = None
        return self.__dict__[name]

    def __getstate__(self) -> dict[str, Any]:
        for name in _SERIES_FIELDS:
            getattr(self, name)
        return {k: v for k, v in self.__dict__.items() if k not in ("_fill", "_final")}

    def final_state(self) -> np.ndarray:
        """[x, y, phi, v, omega] at t_final."""
        if self.__dict__.get("_fill") is not None and "_final" in self.__dict__:
            return self.__dict__["_final"][:5].copy()  # known without the series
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
        import csv

        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for row in zip(*cols.values(), strict=True):
            w.writerow([repr(float(v)) for v in row])
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text

    # conveniences, in wmr_sym.results: a one-line repr, pandas, the standard panels
    def __repr__(self) -> str:
        from wmr_sym.results import summary_repr

        return summary_repr(self)

    def to_dataframe(self):
        """Every series as a ``pandas.DataFrame`` indexed by t (needs the pandas extra)."""
        from wmr_sym.results import to_dataframe

        return to_dataframe(self)

    def plot(self, path: str | Path | None = None):
        """The standard panels (path, errors linear and log, V, torques, Lyapunov) as a
        matplotlib Figure; saved as PNG to ``path`` when given."""
        from wmr_sym.results import plot

        return plot(self, path)


_SERIES_FIELDS = frozenset(
    f for f in SimResult.__dataclass_fields__ if f not in ("t", "settings", "timing")
)


# --------------------------------------------------------------------------------------
# Integrators of the closed loop (cached on the loop)
# --------------------------------------------------------------------------------------
def _dae(loop: ClosedLoop, backend: str) -> dict:
    """The DAE dict of the integrator: SX (inlined, VM) or MX calling the compiled loop."""
    n_p = loop.n_p
    if backend == "compiled":
        crhs = loop.cache.get("rhs_compiled")
        if crhs is None:  # C, cached on disk by the serialized function (wmr_sym.compiled)
            from wmr_sym.compiled import compile_function

            crhs = loop.cache["rhs_compiled"] = compile_function(loop.rhs, derivatives=True)
        t, X, P = ca.MX.sym("t"), ca.MX.sym("x", 8), ca.MX.sym("p", n_p)
        return {"t": t, "x": X, "p": P, "ode": crhs(t, X, P)}
    t, X, P = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", n_p)
    return {"t": t, "x": X, "p": P, "ode": loop.rhs(t, X, P)}


def _integrator(loop: ClosedLoop, plugin: str, grid: np.ndarray, opts: dict, backend: str):
    key = (
        "sundials",
        plugin,
        backend,
        json.dumps(opts, sort_keys=True),
        grid.size,
        float(grid[-1]),
    )
    integ = loop.cache.get(key)
    if integ is None:
        integ = ca.integrator("closed_loop", plugin, _dae(loop, backend), 0.0, grid.tolist(), opts)
        loop.cache[key] = integ
    return integ


def _outputs_vm(loop: ClosedLoop, grid: np.ndarray, X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """[x; outputs] (rows: grid times) on the VM, one stacked map into one numpy array."""
    n = grid.size
    key = ("stacked_vm", n)
    entry = loop.cache.get(key)
    if entry is None:
        T, Xs, Pm = ca.MX.sym("t", 1, n), ca.MX.sym("x", 8, n), ca.MX.sym("p", loop.n_p)
        col = ca.vertcat(Xs, loop.stacked.map(n)(T, Xs, Pm))
        f = ca.Function(f"stacked_vm_{n}", [T, Xs, Pm], [col])
        entry = loop.cache[key] = (f, *f.buffer())
    _, buf, run = entry
    out = np.empty((n, 8 + loop.stacked.size1_out(0)))
    args = (np.ascontiguousarray(grid), np.ascontiguousarray(X), np.ascontiguousarray(P))
    with loop.lock:
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(out))
        run()
    return out


def _series(loop: ClosedLoop, cols: np.ndarray, grid: np.ndarray) -> dict[str, np.ndarray]:
    """SimResult's series from the stacked [x; outputs] rows (checked finite)."""
    X = cols[:, :8]
    out = {name: cols[:, 8 + sl.start : 8 + sl.stop] for name, sl in loop.slices.items()}
    for name in ("W", "Vz", "Wc", "constraint"):
        out[name] = out[name].ravel()
    bad = [k for k, v in out.items() if not np.all(np.isfinite(v))]
    if bad:  # the states were checked: only a derived series can be non-finite here
        j = int(np.argmax(~np.all(np.isfinite(out[bad[0]].reshape(grid.size, -1)), axis=1)))
        raise DivergenceError(
            f"diverged at t = {grid[j]:.4g} s: state = {_fmt(X[j, :5])} ({bad[0]} not finite)",
            float(grid[j]),
        )
    out.update(state=X[:, :5], q=X[:, 0:3], V=X[:, 3:5], q_r=X[:, 5:8])
    return out


# --------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------
_BASES: dict[tuple, Scenario] = {}  # built-in scenarios and files, parsed and validated once


def _base(scenario: str | Path) -> Scenario:
    """The validated scenario of a built-in name or file, cached (files by path and mtime)."""
    text = str(scenario)
    path = Path(text).expanduser()
    try:
        stamp = path.stat().st_mtime_ns if path.is_file() else None
    except OSError:
        stamp = None
    key = (text, stamp)
    sc = _BASES.get(key)
    if sc is None:
        sc = load_scenario(scenario)
        if sc.reference.get("kind") != "csv":  # a CSV reference may change on disk
            if len(_BASES) > 64:
                _BASES.clear()
            _BASES[key] = sc
    return sc


def prepare(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    validate: bool = True,
    origin: str = "override",
) -> Scenario:
    """The scenario a run would use: loaded, overridden, validated (each once).

    ``origin`` names where the overrides came from in error messages (``--set``).
    """
    if isinstance(scenario, Scenario):
        sc = scenario.validate() if validate else scenario
    else:
        sc = _base(scenario)
    extra = dict(overrides or {})
    if variant is not None and variant != sc.sim.get("variant"):  # (the same: validated)
        extra["sim.variant"] = variant
    if point is not None and point != sc.sim.get("point"):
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


def output_grid(t_final: float, dt: float) -> np.ndarray:
    """The output times: ``linspace(0, t_final, ceil(t_final / dt) + 1)`` (spacing <= dt)."""
    from wmr_sym.scenario import check_grid  # also when validation is off (dt = 0, ...)

    check_grid(t_final, dt, strict=False)
    n = max(1, int(math.ceil(t_final / dt - 1e-9)))
    return np.linspace(0.0, t_final, n + 1)


_GRIDS: dict[tuple[float, float], np.ndarray] = {}


def _grid(t_final: float, dt: float) -> np.ndarray:
    grid = _GRIDS.get((t_final, dt))
    if grid is None:
        if len(_GRIDS) > 64:
            _GRIDS.clear()
        grid = _GRIDS[(t_final, dt)] = output_grid(t_final, dt)
        grid.flags.writeable = False
    return grid


def _plugin(sim: Mapping[str, Any], backend: str) -> str:
    """The integrator that runs: ``auto`` is rodas4 when compiled, cvodes on the VM."""
    plugin = sim["integrator"]
    if plugin == "auto":
        return "rodas4" if backend == "compiled" else "cvodes"
    return plugin


def simulate(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    backend: str = "vm",
    *,
    validate: bool = True,
    accuracy: float = DEFAULT_ACCURACY,
    **overrides: Any,
) -> SimResult:
    """Integrate the closed loop of a scenario; returns a :class:`SimResult`.

    ``scenario`` is a built-in name (``'paper'``, ``'line'``, ``'figure8'``, ``'csv_path'``),
    a TOML path or a :class:`~wmr_sym.scenario.Scenario`. ``variant`` (``printed`` |
    ``kanayama`` | ``composite`` | ``nmpc``) and ``point`` (``com`` | ``axle``) override the
    scenario's. Other fields are overridden by name, e.g. ``simulate('paper', k_x=4,
    t_final=5)`` or ``simulate('paper', **{'plant.m_c': 2.6})``. ``backend``: ``'vm'``
    (CasADi's virtual machine) or ``'compiled'`` (C by the system compiler, cached; falls
    back to the VM with one warning if there is none).

    The integrator is ``sim.integrator`` (``integrator='rodas4'`` overrides it): ``auto``
    (the default) is ``rodas4`` when compiled and ``cvodes`` on the VM. The accuracy of
    ``cvodes``/``idas`` is ``sim.abstol``/``reltol``; that of ``rodas4`` is ``accuracy``
    (default 1e-6): the largest accepted estimate of the final-state error
    ``max |[x, y, phi, v, omega](t_final) - exact|``, estimated on every call by the same
    run with every step doubled (the run is redone with every step halved while the
    estimate is larger; the estimate is in ``settings['integrator']``).
    ``validate=False`` skips the checks (for deliberately non-physical experiments).

    ``variant='nmpc'`` runs the nonlinear MPC of :mod:`wmr_sym.nmpc` (settings in the
    scenario's ``[nmpc]``, torque bound ``sim.tau_max``; the plant integrated on the VM by
    step-doubling RK4 whatever ``backend``/``integrator``); its solve statistics (solves, failures, solve time median,
    p95, max in ms) are in ``settings['nmpc']``.

    Raises :class:`~wmr_sym.scenario.ScenarioError` before integrating when the scenario is
    invalid, and :class:`DivergenceError` when the loop diverges.
    """
    t_begin = time.perf_counter()
    if backend not in BACKENDS:
        raise ScenarioError(
            f"backend = {backend!r}: unknown backend; expected one of {', '.join(BACKENDS)}"
        )
    if isinstance(accuracy, bool) or not isinstance(accuracy, int | float) or not accuracy > 0:
        raise ScenarioError(f"accuracy = {accuracy!r}: must be a number > 0")
    sc = prepare(scenario, variant, point, overrides, validate)
    sim = sc.sim
    if sim["variant"] not in VARIANTS:
        raise ScenarioError(f"sim.variant = {sim['variant']!r}: unknown variant")
    if sim["point"] not in POINTS:
        raise ScenarioError(f"sim.point = {sim['point']!r}: unknown point")
    if sim["variant"] == "nmpc":  # a solver in the loop, not a law: wmr_sym.nmpc
        from wmr_sym.nmpc import simulate_nmpc

        return simulate_nmpc(sc, t_begin=t_begin)
    ref = make_reference(sc)
    loop = closed_loop(sim["variant"], sim["point"], ref, sc.robot, sc.plant_robot)
    grid = _grid(float(sim["t_final"]), float(sim["dt"]))
    X0, P = loop.pack(sc, ref)
    plugin = _plugin(sim, backend)
    t_setup = time.perf_counter()
    try:
        if plugin == "rodas4":
            run = _run_rodas4(loop, sc, grid, X0, P, backend, float(accuracy))
        else:
            run = _run_sundials(loop, sim, plugin, grid, X0, P, backend, sc)
    except (DivergenceError, RuntimeError):
        from wmr_sym.diagnose import check_start  # (imports this module)

        check_start(loop, X0, P, sc)  # a non-finite start names its setting, else re-raise
        raise
    fill, info, t_done, final = run
    settings = _settings(sc, loop, grid, plugin, backend, info)
    timing = {
        "prepare_s": t_setup - t_begin,
        "integrate_s": t_done - t_setup,
        "result_s": time.perf_counter() - t_done,
    }
    return SimResult.lazy(grid, fill, settings, timing, final)


def _run_sundials(loop, sim, plugin, grid, X0, P, backend, sc=None):
    opts = cvodes_options(sim["abstol"], sim["reltol"])
    integ = _integrator(loop, plugin, grid, opts, backend)
    try:
        xf = np.array(integ(x0=X0, p=P)["xf"])
    except RuntimeError as exc:
        _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P, sc)
    t_done = time.perf_counter()
    bound = float(sim["bound"])
    _check_divergence(grid, xf, bound)
    X = np.ascontiguousarray(xf.T)
    stats = integ.stats()
    info = {
        "abstol": opts["abstol"],
        "reltol": opts["reltol"],
        "max_num_steps": opts["max_num_steps"],
        "nsteps": int(stats.get("nsteps", -1)),
        "nfevals": int(stats.get("nfevals", -1)),
    }
    if backend == "compiled":
        from wmr_sym import rosenbrock as ros

        fn = ros.loop_functions(loop)[1]
        traj = ros.Trajectory.of_states(grid, X)

        def fill():
            return _series(loop, ros.grid_outputs(loop, traj, grid, P, fn), grid)
    else:

        def fill():
            return _series(loop, _outputs_vm(loop, grid, X, P), grid)

    return fill, info, t_done, X[-1]


def _run_rodas4(loop, sc, grid, X0, P, backend, accuracy):
    from wmr_sym import rosenbrock as ros

    if backend == "compiled":
        run, fn = ros.loop_functions(loop)
    else:  # the same functions on the VM (slow; for comparison)
        run, fn = ros.vm_functions(loop)
    t_final, bound = float(grid[-1]), float(sc.sim["bound"])
    H = ros.DEFAULT_STEP
    coarse = ros.integrate(loop, X0, P, ros.cached_schedule(t_final, H, -1), run)
    crossed: DivergenceError | None = None  # the previous level left the bound
    for level in range(MAX_REFINE + 1):  # each level halves every step of the one before
        traj = ros.integrate(loop, X0, P, ros.cached_schedule(t_final, H, level), run)
        try:
            _check_steps(loop, traj, grid, P, bound, fn)
        except DivergenceError as err:
            # A divergence of the loop leaves the bound at the same time at two small
            # steps; a blow-up of the fixed step (where the torque leaves saturation and
            # the Jacobian misses the stiff mode) does not survive them.
            if level == MAX_REFINE or (
                crossed is not None and _same_crossing(err, crossed, H, level, grid)
            ):
                raise
            crossed, coarse = err, traj
            continue
        crossed = None
        with np.errstate(invalid="ignore"):
            estimate = float(np.max(np.abs(traj.final[:5] - coarse.final[:5])))
        if estimate <= accuracy:
            break
        coarse = traj
    t_done = time.perf_counter()
    if not estimate <= accuracy:
        import warnings

        warnings.warn(
            f"rodas4: final-state error estimate {estimate:.2g} > accuracy {accuracy:g} "
            f"at the smallest step tried ({H / 2**level:g} s)",
            RuntimeWarning,
            stacklevel=3,
        )
    info = {
        "accuracy": accuracy,
        "error_estimate": estimate,
        "step": float(H / 2**level),
        "h0": ros.DEFAULT_H0 / 2**level,  # the start-up is refined with the step
        "growth": ros.DEFAULT_GROWTH,
        "landing": ros.DEFAULT_LANDING / 2**level,  # the last step of the landing (s)
        "nsteps": int(traj.steps.size),
        "refinements": level,
    }

    def fill():
        return _series(loop, ros.grid_outputs(loop, traj, grid, P, fn), grid)

    return fill, info, t_done, traj.final


def _same_crossing(a: DivergenceError, b: DivergenceError, H: float, level: int, grid) -> bool:
    """Whether runs at steps H / 2^level and twice that left the bound at the same time
    (see :func:`wmr_sym.rosenbrock.same_crossing`)."""
    from wmr_sym import rosenbrock as ros

    return bool(ros.same_crossing(a.t, b.t, H / 2**level, float(grid[1] - grid[0])))


def _check_steps(loop, traj, grid, P, bound, fn) -> None:
    """DivergenceError at the first output time past the bound (or non-finite)."""
    plant = traj.x1[:, :5]
    with np.errstate(invalid="ignore"):
        if np.abs(plant).max() <= bound and np.isfinite(traj.x1).all():  # (NaN: not <=)
            return
        ok = np.all(np.isfinite(traj.x1), axis=1) & np.all(np.abs(plant) <= bound, axis=1)
    from wmr_sym import rosenbrock as ros

    cols = ros.grid_outputs(loop, traj, grid, P, fn)
    _check_divergence(grid, cols[:, :8].T, bound)
    j = int(np.argmax(~ok))  # between output times: report the step's end
    t = float(traj.starts[j] + traj.steps[j])
    raise DivergenceError(f"diverged at t = {t:.4g} s: state = {_fmt(plant[j])}", t)


def _settings(sc, loop, grid, plugin, backend, info) -> dict[str, Any]:
    sim = sc.sim
    return {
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
        "gains_used": {"k": gains_used(sim["variant"], sc.k), "K": sc.K},
        "initial": dict(sc.initial),
        "t_final": float(sim["t_final"]),
        "dt": float(grid[1] - grid[0]),
        "n_points": int(grid.size),
        "tau_max": float(sim["tau_max"]),
        "bound": float(sim["bound"]),
        "integrator": {
            "plugin": plugin,
            **info,
            "backend": backend,
            "casadi": ca.__version__,
        },
        "law": law_name(sim["variant"]),
    }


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


def _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P, sc=None):
    """Turn an integrator failure into a DivergenceError naming the time and last state
    (an IntegratorError when the state was finite and inside the bound: not divergence)."""
    from wmr_sym.diagnose import integrator_failure

    t_fail = float(integ.stats().get("tcur", math.nan))
    flag = re.search(r'"((?:CV|IDA)_[A-Z_]+)"', str(exc))
    lines = [ln for ln in str(exc).splitlines() if ln.strip()]
    reason = flag.group(1) if flag else (lines[-1] if lines else type(exc).__name__)
    before = grid[grid < t_fail] if math.isfinite(t_fail) else grid[:1]
    state, t_state = X0[:5], 0.0
    if before.size >= 2:  # re-run to the last output time before the failure
        try:
            dae = _dae(loop, backend)
            short = ca.integrator("closed_loop_part", plugin, dae, 0.0, before.tolist(), opts)
            state, t_state = np.array(short(x0=X0, p=P)["xf"])[:5, -1], float(before[-1])
        except RuntimeError:
            state = None
    bound = float(sc.sim["bound"]) if sc is not None else math.inf
    raise integrator_failure(sc, plugin, reason, t_fail, state, t_state, bound) from None
