"""Scenarios: a closed-loop run described in TOML, validated before anything is integrated.

Every field, its unit, rule and default is listed in ``docs/scenario-format.md``, which
``python -m wmr_sym.app.formats`` renders from :data:`SCHEMA`, :data:`REFERENCE_SCHEMA` and
:data:`DEFAULTS` below (the rules this module validates with). Missing fields take the
values of the paper's Section V (Table I, the printed gains, a 20 s run). Units are SI;
angles in files and in ``--set`` are in **degrees** and say so in their name
(``phi0_deg``); everything the simulator returns is in radians.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from wmr_sym.loop.controllers import LAWS, NAMES, REGISTRY
from wmr_sym.loop.errors import ScenarioError
from wmr_sym.loop.sampled_path import load_csv
from wmr_sym.loop.tuning import tuned
from wmr_sym.model.checks import is_number, plain, sign_problem
from wmr_sym.model.loader import (
    PAPER_ROBOT,
    PARAM_NAMES,
    RobotError,
    manifest,
    parameter_info,
    parameters,
    robots,
)

#: the registered controllers (:mod:`wmr_sym.loop.controllers`)
VARIANTS = NAMES
#: the variants that are a closed-form control law (the batch and sweeps run these only)
LAW_VARIANTS = LAWS
POINTS = ("com", "axle")
REFERENCE_KINDS = ("unicycle", "line", "figure8", "csv")
INTEGRATORS = ("auto", "cvodes", "idas", "rodas4")  # see wmr_sym.run.sim.simulate
MAX_POINTS = 1_000_000  # largest output grid a scenario may ask for
MAX_INTERVALS = 1000  # longest NMPC horizon, in sampling periods
#: the loosest integrator tolerance a validated run accepts (abstol, reltol, simulate's
#: accuracy, a sweep's accuracy): at reltol = abstol = 1 the paper run is off by 1-3 cm
MAX_TOLERANCE = 1e-3


def __getattr__(name: str) -> Any:
    """``TABLE_I``: Table I of the paper as the paper robot's manifest records it (from
    derive/robots/fareh.toml), read on first use (importing this module reads no file)."""
    if name == "TABLE_I":
        return parameters()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------------------
# Schema: section -> field -> rule
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    kind: str = "number"  # "number" | "string"
    check: str = ""  # "", ">0", ">=0"
    what: str = ""  # noun used in the message ("a mass")
    choices: tuple[str, ...] = ()
    unit: str = ""  # shown in the format reference (docs/scenario-format.md)
    doc: str = ""  # one line for the format reference

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable (None when it is)."""
        if self.kind == "string":
            if not isinstance(value, str):
                return "must be a string"
            if self.choices and value not in self.choices:
                return f"unknown {self.what}; expected one of {', '.join(self.choices)}"
            return None
        if not is_number(value):
            return "must be a number"
        if not math.isfinite(value):
            return "must be a finite number"
        what = self.what or "it"
        if self.check in (">0", ">=0"):  # the parameters' rule, shared with load()
            return sign_problem(value, self.check, what)
        if self.check == "tolerance" and not 0 < value <= MAX_TOLERANCE:
            return (
                f"{what} must be > 0 and at most {MAX_TOLERANCE:g} (looser tolerances give "
                "centimetre errors; validate=False lets it through)"
            )
        if self.check == "int>=1" and not (value == int(value) and value >= 1):
            return f"{what} must be a whole number >= 1"
        if self.check == "0|1" and value not in (0, 1):
            return f"{what} must be 0 or 1"
        return None


NUMBER = Rule()


def _num(unit: str, doc: str, check: str = "", what: str = "") -> Rule:
    return Rule(check=check, what=what, unit=unit, doc=doc)


_PARAM_RULES = {
    "m_c": _num("kg", "platform mass without the driving wheels", ">0", "a mass"),
    "m_w": _num("kg", "one driving wheel plus its motor rotor", ">0", "a mass"),
    "L": _num("m", "half the wheel track", ">0", "a length"),
    "r": _num("m", "wheel radius", ">0", "a radius"),
    "d": _num(
        "m",
        "axle midpoint C_0 ahead of the centre of mass C_c",
        ">=0",
        "the offset d of the axle ahead of the centre of mass",
    ),
    "I_c": _num("kg m^2", "platform inertia about C_c", ">0", "an inertia"),
    "I_m": _num("kg m^2", "wheel + rotor inertia about a diameter", ">0", "an inertia"),
}
assert tuple(_PARAM_RULES) == PARAM_NAMES

SCHEMA: dict[str, dict[str, Rule]] = {
    "params": _PARAM_RULES,
    "plant": _PARAM_RULES,
    "gains": {
        "k_x": _num("1/s", "kinematic gain on x~", ">0", "a gain"),
        "k_y": _num("1/m^2", "kinematic gain on y~ (the paper's k_1)", ">0", "a gain"),
        "k_phi": _num(
            "1/m", "Kanayama's gain on sin(phi~); 0 is the printed law (14)", ">=0", "a gain"
        ),
        "K_1": _num("N s/m", "dynamic gain on z_v, K = diag(K_1, K_2)", ">0", "a gain"),
        "K_2": _num("N m s", "dynamic gain on z_omega", ">0", "a gain"),
    },
    "initial": {
        "x0": _num("m", "initial x of the centre of mass C_c"),
        "y0": _num("m", "initial y of C_c"),
        "phi0_deg": _num("deg", "initial heading"),
        "v0": _num("m/s", "initial forward speed"),
        "omega0": _num("rad/s", "initial turning rate"),
    },
    "sim": {
        "t_final": _num("s", "duration of the run", ">0", "the duration"),
        "dt": _num("s", "spacing of the output grid; must divide t_final", ">0", "the output step"),
        "variant": Rule(
            "string",
            what="variant",
            choices=VARIANTS,
            doc="control law: " + "; ".join(f"{n} = {e.doc}" for n, e in REGISTRY.items()),
        ),
        "point": Rule(
            "string",
            what="point",
            choices=POINTS,
            doc="tracked point: com = the centre of mass C_c (the paper), axle = C_0",
        ),
        "tau_max": _num(
            "N m",
            "per-wheel torque saturation; 0 means none (nmpc: the hard bound -tau_max <= tau <= tau_max "
            "of its inputs)",
            ">=0",
            "the torque limit (0 = none)",
        ),
        "wheel_speed_max": _num(
            "rad/s",
            "per-wheel speed limit of the plant's motors, their torque-speed line clipped at "
            "tau_max (needs tau_max > 0): a wheel's torque in its direction of motion is at most "
            "tau_max up to 0.9 wheel_speed_max, falls linearly to 0 at 0.95 (the no-load speed) "
            "and to -tau_max (full braking) at the limit; |torque| <= tau_max always; 0 means "
            "none (nmpc: also a hard bound on its predicted wheel speeds). The initial state "
            "must lie within it",
            ">=0",
            "the wheel speed limit (0 = none)",
        ),
        "mu": _num(
            "",
            "wheel-ground friction coefficient: each run reports its largest ratio of wheel "
            "force tau / r to mu N (N: the wheel's static normal load), --traction clips the "
            "torques to mu N r, and the MuJoCo plant's wheels have this friction (1: rubber on "
            "a dry hard floor)",
            ">0",
            "the friction coefficient",
        ),
        "caster_behind": _num(
            "m",
            "the caster's ground contact this far behind C_c on the heading axis (the static "
            "load splits between the axle and the caster); 0 means no caster share: the "
            "wheels carry the whole weight (a robot imported from a URDF: its caster link's "
            "position)",
            ">=0",
            "the caster's distance behind C_c",
        ),
        "bound": _num(
            "",
            "a run stops as diverged when |x|, |y|, |phi|, |v| or |omega| exceeds it "
            "(SI units, phi in rad); the initial state must lie inside it",
            ">0",
            "the divergence bound",
        ),
        "integrator": Rule(
            "string",
            what="integrator",
            choices=INTEGRATORS,
            doc="auto: rodas4 when compiled, else cvodes; cvodes and idas (SUNDIALS) use "
            "abstol/reltol, rodas4 the accuracy argument of simulate",
        ),
        "abstol": _num(
            "", "absolute tolerance of the integrator, <= 1e-3", "tolerance", "a tolerance"
        ),
        "reltol": _num(
            "", "relative tolerance of the integrator, <= 1e-3", "tolerance", "a tolerance"
        ),
        "sampling": _num(
            "s",
            "the laws as digital controllers: their torque computed from the state sampled "
            "every period and held (zero-order hold), integrated as the NMPC's plant; 0 means "
            "continuous (the paper; the batch and sweeps run only continuous laws)",
            ">=0",
            "the sampling period (0 = continuous)",
        ),
        "delay": _num(
            "periods",
            "with sim.sampling > 0: 0 = the torque acts at once; 1 = the torque computed from "
            "the state sampled at period k is applied from period k + 1 (zero torque over the "
            "first), as the NMPC's nmpc.delay",
            "0|1",
            "the delay",
        ),
    },
    # variant = "nmpc" only (wmr_sym.loop.controllers.nmpc); the torque bound is sim.tau_max
    "nmpc": {
        "horizon": _num(
            "s", "prediction horizon; a whole number of sampling periods", ">0", "the horizon"
        ),
        "sampling": _num(
            "s",
            "sampling period h: one NLP solve per period, its first torque held (zero-order "
            "hold) until the next",
            ">0",
            "the sampling period",
        ),
        "q_x": _num(
            "1/(m^2 s)", "stage weight on x~^2 (cost: sum of h x stage cost)", ">=0", "a weight"
        ),
        "q_y": _num("1/(m^2 s)", "stage weight on y~^2", ">=0", "a weight"),
        "q_phi": _num("1/(rad^2 s)", "stage weight on phi~^2", ">=0", "a weight"),
        "qf_x": _num(
            "1/m^2", "terminal weight on x~^2 at the end of the horizon", ">=0", "a weight"
        ),
        "qf_y": _num("1/m^2", "terminal weight on y~^2", ">=0", "a weight"),
        "qf_phi": _num("1/rad^2", "terminal weight on phi~^2", ">=0", "a weight"),
        "r_tau": _num("1/(N^2 m^2 s)", "stage weight on tau_r^2 + tau_l^2", ">=0", "a weight"),
        "r_v": _num("s/m^2", "stage weight on (v - v_r)^2", ">=0", "a weight"),
        "r_omega": _num("s/rad^2", "stage weight on (omega - omega_r)^2", ">=0", "a weight"),
        "rk4_steps": _num(
            "", "RK4 steps per sampling period in the prediction", "int>=1", "the step count"
        ),
        "max_iter": _num("", "IPOPT iterations per solve at most", "int>=1", "the iteration limit"),
        "tol": _num("", "IPOPT convergence tolerance", ">0", "a tolerance"),
        "delay": _num(
            "periods",
            "computational delay: 0 = the torque acts at the instant its state was sampled "
            "(no time for the solve); 1 = the torque computed from the state sampled at "
            "period k is applied from period k + 1 (the first period applies zero torque; the "
            "NLP starts from the state its model predicts for k + 1 under the torque in "
            "force): the studies' NMPC rows",
            "0|1",
            "the delay",
        ),
    },
}
#: The gains as the laws take them: the kinematic block k and the dynamic block K (the
#: inputs ``k``, ``K`` of ``dynamic_control_at``), each in calling order; every gain has a
#: rule in SCHEMA["gains"] and a default in DEFAULTS["gains"].
GAIN_BLOCKS: dict[str, tuple[str, ...]] = {"k": ("k_x", "k_y", "k_phi"), "K": ("K_1", "K_2")}
GAIN_NAMES = (*GAIN_BLOCKS["k"], *GAIN_BLOCKS["K"])
assert set(GAIN_NAMES) == set(SCHEMA["gains"])


#: ``robot = "NAME"`` in [params] / [plant] (not a parameter: it picks which robot's
#: parameters the section holds). A built-in name (``wmr_sym.robots()``) or a folder written
#: by ``wmr-sym derive --robot FILE --out DIR`` (relative to the scenario's folder).
ROBOT_FIELDS: dict[str, Rule] = {
    "params": Rule(
        "string",
        what="robot",
        doc="the controller's robot (a built-in name from wmr_sym.robots(), or a folder "
        "written by wmr-sym derive --robot FILE --out DIR); its parameters replace Table I's "
        "as the defaults and rules of [params]",
    ),
    "plant": Rule(
        "string",
        what="robot",
        doc="the simulated robot, when it is another robot than [params]' (the built-in "
        "scenario paper_loaded runs the paper's controller on fareh_loaded); [plant]'s numbers "
        "then override that robot's defaults, under its rules",
    ),
}


def _ref(unit: str, doc: str, check: str = "", what: str = "") -> Rule:
    return Rule(check=check, what=what, unit=unit, doc=doc)


#: Reference fields per kind: name -> (rule, default or None when required).
REFERENCE_SCHEMA: dict[str, dict[str, tuple[Rule, Any]]] = {
    "unicycle": {
        "v_r": (_ref("m/s", "constant forward speed"), None),
        "omega_r": (_ref("rad/s", "constant turning rate"), None),
        "x0": (_ref("m", "initial x of the reference"), 0.0),
        "y0": (_ref("m", "initial y of the reference"), 0.0),
        "phi0_deg": (_ref("deg", "initial heading of the reference"), 0.0),
    },
    "line": {
        "v_r": (_ref("m/s", "constant forward speed"), None),
        "x0": (_ref("m", "start x"), 0.0),
        "y0": (_ref("m", "start y"), 0.0),
        "phi0_deg": (_ref("deg", "heading of the line"), 0.0),
    },
    "figure8": {
        "a_x": (_ref("m", "half-width: x = x_c + a_x sin(s)", ">0", "an amplitude"), None),
        "a_y": (_ref("m", "y = y_c + a_y sin(s) cos(s)", ">0", "an amplitude"), None),
        "period": (_ref("s", "one lap; s = 2 pi t / period", ">0", "the period"), None),
        "x_c": (_ref("m", "centre x"), 0.0),
        "y_c": (_ref("m", "centre y"), 0.0),
    },
    "csv": {
        "file": (
            Rule(
                "string",
                what="file",
                doc="CSV of samples t,x,y (header line; t from 0, strictly increasing; "
                "relative to the scenario file's folder)",
            ),
            None,
        )
    },
}
#: One line per reference kind, for the format reference.
REFERENCE_KIND_DOCS = {
    "unicycle": "constant v_r, omega_r from a pose (Section V)",
    "line": "constant v_r along a straight line",
    "figure8": "lemniscate of Gerono: x = x_c + a_x sin(s), y = y_c + a_y sin(s) cos(s), "
    "s = 2 pi t / period",
    "csv": "a sampled path t,x,y, fitted by a degree-5 B-spline",
}
_REFERENCE_FIELDS = sorted({f for spec in REFERENCE_SCHEMA.values() for f in spec} | {"kind"})

#: Defaults of the sections; [params] defaults to the robot's parameters (Table I for the
#: paper's robot), read from its manifest when a scenario is built.
DEFAULTS: dict[str, dict[str, Any]] = {
    "gains": {"k_x": 8.0, "k_y": 10.0, "k_phi": 12.0, "K_1": 25.0, "K_2": 25.0},
    "initial": {"x0": 0.0, "y0": 0.0, "phi0_deg": 0.0, "v0": 0.0, "omega0": 0.0},
    "sim": {
        "t_final": 20.0,
        "dt": 0.01,
        "variant": "kanayama",
        "point": "com",
        "tau_max": 0.0,
        "wheel_speed_max": 0.0,
        "mu": 1.0,
        "caster_behind": 0.0,
        "bound": 1.0e4,
        "integrator": "auto",
        "abstol": 1e-10,
        "reltol": 1e-10,
        "sampling": 0.0,
        "delay": 0.0,
    },
    "nmpc": {
        "horizon": 1.0,
        "sampling": 0.02,
        "q_x": 100.0,
        "q_y": 100.0,
        "q_phi": 10.0,
        "qf_x": 100.0,
        "qf_y": 100.0,
        "qf_phi": 10.0,
        "r_tau": 1e-6,
        "r_v": 1e-2,
        "r_omega": 1e-2,
        "rk4_steps": 1.0,
        "max_iter": 100.0,
        "tol": 1e-8,
        "delay": 0.0,
    },
}
SECTIONS = ("params", "plant", "gains", "reference", "initial", "sim", "nmpc")
TOP_LEVEL = ("name", "description")

#: Bare names accepted by ``--set`` and ``simulate(**overrides)``, and their section.
#: ``SECTION.FIELD`` (e.g. ``plant.m_c``, ``reference.x0``) reaches every field.
_BARE_ORDER = ("params", "gains", "sim", "initial")


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _fail(section: str, name: str, value: Any, why: str, source: str = "") -> ScenarioError:
    return ScenarioError(f"{section}.{name} = {_show(value)}: {why}", source)


# --------------------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One closed-loop run: model, plant, gains, reference, initial state, settings.

    Build it with :func:`load_scenario` (validated) or directly (then call
    :meth:`validate`; :func:`wmr_sym.run.sim.simulate` validates unless told not to).
    """

    name: str
    params: dict[str, float]
    gains: dict[str, float]
    reference: dict[str, Any]
    initial: dict[str, float]
    sim: dict[str, Any]
    plant: dict[str, float] = field(default_factory=dict)
    description: str = ""
    source: str = ""  # the file it came from ("" if built in code)
    base_dir: str = ""  # folder that a relative reference.file is relative to
    robot: str = PAPER_ROBOT  # the controller's robot ([params] robot = ...)
    plant_robot: str = ""  # the simulated robot ([plant] robot = ...); "" = the same
    #: the NMPC settings (variant "nmpc"; wmr_sym.loop.controllers.nmpc), defaults filled in
    nmpc: dict[str, Any] = field(default_factory=lambda: dict(DEFAULTS["nmpc"]))
    #: how :meth:`with_robots` fitted the gains and limits to the robots (empty: it did not;
    #: :mod:`wmr_sym.loop.tuning`), recorded in the run's settings
    tuning: dict[str, Any] = field(default_factory=dict)

    # -- numbers the simulator needs ---------------------------------------------------
    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the controller robot's p (the paper's: m_c, m_w, L, r, d, I_c, I_m)."""
        return PARAM_NAMES if self.robot == PAPER_ROBOT else tuple(parameters(self.robot))

    @property
    def robot_params(self) -> tuple[str, ...]:
        """Every parameter name of the controller's and the plant's robots (bare in --set)."""
        return tuple(dict.fromkeys((*self.param_names, *self.plant_names)))

    def with_robots(self, robot: str | None = None, plant_robot: str | None = None) -> Scenario:
        """A validated copy run on another robot: ``robot`` as the controller's model and
        the plant (its parameters' defaults replace [params], and [plant] is emptied),
        ``plant_robot`` as another plant ([plant] emptied). A built-in name, or a folder
        written by ``wmr-sym derive --robot FILE --out DIR``; None keeps the scenario's.
        The gains and limits are fitted to the new robots (:mod:`wmr_sym.loop.tuning`: the
        controller robot's [gains] or K scaled by Mbar, the plant robot's [limits] as
        tau_max / wheel_speed_max where the scenario has none), recorded in ``tuning``."""
        doc = {"params": {"robot": robot or self.robot}, "plant": {"robot": plant_robot or ""}}
        if robot is None and plant_robot is None:
            return self
        new_robot, new_plant = _robots(doc, "", "")
        changes: dict[str, Any] = {}
        if robot is not None:
            changes.update(robot=new_robot, params=dict(parameters(new_robot)), plant={})
            changes["plant_robot"] = ""
        if plant_robot is not None:
            changes.update(plant_robot=new_plant, plant={})
        # the gains and limits that fit the new robots (wmr_sym.loop.tuning: issue 31)
        plant = changes.get("plant_robot", self.plant_robot) or changes.get("robot", self.robot)
        gains, sim, record = tuned(
            self.gains, self.sim, self.robot, new_robot if robot is not None else None, plant
        )
        changes.update(gains=gains, sim=sim, tuning={**self.tuning, **record})
        return replace(self, **changes).validate()

    @property
    def plant_names(self) -> tuple[str, ...]:
        """Names of the simulated robot's p."""
        same = self.plant_robot in ("", self.robot)
        return self.param_names if same else tuple(parameters(self.plant_robot))

    @property
    def p(self) -> list[float]:
        """The controller's parameter vector p = [m_c, m_w, L, r, d, I_c, I_m]."""
        return [float(self.params[n]) for n in self.param_names]

    @property
    def p_plant(self) -> list[float]:
        """The simulated robot's parameters: [params] (or, for another plant robot, its
        defaults) overridden by [plant]."""
        if self.plant_robot in ("", self.robot):
            base = self.params
        else:
            base = parameters(self.plant_robot)
        return [float(self.plant.get(n, base[n])) for n in self.plant_names]

    @property
    def k(self) -> list[float]:
        return [float(self.gains[n]) for n in GAIN_BLOCKS["k"]]

    @property
    def K(self) -> list[float]:
        return [float(self.gains[n]) for n in GAIN_BLOCKS["K"]]

    @property
    def q0(self) -> list[float]:
        """Initial pose of C_c [x, y, phi] in m, m, rad."""
        i = self.initial
        return [float(i["x0"]), float(i["y0"]), math.radians(float(i["phi0_deg"]))]

    @property
    def V0(self) -> list[float]:
        return [float(self.initial["v0"]), float(self.initial["omega0"])]

    def reference_file(self) -> Path:
        """The CSV path of a ``csv`` reference, resolved against the scenario's folder."""
        path = Path(str(self.reference["file"])).expanduser()
        if not path.is_absolute() and self.base_dir:
            path = Path(self.base_dir) / path
        return path

    # -- validation and overrides --------------------------------------------------------
    def validate(self) -> Scenario:
        """Raise :class:`ScenarioError` on the first bad field; return self when all is well."""
        src = self.source
        for section in ("params", "plant", "gains", "initial", "sim", "nmpc"):
            values = getattr(self, section)
            rules = (
                self._param_rules(section) if section in ("params", "plant") else SCHEMA[section]
            )
            for name, value in values.items():
                if name not in rules:
                    why = f"unknown field in [{section}]; expected one of {', '.join(rules)}"
                    raise _fail(section, name, value, why, src)
                why = rules[name].problem(value)
                if why:
                    raise _fail(section, name, value, why, src)
            if section != "plant":
                for name in rules:
                    if name not in values:
                        raise ScenarioError(f"{section}.{name}: missing", src)
        self._validate_reference()
        sim = self.sim
        check_grid(sim["t_final"], sim["dt"], src)
        self._validate_nmpc()
        self._validate_initial_bound()
        self._validate_initial_wheel_speed()
        if self.reference.get("kind") == "csv":
            data = load_csv(self.reference_file(), self.reference["file"], src)
            t_end = float(data[0][-1])
            if sim["t_final"] > t_end + 1e-12:
                why = f"beyond the end of reference.file (its last t = {t_end} s)"
                raise _fail("sim", "t_final", sim["t_final"], why, src)
        if not isinstance(self.name, str) or not isinstance(self.description, str):
            raise ScenarioError("name and description must be strings", src)
        return self

    def _validate_nmpc(self) -> None:
        """The horizon must be a whole number (>= 1) of sampling periods."""
        horizon, h = self.nmpc["horizon"], self.nmpc["sampling"]
        steps = horizon / h
        if round(steps) < 1 or abs(steps - round(steps)) > 1e-9 * max(steps, 1):
            why = (
                f"must be a whole number (>= 1) of sampling periods nmpc.sampling = {h:g} "
                f"({steps:.6g} periods)"
            )
            raise _fail("nmpc", "horizon", horizon, why, self.source)
        if round(steps) > MAX_INTERVALS:
            why = (
                f"gives {round(steps)} intervals of nmpc.sampling = {h:g}; at most {MAX_INTERVALS}"
            )
            raise _fail("nmpc", "horizon", horizon, why, self.source)

    def _validate_initial_bound(self) -> None:
        """The initial state must lie inside sim.bound, or the run "diverges" at t = 0
        (:func:`outside_bound`, the rule sweeps apply to every run too)."""
        bound = self.sim["bound"]
        hit = outside_bound([self.q0 + self.V0], bound)
        if hit is not None:
            name = INITIAL_NAMES[hit[1]]
            value = (self.q0 + self.V0)[hit[1]]
            shown = f"{value:g} rad" if name == "phi0_deg" else f"{value:g}"
            why = (
                f"the initial state ({shown}) lies outside sim.bound = {bound:g}, the "
                "divergence bound on |x|, |y|, |phi| (rad), |v|, |omega|; raise sim.bound"
            )
            raise _fail("initial", name, self.initial[name], why, self.source)

    def _validate_initial_wheel_speed(self) -> None:
        """Under a wheel speed limit the start must lie within it: the motors' envelope only
        keeps a wheel from accelerating past the limit (:func:`initial_wheel_speeds`)."""
        w_max = float(self.sim["wheel_speed_max"])
        if not w_max:
            return
        if not float(self.sim["tau_max"]):
            why = (
                "needs sim.tau_max > 0: the motors' torque-speed line is drawn from their "
                "torque limit (full tau_max up to 0.9 wheel_speed_max, -tau_max at it)"
            )
            raise _fail("sim", "wheel_speed_max", self.sim["wheel_speed_max"], why, self.source)
        plant = dict(zip(self.plant_names, self.p_plant, strict=True))
        speeds = initial_wheel_speeds(self.V0, plant["r"], plant["L"])
        if max(abs(w) for w in speeds) > w_max:
            name = (
                "v0"
                if abs(self.V0[0]) / plant["r"] >= abs(self.V0[1]) * plant["L"] / plant["r"]
                else "omega0"
            )
            why = (
                f"the initial wheel speeds [omega_R, omega_L] = [{speeds[0]:g}, {speeds[1]:g}] "
                f"rad/s exceed sim.wheel_speed_max = {w_max:g}"
            )
            raise _fail("initial", name, self.initial[name], why, self.source)

    def _param_rules(self, section: str) -> dict[str, Rule]:
        """The rules of [params] or [plant]: the paper's, or the robot's from its manifest."""
        robot = self.robot if section == "params" else (self.plant_robot or self.robot)
        if robot == PAPER_ROBOT:
            return _PARAM_RULES
        try:
            info = parameter_info(robot)
        except RobotError as exc:
            raise ScenarioError(f"{section}.robot: {exc}", self.source) from None
        return {q["name"]: Rule(check=q["check"], what=q["doc"]) for q in info}

    def _validate_reference(self) -> None:
        ref, src = self.reference, self.source
        kind = ref.get("kind")
        if kind is None:
            raise ScenarioError(
                "reference.kind: missing; expected one of " + ", ".join(REFERENCE_KINDS), src
            )
        if kind not in REFERENCE_KINDS:
            why = f"unknown reference kind; expected one of {', '.join(REFERENCE_KINDS)}"
            raise _fail("reference", "kind", kind, why, src)
        spec = REFERENCE_SCHEMA[kind]
        for name, value in ref.items():
            if name == "kind":
                continue
            if name not in spec:
                why = (
                    f"unknown field for reference kind {kind!r}; expected one of {', '.join(spec)}"
                )
                raise _fail("reference", name, value, why, src)
            why = spec[name][0].problem(value)
            if why:
                raise _fail("reference", name, value, why, src)
        for name, (_, default) in spec.items():
            if default is None and name not in ref:
                raise ScenarioError(f"reference.{name}: missing (required by kind {kind!r})", src)

    def with_overrides(self, overrides: Mapping[str, Any], origin: str = "override") -> Scenario:
        """A validated copy with fields replaced by name (see :func:`resolve_name`).

        String values (from ``--set``) are converted to the field's type.
        """
        sections = {s: dict(getattr(self, s)) for s in SECTIONS}
        touched: set[str] = set()  # the [gains] and [sim] fields given here
        for raw_name, raw_value in overrides.items():
            section, name = resolve_name(raw_name, origin, self.source, self.robot_params)
            touched.add(name if section in ("gains", "sim") else "")
            rule = _rule_for(section, name, sections["reference"].get("kind"))
            value = _coerce(raw_value, rule, f"{origin} {raw_name}={_show(raw_value)}", self.source)
            if section == "reference" and name == "kind":
                # a new kind keeps only the fields it knows (v_r, x0, ... carry over)
                spec = REFERENCE_SCHEMA.get(value, {})
                kept = {k: v for k, v in sections["reference"].items() if k in spec}
                sections["reference"] = _reference_with_defaults({**kept, "kind": value})
            else:
                sections[section][name] = value
        # a wheel speed limit taken from the robot's [limits] needs its torque limit: an
        # override that removes the torque limit (tau_max = 0) removes it too
        own = self.tuning.get("limits", {})
        if "wheel_speed_max" in own and "wheel_speed_max" not in touched:
            if not float(sections["sim"]["tau_max"]):
                sections["sim"]["wheel_speed_max"] = 0.0
                touched.add("wheel_speed_max")
        # what the override replaced is no longer the robot's tuning (wmr_sym.loop.tuning)
        tuning = {}
        for kind, made in self.tuning.items():  # gains, limits: sim.tau_max, wheel_speed_max
            still = {n: how for n, how in made.items() if n not in touched}
            if still:
                tuning[kind] = still
        try:
            return replace(self, **sections, tuning=tuning).validate()
        except ScenarioError as exc:
            exc.source = ""  # the culprit is the override, not the file
            raise

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-serialisable), as recorded in a result's settings."""
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            **{s: dict(getattr(self, s)) for s in SECTIONS},
            "robot": self.robot,
            "plant_robot": self.plant_robot or self.robot,
            **({"tuning": dict(self.tuning)} if self.tuning else {}),
        }


#: the [initial] fields in the order of the state [x, y, phi, v, omega] (phi in degrees)
INITIAL_NAMES = ("x0", "y0", "phi0_deg", "v0", "omega0")


def outside_bound(X0: Any, bound: float) -> tuple[int, int] | None:
    """The one rule for starts: (row, column) of the first initial state (rows [x, y,
    phi (rad), v, omega]) with an entry outside ``sim.bound`` (or not finite), else None.
    ``simulate`` refuses such a start; a sweep refuses a run drawn there (one line naming
    the run), instead of recording a divergence at t = 0."""
    import numpy as np

    bad = ~(np.abs(np.atleast_2d(np.asarray(X0, dtype=float))) <= bound)
    if not bad.any():
        return None
    i = int(np.argmax(bad.any(axis=1)))
    return i, int(np.argmax(bad[i]))


def initial_wheel_speeds(V: Any, r: Any, L: Any) -> tuple[Any, Any]:
    """[omega_R, omega_L] = [(v + L omega) / r, (v - L omega) / r] (rad/s) of a body velocity
    V = [v, omega] (numbers, or arrays of runs): the generated ``wheel_speeds`` (the two
    wheels at +-L from C_0, radius r), for checking starts without a generated function."""
    v, omega = V[0], V[1]
    return (v + L * omega) / r, (v - L * omega) / r


def check_grid(t_final: Any, dt: Any, source: str = "", strict: bool = True) -> None:
    """The output grid 0, dt, ..., t_final must exist and fit: ScenarioError otherwise.

    ``strict`` (scenario validation) also asks that dt divide t_final, so the grid
    spacing is the dt the user wrote; without it (``validate=False``) only the
    arithmetic is checked.
    """
    for name, value in (("t_final", t_final), ("dt", dt)):
        if not is_number(value):
            raise _fail("sim", name, value, "must be a number", source)
        if not (math.isfinite(value) and value > 0):
            raise _fail("sim", name, value, "must be a finite number > 0", source)
    if dt > t_final:
        why = f"the output step must not exceed sim.t_final = {t_final}"
        raise _fail("sim", "dt", dt, why, source)
    steps = t_final / dt
    if steps > MAX_POINTS:
        why = f"gives more than {MAX_POINTS} output points for sim.t_final = {t_final}"
        raise _fail("sim", "dt", dt, why, source)
    n = round(steps)
    if strict and abs(steps - n) > 1e-9 * max(n, 1):
        lo, hi = t_final / math.ceil(steps), t_final / math.floor(steps)
        why = (
            f"does not divide sim.t_final = {t_final:g} ({steps:.6g} steps); the output "
            f"grid needs a whole number of steps: use e.g. dt = {lo:.6g} or {hi:.6g}"
        )
        raise _fail("sim", "dt", dt, why, source)


def _rule_for(section: str, name: str, kind: str | None) -> Rule:
    if section == "reference":
        if name == "kind":
            return Rule("string", what="reference kind", choices=REFERENCE_KINDS)
        for spec in ([REFERENCE_SCHEMA[kind]] if kind in REFERENCE_SCHEMA else []) + list(
            REFERENCE_SCHEMA.values()
        ):
            if name in spec:
                return spec[name][0]
    if section in ("params", "plant") and name not in SCHEMA[section]:
        return NUMBER  # another robot's parameter: validate() applies that robot's rule
    return SCHEMA[section][name]


def _robot_param_names() -> list[str]:
    """Parameter names of every built-in robot (the paper's first)."""
    return list(dict.fromkeys(n for r in robots() for n in parameters(r)))


def _coerce(value: Any, rule: Rule, where: str, source: str) -> Any:
    if rule.kind == "string" or not isinstance(value, str):
        return plain(value)  # np.int64(4) -> 4: settings stay plain, JSON-ready data
    try:
        return float(value)
    except ValueError:
        raise ScenarioError(f"{where}: must be a number", source) from None


def resolve_name(
    name: str, origin: str = "override", source: str = "", robot_params: tuple[str, ...] = ()
) -> tuple[str, str]:
    """``'m_c'`` -> ``('params', 'm_c')``; ``'plant.m_c'`` -> ``('plant', 'm_c')``.

    Bare names are looked up in [params], [gains], [sim], [initial] (so ``x0`` is the
    robot's initial x), then among the reference fields (``v_r``, ``omega_r``, ...), then
    among ``robot_params``, the parameters of the scenario's robots (``m_p1``: [params]).
    """
    if "." in name:
        section, fld = name.split(".", 1)
        if section not in SECTIONS:
            raise ScenarioError(
                f"{origin} {name}: unknown section {section!r}; expected one of {', '.join(SECTIONS)}",
                source,
            )
        known = _REFERENCE_FIELDS if section == "reference" else list(SCHEMA[section])
        if section in ("params", "plant"):  # the other built-in robots' parameters too
            known += [n for n in _robot_param_names() if n not in known]
        if fld not in known:
            raise ScenarioError(
                f"{origin} {name}: unknown field of [{section}]; expected one of {', '.join(known)}",
                source,
            )
        return section, fld
    for section in _BARE_ORDER:
        if name in SCHEMA[section]:
            return section, name
    if name in _REFERENCE_FIELDS and name not in ("x0", "y0", "phi0_deg"):
        return "reference", name
    if name in robot_params:
        return "params", name
    hint = ""
    if name in ("phi0", "phi_0"):
        hint = " (angles are in degrees: use phi0_deg, or reference.phi0_deg)"
    bare = [n for s in _BARE_ORDER for n in SCHEMA[s]]
    bare += [n for n in robot_params if n not in bare]
    raise ScenarioError(
        f"{origin} {name}: unknown name{hint}; expected one of {', '.join(bare)}, "
        "a reference field, or SECTION.FIELD (e.g. plant.m_c)",
        source,
    )


def bare_names() -> dict[str, str]:
    """Every name ``--set`` accepts without a section, and the section it resolves to."""
    out: dict[str, str] = {}
    for section in _BARE_ORDER:
        for name in SCHEMA[section]:
            out.setdefault(name, section)
    for name in _REFERENCE_FIELDS:
        if name not in out:
            out[name] = "reference"
    return out


def parse_set(
    items: list[str] | tuple[str, ...], robot_params: tuple[str, ...] = ()
) -> dict[str, str]:
    """``['k_x=3', 'plant.m_c=2.5']`` -> ``{'k_x': '3', 'plant.m_c': '2.5'}`` (names checked;
    ``robot_params``: the scenario's robot parameters, which may be given bare)."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise ScenarioError(f"--set {item!r}: expected NAME=VALUE (e.g. --set k_x=4)")
        resolve_name(name, "--set", robot_params=robot_params)
        out[name] = value
    return out


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------
def _reference_with_defaults(ref: dict[str, Any]) -> dict[str, Any]:
    spec = REFERENCE_SCHEMA.get(ref.get("kind"), {})  # type: ignore[arg-type]
    defaults = {n: d for n, (_, d) in spec.items() if d is not None}
    return {**defaults, **ref}


def from_dict(doc: Mapping[str, Any], name: str, source: str = "", base_dir: str = "") -> Scenario:
    """A validated scenario from parsed TOML (``doc``); missing fields take paper values."""
    for key, value in doc.items():
        if key in TOP_LEVEL:
            continue
        if key not in SECTIONS:
            what = "section" if isinstance(value, dict) else "top-level field"
            expected = ", ".join(f"[{s}]" for s in SECTIONS) + ", name, description"
            raise ScenarioError(
                f"{key} = {_show(value) if not isinstance(value, dict) else '[...]'}: "
                f"unknown {what}; expected one of {expected}",
                source,
            )
        if not isinstance(value, dict):
            raise ScenarioError(f"{key} = {_show(value)}: must be a [{key}] table", source)
    if "reference" not in doc:
        raise ScenarioError(
            "[reference]: missing section (give at least kind = "
            + " | ".join(f'"{k}"' for k in REFERENCE_KINDS)
            + ")",
            source,
        )
    robot, plant_robot = _robots(doc, source, base_dir)
    sections = {s: {**DEFAULTS.get(s, {}), **doc.get(s, {})} for s in SECTIONS}
    sections["params"] = {**parameters(robot), **doc.get("params", {})}  # Table I or the robot's
    for s in ("params", "plant"):
        sections[s].pop("robot", None)
    sections["reference"] = _reference_with_defaults(dict(doc["reference"]))
    for s in ("params", "plant", "gains", "initial", "sim", "nmpc"):
        for k, v in sections[s].items():  # TOML integers become floats
            if isinstance(v, int) and not isinstance(v, bool):
                sections[s][k] = float(v)
    for k, v in sections["reference"].items():
        if isinstance(v, int) and not isinstance(v, bool):
            sections["reference"][k] = float(v)
    sc = Scenario(
        name=doc.get("name", name),
        description=doc.get("description", ""),
        source=source,
        base_dir=base_dir,
        robot=robot,
        plant_robot=plant_robot,
        **sections,
    )
    return sc.validate()


def _robots(doc: Mapping[str, Any], source: str, base_dir: str) -> tuple[str, str]:
    """``[params] robot`` and ``[plant] robot``: a built-in name, or a folder of generated
    functions (relative to the scenario's folder)."""
    found = []
    for section in ("params", "plant"):
        value = doc.get(section, {}).get("robot", PAPER_ROBOT if section == "params" else "")
        if value == "":
            found.append(value)
            continue
        if not isinstance(value, str):
            raise _fail(section, "robot", value, "must be a string (a robot's name)", source)
        if value not in robots():
            path = Path(value).expanduser()
            if not path.is_absolute() and base_dir:
                path = Path(base_dir) / path
            if not (path / "manifest.json").is_file():
                why = (
                    f"unknown robot; expected one of {', '.join(robots())} or a folder "
                    "written by wmr-sym derive --robot FILE --out DIR"
                )
                raise _fail(section, "robot", value, why, source)
            wheel_list = manifest(path)["robot"].get("wheel_list")
            if wheel_list is not None:  # its own loop, chosen by simulate and sweep --robot
                cls = tuple(wheel_list["class"])
                why = (
                    f"a class {cls} wheel-list robot: this is the two-wheel loop; a car-like "
                    "(1, 1) robot runs in wmr-sym simulate, sweep, study and animate --robot DIR"
                )
                raise _fail(section, "robot", value, why, source)
            value = str(path)
        found.append(value)
    return found[0], found[1]


def builtin_dir() -> Path:
    """Folder of the built-in scenarios (installed package or checkout)."""
    return Path(__file__).resolve().parents[1] / "scenarios"


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (``paper``, ``line``, ...); ``sweep_*`` files are sweep specs."""
    return sorted(p.stem for p in builtin_dir().glob("*.toml") if not p.stem.startswith("sweep_"))


def read_toml(
    path: Path, source: str, what: str = "scenario file", error: type[ScenarioError] = ScenarioError
) -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file is one-line ``error``."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # a UTF-8 byte-order mark is accepted
    except FileNotFoundError:
        raise error(f"{path}: no such {what}", source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read ({exc})", source) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path.name}: malformed TOML: {exc}", source) from None


def load_toml(path: str | Path, source: str = "") -> Scenario:
    """Read and validate a scenario file (``source``: how messages name it)."""
    path = Path(path)
    source = source or str(path)
    doc = read_toml(path, source)
    return from_dict(doc, name=path.stem, source=source, base_dir=str(path.resolve().parent))


def load_scenario(spec: str | Path | Scenario) -> Scenario:
    """A validated :class:`Scenario` from a built-in name, a TOML path, or a Scenario."""
    if isinstance(spec, Scenario):
        return spec.validate()
    text = str(spec)
    path = Path(text).expanduser()
    if isinstance(spec, Path) or text.endswith(".toml") or path.is_file():
        return load_toml(path)
    if text in builtin_names():
        return load_toml(builtin_dir() / f"{text}.toml", f"built-in scenario {text}")
    raise ScenarioError(
        f"unknown scenario {text!r}: not a built-in ({', '.join(builtin_names())}) and not a file"
    )
