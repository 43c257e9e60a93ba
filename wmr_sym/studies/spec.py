"""Study specs: the built-in studies as data, and the classification of a run's outcome.

A study is a TOML file in this folder (``roa``, ``torque``, ``mismatch``): a sweep spec
(``[sweep]``, the format of docs/sweep-format.md), the structures it runs over
(``variants`` x ``points`` x ``tau_max`` x ``wheel_speed_max``) and named cases (``[case.NAME]``, each a partial
sweep spec merged onto ``[sweep]``, which may narrow the structures); ``[small]`` is
merged onto the whole file by ``--small`` (a coarse grid). :func:`load_study` reads and
checks one (the outcome classes are :mod:`wmr_sym.run.outcome`'s);
:func:`read_table` and its helpers read a study's table back (the report and figures).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym.model import checks
from wmr_sym.run.outcome import (  # noqa: F401 (OUTCOMES: figures)
    DEFAULT_DIVERGED_ERROR,
    OUTCOMES,
    SETTLE_BAND,
)
from wmr_sym.run.sweep import SweepSpec, parse_spec

STUDY_NAMES = ("roa", "torque", "mismatch")
#: what the study-level keys mean (a case may set the first five for itself)
STUDY_KEYS = {
    "label": "the case's name in figures and tables",
    "variants": "control laws",
    "points": "tracked points",
    "tau_max": "per-wheel torque limits, N m (0 = none)",
    "wheel_speed_max": "per-wheel speed limits, rad/s (sim.wheel_speed_max; 0 = none)",
    "title": "the study's title",
    "diverged_error": "m: a final position error above it is diverged",
    "limit": "N m: the torque limit of the laws x criteria table and of the NMPC rows",
    "wheel_limit": "rad/s: the wheel speed limit (sim.wheel_speed_max) of the laws x criteria "
    "table and of the NMPC rows (0 = none)",
    "settle_band": "m: settled once the position error stays below it (every row: the batch's, "
    "the CVODES-redone ones, the laws table; default: the [sweep] table's, else 0.01)",
    "only": "the cases to run (default: all)",
    "map_x": "roa: the column of a case's maps' horizontal axis (default phi_err0_deg; "
    "e0_along, e0_lateral, v0, omega0)",
    "map_y": "roa: the column of a case's maps' vertical axis (default e0_along)",
    "lyapunov_samples": "roa: seeded samples of the state per Lyapunov level-set search",
    "paper_on_map": "roa: true when Section V's start lies on the case's maps (marked)",
    "basins": "true: class each row by its attractor, not by its final window "
    "(wmr_sym.studies.basins: converged, offset, limit_cycle, diverged or undetermined "
    "after extending the run up to 2 x t_final)",
    "laws_table": "true: write the laws x criteria table (laws.csv) on the paper scenario",
    "nmpc_cases": "table case = scenario: NMPC runs added to those cases (when the schema has "
    "the variant), at tau_max = limit and wheel_speed_max = wheel_limit",
    "car": "the study on a car-like (1,1) robot (--robot CAR; wmr_sym.studies.car_study): "
    "its [car.sweep] spec (base scenario, overrides, [initial] grid), [car.mismatch] "
    "parameter = factors, cap (x t_final), samples, proof_boxes, gains",
    "nmpc_draws": "table case = count: NMPC runs on the first count runs of that case, each "
    "with the run's drawn plant (the same mismatch as the laws' rows of that run), at "
    "tau_max = limit and wheel_speed_max = wheel_limit",
}


class StudyError(checks.InputError):
    """A study name, file or output the study cannot use; one line naming it (exit 2)."""


# --------------------------------------------------------------------------------------
# The study files
# --------------------------------------------------------------------------------------
def study_dir() -> Path:
    """Folder of the built-in study files (this module's own folder)."""
    return Path(__file__).resolve().parent


@dataclass(frozen=True)
class Structure:
    """One sweep of a study: a case at one variant, tracked point, torque limit and wheel
    speed limit."""

    case: str
    label: str
    variant: str
    point: str
    tau_max: float  # N m, 0 = none
    spec: SweepSpec
    wheel_speed_max: float = 0.0  # rad/s, 0 = none

    @property
    def settle_band(self) -> float:
        """m: the settle band of this sweep's rows, the batch's and the redone ones alike
        (its spec's ``settle_band``: the study's, else its ``[sweep]`` table's, else
        outcome.SETTLE_BAND)."""
        band = self.spec.settle_band
        return SETTLE_BAND if band is None else float(band)


@dataclass(frozen=True)
class Study:
    """A parsed study file (after ``--small`` when ``small``)."""

    name: str
    small: bool
    doc: dict[str, Any]
    structures: tuple[Structure, ...]
    source: str
    robot: str | None = None  # every case on this robot (Study.on_robots), None: the scenario's
    plant_robot: str | None = None

    @property
    def title(self) -> str:
        return str(self.doc.get("title", self.name))

    @property
    def tol(self) -> float:
        return float(self.doc["sweep"].get("tol", 1e-3))

    @property
    def settle_band(self) -> float:
        """m: the study's settle band (``settle_band``, else its ``[sweep]`` table's, as its
        structures take it; default outcome.SETTLE_BAND): the laws table's."""
        return float(self.doc.get("settle_band", self.doc["sweep"].get("settle_band", SETTLE_BAND)))

    @property
    def diverged_error(self) -> float:
        return float(self.doc.get("diverged_error", DEFAULT_DIVERGED_ERROR))

    def get(self, key: str, default: Any = None) -> Any:
        return self.doc.get(key, default)

    def on_robots(self, robot: str | None, plant_robot: str | None = None) -> Study:
        """The study with every sweep run on ``robot`` (and ``plant_robot``): see
        :meth:`wmr_sym.loop.scenario.Scenario.with_robots`."""
        moved = tuple(
            replace(st, spec=replace(st.spec, robot=robot, plant_robot=plant_robot))
            for st in self.structures
        )
        return replace(self, structures=moved, robot=robot, plant_robot=plant_robot)


@dataclass
class StudyRun:
    """What :func:`wmr_sym.studies.study.run_study` wrote."""

    out: Path
    table: Path
    summary: Path
    figures: list[Path]
    n_runs: int
    runs_s: float  # wall time of the runs, s
    total_s: float  # wall time of the whole study (runs, extra simulations, report), s


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """``a`` with ``b`` merged in, tables recursively (b wins)."""
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def check_name(name: str) -> str:
    """The study name, or StudyError naming it."""
    if name not in STUDY_NAMES:
        raise StudyError(
            f"study = {name!r}: unknown study; expected one of {', '.join(STUDY_NAMES)}"
        )
    return name


def _limits(case: dict[str, Any], doc: dict[str, Any]) -> list[tuple[float, float]]:
    """The (tau_max, wheel_speed_max) pairs a case runs at: every torque limit x every wheel
    speed limit of the case (else of the study; default [0]: none)."""
    taus = case.get("tau_max", doc.get("tau_max", [0.0]))
    wheels = case.get("wheel_speed_max", doc.get("wheel_speed_max", [0.0]))
    return [(float(t), float(w)) for t in taus for w in wheels]


def load_study(name: str, small: bool = False) -> Study:
    """The built-in study ``name`` (``roa``, ``torque``, ``mismatch``), ``--small`` applied."""
    from wmr_sym.loop.scenario import read_toml

    path = study_dir() / f"{check_name(name)}.toml"
    source = f"built-in study {name}"
    doc = read_toml(path, source, "study file")
    if small:
        doc = _merge(doc, doc.get("small", {}))
    doc.pop("small", None)
    unknown = set(doc) - set(STUDY_KEYS) - {"sweep", "case"}
    if unknown:
        raise StudyError(f"{source}: {sorted(unknown)[0]}: unknown key", source)
    cases = doc.get("case", {})
    only = doc.get("only", list(cases))
    structures = []
    for cname in only:
        if cname not in cases:
            raise StudyError(f"{source}: only = {cname!r}: no [case.{cname}]", source)
        case = dict(cases[cname])
        sweep_doc = _merge(doc["sweep"], {k: v for k, v in case.items() if k not in STUDY_KEYS})
        spec = parse_spec(sweep_doc, f"{source}: case.{cname}", name=f"{name}-{cname}")
        for variant in case.get("variants", doc.get("variants", ["kanayama"])):
            for point in case.get("points", doc.get("points", ["com"])):
                for tau, wheel in _limits(case, doc):
                    overrides = {**spec.overrides, "tau_max": tau}
                    if wheel:
                        overrides["wheel_speed_max"] = wheel
                    s = replace(
                        spec, variant=variant, point=point, overrides=overrides,
                        settle_band=doc.get("settle_band", spec.settle_band),  # batch rows too
                    )  # fmt: skip
                    label = str(case.get("label", cname))
                    structures.append(Structure(cname, label, variant, point, tau, s, wheel))
    _check_equal_limits(doc, structures, source)
    return Study(name, small, doc, tuple(structures), source)


def _check_equal_limits(doc: dict[str, Any], structures: list[Structure], source: str) -> None:
    """A study that puts NMPC rows beside the laws' rows of its cases (``nmpc_cases``,
    ``nmpc_draws``) compares them: every case must then run under the NMPC's limits
    (``limit``, ``wheel_limit``), or the comparison is not on equal terms."""
    if not (doc.get("nmpc_cases") or doc.get("nmpc_draws")):
        return
    want = (float(doc.get("limit", 20.0)), float(doc.get("wheel_limit", 0.0)))
    for st in structures:
        got = (float(st.tau_max), float(st.wheel_speed_max))
        if got != want:
            raise StudyError(
                f"{source}: case.{st.case}: tau_max, wheel_speed_max = {got[0]:g}, {got[1]:g}: "
                f"its laws must run under the NMPC's limit, wheel_limit = {want[0]:g}, "
                f"{want[1]:g} (equal comparisons)",
                source,
            )


# --------------------------------------------------------------------------------------
# Reading the table back; the report
# --------------------------------------------------------------------------------------
def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """A study table (Parquet or CSV) as numpy columns."""
    p = Path(path)
    if p.suffix == ".csv":
        import pyarrow.csv as pacsv

        t = pacsv.read_csv(str(p))
    else:
        import pyarrow.parquet as pq

        t = pq.read_table(str(p))
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def groups(
    data: dict[str, np.ndarray], keys: tuple[str, ...]
) -> Iterator[tuple[tuple, np.ndarray]]:
    """``(values, mask)`` per distinct combination of the ``keys`` columns, in first-seen order."""
    combos = list(dict.fromkeys(zip(*(data[k].tolist() for k in keys), strict=True)))
    for combo in combos:
        mask = np.ones(len(data[keys[0]]), bool)
        for k, v in zip(keys, combo, strict=True):
            mask &= data[k] == v
        yield combo, mask


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table; floats in 4 significant digits."""

    def cell(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return "—" if not np.isfinite(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def tau_label(tau: float) -> str:
    """A torque limit as text: ``20 N·m`` or ``none``."""
    return "none" if not tau else f"{tau:g} N·m"
