"""A robot as a list of wheels: the ``[[wheel]]`` tables of a robot file, read as data.

Campion et al. (1996), Section II: each wheel's centre A sits at polar coordinates (l, alpha)
in the platform frame (origin P, the platform's centre of mass; x ahead, y left); its plane
makes the angle beta with PA. The file gives, per wheel::

    [[wheel]]
    kind = "fixed"          # "fixed" | "steered" (centred steerable) | "caster" | "swedish"
    l = 0.1                 # m, |PA| (or ahead = ..., left = ...: A's Cartesian position)
    alpha = 90              # deg, angle of PA from the heading
    beta = 0                # deg, wheel plane vs PA (steered/caster: at steering angle 0;
                            # their steering angle is a state added to it); default 0
    heading = 0             # deg, instead of beta when the position is ahead, left: the
                            # wheel plane's angle from the platform heading (0: rolls ahead;
                            # a caster's wheel sits d ahead of its axis along its heading,
                            # so a trailing caster has heading = 180)
    r = 0.04                # m, radius
    d = 0.03                # m, caster only: the wheel centre B trails A by d in its plane
    gamma = 45              # deg, swedish only: roller angle (0: the "90 degree" omni wheel)
    mass = 0.2              # kg
    inertia_spin = 1e-4     # kg m^2 about the axle
    inertia_diameter = 5e-5 # kg m^2 about a diameter (the vertical)
    driven = true           # a motor spins it (default false: idle)
    steer_driven = true     # steered/caster: a motor turns it about the vertical
    tie = "ackermann"       # steered only: its angle follows the first steered wheel's so
                            # that all the wheels' axles meet in one point (Ackermann)

Angles are in degrees and become exact multiples of pi (cos 90 deg is 0, not 6e-17); every
length, mass and inertia becomes a named symbolic parameter whose default is the file's
number, so the derivation is symbolic in them. Today's two-wheel files ([wheels] and
``axle_ahead``) are read by :func:`derive.model.robot.read_robot` unchanged and become a (2,0)
list by :func:`from_robot`: two fixed wheels at C_0 -/+ L n.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import sympy as sp

from derive.model.robot import ROBOTS_DIR, Param, Robot, RobotFileError, robot

KINDS = ("fixed", "steered", "caster", "swedish")
TOP_LEVEL = ("name", "description", "class", "base", "platform", "wheel")


class WheelListError(RobotFileError):
    """A wheel list that is malformed, or whose wheels contradict one another (one line)."""


@dataclass(frozen=True)
class Wheel:
    """One wheel, symbolic: its place, orientation, geometry, inertia and actuation."""

    index: int  # 1-based, as wheel[i] in messages
    kind: str
    px: sp.Expr  # centre A (steering axis) ahead of P
    py: sp.Expr  # ... and left of P
    alpha: sp.Expr  # angle of PA (exact), for the report
    beta: sp.Expr  # fixed/swedish: the constant angle; steered/caster: the state symbol
    r: sp.Expr
    d: sp.Expr  # caster offset (0 otherwise)
    gamma: sp.Expr  # swedish roller angle (0 otherwise)
    mass: sp.Expr
    spin: sp.Expr  # inertia about the axle
    diameter: sp.Expr  # inertia about a diameter (the vertical)
    driven: bool
    steer_driven: bool
    tie: str = ""  # "ackermann" or ""
    state: sp.Symbol | None = None  # steered/caster: the steering angle (beta = beta_0 + it)

    @property
    def sigma(self) -> sp.Expr:
        """alpha + beta: the angle of the wheel's axle direction from the heading."""
        return self.alpha + self.beta

    @property
    def label(self) -> str:
        return f"wheel[{self.index}] ({self.kind})"


@dataclass(frozen=True)
class Body:
    """A rigid body fixed to the platform (a payload): mass, inertia, position ahead/left."""

    mass: sp.Expr
    inertia: sp.Expr
    ahead: sp.Expr
    left: sp.Expr


@dataclass(frozen=True)
class WheeledRobot:
    """A validated wheel list: the platform, the wheels, the parameters in calling order."""

    name: str
    description: str
    params: tuple[Param, ...]
    mass: sp.Expr  # platform
    inertia: sp.Expr
    wheels: tuple[Wheel, ...]
    payloads: tuple[Body, ...] = ()
    declared: tuple[int, int] | None = None
    source: str = ""

    @property
    def p(self) -> sp.Matrix:
        return sp.Matrix([q.symbol for q in self.params])

    @property
    def defaults(self) -> dict[sp.Symbol, float]:
        return {q.symbol: q.default for q in self.params}

    def of(self, kind: str) -> tuple[Wheel, ...]:
        return tuple(w for w in self.wheels if w.kind == kind)


_FIELDS = {
    # field: (unit, meaning, rule); rule ">0", ">=0", "" (any), "deg", "bool", "str"
    "kind": ("", "fixed | steered | caster | swedish", "str"),
    "l": ("m", "distance |PA| of the wheel's centre (steering axis) from P", ">=0"),
    "alpha": ("deg", "angle of PA from the heading", "deg"),
    "ahead": ("m", "the wheel's centre ahead of P (instead of l, alpha)", ""),
    "left": ("m", "the wheel's centre left of P (instead of l, alpha)", ""),
    "beta": ("deg", "angle of the wheel plane from PA (steered, caster: at steering 0)", "deg"),
    "heading": ("deg", "with ahead, left: the wheel plane's angle from the heading", "deg"),
    "r": ("m", "wheel radius", ">0"),
    "d": ("m", "caster offset: the wheel centre trails the steering axis by d", ">0"),
    "gamma": ("deg", "swedish roller angle (0: rollers across the wheel plane)", "deg"),
    "mass": ("kg", "wheel mass", ">0"),
    "inertia_spin": ("kg m^2", "wheel inertia about its axle", ">=0"),
    "inertia_diameter": ("kg m^2", "wheel inertia about a diameter (the vertical)", ">=0"),
    "driven": ("", "a motor spins the wheel", "bool"),
    "steer_driven": ("", "a motor turns the wheel about the vertical", "bool"),
    "tie": ("", "ackermann: the angle follows the first steered wheel's", "str"),
}
_ONLY = {"d": ("caster",), "gamma": ("swedish",)}
_ONLY.update({"steer_driven": ("steered", "caster"), "tie": ("steered",)})
_PLATFORM = {
    "mass": ("m_c", "kg", "platform mass without the wheels", ">0"),
    "inertia": ("I_c", "kg m^2", "platform inertia about its centre of mass P", ">0"),
}


def _number(where: str, value: Any, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WheelListError(f"{where} = {value!r}: must be a number")
    if not math.isfinite(value):
        raise WheelListError(f"{where} = {value}: must be a finite number")
    if rule == ">0" and not value > 0:
        raise WheelListError(f"{where} = {value}: must be > 0")
    if rule == ">=0" and not value >= 0:
        raise WheelListError(f"{where} = {value}: must be >= 0")
    return float(value)


def degrees(where: str, value: Any) -> sp.Expr:
    """An angle in degrees as an exact multiple of pi (``90`` -> pi/2, ``22.5`` -> pi/8)."""
    return _pi_times(_number(where, value, ""))


@cache
def _pi_times(deg: float) -> sp.Expr:
    """deg degrees as an exact multiple of pi (remembered by value: ``nsimplify`` parses its
    number's text, the slowest step of reading a wheel list; a whole number of degrees is
    the integer nsimplify gives it)."""
    whole = deg.is_integer() and abs(deg) <= 1e6
    return (sp.Integer(int(deg)) if whole else sp.nsimplify(deg, rational=True)) * sp.pi / 180


@lru_cache(maxsize=None, typed=True)
def _angle_of(left: float, ahead: float) -> sp.Expr:
    """atan2(left, ahead) of the exact numbers the file's ``left``, ``ahead`` are
    (remembered by value and type)."""
    return sp.atan2(_exact_number(left), _exact_number(ahead))


@lru_cache(maxsize=None, typed=True)
def _exact_number(value: float) -> sp.Expr:
    """``sp.nsimplify(value)``, remembered by value and type (it parses the number's text:
    the wheels of a file share their coordinates, the robots some of theirs)."""
    return sp.nsimplify(value)


def _symbol(name: str, rule: str) -> sp.Symbol:
    if rule == ">0":
        return sp.Symbol(name, positive=True)
    return sp.Symbol(name, nonnegative=True) if rule == ">=0" else sp.Symbol(name, real=True)


class _Params:
    def __init__(self) -> None:
        self.items: list[Param] = []

    def add(self, name: str, value: float, unit: str, field: str, doc: str, rule: str):
        sym = _symbol(name, rule)
        self.items.append(Param(sym, value, unit, field, doc, rule if rule != "deg" else ""))
        return sym


def _wheel(i: int, item: Any, pre: str, params: _Params) -> Wheel:
    where = f"{pre}wheel[{i}]"
    if not isinstance(item, dict):
        raise WheelListError(f"{where} = {item!r}: must be a [[wheel]] table")
    for key in item:
        if key not in _FIELDS:
            raise WheelListError(
                f"{where}.{key} = {item[key]!r}: unknown field; expected one of {', '.join(_FIELDS)}"
            )
    kind = item.get("kind")
    if kind not in KINDS:
        raise WheelListError(f"{where}.kind = {kind!r}: must be one of {', '.join(KINDS)}")
    for key, kinds in _ONLY.items():
        if key in item and kind not in kinds:
            raise WheelListError(
                f"{where}.{key} = {item[key]!r}: only a {' or '.join(kinds)} wheel has {key}"
            )
    required = ["r", "mass", "inertia_spin", "inertia_diameter"]
    required += {"caster": ["d"], "swedish": ["gamma"]}.get(kind, [])
    for key in required:
        if key not in item:
            raise WheelListError(f"{where}.{key}: missing ({_FIELDS[key][1]})")
    for key in ("driven", "steer_driven"):
        if key in item and not isinstance(item[key], bool):
            raise WheelListError(f"{where}.{key} = {item[key]!r}: must be true or false")
    if "tie" in item and item["tie"] != "ackermann":
        raise WheelListError(f'{where}.tie = {item["tie"]!r}: the one tie is "ackermann"')

    def num(key: str, name: str) -> sp.Symbol:
        unit, doc, rule = _FIELDS[key]
        value = _number(f"{where}.{key}", item[key], rule)
        return params.add(f"{name}_{i}", value, unit, f"wheel[{i}].{key}", doc, rule)

    polar = "l" in item or "alpha" in item
    cartesian = "ahead" in item or "left" in item
    if polar == cartesian:
        raise WheelListError(
            f"{where}: give the position as l and alpha, or as ahead and left (one of the two)"
        )
    if polar:
        for key in ("l", "alpha"):
            if key not in item:
                raise WheelListError(f"{where}.{key}: missing ({_FIELDS[key][1]})")
        alpha = degrees(f"{where}.alpha", item["alpha"])
        length = num("l", "l")
        px, py = length * sp.cos(alpha), length * sp.sin(alpha)
    else:
        for key in ("ahead", "left"):
            if key not in item:
                raise WheelListError(f"{where}.{key}: missing ({_FIELDS[key][1]})")
        px, py = num("ahead", "a"), num("left", "b")
        if item["ahead"] == 0 and item["left"] == 0:
            alpha = sp.Integer(0)
        else:
            alpha = _angle_of(item["left"], item["ahead"])
    if polar and "heading" in item:
        raise WheelListError(f"{where}.heading: with l and alpha give beta (angle from PA)")
    if cartesian and "beta" in item:
        raise WheelListError(f"{where}.beta: with ahead and left give heading instead")
    if polar:
        beta = degrees(f"{where}.beta", item.get("beta", 0))
    else:  # the axle angle sigma = heading + 90 deg; Campion's beta = sigma - alpha
        beta = degrees(f"{where}.heading", item.get("heading", 0)) + sp.pi / 2 - alpha
    state = None
    if kind in ("steered", "caster"):
        state = sp.Symbol(f"beta_{i}", real=True)
        beta = beta + state
    if item.get("tie") and item.get("steer_driven", False):
        raise WheelListError(
            f"{where}.steer_driven = true: a tied wheel is turned by the linkage, not a motor"
        )
    gamma = sp.Integer(0)
    if kind == "swedish":
        gamma = degrees(f"{where}.gamma", item["gamma"])
        if not abs(float(item["gamma"])) < 90:
            raise WheelListError(
                f"{where}.gamma = {item['gamma']!r}: must be strictly between -90 and 90 "
                "(at 90 the rollers' axes lie in the wheel plane and the wheel cannot drive)"
            )
    return Wheel(
        index=i,
        kind=kind,
        px=px,
        py=py,
        alpha=alpha,
        beta=beta,
        r=num("r", "r"),
        d=num("d", "d") if kind == "caster" else sp.Integer(0),
        gamma=gamma,
        mass=num("mass", "m"),
        spin=num("inertia_spin", "Is"),
        diameter=num("inertia_diameter", "Id"),
        driven=bool(item.get("driven", False)),
        steer_driven=bool(item.get("steer_driven", kind == "steered" and "tie" not in item)),
        tie=str(item.get("tie", "")),
        state=state,
    )


def from_dict(doc: dict, name: str, source: str = "") -> WheeledRobot:
    """A validated :class:`WheeledRobot` from a parsed TOML document with ``[[wheel]]``."""
    pre = f"{source}: " if source else ""
    for key, value in doc.items():
        if key not in TOP_LEVEL:
            raise WheelListError(
                f"{pre}{key} = {value!r}: unknown top-level field of a wheel list; "
                f"expected one of {', '.join(TOP_LEVEL)}"
            )
    robot_name = doc.get("name", name)
    for key in ("description", "base"):
        if key in doc and not isinstance(doc[key], str):
            raise WheelListError(f"{pre}{key} = {doc[key]!r}: must be a string")
    if not isinstance(robot_name, str) or not all(c.isalnum() or c in "_-" for c in robot_name):
        raise WheelListError(f"{pre}name = {robot_name!r}: use letters, digits, _ and - only")
    declared = doc.get("class")
    if declared is not None:
        ok = isinstance(declared, list) and len(declared) == 2
        ok = ok and all(isinstance(v, int) and not isinstance(v, bool) for v in declared)
        if not ok:
            raise WheelListError(
                f"{pre}class = {declared!r}: must be [delta_m, delta_s], two integers"
            )
        declared = (declared[0], declared[1])
    params = _Params()
    if "base" in doc:  # a two-wheel robot file's platform and wheels, then this file's
        return _on_base(doc, robot_name, declared, pre, source, params)
    plat = doc.get("platform")
    if not isinstance(plat, dict):
        raise WheelListError(f"{pre}[platform]: missing section (mass, inertia)")
    for key in plat:
        if key not in _PLATFORM:
            raise WheelListError(
                f"{pre}platform.{key} = {plat[key]!r}: unknown field; expected mass, inertia"
            )
    made = []
    for key, (sym, unit, what, rule) in _PLATFORM.items():
        if key not in plat:
            raise WheelListError(f"{pre}platform.{key}: missing ({what})")
        value = _number(f"{pre}platform.{key}", plat[key], rule)
        made.append(params.add(sym, value, unit, f"platform.{key}", what, rule))
    wheels = _wheels(doc, pre, params, 1)
    return WheeledRobot(
        robot_name,
        str(doc.get("description", "")),
        tuple(params.items),
        made[0],
        made[1],
        wheels,
        (),
        declared,
        source,
    )


def _wheels(doc: dict, pre: str, params: _Params, first: int) -> tuple[Wheel, ...]:
    items = doc.get("wheel")
    if not isinstance(items, list) or not items:
        raise WheelListError(f"{pre}wheel = {items!r}: must be a list of [[wheel]] tables")
    return tuple(_wheel(i, item, pre, params) for i, item in enumerate(items, start=first))


def _on_base(
    doc: dict, name: str, declared: tuple[int, int] | None, pre: str, source: str, params: _Params
) -> WheeledRobot:
    """``base = "fareh"``: the two-wheel robot's platform, payloads and two driving wheels
    (:func:`from_robot`, its parameters unchanged: Table I stays in fareh.toml), then this
    file's wheels, numbered after them."""
    base = doc["base"]
    if not isinstance(base, str):
        raise WheelListError(f"{pre}base = {base!r}: must be a string")
    if "platform" in doc:
        raise WheelListError(f"{pre}[platform]: with base = {base!r} the platform is the base's")
    target = base
    if source and not (ROBOTS_DIR / f"{base}.toml").is_file():
        target = str(Path(source).parent / base)
    if is_wheel_list(document(target)):
        raise WheelListError(f"{pre}base = {base!r}: must be a two-wheel robot file")
    start = from_robot(robot(target))
    params.items = list(start.params)
    wheels = start.wheels + _wheels(doc, pre, params, len(start.wheels) + 1)
    return WheeledRobot(
        name,
        str(doc.get("description", "")),
        tuple(params.items),
        start.mass,
        start.inertia,
        wheels,
        start.payloads,
        declared,
        source,
    )


def from_robot(rb: Robot) -> WheeledRobot:
    """Today's two-wheel robot file as a (2,0) wheel list, on the same parameters: two fixed
    wheels at C_0 -/+ L n (C_0 = C_c + d h), their planes along the heading (beta = 0 from
    PA of the left wheel, pi for the right in Campion's convention: both axles along +y),
    both driven; its payload a body fixed to the platform."""
    v = {q.name: q.symbol for q in rb.params}
    right_left = ((-1, 2), (1, 1))
    wheels = []
    for sign, index in sorted(right_left, key=lambda t: t[1]):
        wheels.append(
            Wheel(
                index=index,
                kind="fixed",
                px=v["d"],
                py=sign * v["L"],
                alpha=sp.atan2(sign * v["L"], v["d"]),
                beta=sp.pi / 2 - sp.atan2(sign * v["L"], v["d"]),
                r=v["r"],
                d=sp.Integer(0),
                gamma=sp.Integer(0),
                mass=v["m_w"],
                spin=v.get("I_w", sp.Integer(0)),
                diameter=v["I_m"],
                driven=True,
                steer_driven=False,
            )
        )
    loads = tuple(Body(b.m, b.inertia, b.ahead, b.left) for b in rb.payloads)
    return WheeledRobot(
        rb.name, rb.description, rb.params, v["m_c"], v["I_c"], tuple(wheels), loads, (2, 0)
    )


def is_wheel_list(doc: dict) -> bool:
    """True for a robot document that lists its wheels (``[[wheel]]``)."""
    return "wheel" in doc


def _path(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if (ROBOTS_DIR / f"{text}.toml").is_file() and not text.endswith(".toml"):
        return ROBOTS_DIR / f"{text}.toml"
    return Path(text).expanduser()


def document(name_or_path: str | Path) -> dict:
    """The parsed TOML of a built-in robot or a robot file (one-line error otherwise)."""
    path = _path(name_or_path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WheelListError(f"{path}: no such robot file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WheelListError(f"{path}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise WheelListError(f"{path}: malformed TOML: {exc}") from None


def read_wheeled(name_or_path: str | Path) -> WheeledRobot:
    """A wheel-list robot file, read and validated."""
    path = _path(name_or_path)
    return from_dict(document(path), path.stem, str(path))


def wheeled(name_or_path: str | Path) -> WheeledRobot:
    """Any robot as a wheel list: a ``[[wheel]]`` file as it is, a two-wheel file (the
    paper's format) through :func:`from_robot`."""
    doc = document(name_or_path)
    if is_wheel_list(doc):
        return read_wheeled(name_or_path)
    return from_robot(robot(name_or_path))


def wheel_list_robots() -> list[str]:
    """The built-in robot files of ``derive/robots/`` that list their wheels."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.toml") if is_wheel_list(document(p)))
