"""Import a URDF robot as a robot file of :mod:`derive.model.robot`'s schema (numpy only, no SymPy).

``import_urdf(path)`` reads a URDF (with ROS's ``urdf_parser_py``; the file is data, nothing
in it is run) and returns the robot file's TOML text and a :class:`Report` of every choice:

- the **platform** is the link both wheel joints hang from (or ``platform``); its inertial
  origin is C_c, and its inertia about the vertical through C_c is the zz entry of its tensor
  rotated into the platform frame (the platform frame's z axis is taken as the vertical, its
  x axis as the heading);
- the **wheels** are two continuous (or revolute) joints whose axes point sideways (+-y) in
  the platform frame: ``half_track`` is half their separation, ``axle_ahead`` how far their
  midpoint lies ahead of C_c, the radius comes from the wheel link's collision cylinder,
  else its visual cylinder, else ``wheel_radius``; the spin inertia I_w is the wheel's
  inertia about the joint axis, I_m its inertia about the vertical (the tensor as written,
  rotated into the platform frame by the joint's rpy exactly as written);
- every other link with an ``<inertial>`` rigidly attached to the platform (fixed joints, at
  any depth, in either direction of the tree) is a ``[[payload]]``.

The schema's scalar inertias assume each wheel's spin axis exactly lateral and drop the
products of inertia: :func:`wheel_left_out` bounds the terms left out (the spin-yaw product
that an axis tilt creates, and the change of the wheel's yaw inertia with its angle), and
:attr:`Report.mbar_bound` bounds what they change in Mbar (eq. 10). Anything the schema
cannot hold is refused with a one-line :class:`UrdfError`.
"""

from __future__ import annotations

import json
import math
import re
import textwrap
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from derive.model.rigid import PlanarBody, combine

#: A wheel axis tilted more than this from the lateral is refused unless allow_tilt.
MAX_TILT_DEG = 1.0
#: Lengths (m) that must agree for the wheels to be symmetric and on one axle.
LENGTH_TOL = 1e-9
#: Relative agreement of the two wheels' mass, radius and inertias (the schema has one wheel).
SAME_TOL = 1e-9
MOVABLE = ("continuous", "revolute")
#: A swivel whose wheel trails less than this (m) is a steered wheel, not a caster.
CASTER_TRAIL_MIN = 1e-3
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_XACRO = re.compile(r"\$\{|\$\(")
XACRO_NS = "{http://www.ros.org/wiki/xacro}"


class UrdfError(ValueError):
    """A URDF that cannot be imported; the message is one line naming the file and the field."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


@dataclass
class Report:
    """What :func:`import_urdf` found and chose; ``header`` is the robot file's comment."""

    source: str
    robot: str
    platform: str
    left: str  # the left wheel's joint
    right: str
    radius_from: str
    values: dict[str, float]  # the robot file's numbers, by schema field
    c_c: tuple[float, float, float]  # C_c in the platform frame
    axis_sign: dict[str, float]  # +1 when a wheel joint's axis points left (+y)
    tilt_deg: dict[str, float]  # each wheel axis's angle from the lateral, degrees
    left_out: dict[str, float]  # terms the schema drops (kg m^2), by description
    mbar_bound: tuple[tuple[float, float], tuple[float, float]]  # |Mbar change| <= this
    wheel_terms: tuple[LeftOut, LeftOut] = ()  # left wheel's, right wheel's

    def cbar_v_bound(self, V) -> np.ndarray:
        """|Cbar V change| at V from the terms left out (:func:`cbar_v_bound`)."""
        v = self.values
        return cbar_v_bound(self.wheel_terms, v["wheels.radius"], v["wheels.half_track"], V)

    def recognised(self) -> list[str]:
        """What the import recognised, one line each (``wmr-sym robot import`` prints it)."""
        v = self.values
        d = v["platform.axle_ahead"]
        where = f"{abs(d):.6g} m {'ahead of' if d >= 0 else 'behind'} C_c"
        lines = [
            f"driven wheels: {self.left} (left), {self.right} (right) on platform "
            f"{self.platform}: radius {v['wheels.radius']:.6g} m (from {self.radius_from}), "
            f"half track {v['wheels.half_track']:.6g} m, axle midpoint {where}",
        ]
        for c in self.passive_casters:
            lines.append(
                f"passive caster: {c.swivel} (swivel) + {c.wheel} (wheel), no transmission: "
                f"at (ahead {c.at[0]:.6g}, left {c.at[1]:.6g}) m from C_c, {c.mass:.6g} kg, "
                f"trail {c.trail:.6g} m; its links are payloads at joint angles 0"
            )
        if not self.passive_casters:
            lines.append("passive casters: none (a caster on fixed joints is a payload)")
        merged = [f"{', '.join(links)} -> {joint}" for joint, links in self.merged.items()]
        lines.append(f"merged into a wheel: {'; '.join(merged) if merged else 'none'}")
        if self.combined is not None:
            b = self.combined
            lines.append(
                f"payloads: {len(self.payloads)} links ({', '.join(self.payloads)}), combined "
                f"into one rigid body: {b.mass:.6g} kg at (ahead {b.ahead:.6g}, left "
                f"{b.left:.6g}) m, {b.inertia:.6g} kg m^2 about its centre"
            )
        else:
            lines.append(f"payloads: {', '.join(self.payloads) or 'none'}")
        if self.limits:
            shown = ", ".join(
                f"{k} {val:g} {'N m' if k == 'torque' else 'rad/s'}"
                for k, val in self.limits.items()
            )
            lines.append(f"limits read (wheel joints' <limit effort velocity>): {shown}")
        else:
            lines.append("limits read: none (no <limit effort velocity> on both wheel joints)")
        tilt = max(self.tilt_deg.values())
        lines.append(
            f"tilt bound: wheel axes tilted {tilt:.3f} deg from the lateral at most; the terms "
            f"left out change Mbar by at most {self.mbar_bound[0][1]:.3g} kg m (v-omega) and "
            f"{self.mbar_bound[1][1]:.3g} kg m^2 (omega-omega)"
        )
        return lines

    payloads: list[str] = field(default_factory=list)
    casters: list[str] = field(default_factory=list)  # payload links named caster (fixed)
    passive_casters: list[_Caster] = field(default_factory=list)  # swivel casters
    merged: dict[str, list[str]] = field(default_factory=dict)  # wheel joint -> links merged
    limits: dict[str, float] = field(default_factory=dict)  # [limits] of the robot file
    combined: PlanarBody | None = None  # the payloads as one body (two or more)
    skipped: list[str] = field(default_factory=list)  # links without inertia, with why
    options: list[str] = field(default_factory=list)  # the options given, as on the CLI
    warnings: list[str] = field(default_factory=list)  # the parser's (e.g. unknown tags)
    header: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------
# Geometry
# ------------------------------------------------------------------------------------------
def rotation(rpy) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp_, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp_], [0, 1, 0], [-sp_, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform(origin) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin>`` (identity when absent)."""
    t = np.eye(4)
    if origin is not None:
        t[:3, :3] = rotation(origin.rpy or (0, 0, 0))
        t[:3, 3] = [float(v) for v in (origin.xyz or (0, 0, 0))]
    return t


def tensor(inertia) -> np.ndarray:
    """The symmetric 3x3 inertia tensor of a URDF ``<inertia>``."""
    i = inertia
    return np.array(
        [[i.ixx, i.ixy, i.ixz], [i.ixy, i.iyy, i.iyz], [i.ixz, i.iyz, i.izz]], dtype=float
    )


@dataclass(frozen=True)
class LeftOut:
    """Bounds, over every wheel angle theta, of one wheel's terms the schema leaves out (kg m^2).

    ``spin_yaw``: |c(theta)|, the spin-yaw product; ``yaw_change``: |u^T I0 u - I_m|, how far
    the yaw inertia moves from its value at theta = 0; ``*_rate``: their theta-derivatives.
    """

    spin_yaw: float
    yaw_change: float
    spin_yaw_rate: float
    yaw_change_rate: float


def wheel_left_out(I0: np.ndarray, axis: np.ndarray) -> LeftOut:
    """Bounds of the wheel terms the schema leaves out, over every wheel angle theta.

    The wheel's angular velocity is phidot e_z + thetadot a; its tensor in the platform frame
    is R_a(theta) I0 R_a(theta)^T. The schema keeps I_w = a^T I0 a (the same at every theta)
    and I_m = e_z^T I0 e_z (theta = 0). Left out: the spin-yaw product c(theta) = u^T I0 a
    with u = R_a(theta)^T e_z, and the change of the yaw inertia u^T I0 u - I_m. Writing
    u = alpha a + beta (cos theta b1 + sin theta b2), c = alpha I_w + beta (p1 cos + p2 sin):
    max |c| = |alpha| I_w + beta |p|, max |c'| = beta |p|; u^T I0 u = const
    + 2 alpha beta |p| cos(theta - t1) + beta^2 R2 cos(2 theta - t2), so it moves by at most
    2 (2 |alpha| beta |p| + beta^2 R2), at a rate of at most 2 |alpha| beta |p| + 2 beta^2 R2.
    """
    ez = np.array([0.0, 0.0, 1.0])
    alpha = float(ez @ axis)
    perp = ez - alpha * axis
    beta = float(np.linalg.norm(perp))
    spin = float(axis @ I0 @ axis)
    if beta < 1e-15:  # a vertical axis: the spin is the yaw (refused before we get here)
        return LeftOut(abs(alpha) * spin, 0.0, 0.0, 0.0)
    b1 = perp / beta
    b2 = np.cross(axis, b1)
    p = math.hypot(float(b1 @ I0 @ axis), float(b2 @ I0 @ axis))
    r2 = math.hypot((float(b1 @ I0 @ b1) - float(b2 @ I0 @ b2)) / 2, float(b1 @ I0 @ b2))
    first, second = 2 * abs(alpha) * beta * p, beta**2 * r2
    return LeftOut(abs(alpha) * spin + beta * p, 2 * (first + second), beta * p, first + 2 * second)


def mbar_bound(terms: tuple[LeftOut, LeftOut], r: float, L: float) -> np.ndarray:
    """|Mbar(URDF) - Mbar(schema)| entry-wise, from the wheels' left-out terms (eq. 10).

    The terms add omega sum_i w_i c_i + omega^2/2 sum_i delta_i to T, with the wheel rates
    w = [(v + L omega)/r, (v - L omega)/r] (signs by the axes): Mbar gains c_i / r in (v,
    omega) and 2 (+-L/r) c_i + delta_i in (omega, omega)."""
    b01 = sum(t.spin_yaw for t in terms) / r
    b11 = sum(2 * t.spin_yaw * L / r + t.yaw_change for t in terms)
    return np.array([[0.0, b01], [b01, b11]])


def cbar_v_bound(terms: tuple[LeftOut, LeftOut], r: float, L: float, V) -> np.ndarray:
    """|Cbar V (URDF) - Cbar V (schema)| at V = [v, omega], from the wheels' left-out terms.

    With T_left = omega sum w_i c_i(theta_i) + omega^2/2 sum delta_i(theta_i) and thetadot_i =
    w_i, the bias along V_k is sum_i [d(dT_left/dV_k)/dtheta_i w_i - dT_left/dtheta_i
    dw_i/dV_k] = sum_i [e_k w_i^2 c_i' + e_k omega w_i delta_i' - omega^2/2 delta_i' dw_i/dV_k],
    e = [0, 1] (T_left does not depend on x, y, phi, nor on xdot, ydot)."""
    v, omega = (float(x) for x in V)
    wheels = ((v + L * omega) / r, (v - L * omega) / r)
    bv = sum(omega**2 / 2 * t.yaw_change_rate / r for t in terms)
    bw = sum(
        w**2 * t.spin_yaw_rate
        + abs(omega * w) * t.yaw_change_rate
        + omega**2 / 2 * t.yaw_change_rate * L / r
        for t, w in zip(terms, wheels, strict=True)
    )
    return np.array([bv, bw])


# ------------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------------
@contextmanager
def _quiet_parser(messages: list[str]) -> Iterator[None]:
    """urdf_parser_py writes warnings (unknown tags) to stderr: collect them instead."""
    from urdf_parser_py import xml_reflection
    from urdf_parser_py.xml_reflection import core

    saved = core.on_error, xml_reflection.on_error
    core.on_error = xml_reflection.on_error = messages.append
    try:
        yield
    finally:
        core.on_error, xml_reflection.on_error = saved


def _read(path: Path):
    """The parsed robot (urdf_parser_py), after the checks a parser does not make."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UrdfError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfError(f"{path}: cannot read ({exc})") from None
    try:
        root = ET.fromstring(text)  # comments are dropped: xacro leaves its text in them
    except ET.ParseError as exc:
        if "unbound prefix" in str(exc) and "xacro:" in text:
            raise UrdfError(f"{path}: xacro left in ({exc}): run xacro first") from None
        raise UrdfError(f"{path}: not XML ({exc})") from None
    _check_no_xacro(path, root)
    if root.tag != "robot":
        raise UrdfError(f"{path}: not a URDF: root element <{root.tag}>, expected <robot>")
    from urdf_parser_py.urdf import URDF

    warnings: list[str] = []
    try:
        with _quiet_parser(warnings):
            robot = URDF.from_xml_string(text)
    except Exception as exc:  # the parser raises bare Exception/AssertionError on bad values
        raise UrdfError(f"{path}: malformed URDF: {exc}") from None
    return robot, warnings, root


def _check_no_xacro(path: Path, root: ET.Element) -> None:
    """Refuse what xacro would have expanded, judged on the parsed XML (not the raw text):
    an element in xacro's namespace, or ``${...}`` / ``$(...)`` in an attribute value or in
    text. xacro's output keeps ``xmlns:xacro`` on <robot> and its own text in comments
    (``<!-- <xacro:include .../> -->``); neither is refused."""
    for element in root.iter():
        tag = element.tag if isinstance(element.tag, str) else ""
        if tag.startswith(XACRO_NS) or tag.startswith("xacro:"):
            name = tag.split("}")[-1]
            raise UrdfError(f"{path}: xacro left in (element <xacro:{name}>): run xacro first")
        for key, value in element.attrib.items():
            if _XACRO.search(value):
                raise UrdfError(
                    f"{path}: xacro left in (<{tag.split('}')[-1]} {key}={value!r}>): "
                    "run xacro first"
                )
        if element.text and _XACRO.search(element.text):
            raise UrdfError(
                f"{path}: xacro left in (text {element.text.strip()[:40]!r} in "
                f"<{tag.split('}')[-1]}>): run xacro first"
            )


def _check_tree(path: Path, robot) -> None:
    names = [link.name for link in robot.links]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise UrdfError(f"{path}: link {dup[0]!r} is defined twice")
    children = []
    for j in robot.joints:
        if j.type not in JOINT_TYPES:
            raise UrdfError(f"{path}: joint {j.name!r}: type {j.type!r} is not a URDF joint type")
        for end in (j.parent, j.child):
            if end not in robot.link_map:
                raise UrdfError(f"{path}: joint {j.name!r}: no link named {end!r}")
        children.append(j.child)
    twice = sorted({c for c in children if children.count(c) > 1})
    if twice:
        raise UrdfError(f"{path}: link {twice[0]!r} is the child of two joints: not a tree")
    roots = [n for n in names if n not in children]
    if len(roots) != 1:
        raise UrdfError(f"{path}: the links form {len(roots)} trees ({', '.join(roots)}), not one")


def _axis(joint) -> np.ndarray:
    """A joint's unit axis in its parent link's frame (URDF's default axis is x)."""
    a = np.array([float(v) for v in (joint.axis or (1, 0, 0))])
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise UrdfError(f"joint {joint.name!r}: axis {tuple(a)} has zero length")
    return transform(joint.origin)[:3, :3] @ (a / n)


def _is_wheel_like(joint) -> bool:
    """Continuous/revolute with an axis nearer the horizontal than the vertical."""
    return joint.type in MOVABLE and abs(_axis(joint)[2]) < math.sqrt(0.5)


def _steering(robot, joint) -> str | None:
    """The movable joint with a vertical-ish axis above ``joint``, if any (a steered wheel)."""
    link = joint.parent
    while link in robot.parent_map:
        name, link = robot.parent_map[link]
        above = robot.joint_map[name]
        if above.type in MOVABLE and not _is_wheel_like(above):
            return above.name
    return None


def _rigid_group(robot, start: str) -> dict[str, np.ndarray]:
    """Every link rigidly attached to ``start`` (fixed joints, both directions): its transform
    from the link's frame to ``start``'s."""
    out = {start: np.eye(4)}
    todo = [start]
    while todo:
        link = todo.pop()
        for j in robot.joints:
            if j.type != "fixed":
                continue
            if j.parent == link and j.child not in out:
                out[j.child] = out[link] @ transform(j.origin)
                todo.append(j.child)
            elif j.child == link and j.parent not in out:
                out[j.parent] = out[link] @ np.linalg.inv(transform(j.origin))
                todo.append(j.parent)
    return out


def _subtree(robot, joint) -> list[str]:
    """The links below ``joint`` (its child and everything under it)."""
    out, todo = [], [joint.child]
    while todo:
        link = todo.pop()
        out.append(link)
        todo += [child for _, child in robot.child_map.get(link, [])]
    return out


def _mass(robot, link: str) -> float:
    inertial = robot.link_map[link].inertial
    return float(inertial.mass) if inertial is not None and inertial.mass is not None else 0.0


def _inertial(path: Path, robot, link: str, to_platform: np.ndarray):
    """(mass, centre in the platform frame, tensor about the centre in the platform frame)."""
    inertial = robot.link_map[link].inertial
    mass = float(inertial.mass)
    if not (math.isfinite(mass) and mass > 0):
        raise UrdfError(f"{path}: link {link!r}: mass = {mass}: must be > 0")
    if inertial.inertia is None:
        raise UrdfError(f"{path}: link {link!r}: <inertial> has no <inertia>")
    local = tensor(inertial.inertia)
    if not np.all(np.isfinite(local)):
        raise UrdfError(f"{path}: link {link!r}: <inertia> has a non-finite entry")
    low = float(np.linalg.eigvalsh(local).min())
    if low < -1e-12 * max(1.0, float(np.abs(local).max())):
        raise UrdfError(
            f"{path}: link {link!r}: <inertia> is not positive semidefinite "
            f"(smallest eigenvalue {low:.3g})"
        )
    t = to_platform @ transform(inertial.origin)
    rot = t[:3, :3]
    return mass, t[:3, 3], rot @ local @ rot.T


def _radius(robot, link: str, given: float | None) -> tuple[float, str]:
    body = robot.link_map[link]
    for kind, items in (("collision", body.collisions), ("visual", body.visuals)):
        for item in items:
            geometry = getattr(item, "geometry", None)
            if type(geometry).__name__ == "Cylinder":
                return float(geometry.radius), f"{link}'s {kind} cylinder"
    if given is not None:
        return float(given), "--wheel-radius"
    raise UrdfError(
        f"wheel link {link!r} has no cylinder in <collision> or <visual>: "
        "--wheel-radius R gives the radius"
    )


# ------------------------------------------------------------------------------------------
# The import
# ------------------------------------------------------------------------------------------
def _actuated(root: ET.Element) -> set[str]:
    """The joints a <transmission> or <ros2_control> block drives (by name)."""
    names = set()
    for block in (*root.iter("transmission"), *root.iter("ros2_control")):
        names |= {j.get("name") for j in block.iter("joint") if j.get("name")}
    return names


@dataclass
class _Caster:
    """A passive swivel caster: a continuous joint about the vertical with one unactuated
    wheel joint below it (the links below the swivel, at joint angles 0)."""

    swivel: str
    wheel: str
    links: list[str]
    trail: float = 0.0  # horizontal distance from the swivel axis to the caster wheel's axle
    mass: float = 0.0
    at: tuple[float, float] = (0.0, 0.0)  # the swivel axis, ahead/left of C_c


def _find_casters(robot, actuated: set[str]) -> list[_Caster]:
    """Every passive swivel caster: a continuous joint whose axis is nearer the vertical than
    the horizontal, not actuated, with exactly one movable joint below it, wheel-like and not
    actuated either (a driven or steered wheel has a transmission, or is a car's)."""
    out = []
    for j in robot.joints:
        if j.type != "continuous" or _is_wheel_like(j) or j.name in actuated:
            continue
        below = _subtree(robot, j)
        moving = [k for k in robot.joints if k.parent in below and k.type != "fixed"]
        if len(moving) == 1 and _is_wheel_like(moving[0]) and moving[0].name not in actuated:
            if _trail(robot, j, moving[0]) > CASTER_TRAIL_MIN:
                out.append(_Caster(j.name, moving[0].name, below))
    return out


def _trail(robot, swivel, wheel) -> float:
    """The horizontal distance from the swivel's axis to the wheel's axle (m), at joint angles
    0, in the swivel's frame: a caster trails its wheel so that it aligns itself; a steered
    wheel sits under its steering axis."""
    pose, link = np.eye(4), wheel.parent
    chain = []
    while link != swivel.child:
        name, link = robot.parent_map[link]
        chain.append(transform(robot.joint_map[name].origin))
    for t in reversed(chain):
        pose = pose @ t
    at = (pose @ transform(wheel.origin))[:3, 3]
    a = np.array([float(v) for v in (swivel.axis or (1, 0, 0))])
    a = a / np.linalg.norm(a)
    return float(np.linalg.norm(at - (at @ a) * a))


def _skid_steer(robot, candidates) -> str | None:
    """Four or more wheel joints hanging from one rigid body, at least two on each side with
    parallel axes at different places along the heading: a skid-steer robot (Husky, Jackal,
    Pioneer 3-AT). Returns the joints' names when it is one."""
    if len(candidates) < 4:
        return None
    group_of = {}
    for j in candidates:
        group_of.setdefault(j.parent, []).append(j)
    platform = max(group_of, key=lambda k: len(group_of[k]))
    group = _rigid_group(robot, platform)
    wheels = [j for j in candidates if j.parent in group]
    spots = [(group[j.parent] @ transform(j.origin))[:3, 3] for j in wheels]
    left = [p for p in spots if p[1] > LENGTH_TOL]
    right = [p for p in spots if p[1] < -LENGTH_TOL]
    spread = lambda side: max(p[0] for p in side) - min(p[0] for p in side)  # noqa: E731
    if len(left) >= 2 and len(right) >= 2 and spread(left) > 1e-3 and spread(right) > 1e-3:
        return ", ".join(j.name for j in wheels)
    return None


def _choose_wheels(path: Path, robot, wheels, casters: list[_Caster] = ()) -> list:
    passive = {c.wheel for c in casters}
    candidates = [j for j in robot.joints if _is_wheel_like(j) and j.name not in passive]
    skid = _skid_steer(robot, candidates)
    if skid is not None:
        raise UrdfError(
            f"{path}: a skid-steer robot ({len(skid.split(', '))} wheel joints, two or more "
            f"per side: {skid}): its wheels slip sideways whenever it turns, so this model's "
            "rolling constraint (no side slip at any wheel) does not hold; not supported (a "
            "differential-drive model of it, written by hand, would leave the slip out)"
        )
    for j in candidates:
        steer = _steering(robot, j)
        if steer is not None:
            raise UrdfError(
                f"{path}: wheel joint {j.name!r} is steered by joint {steer!r} (a car-like robot "
                "or a swivel caster): the two-wheel schema has no steered wheels (a caster on "
                f"fixed joints is imported as a payload); as a wheel list: python -m "
                f"derive.wheels.urdf {path}"
            )
    if wheels is None:
        if len(candidates) != 2:
            names = ", ".join(j.name for j in candidates) or "none"
            raise UrdfError(
                f"{path}: found {len(candidates)} drivable wheel joints ({names}), need exactly "
                "two: --wheels LEFT,RIGHT picks two"
            )
        return candidates
    if isinstance(wheels, str):
        wheels = [w.strip() for w in wheels.split(",")]
    wheels = list(wheels)
    if len(wheels) != 2 or wheels[0] == wheels[1]:
        raise UrdfError(f"--wheels {','.join(wheels)}: give two joints, LEFT,RIGHT")
    picked = []
    for name in wheels:
        j = robot.joint_map.get(name)
        if j is None or j.type not in MOVABLE:
            found = ", ".join(c.name for c in candidates) or "none"
            what = "no such joint" if j is None else f"a {j.type} joint"
            raise UrdfError(f"--wheels {name}: {what}; drivable wheel joints: {found}")
        picked.append(j)
    return picked


def _platform(path: Path, robot, joints, platform: str | None) -> str:
    if platform is not None:
        if platform not in robot.link_map:
            raise UrdfError(f"--platform {platform}: no such link in {path}")
        return platform
    parents = sorted({j.parent for j in joints})
    group = _rigid_group(robot, parents[0])
    if len(parents) > 1 and all(p in group for p in parents):  # p3dx: hubs fixed to the body
        heaviest = max(group, key=lambda n: (_mass(robot, n), n == parents[0]))
        if _mass(robot, heaviest) > 0:
            return heaviest
    if len(parents) != 1:
        raise UrdfError(
            f"{path}: the wheel joints hang from different links ({', '.join(parents)}): "
            "--platform LINK names the platform"
        )
    return parents[0]


def _check_moving(path: Path, robot, group: dict, wheels, casters=()) -> list[str]:
    """Refuse a link with mass that moves relative to the platform other than the two wheels
    (with the links fixed to them) and the passive casters; return the massless ones (listed
    as skipped)."""
    skipped = []
    wheel_names = {j.name for j in wheels} | {c.swivel for c in casters}
    for j in robot.joints:
        if j.type == "fixed" or (j.parent not in group and j.child not in group):
            continue
        if j.name in wheel_names:
            continue
        if j.child in group:  # the platform hangs from a moving joint (e.g. world -> base)
            moving = [n for n in robot.link_map if n not in group]
            moving = [n for n in moving if n not in _all_below(robot, wheels)]
        else:
            moving = _subtree(robot, j)
        heavy = [n for n in moving if _mass(robot, n) > 0]
        if heavy:
            raise UrdfError(
                f"{path}: joint {j.name!r} ({j.type}) moves link {heavy[0]!r} "
                f"({_mass(robot, heavy[0]):g} kg) relative to the platform: only the two wheel "
                "joints may move; make it fixed to import it as a payload"
            )
        skipped += [f"{n} (no mass, moves with joint {j.name})" for n in moving]
    for j in wheels:
        fixed = _rigid_group(robot, j.child)  # a hubcap: part of the wheel (merged)
        riders = [n for n in _subtree(robot, j) if n not in fixed and _mass(robot, n) > 0]
        if riders:
            raise UrdfError(
                f"{path}: link {riders[0]!r} moves relative to wheel link {j.child!r} (a "
                f"joint below wheel joint {j.name!r} that is not fixed): only links fixed "
                "to a wheel are part of it"
            )
    return skipped


def _all_below(robot, joints) -> set[str]:
    return {n for j in joints for n in _subtree(robot, j)}


@dataclass
class _Wheel:
    joint: str
    link: str
    origin: np.ndarray  # joint origin in the platform frame
    axis: np.ndarray  # unit axis in the platform frame
    mass: float
    I_m: float
    I_w: float
    radius: float
    radius_from: str
    tilt_deg: float
    left_out: LeftOut
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))  # of mass, platform frame
    merged: list[str] = field(default_factory=list)  # links fixed to the wheel, merged in


def _wheel(path, robot, joint, group, wheel_radius, allow_tilt) -> _Wheel:
    to_parent = group[joint.parent]
    at_joint = to_parent @ transform(joint.origin)
    axis = to_parent[:3, :3] @ _axis(joint)
    tilt = math.degrees(math.acos(min(1.0, abs(float(axis[1])))))
    if tilt > MAX_TILT_DEG and not allow_tilt:
        shown = ", ".join(f"{v:.3g}" for v in axis)
        raise UrdfError(
            f"{path}: wheel joint {joint.name!r}: axis ({shown}) in the platform frame is "
            f"{tilt:.3g} deg from the lateral (y) axis (limit {MAX_TILT_DEG:g} deg): "
            "--allow-tilt imports it anyway"
        )
    if robot.link_map[joint.child].inertial is None:
        raise UrdfError(f"{path}: wheel link {joint.child!r} has no <inertial>")
    fixed = _rigid_group(robot, joint.child)  # the wheel and the links fixed to it (a hubcap)
    parts = [n for n in fixed if _mass(robot, n) > 0]
    mass, centre, I0 = composite(
        [_inertial(path, robot, n, at_joint @ fixed[n]) for n in sorted(parts)]
    )
    rel = centre - at_joint[:3, 3]
    off = float(np.linalg.norm(rel - (rel @ axis) * axis))  # from the axle, not along it
    if off > 1e-6:
        raise UrdfError(
            f"{path}: wheel link {joint.child!r}: centre of mass {off * 1e3:.3g} mm off its "
            "axle: the schema's wheel is balanced (its mass on the spin axis)"
        )
    try:
        radius, source = _radius(robot, joint.child, wheel_radius)
    except UrdfError as exc:
        raise UrdfError(f"{path}: {exc}") from None
    if not (math.isfinite(radius) and radius > 0):
        raise UrdfError(f"{path}: wheel {joint.child!r}: radius = {radius}: must be > 0")
    return _Wheel(
        joint.name,
        joint.child,
        at_joint[:3, 3],
        axis,
        mass,
        float(I0[2, 2]),
        float(axis @ I0 @ axis),
        radius,
        source,
        tilt,
        wheel_left_out(I0, axis),
        centre,
        sorted(n for n in parts if n != joint.child),
    )


def composite(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """Rigid bodies fixed together as one, as Pinocchio merges a fixed joint's child into its
    parent: (mass, centre, tensor about the centre), from (mass, centre, tensor about its own
    centre) per part, all in one frame (the parallel-axis theorem, in 3D)."""
    m = sum(p[0] for p in parts)
    c = sum(p[0] * p[1] for p in parts) / m
    total = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - c
        total += Ii + mi * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return m, c, total


def _merged_offsets(path: Path, left: _Wheel, right: _Wheel) -> None:
    """A wheel with links fixed to it (a hubcap outboard) has its centre of mass on its axle
    but off the joint origin, at (a, +-b) from C_0 instead of (0, +-L). The schema puts the
    wheel's mass at the joint origin: with the two wheels mirror images, the cross terms
    v omega b cancel between them and the wheel's kinetic energy is the schema's with
    I_m = its yaw inertia about its centre + m (a^2 + b^2 - L^2), exactly. So I_m becomes
    that (an effective inertia about a diameter); the wheels must be mirror images."""
    if not (left.merged or right.merged):
        return
    c0 = (left.origin + right.origin) / 2
    L = (left.origin[1] - right.origin[1]) / 2
    (al, bl), (ar, br) = ((w.centre - c0)[:2] for w in (left, right))
    if abs(al - ar) > LENGTH_TOL or abs(bl + br) > LENGTH_TOL:
        raise UrdfError(
            f"{path}: wheels with the links fixed to them are not mirror images: centres of "
            f"mass at (ahead {al:.6g}, left {bl:.6g}) and (ahead {ar:.6g}, left {br:.6g}) m "
            "from the axle midpoint"
        )
    for w in (left, right):
        a, b = (w.centre - c0)[:2]
        w.I_m = w.I_m + w.mass * (a * a + b * b - L * L)


def _limits(path: Path, robot, left: _Wheel, right: _Wheel) -> dict[str, float]:
    """The wheel joints' ``<limit effort velocity>`` (the smaller of the two wheels'), as the
    robot file's [limits] torque (N m per wheel) and wheel_speed (rad/s); 0 or absent: none."""
    out = {}
    for key, attr in (("torque", "effort"), ("wheel_speed", "velocity")):
        values = []
        for w in (left, right):
            limit = robot.joint_map[w.joint].limit
            value = getattr(limit, attr, None) if limit is not None else None
            if value is not None and float(value) > 0 and math.isfinite(float(value)):
                values.append(float(value))
        if len(values) == 2:
            out[key] = min(values)
    return out


def _same(path: Path, what: str, a: float, b: float, left: _Wheel, right: _Wheel) -> None:
    if abs(a - b) > SAME_TOL * max(abs(a), abs(b)):
        raise UrdfError(
            f"{path}: wheel {what} differs: {left.joint} {a:.6g}, {right.joint} {b:.6g}: "
            "the schema has one wheel, both alike"
        )


def _name(robot_name: str | None, path: Path) -> str:
    raw = robot_name or path.stem
    return re.sub(r"[^A-Za-z0-9_-]", "_", raw) or "imported"


def _fmt(value: float) -> str:
    """A TOML float, to 12 significant digits (rotations leave 1e-17 residues, e.g.
    -0.04000000000000001)."""
    text = repr(float(f"{float(value):.12g}"))
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def import_urdf(
    path: str | Path,
    platform: str | None = None,
    wheels: str | list[str] | None = None,
    wheel_radius: float | None = None,
    allow_tilt: bool = False,
) -> tuple[str, Report]:
    """A URDF robot as a robot file (TOML text) and the :class:`Report` of the import.

    ``platform``: the platform link (default: the link both wheel joints hang from);
    ``wheels``: the two wheel joints, left first ("LEFT,RIGHT" or a pair), when the file has
    other drivable joints; ``wheel_radius``: used when a wheel link has no cylinder;
    ``allow_tilt``: import wheel axes tilted more than 1 deg from the lateral. Any problem is
    a one-line :class:`UrdfError`.
    """
    path = Path(path)
    robot, warnings, root = _read(path)
    _check_tree(path, robot)
    actuated = _actuated(root)
    casters_found = _find_casters(robot, actuated)
    joints = _choose_wheels(path, robot, wheels, casters_found)
    plat = _platform(path, robot, joints, platform)
    group = _rigid_group(robot, plat)
    for j in joints:
        if j.parent not in group:
            raise UrdfError(
                f"{path}: wheel joint {j.name!r} hangs from {j.parent!r}, which is not rigidly "
                f"attached to the platform {plat!r}"
            )
    skipped = _check_moving(path, robot, group, joints, casters_found)
    if robot.link_map[plat].inertial is None:
        raise UrdfError(
            f"{path}: platform link {plat!r} has no <inertial>: --platform LINK names the link "
            "that carries the body's mass"
        )
    m_c, c_c, I_plat = _inertial(path, robot, plat, np.eye(4))
    a, b = (_wheel(path, robot, j, group, wheel_radius, allow_tilt) for j in joints)
    left, right = (a, b) if a.origin[1] >= b.origin[1] else (b, a)
    if wheels is not None and left is not a:
        raise UrdfError(
            f"--wheels {a.joint},{b.joint}: {a.joint} lies right of {b.joint} "
            f"(y = {a.origin[1]:.6g} vs {b.origin[1]:.6g} m): give the left wheel's joint first"
        )
    yl, yr = left.origin[1] - c_c[1], right.origin[1] - c_c[1]
    xl, xr = left.origin[0] - c_c[0], right.origin[0] - c_c[0]
    if abs(xl - xr) > LENGTH_TOL or abs(yl + yr) > LENGTH_TOL or not yl > 0 > yr:
        raise UrdfError(
            f"{path}: wheels not symmetric about the heading axis through C_c: "
            f"{left.joint} at (ahead {xl:.6g}, left {yl:.6g}) m, {right.joint} at "
            f"(ahead {xr:.6g}, left {yr:.6g}) m"
        )
    _merged_offsets(path, left, right)
    for what, key in (("mass", "mass"), ("radius", "radius"), ("I_m", "I_m"), ("I_w", "I_w")):
        _same(path, what, getattr(left, key), getattr(right, key), left, right)
    d = (xl + xr) / 2  # signed: < 0 when the axle lies behind C_c (Kobuki, d = -0.01 m)
    if abs(d) < LENGTH_TOL:
        d = 0.0
    I_c = float(I_plat[2, 2])
    if not I_c > 0:
        raise UrdfError(
            f"{path}: platform {plat!r}: inertia about the vertical = {I_c}: must be > 0"
        )
    values = {
        "platform.mass": m_c,
        "platform.inertia": I_c,
        "platform.axle_ahead": d,
        "wheels.radius": left.radius,
        "wheels.half_track": (yl - yr) / 2,
        "wheels.mass": left.mass,
        "wheels.inertia_diameter": left.I_m,
        "wheels.inertia_spin": left.I_w,
    }
    payloads, casters, rows = [], [], []
    passive = casters_found
    for link in (ln.name for ln in robot.links):
        if link == plat or link not in group:
            continue
        inertial = robot.link_map[link].inertial
        if inertial is None:
            skipped.append(f"{link} (no <inertial>)")
            continue
        if _mass(robot, link) == 0:
            skipped.append(f"{link} (mass 0)")
            continue
        m, centre, I = _inertial(path, robot, link, group[link])
        payloads.append(link)
        if "caster" in link.lower():
            casters.append(link)
        rows.append((link, m, float(I[2, 2]), centre[0] - c_c[0], centre[1] - c_c[1]))
    for caster in passive:
        swivel = robot.joint_map[caster.swivel]
        at_swivel = group[swivel.parent] @ transform(swivel.origin)
        caster.at = (float(at_swivel[0, 3] - c_c[0]), float(at_swivel[1, 3] - c_c[1]))
        pose = {caster.links[0]: at_swivel}  # every joint below the swivel at angle 0
        for link in caster.links[1:]:
            name, parent = robot.parent_map[link]
            pose[link] = pose[parent] @ transform(robot.joint_map[name].origin)
        hub = robot.joint_map[caster.wheel]
        axle = (pose[hub.parent] @ transform(hub.origin))[:3, 3]
        caster.trail = float(np.hypot(*(axle[:2] - at_swivel[:2, 3])))
        for link in caster.links:
            if _mass(robot, link) == 0:
                skipped.append(f"{link} (no mass, on caster {caster.swivel})")
                continue
            m, centre, I = _inertial(path, robot, link, pose[link])
            caster.mass += m
            payloads.append(link)
            rows.append((link, m, float(I[2, 2]), centre[0] - c_c[0], centre[1] - c_c[1]))
    r, L = left.radius, values["wheels.half_track"]
    terms = (left.left_out, right.left_out)
    bound = mbar_bound(terms, r, L)
    left_out = {
        "spin-yaw product of inertia": max(t.spin_yaw for t in terms),
        "change of a wheel's yaw inertia with its angle": max(t.yaw_change for t in terms),
    }
    report = Report(
        source=str(path),
        robot=_name(robot.name, path),
        platform=plat,
        left=left.joint,
        right=right.joint,
        radius_from=left.radius_from,
        values=values,
        c_c=tuple(float(v) for v in c_c),
        axis_sign={w.joint: math.copysign(1.0, float(w.axis[1])) for w in (left, right)},
        tilt_deg={w.joint: w.tilt_deg for w in (left, right)},
        left_out=left_out,
        mbar_bound=tuple(tuple(float(x) for x in row) for row in bound),
        wheel_terms=terms,
        payloads=payloads,
        casters=casters,
        skipped=skipped,
        passive_casters=passive,
        merged={w.joint: w.merged for w in (left, right) if w.merged},
        limits=_limits(path, robot, left, right),
        combined=combine(PlanarBody(m, x, y, i) for _, m, i, x, y in rows)
        if len(rows) > 1
        else None,
    )
    report.options = [
        opt
        for opt, given in (
            (f"--platform {platform}", platform is not None),
            (f"--wheels {left.joint},{right.joint}", wheels is not None),
            (f"--wheel-radius {wheel_radius}", wheel_radius is not None),
            ("--allow-tilt", allow_tilt),
        )
        if given
    ]
    report.warnings = warnings
    report.header = _header(report, left, right, rows)
    return _toml(report, rows), report


def _header(rep: Report, left: _Wheel, right: _Wheel, rows) -> list[str]:
    cx, cy, cz = rep.c_c
    lines = [
        f"Imported from {Path(rep.source).name} by derive/model/urdf.py (wmr-sym robot import).",
        f"platform: link {rep.platform}; C_c = its inertial origin ({cx:.6g}, {cy:.6g}, "
        f"{cz:.6g}) m in its frame (x the heading, z the vertical); inertia = the zz entry "
        "of its tensor rotated into that frame.",
        f"wheels: left {left.joint} -> {left.link}, right {right.joint} -> {right.link} "
        f"(joint rpy as written); radius from {left.radius_from}; inertia_spin = the tensor "
        "about the joint axis, inertia_diameter = about the vertical at wheel angle 0.",
    ]
    for w in (left, right):
        side = "+y" if w.axis[1] > 0 else "-y (its joint turns backwards when the robot drives)"
        lines.append(f"  {w.joint}: axis {side}, tilted {w.tilt_deg:.3f} deg from the lateral.")
    key = max(rep.left_out, key=rep.left_out.get)
    if rep.left_out[key] > 0:
        lines.append(
            f"left out (the schema's wheel is a lateral disc with no products of inertia): the "
            f"largest term is the {key}, up to {rep.left_out[key]:.3g} kg m^2; all terms change "
            f"Mbar by at most {rep.mbar_bound[0][1]:.3g} kg m (v-omega) and "
            f"{rep.mbar_bound[1][1]:.3g} kg m^2 (omega-omega)."
        )
    else:
        lines.append("left out: nothing (lateral wheel axes, wheel tensors symmetric about them).")
    for joint, links in rep.merged.items():
        lines.append(
            f"merged into the wheel of {joint}: {', '.join(links)} (fixed to it): mass, centre "
            "and tensor combined as one body, as Pinocchio merges a fixed joint; "
            "inertia_diameter is the effective one, its yaw inertia about its centre + "
            "m (a^2 + b^2 - L^2) for its centre at (a, +-b) from C_0."
        )
    in_casters = {n for c in rep.passive_casters for n in c.links}
    for link, *_ in rows:
        if link not in in_casters:
            lines.append(f"payload: {link} (rigidly attached through fixed joints).")
    for link in rep.casters:
        lines.append(f"caster: {link} is a payload; its rolling resistance is left out.")
    for c in rep.passive_casters:
        lines.append(
            f"passive caster: swivel {c.swivel} at (ahead {c.at[0]:.6g}, left {c.at[1]:.6g}) m "
            f"from C_c with wheel {c.wheel} (no transmission), {c.mass:.6g} kg: a passive "
            f"support, not a driven wheel. Its links are payloads at joint angles 0 (trail "
            f"{c.trail:.6g} m behind the swivel); left out: its rolling resistance, its spin "
            "and swivel dynamics, and the move of its mass as it swivels (its centre of mass "
            f"stays within {c.trail:.6g} m of the swivel axis: the payloads' first moment "
            f"changes by at most {2 * c.mass * c.trail:.3g} kg m)."
        )
    if rep.combined is not None:
        b = rep.combined
        lines.append(
            f"payloads combined: the {len(rows)} payloads are fixed to the platform, so derive "
            f"combines them into one rigid body: {b.mass:.6g} kg at (ahead {b.ahead:.6g}, "
            f"left {b.left:.6g}) m, inertia {b.inertia:.6g} kg m^2 about its centre."
        )
    if rep.limits:
        shown = ", ".join(f"{k} {v:g}" for k, v in rep.limits.items())
        lines.append(f"limits: from the wheel joints' <limit effort velocity>: {shown}.")
    if rep.skipped:
        lines.append(f"skipped (no inertia): {', '.join(rep.skipped)}.")
    lines.append(f"options: {' '.join(rep.options) if rep.options else 'none'}.")
    if rep.warnings:
        lines.append(f"parser warnings: {'; '.join(rep.warnings)}.")
    return lines


def _toml(rep: Report, rows) -> str:
    v = rep.values
    out = []
    for line in rep.header:
        out += textwrap.wrap(line, 96, initial_indent="# ", subsequent_indent="#     ")
    out += [
        f"name = {json.dumps(rep.robot)}",
        f"description = {json.dumps(f'imported from {Path(rep.source).name} (URDF)')}",
        "",
        "[platform]",
        f"mass = {_fmt(v['platform.mass'])}",
        f"inertia = {_fmt(v['platform.inertia'])}",
        f"axle_ahead = {_fmt(v['platform.axle_ahead'])}",
        "",
        "[wheels]",
        f"radius = {_fmt(v['wheels.radius'])}",
        f"half_track = {_fmt(v['wheels.half_track'])}",
        f"mass = {_fmt(v['wheels.mass'])}",
        f"inertia_diameter = {_fmt(v['wheels.inertia_diameter'])}",
        f"inertia_spin = {_fmt(v['wheels.inertia_spin'])}",
    ]
    if rep.limits:
        out += ["", "[limits]  # from the wheel joints' <limit effort velocity>"]
        units = {"torque": "N m per wheel", "wheel_speed": "rad/s"}
        out += [f"{k} = {_fmt(v)}  # {units[k]}" for k, v in rep.limits.items()]
    for link, m, inertia, ahead, left in rows:
        out += [
            "",
            f"[[payload]]  # {link}",
            f"mass = {_fmt(m)}",
            f"inertia = {_fmt(inertia)}",
            f"ahead = {_fmt(ahead)}",
            f"left = {_fmt(left)}",
        ]
    return "\n".join(out) + "\n"


#: public names for derive.wheels.urdf (the wheel-list importer reads URDFs the same way)
read_urdf = _read
actuated_joints = _actuated
