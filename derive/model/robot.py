"""Robot descriptions: one TOML file per robot, read as data (``tomllib``, never code).

A file names the platform (the body whose pose q = [x, y, phi] is tracked, centre of mass
C_c), the two driven wheels, and optional rigid payloads fixed to the platform. Every number
becomes a named symbolic parameter of the model (the file gives its default), in this order:
the paper's p = [m_c, m_w, L, r, d, I_c, I_m], then the wheels' spin inertia I_w about the
axle when the file gives it, then the payload's m_p1, I_p1, x_p1 (ahead of C_c), y_p1 (left
of C_c): two or more [[payload]] tables, all fixed to the platform, are one rigid body and are
combined into it before anything symbolic (:mod:`derive.model.rigid`). The axle offset d is signed
(the axle may lie behind C_c), except on the paper's robot, whose Section V stability claims
are decided on d >= 0; payload positions are signed, masses > 0, inertias >= 0. Two optional sections are not
model parameters but what a run on the robot uses: ``[limits]`` (``torque``, N m per
wheel, and ``wheel_speed``, rad/s: the run's ``sim.tau_max`` / ``sim.wheel_speed_max``) and
``[gains]`` (any of the laws' gains k_x, k_y, k_phi, K_1, K_2: :data:`GAINS`); the manifest
records both, and ``--robot`` applies them (``wmr_sym.loop.tuning``, which scales the
gains a file leaves out). The paper's robot is ``derive/robots/fareh.toml``: Table I lives
there and nowhere else on the derive side (``fareh_loaded.toml`` starts from it with
``base = "fareh"``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sympy as sp

from derive.algebra import symbols as s
from derive.model.rigid import PlanarBody, combine

ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"
PAPER_ROBOT = "fareh"


class RobotFileError(ValueError):
    """A robot file is unreadable or malformed; the message is one line naming the field."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


@dataclass(frozen=True)
class Param:
    """One model parameter: its symbol, default, unit, where the file sets it, and its sign."""

    symbol: sp.Symbol
    default: float
    unit: str
    field: str  # e.g. "wheels.radius", "payload[1].mass"
    doc: str
    check: str  # ">0", ">=0" or "" (any finite number)

    @property
    def name(self) -> str:
        return self.symbol.name

    def row(self) -> dict[str, Any]:
        """Its entry in a manifest's ``parameters`` list (the runtime's loader reads it)."""
        return {
            "name": self.name,
            "default": self.default,
            "unit": self.unit,
            "field": self.field,
            "doc": self.doc,
            "check": self.check,
        }


@dataclass(frozen=True)
class Payload:
    """A rigid body fixed to the platform: mass, inertia about its centre, and its offsets."""

    m: sp.Symbol
    inertia: sp.Symbol
    ahead: sp.Symbol
    left: sp.Symbol


@dataclass(frozen=True)
class Robot:
    """A validated robot description: its name, its parameters in calling order, its parts."""

    name: str
    description: str
    params: tuple[Param, ...]
    spin: sp.Symbol | None  # I_w, or None when the file leaves the wheel spin out
    payloads: tuple[Payload, ...]
    source: str = ""
    #: the file's payloads combined into one rigid body (None unless it gives two or more)
    combined: PlanarBody | None = None
    combined_count: int = 0  # how many [[payload]] tables ``combined`` is
    limits: tuple[tuple[str, float], ...] = ()  # [limits], (name, value) in _LIMITS order
    gains: tuple[tuple[str, float], ...] = ()  # [gains], (name, value) in GAINS order

    @property
    def p(self) -> sp.Matrix:
        """The parameter vector p, in calling order."""
        return sp.Matrix([q.symbol for q in self.params])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.params)

    @property
    def defaults(self) -> dict[str, float]:
        return {q.name: q.default for q in self.params}

    @property
    def is_paper_form(self) -> bool:
        """True when the model has exactly the paper's parameters p = [m_c, ..., I_m]."""
        return self.spin is None and not self.payloads


# section -> field -> (symbol name, unit, meaning, sign rule); required unless marked optional
_PLATFORM = {
    "mass": ("m_c", "kg", "platform mass without the driving wheels", ">0"),
    "inertia": ("I_c", "kg m^2", "platform inertia about C_c", ">0"),
    # signed (< 0: the axle behind C_c); the paper's robot keeps d >= 0 (see from_dict)
    "axle_ahead": ("d", "m", "axle midpoint C_0 ahead of C_c along the heading", ""),
}
_WHEELS = {
    "radius": ("r", "m", "wheel radius", ">0"),
    "half_track": ("L", "m", "half the distance between the wheels", ">0"),
    "mass": ("m_w", "kg", "one wheel with its motor rotor", ">0"),
    "inertia_diameter": ("I_m", "kg m^2", "wheel inertia about a diameter", ">0"),
    "inertia_spin": ("I_w", "kg m^2", "wheel inertia about its axle (optional)", ">=0"),
}
_PAYLOAD = {
    "mass": ("m_p", "kg", "payload mass", ">0"),
    "inertia": ("I_p", "kg m^2", "payload inertia about its own centre", ">=0"),
    "ahead": ("x_p", "m", "payload centre ahead of C_c", ""),
    "left": ("y_p", "m", "payload centre left of C_c", ""),
}
#: The paper's symbols, by name (their order is the paper's p).
_PAPER_SYMBOLS = dict(zip(s.PARAM_NAMES, s.p, strict=True))
TOP_LEVEL = (
    "name", "description", "base", "platform", "wheels", "payload", "limits", "gains",
)  # fmt: skip
#: [limits]: what the robot's motors can do (not model parameters: a run that asks more of
#: them says so); the URDF importer reads them from the wheel joints' <limit effort velocity>
_LIMITS = {
    "torque": ("N m", "largest motor torque per wheel (URDF <limit effort>)"),
    "wheel_speed": ("rad/s", "largest wheel speed (URDF <limit velocity>)"),
}


#: [gains]: the robot's own tuning of the laws, by the names of the generated functions'
#: gain inputs k = [k_x, k_y, k_phi] and K = [K_1, K_2] (derive.algebra.symbols, which the manifest's
#: input elements are; the runtime's scenario rules, wmr_sym.loop.scenario.SCHEMA["gains"],
#: agree: tests/test_robot_gains.py). A gain the file leaves out is scaled from the paper's
#: (wmr_sym.loop.tuning). k_phi may be 0 (the printed law (14)), the others are > 0.
GAINS = {str(g): (">=0" if g == s.k_phi else ">0") for g in (*s.k, *s.K)}


def _number(where: str, value: Any, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RobotFileError(f"{where} = {value!r}: must be a number")
    if not math.isfinite(value):
        raise RobotFileError(f"{where} = {value}: must be a finite number")
    if rule == ">0" and not value > 0:
        raise RobotFileError(f"{where} = {value}: must be > 0")
    if rule == ">=0" and not value >= 0:
        raise RobotFileError(f"{where} = {value}: must be >= 0")
    return float(value)


def _table(doc: dict, key: str, fields: dict, optional: tuple[str, ...], prefix: str) -> dict:
    table = doc.get(key)
    if table is None:
        raise RobotFileError(f"{prefix}[{key}]: missing section")
    if not isinstance(table, dict):
        raise RobotFileError(f"{prefix}{key} = {table!r}: must be a [{key}] table")
    for name in table:
        if name not in fields:
            raise RobotFileError(
                f"{prefix}{key}.{name} = {table[name]!r}: unknown field; "
                f"expected one of {', '.join(fields)}"
            )
    for name in fields:
        if name not in table and name not in optional:
            raise RobotFileError(f"{prefix}{key}.{name}: missing")
    return table


def _symbol(name: str, rule: str) -> sp.Symbol:
    if name in _PAPER_SYMBOLS:
        return _PAPER_SYMBOLS[name]
    if name == "I_w":
        return s.I_w
    if rule == ">0":
        return sp.Symbol(name, positive=True)
    return sp.Symbol(name, nonnegative=True) if rule == ">=0" else sp.Symbol(name, real=True)


def _param(table: dict, key: str, section: str, spec: tuple, where: str, suffix: str = "") -> Param:
    sym_name, unit, doc, rule = spec
    value = _number(f"{where}.{key}", table[key], rule)
    return Param(_symbol(sym_name + suffix, rule), value, unit, f"{section}.{key}", doc, rule)


def from_dict(doc: dict, name: str, source: str = "") -> Robot:
    """A validated :class:`Robot` from a parsed TOML document."""
    pre = f"{source}: " if source else ""
    for key, value in doc.items():
        if key not in TOP_LEVEL:
            raise RobotFileError(
                f"{pre}{key} = {value!r}: unknown top-level field; expected one of {', '.join(TOP_LEVEL)}"
            )
    for key in ("name", "description", "base"):
        if key in doc and not isinstance(doc[key], str):
            raise RobotFileError(f"{pre}{key} = {doc[key]!r}: must be a string")
    robot_name = doc.get("name", name)
    if not robot_name or not all(c.isalnum() or c in "_-" for c in robot_name):
        raise RobotFileError(f"{pre}name = {robot_name!r}: use letters, digits, _ and - only")
    plat = _table(doc, "platform", _PLATFORM, (), pre)
    wheels = _table(doc, "wheels", _WHEELS, ("inertia_spin",), pre)
    order = ["platform.mass", "wheels.mass", "wheels.half_track", "wheels.radius"]
    order += ["platform.axle_ahead", "platform.inertia", "wheels.inertia_diameter"]
    params = [_param_at(plat, wheels, f, pre) for f in order]
    if robot_name == PAPER_ROBOT:  # Section V's stability claims are decided on d >= 0
        d = params[4]
        params[4] = Param(
            d.symbol,
            _number(f"{pre}platform.axle_ahead", d.default, ">=0"),
            d.unit,
            d.field,
            d.doc,
            ">=0",
        )
    spin = None
    if "inertia_spin" in wheels:
        spec = _WHEELS["inertia_spin"]
        params.append(_param(wheels, "inertia_spin", "wheels", spec, pre + "wheels"))
        spin = s.I_w
    payloads, combined = _payloads(doc.get("payload", []), pre, params)
    return Robot(
        robot_name,
        doc.get("description", ""),
        tuple(params),
        spin,
        payloads,
        source,
        combined,
        len(doc.get("payload", [])) if combined else 0,
        _limits(doc, pre),
        _gains(doc, pre),
    )


def _limits(doc: dict, pre: str) -> tuple[tuple[str, float], ...]:
    """The optional [limits] section, each field checked like any other section's."""
    if doc.get("limits") is None:
        return ()
    table = _table(doc, "limits", _LIMITS, tuple(_LIMITS), pre)
    return tuple((k, _number(f"{pre}limits.{k}", table[k], ">0")) for k in _LIMITS if k in table)


def _gains(doc: dict, pre: str) -> tuple[tuple[str, float], ...]:
    """The optional [gains] section: any of the laws' gains (:data:`GAINS`), by name."""
    if doc.get("gains") is None:
        return ()
    table = _table(doc, "gains", GAINS, tuple(GAINS), pre)
    return tuple((k, _number(f"{pre}gains.{k}", table[k], GAINS[k])) for k in GAINS if k in table)


def _param_at(plat: dict, wheels: dict, where: str, pre: str) -> Param:
    section, key = where.split(".")
    table, fields = (plat, _PLATFORM) if section == "platform" else (wheels, _WHEELS)
    return _param(table, key, section, fields[key], pre + section)


def _payloads(
    items: Any, pre: str, params: list[Param]
) -> tuple[tuple[Payload, ...], PlanarBody | None]:
    """The file's [[payload]] tables, validated; two or more are combined into one rigid body
    (:func:`derive.model.rigid.combine`: they are all fixed to the platform) before anything
    symbolic, whose parameters m_p1, I_p1, x_p1, y_p1 default to the combined values.
    Returns the payloads of the model and the combined body (None for 0 or 1 payload)."""
    if not isinstance(items, list):
        raise RobotFileError(f"{pre}payload = {items!r}: must be an array of [[payload]] tables")
    read = []
    for i, item in enumerate(items, start=1):
        where = f"{pre}payload[{i}]"
        if not isinstance(item, dict):
            raise RobotFileError(f"{where} = {item!r}: must be a [[payload]] table")
        for key in item:
            if key not in _PAYLOAD:
                raise RobotFileError(
                    f"{where}.{key} = {item[key]!r}: unknown field; expected one of {', '.join(_PAYLOAD)}"
                )
        for key in _PAYLOAD:
            if key not in item:
                raise RobotFileError(f"{where}.{key}: missing")
        read.append(
            {key: _number(f"{where}.{key}", item[key], spec[3]) for key, spec in _PAYLOAD.items()}
        )
    if not read:
        return (), None
    combined = None
    if len(read) > 1:
        combined = combine(PlanarBody(v["mass"], v["ahead"], v["left"], v["inertia"]) for v in read)
        read = [
            {
                "mass": combined.mass,
                "inertia": combined.inertia,
                "ahead": combined.ahead,
                "left": combined.left,
            }
        ]
    made = {}
    for key, spec in _PAYLOAD.items():
        sym_name, unit, doc, rule = spec
        where = f"payload[1..{len(items)}] combined.{key}" if combined else f"payload[1].{key}"
        what = f"{doc} (the {len(items)} payloads combined)" if combined else doc
        sym = _symbol(f"{sym_name}1", rule)
        params.append(Param(sym, read[0][key], unit, where, what, rule))
        made[key] = sym
    return (Payload(made["mass"], made["inertia"], made["ahead"], made["left"]),), combined


def _parse(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RobotFileError(f"{path}: no such robot file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotFileError(f"{path}: cannot read ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(f"{path}: malformed TOML: {exc}") from None


def _with_base(doc: dict, path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """``base = "fareh"`` (a built-in) or ``base = "other.toml"`` (beside this file): start
    from that robot's tables; this file's fields replace the base's, field by field
    (``payload`` as a whole). ``name`` and ``description`` are not inherited."""
    base = doc.get("base")
    if base is None:
        return doc
    if not isinstance(base, str):
        raise RobotFileError(f"{path}: base = {base!r}: must be a string")
    builtin = ROBOTS_DIR / f"{base}.toml"
    target = builtin if builtin.is_file() and not base.endswith(".toml") else path.parent / base
    target = target.resolve()
    if target in seen:
        raise RobotFileError(f"{path}: base = {base!r}: robot files inherit in a circle")
    if not target.is_file():
        raise RobotFileError(f"{path}: base = {base!r}: no such built-in robot or file")
    parent = _with_base(_parse(target), target, (*seen, target))
    merged = {k: v for k, v in parent.items() if k not in ("name", "description", "base")}
    for key, value in doc.items():
        if key == "base":
            continue
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def robot_document(name_or_path: str | Path) -> dict:
    """A robot's document as read, after ``base`` (what its model depends on besides the
    derive sources): for a cache key."""
    text = str(name_or_path)
    if (ROBOTS_DIR / f"{text}.toml").is_file() and not text.endswith(".toml"):
        path = ROBOTS_DIR / f"{text}.toml"
    else:
        path = Path(text).expanduser()
    return _with_base(_parse(path), path.resolve(), (path.resolve(),))


def read_robot(path: str | Path) -> Robot:
    """Read and validate a robot file; any problem is a one-line :class:`RobotFileError`."""
    path = Path(path)
    doc = _with_base(_parse(path), path.resolve(), (path.resolve(),))
    return from_dict(doc, path.stem, str(path))


def builtin_robots() -> list[str]:
    """Names of the built-in two-wheel robot files in ``derive/robots/`` (the paper's first);
    the wheel-list files there are :func:`derive.wheels.spec.wheel_list_robots`."""
    # files that list their wheels ([[wheel]], derive.wheels) are derived on request only
    names = sorted(p.stem for p in ROBOTS_DIR.glob("*.toml") if "wheel" not in _parse(p))
    return [PAPER_ROBOT] + [n for n in names if n != PAPER_ROBOT]


def robot(name_or_path: str | Path = PAPER_ROBOT) -> Robot:
    """A built-in robot by name, or a robot file by path."""
    text = str(name_or_path)
    if (ROBOTS_DIR / f"{text}.toml").is_file() and not text.endswith(".toml"):
        return read_robot(ROBOTS_DIR / f"{text}.toml")
    path = Path(text).expanduser()
    if path.suffix == ".toml" or path.is_file():
        return read_robot(path)
    raise RobotFileError(
        f"robot {text!r}: not a built-in ({', '.join(builtin_robots())}) and not a file"
    )
