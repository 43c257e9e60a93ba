"""Robots as lists of wheels (derive.wheels): the five classes of Campion et al. (1996).

The independent route is ``sympy.physics.mechanics``: each robot file is read here with
``tomllib`` (not derive's reader), every wheel a rigid body in 3-D (yaw frame, then spin
about its axle), the constraints written by hand on the contact point K = centre - r z:
a conventional (fixed, steered, caster) wheel's contact point does not move, a Swedish
wheel's does not move along its rollers' axis; the motors' torques act between the wheel
and the platform; the Ackermann follower's angle by the textbook relation (the follower's
axle through the point where the lead wheel's axle crosses the rear axle). Kane's method
gives q''; derive's reduced model gives nu', and q'' = S nu' + S' nu: they must agree to
1e-12 at seeded random states.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import sympy.physics.mechanics as me

from derive.model.robot import ROBOTS_DIR, builtin_robots
from derive.wheels.dynamics import Dynamics
from derive.wheels.export import functions
from derive.wheels.spec import WheelListError, from_dict, wheel_list_robots, wheeled
from derive.wheels.theory import Kinematics, explain

TOL = 1e-12  # relative to the size of q'', fixed in advance
CLASSES = {
    "omni3": (3, 0),
    "mecanum4": (3, 0),
    "fareh_caster": (2, 0),
    "tricycle21": (2, 1),
    "bicycle": (1, 1),
    "ackermann": (1, 1),
    "twosteer12": (1, 2),
}


# --------------------------------------------------------------------------------------
# The second route: Kane's method with the constraints written by hand
# --------------------------------------------------------------------------------------
def _geometry(item: dict) -> tuple[float, float, float]:
    """(ahead, left, heading of the wheel plane at steering 0) of a [[wheel]] table."""
    if "l" in item:
        a = math.radians(item["alpha"])
        heading = a + math.radians(item.get("beta", 0)) - math.pi / 2
        return item["l"] * math.cos(a), item["l"] * math.sin(a), heading
    return item["ahead"], item["left"], math.radians(item.get("heading", 0))


def kane_accelerations(doc: dict):
    """q''(q, q', tau) by Kane's method; q = [x, y, theta, lead steering, casters, spins]."""
    wheels = doc["wheel"]
    n = len(wheels)
    x, y, th = me.dynamicsymbols("x y theta")
    lead = [i for i, w in enumerate(wheels) if w["kind"] == "steered" and "tie" not in w]
    casters = [i for i, w in enumerate(wheels) if w["kind"] == "caster"]
    steer = {i: me.dynamicsymbols(f"delta_{i}") for i in lead + casters}
    spins = [me.dynamicsymbols(f"phi_{i}") for i in range(n)]
    q = [x, y, th] + [steer[i] for i in lead + casters] + spins
    u = [me.dynamicsymbols(f"u_{k}") for k in range(len(q))]
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", (th, N.z))
    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y)
    P.set_vel(N, x.diff() * N.x + y.diff() * N.y)
    pl = doc["platform"]
    bodies = [me.RigidBody("platform", P, B, pl["mass"], (me.inertia(B, 0, 0, pl["inertia"]), P))]
    # the Ackermann relation, by hand: the rear axle's line x = x_r, the lead wheel at
    # (x_l, y_l) steered by delta; the follower at (x_f, y_f) turns by
    # atan((x_f - x_r) sin delta / ((y_l - y_f) sin delta + (x_l - x_r) cos delta))
    fixed = [_geometry(w) for w in wheels if w["kind"] == "fixed"]
    constraints, loads = [], []
    taus = []
    for i, w in enumerate(wheels):
        ax, ay, h0 = _geometry(w)
        if i in steer:
            delta = steer[i]
        elif w.get("tie") == "ackermann":
            xl, yl, _ = _geometry(wheels[lead[0]])
            xr = fixed[0][0]
            d1 = steer[lead[0]]
            delta = sp.atan(
                (ax - xr) * sp.sin(d1) / ((yl - ay) * sp.sin(d1) + (xl - xr) * sp.cos(d1))
            )
        else:
            delta = 0
        Y = B.orientnew(f"Y{i}", "Axis", (h0 + delta, B.z))  # Y.x along the wheel plane
        A = P.locatenew(f"A{i}", ax * B.x + ay * B.y)
        A.v2pt_theory(P, N, B)
        C = A.locatenew(f"C{i}", w.get("d", 0) * Y.x) if w["kind"] == "caster" else A
        if C is not A:
            C.v2pt_theory(A, N, Y)
        W = Y.orientnew(f"W{i}", "Axis", (spins[i], Y.y))
        r = w["r"]
        vk = C.vel(N) + W.ang_vel_in(N).cross(-r * N.z)
        if w["kind"] == "swedish":
            g = math.radians(w["gamma"])
            constraints.append(vk.dot(math.cos(g) * Y.x + math.sin(g) * Y.y))
        else:
            constraints += [vk.dot(Y.x), vk.dot(Y.y)]
        I = me.inertia(W, w["inertia_diameter"], w["inertia_spin"], w["inertia_diameter"])
        bodies.append(me.RigidBody(f"wheel{i}", C, W, w["mass"], (I, C)))
        if w.get("driven", False):
            t = sp.Symbol(f"tau_spin_{i}")
            taus.append(t)
            loads += [(W, t * Y.y), (Y, -t * Y.y)]
    for i in lead + casters:
        w = wheels[i]
        if w.get("steer_driven", w["kind"] == "steered"):
            t = sp.Symbol(f"tau_steer_{i}")
            taus.append(t)
            Wi = bodies[1 + i].frame
            loads += [(Wi, t * N.z), (B, -t * N.z)]
    qd_to_u = dict(zip([qi.diff() for qi in q], u, strict=True))
    cons = [sp.expand(c.subs(qd_to_u)) for c in constraints]
    # an independent subset of the constraints, and dependent speeds they can be solved for
    rng = np.random.default_rng(7)
    at = {qi: rng.uniform(-1, 1) for qi in q}
    A_num = np.array(sp.Matrix(cons).jacobian(u).subs(at).evalf(), dtype=float)
    keep, rows = [], np.zeros((0, len(u)))
    for k in range(len(cons)):
        trial = np.vstack([rows, A_num[k]])
        if np.linalg.matrix_rank(trial, tol=1e-9) > rows.shape[0]:
            keep.append(k)
            rows = trial
    order = list(range(len(u)))[::-1]  # spins, casters first as dependent, then the posture
    dep, cols = [], np.zeros((len(keep), 0))
    for k in order:
        trial = np.hstack([cols, rows[:, [k]]])
        if np.linalg.matrix_rank(trial, tol=1e-9) > cols.shape[1]:
            dep.append(k)
            cols = trial
        if len(dep) == len(keep):
            break
    ind = [k for k in range(len(u)) if k not in dep]
    kane = me.KanesMethod(
        N,
        q_ind=q,
        u_ind=[u[k] for k in ind],
        u_dependent=[u[k] for k in dep],
        kd_eqs=[ui - qi.diff() for ui, qi in zip(u, q, strict=True)],
        velocity_constraints=[cons[k] for k in keep],
    )
    kane.kanes_equations(bodies, loads)
    plain_q = sp.symbols(f"q0:{len(q)}")
    plain_u = sp.symbols(f"v0:{len(u)}")
    sub = dict(zip(q + u, plain_q + plain_u, strict=True))
    f = sp.lambdify(
        (plain_q, plain_u, taus),
        [kane.mass_matrix.xreplace(sub), kane.forcing.xreplace(sub)],
        "numpy",
    )
    residual = sp.lambdify((plain_q, plain_u), sp.Matrix(cons).xreplace(sub), "numpy")
    perm = ind + dep

    def qdd(qv, uv, tau):
        Mn, fn = f(qv, uv, tau)
        sol = np.linalg.solve(np.array(Mn, float), np.array(fn, float).ravel())
        out = np.zeros(len(u))
        out[perm] = sol
        return out

    return qdd, residual, len(q)


def _expanded(name: str) -> dict:
    """The robot file as a full wheel list, ``base = "fareh"`` expanded by hand: the
    two-wheel file's platform and its driving wheels at (d, +L) and (d, -L), left first."""
    doc = tomllib.loads((ROBOTS_DIR / f"{name}.toml").read_text())
    if "base" not in doc:
        return doc
    two = tomllib.loads((ROBOTS_DIR / f"{doc['base']}.toml").read_text())
    pl, wh = two["platform"], two["wheels"]
    drive = {
        "kind": "fixed",
        "ahead": pl["axle_ahead"],
        "heading": 0,
        "r": wh["radius"],
        "mass": wh["mass"],
        "inertia_spin": wh.get("inertia_spin", 0.0),
        "inertia_diameter": wh["inertia_diameter"],
        "driven": True,
    }
    left = [{**drive, "left": side * wh["half_track"]} for side in (1, -1)]
    platform = {"mass": pl["mass"], "inertia": pl["inertia"]}
    return {**doc, "platform": platform, "wheel": left + doc["wheel"]}


# --------------------------------------------------------------------------------------
# derive's route, numerically
# --------------------------------------------------------------------------------------
def derive_accelerations(name: str):
    """q''(q, nu, tau) and q'(q, nu) of derive.wheels' model."""
    rb = wheeled(name)
    dyn = Dynamics(rb)
    fd = functions(dyn)["forward_dynamics"][0]
    p = [q.default for q in rb.params]
    vals = rb.defaults
    q, nu = dyn.q, dyn.nu
    S = dyn.S.xreplace(vals)
    Sdot = sp.zeros(*S.shape)
    for k in range(len(q)):
        Sdot += S.diff(q[k]) * (S * nu)[k]
    s_num = sp.lambdify((list(q), list(nu)), S, "numpy")
    sd_num = sp.lambdify((list(q), list(nu)), Sdot * nu, "numpy")
    nb = dyn.angles.rows

    def qd(qv, nuv):
        return np.array(s_num(qv, nuv), float) @ np.asarray(nuv, float)

    def qdd(qv, nuv, tau):
        nud = np.array(fd(qv[3 : 3 + nb], nuv, tau, p)).ravel()
        return np.array(s_num(qv, nuv), float) @ nud + np.array(sd_num(qv, nuv), float).ravel()

    return qdd, qd, dyn


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CLASSES))
def test_reduced_dynamics_matches_kane(name):
    """Every class's derived dynamics equals Kane's method's on hand-written constraints."""
    kane, residual, n = kane_accelerations(_expanded(name))
    mine, qdot, dyn = derive_accelerations(name)
    assert len(dyn.q) == n
    rng = np.random.default_rng(20260101)
    worst = 0.0
    for _ in range(6):
        qv = rng.uniform(-1.2, 1.2, n)
        nuv = rng.uniform(-1, 1, dyn.nu.rows)
        tau = rng.uniform(-0.5, 0.5, dyn.E.cols)
        uv = qdot(qv, nuv)
        # derive's admissible velocities satisfy the hand-written constraints
        assert np.max(np.abs(np.array(residual(qv, uv), float))) < 1e-12
        ref = kane(qv, uv, tau)
        got = mine(qv, nuv, tau)
        worst = max(worst, float(np.max(np.abs(got - ref)) / (1 + np.max(np.abs(ref)))))
    assert worst < TOL, f"{name}: derive vs Kane differ by {worst:.2e}"


# --------------------------------------------------------------------------------------
# The classes, and the wheel lists refused
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(CLASSES))
def test_class_as_the_theory_gives_it(name):
    kin = Kinematics(wheeled(name))
    c = kin.check()
    assert (c.delta_m, c.delta_s) == CLASSES[name]
    assert 1 <= c.delta_m + c.delta_s <= 3
    # Sigma spans the null space of C1*: its columns are independent and C1* Sigma = 0
    rng = np.random.default_rng(3)
    at = {**wheeled(name).defaults, **{s: rng.uniform(-1, 1) for s in kin.steering}}
    star = np.array(kin.C1_star.xreplace(at).evalf(), float).reshape(-1, 3)
    sig = np.array(kin.Sigma.xreplace(at).evalf(), float)
    assert np.max(np.abs(star @ sig), initial=0.0) < 1e-12
    assert np.linalg.matrix_rank(sig) == c.delta_m


def test_every_class_has_a_robot_file():
    assert set(CLASSES) <= set(wheel_list_robots())
    assert {CLASSES[n] for n in CLASSES} == {(3, 0), (2, 0), (2, 1), (1, 1), (1, 2)}
    # the wheel-list files stay out of the default generated/ tree
    assert not set(wheel_list_robots()) & set(builtin_robots())


def test_car_explained():
    text = explain(Kinematics(wheeled("bicycle")).check())
    assert "delta_m = 3 - 2 = 1" in text and "delta_s = 2 - 1 = 1" in text
    assert "share one axle" in text


def test_paper_robot_as_a_wheel_list_matches_generated():
    """fareh.toml, unchanged, read as a (2,0) list reproduces generated/forward_dynamics."""
    import wmr_sym

    rb = wheeled("fareh")
    dyn = Dynamics(rb)
    assert (dyn.kin.cls.delta_m, dyn.kin.cls.delta_s) == (2, 0)
    fd = functions(dyn)["forward_dynamics"][0]
    ref = wmr_sym.load("forward_dynamics")
    p = [q.default for q in rb.params]
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rng.uniform(-3, 3, 3)
        V, tau = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        # nu = [v, omega] (Sigma = [[1, 0], [0, -d], [0, 1]]); tau in file order [L, R]
        a = np.array(ref(q, V, tau, p)).ravel()
        b = np.array(fd([], V, tau[::-1], p)).ravel()
        assert np.max(np.abs(a - b)) <= 1e-12 * (1 + np.max(np.abs(a)))


def _doc(*wheels: dict) -> dict:
    base = {"r": 0.05, "mass": 0.3, "inertia_spin": 1e-4, "inertia_diameter": 5e-5}
    return {
        "name": "t",
        "platform": {"mass": 3.0, "inertia": 0.05},
        "wheel": [{**base, **w} for w in wheels],
    }


def test_fixed_wheels_on_two_axles_refused():
    doc = _doc(
        {"kind": "fixed", "ahead": 0.0, "left": 0.1, "heading": 0},
        {"kind": "fixed", "ahead": 0.2, "left": -0.1, "heading": 90},
    )
    with pytest.raises(WheelListError) as exc:
        Kinematics(from_dict(doc, "t"))
    msg = str(exc.value)
    assert "\n" not in msg and "wheel[1] (fixed) and wheel[2] (fixed)" in msg
    assert "rank C1f = 2" in msg and "delta_m = 3 - rank C1* = 1" in msg


def test_no_motion_left_refused():
    doc = _doc(
        {"kind": "fixed", "ahead": -0.1, "left": 0.0, "heading": 0},
        {"kind": "steered", "ahead": 0.2, "left": 0.1},
        {"kind": "steered", "ahead": 0.2, "left": -0.1},
    )
    with pytest.raises(WheelListError, match=r"delta_m = 0"):
        Kinematics(from_dict(doc, "t")).check()


def test_declared_class_checked():
    doc = {**_doc({"kind": "fixed", "ahead": -0.1, "left": 0.0}), "class": [3, 0]}
    doc["wheel"].append({**doc["wheel"][0], "kind": "steered", "ahead": 0.2})
    with pytest.raises(WheelListError, match=r"class = \[3, 0\], but the wheels give .* \(1,1\)"):
        Kinematics(from_dict(doc, "t")).check()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"kind": "tank"}, "wheel[1].kind = 'tank'"),
        ({"gamma": 30}, "only a swedish wheel has gamma"),
        ({"r": -1}, "wheel[1].r = -1: must be > 0"),
        ({"l": 0.1, "alpha": 0}, "one of the two"),
        ({"wobble": 1}, "wheel[1].wobble = 1: unknown field"),
    ],
)
def test_bad_wheel_one_line(change, message):
    doc = _doc({"kind": "fixed", "ahead": 0.0, "left": 0.1, **change})
    with pytest.raises(WheelListError) as exc:
        Kinematics(from_dict(doc, "t"))
    assert message in str(exc.value) and "\n" not in str(exc.value)


# --------------------------------------------------------------------------------------
# The export: derive --robot NAME --out DIR, read by the runtime without SymPy
# --------------------------------------------------------------------------------------
def test_export_read_by_runtime_without_sympy(tmp_path):
    """derive writes the bicycle's folder; the runtime's state_rate there obeys the
    bicycle's kinematics written by hand (theta' = v tan(beta) / wheelbase, the lateral
    velocity of P = its distance to the rear axle times theta'), with no SymPy imported."""
    import json
    import subprocess
    import sys

    out = tmp_path / "bicycle"
    run = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", "bicycle", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    man = json.loads((out / "manifest.json").read_text())
    assert man["robot"]["wheel_list"]["class"] == [1, 1]
    code = f"""
import sys, json, math
import numpy as np
import wmr_sym
f = wmr_sym.load("state_rate", robot={str(out)!r})
man = json.load(open({str(out / "manifest.json")!r}))
p = [q["default"] for q in man["robot"]["parameters"]]
rng = np.random.default_rng(5)
rows = []
for _ in range(4):
    s = rng.uniform(-1, 1, 6)
    tau = rng.uniform(-0.3, 0.3, 2)
    rows.append([list(s), list(np.array(f(s, tau, p)).ravel())])
print(json.dumps({{"rows": rows, "sympy": "sympy" in sys.modules}}))
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["sympy"] is False
    wheelbase, behind = 0.3, 0.15  # bicycle.toml: rear at -0.15, front at +0.15
    for s, sdot in doc["rows"]:
        th, beta = s[2], s[3]
        xd, yd, thd = sdot[:3]
        vx = math.cos(th) * xd + math.sin(th) * yd  # the platform-frame velocity of P
        vy = -math.sin(th) * xd + math.cos(th) * yd
        assert abs(thd - vx * math.tan(beta) / wheelbase) < 1e-12
        assert abs(vy - behind * thd) < 1e-12
        assert sdot[3] == pytest.approx(s[5], abs=1e-15)  # beta_s' = zeta


def test_cli_refuses_a_contradiction_in_one_line(tmp_path):
    import subprocess
    import sys

    doc = _doc(
        {"kind": "fixed", "ahead": 0.0, "left": 0.1, "heading": 0},
        {"kind": "fixed", "ahead": 0.2, "left": -0.1, "heading": 90},
    )
    text = 'name = "t"\n[platform]\nmass = 3.0\ninertia = 0.05\n'
    for w in doc["wheel"]:
        text += "[[wheel]]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in w.items())
    path = tmp_path / "two_axles.toml"
    path.write_text(text)
    run = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr
    assert "wheel[1] (fixed) and wheel[2] (fixed) are not on one axle" in lines[0]


def test_issue_21_example_is_a_tricycle():
    """One steered wheel with two fixed idle wheels on one axle (the issue's '(2,1)') is a
    tricycle: the fixed axle makes rank C1f = 1, so the class is (1,1), as for a car."""
    doc = _doc(
        {"kind": "steered", "ahead": 0.2, "left": 0.0, "driven": True},
        {"kind": "fixed", "ahead": -0.1, "left": 0.12},
        {"kind": "fixed", "ahead": -0.1, "left": -0.12},
    )
    c = Kinematics(from_dict(doc, "t")).check()
    assert (c.rank_fixed, c.delta_m, c.delta_s) == (1, 1, 1)


# --------------------------------------------------------------------------------------
# The car-like robot's tracking law (derive.wheels.control)
# --------------------------------------------------------------------------------------
def test_car_law_claims_hold_and_can_fail(monkeypatch):
    from derive.wheels import control

    for name in ("bicycle", "ackermann"):
        got = {c["id"]: c["status"] for c in control.claims(Kinematics(wheeled(name)))}
        assert got == {"car.rolls": "holds", "car.yaw": "holds", "car.lyapunov": "holds"}
    # the law with its heading term's sign flipped: V' is no longer -2 k_theta |v| theta_e^2
    wrong = lambda sinc=sp.sinc: (  # noqa: E731
        control.kappa * sp.cos(control.th_e) / (1 - control.kappa * control.e)
        - control.k_e * control.e * sinc(control.th_e)
        + control.k_th * sp.sign(control.v) * control.th_e
    )
    monkeypatch.setattr(control, "law_per_speed", wrong)
    got = {c["id"]: c["status"] for c in control.claims(Kinematics(wheeled("bicycle")))}
    assert got["car.lyapunov"] == "fails"
    with pytest.raises(WheelListError, match=r"needs a \(1,1\) robot"):
        control.geometry(Kinematics(wheeled("omni3")))


def _paths():
    """(name, nearest(point, t_guess) -> (x_r, y_r, theta_r, kappa_r, t)), the paper's
    shapes: a line, a circle, a figure-eight (Gerono's lemniscate), the nearest point by
    Newton's method on the curve parameter."""

    def line(pt, t):
        return pt[0], 0.0, 0.0, 0.0, t

    def circle(pt, t, R=1.5):
        a = math.atan2(pt[1], pt[0])
        return R * math.cos(a), R * math.sin(a), a + math.pi / 2, 1 / R, t

    def eight(pt, t, A=2.0):
        for _ in range(20):
            p = np.array([A * math.sin(t), A * math.sin(t) * math.cos(t)])
            d1 = np.array([A * math.cos(t), A * math.cos(2 * t)])
            d2 = np.array([-A * math.sin(t), -2 * A * math.sin(2 * t)])
            g = (p - pt) @ d1
            t -= g / (d1 @ d1 + (p - pt) @ d2)
        p = np.array([A * math.sin(t), A * math.sin(t) * math.cos(t)])
        d1 = np.array([A * math.cos(t), A * math.cos(2 * t)])
        d2 = np.array([-A * math.sin(t), -2 * A * math.sin(2 * t)])
        k = (d1[0] * d2[1] - d1[1] * d2[0]) / np.linalg.norm(d1) ** 3
        return p[0], p[1], math.atan2(d1[1], d1[0]), k, t

    return {
        "line": (line, [0.0, 0.4, 0.3]),
        "circle": (circle, [1.9, 0.0, 1.3]),
        "eight": (eight, [0.2, -0.3, 0.9]),
    }


@pytest.mark.slow
@pytest.mark.parametrize("path", ["line", "circle", "eight"])
def test_bicycle_tracks_the_paper_paths(path):
    """The exported car_control on the exported kinematics (RK4, 5 ms) brings the bicycle's
    rear point onto a line, a circle and a figure-eight from an offset start; V = e^2 +
    theta_e^2 / k_e, computed here by hand from the geometry, ends 1e-4 of its start
    (1e-3 on the figure-eight)."""
    rb = wheeled("bicycle")
    kin = Kinematics(rb)
    from derive.export.export import to_casadi
    from derive.wheels.control import control_spec

    ctrl = to_casadi(control_spec(kin))
    fns = functions(Dynamics(rb, kin))
    kine = fns["kinematics"][0]
    p = [q.default for q in rb.params]
    gains = [4.0, 2.0, 20.0]
    nearest, start = _paths()[path]
    z = np.array([*start, 0.0])
    t_par = 0.0

    def rear(z):
        return np.array([z[0] - 0.15 * math.cos(z[2]), z[1] - 0.15 * math.sin(z[2])])

    def errors(z, t_par):
        xr, yr, thr, k, t_par = nearest(rear(z), t_par)
        e = -(rear(z)[0] - xr) * math.sin(thr) + (rear(z)[1] - yr) * math.cos(thr)
        th = math.atan2(math.sin(z[2] - thr), math.cos(z[2] - thr))
        return (xr, yr, thr, k), e, th, t_par

    def f(z, t_par):
        ref, _, _, t_par = errors(z, t_par)
        u = np.array(ctrl(z, ref, 0.5, gains, p)).ravel()
        return np.array(kine(z, u, p)).ravel(), t_par

    _, e0, th0, t_par = errors(z, t_par)
    V0 = e0**2 + th0**2 / gains[0]
    dt = 0.005  # RK4 at 5 ms: the fastest mode, the steering servo k_s = 20 1/s, is 0.1 per step
    for _ in range(int(20 / dt)):
        k1, t_par = f(z, t_par)
        k2, _ = f(z + dt / 2 * k1, t_par)
        k3, _ = f(z + dt / 2 * k2, t_par)
        k4, _ = f(z + dt * k3, t_par)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    _, e, th, _ = errors(z, t_par)
    V = e**2 + th**2 / gains[0]
    # on the figure-eight the curvature keeps changing and the steering servo lags delta_d
    # (V' <= 0 is exact at delta = delta_d only): a residual of about 9 mm remains
    ratio = 1e-3 if path == "eight" else 1e-4
    assert V0 > 0.05 and V < ratio * V0, f"{path}: V from {V0:.3g} to {V:.3g}"


# --------------------------------------------------------------------------------------
# URDF: steered joints become steered or caster wheels (derive.wheels.urdf)
# --------------------------------------------------------------------------------------
URDF = Path(__file__).resolve().parent / "data" / "urdf"


def _imported(tmp_path, urdf: str, *args: str) -> tuple[Path, dict]:
    from derive.wheels.urdf import main

    out = tmp_path / "robot.toml"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([str(URDF / urdf), *args]) == 0
    out.write_text(buf.getvalue())
    return out, tomllib.loads(buf.getvalue())


def test_urdf_car_becomes_ackermann(tmp_path):
    path, doc = _imported(tmp_path, "carlike.urdf")
    kinds = [w["kind"] for w in doc["wheel"]]
    assert sorted(kinds) == ["fixed", "fixed", "steered", "steered"]
    assert [w.get("tie") for w in doc["wheel"] if w["kind"] == "steered"] == [None, "ackermann"]
    c = Kinematics(wheeled(path)).check()
    assert (c.delta_m, c.delta_s) == (1, 1)


@pytest.mark.slow
def test_urdf_caster_imported_and_matches_kane(tmp_path):
    """p3dx_caster.urdf's swivel (26 mm of trail, no transmission) is a passive caster; the
    imported robot's dynamics agree with Kane's on the same file."""
    path, doc = _imported(tmp_path, "p3dx_caster.urdf")
    caster = [w for w in doc["wheel"] if w["kind"] == "caster"]
    assert len(caster) == 1 and caster[0]["d"] == pytest.approx(0.026, abs=1e-12)
    assert caster[0]["driven"] is False and caster[0]["steer_driven"] is False
    assert (Kinematics(wheeled(path)).check().name) == "(2,0)"
    kane, residual, n = kane_accelerations(doc)
    mine, qdot, dyn = derive_accelerations(str(path))
    rng = np.random.default_rng(4)
    for _ in range(4):
        qv = rng.uniform(-1.2, 1.2, n)
        nuv = rng.uniform(-1, 1, dyn.nu.rows)
        tau = rng.uniform(-0.5, 0.5, dyn.E.cols)
        uv = qdot(qv, nuv)
        ref = kane(qv, uv, tau)
        assert np.max(np.abs(mine(qv, nuv, tau) - ref)) <= TOL * (1 + np.max(np.abs(ref)))


def test_urdf_mecanum_by_swedish_angle(tmp_path):
    path, doc = _imported(tmp_path, "four_wheels.urdf", "--swedish-angle", "45")
    gammas = {(w["ahead"] > 0, w["left"] > 0): w["gamma"] for w in doc["wheel"]}
    assert gammas == {(True, True): 45, (False, False): 45, (True, False): -45, (False, True): -45}
    kin = Kinematics(wheeled(path))
    assert kin.check().name == "(3,0)" and kin.generic_rank(kin.J1) == 3


@pytest.mark.parametrize(
    "urdf, args, message",
    [
        ("carlike.urdf", ["--swedish-angle", "45"], "cannot be Swedish"),
        ("four_wheels.urdf", ["--swedish-angle", "90"], "strictly between -90 and 90"),
    ],
)
def test_urdf_refusals_one_line(urdf, args, message, capsys):
    from derive.wheels.urdf import main

    assert main([str(URDF / urdf), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_bicycle_dynamic_extension_tracks_the_circle():
    """The dynamic extension (torques through the derived Mbar, Cbar, Bbar) on the whole
    configuration dynamic model (state_rate): the bicycle's rear point reaches the circle,
    and its velocities nu follow the kinematic law's u_d."""
    from derive.export.export import to_casadi
    from derive.wheels.control import control_spec
    from derive.wheels.export import dynamic_extension

    rb = wheeled("bicycle")
    kin = Kinematics(rb)
    fns = functions(Dynamics(rb, kin))
    ctrl, dyn_ctrl = to_casadi(control_spec(kin)), dynamic_extension(fns)
    rate = fns["state_rate"][0]
    p = [q.default for q in rb.params]
    gains, K = [4.0, 2.0, 20.0], [30.0, 30.0]
    nearest = _paths()["circle"][0]

    def rear(s):
        return np.array([s[0] - 0.15 * math.cos(s[2]), s[1] - 0.15 * math.sin(s[2])])

    def lyap(s):
        xr, yr, thr, _, _ = nearest(rear(s), 0.0)
        e = -(rear(s)[0] - xr) * math.sin(thr) + (rear(s)[1] - yr) * math.cos(thr)
        th = math.atan2(math.sin(s[2] - thr), math.cos(s[2] - thr))
        return e**2 + th**2 / gains[0]

    def f(s):
        ref = nearest(rear(s), 0.0)[:4]
        u_d = np.array(ctrl(s[:4], ref, 0.5, gains, p)).ravel()
        tau = np.array(dyn_ctrl(s[3:4], s[4:], u_d, K, p)).ravel()
        return np.array(rate(s, tau, p)).ravel(), u_d

    s = np.array([1.9, 0.0, 1.3, 0.0, 0.0, 0.0])
    V0 = lyap(s)
    dt = 0.005  # RK4 at 5 ms: K = 30 1/s and k_s = 20 1/s are at most 0.15 per step
    for _ in range(int(15 / dt)):
        k1, u_d = f(s)
        k2, _ = f(s + dt / 2 * k1)
        k3, _ = f(s + dt / 2 * k2)
        k4, _ = f(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert V0 > 0.05 and lyap(s) < 1e-4 * V0
    assert np.max(np.abs(s[4:] - f(s)[1])) < 1e-3


CC = __import__("shutil").which("gcc") or __import__("shutil").which("cc")


def _c_function(lib, name: str, fn):
    """A ctypes caller of a CasADi-generated C function: numpy in, numpy out."""
    import ctypes

    real_p = ctypes.POINTER(ctypes.c_double)
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    sz = [ctypes.c_longlong() for _ in range(4)]
    getattr(lib, f"{name}_work")(*[ctypes.byref(v) for v in sz])
    iw = (ctypes.c_longlong * max(1, sz[2].value))()
    w = (ctypes.c_double * max(1, sz[3].value))()

    def call(*args):
        ins = [np.ascontiguousarray(np.asarray(a, float).ravel()) for a in args]
        outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        arg = (real_p * max(1, sz[0].value))(*[a.ctypes.data_as(real_p) for a in ins])
        res = (real_p * max(1, sz[1].value))(*[o.ctypes.data_as(real_p) for o in outs])
        assert f(arg, res, iw, w, 0) == 0
        return outs[0]

    return call


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_car_c_controller_matches_casadi_closed_loop(tmp_path):
    """derive --robot bicycle's c/car_controller.c, compiled, runs the closed loop (law,
    dynamic extension, plant) to the same state as the CasADi functions, to 1e-9."""
    import ctypes
    import subprocess
    import sys

    import wmr_sym

    out = tmp_path / "bicycle"
    run = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", "bicycle", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    lib_path = tmp_path / "car.so"
    cc = [CC, "-std=c99", "-O1", "-shared", "-fPIC", "-o", str(lib_path)]
    subprocess.run([*cc, str(out / "c" / "car_controller.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(lib_path))
    names = ("car_control", "car_dynamic_control", "state_rate")
    py = {n: wmr_sym.load(n, robot=out) for n in names}
    c = {n: _c_function(lib, n, f) for n, f in py.items()}
    p = [q.default for q in wheeled("bicycle").params]
    nearest = _paths()["circle"][0]
    start = np.array([1.9, 0.0, 1.3, 0.0, 0.0, 0.0])

    def loop(fns):
        s = start.copy()
        for _ in range(2000):
            rear = s[:2] - 0.15 * np.array([math.cos(s[2]), math.sin(s[2])])
            ref = nearest(rear, 0.0)[:4]
            u_d = np.asarray(fns["car_control"](s[:4], ref, 0.5, [4.0, 2.0, 20.0], p)).ravel()
            tau = np.asarray(fns["car_dynamic_control"](s[3:4], s[4:], u_d, [30, 30], p))
            s = s + 0.002 * np.asarray(fns["state_rate"](s, tau.ravel(), p)).ravel()
        return s

    a, b = loop(py), loop(c)
    assert np.max(np.abs(a - b)) <= 1e-9 * (1 + np.max(np.abs(a)))
    assert np.max(np.abs(a - start)) > 0.5  # the loop moved


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_reduced_model_is_a_mechanical_system(name):
    """Mbar is symmetric positive definite and Mbar' - 2 Cbar is skew along every motion
    (nu^T (Mbar' - 2 Cbar) nu = 0: the kinetic energy changes by the motors' power only),
    Mbar' taken by CasADi's Jacobian along b' from wheel_rates and zeta."""
    import casadi as ca

    rb = wheeled(name)
    dyn = Dynamics(rb)
    fns = functions(dyn)
    red, rates = fns["reduced_dynamics"][0], fns["wheel_rates"][0]
    nb, nn = red.size1_in(0), red.size1_in(1)
    ns, nc = len(dyn.kin.leaders), len(dyn.kin.casters)
    b, nu, p = ca.SX.sym("b", nb), ca.SX.sym("nu", nn), ca.SX.sym("p", red.size1_in(2))
    M = red(b, nu, p)[0]
    bdot = ca.vertcat(nu[nn - ns :], rates(b, nu, p)[:nc])
    Mdot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(M), b), bdot), nn, nn) if nb else 0 * M
    check = ca.Function("c", [b, nu, p], [M, Mdot - 2 * red(b, nu, p)[1]])
    rng = np.random.default_rng(17)
    pv = [q.default for q in rb.params]
    for _ in range(5):
        v = rng.uniform(-1, 1, nn)
        Mn, Sk = (np.array(x) for x in check(rng.uniform(-1.2, 1.2, nb), v, pv))
        assert np.max(np.abs(Mn - Mn.T)) < 1e-12 * np.max(np.abs(Mn))
        assert np.linalg.eigvalsh(Mn).min() > 0
        assert abs(v @ Sk @ v) < 1e-12 * (1 + np.max(np.abs(Sk)) * (v @ v))
