"""The study runner: where each control law works (issue 12).

A study is data, a TOML file in ``wmr_sym/studies/`` read by :mod:`wmr_sym.studies.spec`
(``roa``, ``torque``, ``mismatch``). The sweep machinery
(:mod:`wmr_sym.run.sweep`) sweeps initial state, plant mismatch and gains per run; the variant,
the tracked point, the torque limit and the plant robot are per sweep, so a study runs one
sweep per (case, variant, point, tau_max) through one scheduler connection
(:func:`wmr_sym.run.sweep.run_plans`) and streams every finished chunk, with columns naming its
structure, into one Parquet file. :func:`~wmr_sym.studies.report.write_report` then reads that file back and draws
the figures and the Markdown summary (every number in it is computed from the table).

Outputs in ``DIR``: ``NAME.parquet`` (one row per run), ``run.json`` (what ran, wall time),
PNG figures, CSV tables, ``summary.md``. Units: m, rad (deg where named ``_deg``), s, N m.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym.integrate.compiled import cache_dir
from wmr_sym.model import checks
from wmr_sym.model.interrupt import interruptible
from wmr_sym.model.loader import PARAM_NAMES
from wmr_sym.run import outcome
from wmr_sym.run.outcome import OUTCOME_COLUMNS
from wmr_sym.run.sweep import METRIC_COLUMNS, SECTION_FIELDS, estimate, guard, plan, run_plans
from wmr_sym.studies.basins import settle_structure
from wmr_sym.studies.processes import script_hidden, sigint_ignored, spawn_executor
from wmr_sym.studies.report import write_report
from wmr_sym.studies.spec import Structure, Study, StudyRun, check_name, load_study

#: the sweep's columns every study table keeps (others differ between plant robots)
_INPUT_COLUMNS = (
    "run",
    *SECTION_FIELDS["initial"],
    *SECTION_FIELDS["gains"],
    *(f"mismatch_{k}" for k in PARAM_NAMES),
)
_FLAG_COLUMNS = ("converged", "diverged", "accurate")
_FLOAT_TAIL = ("error_estimate", "final_error_estimate", "step")


# --------------------------------------------------------------------------------------
# Running: one sweep per structure, streamed into one Parquet file
# --------------------------------------------------------------------------------------
def _f64(values: Any, n: int) -> np.ndarray:
    return np.full(n, np.nan) if values is None else np.asarray(values, dtype=float)


def study_columns(
    cols: dict[str, np.ndarray], st: Structure, sc: Any, study: Study
) -> dict[str, np.ndarray]:
    """The study table's columns of one chunk: the sweep's inputs and metrics (the same
    columns for every plant robot), the structure, the initial error in the reference's
    frame and the derived errors and outcome."""
    n = len(cols["run"])
    out: dict[str, Any] = {
        "study": np.full(n, study.name, dtype=object),
        "case": np.full(n, st.case, dtype=object),
        "variant": np.full(n, st.variant, dtype=object),
        "point": np.full(n, st.point, dtype=object),
        "plant": np.full(n, sc.plant_robot or sc.robot, dtype=object),
        "tau_max": np.full(n, st.tau_max),
        "wheel_speed_max": np.full(n, float(sc.sim.get("wheel_speed_max", 0.0))),
    }
    out["run"] = np.asarray(cols["run"], dtype=np.int64)
    for k in _INPUT_COLUMNS[1:]:
        out[k] = _f64(cols.get(k), n)
    ref = sc.reference  # the initial error of C_c, in the reference's frame at t = 0
    ph = math.radians(float(ref["phi0_deg"]))
    dx, dy = out["x0"] - float(ref["x0"]), out["y0"] - float(ref["y0"])
    out["e0_along"] = math.cos(ph) * dx + math.sin(ph) * dy
    out["e0_lateral"] = -math.sin(ph) * dx + math.cos(ph) * dy
    out["phi_err0_deg"] = np.degrees(
        np.angle(np.exp(1j * np.radians(ref["phi0_deg"] - out["phi0_deg"])))
    )
    out["phi_err0_deg"] = np.where(out["phi_err0_deg"] <= -180.0 + 1e-9, 180.0, out["phi_err0_deg"])
    for k in METRIC_COLUMNS + _FLOAT_TAIL:
        out[k] = _f64(cols.get(k), n)
    for k in _FLAG_COLUMNS:
        out[k] = np.asarray(cols.get(k, np.zeros(n, bool)), dtype=bool)
    out["error_final"] = np.hypot(out["e_x"], out["e_y"])
    out["error_rms"] = np.hypot(out["rms_e_x"], out["rms_e_y"])
    out["peak_tau"] = np.fmax(out["peak_tau_r"], out["peak_tau_l"])
    out["traction_ratio"] = _traction_ratio(cols, out, sc, n)
    cls = {"outcome": np.asarray(cols["outcome"], dtype=object)}
    cls.update({k: _f64(cols.get(k), n) for k in OUTCOME_COLUMNS})
    far = out["diverged"] | ~(out["error_final"] <= study.diverged_error)
    # the study's diverged_error marks the window's class; a row classed by its attractor
    # (wmr_sym.studies.basins.settle) is diverged only when it left sim.bound
    by_attractor = np.asarray(cols.get("by_attractor", np.zeros(n, bool)), dtype=bool)
    out.update(outcome.mark_diverged(cls, far & ~by_attractor))
    out["settling_s"] = _f64(cols.get("settling_s"), n)
    out["peak_wheel_speed"] = _f64(cols.get("peak_wheel_speed"), n)
    out["checked"] = np.asarray(cols.get("checked", np.zeros(n, bool)), dtype=bool)
    out["batch_outcome"] = np.asarray(cols.get("batch_outcome", out["outcome"]), dtype=object)
    # the window class at t_final, and the attractor's (wmr_sym.studies.basins)
    horizon = np.asarray(cols.get("horizon_outcome", out["outcome"]), dtype=object).copy()
    horizon[far] = "diverged"
    out["horizon_outcome"] = horizon
    out["determined_s"] = _f64(cols.get("determined_s"), n)
    out["period_s"] = _f64(cols.get("period_s"), n)
    out["attractor"] = np.asarray(cols.get("attractor", np.full(n, "")), dtype=object)
    out["rerun"] = np.asarray(cols.get("rerun", np.full(n, "")), dtype=object)
    # digital control (the NMPC, a law sampled with its period and delay): h s, delay periods
    for k in ("sampling_s", "delay_periods"):
        out[k] = np.nan_to_num(_f64(cols.get(k, np.zeros(n)), n))
    digital = (out["sampling_s"] > 0) | (out["variant"] == "nmpc")  # the NMPC: always sampled
    out["control"] = np.where(digital, "digital", "continuous").astype(object)
    for k in _CVODES_KEYS:
        v = cols.get(f"cvodes_{k}")
        if k == "outcome":
            out[f"cvodes_{k}"] = np.asarray(np.full(n, "") if v is None else v, dtype=object)
        else:
            out[f"cvodes_{k}"] = _f64(v, n)
    return out


def _traction_ratio(cols: dict, out: dict, sc: Any, n: int) -> np.ndarray:
    """Each row's largest |tau| / r / (mu N) on its plant, from its (re-run) peak torques
    (:func:`wmr_sym.run.traction.traction_ratios`)."""
    from wmr_sym.run.traction import traction_ratios

    base = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    plant = {k: _f64(cols.get(f"plant_{k}", np.full(n, v)), n) for k, v in base.items()}
    peak = np.column_stack([out["peak_tau_r"], out["peak_tau_l"]])
    return traction_ratios(plant, peak, float(sc.sim["mu"]), float(sc.sim["caster_behind"]))


def rerun_kwargs(cols: dict[str, np.ndarray], i: int, st: Structure) -> dict[str, Any]:
    """The keyword arguments of :func:`wmr_sym.simulate` that reproduce row ``i`` of a
    sweep chunk (:func:`case_kwargs` of its case: the spec's overrides, the initial state,
    the gains and the plant's parameters that the row draws)."""
    over = dict(st.spec.overrides)
    over.update({f"initial.{k}": float(cols[k][i]) for k in SECTION_FIELDS["initial"]})
    over.update({f"gains.{k}": float(cols[k][i]) for k in SECTION_FIELDS["gains"]})
    mismatch = {f.name for f in st.spec.fields if f.section == "mismatch"}
    over.update({f"plant.{k}": float(cols[f"plant_{k}"][i]) for k in sorted(mismatch)})
    case = {"scenario": st.spec.base, "variant": st.variant, "point": st.point,
            "tau_max": st.tau_max, "overrides": over,
            "robot": getattr(st.spec, "robot", None),
            "plant_robot": getattr(st.spec, "plant_robot", None)}  # fmt: skip
    return case_kwargs(case)


def case_kwargs(case: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`wmr_sym.simulate` (a row's ``rerun``, as JSON) of a
    :func:`simulate_case` case: ``scenario``, ``variant``, ``point``, ``tau_max``,
    ``wheel_speed_max`` when the case sets it, every override, and ``robot`` /
    ``plant_robot`` when set (:func:`rerun` runs it; :func:`_case_of` is its inverse)."""
    kw: dict[str, Any] = {"scenario": str(case["scenario"]), "variant": case["variant"],
                          "point": case["point"], "tau_max": float(case["tau_max"])}  # fmt: skip
    if "wheel_speed_max" in case:
        kw["wheel_speed_max"] = float(case["wheel_speed_max"])
    kw.update({k: v for k, v in dict(case.get("overrides", {})).items() if k != "tau_max"})
    kw.update({k: str(case[k]) for k in ("robot", "plant_robot") if case.get(k) is not None})
    return kw


def rerun(row_json: str, **extra: Any):
    """:func:`wmr_sym.simulate` of a study row's ``rerun`` column (JSON); ``extra``
    overrides (e.g. ``abstol=1e-10``). Returns the SimResult."""
    from wmr_sym.run.sim import simulate

    kw = dict(json.loads(row_json)) | extra
    case = {"scenario": kw.pop("scenario"), "robot": kw.pop("robot", None),
            "plant_robot": kw.pop("plant_robot", None)}  # fmt: skip
    return simulate(case_scenario(case), kw.pop("variant"), kw.pop("point"), **kw)


def _case_of(kw: dict[str, Any], band: float, tol: float, **extra: Any) -> dict[str, Any]:
    """A :func:`simulate_case` case from rerun keyword arguments."""
    over = {k: v for k, v in kw.items() if k not in _CASE_KEYS} | extra
    return {"scenario": kw["scenario"], "variant": kw["variant"], "point": kw["point"],
            "tau_max": kw["tau_max"], "overrides": over, "time_law": False,
            "robot": kw.get("robot"), "plant_robot": kw.get("plant_robot"),
            "band": band, "tol": tol}  # fmt: skip


_CASE_KEYS = ("scenario", "variant", "point", "tau_max", "robot", "plant_robot")
_ROW_KEYS = (*METRIC_COLUMNS, "settling_s", "peak_wheel_speed", "outcome", *OUTCOME_COLUMNS)
DENSE = 10  # simulate_case samples its run this many times finer than the output grid
HEAD_S = 0.1  # s: and its first HEAD_S at 1e4 points (the start-up transient's peaks)
CVODES_SHARE = 0.02  # the share of rows re-run by CVODES at CVODES_TOL (at least one)
CVODES_TOL = 1e-10


def confirm_runs(
    cols: dict[str, np.ndarray],
    st: Structure,
    sc: Any,
    study: Study,
    seed: int = 0,
    pool: CasePool | None = None,
) -> dict[str, np.ndarray]:
    """The batch's runs, each with its ``rerun`` JSON, and two second opinions from
    :func:`wmr_sym.simulate` (CVODES, adaptive step):

    - every run the batch flags diverged or over its error tolerance is run again and its
      metrics replaced (``checked`` = True; ``batch_outcome`` keeps what the batch said):
      the runs where the batch's fixed steps had to be refined most; sampled finer than
      the output grid only when a wheel's peak torque is not pinned at the limit
      (:func:`simulate_case`'s ``dense = "auto"``);
    - a random share ``CVODES_SHARE`` of the others (at least one per chunk, seeded by
      ``seed``) is run again at abstol = reltol = ``CVODES_TOL`` and its metrics kept
      beside the batch's, as ``cvodes_*`` columns (NaN elsewhere), for the summary's
      largest disagreements.

    Both kinds run through ``pool`` (a :class:`CasePool`: the study's worker processes,
    as many as the batch's threads; None: here, one after the other); the rows are the
    same either way.
    """
    n = len(cols["run"])
    out = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in cols.items()}
    out["batch_outcome"] = np.asarray(cols["outcome"], dtype=object).copy()
    out["checked"] = np.zeros(n, bool)
    band = st.settle_band  # the batch rows' own
    kws = [rerun_kwargs(cols, i, st) for i in range(n)]
    out["rerun"] = np.array([json.dumps(k, sort_keys=True) for k in kws], dtype=object)
    redo = np.flatnonzero(np.asarray(cols["diverged"], bool) | ~np.asarray(cols["accurate"], bool))
    rest = np.setdiff1d(np.arange(n), redo)
    pick = np.zeros(0, dtype=int)
    if rest.size:
        rng = np.random.default_rng([seed, int(np.asarray(cols["run"])[0])])
        size = max(1, round(CVODES_SHARE * rest.size))
        pick = np.sort(rng.choice(rest, size=size, replace=False))
    tight = {"abstol": CVODES_TOL, "reltol": CVODES_TOL, "integrator": "cvodes"}
    cases = [_case_of(kws[i], band, study.tol) | {"dense": "auto"} for i in redo]
    cases += [_case_of(kws[i], band, study.tol, **tight) for i in pick]
    rows = (pool or CasePool(1)).map(cases)  # one call: the workers share both kinds
    for i, row in zip(redo, rows[: redo.size], strict=True):
        for k in _ROW_KEYS:
            if k in row:
                out[k][i] = row[k]
        out["diverged"][i] = row["diverged"]
        # the re-run's own estimate, not the discarded batch run's
        out["error_estimate"][i] = row["error_estimate"]
        out["final_error_estimate"][i] = row["final_error_estimate"]
        out["accurate"][i] = not row["diverged"] and bool(row["error_estimate"] <= study.tol)
        out["checked"][i] = True
    for k in _CVODES_KEYS:
        out[f"cvodes_{k}"] = np.full(n, np.nan) if k != "outcome" else np.full(n, "", object)
    for i, row in zip(pick, rows[redo.size :], strict=True):
        for k in _CVODES_KEYS:
            out[f"cvodes_{k}"][i] = row[k] if not row["diverged"] or k == "outcome" else np.nan
    return out


class CasePool:
    """:func:`simulate_case` of many cases in ``workers`` processes (spawned on first use,
    kept until :meth:`close`, so each builds a structure's loop once per study); with
    ``workers`` <= 1, or one case, here. Results in the order of the cases."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._ex: Any = None

    def map(self, cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
        if self.workers <= 1 or len(cases) <= 1:
            return [simulate_case(c) for c in cases]
        if self._ex is None:
            self._ex = spawn_executor(self.workers)
        chunk = max(1, len(cases) // (4 * self.workers))  # few round trips, even shares
        with script_hidden(), sigint_ignored():  # the workers start in map's submissions
            results = self._ex.map(simulate_case, cases, chunksize=chunk)
        return list(results)

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown()
            self._ex = None

    def __enter__(self) -> CasePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: the metrics a CVODES re-run records beside the batch's (cvodes_*)
_CVODES_KEYS = ("e_x", "e_y", "rms_e_x", "rms_e_y", "rms_e_phi", "peak_tau_r", "peak_tau_l",
                "settling_s", "peak_wheel_speed", "outcome")  # fmt: skip


def _arrow(cols: dict[str, np.ndarray]):
    import pyarrow as pa

    return pa.table(
        {
            k: pa.array(list(v), pa.string()) if v.dtype == object else pa.array(v)
            for k, v in cols.items()
        }
    )


def run_study(
    name: str,
    out: str | Path,
    small: bool = False,
    scheduler: str | None = None,
    progress: bool = True,
    yes: bool = False,
    quiet: bool = False,
    robot: str | None = None,
    plant_robot: str | None = None,
) -> StudyRun:
    """Run the built-in study ``name`` into folder ``out`` and write its report.

    ``scheduler``: None runs on this machine's cores (compiled batch), ``"local"`` a
    two-worker Dask LocalCluster, else a Dask scheduler address. ``progress``: a tqdm bar
    on stderr. The work is estimated first (runs x steps, seconds; printed on stderr unless
    ``quiet``) and refused above 1e7 runs or an hour unless ``yes``
    (:func:`wmr_sym.run.sweep.guard`). ``robot`` / ``plant_robot``: run every case on
    that robot / plant (as ``simulate --robot``; a built-in name or a derived folder).
    A car-like (1,1) robot runs the car's version of the study
    (:func:`wmr_sym.studies.car_study.run_car_study`; ``torque`` is refused in one line).
    """
    import pyarrow.parquet as pq

    from wmr_sym.loop.car import runs_car_loop

    if runs_car_loop(robot):  # a car-like robot: its own loop (wmr_sym.studies.car_study)
        from wmr_sym.studies.car_study import run_car_study

        check_name(name)
        return run_car_study(name, out, small, robot, scheduler, plant_robot, quiet)
    t0 = time.perf_counter()
    study = load_study(name, small)
    if robot is not None or plant_robot is not None:
        study = study.on_robots(robot, plant_robot)
    out_dir = checks.writable_folder(out, "--out")
    checks.scheduler_address(scheduler)
    cache_dir()  # the compiled-library cache: checked before any work too
    table_path = out_dir / f"{name}.parquet"
    with checks.exclusive(table_path, "--out", "another study"):  # one study per folder
        plans = [plan(st.spec) for st in study.structures]
        work = estimate(plans)
        guard(work, yes, f"study {name}")
        if not quiet:
            print(work.line(f"study {name}"), file=sys.stderr)
        tmp = table_path.with_name(table_path.name + ".tmp")
        pool = CasePool(_cores())  # the CVODES re-runs: as many processes as batch threads
        writer = None
        n_runs = 0

        def sink(i: int, lo: int, table) -> None:
            nonlocal writer, n_runs
            cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
            st, sc = study.structures[i], plans[i].scenario
            cols = confirm_runs(cols, st, sc, study, seed=i, pool=pool)
            if study.get("basins", False):  # by attractor, not by the final window
                cols = settle_structure(cols, st, sc, study.tol)
            t = _arrow(study_columns(cols, st, sc, study))
            if writer is None:
                writer = pq.ParquetWriter(str(tmp), t.schema, compression="zstd")
            writer.write_table(t.cast(writer.schema))
            n_runs += t.num_rows

        try:
            with pool:  # closed before the NMPC rows, whose solve times want idle cores
                run_plans(plans, scheduler, sink, progress=progress, desc=f"study {name}")
            extra, nmpc_info = _extra_rows(study)  # runs the batch cannot do (NMPC)
            if extra is not None:
                t = _arrow(extra)
                if writer is None:
                    writer = pq.ParquetWriter(str(tmp), t.schema, compression="zstd")
                writer.write_table(t.select(writer.schema.names).cast(writer.schema))
                n_runs += t.num_rows
        finally:
            if writer is not None:
                writer.close()
        os.replace(tmp, table_path)
        runs_s = time.perf_counter() - t0
        laws_s = 0.0
        if study.get("laws_table", False):
            t1 = time.perf_counter()
            _, nmpc_info = write_laws_table(study, out_dir)
            laws_s = time.perf_counter() - t1
        info = {
            "study": name,
            "small": small,
            "scheduler": scheduler or "local batch",
            "cores": _cores(),
            "n_runs": n_runs,
            "n_sweeps": len(plans),
            "runs_s": runs_s,
            "laws_s": laws_s,
            "tol": study.tol,
            "diverged_error": study.diverged_error,
            "limits": limits(study),
            "nmpc": nmpc_info,
        }
        checks.write_text(out_dir / "run.json", json.dumps(info, indent=2) + "\n")
        summary, figures = write_report(out_dir, t_start=t0)
        return StudyRun(
            out_dir, table_path, summary, figures, n_runs, runs_s, time.perf_counter() - t0
        )


def _cores() -> int:
    from wmr_sym.run.batch import n_cores

    return n_cores()


# --------------------------------------------------------------------------------------
# Single simulations (laws x criteria, NMPC): SimResult -> one row
# --------------------------------------------------------------------------------------
def _law_call_s(variant: str, sc: Any) -> float:
    """Median wall time (s) of one call of the generated control law (CasADi VM)."""
    from wmr_sym.loop.controllers import controller
    from wmr_sym.model.loader import load

    law = controller(variant)
    f = load(law.law, robot=sc.robot)  # the controller's robot: sc.p is its parameters
    args = {
        "q": [0.0, 0.0, 0.0],
        "V": [0.0, 0.0],
        "q_r": [2.0, 2.0, 0.785],
        "V_r": [1.0, 0.3],
        "Vdot_r": [0.0, 0.0],
        "k": law.gains_used(sc.k),
        "K": list(sc.K),
        "p": list(sc.p),
        "a": 0.0,
    }
    import casadi as ca

    dm = [ca.DM(args[n]) for n in f.name_in()]  # positional DMs: the call, not the conversion
    times = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(400):
            f.call(dm)
        times.append((time.perf_counter() - t) / 400)
    return float(np.median(times))


def _solve_median_s(settings: dict[str, Any]) -> float:
    """The NMPC's median solve time (s): ``res.settings["nmpc"]["solve_ms"]["median"]`` (ms);
    NaN when the result holds none."""
    try:
        return float(settings["nmpc"]["solve_ms"]["median"]) / 1e3
    except (KeyError, TypeError, ValueError):
        return math.nan


def simulate_case(case: dict[str, Any]) -> dict[str, Any]:
    """One :func:`wmr_sym.simulate` run (``scenario``, ``variant``, ``point``, ``tau_max``,
    ``wheel_speed_max`` (default 0: none), ``band``, ``tol``, ``overrides``): its metrics
    under the batch's column names, its outcome (:func:`wmr_sym.run.outcome.classify_trajectory`
    at ``tol`` on the output grid), its settling time (s), its peak wheel speed max |omega_R|,
    |omega_L| (rad/s), its compute per control step (s), and for the NMPC its solve times
    against its sampling period (``solve_ms_*``, ``period_ms``, ``missed``, ``solves``).

    The run is sampled ``DENSE`` times finer than its output grid, its first ``HEAD_S`` again
    at 1e4 points (not the NMPC's): the peak torque and the settling time are the continuous
    solution's (a peak of the start-up, within a millisecond, is missed by a 1 ms grid:
    241.0 against 243.96 N m on one gains row), the RMS error is the output grid's as in the
    batch. Under a wheel speed limit the peak at the kinks of the motors' line is solved
    for (:func:`kink_peak`). ``dense = "auto"``: first on the output grid alone, and finer
    only when a wheel's peak torque there is below ``tau_max`` (pinned at the limit on
    both wheels, the peak is exact: the applied torque never exceeds the limit; the
    settling time then comes from the output grid, interpolated: on the 665 rows `roa
    --small` redid this way without a wheel limit it differed from the dense run's by at
    most 1.5e-4, relative). A CVODES run carries its own error estimate
    (:func:`_own_estimate`), a sampled one (the NMPC, a digital law) its plant
    integrator's. Runs in a worker process for the NMPC."""
    kw = {
        "tau_max": float(case["tau_max"]),
        "wheel_speed_max": float(case.get("wheel_speed_max", 0.0)),
    }
    kw.update(case.get("overrides", {}))
    t0 = time.perf_counter()
    scenario = case_scenario(case)
    tol = float(case.get("tol", 1e-3))
    dense = case.get("dense", True)
    sampled = case["variant"] == "nmpc" or float(kw.get("sampling", 0.0)) > 0  # zero-order hold
    fine = 1 if sampled or dense == "auto" else DENSE
    try:
        res, e, peak = _sampled(scenario, case, kw, fine)
        if dense == "auto" and not _pinned(peak, kw["tau_max"]):
            fine = DENSE
            res, e, peak = _sampled(scenario, case, kw, fine)
        grid = slice(None, None, fine)  # the output grid: RMS error and outcome
        fe, rms = e[-1], np.sqrt(np.mean(e[grid] ** 2, axis=0))
        xf = np.asarray(res.state[-1], dtype=float)
        peak_wheel = float(np.max(np.abs(res.wheel_speeds)))
        diverged = False
        band = float(case.get("band", outcome.SETTLE_BAND))
        settle = outcome.settling_time(res.t, np.hypot(e[:, 0], e[:, 1]), band)
        cls = outcome.classify_trajectory(res.t[grid], e[grid], tol)
        settings = res.settings
        if case["variant"] == "nmpc" or float(kw.get("sampling", 0.0)) > 0:
            # a sampled loop (zero-order hold): its plant integrator's own estimate
            est = final_est = float(settings["integrator"].get("error_estimate", math.nan))
        else:
            est, final_est = _own_estimate(scenario, case, kw, fine, res)
    except Exception as exc:  # a diverged run (DivergenceError) or a failed solve
        fe = rms = np.full(3, np.nan)
        xf = np.full(5, np.nan)
        peak = np.full(2, np.nan)
        peak_wheel = math.nan
        diverged, settle, settings = True, math.nan, {"error": str(exc)}
        est = final_est = math.inf
        cls = {"outcome": "diverged"} | {k: math.nan for k in OUTCOME_COLUMNS}
    wall = time.perf_counter() - t0
    if case["variant"] == "nmpc":
        per_step = _solve_median_s(settings)
    elif not case.get("time_law", True):
        per_step = math.nan
    else:
        from wmr_sym.run.sim import prepare

        per_step = _law_call_s(case["variant"], prepare(scenario))
    return {
        "variant": case["variant"],
        "point": case["point"],
        "tau_max": kw["tau_max"],
        "wheel_speed_max": kw["wheel_speed_max"],
        "scenario": str(case["scenario"]),
        **{f"{k}_f": xf[i] for i, k in enumerate(("x", "y", "phi", "v", "omega"))},
        "e_x": fe[0],
        "e_y": fe[1],
        "e_phi": fe[2],
        "rms_e_x": rms[0],
        "rms_e_y": rms[1],
        "rms_e_phi": rms[2],
        "peak_tau_r": peak[0],
        "peak_tau_l": peak[1],
        "diverged": diverged,
        **cls,
        "settling_s": settle,
        "peak_wheel_speed": peak_wheel,
        "error_estimate": est,
        "final_error_estimate": final_est,
        "step_compute_s": per_step,
        **_sampling(settings),
        "wall_s": wall,
        **_solve_times(settings),
    }


#: a CVODES run's own error estimate (:func:`_own_estimate`) compares it with the same run
#: at tolerances this many times looser
LOOSE = 100.0


def _own_estimate(
    scenario: Any, case: dict[str, Any], kw: dict[str, Any], fine: int, res: Any
) -> tuple[float, float]:
    """(trajectory, final) error estimate of a CVODES run ``res``, its own (not the batch
    run it replaces): the largest |x - x_loose| / max(1, |x|) over [x, y, phi, v, omega] at
    every sample, x_loose the same run at ``LOOSE`` times looser abstol and reltol
    (CVODES's error grows with its tolerances, so the difference is about the looser
    run's error, ``LOOSE`` times the kept run's: an upper estimate, as the batch's step
    doubling is for its finer run); final: max |x_f - x_f,loose|."""
    from wmr_sym.run.sim import prepare, simulate

    sc = prepare(scenario, case["variant"], case["point"], dict(kw))
    loose = dict(kw, integrator="cvodes")
    loose["abstol"] = min(1e-3, float(sc.sim["abstol"]) * LOOSE)
    loose["reltol"] = min(1e-3, float(sc.sim["reltol"]) * LOOSE)
    if fine > 1:
        loose["dt"] = float(res.t[1] - res.t[0])
    try:
        other = simulate(scenario, variant=case["variant"], point=case["point"], **loose)
    except Exception:  # the looser run failed: no estimate to trust
        return math.inf, math.inf
    a, b = np.asarray(res.state), np.asarray(other.state)
    if a.shape != b.shape:
        return math.inf, math.inf
    d = np.abs(a - b)
    d[:, 2] = np.abs(np.angle(np.exp(1j * (a[:, 2] - b[:, 2]))))  # the same heading mod 2 pi
    traj = float(np.max(d / np.fmax(1.0, np.abs(a))))
    return traj, float(np.max(d[-1]))


def _pinned(peak: np.ndarray, tau_max: float) -> bool:
    """True when both wheels' peak torque is at the torque limit: the peak is then exact
    on the output grid (the applied torque, the command clipped to the motors' line and
    to +-tau_max, never exceeds it)."""
    return bool(tau_max > 0 and np.all(peak >= tau_max))


def _sampled(scenario: Any, case: dict[str, Any], kw: dict[str, Any], fine: int):
    """(SimResult, e with phi~ wrapped, peak |tau| per wheel) of a case's run sampled
    ``fine`` times finer than its output grid; fine > 1: its first ``HEAD_S`` at 1e4
    samples too, for the peak torque of the start-up."""
    from wmr_sym.run.sim import prepare, simulate

    run = dict(kw)
    if fine > 1:
        run["dt"] = (
            float(prepare(scenario, case["variant"], case["point"], dict(kw)).sim["dt"]) / fine
        )
    res = simulate(scenario, variant=case["variant"], point=case["point"], **run)
    e = res.e.copy()
    e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
    peak = np.max(np.abs(res.tau), axis=0)
    if fine > 1:  # the start-up transient (peaks within a millisecond): 1e4 samples
        head = dict(kw, t_final=min(HEAD_S, float(res.t[-1])))
        head["dt"] = head["t_final"] / 1e4
        early = simulate(scenario, variant=case["variant"], point=case["point"], **head)
        peak = np.fmax(peak, np.max(np.abs(early.tau), axis=0))
    limited = kw.get("wheel_speed_max") and case["variant"] != "nmpc" and not kw.get("sampling")
    if limited and not _pinned(peak, float(kw["tau_max"])):  # (no kink raises a peak at tau_max)
        peak = np.fmax(peak, kink_peak(scenario, case["variant"], case["point"], run, res))
    return res, e, peak


def kink_peak(scenario: Any, variant: str, point: str, kw: dict[str, Any], res: Any) -> np.ndarray:
    """The applied torque's peak |tau| per wheel at the kinks of the motors' envelope
    (:meth:`~wmr_sym.loop.closed_loop.ClosedLoop.kinks`) between the samples of ``res``,
    a CVODES run of ``simulate(scenario, variant, point, **kw)``: each sign change of a
    kink function between two samples that may raise the peak (:func:`wmr_sym.run.batch.kinks_to_solve`) is
    solved for by :func:`wmr_sym.run.batch.illinois`, every point integrated by CVODES (the run's tolerances) from
    the sample before it, and |tau| taken at each.
    Where the command crosses the falling line, the applied torque peaks at the crossing,
    between samples. Zeros when there is no kink."""
    import casadi as ca

    from wmr_sym.loop.closed_loop import cvodes_options, scenario_loop
    from wmr_sym.run.batch import illinois, kinks_to_solve
    from wmr_sym.run.sim import prepare

    sc = prepare(scenario, variant, point, dict(kw))
    loop, ref = scenario_loop(sc)
    _, P = loop.pack(sc, ref)
    X = np.column_stack([res.q, res.V, res.q_r])
    loop.kinks(0.0, X[0], P)  # built once per loop; then mapped over the samples
    K = np.array(loop.cache["kinks"].map(X.shape[0])(res.t[None, :], X.T, P))
    i_change = np.flatnonzero(np.any(K[:, :-1] * K[:, 1:] < 0, axis=0))
    peak = np.zeros(2)
    if i_change.size == 0:
        return peak
    key = ("kink_flow", float(sc.sim["abstol"]), float(sc.sim["reltol"]))
    flow = loop.cache.get(key)
    if flow is None:  # x(t_a + s h), s in [0, 1], from x(t_a): t_a and h are parameters
        x, s = ca.SX.sym("x", X.shape[1]), ca.SX.sym("s")
        p, ta, h = ca.SX.sym("p", loop.n_p), ca.SX.sym("ta"), ca.SX.sym("h")
        ode = h * loop.rhs(ta + s * h, x, p)
        dae = {"x": x, "p": ca.vertcat(p, ta, h), "t": s, "ode": ode}
        opts = cvodes_options(sc.sim["abstol"], sc.sim["reltol"])
        flow = loop.cache[key] = ca.integrator("kink_flow", "cvodes", dae, 0.0, 1.0, opts)

    def at(i: int, c: float) -> tuple[np.ndarray, np.ndarray]:  # (|tau|, kinks) at t_i + c h
        ta, h = float(res.t[i]), float(res.t[i + 1] - res.t[i])
        with interruptible():  # CVODES would make of Ctrl-C an "rhs failed"
            xm = flow(x0=X[i], p=np.concatenate([P, [ta, c * h]]))["xf"]
        tau = loop.outputs(t=ta + c * h, x=xm, p=P)["tau"]
        return np.abs(np.array(tau).ravel()), np.array(loop.kinks(ta + c * h, xm, P)).ravel()

    tau = np.abs(res.tau)
    sampled = np.max(tau, axis=0)  # the peak the kinks may raise
    for i in np.unique(i_change):
        for m in kinks_to_solve(K[:, i], K[:, i + 1], tau[i], tau[i + 1], np.fmax(sampled, peak)):
            peak = np.fmax(peak, illinois(lambda c, i=i: at(i, c), m, K[m, i], K[m, i + 1]))
    return peak


def _sampling(settings: dict[str, Any]) -> dict[str, float]:
    """A run's sampling period (s; 0: a continuous law) and computational delay (periods):
    the NMPC's ``nmpc`` settings or a digital law's ``digital`` ones (NaN: a failed run)."""
    if not isinstance(settings, dict) or "error" in settings:
        return {"sampling_s": math.nan, "delay_periods": math.nan}
    sec = settings.get("nmpc") or settings.get("digital") or {}
    return {
        "sampling_s": float(sec.get("sampling", 0.0)),
        "delay_periods": float(sec.get("delay", 0.0)) if sec else 0.0,
    }


def _solve_times(settings: dict[str, Any]) -> dict[str, float]:
    """An NMPC run's solve times against its sampling period: median, p95, max (ms), the
    period (ms), the solves and how many took longer than the period (NaN: not an NMPC)."""
    n = settings.get("nmpc", {}) if isinstance(settings, dict) else {}
    ms = n.get("solve_ms", {})
    return {
        "solve_ms_median": float(ms.get("median", math.nan)),
        "solve_ms_p95": float(ms.get("p95", math.nan)),
        "solve_ms_max": float(ms.get("max", math.nan)),
        "period_ms": float(n.get("period_ms", math.nan)),
        "solves": float(n.get("solves", math.nan)),
        "missed": float(n.get("missed", math.nan)),
    }


def case_scenario(case: dict[str, Any]):
    """A case's scenario: its name or file, on the case's ``robot``/``plant_robot`` if set."""
    from wmr_sym.run.sim import prepare

    robot, plant = case.get("robot"), case.get("plant_robot")
    if robot is None and plant is None:
        return case["scenario"]
    return prepare(case["scenario"]).with_robots(robot, plant)


def simulate_cases(
    cases: list[dict[str, Any]], processes: bool = False, workers: int = 2
) -> list[dict[str, Any]]:
    """:func:`simulate_case` of every case: here, or in worker processes (``workers`` at a
    time, at most the cores; 1: one after the other in one fresh process)."""
    if not cases:
        return []
    if not processes or (len(cases) <= 1 and workers > 1):
        return [simulate_case(c) for c in cases]
    with spawn_executor(max(1, min(int(workers), _cores()))) as ex:
        with script_hidden(), sigint_ignored():  # the workers start in map's submissions
            results = ex.map(simulate_case, cases)
        return list(results)


def limits(study: Study) -> dict[str, float]:
    """The limits every law of the laws table, and every NMPC row, runs under: ``tau_max``
    (the study's ``limit``, N m) and ``wheel_speed_max`` (its ``wheel_limit``, rad/s)."""
    return {
        "tau_max": float(study.get("limit", 20.0)),
        "wheel_speed_max": float(study.get("wheel_limit", 0.0)),
    }


#: the studies' NMPC rows (and the laws run as digital controllers beside them) apply each
#: command one period after the state it was computed from (``nmpc.delay``, ``sim.delay``)
NMPC_DELAY = 1


def _nmpc_cases(
    study: Study, scenarios: list[str], overrides: list[dict[str, float]] | None = None
) -> list[dict[str, Any]]:
    """The NMPC runs of a study (one per scenario and tracked point) under its
    :func:`limits`; ``overrides``: per scenario, more fields (a drawn plant)."""
    extra = overrides or [{} for _ in scenarios]
    return [
        {"scenario": s, "variant": "nmpc", "point": p, "tol": study.tol, **limits(study)}
        | {"overrides": {**o, "nmpc.delay": float(NMPC_DELAY)}}
        | ({} if study.robot is None else {"robot": study.robot})
        | ({} if study.plant_robot is None else {"plant_robot": study.plant_robot})
        for s, o in zip(scenarios, extra, strict=True)
        for p in study.get("points", ["com", "axle"])
    ]


def digital_cases(cases: list[dict[str, Any]], variants: list[str]) -> list[dict[str, Any]]:
    """Each of ``cases`` (NMPC or law runs) again per law of ``variants`` as a digital
    controller: the NMPC's sampling period (the paper scenario's ``nmpc.sampling``) and
    one-period delay (``sim.sampling``, ``sim.delay``), the same limits, plant and start,
    so the laws and the NMPC compare on equal terms."""
    from wmr_sym.run.sim import prepare

    h = float(prepare("paper").nmpc["sampling"])
    out = []
    for c in cases:
        over = {k: v for k, v in dict(c.get("overrides", {})).items() if not k.startswith("nmpc.")}
        over.update({"sampling": h, "delay": float(NMPC_DELAY)})
        out += [dict(c, variant=v, overrides=over) for v in variants]
    return out


def _drawn_nmpc_cases(study: Study) -> tuple[list[dict[str, Any]], list[tuple[str, dict]]]:
    """NMPC runs on the first runs of the cases ``nmpc_draws`` names (case = count): each
    with the plant that run drew, so its rows sit beside the laws' rows of the same run.
    Returns the cases and, per case, (study case, the run's input columns)."""
    draws = dict(study.get("nmpc_draws", {}))
    scenarios, overrides, origin = [], [], []
    for name, count in draws.items():
        st = next((s for s in study.structures if s.case == name), None)
        if st is None or int(count) < 1:
            continue
        pl = plan(st.spec)
        cols = pl.chunk(0, min(int(count), pl.n)).columns
        for i in range(len(cols["run"])):
            row = {k: float(v[i]) for k, v in cols.items()}
            over = dict(st.spec.overrides)
            over.pop("tau_max", None)  # the NMPC's own limits
            over.update({f"plant.{k}": row[f"plant_{k}"] for k in pl.scenario.plant_names})
            over.update({f"initial.{k}": row[k] for k in SECTION_FIELDS["initial"]})
            scenarios.append(st.spec.base)
            overrides.append(over)
            origin.append((name, row))
    cases = _nmpc_cases(study, scenarios, overrides)
    n_points = len(study.get("points", ["com", "axle"]))
    return cases, [o for o in origin for _ in range(n_points)]


def _extra_rows(study: Study) -> tuple[dict[str, np.ndarray] | None, dict[str, Any]]:
    """Rows the batch cannot compute (the NMPC, the laws as digital controllers), as study
    columns (None when there are none), and the NMPC's :func:`nmpc_timing`: the
    ``nmpc_cases`` (case = scenario, its nominal plant) and the ``nmpc_draws`` (the first
    runs of a case, each on the plant it drew), all under the study's :func:`limits`; and
    beside every NMPC run each law on the same plant, start and limits, sampled with the
    NMPC's period and one-period delay (:func:`digital_cases`), run before the NMPC so
    that its solve times are measured alone."""
    named = dict(study.get("nmpc_cases", {}))  # case -> scenario
    cases = _nmpc_cases(study, list(named.values()))
    origin: list[tuple[str, dict]] = [
        (name, {}) for name in named for _ in study.get("points", ["com", "axle"])
    ]
    drawn, drawn_origin = _drawn_nmpc_cases(study)
    cases, origin = cases + drawn, origin + drawn_origin
    if not cases:
        return None, {}
    from wmr_sym.run.sim import prepare

    variants = [v for v in study.get("variants", []) if v != "nmpc"]
    digital = digital_cases(cases, variants)
    law_rows = simulate_cases(digital, processes=True, workers=2)
    t0 = time.perf_counter()
    rows = simulate_cases(cases, processes=True)
    timing = nmpc_timing(rows, time.perf_counter() - t0, min(2, _cores()))
    cases, rows = cases + digital, rows + law_rows
    origin = origin + [o for o in origin for _ in variants]
    parts = []
    for c, r, (name, inputs) in zip(cases, rows, origin, strict=True):
        sc = prepare(case_scenario(c))
        st = Structure(
            name, c["scenario"], c["variant"], c["point"], c["tau_max"], study.structures[0].spec
        )
        keep = (*_ROW_KEYS, "sampling_s", "delay_periods")
        cols = {k: np.atleast_1d(v) for k, v in r.items() if k in keep}
        cols["rerun"] = np.array([json.dumps(case_kwargs(c), sort_keys=True)], dtype=object)
        cols.update(run=np.array([int(inputs.get("run", 0))]), diverged=np.array([r["diverged"]]))
        est = float(r.get("error_estimate", math.nan))  # its plant integrator's own
        cols["error_estimate"] = np.array([est])
        cols["final_error_estimate"] = np.array([float(r.get("final_error_estimate", est))])
        cols["accurate"] = np.array([not r["diverged"] and est <= study.tol])
        for k in SECTION_FIELDS["initial"]:
            cols[k] = np.array([inputs.get(k, sc.initial[k])])
        cols.update({k: np.array([sc.gains[k]]) for k in SECTION_FIELDS["gains"]})
        cols.update({k: np.array([v]) for k, v in inputs.items() if k.startswith("mismatch_")})
        out = study_columns(cols, st, sc, study)
        out["wheel_speed_max"] = np.array([c["wheel_speed_max"]])
        parts.append(out)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, timing


def nmpc_timing(rows: list[dict[str, Any]], wall_s: float, at_once: int = 2) -> dict[str, Any]:
    """The NMPC runs' figures for run.json and summary.md: how many, how many ran at once
    (``at_once``), their wall time (s), the largest median / p95 / max solve time over the
    runs (ms), the sampling period (ms), the solves and the solves longer than the period
    (missed periods), summed."""
    nm = [r for r in rows if r.get("variant") == "nmpc"]
    if not nm:
        return {}

    def worst(k: str) -> float:
        return float(np.nanmax([r[k] for r in nm]))

    return {
        "runs": len(nm),
        "at_once": int(at_once),
        "wall_s": float(wall_s),
        "solve_ms_median": worst("solve_ms_median"),
        "solve_ms_p95": worst("solve_ms_p95"),
        "solve_ms_max": worst("solve_ms_max"),
        "period_ms": worst("period_ms"),
        "solves": int(np.nansum([r["solves"] for r in nm])),
        "missed": int(np.nansum([r["missed"] for r in nm])),
        # how idle the cores were: the 1-minute load average when the runs ended
        "load_1min": float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else math.nan,
        "cores": _cores(),
    }


LAWS_COLUMNS = (
    "variant",
    "point",
    "tau_max",
    "wheel_speed_max",
    "outcome",
    *OUTCOME_COLUMNS,
    "error_final",
    "e_phi",
    "peak_tau",
    "peak_wheel_speed",
    "traction_ratio",
    "settling_s",
    "step_compute_s",
    "sampling_s",
    "delay_periods",
    "solve_ms_median",
    "solve_ms_p95",
    "solve_ms_max",
    "period_ms",
    "solves",
    "missed",
)


def write_laws_table(study: Study, out_dir: Path) -> tuple[Path, dict[str, Any]]:
    """The laws x criteria table on the paper scenario (``laws.csv``) and the NMPC's
    :func:`nmpc_timing`: each variant at each point without limits (the paper) and under
    the study's :func:`limits` (torque and wheel speed), as continuous laws and as digital
    controllers with the NMPC's sampling period and one-period delay (``sim.sampling``,
    ``sim.delay``: the NMPC's terms); the NMPC under the limits only.
    The NMPC runs one at a time in one worker process (nothing else of the study runs
    then), so its solve times are measured on one core the study leaves idle otherwise
    (``--small``: two at a time, to keep it short)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    lim = limits(study)
    band = study.settle_band
    cases = [
        {"scenario": "paper", "variant": v, "point": p, "band": band, "tol": study.tol, **bounds}
        | {"robot": study.robot, "plant_robot": study.plant_robot}
        for v in study.get("variants")
        for p in study.get("points")
        for bounds in ({"tau_max": 0.0, "wheel_speed_max": 0.0}, lim)
    ]
    rows = simulate_cases(cases)
    from wmr_sym.run.sim import prepare

    # the NMPC's sampling and delay: the digital laws' too
    base = [
        {"scenario": "paper", "variant": "", "point": p, "band": band, "tol": study.tol, **lim}
        | {"robot": study.robot, "plant_robot": study.plant_robot}
        for p in study.get("points")
    ]
    digital = digital_cases(base, list(study.get("variants")))
    rows += simulate_cases(digital, processes=True, workers=2)
    nmpc = [dict(c, band=band) for c in _nmpc_cases(study, ["paper"])]
    t0 = time.perf_counter()
    workers = 2 if study.small else 1
    nmpc_rows = simulate_cases(nmpc, processes=True, workers=workers)
    timing = nmpc_timing(nmpc_rows, time.perf_counter() - t0, min(workers, _cores()))
    rows += nmpc_rows
    cols: dict[str, Any] = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    cols["error_final"] = np.hypot(cols["e_x"], cols["e_y"])
    far = cols["diverged"] | ~(cols["error_final"] <= study.diverged_error)
    cols.update(outcome.mark_diverged({k: cols[k] for k in ("outcome", *OUTCOME_COLUMNS)}, far))
    cols["peak_tau"] = np.fmax(cols["peak_tau_r"], cols["peak_tau_l"])
    # every row runs the paper scenario on the study's plant: one scenario gives the loads
    plant = prepare("paper").with_robots(study.robot, study.plant_robot)
    cols["traction_ratio"] = _traction_ratio({}, cols, plant, len(rows))
    path = out_dir / "laws.csv"
    table = pa.table({k: list(cols[k]) for k in (*LAWS_COLUMNS, "wall_s")})
    pacsv.write_csv(table, str(path))
    return path, timing


__all__ = [
    "LAWS_COLUMNS",
    "CasePool",
    "StudyRun",
    "confirm_runs",
    "limits",
    "nmpc_timing",
    "run_study",
    "simulate_case",
    "simulate_cases",
    "study_columns",
    "write_laws_table",
]
