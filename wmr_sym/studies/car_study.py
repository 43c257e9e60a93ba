"""The studies on a car-like (1,1) robot (issue 33): ``wmr-sym study roa|mismatch --robot CAR``.

A car is an input of the same entry point (:func:`wmr_sym.studies.study.run_study` hands a
robot whose manifest picks the car loop here): the studies that make sense for a car run
its loop (:mod:`wmr_sym.loop.car`, De Luca, Oriolo and Samson's rear-wheel feedback on the
posture kinematic model) from the robot folder's generated functions, with the honesty
rules of the paper robot's studies (issue 29, docs/how-it-works/studies.md):

* **Classes by attractor, not by the horizon.** On a line or a circle the loop's error
  x = [e, beta, theta_e] is autonomous (:func:`wmr_sym.loop.car.car_error_field`). Its
  equilibria are located by Newton's method (:func:`wmr_sym.studies.certify.equilibria`),
  the attractor x* is the stable one nearest e = 0, and E = {V_P(x - x*) <= c} is the
  linearization's ellipsoid (A^T P + P A = -I, A the Jacobian at x*). A run is
  ``converged`` (x* is e = 0) or ``offset`` (x* has e* != 0: the mismatched loop's own
  equilibrium) when it enters E and stays in it to its end, run on up to the cap
  (``cap`` x t_final) if it has not; ``diverged`` when the integrator stops or the state
  is no longer finite; else ``undetermined`` at the cap.
* c is capped below V_P at every other equilibrium found (as
  :mod:`wmr_sym.studies.certify` caps its levels), so E never holds a second equilibrium.
* **Certified only where proven.** c is the largest level at which every one of
  ``samples`` seeded states of E has dV_P/dt < 0: a *sampled* level. The study then tries
  to prove it by interval branch and bound (:func:`wmr_sym.studies.certify.branch_and_bound`
  on the generated law, in three slabs of theta_e split at the law's sinc guard
  |theta_e| = 1e-6). If the proof closes the summary prints the certified level; if not it
  prints "no certificate" and why, and E is never drawn as a region of attraction.
* ``torque`` is refused in one line: a car robot file gives no motor torque or wheel
  speed limit, and the car law commands the posture's velocities, not torques.

Outputs in ``DIR``: ``NAME.parquet`` (one row per run, with the JSON that re-runs it),
``run.json``, ``NAME_car_map.png`` (roa) or ``NAME_car.png`` (mismatch), ``summary.md``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.car import CAR_GAINS, car_error_field, car_path
from wmr_sym.loop.errors import DivergenceError
from wmr_sym.model import checks
from wmr_sym.model.loader import parameters
from wmr_sym.studies import certify
from wmr_sym.studies.interval import IntervalFunction
from wmr_sym.studies.spec import StudyError, StudyRun, load_study

#: the studies a car runs; why the others do not
CAR_STUDIES = ("roa", "mismatch")
REFUSED = {
    "torque": "a car-like robot's file gives no motor torque or wheel speed limit, and its "
    "law commands the posture's velocities (eta, zeta), not torques: the torque study has "
    "nothing to limit",
}
#: the classes of a car row
CAR_OUTCOMES = ("converged", "offset", "undetermined", "diverged")
#: the law's sinc guard: sin(theta_e)/theta_e is written 1 - theta_e^2/6 below it
SINC_GUARD = 1e-6
#: the equilibrium search's box: |e| <= 3 m, |beta| <= 1.2 rad, theta_e in (-pi, pi]
EQ_HALF = (3.0, 1.2, math.pi)
#: branch and bound's budget (boxes) for the proof of E, and E's inner level (relative)
PROOF_BOXES = 30000
INNER = 1e-2


@dataclass(frozen=True)
class Neighbourhood:
    """The attractor x* of one loop and the ellipsoid E = {V_P(x - x*) <= c} a row must
    enter; ``certified``: whether branch and bound proved it (else ``why`` says why not)."""

    x_star: np.ndarray
    P: np.ndarray
    c: float
    eigs: np.ndarray
    equilibria: list[certify.Equilibrium]
    certified: bool
    why: str
    boxes: int

    def values(self, x: np.ndarray) -> np.ndarray:
        """V_P(x - x*) per row of ``x`` (N x 3), theta_e's difference wrapped."""
        d = np.asarray(x, float) - self.x_star
        d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
        return np.einsum("ni,ij,nj->n", d, self.P, d)

    @property
    def e_extent(self) -> float:
        """m: E's half-width in e."""
        return float(math.sqrt(self.c * np.linalg.inv(self.P)[0, 0]))


def refuse(name: str, robot: str) -> None:
    """One line for a study a car does not run."""
    if name in REFUSED:
        raise StudyError(f"study {name} --robot {robot}: {REFUSED[name]}")


def neighbourhood(
    field: Any, samples: int, seed: int, proof_boxes: int = PROOF_BOXES
) -> Neighbourhood:
    """x*, E and the attempt to prove E within ``proof_boxes`` boxes (module docstring)
    for one loop's error field."""
    from scipy.linalg import solve_continuous_lyapunov

    eqs = certify.equilibria(field, np.array(EQ_HALF))
    stable = [q for q in eqs if q.stable]
    if not stable:
        raise StudyError("car loop: no stable equilibrium found in the error box")
    x_star = np.array(stable[0].x)
    A = np.asarray(field.Ff(x_star)[1])
    P = solve_continuous_lyapunov(A.T, -np.eye(3))
    d = field.x - ca.DM(x_star)
    rate = ca.Function("vp_rate", [field.x], [2 * ca.mtimes([d.T, ca.DM(P), field.F])])
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(samples, 3))
    dirs /= np.sqrt(np.einsum("ni,ij,nj->n", dirs, P, dirs))[:, None]  # V_P(dir) = 1
    radii = rng.uniform(0.0, 1.0, samples) ** (1 / 3)  # uniform in the ellipsoid's volume
    others = [np.array(q.x) for q in eqs if not np.allclose(q.x, x_star, rtol=0, atol=1e-9)]
    c = 1.0
    if others:  # no E holds another equilibrium (its rate is 0 there: sampling cannot see it)
        d_o = np.array([o - x_star for o in others])
        d_o[:, 2] = np.angle(np.exp(1j * d_o[:, 2]))
        c = min(c, float(np.min(np.einsum("ni,ij,nj->n", d_o, P, d_o))) * (1 - certify.CAP_MARGIN))
    for _ in range(40):  # the largest sampled level: every sample's rate < 0
        pts = x_star + math.sqrt(c) * radii[:, None] * dirs
        r = np.asarray(rate.map(samples)(pts.T)).ravel()
        if np.all(r < 0):
            break
        c /= 2
    certified, why, boxes = _prove(field, P, x_star, c, proof_boxes)
    return Neighbourhood(x_star, P, c, np.linalg.eigvals(A), eqs, certified, why, boxes)


def _prove(
    field: Any, P: np.ndarray, xs: np.ndarray, c: float, budget: int = PROOF_BOXES
) -> tuple[bool, str, int]:
    """Branch and bound of dV_P/dt < 0 on {INNER c <= V_P <= c}, theta_e split at the
    law's sinc guard (each slab's law a single branch); (proved, why not, boxes)."""
    I = IntervalFunction(certify._triple(field, P, xs, "P"))
    lo, hi = certify._ellipsoid_box(P, xs, c)
    cuts = [lo[2], -SINC_GUARD, np.nextafter(-SINC_GUARD, 0), np.nextafter(SINC_GUARD, 0),
            SINC_GUARD, hi[2]]  # fmt: skip
    total = 0
    slabs = [(cuts[0], cuts[1]), (cuts[2], cuts[3]), (cuts[4], cuts[5])]
    for a, b in slabs:
        if not (lo[2] <= a < b <= hi[2]):
            continue
        slo, shi = lo.copy(), hi.copy()
        slo[2], shi[2] = a, b
        with np.errstate(all="ignore"):
            ok, n, what = certify.branch_and_bound(I, slo, shi, c, INNER * c, budget - total)
        total += n
        if not ok:
            box = ", ".join(f"[{u:.3g}, {v:.3g}]" for u, v in zip(what[1], what[2], strict=True))
            return (
                False,
                (
                    f"branch and bound of dV_P/dt < 0 on {{{INNER:g} c <= V_P <= c}} did not "
                    f"close within {budget} boxes ({what[0]} at e, beta, theta_e in {box})"
                ),
                total,
            )
    return True, "", total


# --------------------------------------------------------------------------------------
# Runs and their classes
# --------------------------------------------------------------------------------------
def error_state(res: Any) -> np.ndarray:
    """x = [e, beta, theta_e] along a car run (the law's own errors)."""
    return np.column_stack([res.err[:, 0], res.z[:, 3], res.err[:, 1]])


def entered(res: Any, nb: Neighbourhood) -> float:
    """The time from which the run stays in E to its end (nan: it is not in E at its end)."""
    inside = nb.values(error_state(res)) <= nb.c
    if not inside[-1]:
        return math.nan
    out = np.flatnonzero(~inside)
    return float(res.t[0 if out.size == 0 else out[-1] + 1])


def classify(run: Any, nb: Neighbourhood, t_final: float, cap: float, tol: float) -> dict:
    """A row's class by attractor: ``run(t_final)`` -> CarResult (DivergenceError: the
    integrator stopped); extended from the start up to ``cap`` when it has not settled."""
    label = "e = 0" if np.all(np.abs(nb.x_star[[0, 2]]) < tol) else "e*"
    row: dict[str, Any] = {"t_final_used": t_final}
    try:
        res = run(t_final)
        row["horizon_outcome"] = "converged" if res.converged(tol) else "not settled"
        t_in = entered(res, nb)
        if math.isnan(t_in) and cap > t_final:
            res, row["t_final_used"] = run(cap), cap
            t_in = entered(res, nb)
    except DivergenceError:
        return {**row, "outcome": "diverged", "attractor": "", "t_enter": math.nan,
                "horizon_outcome": row.get("horizon_outcome", "diverged")}  # fmt: skip
    s = res.summary(tol)
    cls = "undetermined" if math.isnan(t_in) else ("converged" if label == "e = 0" else "offset")
    return {
        **row,
        "outcome": cls,
        "attractor": "" if cls == "undetermined" else label,
        "t_enter": t_in,
        "final_e": s["final_error"][0],
        "final_theta_e": s["final_error"][1],
        "rms_e": s["rms_error"][0],
        "peak_steering": s["peak_steering"],
        "V_start": s["lyapunov"][0],
        "V_end": s["lyapunov"][1],
    }


@dataclass(frozen=True)
class CarCase:
    """One loop of a car study: its label, the plant's parameters that differ from the
    law's (a mismatch), and the starts (x0, y0, phi0_deg of P)."""

    case: str
    label: str
    plant: dict[str, float]
    starts: dict[str, np.ndarray]
    factor: float = 1.0
    parameter: str = ""


def car_doc(name: str, small: bool) -> dict[str, Any]:
    """The study file's ``[car]`` table (``--small`` applied)."""
    doc = load_study(name, small).doc
    if "car" not in doc:
        raise StudyError(f"study {name}: no [car] table for a car-like robot")
    return doc["car"]


def _starts(car: dict[str, Any], name: str) -> tuple[Any, dict[str, np.ndarray]]:
    """The base scenario (the sweep spec's base with its overrides) and the starts its
    [initial] grid draws (the sweep's own seeded plan)."""
    from wmr_sym.run.sim import prepare
    from wmr_sym.run.sweep import parse_spec, plan

    spec = parse_spec(car["sweep"], f"built-in study {name}: [car.sweep]", name=f"{name}-car")
    starts = plan(replace(spec, overrides={})).columns
    base = prepare(prepare(spec.base), None, None, dict(spec.overrides), origin="[car.sweep]")
    return base, {k: np.asarray(starts[k], float) for k in ("x0", "y0", "phi0_deg")}


def plant_depends_on(robot: str) -> set[str]:
    """The parameters the robot's posture kinematic model (the car study's plant) depends on."""
    from wmr_sym.model.loader import load

    kine = load("kinematics", robot)
    z, u = ca.SX.sym("z", kine.size1_in(0)), ca.SX.sym("u", kine.size1_in(1))
    p = ca.SX.sym("p", kine.size1_in(2))
    out = kine(z, u, p)
    names = list(parameters(robot))
    return {names[i] for i in range(p.numel()) if ca.depends_on(out, p[i])}


def car_cases(name: str, car: dict[str, Any], robot: str) -> tuple[Any, list[CarCase], list[str]]:
    """The base scenario, the loops of the study and the ``[car.mismatch]`` parameters
    left out: roa one loop (the nominal car, over its starts); mismatch the nominal car
    and each ``[car.mismatch]`` parameter x factor, from the one start of its base
    scenario, except the parameters the plant does not depend on (a factor on one is no
    mismatch: the summary names them)."""
    base, starts = _starts(car, name)
    cases = [CarCase("nominal", "nominal car", {}, starts)]
    names = parameters(robot)
    used = plant_depends_on(robot) if car.get("mismatch") else set()
    left_out = []
    for par, factors in car.get("mismatch", {}).items():
        if par not in names:
            raise StudyError(f"study {name}: [car.mismatch] {par}: not a parameter of {robot}")
        if par not in used:
            left_out.append(par)
            continue
        for f in factors:
            plant = {par: float(names[par]) * float(f)}
            cases.append(CarCase(par, f"{par} x {f:g}", plant, starts, float(f), par))
    return base, cases, left_out


def run_car_study(
    name: str,
    out: str | Path,
    small: bool,
    robot: str,
    scheduler: str | None = None,
    plant_robot: str | None = None,
    quiet: bool = False,
) -> Any:
    """Run study ``name`` on the car-like robot folder ``robot`` into ``out`` (module
    docstring); returns a :class:`wmr_sym.studies.spec.StudyRun`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from wmr_sym.run.car import simulate_car

    t0 = time.perf_counter()
    refuse(name, robot)
    for flag, value in (("--scheduler", scheduler), ("--plant-robot", plant_robot)):
        if value is not None:
            raise StudyError(
                f"{flag} {value}: a car-like robot's study runs here, on its own plant "
                "(a mismatch is the study's [car.mismatch])"
            )
    out_dir = checks.writable_folder(out, "--out")
    car = car_doc(name, small)
    base, cases, left_out = car_cases(name, car, robot)
    t_final = float(base.sim["t_final"])
    cap = float(car.get("cap", 2.0)) * t_final
    tol = float(car["sweep"].get("tol", 1e-3))
    gains = {**CAR_GAINS, **car.get("gains", {})}
    p_law = list(parameters(robot).values())
    path = car_path(base.reference, base.source)
    rows: list[dict[str, Any]] = []
    hoods: dict[str, dict[str, Any]] = {}
    n = sum(len(c.starts["x0"]) for c in cases)
    if not quiet:
        print(f"study {name} (car-like robot): {n} runs of {t_final:g} s (cap {cap:g} s)",
              file=sys.stderr)  # fmt: skip
    for i, cc in enumerate(cases):
        q = [cc.plant.get(k, v) for k, v in parameters(robot).items()]
        field = car_error_field(robot, path, gains, p_law, q)
        nb = neighbourhood(field, int(car.get("samples", 4000)), i,
                           int(car.get("proof_boxes", PROOF_BOXES)))  # fmt: skip
        hoods[cc.label] = _hood_info(nb)
        for j in range(len(cc.starts["x0"])):
            start = {f"initial.{k}": float(cc.starts[k][j]) for k in ("x0", "y0", "phi0_deg")}
            rerun = {"scenario": base.name, "overrides": {**_fields(base), **start},
                     "gains": gains, "plant_params": cc.plant}  # fmt: skip

            def run(t: float, start=start, cc=cc) -> Any:
                sc = base.with_overrides({**start, "sim.t_final": t})
                return simulate_car(sc, robot, None, gains, cc.plant or None)

            row = classify(run, nb, t_final, cap, tol)
            rows.append({"case": cc.case, "label": cc.label, "parameter": cc.parameter,
                         "factor": cc.factor, **{k[8:]: v for k, v in start.items()}, **row,
                         "rerun": json.dumps(rerun, sort_keys=True)})  # fmt: skip
    runs_s = time.perf_counter() - t0
    cols = {
        k: [r.get(k, math.nan) for r in rows] for k in dict.fromkeys(k for r in rows for k in r)
    }
    table_path = out_dir / f"{name}.parquet"
    pq.write_table(pa.table(cols), str(table_path))
    info = {"study": name, "small": small, "loop": "car", "robot": str(robot), "n_runs": n,
            "runs_s": runs_s, "t_final": t_final, "cap": cap, "tol": tol, "gains": gains,
            "path": path.kind, "neighbourhoods": hoods, "not_varied": left_out}  # fmt: skip
    checks.write_text(out_dir / "run.json", json.dumps(info, indent=2) + "\n")
    from wmr_sym.studies.car_report import write_car_report

    summary, figures = write_car_report(out_dir, cols, info, t0)
    return StudyRun(out_dir, table_path, summary, figures, n, runs_s, time.perf_counter() - t0)


def _fields(sc: Any) -> dict[str, Any]:
    """The base scenario's reference and run length, as overrides (for a row's rerun)."""
    return {**{f"reference.{k}": v for k, v in sc.reference.items()},
            "sim.t_final": float(sc.sim["t_final"]), "sim.dt": float(sc.sim["dt"])}  # fmt: skip


def _hood_info(nb: Neighbourhood) -> dict[str, Any]:
    return {
        "x_star": nb.x_star.tolist(),
        "P": nb.P.tolist(),
        "c": nb.c,
        "e_extent_m": nb.e_extent,
        "eigenvalues": [[float(v.real), float(v.imag)] for v in nb.eigs],
        "equilibria": [{"x": list(q.x), "re_max": q.re_max} for q in nb.equilibria],
        "certified": nb.certified,
        "why": nb.why,
        "boxes": nb.boxes,
    }


def rerun(row_json: str, robot: str) -> Any:
    """A row's run again, from its ``rerun`` JSON (to its own t_final_used: pass
    ``sim.t_final`` in the JSON's overrides to change it)."""
    from wmr_sym.run.car import simulate_car
    from wmr_sym.run.sim import prepare

    kw = json.loads(row_json)
    sc = prepare(kw["scenario"]).with_overrides(kw["overrides"])
    return simulate_car(sc, robot, None, kw["gains"], kw["plant_params"] or None)


__all__ = [
    "CAR_OUTCOMES",
    "CAR_STUDIES",
    "Neighbourhood",
    "classify",
    "neighbourhood",
    "rerun",
    "run_car_study",
]
