"""Parameter sweeps and Monte-Carlo studies: many closed-loop runs from one TOML spec.

A sweep spec names a base scenario and says how the runs differ from it::

    base = "paper"        # built-in scenario or TOML path (relative to this file)
    runs = 1000           # random draws (per grid point, when there are grid fields)
    seed = 1              # same seed, same runs, byte-identical output file
    tol = 1e-3            # converged: every |final error| < tol (phi~ wrapped)
    # optional: variant = "kanayama", point = "com", chunk = 250 (runs per Dask task),
    #           max_step = 2e-3 (largest RK4 step, s), description = "..."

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

Every run is recorded (inputs and metrics) in a Parquet (``.parquet``/``.pq``) or CSV
file; the runs are computed by :mod:`wmr_sym.batch` (compiled RK4, all cores), or on a
Dask cluster in chunks of many runs per task. The results are the same either way.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym import PARAM_NAMES
from wmr_sym.scenario import ScenarioError, read_toml

SECTION_FIELDS: dict[str, tuple[str, ...]] = {
    "initial": ("x0", "y0", "phi0_deg", "v0", "omega0"),
    "mismatch": PARAM_NAMES,
    "gains": ("k_x", "k_y", "k_phi", "K_1", "K_2"),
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
    "description": str,
    "name": str,
}
DEFAULT_CHUNK = 250  # runs per Dask task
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
    args: tuple[float, ...]

    @property
    def label(self) -> str:
        return f"{self.section}.{self.name}"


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
    name: str = ""
    description: str = ""
    source: str = ""

    @property
    def grid_fields(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if f.kind == "grid")

    @property
    def n_runs(self) -> int:
        return self.runs * math.prod(len(f.args) for f in self.grid_fields)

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
            "overrides": self.overrides,
            "fields": {f.label: {"kind": f.kind, "args": list(f.args)} for f in self.fields},
        }


def _fail(source: str, where: str, why: str) -> SweepSpecError:
    return SweepSpecError(f"{where}: {why}", source)


def _number(value: Any, where: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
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
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise _fail(source, f"{where}.linspace", f"count {count!r} must be an integer >= 1")
        return Field(section, name, "grid", tuple(np.linspace(lo, hi, count).tolist()))
    raise _fail(
        source,
        where,
        f"{value!r}: expected a number, {{dist = ...}}, {{values = [...]}} or {{linspace = [...]}}",
    )


def parse_spec(doc: dict[str, Any], source: str = "", name: str = "") -> SweepSpec:
    """A validated :class:`SweepSpec` from parsed TOML; SweepSpecError names the bad field."""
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
        ok = isinstance(value, want) and not isinstance(value, bool)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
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
    for key in ("chunk",):
        if key in top and top[key] < 1:
            raise _fail(source, key, f"{top[key]} must be >= 1")
    for key in ("tol", "max_step"):
        if key in top and not top[key] > 0:
            raise _fail(source, key, f"{top[key]} must be > 0")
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
        name=top.get("name", name),
        description=top.get("description", ""),
        source=source,
    )


def builtin_spec_dir() -> Path:
    from wmr_sym.scenario import builtin_dir

    return builtin_dir()


def load_spec(path: str | Path) -> SweepSpec:
    """Read a sweep spec: a TOML path, or the name of a built-in ``sweep_*.toml``."""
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
# The runs
# --------------------------------------------------------------------------------------
@dataclass
class Plan:
    """Every run's inputs: the scenario-level arrays batch.py takes, and the table columns."""

    spec: SweepSpec
    scenario: Any  # the validated base Scenario (with overrides, variant, point)
    initial: np.ndarray  # n x 5, phi in rad
    plant: np.ndarray  # n x 7
    gains: np.ndarray  # n x 5
    columns: dict[str, np.ndarray]


def plan(spec: SweepSpec) -> Plan:
    """Draw (or enumerate) every run's inputs; checks that each lies in the physical range."""
    from wmr_sym.sim import prepare

    try:
        sc = prepare(spec.base, spec.variant, spec.point, spec.overrides, origin="[overrides]")
    except ScenarioError as exc:
        raise SweepSpecError(f"base = {spec.base!r}: {exc}", spec.source) from None
    n = spec.n_runs
    grids = spec.grid_fields
    # grid points: the product, the last grid field fastest; random repetitions innermost
    axes = [np.asarray(f.args) for f in grids]
    mesh = np.meshgrid(*axes, indexing="ij") if axes else []
    grid_values = {
        f.label: np.repeat(m.ravel(), spec.runs) for f, m in zip(grids, mesh, strict=True)
    }
    rng = np.random.default_rng(spec.seed)
    values: dict[str, np.ndarray] = {}
    for f in spec.fields:
        if f.kind == "fixed":
            values[f.label] = np.full(n, f.args[0])
        elif f.kind == "normal":
            values[f.label] = rng.normal(f.args[0], f.args[1], n)
        elif f.kind == "uniform":
            values[f.label] = rng.uniform(f.args[0], f.args[1], n)
        else:
            values[f.label] = grid_values[f.label]

    def col(section: str, name: str, default: float) -> np.ndarray:
        return values.get(f"{section}.{name}", np.full(n, float(default)))

    init = {k: col("initial", k, sc.initial[k]) for k in SECTION_FIELDS["initial"]}
    factor = {k: col("mismatch", k, 1.0) for k in sc.plant_names}
    base_plant = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    plant = {k: base_plant[k] * factor[k] for k in sc.plant_names}
    gains = {k: col("gains", k, sc.gains[k]) for k in SECTION_FIELDS["gains"]}
    _check_range(spec, "mismatch", plant, lambda k: k == "d")
    _check_range(spec, "gains", gains, lambda k: k in _NONNEG)
    columns: dict[str, np.ndarray] = {"run": np.arange(n, dtype=np.int64)}
    columns.update(init)
    columns.update(gains)
    columns.update({f"mismatch_{k}": v for k, v in factor.items()})
    columns.update({f"plant_{k}": v for k, v in plant.items()})
    initial = np.column_stack(
        [init["x0"], init["y0"], np.radians(init["phi0_deg"]), init["v0"], init["omega0"]]
    )
    return Plan(
        spec=spec,
        scenario=sc,
        initial=initial,
        plant=np.column_stack([plant[k] for k in sc.plant_names]),
        gains=np.column_stack([gains[k] for k in SECTION_FIELDS["gains"]]),
        columns=columns,
    )


def _check_range(spec: SweepSpec, section: str, vals: dict[str, np.ndarray], nonneg) -> None:
    for k, v in vals.items():
        bad = ~(v >= 0) if nonneg(k) else ~(v > 0)
        bad |= ~np.isfinite(v)
        if np.any(bad):
            i = int(np.argmax(bad))
            what = "plant parameter" if section == "mismatch" else "gain"
            rel = ">= 0" if nonneg(k) else "> 0"
            raise SweepSpecError(
                f"{section}.{k}: run {i} gives {what} {k} = {v[i]:.6g}, which must be {rel} "
                f"(narrow the distribution)",
                spec.source,
            )


def _batch_kwargs(spec: SweepSpec) -> dict[str, Any]:
    return {} if spec.max_step is None else {"max_step": float(spec.max_step)}


def _chunk_task(scenario, batch_kwargs: dict, X0: np.ndarray, P: np.ndarray, tol: float):
    """One Dask task: many runs on one worker thread (compiled once per worker process)."""
    from wmr_sym.batch import batch_for

    return batch_for(scenario, n_threads=1, **batch_kwargs).run_raw(X0, P, tol)


def _metrics_columns(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    stacked = np.column_stack(
        [res["final_state"], res["final_error"], res["rms_error"], res["peak_torque"]]
    )
    cols = {name: stacked[:, i] for i, name in enumerate(METRIC_COLUMNS)}
    cols["converged"] = res["converged"].astype(bool)
    cols["diverged"] = res["diverged"].astype(bool)
    cols["substeps"] = res["substeps"].astype(np.int64)
    return cols


def _progress(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="run", desc="sweep", disable=not enabled, file=sys.stderr)


def compute(pl: Plan, scheduler: str | None = None, progress: bool = True) -> dict[str, np.ndarray]:
    """Run every run of the plan: here on all cores, or on a Dask cluster."""
    from wmr_sym.batch import batch_for

    spec = pl.spec
    b = batch_for(pl.scenario, **_batch_kwargs(spec))
    X0, P = b.inputs(pl.initial, pl.plant, pl.gains)
    n = X0.shape[0]
    if scheduler is None:
        parts = []
        step = max(b.chunk * b.n_threads, 1)
        with _progress(n, progress) as bar:
            for lo in range(0, n, step):
                parts.append(b.run_raw(X0[lo : lo + step], P[lo : lo + step], spec.tol))
                bar.update(min(step, n - lo))
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return _compute_dask(pl, X0, P, scheduler, progress)


def _compute_dask(pl: Plan, X0, P, scheduler: str, progress: bool) -> dict[str, np.ndarray]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - dask is an optional dependency
        raise SweepSpecError(
            f"--scheduler = {scheduler!r}: needs dask.distributed ({exc}); "
            "pip install 'wmr-sym[sweep]'"
        ) from None
    spec = pl.spec
    n, step = X0.shape[0], spec.chunk
    bounds = [(lo, min(n, lo + step)) for lo in range(0, n, step)]
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT)
    try:
        kw = _batch_kwargs(spec)
        sc = client.scatter(pl.scenario, broadcast=True)
        futures = {
            client.submit(_chunk_task, sc, kw, X0[lo:hi], P[lo:hi], spec.tol, pure=False): (lo, hi)
            for lo, hi in bounds
        }
        parts: dict[int, dict] = {}
        with _progress(n, progress) as bar:
            for fut in as_completed(futures):
                lo, hi = futures[fut]
                parts[lo] = fut.result()
                bar.update(hi - lo)
        ordered = [parts[lo] for lo, _ in bounds]
        return {k: np.concatenate([p[k] for p in ordered]) for k in ordered[0]}
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _table(pl: Plan, res: dict[str, np.ndarray], meta: dict[str, Any]):
    import pyarrow as pa

    cols = {**pl.columns, **_metrics_columns(res)}
    table = pa.table(cols)
    return table.replace_schema_metadata({"wmr_sym.sweep": json.dumps(meta, sort_keys=True)})


def _meta(pl: Plan) -> dict[str, Any]:
    import casadi as ca

    from wmr_sym import __version__
    from wmr_sym.batch import batch_for

    b = batch_for(pl.scenario, **_batch_kwargs(pl.spec))
    return {
        "spec": pl.spec.canonical(),
        "scenario": pl.scenario.to_dict(),
        "integrator": {
            "method": "rk4",
            "dt_output": b.dt,
            "substeps_min": b.substeps,
            "startup_s": b.startup,
            "startup_step": b.startup_step,
            "stability": b.stability,
        },
        "wmr_sym": __version__,
        "casadi": ca.__version__,
    }


def write_table(table, out_path: str | Path) -> Path:
    """Write Parquet (``.parquet``/``.pq``) or CSV (``.csv``), chosen by extension."""
    out = Path(out_path)
    ext = out.suffix.lower()
    if ext not in (".parquet", ".pq", ".csv"):
        raise ValueError(
            f"--out {out}: unknown extension {ext or '(none)'}; use .parquet, .pq or .csv"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".csv":
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, str(out))
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, str(out), compression="zstd")
    return out


def run_sweep(
    spec_path: str | Path,
    out_path: str | Path | None = None,
    scheduler: str | None = None,
    progress: bool = True,
):
    """Run a sweep spec; returns a ``pyarrow.Table`` (one row per run), written to ``out_path``.

    ``scheduler``: None runs here on all cores (:mod:`wmr_sym.batch`); ``"local"`` starts a
    two-worker Dask LocalCluster; any other string is a Dask scheduler address
    (``tcp://host:8786``). Same spec and seed give the same table and the same file bytes.
    """
    spec = load_spec(spec_path) if not isinstance(spec_path, SweepSpec) else spec_path
    pl = plan(spec)
    res = compute(pl, scheduler, progress)
    table = _table(pl, res, _meta(pl))
    if out_path is not None:
        write_table(table, out_path)
    return table


# --------------------------------------------------------------------------------------
# Command line (registered by wmr_sym.cli)
# --------------------------------------------------------------------------------------
def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """``wmr-sym sweep SPEC --out FILE [--scheduler ADDRESS|local] [--no-progress]``."""
    p = subparsers.add_parser(
        "sweep",
        help="many runs from a sweep spec (Monte Carlo or grid) -> Parquet/CSV",
        description="Run every closed loop of a sweep spec (TOML: base scenario, runs, seed, "
        "distributions or grids of initial state, plant mismatch and gains) and write one row "
        "per run (inputs and metrics).",
    )
    p.add_argument(
        "spec",
        metavar="SPEC",
        help="sweep spec TOML (or a built-in: sweep_paper_mc, sweep_gains_grid)",
    )
    p.add_argument(
        "--out", type=Path, required=True, metavar="FILE", help="output .parquet/.pq or .csv"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="run on a Dask cluster: a scheduler address, or 'local' for a 2-worker LocalCluster",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=sweep_command)
    return p


def sweep_command(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = Path(args.out)
    if out.suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise SweepSpecError(f"--out {out}: unknown extension; use .parquet, .pq or .csv")
    try:
        table = run_sweep(args.spec, None, args.scheduler, progress=not args.no_progress)
    except OSError as exc:  # a scheduler that cannot be reached
        raise SweepSpecError(f"--scheduler {args.scheduler}: {exc}") from None
    try:
        write_table(table, out)
    except OSError as exc:
        raise SweepSpecError(f"cannot write {out}: {exc.strerror or exc}") from None
    n = table.num_rows
    conv = int(np.sum(table.column("converged").to_numpy(zero_copy_only=False)))
    div = int(np.sum(table.column("diverged").to_numpy(zero_copy_only=False)))
    dt = time.perf_counter() - t0
    print(f"{n} runs ({conv} converged, {div} diverged) in {dt:.1f} s -> {out}")
    return 0


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """``wmr-sym bench [--json] [--small]``."""
    p = subparsers.add_parser(
        "bench",
        help="time-to-solution: sympy+scipy vs CasADi VM vs compiled, batch throughput",
        description="Benchmark the paper run at final-state accuracy 1e-6 (see wmr_sym.bench).",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--small", action="store_true", help="a quick, small benchmark")
    p.set_defaults(func=bench_command)
    return p


def bench_command(args: argparse.Namespace) -> int:
    from wmr_sym.bench import format_table, run_bench

    res = run_bench(small=args.small, progress=not args.json)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(format_table(res))
    return 0
