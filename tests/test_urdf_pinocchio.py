"""An independent cross-check of an imported URDF: Pinocchio's rigid-body dynamics of the same
file, projected on the rolling constraints, against the derived reduced model (eq. 10).

Pinocchio builds the model from the URDF with a planar floating base and the two wheel joints
(fixed joints merged). Its velocity is nu = [v_x, v_y, omega] of the root link in the root's
frame, then the wheel rates; the admissible motions are nu = S V, V = [v, omega] of the derived
model, with S constant in these coordinates (so Sdot = 0): Mbar = S^T M S and Cbar V =
S^T nle(q, S V) with gravity off. Where the wheel axes are exactly lateral and the wheel
tensors symmetric about them (pioneer.urdf), the two agree to 1e-9; on the Burger-like file
(rpy -1.57, products of inertia) they differ by no more than the bound the importer reports.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import sympy as sp

from derive.algebra import symbols as s
from derive.checker.robot_claims import p1_claim
from derive.model.model import derive_model
from derive.model.urdf import import_urdf

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip install pin, the test extra)")

pytestmark = pytest.mark.slow  # each robot's derivation takes 30-60 s

from test_urdf import BURGER, DATA, KOBUKI, P3DX, PIONEER  # noqa: E402

#: issue 31's robots: xacro's output with its comments, a swivel caster and hubcaps, the axle
#: behind C_c; with pioneer.urdf and burger.urdf, every test URDF the importer accepts
ROS = {"burger_expanded": DATA / "burger_expanded.urdf", "p3dx_caster": P3DX, "kobuki": KOBUKI}

STATES = 40


class Pair:
    """One URDF as Pinocchio sees it and as derived from its imported robot file."""

    def __init__(self, urdf, tmp):
        t0 = time.perf_counter()
        text, self.rep = import_urdf(urdf)
        self.import_s = time.perf_counter() - t0
        path = tmp / f"{urdf.stem}.toml"
        path.write_text(text)
        t0 = time.perf_counter()
        model = derive_model(str(path))
        self.derive_s = time.perf_counter() - t0
        self.model = model
        p = list(model.robot.p)
        self.p = [model.robot.defaults[t.name] for t in p]
        self.Mbar = sp.lambdify([s.phi, p], model.Mbar, "numpy")
        self.CbarV = sp.lambdify([s.phi, s.V, p], model.Cbar * s.V, "numpy")
        full = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
        # a passive caster: locked at joint angles 0, the importer's stated approximation
        locked = [
            full.getJointId(name) for c in self.rep.passive_casters for name in (c.swivel, c.wheel)
        ]
        self.pm = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.pm.gravity = pin.Motion.Zero()
        self.data = self.pm.createData()
        frame = self.pm.frames[self.pm.getFrameId(self.rep.platform)]
        rot = frame.placement.rotation
        assert np.allclose(rot[:, 2], [0, 0, 1]), "a platform frame yawed only"
        self.yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        self.c_c = frame.placement.act(np.array(self.rep.c_c))  # C_c in the root frame
        self.heading = rot[:, 0]
        v = self.rep.values
        self.r, self.L, self.d = (
            v["wheels.radius"],
            v["wheels.half_track"],
            v["platform.axle_ahead"],
        )
        self.S = np.column_stack([self.nu([1.0, 0.0]), self.nu([0.0, 1.0])])

    def nu(self, V) -> np.ndarray:
        """Pinocchio's velocity for the derived model's V = [v, omega] (v: speed of C_0)."""
        v, omega = V
        c0 = self.c_c + self.d * self.heading
        out = np.zeros(self.pm.nv)
        # the root origin's velocity: v h + omega e_z x (origin - C_0), in the root frame
        out[0] = v * self.heading[0] + omega * c0[1]
        out[1] = v * self.heading[1] - omega * c0[0]
        out[2] = omega
        for joint, ground in (
            (self.rep.right, v + self.L * omega),
            (self.rep.left, v - self.L * omega),
        ):
            idx = self.pm.joints[self.pm.getJointId(joint)].idx_v
            out[idx] = self.rep.axis_sign[joint] * ground / self.r
        return out

    def state(self, rng):
        """A random configuration: Pinocchio's q and the derived model's heading phi."""
        q = pin.randomConfiguration(self.pm, -np.ones(self.pm.nq), np.ones(self.pm.nq))
        q[:2] = rng.uniform(-3, 3, 2)
        yaw = rng.uniform(-np.pi, np.pi)
        q[2:4] = np.cos(yaw), np.sin(yaw)
        for joint in (self.rep.left, self.rep.right):
            th = rng.uniform(-np.pi, np.pi)
            iq = self.pm.joints[self.pm.getJointId(joint)].idx_q
            q[iq : iq + 2] = np.cos(th), np.sin(th)
        return q, yaw + self.yaw

    def pinocchio(self, q, V):
        M = pin.crba(self.pm, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(self.pm, self.data, q, self.S @ V)
        return self.S.T @ M @ self.S, self.S.T @ nle

    def residuals(self, seed: int):
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(STATES):
            q, phi = self.state(rng)
            V = rng.uniform(-1.5, 1.5, 2)
            Mp, Cp = self.pinocchio(q, V)
            Md = np.asarray(self.Mbar(phi, self.p), dtype=float)
            Cd = np.asarray(self.CbarV(phi, V, self.p), dtype=float).ravel()
            out.append((V, np.abs(Mp - Md), np.abs(Cp - Cd), Md))
        return out


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("urdf")
    return {urdf.stem: Pair(urdf, tmp) for urdf in (PIONEER, BURGER, *ROS.values())}


def test_S_is_rolling_without_slip(pairs):
    """nu = S V: each wheel's contact point is at rest and C_c moves as the derived model says
    (checked with Pinocchio's own kinematics)."""
    pair = pairs["pioneer"]
    rng = np.random.default_rng(4)
    for _ in range(5):
        q, phi = pair.state(rng)
        V = rng.uniform(-1, 1, 2)
        pin.forwardKinematics(pair.pm, pair.data, q, pair.S @ V)
        pin.updateFramePlacements(pair.pm, pair.data)
        for joint in (pair.rep.left, pair.rep.right):
            fid = pair.pm.getFrameId(pair.pm.frames[pair.pm.getFrameId(joint)].name)
            vel = pin.getFrameVelocity(pair.pm, pair.data, fid, pin.LOCAL_WORLD_ALIGNED)
            contact = vel.linear + np.cross(vel.angular, [0, 0, -pair.r])
            assert np.abs(contact).max() < 1e-12
        root = pair.data.oMi[1]
        cc_world_vel = pin.getVelocity(pair.pm, pair.data, 1, pin.LOCAL_WORLD_ALIGNED)
        lever = root.rotation @ pair.c_c
        v_cc = cc_world_vel.linear + np.cross(cc_world_vel.angular, lever)
        h = np.array([np.cos(phi), np.sin(phi), 0.0])
        n = np.array([-np.sin(phi), np.cos(phi), 0.0])
        assert np.allclose(v_cc, V[0] * h - pair.d * V[1] * n, atol=1e-12)


def test_pioneer_agrees_to_1e_9(pairs):
    """Lateral axes, diagonal tensors: nothing left out, Mbar and Cbar V equal to 1e-9."""
    res = pairs["pioneer"].residuals(1)
    assert max(dM.max() for _, dM, _, _ in res) < 1e-9
    assert max(dC.max() for _, _, dC, _ in res) < 1e-9


def test_burger_within_the_reported_terms(pairs):
    """rpy -1.57 and products of inertia: the difference stays within the importer's bound,
    and the bound is not vacuous: Pinocchio's off-diagonal term, the tilt's spin-yaw
    coupling, is of its size, about 1e-6 against diagonal terms of 1.04 and 5.6e-3 (4.8e-3
    with the published file's centre of mass at the link origin; this one's is 0.032 m back)."""
    pair = pairs["burger"]
    bound = np.array(pair.rep.mbar_bound)
    res = pair.residuals(2)
    for V, dM, dC, _ in res:
        assert np.all(dM <= bound + 1e-12), (dM, bound)
        assert np.all(dC <= pair.rep.cbar_v_bound(V) + 1e-12), (V, dC)
    off = max(dM[0, 1] for _, dM, _, _ in res)
    assert 0.5e-6 < off <= bound[0, 1]
    Md = res[0][3]
    assert Md[0, 0] == pytest.approx(1.04, abs=0.005)
    assert Md[1, 1] == pytest.approx(5.6e-3, rel=0.01)


def test_imported_robots_p1_holds(pairs):
    """P1 for the imported robots (two and four payloads, wheel spin): by the structure."""
    for pair in pairs.values():
        claim = p1_claim(pair.model, 20240513)
        assert claim.status == "holds", claim.note
        assert "definite by platform" in claim.derived


def test_report_figures(pairs, capsys):
    """Not an assertion of size: prints the figures for the notes (pytest -s shows them)."""
    for name, pair in pairs.items():
        res = pair.residuals(3)
        dM = max(d.max() for _, d, _, _ in res)
        dC = max(d.max() for _, _, d, _ in res)
        with capsys.disabled():
            print(
                f"\n{name}: import {pair.import_s * 1e3:.0f} ms, derive_model {pair.derive_s:.1f} s, "
                f"max |Mbar diff| {dM:.3g}, max |CbarV diff| {dC:.3g}, "
                f"Mbar {np.array2string(res[0][3], precision=4)}"
            )
        assert np.isfinite(dM) and np.isfinite(dC)


def _composite_about_axle(pair) -> tuple[float, float, float]:
    """Pinocchio's composite rigid body of the whole robot (wheels at angle 0, casters
    locked): its mass and its yaw inertia about the vertical through the axle midpoint C_0,
    and the derived model's Mbar[1, 1] minus the wheels' spin term (the same quantity)."""
    q = pin.neutral(pair.pm)
    pin.ccrba(pair.pm, pair.data, q, np.zeros(pair.pm.nv))
    mass = float(pin.computeTotalMass(pair.pm))
    com = pin.centerOfMass(pair.pm, pair.data, q)
    c0 = pair.c_c + pair.d * pair.heading
    r = (com - c0)[:2]
    yaw = float(pair.data.Ig.inertia[2, 2]) + mass * float(r @ r)
    return mass, yaw, c0


@pytest.mark.parametrize("name", sorted(ROS))
def test_issue_31_robots_agree_with_pinocchio(pairs, name):
    """Each of issue 31's robots: Mbar and Cbar V against Pinocchio within the importer's
    stated tilt bound + 1e-9, and the composite mass and yaw inertia about the axle midpoint
    (from Pinocchio's composite rigid body) equal the derived model's to 1e-9 beyond it."""
    pair = pairs[name]
    bound = np.array(pair.rep.mbar_bound)
    for V, dM, dC, _ in pair.residuals(5):
        assert np.all(dM <= bound + 1e-9), (name, dM, bound)
        assert np.all(dC <= pair.rep.cbar_v_bound(V) + 1e-9), (name, V, dC)
    mass, yaw, _ = _composite_about_axle(pair)
    v = pair.rep.values
    Md = np.asarray(pair.Mbar(0.0, pair.p), dtype=float)
    spin = 2 * v["wheels.inertia_spin"] / v["wheels.radius"] ** 2
    assert abs(Md[0, 0] - spin - mass) < 1e-9, (name, Md[0, 0] - spin, mass)
    spin_yaw = spin * v["wheels.half_track"] ** 2
    assert abs(Md[1, 1] - spin_yaw - yaw) <= bound[1, 1] + 1e-9, (name, Md[1, 1], yaw)


def test_issue_31_robots_are_what_they_claim(pairs):
    """The figures the checks rest on: the Kobuki's axle behind C_c, the Pioneer's caster
    locked (its model has no caster joint) and its hubcaps in the wheels, the xacro output
    the same robot as burger.urdf."""
    assert pairs["kobuki"].d == pytest.approx(-0.01)
    p3dx = pairs["p3dx_caster"]
    assert p3dx.pm.nv == 5  # planar base + two wheels: the caster's two joints locked
    assert p3dx.rep.merged and p3dx.rep.values["wheels.mass"] == pytest.approx(0.55)
    assert pairs["burger_expanded"].rep.values == pairs["burger"].rep.values
