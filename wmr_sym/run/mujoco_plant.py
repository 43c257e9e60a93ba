"""A physics-engine plant: the project's controller driving MuJoCo's contact dynamics of the
robot's own URDF (issue 35), to measure what the ideal no-slip model (1)-(10) leaves out.

The MJCF is built from the URDF by MuJoCo's own compiler (``mujoco.MjSpec.from_file``;
fixed joints fused, as MuJoCo does for URDF), then edited programmatically:

* a free joint on the root link and a floor plane (z = 0) with friction ``sim.mu``;
* each driven wheel gets a narrow collision cylinder (:data:`TYRE_HALF_WIDTH`) of the
  imported radius r about its joint axis
  (the URDF's own wheel geometry is kept for show, without contacts: the Pioneer-like
  test file's right wheel has only a ``<visual>``); wheel-floor friction ``sim.mu``
  (sliding; torsional 0.005 and rolling 1e-4 m, MuJoCo's defaults);
* the lowest caster link (of the importer's list) becomes a frictionless support: a sphere
  of the height of the link's centre above the floor, ``condim = 1`` with priority over
  the floor;
* the wheels' and casters' own URDF shapes collide with nothing; the body's collision
  shapes stay (a robot that tips touches the floor with them);
* one torque motor per wheel joint (gear +-1 by the joint axis's sign, so a positive
  command drives forward, as the model's tau = [tau_R, tau_L]).

The step is 1 ms (``implicitfast``, elliptic friction cones). The controller is the
scenario's generated law (``ClosedLoop.outputs``'s ``tau_cmd`` at the state read off
MuJoCo: C_c's pose and body velocity [v, omega]), saturated at ``sim.tau_max`` and held
(zero-order hold) over its period (:func:`control_period`: ``sim.sampling`` for a digital
law, else the output step ``sim.dt``, the scenario's rate); the reference is the ideal run's; the series
are recorded on the output grid ``sim.dt``. Under ``sim.wheel_speed_max`` the motors follow the ideal
plant's envelope (:func:`wmr_sym.loop.closed_loop.motor_envelope`, their torque-speed line
clipped at tau_max) at the wheel speeds MuJoCo reads, re-evaluated at every 1 ms step.

A robot without a URDF (a robot file, a built-in, a derived folder) is built of primitive
shapes from its parameters (:func:`robot_mjcf`); the rest is the same.

The result is a :class:`~wmr_sym.run.results.SimResult` on the same grid whose
``settings['mujoco']`` holds the slip (RMS and max of the lateral velocity of the axle
midpoint, A(q) qdot of the paper's constraint, and of each wheel's longitudinal slip
velocity v_wheel - r w_wheel), whether it is flagged (:data:`SLIP_FLAG`), the gap to the
ideal run, and where MuJoCo gave up (``diverged_at``: its ``Nan, Inf or huge value in
QACC``, or a state beyond ``sim.bound``), in which case the series end there.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_sym.loop.closed_loop import inverse_limit, motor_envelope
from wmr_sym.loop.errors import ScenarioError
from wmr_sym.run.results import SimResult, state_series

TIMESTEP = 1e-3  # s
#: half the width of the tyres' collision cylinders (m): narrow, so a wheel touches the floor
#: about a point as the model's wheel does (a wide tyre's two rim contacts resist turning
#: on the spot with a scrub torque the model has not: 30 % less yaw acceleration at 2 cm)
TYRE_HALF_WIDTH = 0.002
#: a run's slip is flagged when a slip velocity exceeds this (m/s) at some output time
SLIP_FLAG = 0.05
INSTALL = 'plant="mujoco" needs MuJoCo: pip install "wmr-sym[mujoco]" (or pip install mujoco)'

__all__ = [
    "INSTALL",
    "SLIP_FLAG",
    "TIMESTEP",
    "build_model",
    "plot_gap",
    "report_lines",
    "simulate_mujoco",
]


@dataclass(frozen=True)
class RobotMJCF:
    """A robot built from its parameters alone (no URDF): the MJCF text and what
    :func:`build_model` needs of an import report (wheel joints, platform, caster)."""

    name: str
    xml: str
    left: str = "left_wheel"
    right: str = "right_wheel"
    platform: str = "platform"
    casters: tuple[str, ...] = ("caster",)
    axis_sign: dict[str, float] = field(
        default_factory=lambda: {"left_wheel": 1.0, "right_wheel": 1.0}
    )
    c_c: tuple[float, float, float] = (0.0, 0.0, 0.0)
    caster_ahead: float = 0.0  # the caster's contact ahead of C_c (m; < 0: behind)

    def __str__(self) -> str:
        return f"robot {self.name} (MJCF of primitive shapes)"


def support_ahead(params: dict[str, float], caster_behind: float = 0.0) -> float:
    """Where a robot file's MuJoCo model gets its frictionless support (a caster), ahead of
    C_c (m): ``sim.caster_behind`` behind C_c when the scenario gives it; else half a track
    L beyond the axle on the side of the centre of mass (behind the axle when the centre of
    mass x_G lies behind it or on it, ahead otherwise), at least twice |x_G - d| beyond it,
    so the robot stands on the wheels and the support (loads:
    :func:`wmr_sym.run.traction.normal_loads`)."""
    if caster_behind > 0:
        return -float(caster_behind)
    from wmr_sym.run.traction import normal_loads

    d, L = float(params["d"]), float(params["L"])
    x_G = float(normal_loads(params)["x_G"])
    reach = max(L, 2 * abs(x_G - d))
    return d - reach if x_G <= d else d + reach


def robot_mjcf(name: str, params: dict[str, float], caster_behind: float = 0.0) -> RobotMJCF:
    """The MJCF of a robot given by its parameters (a robot file: the model's p), of
    primitive shapes. A robot file gives no heights, and the model (1)-(10) is planar (no
    load transfer): the platform's mass m_c is at C_c on the floor (the body's origin, at
    height 0, so the ground's forces give it no pitching or rolling moment: a centre of mass
    at any height would tip a one-caster robot forward when it brakes at more than
    g (d - x_G) / h), with yaw inertia I_c (a flat plate: roll and pitch I_c / 2 each); each
    wheel a body of mass m_w at (d, +-L, r) on a hinge about the lateral axis, inertia I_m
    about its diameters and I_w about the axle (1e-3 I_m when the model leaves the spin out:
    MuJoCo needs a positive one); the combined payload m_p1 (inertia I_p1) at
    (x_p1, y_p1, 0); a massless caster at :func:`support_ahead`, which :func:`build_model`
    makes a frictionless sphere of radius r / 2. The tyres, floor and motors are
    :func:`build_model`'s, as for a URDF."""
    p = {k: float(v) for k, v in params.items()}
    m_c, m_w, L, r, d, I_c, I_m = (p[k] for k in ("m_c", "m_w", "L", "r", "d", "I_c", "I_m"))
    I_w = p.get("I_w", 0.0) or 1e-3 * I_m
    x_k = support_ahead(p, caster_behind)

    def num(*values: float) -> str:
        return " ".join(f"{v:.17g}" for v in values)

    wheels = "".join(
        f"""
      <body name="{side}_wheel" pos="{num(d, sign * L, r)}">
        <joint name="{side}_wheel" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{num(m_w)}" diaginertia="{num(I_m, I_w, I_m)}"/>
        <geom type="cylinder" size="{num(r, 0.2 * r)}" quat="0.70710678118654757 -0.70710678118654757 0 0" contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      </body>"""
        for side, sign in (("right", -1.0), ("left", 1.0))
    )
    payload = ""
    if "m_p1" in p:
        I_p = max(p.get("I_p1", 0.0), 1e-9)
        payload = f"""
      <body name="payload" pos="{num(p.get("x_p1", 0.0), p.get("y_p1", 0.0), 0.0)}">
        <inertial pos="0 0 0" mass="{num(p["m_p1"])}" diaginertia="{num(I_p / 2, I_p / 2, I_p)}"/>
      </body>"""
    xml = f"""<mujoco model="{name}">
  <compiler angle="radian"/>
  <worldbody>
    <body name="platform">
      <inertial pos="0 0 0" mass="{num(m_c)}" diaginertia="{num(I_c / 2, I_c / 2, I_c)}"/>
      <geom type="box" pos="{num(0, 0, r)}" size="{num(L * 0.8, L * 0.8, r * 0.25)}" contype="0" conaffinity="0" rgba="0.5 0.6 0.8 1"/>{wheels}{payload}
      <body name="caster" pos="{num(x_k, 0, r / 2)}">
        <inertial pos="0 0 0" mass="1e-12" diaginertia="1e-15 1e-15 1e-15"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
    return RobotMJCF(name, xml, caster_ahead=x_k)


def control_period(sc: Any) -> int:
    """The controller's period in MuJoCo steps: a digital law's ``sim.sampling``, else the
    scenario's output step ``sim.dt`` (10 ms in ``paper``). A fast loop needs a short one:
    the paper's K_2 / Mbar_22 = 1200 1/s (which --robot keeps on every robot) held over
    h = 10 ms chatters between the torque limits (K_2 h / Mbar_22 = 12 > 2); ``--set
    dt=0.001`` (or ``sampling=0.001``, the ideal run digital too) samples it at 1 kHz."""
    h = float(sc.sim.get("sampling", 0.0)) or float(sc.sim["dt"])
    return max(1, round(h / TIMESTEP))


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ScenarioError(INSTALL) from None
    return mujoco


def _quat_z_to(axis: np.ndarray) -> list[float]:
    """The unit quaternion (w, x, y, z) turning +z onto ``axis``."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, a))
    if c < -1 + 1e-12:
        return [0.0, 1.0, 0.0, 0.0]
    v = np.cross(z, a)
    q = np.array([1.0 + c, *v])
    return (q / np.linalg.norm(q)).tolist()


def build_model(urdf: str | Path, report: Any, mu: float, radius: float):
    """(MjModel, names) of the URDF prepared as the module docstring says; ``report`` is
    the importer's (:func:`derive.model.urdf.import_urdf`): wheel joints, platform, casters."""
    mujoco = _mujoco()
    spec = _load_spec(urdf)
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    bodies = {b.name: b for b in spec.bodies}
    roots = [b for b in spec.worldbody.bodies]
    if len(roots) != 1:
        raise ScenarioError(f"{urdf}: expected one root link, MuJoCo found {len(roots)}")
    root = roots[0]
    root.add_freejoint(name="wmr_free")
    joints = {j.name: j for j in spec.joints}
    own = {joints[report.left].parent.name, joints[report.right].parent.name, *report.casters}
    for b in spec.bodies:  # the wheels' and casters' own shapes: replaced below
        if b.name in own:
            for g in b.geoms:
                g.contype, g.conaffinity = 0, 0
    wheel_bodies, notes = [], []
    for side, jname in (("right", report.right), ("left", report.left)):
        j = joints[jname]
        body = j.parent
        wheel_bodies.append(body.name)
        if not list(body.geoms):  # MuJoCo reads <collision> only: a <visual> is not there
            notes.append(
                f"{body.name} has no <collision> shape: given a cylinder of the wheel radius "
                f"{radius:g} m"
            )
        width = TYRE_HALF_WIDTH
        body.add_geom(
            name=f"wmr_{side}_tyre",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[radius, width, 0.0],
            pos=list(j.pos),
            quat=_quat_z_to(np.asarray(j.axis)),
            friction=[mu, 0.005, 1e-4],
            contype=1,
            conaffinity=1,
            condim=3,
        )
        spec.add_actuator(
            name=f"wmr_{side}_motor",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=jname,
            gear=[float(report.axis_sign[jname]), 0, 0, 0, 0, 0],
        )
    spec.worldbody.add_geom(
        name="wmr_floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 1],
        friction=[mu, 0.005, 1e-4],
        contype=1,
        conaffinity=1,
    )
    # caster links: their centre heights in the rest pose (root at the origin) set the spheres
    casters = [c for c in report.casters if c in bodies]
    heights = {b: _spec_height(spec, b) for b in [*wheel_bodies, *casters]}
    lift = radius - min(heights[w] for w in wheel_bodies)  # wheels' centres at height r
    # one support: the lowest caster link (its wheel), a sphere down to the floor
    casters = sorted(casters, key=lambda c: heights[c])[:1]
    for c in casters:
        h = heights[c] + lift
        if h > 1e-4:
            bodies[c].add_geom(
                name=f"wmr_{c}_support",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[h, 0, 0],
                friction=[0, 0, 0],
                condim=1,
                priority=1,
                contype=1,
                conaffinity=1,
            )
    try:
        model = spec.compile()
    except Exception as exc:
        raise ScenarioError(
            f"{urdf}: MuJoCo cannot compile it: {str(exc).splitlines()[0]}"
        ) from None
    names = {"root": root.name, "wheels": wheel_bodies, "casters": casters, "lift": lift}
    names["notes"] = notes
    return model, names


def _load_spec(source: str | Path | RobotMJCF):
    """MuJoCo's spec of a URDF file (its own compiler) or of a :class:`RobotMJCF`."""
    mujoco = _mujoco()
    try:
        if isinstance(source, RobotMJCF):
            return mujoco.MjSpec.from_string(source.xml)
        return mujoco.MjSpec.from_file(str(source))
    except Exception as exc:  # MuJoCo's compiler: one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ScenarioError(f"{source}: MuJoCo cannot read it: {first}") from None


def _spec_height(spec, name: str) -> float:
    """Height of body ``name``'s origin in its root's frame, composed along the spec tree."""
    chain = []
    body = next(b for b in spec.bodies if b.name == name)
    while body is not None and body.name != "world":
        chain.append(body)
        parent = body.parent
        body = parent if parent is not None and parent.name != "world" else None
    T = np.eye(4)
    for b in reversed(chain[:-1]):  # below the root
        T = T @ _frame(b.pos, b.quat)
    return float(T[2, 3])


def _rot(quat) -> np.ndarray:
    w, x, y, z = (float(v) for v in quat)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _frame(pos, quat) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rot(quat), np.asarray(pos, dtype=float)
    return T


def _platform_offset(urdf: str | Path, report: Any) -> tuple[np.ndarray, np.ndarray]:
    """(C_c in the root link's frame, the platform frame's rotation in it): the URDF chain
    from the root to the platform, and C_c in the platform frame (``report.c_c``)."""
    spec = _load_spec(urdf)
    body = next(b for b in spec.bodies if b.name == report.platform)
    chain = []
    while body is not None and body.name != "world":
        chain.append(body)
        body = body.parent if body.parent is not None and body.parent.name != "world" else None
    T = np.eye(4)
    for b in reversed(chain[:-1]):
        T = T @ _frame(b.pos, b.quat)
    return (T @ np.array([*report.c_c, 1.0]))[:3], T[:3, :3]


def simulate_mujoco(sc: Any, ideal: SimResult, urdf: str | Path, report: Any) -> SimResult:
    """The scenario ``sc`` (its robot imported from ``urdf``, import ``report``) on MuJoCo's
    plant; ``ideal`` is the same scenario on the ideal model (its reference and its gap)."""
    mujoco = _mujoco()
    from wmr_sym.loop.closed_loop import scenario_loop

    t_begin = time.perf_counter()
    p = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    r, L, d = float(p["r"]), float(p["L"]), float(p["d"])
    mu = float(sc.sim["mu"])
    model, names = build_model(urdf, report, mu, r)
    c_root, R_plat = _platform_offset(urdf, report)
    data = mujoco.MjData(model)
    loop, ref = scenario_loop(sc)
    _, P = loop.pack(sc, ref)
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", 8)
    law = ca.Function("law", [tt, xx], [loop.outputs(t=tt, x=xx, p=P)["tau_cmd"]])
    grid = ideal.t
    q_r = np.asarray(ideal.q_r)
    tau_max = float(sc.sim["tau_max"]) or math.inf
    bound = float(sc.sim["bound"])

    # start: C_c at (x0, y0) with heading phi0, the wheels' centres at height r
    x0, y0, phi0 = sc.q0
    v0, w0 = sc.V0
    Rz = _rot([math.cos(phi0 / 2), 0, 0, math.sin(phi0 / 2)])
    R0 = Rz @ R_plat.T  # root orientation: the platform frame's heading along phi0
    from_root = R0 @ c_root
    data.qpos[0:3] = [x0 - from_root[0], y0 - from_root[1], names["lift"]]
    q0 = np.zeros(4)
    mujoco.mju_mat2Quat(q0, R0.ravel())
    data.qpos[3:7] = q0
    heading, lateral = Rz[:, 0], Rz[:, 1]
    v_cc = v0 * heading - d * w0 * lateral
    w_vec = np.array([0.0, 0.0, w0])
    data.qvel[0:3] = v_cc - np.cross(w_vec, from_root)
    data.qvel[3:6] = R0.T @ w_vec
    dofs, signs = [], []
    for jname in (report.right, report.left):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
        dofs.append(int(model.jnt_dofadr[jid]))
        signs.append(float(report.axis_sign[jname]))
    for k, (dof, s) in enumerate(zip(dofs, signs, strict=True)):
        data.qvel[dof] = s * (v0 + (L if k == 0 else -L) * w0) / r
    mujoco.mj_forward(model, data)

    n = grid.size
    X = np.full((n, 8), np.nan)
    U, Ucmd = np.zeros((n, 2)), np.zeros((n, 2))
    lat, lon = np.zeros(n), np.zeros((n, 2))
    ctx = {
        "c_root": c_root, "R_plat": R_plat, "q_r": q_r, "dofs": dofs, "signs": signs,
        "r": r, "L": L, "d": d, "tau_max": tau_max, "bound": bound, "phi0": phi0,
        "wheel_speed_inv": inverse_limit(sc.sim["wheel_speed_max"]),
        "period": control_period(sc),
    }  # fmt: skip
    t_setup = time.perf_counter()
    said: list[str] = []  # MuJoCo's own warnings, kept out of the terminal
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: said.append(" ".join(str(text).split())))
    try:
        diverged_at, last = _steps(mujoco, model, data, grid, law, X, U, Ucmd, lat, lon, ctx)
    finally:
        mujoco.set_mju_user_warning(previous)
    t_done = time.perf_counter()
    m = max(last + 1, 1)
    grid_m, X_m = grid[:m], np.ascontiguousarray(X[:m])
    U_m, Ucmd_m = U[:m].copy(), Ucmd[:m].copy()
    slip = _slip(lat[:m], lon[:m])
    gap = _gap(ideal, X_m)
    settings = dict(ideal.settings)
    settings["plant_model"] = "mujoco"
    settings["mujoco"] = {
        "version": mujoco.__version__,
        "urdf": None if isinstance(urdf, RobotMJCF) else str(urdf),
        "model": "primitive shapes" if isinstance(urdf, RobotMJCF) else "urdf",
        "timestep": TIMESTEP,
        "mu": mu,
        "casters": names["casters"],
        "notes": names["notes"],
        "slip": slip,
        "slip_flag_m_s": SLIP_FLAG,
        "flagged": bool(diverged_at is not None or slip["max"] > SLIP_FLAG),
        "diverged_at": diverged_at,
        "mujoco_warnings": said[:3],
        "gap": gap,
    }
    if diverged_at is not None:
        settings["t_final"] = float(grid_m[-1])
        settings["n_points"] = int(m)

    def fill() -> dict[str, np.ndarray]:
        F = loop.outputs.map(m)
        outs = F(grid_m[None, :], X_m.T, P)
        series = {}
        for name, val in zip(loop.outputs.name_out(), outs, strict=True):
            arr = np.asarray(val).T
            series[name] = arr.ravel() if arr.shape[1] == 1 else np.ascontiguousarray(arr)
        series["tau"], series["tau_cmd"] = U_m, Ucmd_m
        series["constraint"] = lat[:m].copy()  # measured A(q) qdot, not the model's zero
        series.update(state_series(X_m))
        return series

    timing = {"prepare_s": t_setup - t_begin, "integrate_s": t_done - t_setup, "result_s": 0.0}
    res = SimResult.lazy(grid_m, fill, settings, timing, X_m[-1])
    # what plot_gap draws: the ideal run beside it, and the slip series
    res.__dict__["ideal"] = ideal
    res.__dict__["slip_series"] = {"lateral": lat[:m].copy(), "longitudinal": lon[:m].copy()}
    return res


def plot_gap(res: SimResult, path: str | Path | None = None):
    """The MuJoCo run beside the ideal one (a matplotlib ``Figure``, written as PNG to
    ``path`` if given): the paths and the reference, the position error |(x~, y~)|, the
    torques, and the slip velocities (the axle's sideways velocity and each wheel's
    longitudinal slip)."""
    from matplotlib.figure import Figure

    from wmr_sym.model.checks import atomic_output

    ideal, slip = res.__dict__.get("ideal"), res.__dict__.get("slip_series")
    if ideal is None or slip is None:
        raise ScenarioError("plot_gap: needs the result of simulate(..., plant='mujoco')")
    fig = Figure(figsize=(11, 8), layout="constrained")
    ax = fig.subplots(2, 2)
    q_r = np.asarray(ideal.q_r)
    ax[0, 0].plot(q_r[:, 0], q_r[:, 1], "k:", label="reference")
    ax[0, 0].plot(ideal.state[:, 0], ideal.state[:, 1], label="ideal (no slip)")
    ax[0, 0].plot(res.state[:, 0], res.state[:, 1], "--", label="MuJoCo")
    ax[0, 0].set(xlabel="x (m)", ylabel="y (m)", title="path of C_c", aspect="equal")
    ax[0, 0].legend()
    for r, name in ((ideal, "ideal"), (res, "MuJoCo")):
        ax[0, 1].semilogy(r.t, np.maximum(np.hypot(r.e[:, 0], r.e[:, 1]), 1e-9), label=name)
    ax[0, 1].set(xlabel="t (s)", ylabel="|(x~, y~)| (m)", title="position error")
    ax[0, 1].legend()
    for r, name, style in ((ideal, "ideal", "-"), (res, "MuJoCo", "--")):
        ax[1, 0].plot(r.t, r.tau[:, 0], style, label=f"tau_R {name}")
        ax[1, 0].plot(r.t, r.tau[:, 1], style, label=f"tau_L {name}")
    ax[1, 0].set(xlabel="t (s)", ylabel="N m", title="wheel torques")
    ax[1, 0].legend(fontsize="small")
    ax[1, 1].plot(res.t, slip["lateral"], label="sideways, A(q) qdot")
    ax[1, 1].plot(res.t, slip["longitudinal"][:, 0], label="longitudinal, right")
    ax[1, 1].plot(res.t, slip["longitudinal"][:, 1], label="longitudinal, left")
    ax[1, 1].set(xlabel="t (s)", ylabel="m/s", title="slip (MuJoCo; the ideal model: 0)")
    ax[1, 1].legend(fontsize="small")
    if path is not None:
        with atomic_output(path, "path") as tmp:
            fig.savefig(tmp, dpi=100)
    return fig


def _read(mujoco, data, ctx: dict[str, Any], phi_prev: float):
    """(state [x, y, phi, v, omega] of C_c, the axle's sideways velocity, each wheel's
    longitudinal slip velocity) read off MuJoCo; phi continued from ``phi_prev``."""
    R = _root_R(mujoco, data)
    Rp = R @ ctx["R_plat"]
    pos = data.qpos[0:3] + R @ ctx["c_root"]
    yaw = math.atan2(Rp[1, 0], Rp[0, 0])
    phi = phi_prev + (yaw - phi_prev + math.pi) % (2 * math.pi) - math.pi
    w_world = R @ data.qvel[3:6]
    v_pt = data.qvel[0:3] + np.cross(w_world, R @ ctx["c_root"])
    h = np.array([math.cos(phi), math.sin(phi), 0.0])
    nvec = np.array([-math.sin(phi), math.cos(phi), 0.0])
    v, w = float(v_pt @ h), float(w_world[2])
    r, L, d = ctx["r"], ctx["L"], ctx["d"]
    lat = float(v_pt @ nvec) + d * w  # the axle midpoint's sideways velocity
    lon = [
        (v + (L if j == 0 else -L) * w) - r * s * data.qvel[dof]
        for j, (dof, s) in enumerate(zip(ctx["dofs"], ctx["signs"], strict=True))
    ]
    return np.array([pos[0], pos[1], phi, v, w]), lat, lon


def _steps(mujoco, model, data, grid, law, X, U, Ucmd, lat, lon, ctx):
    """Step MuJoCo over the grid, the law sampled every control period ``ctx['period']``
    steps of :data:`TIMESTEP` and held (the reference between output times: linear in the
    ideal run's samples, off a circle by v_r^2 dt^2 / (8 R), 4e-6 m on the paper's); fills
    the arrays at the output times in place; (diverged_at or None, index of the last good
    sample)."""
    q_r, bound, per = ctx["q_r"], ctx["bound"], ctx["period"]
    phi_prev = ctx["phi0"]
    bad = mujoco.mjtWarning.mjWARN_BADQACC
    n, j = grid.size, 0  # j: MuJoCo steps taken
    cmd = np.zeros(2)
    for k in range(n):
        state, lat[k], lon[k] = _read(mujoco, data, ctx, phi_prev)
        phi_prev = float(state[2])
        X[k] = [*state, *q_r[k]]
        state_ok = np.isfinite(X[k, :5]).all() and np.abs(X[k, :5]).max() <= bound
        if not state_ok or data.warning[bad].number > 0:
            return float(grid[k]), k - 1
        if j % per == 0:
            cmd = np.asarray(law(grid[k], X[k])).ravel()
        Ucmd[k] = cmd
        U[k] = _applied(cmd, data, ctx)
        if k == n - 1:
            break
        steps = max(1, round((grid[k + 1] - grid[k]) / TIMESTEP))
        if not ctx["wheel_speed_inv"] and per % steps == 0:  # one held torque: one call
            data.ctrl[:] = U[k]
            mujoco.mj_step(model, data, nstep=steps)
            j += steps
            continue
        for i in range(steps):
            if i and (j + i) % per == 0:  # a control instant between output times
                state, _, _ = _read(mujoco, data, ctx, phi_prev)
                f = i / steps
                ref = (1 - f) * q_r[k] + f * q_r[k + 1]
                cmd = np.asarray(law(grid[k] + i * TIMESTEP, [*state, *ref])).ravel()
            data.ctrl[:] = _applied(cmd, data, ctx)
            mujoco.mj_step(model, data)
        j += steps
    return None, n - 1


def _applied(cmd: np.ndarray, data, ctx: dict[str, Any]) -> np.ndarray:
    """The torque the motors apply for the command ``cmd`` at MuJoCo's current wheel speeds:
    the ideal plant's rule, :func:`wmr_sym.loop.closed_loop.motor_envelope` (the command
    clipped at tau_max, and under sim.wheel_speed_max to the motors' torque-speed line)."""
    if not ctx["wheel_speed_inv"]:
        return np.clip(cmd, -ctx["tau_max"], ctx["tau_max"])
    W = np.array([s * data.qvel[dof] for dof, s in zip(ctx["dofs"], ctx["signs"], strict=True)])
    lo, hi = motor_envelope(W, ctx["tau_max"], ctx["wheel_speed_inv"])
    lo, hi = np.asarray(lo, dtype=float).ravel(), np.asarray(hi, dtype=float).ravel()
    return np.minimum(np.maximum(cmd, lo), hi)


def _root_R(mujoco, data) -> np.ndarray:
    """The root link's rotation matrix (world from root) of the free joint's quaternion."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, data.qpos[3:7])
    return R.reshape(3, 3)


def _slip(lat: np.ndarray, lon: np.ndarray) -> dict[str, Any]:
    """RMS and max |.| of the lateral velocity and of each wheel's longitudinal slip (m/s)."""
    rms = lambda a: float(np.sqrt(np.mean(np.square(a), axis=0))) if a.size else 0.0  # noqa: E731
    out = {
        "lateral_rms": rms(lat),
        "lateral_max": float(np.max(np.abs(lat))) if lat.size else 0.0,
        "longitudinal_rms": [rms(lon[:, 0]), rms(lon[:, 1])],
        "longitudinal_max": np.max(np.abs(lon), axis=0).tolist() if lon.size else [0.0, 0.0],
    }
    out["max"] = max(out["lateral_max"], *out["longitudinal_max"])
    return out


def _gap(ideal: SimResult, X: np.ndarray) -> dict[str, Any]:
    """The MuJoCo run against the ideal one on the common grid: the position gap (m; RMS,
    max, final), the final heading gap (rad), and each run's RMS position error over the
    second half of the run."""
    m = X.shape[0]
    Xi = np.asarray(ideal.state)[:m]
    dp = np.hypot(X[:, 0] - Xi[:, 0], X[:, 1] - Xi[:, 1])
    half = slice(m // 2, m)
    e_i = np.asarray(ideal.e)[:m]
    q_r = X[:, 5:8]
    e_pos = np.hypot(X[:, 0] - q_r[:, 0], X[:, 1] - q_r[:, 1])  # C_c against the reference
    return {
        "position_rms_m": float(np.sqrt(np.mean(dp**2))),
        "position_max_m": float(dp.max()),
        "position_final_m": float(dp[-1]),
        # wrapped to (-pi, pi]: a robot that slipped through an extra turn ends in the same pose
        "heading_final_rad": float(math.remainder(X[-1, 2] - Xi[-1, 2], 2 * math.pi)),
        "error_rms_second_half_m": {
            "mujoco": float(np.sqrt(np.mean(e_pos[half] ** 2))),
            "ideal": float(np.sqrt(np.mean(np.sum(e_i[half, :2] ** 2, axis=1)))),
        },
    }


def report_lines(mj: dict[str, Any]) -> list[str]:
    """The CLI's lines of a MuJoCo run: its slip, whether flagged, and its gap."""
    s, g = mj["slip"], mj["gap"]
    lines = [
        f"  mujoco {mj['version']} (mu {mj['mu']:g}, step {mj['timestep'] * 1e3:g} ms): slip "
        f"lateral rms {s['lateral_rms']:.3g} max {s['lateral_max']:.3g} m/s, longitudinal "
        f"rms {_v(s['longitudinal_rms'])} max {_v(s['longitudinal_max'])} m/s"
        + (f" -- SLIPPING (above {mj['slip_flag_m_s']:g} m/s)" if mj["flagged"] else ""),
        f"  gap to the ideal model: position rms {g['position_rms_m'] * 1e3:.3g} mm, max "
        f"{g['position_max_m'] * 1e3:.3g} mm, final {g['position_final_m'] * 1e3:.3g} mm; "
        f"rms error over the second half {g['error_rms_second_half_m']['mujoco'] * 1e3:.3g} mm "
        f"(ideal {g['error_rms_second_half_m']['ideal'] * 1e3:.3g} mm)",
    ]
    lines += [f"  mujoco: {note}" for note in mj.get("notes", [])]
    if mj["diverged_at"] is not None:
        lines.append(
            f"  mujoco stopped at t = {mj['diverged_at']:.4g} s (unstable: the wheels slip)"
        )
    return lines


def _v(values) -> str:
    return "[" + ", ".join(f"{float(v):.3g}" for v in values) + "]"
