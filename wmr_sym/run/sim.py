"""Closed-loop simulation of the robot with the generated CasADi functions (no SymPy).

The closed loop itself (state, right-hand side, outputs, the parameter vector P) is
:mod:`wmr_sym.loop.closed_loop`, built once per structure. :func:`simulate` integrates it with

* ``rodas4`` (the default with ``backend="compiled"``): the L-stable Rosenbrock method of
  :mod:`wmr_sym.integrate.rosenbrock` compiled to C with the loop, fixed steps (a geometric
  start-up, then equal steps of at most 160 ms), its accuracy checked on every call by the
  same run with every step doubled: the final-state difference is the run's error
  estimate, and a run whose estimate exceeds ``accuracy`` (default 1e-6) is redone with
  every step halved;
* ``cvodes`` / ``idas`` (the default on the VM): SUNDIALS at ``sim.abstol``/``reltol``.

Every series of the result (states and derived outputs on the output grid) comes from
one stacked compiled function evaluated straight into a numpy array, on first access.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.closed_loop import ClosedLoop, closed_loop, cvodes_options
from wmr_sym.loop.controllers import Controller, SampledRun, controller, digital_runner
from wmr_sym.loop.errors import DivergenceError, ScenarioError, check_divergence, fmt_values
from wmr_sym.loop.reference import make_reference
from wmr_sym.loop.scenario import MAX_TOLERANCE, POINTS, VARIANTS, Scenario, load_scenario
from wmr_sym.model.checks import is_number
from wmr_sym.model.interrupt import interruptible
from wmr_sym.run.results import SimResult, state_series

BACKENDS = ("vm", "compiled")
DEFAULT_ACCURACY = 1e-6  # rodas4: largest accepted final-state error estimate
MAX_REFINE = 6  # rodas4: at most this many halvings of the step
__all__ = ["BACKENDS", "DivergenceError", "SimResult", "output_grid", "prepare", "simulate"]


# --------------------------------------------------------------------------------------
# Integrators of the closed loop (cached on the loop)
# --------------------------------------------------------------------------------------
def _dae(loop: ClosedLoop, backend: str) -> dict:
    """The DAE dict of the integrator: SX (inlined, VM) or MX calling the compiled loop."""
    n_p = loop.n_p
    if backend == "compiled":
        crhs = loop.cache.get("rhs_compiled")
        if crhs is None:  # C, cached on disk by the serialized function (integrate.compiled)
            from wmr_sym.integrate.compiled import compile_function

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
    # one pass over every output (the common case); which series only when one is not finite
    finite = bool(np.isfinite(cols[:, 8:]).all())
    bad = [] if finite else [k for k, v in out.items() if not np.all(np.isfinite(v))]
    if bad:  # the states were checked: only a derived series can be non-finite here
        j = int(np.argmax(~np.all(np.isfinite(out[bad[0]].reshape(grid.size, -1)), axis=1)))
        raise DivergenceError(
            f"diverged at t = {grid[j]:.4g} s: state = {fmt_values(X[j, :5])} ({bad[0]} not finite)",
            float(grid[j]),
        )
    out.update(state_series(X))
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

    from wmr_sym.loop.scenario import SECTIONS, resolve_name

    sections = {s: dict(getattr(sc, s)) for s in SECTIONS}
    for name, value in extra.items():
        section, fld = resolve_name(name)
        sections[section][fld] = value
    return replace(sc, **sections)


def output_grid(t_final: float, dt: float) -> np.ndarray:
    """The output times: ``linspace(0, t_final, ceil(t_final / dt) + 1)`` (spacing <= dt)."""
    from wmr_sym.loop.scenario import check_grid  # also when validation is off (dt = 0, ...)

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
    a TOML path or a :class:`~wmr_sym.loop.scenario.Scenario`. ``variant`` (``printed`` |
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

    The variant is looked up in the registry :mod:`wmr_sym.loop.controllers`.
    ``variant='nmpc'`` runs the nonlinear MPC of :mod:`wmr_sym.loop.controllers.nmpc` (settings in the
    scenario's ``[nmpc]``, torque bound ``sim.tau_max``; the plant integrated on the VM by
    step-doubling RK4 whatever ``backend``/``integrator``); its solve statistics (solves, failures, solve time median,
    p95, max in ms) are in ``settings['nmpc']``.

    Raises :class:`~wmr_sym.loop.scenario.ScenarioError` before integrating when the scenario is
    invalid, and :class:`DivergenceError` when the loop diverges.
    """
    t_begin = time.perf_counter()
    if backend not in BACKENDS:
        raise ScenarioError(
            f"backend = {backend!r}: unknown backend; expected one of {', '.join(BACKENDS)}"
        )
    if not isinstance(validate, bool):
        raise ScenarioError(f"validate = {validate!r}: must be True or False")
    if not is_number(accuracy) or not accuracy > 0:
        raise ScenarioError(f"accuracy = {accuracy!r}: must be a number > 0")
    if validate and accuracy > MAX_TOLERANCE:
        raise ScenarioError(
            f"accuracy = {accuracy!r}: must be at most {MAX_TOLERANCE:g} (looser gives "
            "centimetre errors; validate=False lets it through)"
        )
    sc = prepare(scenario, variant, point, overrides, validate)
    sim = sc.sim
    if sim["variant"] not in VARIANTS:
        raise ScenarioError(f"sim.variant = {sim['variant']!r}: unknown variant")
    if sim["point"] not in POINTS:
        raise ScenarioError(f"sim.point = {sim['point']!r}: unknown point")
    ctrl = controller(sim["variant"])  # the registry: simulate imports no controller
    ref = make_reference(sc)
    loop = closed_loop(ctrl.loop_variant, sim["point"], ref, sc.robot, sc.plant_robot)
    grid = _grid(float(sim["t_final"]), float(sim["dt"]))
    X0, P = loop.pack(sc, ref)
    if ctrl.run is not None:  # a controller that runs its own loop (a solver in it)
        return _sampled(ctrl.run(sc, loop, ref, grid, X0), sc, loop, grid, P, t_begin)
    if float(sim["sampling"]) > 0:  # the law as a digital controller (zero-order hold)
        run = digital_runner()(sc, loop, ref, grid, X0)
        return _sampled(run, sc, loop, grid, P, t_begin)
    plugin = _plugin(sim, backend)
    t_setup = time.perf_counter()
    try:
        if plugin == "rodas4":
            run = _run_rodas4(loop, sc, grid, X0, P, backend, float(accuracy))
        else:
            run = _run_sundials(loop, sim, plugin, grid, X0, P, backend, sc)
    except (DivergenceError, RuntimeError):
        from wmr_sym.integrate.diagnose import check_start

        check_start(loop, X0, P, sc)  # a non-finite start names its setting, else re-raise
        raise
    fill, info, t_done, final = run
    settings = _settings(sc, loop, grid, plugin, backend, info)
    timing = {
        "prepare_s": t_setup - t_begin,
        "integrate_s": t_done - t_setup,
        "result_s": time.perf_counter() - t_done,
    }
    fill, fill_states, reductions = fill if isinstance(fill, tuple) else (fill, None, None)
    return SimResult.lazy(grid, fill, settings, timing, final, fill_states, reductions)


def _sampled(
    run: SampledRun, sc: Scenario, loop: ClosedLoop, grid: np.ndarray, P: np.ndarray, t_begin: float
) -> SimResult:
    """The result of a controller that ran its own loop: its states and torques on the
    grid, the derived series from ``loop`` (on the VM), its settings over simulate's."""
    settings = _settings(sc, loop, grid, run.plugin, "vm", run.info)
    settings.update(run.settings)

    def fill() -> dict[str, np.ndarray]:
        out = _series(loop, _outputs_vm(loop, grid, run.X, P), grid)
        out["tau"] = run.U.copy()
        out["tau_cmd"] = (run.U if run.U_cmd is None else run.U_cmd).copy()
        return out

    timing = {
        "prepare_s": run.t_setup - t_begin,
        "integrate_s": run.t_done - run.t_setup,
        **run.timing,
    }
    return SimResult.lazy(grid, fill, settings, timing, run.X[-1])


def _run_sundials(loop, sim, plugin, grid, X0, P, backend, sc=None):
    opts = cvodes_options(sim["abstol"], sim["reltol"])
    integ = _integrator(loop, plugin, grid, opts, backend)
    try:
        with interruptible():  # CVODES would make of Ctrl-C an "rhs failed" and go on
            xf = np.array(integ(x0=X0, p=P)["xf"])
    except RuntimeError as exc:
        _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P, sc)
    t_done = time.perf_counter()
    bound = float(sim["bound"])
    check_divergence(grid, xf, bound)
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
        from wmr_sym.integrate import rosenbrock as ros

        run, fn = ros.loop_functions(loop)
        traj = ros.Trajectory.of_states(grid, X)

        def fill():
            return _series(loop, ros.grid_outputs(loop, traj, grid, P, fn, run), grid)
    else:

        def fill():
            return _series(loop, _outputs_vm(loop, grid, X, P), grid)

    return fill, info, t_done, X[-1]


def _run_rodas4(loop, sc, grid, X0, P, backend, accuracy):
    from wmr_sym.integrate import rosenbrock as ros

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
        return _series(loop, ros.grid_outputs(loop, traj, grid, P, fn, run), grid)

    def fill_states():  # the states alone: the dense output (C when compiled), no outputs
        return state_series(ros.grid_states(loop, traj, grid, run))

    def reductions():  # summary()'s sums and maxima of e and tau, without the series
        from wmr_sym.run.outcome import N_SUBWINDOWS, grid_subwindows

        sub = grid_subwindows(grid)
        return ros.grid_reductions(loop, traj, grid, P, run, sub, N_SUBWINDOWS)

    return (fill, fill_states, reductions), info, t_done, traj.final


def _same_crossing(a: DivergenceError, b: DivergenceError, H: float, level: int, grid) -> bool:
    """Whether runs at steps H / 2^level and twice that left the bound at the same time
    (see :func:`wmr_sym.integrate.rosenbrock.same_crossing`)."""
    from wmr_sym.integrate import rosenbrock as ros

    return bool(ros.same_crossing(a.t, b.t, H / 2**level, float(grid[1] - grid[0])))


def _check_steps(loop, traj, grid, P, bound, fn) -> None:
    """DivergenceError at the first output time past the bound (or non-finite)."""
    plant = traj.x1[:, :5]
    with np.errstate(invalid="ignore"):
        if np.abs(plant).max() <= bound and np.isfinite(traj.x1).all():  # (NaN: not <=)
            return
        ok = np.all(np.isfinite(traj.x1), axis=1) & np.all(np.abs(plant) <= bound, axis=1)
    from wmr_sym.integrate import rosenbrock as ros

    cols = ros.grid_outputs(loop, traj, grid, P, fn)
    check_divergence(grid, cols[:, :8].T, bound)
    j = int(np.argmax(~ok))  # between output times: report the step's end
    t = float(traj.starts[j] + traj.steps[j])
    raise DivergenceError(f"diverged at t = {t:.4g} s: state = {fmt_values(plant[j])}", t)


def _settings(sc, loop, grid, plugin, backend, info) -> dict[str, Any]:
    sim = sc.sim
    ctrl: Controller = loop.controller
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
        "gains_used": {"k": ctrl.gains_used(sc.k), "K": sc.K},
        "initial": dict(sc.initial),
        "t_final": float(sim["t_final"]),
        "dt": float(grid[1] - grid[0]),
        "n_points": int(grid.size),
        "tau_max": float(sim["tau_max"]),
        "wheel_speed_max": float(sim["wheel_speed_max"]),
        "mu": float(sim["mu"]),  # traction (wmr_sym.run.traction)
        "caster_behind": float(sim["caster_behind"]),
        "bound": float(sim["bound"]),
        "integrator": {
            "plugin": plugin,
            **info,
            "backend": backend,
            "casadi": ca.__version__,
        },
        "law": ctrl.law,
        # how --robot fitted the gains and limits to the robots (wmr_sym.loop.tuning)
        **({"tuning": dict(sc.tuning)} if sc.tuning else {}),
    }


def _raise_failure(integ, exc, loop, plugin, grid, opts, backend, X0, P, sc=None):
    """Turn an integrator failure into a DivergenceError naming the time and last state
    (an IntegratorError when the state was finite and inside the bound: not divergence)."""
    from wmr_sym.integrate.diagnose import integrator_failure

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
