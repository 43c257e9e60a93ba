"""A URDF as a wheel list (``[[wheel]]``): fixed, steered, caster and Swedish wheels.

``python -m derive.wheels.urdf ROBOT.urdf [--swedish-angle 45] [--name NAME]`` prints the
robot file (TOML; the URDF is data, nothing in it is run). At joint angles 0:

- the **platform** is the root link with every link fixed to it; P is their centre of mass,
  its inertia the zz entry of the combined tensor;
- a **wheel** is a continuous or revolute joint whose axis is nearer the horizontal than the
  vertical, with the links fixed below it (mass, spin inertia about the axle, diameter
  inertia about the vertical); its radius is its link's collision (else visual) cylinder;
- a wheel with a movable joint about a vertical axis above it is **steered** when its axle
  passes through that axis, a **caster** otherwise (``d`` the horizontal distance, at least
  1 mm), positioned at the steering axis; the others are **fixed**;
- **driven**: the wheel joints a ``<transmission>`` or ``<ros2_control>`` block names, and the
  steering joints likewise (``steer_driven``). A file with no such block is taken as a car:
  its fixed wheels driven, its steered wheels turned by motors, its casters passive;
- two or more steered wheels with a fixed axle: URDF has no linkage, so the second and later
  follow the first by ``tie = "ackermann"`` (their own steering joints are left out);
- **Swedish wheels**: URDF does not hold a roller angle; ``--swedish-angle G`` makes every
  wheel that is not steered Swedish, rollers at +G where ahead * left > 0 and -G elsewhere
  (the X arrangement of mecanum wheels).

Every problem is one line (:class:`derive.model.urdf.UrdfError`) naming the file and the joint.
The steering knuckle's or caster fork's own mass is left out (reported in the file).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from derive.model.urdf import UrdfError, actuated_joints, composite, read_urdf, tensor, transform

MOVABLE = ("continuous", "revolute")
CASTER_TRAIL_MIN = 1e-3


def _poses(robot) -> dict[str, np.ndarray]:
    """Every link's transform to the root link's frame, at joint angles 0."""
    root = robot.get_root()
    out = {root: np.eye(4)}
    todo = [root]
    while todo:
        link = todo.pop()
        for joint_name, child in robot.child_map.get(link, []):
            out[child] = out[link] @ transform(robot.joint_map[joint_name].origin)
            todo.append(child)
    return out


def _axis(robot, joint, poses) -> np.ndarray:
    a = np.array([float(v) for v in (joint.axis or (1, 0, 0))])
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise UrdfError(f"joint {joint.name!r}: axis {tuple(a)} has zero length")
    return (poses[joint.parent] @ transform(joint.origin))[:3, :3] @ (a / n)


def _fixed_below(robot, link: str) -> list[str]:
    out, todo = [link], [link]
    while todo:
        here = todo.pop()
        for joint_name, child in robot.child_map.get(here, []):
            if robot.joint_map[joint_name].type == "fixed":
                out.append(child)
                todo.append(child)
    return out


def _body(path: Path, robot, links: list[str], poses) -> tuple[float, np.ndarray, np.ndarray]:
    parts = []
    for link in links:
        inertial = robot.link_map[link].inertial
        if inertial is None or inertial.mass is None or inertial.inertia is None:
            continue
        t = poses[link] @ transform(inertial.origin)
        rot = t[:3, :3]
        parts.append((float(inertial.mass), t[:3, 3], rot @ tensor(inertial.inertia) @ rot.T))
    if not parts:
        raise UrdfError(f"{path}: link {links[0]!r}: no <inertial> (mass and inertia) to use")
    return composite(parts)


def _radius(path: Path, robot, link: str) -> float:
    body = robot.link_map[link]
    for items in (body.collisions, body.visuals):
        for item in items:
            geometry = getattr(item, "geometry", None)
            if type(geometry).__name__ == "Cylinder":
                return float(geometry.radius)
    raise UrdfError(f"{path}: wheel link {link!r} has no cylinder in <collision> or <visual>")


def _num(value: float) -> str:
    v = round(float(value), 12)
    return repr(0.0 if v == 0 else v)


def import_wheels(path: str | Path, swedish_angle: float | None = None, name: str | None = None):
    """The wheel-list robot file (TOML text) of a URDF."""
    path = Path(path)
    robot, _warnings, root = read_urdf(path)
    if swedish_angle is not None and not (math.isfinite(swedish_angle) and abs(swedish_angle) < 90):
        raise UrdfError(f"--swedish-angle {swedish_angle}: must be strictly between -90 and 90")
    actuated = actuated_joints(root)
    poses = _poses(robot)
    base = robot.get_root()
    m_c, centre, tens = _body(path, robot, _fixed_below(robot, base), poses)
    wheels = []
    for joint in robot.joints:
        if joint.type not in MOVABLE:
            continue
        axis = _axis(robot, joint, poses)
        if abs(axis[2]) >= math.sqrt(0.5):
            continue
        pose = poses[joint.parent] @ transform(joint.origin)
        at = pose[:3, 3]
        steer, link = None, joint.parent
        while link in robot.parent_map:
            above_name, link = robot.parent_map[link]
            above = robot.joint_map[above_name]
            if above.type in MOVABLE and abs(_axis(robot, above, poses)[2]) >= math.sqrt(0.5):
                steer = above
                break
        m, c, t = _body(path, robot, _fixed_below(robot, joint.child), poses)
        item = {
            "joint": joint.name,
            "r": _radius(path, robot, joint.child),
            "mass": m,
            "inertia_spin": float(axis @ t @ axis),
            "inertia_diameter": float(t[2, 2]),
            "heading": math.degrees(math.atan2(axis[1], axis[0])) - 90.0,
            "driven": joint.name in actuated,
        }
        if steer is None:
            item.update(kind="fixed", ahead=at[0] - centre[0], left=at[1] - centre[1])
        else:
            pivot = (poses[steer.parent] @ transform(steer.origin))[:3, 3]
            off = (c - pivot)[:2]
            trail = float(np.linalg.norm(off))
            item.update(ahead=pivot[0] - centre[0], left=pivot[1] - centre[1], steer=steer.name)
            item["steer_driven"] = steer.name in actuated
            if trail < CASTER_TRAIL_MIN:
                item["kind"] = "steered"
            else:  # the wheel sits d from the axis along its heading
                item.update(kind="caster", d=trail)
                item["heading"] = math.degrees(math.atan2(off[1], off[0]))
        wheels.append(item)
    if not wheels:
        raise UrdfError(f"{path}: no wheel joint (continuous or revolute, horizontal axis)")
    notes = []
    if not actuated:
        notes.append("no <transmission>: taken as a car (fixed wheels driven, steering motors)")
        for w in wheels:
            w["driven"] = w["kind"] == "fixed"
            w["steer_driven"] = w["kind"] == "steered"
    steered = [w for w in wheels if w["kind"] == "steered"]
    if any(w["kind"] == "fixed" for w in wheels) and len(steered) > 1:
        for w in steered[1:]:
            w["tie"] = "ackermann"
            w.pop("steer_driven", None)
        notes.append(
            f"{', '.join(w['steer'] for w in steered[1:])} follow {steered[0]['steer']} "
            "(tie = ackermann: URDF holds no steering linkage)"
        )
    if swedish_angle is not None:
        if steered or any(w["kind"] == "caster" for w in wheels):
            raise UrdfError(
                f"{path}: --swedish-angle {swedish_angle}: the steered and caster wheels "
                f"({', '.join(w['joint'] for w in wheels if w['kind'] != 'fixed')}) cannot be Swedish"
            )
        for w in wheels:
            w["kind"] = "swedish"
            w["gamma"] = swedish_angle if w["ahead"] * w["left"] > 0 else -swedish_angle
    robot_name = name or "".join(c if c.isalnum() or c in "_-" else "_" for c in robot.name)
    lines = [
        f"# imported from {path.name} by python -m derive.wheels.urdf",
        *[f"# {n}" for n in notes],
        "# the steering knuckles' and caster forks' own masses are left out",
        f'name = "{robot_name}"',
        f'description = "{robot_name} (from {path.name})"',
        "",
        "[platform]",
        f"mass = {_num(m_c)}",
        f"inertia = {_num(tens[2, 2])}",
    ]
    order = ("kind", "ahead", "left", "heading", "d", "gamma", "r", "mass", "inertia_spin")
    order += ("inertia_diameter", "driven", "steer_driven", "tie")
    for w in wheels:
        lines += ["", f"[[wheel]]  # joint {w['joint']}"]
        for key in order:
            if key not in w or (key == "steer_driven" and w["kind"] not in ("steered", "caster")):
                continue
            value = w[key]
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, str):
                text = f'"{value}"'
            else:
                text = _num(value)
            lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive.wheels.urdf", description=__doc__)
    ap.add_argument("urdf")
    ap.add_argument("--swedish-angle", type=float, default=None, metavar="DEG")
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    try:
        sys.stdout.write(import_wheels(args.urdf, args.swedish_angle, args.name))
    except UrdfError as exc:
        print(f"{ap.prog}: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
