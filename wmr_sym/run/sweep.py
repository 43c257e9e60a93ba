"""Parameter sweeps and Monte-Carlo studies: many closed-loop runs from one TOML spec.

A sweep spec names a base scenario and says how the runs differ from it::

    base = "paper"        # built-in scenario or TOML path (relative to this file)
    runs = 1000           # random draws (per grid point, when there are grid fields)
    seed = 1              # same seed, same runs, byte-identical output file
    tol = 1e-3            # outcome tolerance (wmr_sym.run.outcome; phi~ wrapped)
    # optional: variant = "kanayama", point = "com", chunk = 250 (runs per Dask task),
    #           max_step = 0.16 (largest RODAS4 step, s), accuracy = 1e-4 (largest accepted
    #           final-state error estimate; default 1e-6), settle_band = 0.02 (m: settled
    #           once the position error stays within it; default 0.01), description = "..."

    [overrides]           # scenario fields, as for `wmr-sym simulate --set`
    t_final = 20.0

    [initial]             # the robot's initial state: x0, y0 (m), phi0_deg, v0, omega0
    x0 = { dist = "normal", mean = 0.0, std = 0.5 }
    phi0_deg = { dist = "uniform", low = -30.0, high = 30.0 }

    [mismatch]            # plant = model * factor, per Table I symbol (m_c ... I_m)
    m_c = { dist = "uniform", low = 0.8, high = 1.2 }

    [gains]               # k_x, k_y, k_phi, K_1, K_2
    k_x = { values = [4.0, 8.0, 12.0] }          # a grid axis
    K_1 = { linspace = [10.0, 40.0, 4] }         # another: the runs are the product

A field is a number (fixed), a distribution (``normal``: mean, std; ``uniform``: low,
high), or a grid axis (``values`` or ``linspace = [first, last, count]``). Fields left
out keep the base scenario's value. Draws are made in a fixed field order from
``numpy.random.default_rng(seed)``, whatever the order in the file.

Every run is recorded (inputs, metrics, the run's error estimate and step) in a Parquet
(``.parquet``/``.pq``) or CSV file; the runs are computed by :mod:`wmr_sym.run.batch`
(compiled RODAS4, all cores), or on a Dask cluster, in chunks of ``chunk`` runs that are
drawn, computed and written one at a time (memory does not grow with ``runs``); an
interrupted sweep continues with ``--resume``. The results are the same either way; a
chunk file found damaged when the resume starts is named in one warning line, deleted and
computed again.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym.loop.car import runs_car_loop
from wmr_sym.loop.scenario import (
    GAIN_NAMES,
    INITIAL_NAMES,
    MAX_TOLERANCE,
    ScenarioError,
    initial_wheel_speeds,
    outside_bound,
    read_toml,
)
from wmr_sym.model.checks import (
    exclusive,
    is_integer,
    is_number,
    scheduler_address,
)
from wmr_sym.model.loader import PARAM_NAMES
from wmr_sym.run.outcome import OUTCOME_COLUMNS
from wmr_sym.run.sweep_files import DamagedChunkWarning as DamagedChunkWarning  # --resume's
from wmr_sym.run.sweep_files import (
    ForeignChunksError,
    Parts,
    arrow_table,
    output_format,
    write_table,
)

SECTION_FIELDS: dict[str, tuple[str, ...]] = {
    "initial": ("x0", "y0", "phi0_deg", "v0", "omega0"),
    "mismatch": PARAM_NAMES,
    "gains": GAIN_NAMES,
}
TOP_LEVEL = {
    "base": str,
    "runs": int,
    "seed": int,
    "tol": float,
    "variant": str,
    "point": str,
    "chunk": int,
    "max_step": float,
    "accuracy": float,
    "settle_band": float,
    "description": str,
    "name": str,
}
DEFAULT_CHUNK = 1000  # runs per chunk (one Dask task, one row group of the output)
CONNECT_TIMEOUT = "10s"  # to reach a --scheduler address
METRIC_COLUMNS = (
    "x_f", "y_f", "phi_f", "v_f", "omega_f",
    "e_x", "e_y", "e_phi",
    "rms_e_x", "rms_e_y", "rms_e_phi",
    "peak_tau_r", "peak_tau_l",
)  # fmt: skip
_NONNEG = {"k_phi"}  # may be 0 (the printed law)


class SweepSpecError(ScenarioError):
    """A sweep spec is malformed; the one-line message names the field."""


# --------------------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Field:
    section: str
    name: str
    kind: str  # "fixed" | "normal" | "uniform" | "grid"
    args: tuple[float, ...]  # grid: the values, or (first, last, count) when ``linspace``
    linspace: bool = False

    @property
    def label(self) -> str:
        return f"{self.section}.{self.name}"

    @property
    def size(self) -> int:
        """Grid points of a grid field (a linspace is never materialised)."""
        return int(self.args[2]) if self.linspace else len(self.args)

    def values_at(self, index: np.ndarray) -> np.ndarray:
        """The grid values at the given indices."""
        if not self.linspace:
            return np.asarray(self.args)[index]
        lo, hi, count = self.args
        if count == 1:
            return np.full(np.shape(index), lo)
        # numpy.linspace's own formula, so the values equal linspace(lo, hi, count)[index]
        step = (hi - lo) / (count - 1)
        out = lo + np.asarray(index, dtype=float) * step
        return np.where(np.asarray(index) == count - 1, hi, out)


@dataclass(frozen=True)
class SweepSpec:
    base: str
    runs: int
    seed: int
    tol: float
    fields: tuple[Field, ...]
    overrides: dict[str, Any] = field(default_factory=dict)
    variant: str | None = None
    point: str | None = None
    chunk: int = DEFAULT_CHUNK
    max_step: float | None = None
    accuracy: float | None = None  # the batch's tol_error (None: its default)
    settle_band: float | None = None  # m, the batch's band (None: outcome.SETTLE_BAND)
    name: str = ""
    description: str = ""
    source: str = ""
    #: the robot to run on, as ``simulate --robot`` (None: the base scenario's), and another
    #: plant (model mismatch): a built-in name or a folder of generated functions
    robot: str | None = None
    plant_robot: str | None = None

    @property
    def grid_fields(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if f.kind == "grid")

    @property
    def n_runs(self) -> int:
        return self.runs * math.prod(f.size for f in self.grid_fields)

    def canonical(self) -> dict[str, Any]:
        """The spec as plain data (recorded in the output file)."""
        return {
            "name": self.name,
            "base": self.base,
            "runs": self.runs,
            "seed": self.seed,
            "tol": self.tol,
            "variant": self.variant,
            "point": self.point,
            "max_step": self.max_step,
            **({} if self.accuracy is None else {"accuracy": self.accuracy}),
            **({} if self.settle_band is None else {"settle_band": self.settle_band}),
            **({} if self.robot is None else {"robot": self.robot}),
            **({} if self.plant_robot is None else {"plant_robot": self.plant_robot}),
            "overrides": self.overrides,
            "fields": {
                f.label: {"kind": "linspace" if f.linspace else f.kind, "args": list(f.args)}
                for f in self.fields
            },
        }


def _fail(source: str, where: str, why: str) -> SweepSpecError:
    return SweepSpecError(f"{where}: {why}", source)


def _number(value: Any, where: str, source: str) -> float:
    if not is_number(value) or not math.isfinite(value):
        raise _fail(source, where, f"{value!r} must be a finite number")
    return float(value)


def _parse_field(section: str, name: str, value: Any, source: str) -> Field:
    where = f"{section}.{name}"
    if not isinstance(value, dict):
        return Field(section, name, "fixed", (_number(value, where, source),))
    keys = set(value)
    if "dist" in keys:
        dist = value["dist"]
        need = {"normal": ("mean", "std"), "uniform": ("low", "high")}.get(dist)
        if need is None:
            raise _fail(
                source, f"{where}.dist", f"{dist!r}: unknown distribution; expected normal, uniform"
            )
        extra = keys - {"dist", *need}
        if extra:
            raise _fail(
                source,
                f"{where}.{sorted(extra)[0]}",
                f"unknown key for dist {dist!r}; expected {', '.join(need)}",
            )
        missing = [k for k in need if k not in value]
        if missing:
            raise _fail(
                source, f"{where}.{missing[0]}", f"missing (dist {dist!r} needs {', '.join(need)})"
            )
        a, b = (_number(value[k], f"{where}.{k}", source) for k in need)
        if dist == "normal" and b < 0:
            raise _fail(source, f"{where}.std", f"{b} must be >= 0")
        if dist == "uniform" and b < a:
            raise _fail(source, f"{where}.high", f"{b} must be >= low = {a}")
        return Field(section, name, dist, (a, b))
    if keys == {"values"}:
        vals = value["values"]
        if not isinstance(vals, list) or not vals:
            raise _fail(source, f"{where}.values", "must be a non-empty list of numbers")
        return Field(
            section, name, "grid", tuple(_number(v, f"{where}.values", source) for v in vals)
        )
    if keys == {"linspace"}:
        ls = value["linspace"]
        if not isinstance(ls, list) or len(ls) != 3:
            raise _fail(source, f"{where}.linspace", "must be [first, last, count]")
        lo, hi = (_number(v, f"{where}.linspace", source) for v in ls[:2])
        count = ls[2]
        if not is_integer(count) or count < 1:
            raise _fail(source, f"{where}.linspace", f"count {count!r} must be an integer >= 1")
        return Field(section, name, "grid", (lo, hi, float(count)), linspace=True)
    raise _fail(
        source,
        where,
        f"{value!r}: expected a number, {{dist = ...}}, {{values = [...]}} or {{linspace = [...]}}",
    )


def parse_spec(doc: dict[str, Any], source: str = "", name: str = "") -> SweepSpec:
    """A validated :class:`SweepSpec` from parsed TOML; SweepSpecError names the bad field."""
    if not isinstance(doc, dict):
        raise _fail(source, "spec", f"{type(doc).__name__} given; expected a table (dict)")
    top: dict[str, Any] = {}
    fields: list[Field] = []
    overrides: dict[str, Any] = {}
    for key, value in doc.items():
        if key in SECTION_FIELDS:
            if not isinstance(value, dict):
                raise _fail(source, key, f"must be a [{key}] table")
            continue
        if key == "overrides":
            if not isinstance(value, dict):
                raise _fail(source, key, "must be an [overrides] table")
            overrides = dict(value)
            continue
        if key not in TOP_LEVEL:
            expected = ", ".join([*TOP_LEVEL, *(f"[{s}]" for s in SECTION_FIELDS), "[overrides]"])
            raise _fail(source, key, f"unknown field; expected one of {expected}")
        want = TOP_LEVEL[key]
        ok = is_integer(value) if want is int else is_number(value) if want is float else None
        ok = isinstance(value, want) if ok is None else ok
        if ok and want in (int, float):
            value = want(value)  # np.int64(4) -> 4: the spec is plain data
        if not ok:
            raise _fail(
                source,
                key,
                f"{value!r} must be {'an integer' if want is int else 'a ' + want.__name__}",
            )
        top[key] = value
    for section, names in SECTION_FIELDS.items():  # the fixed order the draws are made in
        given = doc.get(section, {})
        for fname in given:
            if fname not in names:
                raise _fail(
                    source,
                    f"{section}.{fname}",
                    f"unknown field; expected one of {', '.join(names)}",
                )
        fields += [_parse_field(section, n, given[n], source) for n in names if n in given]
    has_grid = any(f.kind == "grid" for f in fields)
    if "runs" not in top and not has_grid:
        raise _fail(source, "runs", "missing (the number of runs; or give grid fields)")
    runs = top.get("runs", 1)
    if runs < 1:
        raise _fail(source, "runs", f"{runs} must be >= 1")
    if top.get("seed", 0) < 0:
        raise _fail(source, "seed", f"{top['seed']} must be an integer >= 0")
    for key in ("chunk",):
        if key in top and top[key] < 1:
            raise _fail(source, key, f"{top[key]} must be >= 1")
    for key in ("tol", "max_step", "accuracy", "settle_band"):
        if key in top and not top[key] > 0:
            raise _fail(source, key, f"{top[key]} must be > 0")
    if top.get("accuracy", 0) > MAX_TOLERANCE:
        raise _fail(source, "accuracy", f"{top['accuracy']} must be at most {MAX_TOLERANCE:g}")
    return SweepSpec(
        base=top.get("base", "paper"),
        runs=int(runs),
        seed=int(top.get("seed", 0)),
        tol=float(top.get("tol", 1e-3)),
        fields=tuple(fields),
        overrides=overrides,
        variant=top.get("variant"),
        point=top.get("point"),
        chunk=int(top.get("chunk", DEFAULT_CHUNK)),
        max_step=top.get("max_step"),
        accuracy=top.get("accuracy"),
        settle_band=top.get("settle_band"),
        name=top.get("name", name),
        description=top.get("description", ""),
        source=source,
    )


def builtin_spec_dir() -> Path:
    from wmr_sym.loop.scenario import builtin_dir

    return builtin_dir()


def load_spec(path: str | Path) -> SweepSpec:
    """Read a sweep spec: a TOML path, or the name of a built-in ``sweep_*.toml``."""
    if not isinstance(path, str | os.PathLike):
        raise SweepSpecError(f"spec = {path!r}: expected a TOML path or a built-in name")
    p = Path(path).expanduser()
    if not p.is_file() and not str(path).endswith(".toml"):
        cand = builtin_spec_dir() / f"{path}.toml"
        if cand.is_file():
            p = cand
    source = str(path)
    doc = read_toml(p, source, "sweep spec", SweepSpecError)
    spec = parse_spec(doc, source, name=p.stem)
    base = Path(spec.base).expanduser()
    if spec.base.endswith(".toml") and not base.is_absolute():  # relative to the spec file
        spec = _replace(spec, base=str((p.resolve().parent / base).resolve()))
    return spec


def _replace(spec: SweepSpec, **kw: Any) -> SweepSpec:
    from dataclasses import replace

    return replace(spec, **kw)


# --------------------------------------------------------------------------------------
# The runs, drawn and computed chunk by chunk
# --------------------------------------------------------------------------------------
DRAW_BLOCK = 1024  # runs [j B, (j + 1) B) are drawn from default_rng([seed, j]): chunking-free


@dataclass
class Inputs:
    """The inputs of runs lo..hi: the scenario-level arrays batch.py takes, and the table columns."""

    initial: np.ndarray  # n x 5, phi in rad
    plant: np.ndarray  # n x 7
    gains: np.ndarray  # n x 5
    columns: dict[str, np.ndarray]


@dataclass
class Plan:
    """Every run of a spec, drawn on demand (:meth:`chunk`): memory does not grow with runs."""

    spec: SweepSpec
    scenario: Any  # the validated base Scenario (with overrides, variant, point)

    @property
    def n(self) -> int:
        return self.spec.n_runs

    def chunk(self, lo: int, hi: int) -> Inputs:
        """Inputs of runs lo <= run < hi (the same whatever the chunking)."""
        return _inputs(self, lo, hi)

    # the whole plan at once (small sweeps, tests)
    @property
    def columns(self) -> dict[str, np.ndarray]:
        return self.chunk(0, self.n).columns

    @property
    def initial(self) -> np.ndarray:
        return self.chunk(0, self.n).initial


def plan(spec: SweepSpec) -> Plan:
    """The plan of a spec; checks the base scenario and the first runs' physical ranges."""
    from wmr_sym.run.sim import prepare

    try:
        base = prepare(spec.base).with_robots(spec.robot, spec.plant_robot)
        sc = prepare(base, spec.variant, spec.point, spec.overrides, origin="[overrides]")
    except ScenarioError as exc:
        raise SweepSpecError(f"base = {spec.base!r}: {exc}", spec.source) from None
    pl = Plan(spec, sc)
    bound = float(sc.sim["bound"])
    for f in spec.grid_fields:  # every grid point of a start, not only the first block's
        if f.section == "initial":
            values = np.asarray(f.args[:2] if f.linspace else f.args)
            rad = np.radians(values) if f.name == "phi0_deg" else values
            bad = ~(np.abs(rad) <= bound)
            if bad.any():
                raise SweepSpecError(
                    f"{f.label}: grid value {values[np.argmax(bad)]:.6g} starts outside "
                    f"sim.bound = {bound:g}; narrow the grid or raise sim.bound in [overrides]",
                    spec.source,
                )
    pl.chunk(0, min(pl.n, DRAW_BLOCK))  # most bad distributions show in the first block
    return pl


def _draws(spec: SweepSpec, lo: int, hi: int) -> dict[str, np.ndarray]:
    """The random and grid values of runs lo..hi, field by field in the spec's fixed order."""
    grids = spec.grid_fields
    sizes = [f.size for f in grids]
    runs = np.arange(lo, hi, dtype=np.int64)
    point = runs // spec.runs  # grid points: the last grid field fastest, repetitions innermost
    index = np.unravel_index(point, sizes) if grids else ()
    grid_values = {f.label: f.values_at(i) for f, i in zip(grids, index, strict=True)}
    randoms = [f for f in spec.fields if f.kind in ("normal", "uniform")]
    rand: dict[str, list[np.ndarray]] = {f.label: [] for f in randoms}
    for j in range(lo // DRAW_BLOCK, -(-hi // DRAW_BLOCK)):
        rng = np.random.default_rng([spec.seed, j])
        a, b = (
            max(lo, j * DRAW_BLOCK) - j * DRAW_BLOCK,
            min(hi, (j + 1) * DRAW_BLOCK) - j * DRAW_BLOCK,
        )
        for f in randoms:
            if f.kind == "normal":
                v = rng.normal(f.args[0], f.args[1], DRAW_BLOCK)
            else:
                v = rng.uniform(f.args[0], f.args[1], DRAW_BLOCK)
            rand[f.label].append(v[a:b])
    n = hi - lo
    values: dict[str, np.ndarray] = {}
    for f in spec.fields:
        if f.kind == "fixed":
            values[f.label] = np.full(n, f.args[0])
        elif f.kind == "grid":
            values[f.label] = grid_values[f.label]
        else:
            values[f.label] = np.concatenate(rand[f.label]) if rand[f.label] else np.zeros(0)
    return values


def _inputs(pl: Plan, lo: int, hi: int) -> Inputs:
    spec, sc = pl.spec, pl.scenario
    n = hi - lo
    values = _draws(spec, lo, hi)

    def col(section: str, name: str, default: float) -> np.ndarray:
        return values.get(f"{section}.{name}", np.full(n, float(default)))

    init = {k: col("initial", k, sc.initial[k]) for k in SECTION_FIELDS["initial"]}
    factor = {k: col("mismatch", k, 1.0) for k in sc.plant_names}
    base_plant = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    plant = {k: base_plant[k] * factor[k] for k in sc.plant_names}
    gains = {k: col("gains", k, sc.gains[k]) for k in SECTION_FIELDS["gains"]}
    rules = {name: rule.check for name, rule in sc._param_rules("plant").items()}
    _check_range(spec, "mismatch", plant, rules.get, lo)
    _check_range(spec, "gains", gains, lambda k: ">=0" if k in _NONNEG else ">0", lo)
    columns: dict[str, np.ndarray] = {"run": np.arange(lo, hi, dtype=np.int64)}
    columns.update(init)
    columns.update(gains)
    columns.update({f"mismatch_{k}": v for k, v in factor.items()})
    columns.update({f"plant_{k}": v for k, v in plant.items()})
    initial = np.column_stack(
        [init["x0"], init["y0"], np.radians(init["phi0_deg"]), init["v0"], init["omega0"]]
    )
    _check_bound(spec, initial, init, float(sc.sim["bound"]), lo)
    _check_wheel_speed(spec, init, plant, float(sc.sim["wheel_speed_max"]), lo)
    return Inputs(
        initial=initial,
        plant=np.column_stack([plant[k] for k in sc.plant_names]),
        gains=np.column_stack([gains[k] for k in SECTION_FIELDS["gains"]]),
        columns=columns,
    )


def _check_bound(spec: SweepSpec, initial: np.ndarray, init, bound: float, lo: int) -> None:
    """Simulate's rule for starts, per run: a run drawn outside sim.bound is refused in one
    line (it would "diverge" at t = 0, recorded with error_estimate = inf)."""
    hit = outside_bound(initial, bound)
    if hit is None:
        return
    i, j = hit
    name = INITIAL_NAMES[j]
    raise SweepSpecError(
        f"initial.{name}: run {lo + i} starts at {name} = {init[name][i]:.6g}, outside "
        f"sim.bound = {bound:g} (|x|, |y|, |phi| in rad, |v|, |omega|); narrow the "
        "distribution or the grid, or raise sim.bound in [overrides]",
        spec.source,
    )


def _check_wheel_speed(spec: SweepSpec, init, plant, limit: float, lo: int) -> None:
    """Simulate's rule under a wheel speed limit, per run: a start whose wheel speeds exceed
    sim.wheel_speed_max (on the run's plant) is refused in one line naming the run."""
    if not limit:
        return
    speeds = initial_wheel_speeds((init["v0"], init["omega0"]), plant["r"], plant["L"])
    bad = ~(np.maximum(np.abs(speeds[0]), np.abs(speeds[1])) <= limit)
    if bad.any():
        i = int(np.argmax(bad))
        raise SweepSpecError(
            f"initial.v0: run {lo + i} starts at v0 = {init['v0'][i]:.6g}, omega0 = "
            f"{init['omega0'][i]:.6g}, wheel speeds [{speeds[0][i]:.6g}, {speeds[1][i]:.6g}] "
            f"rad/s beyond sim.wheel_speed_max = {limit:g}; narrow the distribution or the "
            "grid, or raise sim.wheel_speed_max in [overrides]",
            spec.source,
        )


def _check_range(spec: SweepSpec, section: str, vals, rule, lo: int = 0) -> None:
    """Every run's value of each parameter obeys its sign rule: ``rule(name)`` is ">0",
    ">=0" or "" (any finite number: a payload's position, the axle offset of a robot other
    than the paper's), the robot file's rule for a plant parameter."""
    for k, v in vals.items():
        check = rule(k) or ""
        bad = ~np.isfinite(v)
        if check == ">0":
            bad |= ~(v > 0)
        elif check == ">=0":
            bad |= ~(v >= 0)
        if np.any(bad):
            i = int(np.argmax(bad))
            what = "plant parameter" if section == "mismatch" else "gain"
            rel = {">0": "> 0", ">=0": ">= 0"}.get(check, "finite")
            raise SweepSpecError(
                f"{section}.{k}: run {lo + i} gives {what} {k} = {v[i]:.6g}, which must be {rel} "
                f"(narrow the distribution)",
                spec.source,
            )


def _batch_kwargs(spec: SweepSpec) -> dict[str, Any]:
    kw = {} if spec.max_step is None else {"step": float(spec.max_step)}
    if spec.accuracy is not None:
        kw["tol_error"] = float(spec.accuracy)
    if spec.settle_band is not None:
        kw["band"] = float(spec.settle_band)
    return kw


def _metrics_columns(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    stacked = np.column_stack(
        [res["final_state"], res["final_error"], res["rms_error"], res["peak_torque"]]
    )
    cols = {name: stacked[:, i] for i, name in enumerate(METRIC_COLUMNS)}
    cols["settling_s"] = res["settling_time"].astype(float)
    cols["peak_wheel_speed"] = res["peak_wheel_speed"].astype(float)
    cols["converged"] = res["converged"].astype(bool)
    cols["diverged"] = res["diverged"].astype(bool)
    cols["outcome"] = np.asarray(res["outcome"], dtype=object)
    for k in OUTCOME_COLUMNS:
        cols[k] = res[k].astype(float)
    cols["error_estimate"] = res["error_estimate"].astype(float)
    cols["final_error_estimate"] = res["final_error_estimate"].astype(float)
    cols["accurate"] = res["accurate"].astype(bool)
    cols["step"] = res["step"].astype(float)
    return cols


def compute_chunk(pl: Plan, lo: int, hi: int, n_threads: int | None = None):
    """The table (``pyarrow.Table``) of runs lo..hi: inputs and metrics."""
    from wmr_sym.run.batch import batch_for

    kw = _batch_kwargs(pl.spec)
    if n_threads is not None:
        kw["n_threads"] = n_threads
    b = batch_for(pl.scenario, **kw)
    inp = pl.chunk(lo, hi)
    X0, P = b.inputs(inp.initial, inp.plant, inp.gains)
    res = b.run_raw(X0, P, pl.spec.tol)
    return arrow_table({**inp.columns, **_metrics_columns(res), **_traction_column(pl, inp, res)})


def _traction_column(pl: Plan, inp: Inputs, res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``traction_ratio``: each run's largest |tau| / r / (mu N) on its plant
    (:mod:`wmr_sym.run.traction`; sim.mu and sim.caster_behind of the base scenario)."""
    from wmr_sym.run.traction import traction_ratios

    sc = pl.scenario
    plant = {k: inp.plant[:, i] for i, k in enumerate(sc.plant_names)}
    ratio = traction_ratios(
        plant, res["peak_torque"], float(sc.sim["mu"]), float(sc.sim["caster_behind"])
    )
    return {"traction_ratio": np.asarray(ratio, dtype=float)}


def _chunk_task(pl: Plan, lo: int, hi: int):
    """One Dask task: one chunk on one worker thread (compiled once per worker process)."""
    return compute_chunk(pl, lo, hi, n_threads=1)


class _NoBar:
    """The progress bar when it is off (tqdm is not imported)."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, n: int = 1) -> None:
        return None

    def set_description(self, desc: str) -> None:
        return None


def _progress(total: int, enabled: bool, initial: int = 0):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(
        total=total, initial=initial, unit="run", desc="sweep", disable=not enabled, file=sys.stderr
    )


def _meta(pl: Plan) -> dict[str, Any]:
    import casadi as ca

    from wmr_sym.model.loader import VERSION
    from wmr_sym.run.batch import MAX_REFINE, batch_for

    b = batch_for(pl.scenario, **_batch_kwargs(pl.spec))
    return {
        "spec": pl.spec.canonical(),
        "scenario": pl.scenario.to_dict(),
        "integrator": {
            "method": "rodas4",
            "dt_output": b.dt,
            "step": b.max_step,
            "tol_error": b.tol_error,
            "max_refine": MAX_REFINE,
            "error_estimate": "max over the output times of |x(h) - x(2h)| / max(1, |x|) "
            "over [x, y, phi, v, omega] (final_error_estimate: at t_final, absolute); on a "
            "kinked run (peak torque at tau_max, or a wheel near its speed limit) 4 x the "
            "larger of its last two doublings; inf for a diverged run (accurate: the "
            "divergence confirmed at two steps)",
            "tol_trajectory": "the sweep's tol (outcome tolerance)",
        },
        "chunk": pl.spec.chunk,
        "wmr_sym": VERSION,
        "casadi": ca.__version__,
    }


# --------------------------------------------------------------------------------------
# Guarded work: the estimate printed before a sweep or study, and the refusal above it
# --------------------------------------------------------------------------------------
MAX_RUNS = 10_000_000  # more runs than this need ``--yes`` (API: ``yes=True``)
MAX_SECONDS = 3600.0  # so does an estimate above an hour
#: core-seconds per run and RODAS4 step of the compiled batch (its doubled-step twin, the
#: metrics and the bookkeeping included), measured on this project's 2-core machine at a
#: load of about 4: 2000 paper runs of 222 steps took 365-378 us of CPU per run on one or
#: two threads (1.7e-6 per run-step). A constant, not a calibration: the estimate is an
#: order of magnitude.
RUN_STEP_CORE_S = 1.7e-6
_SCHEDULE_SPAN = 100.0  # s: longer runs are counted by extrapolating the steps at H


@dataclass(frozen=True)
class Work:
    """The size of a sweep or study before it starts: runs x RODAS4 steps, and seconds."""

    runs: int
    run_steps: int
    seconds: float
    cores: int

    def line(self, what: str = "sweep") -> str:
        hours = f", {self.seconds / 3600:.3g} h" if self.seconds >= 3600 else ""
        return (
            f"{what}: {self.runs:,} runs x {self.run_steps / max(self.runs, 1):,.0f} steps = "
            f"{self.run_steps:.3g} run-steps, about {self.seconds:.3g} s{hours} on "
            f"{self.cores} core(s) (compiling not included)"
        )


def _steps_per_run(pl: Plan) -> int:
    from wmr_sym.integrate.rosenbrock import DEFAULT_STEP, cached_schedule

    t_final = float(pl.scenario.sim["t_final"])
    H = float(pl.spec.max_step or DEFAULT_STEP)
    steps = len(cached_schedule(min(t_final, _SCHEDULE_SPAN), H))
    return steps + max(0, math.ceil((t_final - _SCHEDULE_SPAN) / H))


def estimate(plans: list[Plan] | Plan) -> Work:
    """Runs x steps (from each plan's schedule) and the seconds they take at
    :data:`RUN_STEP_CORE_S` on this machine's cores."""
    from wmr_sym.run.batch import n_cores

    plans = [plans] if isinstance(plans, Plan) else list(plans)
    runs = sum(pl.n for pl in plans)
    run_steps = sum(pl.n * _steps_per_run(pl) for pl in plans)
    cores = n_cores()
    return Work(runs, run_steps, run_steps * RUN_STEP_CORE_S / cores, cores)


def guard(work: Work, yes: bool, what: str = "sweep", source: str = "") -> None:
    """Refuse, in one line, work above :data:`MAX_RUNS` runs or :data:`MAX_SECONDS`
    unless ``yes``."""
    if yes or (work.runs <= MAX_RUNS and work.seconds <= MAX_SECONDS):
        return
    raise SweepSpecError(
        f"{what}: {work.runs:,} runs, about {work.seconds:.3g} s ({work.seconds / 3600:.3g} h) "
        f"on {work.cores} core(s): above the guard ({MAX_RUNS:.0e} runs or "
        f"{MAX_SECONDS / 3600:g} h); pass --yes (API: yes=True) to run it",
        source,
    )


def _bounds(n: int, chunk: int):
    """The chunks (lo, hi), generated (a billion runs need no list of them)."""
    return ((lo, min(n, lo + chunk)) for lo in range(0, n, chunk))


def run_sweep(
    spec_path: str | Path | SweepSpec,
    out_path: str | Path | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    resume: bool = False,
    yes: bool = False,
):
    """Run a sweep spec, chunk by chunk.

    Before any run the work is estimated (:func:`estimate`: runs x steps, seconds; printed
    on stderr with the progress bar or with an output file) and refused above :data:`MAX_RUNS` runs or an hour
    unless ``yes`` (:func:`guard`).

    With ``out_path`` every finished chunk is written to ``<out>.parts/`` and the chunks
    are streamed into the output file at the end (memory does not grow with the number
    of runs); the file is returned as a path. ``resume=True`` keeps the chunks an
    interrupted run finished (same spec), giving the same file as an uninterrupted run.
    Without ``out_path`` the whole ``pyarrow.Table`` is returned (small sweeps).

    ``scheduler``: None runs here on all cores (:mod:`wmr_sym.run.batch`); ``"local"`` starts a
    two-worker Dask LocalCluster; any other string is a Dask scheduler address
    (``tcp://host:8786``). Same spec and seed give the same table and the same file bytes.
    """
    scheduler_address(scheduler)  # a malformed address: one line, before anything else
    spec = load_spec(spec_path) if not isinstance(spec_path, SweepSpec) else spec_path
    if runs_car_loop(spec.robot):  # a car-like robot: its own loop, run by run
        from wmr_sym.run.car import car_sweep_rows

        try:
            rows = car_sweep_rows(spec, lambda s: plan(s).columns, progress, scheduler, resume)
        except ScenarioError as exc:
            raise SweepSpecError(f"{exc} (car-like robot {spec.robot})", spec.source) from None
        import pyarrow as pa

        table = pa.table(rows)
        return table if out_path is None else write_table(table, out_path)
    if out_path is None:
        pl = _guarded_plan(spec, yes, progress)
        import pyarrow as pa

        tables: dict[int, Any] = {}
        bounds = list(_bounds(pl.n, max(1, spec.chunk)))
        _compute(pl, bounds, scheduler, progress, lambda lo, t: tables.__setitem__(lo, t))
        table = pa.concat_tables([tables[lo] for lo, _ in bounds])
        meta = json.dumps(_meta(pl), sort_keys=True)
        return table.replace_schema_metadata({"wmr_sym.run.sweep": meta})
    out, fmt = output_format(out_path)  # the output is checked, then locked, before any work
    with exclusive(out, "--out", "another sweep"):  # the file, its .parts and .tmp
        pl = _guarded_plan(spec, yes, True)
        chunk = max(1, spec.chunk)
        try:
            parts = Parts(out, fmt, _meta(pl), resume)
        except ForeignChunksError as exc:  # the chunks of another spec: the spec's error
            raise SweepSpecError(str(exc)) from None
        if resume:  # a damaged chunk is found now, not at the join after every other one
            parts.drop_damaged(_bounds(pl.n, chunk))
        done = sum(hi - lo for lo, hi in _bounds(pl.n, chunk) if parts.done(lo))
        todo = ((lo, hi) for lo, hi in _bounds(pl.n, chunk) if not parts.done(lo))
        parts.stream(_bounds(pl.n, chunk))
        try:
            _compute(pl, todo, scheduler, progress, parts.write, done=done)
            parts.join(_bounds(pl.n, chunk))
        finally:
            parts.abandon()
    return out


def _guarded_plan(spec: SweepSpec, yes: bool, show: bool) -> Plan:
    """The spec's plan, its work estimated (printed on stderr when ``show``) and guarded;
    the compiled-library cache folder is checked first (the batch compiles into it)."""
    from wmr_sym.integrate.compiled import cache_dir

    cache_dir()
    pl = plan(spec)
    work = estimate(pl)
    guard(work, yes, "sweep", spec.source)
    if show:
        print(work.line("sweep"), file=sys.stderr)
    return pl


def _compute(pl: Plan, bounds, scheduler, progress: bool, sink, done: int = 0) -> None:
    """Compute the chunks ``bounds`` and hand each finished table to ``sink(lo, table)``."""
    with _progress(pl.n, progress, done) as bar:
        jobs = ((pl, lo, hi) for lo, hi in bounds)
        _compute_jobs(jobs, scheduler, lambda _pl, lo, table: sink(lo, table), bar)


def run_plans(
    plans, scheduler: str | None, sink, progress: bool = True, desc: str = "sweep"
) -> None:
    """Every chunk of several plans (e.g. one per structure: variant x point x tau_max) through
    one scheduler connection and one progress bar; ``sink(i, lo, table)`` gets each finished
    chunk of ``plans[i]`` (in order when local, as they finish on Dask)."""
    plans = list(plans)
    index = {id(pl): i for i, pl in enumerate(plans)}
    jobs = ((pl, lo, hi) for pl in plans for lo, hi in _bounds(pl.n, max(1, pl.spec.chunk)))
    with _progress(sum(pl.n for pl in plans), progress) as bar:
        bar.set_description(desc)
        _compute_jobs(jobs, scheduler, lambda pl, lo, table: sink(index[id(pl)], lo, table), bar)


def _compute_jobs(jobs, scheduler, sink, bar) -> None:
    """Compute the chunks ``jobs`` ((plan, lo, hi), ...): here, or on Dask; ``sink(pl, lo, table)``."""
    if scheduler is None:  # one chunk at a time: two in flight (a thread making the next
        # chunk's Python beside the driver) took 1-10 % more CPU at load 5-7, no less wall
        for pl, lo, hi in jobs:
            sink(pl, lo, compute_chunk(pl, lo, hi))
            bar.update(hi - lo)
        return
    _compute_dask(jobs, scheduler, sink, bar)


def _compute_dask(jobs, scheduler: str, sink, bar) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - dask is an optional dependency
        raise SweepSpecError(
            f"--scheduler = {scheduler!r}: needs dask.distributed ({exc}); "
            "pip install 'wmr-sym[sweep]'"
        ) from None
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT)
    try:
        scattered: dict[int, Any] = {}  # each plan sent to the workers once
        window = 4 * max(2, len(client.scheduler_info().get("workers", {})))
        futures: dict[Any, tuple[Plan, int, int]] = {}
        queue = iter(jobs)

        def submit() -> bool:
            nxt = next(queue, None)
            if nxt is None:
                return False
            pl, lo, hi = nxt
            if id(pl) not in scattered:
                scattered[id(pl)] = client.scatter(pl, broadcast=True)
            fut = client.submit(_chunk_task, scattered[id(pl)], lo, hi, pure=False)
            futures[fut] = nxt
            ac.add(fut)
            return True

        ac = as_completed()
        for _ in range(window):
            if not submit():
                break
        for fut in ac:  # a bounded window of tasks in flight: memory stays flat
            pl, lo, hi = futures.pop(fut)
            sink(pl, lo, fut.result())
            bar.update(hi - lo)
            submit()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
