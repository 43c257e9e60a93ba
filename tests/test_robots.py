"""Robots described as data: every robot file's model, checked by a second derivation route.

The second route is ``sympy.physics.mechanics``: the platform, each payload and each wheel
as rigid bodies (the wheels spinning about their axles), the wheel angles as coordinates,
no side slip and rolling as velocity constraints, the motor torques acting between
platform and wheel, Kane's method. It shares nothing with ``derive.model.model`` but the robot
file, and its forward dynamics must agree with the toolkit's at seeded random states.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import sympy.physics.mechanics as me

import wmr_sym
from derive.model.robot import (
    ROBOTS_DIR,
    RobotFileError,
    builtin_robots,
    read_robot,
    robot_document,
)

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
TOL = 1e-10  # relative to the size of Vdot, fixed in advance


# --------------------------------------------------------------------------------------
# The second route: Kane's method on the full system
# --------------------------------------------------------------------------------------
def kane_forward_dynamics(values: dict[str, float], spin: float, payloads: list[dict]):
    """Vdot(q, V, tau) of the robot by Kane's method, as a numeric function.

    ``values``: m_c, m_w, L, r, d, I_c, I_m; ``spin``: the wheels' inertia about the axle
    (0 for the paper's model); ``payloads``: dicts with mass, inertia, ahead, left.
    """
    x, y, phi, thR, thL = me.dynamicsymbols("x y phi theta_R theta_L")
    ux, uy, uphi, uR, uL = me.dynamicsymbols("u_x u_y u_phi u_R u_L")
    tR, tL = sp.symbols("tau_R tau_L")
    v = values
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", (phi, N.z))
    B.set_ang_vel(N, uphi * N.z)
    O = me.Point("O")
    O.set_vel(N, 0)
    Cc = O.locatenew("Cc", x * N.x + y * N.y)
    Cc.set_vel(N, ux * N.x + uy * N.y)
    C0 = Cc.locatenew("C0", v["d"] * B.x)
    C0.v2pt_theory(Cc, N, B)
    bodies = [me.RigidBody("platform", Cc, B, v["m_c"], (me.inertia(B, 0, 0, v["I_c"]), Cc))]
    for i, pl in enumerate(payloads):
        P = Cc.locatenew(f"P{i}", pl["ahead"] * B.x + pl["left"] * B.y)
        P.v2pt_theory(Cc, N, B)
        bodies.append(
            me.RigidBody(f"payload{i}", P, B, pl["mass"], (me.inertia(B, 0, 0, pl["inertia"]), P))
        )
    constraints, loads = [], []
    for side, th, u, sign, tau in (("R", thR, uR, -1, tR), ("L", thL, uL, 1, tL)):
        W = B.orientnew(f"W{side}", "Axis", (th, B.y))  # spins about the axle B.y
        W.set_ang_vel(N, uphi * N.z + u * B.y)
        centre = C0.locatenew(f"C{side}", sign * v["L"] * B.y)
        centre.v2pt_theory(Cc, N, B)
        contact = centre.locatenew(f"K{side}", -v["r"] * N.z)
        vk = centre.vel(N) + W.ang_vel_in(N).cross(contact.pos_from(centre))
        constraints += [vk.dot(B.x)]  # rolling: the contact point does not slide forward
        if side == "R":
            constraints += [vk.dot(B.y)]  # no side slip (the same for both wheels)
        inertia = me.inertia(W, v["I_m"], spin, v["I_m"])
        bodies.append(me.RigidBody(f"wheel{side}", centre, W, v["m_w"], (inertia, centre)))
        # forward rolling spins a wheel about +B.y (B.y points left, the ground is at -N.z):
        # the motor's torque drives the wheel about +B.y and reacts on the platform
        loads += [(W, tau * B.y), (B, -tau * B.y)]
    kane = me.KanesMethod(
        N,
        q_ind=[x, y, phi, thR, thL],
        u_ind=[uR, uL],
        u_dependent=[ux, uy, uphi],
        kd_eqs=[ux - x.diff(), uy - y.diff(), uphi - phi.diff(), uR - thR.diff(), uL - thL.diff()],
        velocity_constraints=constraints,
    )
    kane.kanes_equations(bodies, loads)
    Mk, fk = kane.mass_matrix, kane.forcing
    syms = [x, y, phi, thR, thL, ux, uy, uphi, uR, uL, tR, tL]
    plain = sp.symbols("x y phi thR thL ux uy uphi uR uL tR tL")
    sub = dict(zip(syms, plain, strict=True))
    f_num = sp.lambdify(plain, [Mk.xreplace(sub), fk.xreplace(sub)], "numpy")
    L, r, d = v["L"], v["r"], v["d"]

    def vdot(q, V, tau):
        vv, w = V
        ph = q[2]
        u_x = vv * math.cos(ph) + d * w * math.sin(ph)
        u_y = vv * math.sin(ph) - d * w * math.cos(ph)
        uR_, uL_ = (vv + L * w) / r, (vv - L * w) / r  # the toolkit's H V
        Mn, fn = f_num(q[0], q[1], ph, 0.0, 0.0, u_x, u_y, w, uR_, uL_, tau[0], tau[1])
        # with dependent speeds, Kane's mass matrix is over all u = [u_R, u_L, u_x, u_y,
        # u_phi] (the rows beyond the first two are the differentiated constraints)
        udot = np.linalg.solve(np.array(Mn, float), np.array(fn, float).ravel())[:2]
        H = np.array([[1, L], [1, -L]]) / r  # [u_R, u_L] = H V, so Vdot = H^-1 udot
        return np.linalg.solve(H, udot)

    return vdot


def _robot_values(path: Path) -> tuple[dict, float, list[dict], list[float]]:
    """Parameter values of a robot file, in the toolkit's p order and as Kane's inputs."""
    rb = read_robot(path)
    vals = rb.defaults
    spin = vals.get("I_w", 0.0)
    # Kane's route takes every payload as the file gives it, each its own rigid body: the
    # toolkit combines two or more into one (derive.model.rigid), so the comparison tests that too
    payloads = [dict(pl) for pl in robot_document(path).get("payload", [])]
    return vals, spin, payloads, [vals[n] for n in rb.names]


def _states(rng: np.random.Generator, n: int):
    for _ in range(n):
        q = rng.uniform([-3, -3, -math.pi], [3, 3, math.pi])
        yield q, rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)


def _agree(toolkit, kane, p, rng, n=12) -> float:
    worst = 0.0
    for q, V, tau in _states(rng, n):
        mine = np.array(toolkit(q, V, tau, p)).ravel()
        ref = kane(q, V, tau)
        worst = max(worst, float(np.max(np.abs(mine - ref)) / (1 + np.max(np.abs(ref)))))
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_robots())
def test_builtin_forward_dynamics_matches_kane(name):
    """The generated forward_dynamics of every built-in robot equals Kane's method's."""
    path = ROBOTS_DIR / f"{name}.toml"
    vals, spin, payloads, p = _robot_values(path)
    kane = kane_forward_dynamics(vals, spin, payloads)
    fd = wmr_sym.load("forward_dynamics", robot=name)
    worst = _agree(fd, kane, p, np.random.default_rng(20240513))
    assert worst < TOL, f"{name}: max relative difference {worst:.3g}"


def test_kane_route_can_disagree():
    """The comparison is sharp: leaving out the spin inertia of the loaded robot is seen."""
    vals, spin, payloads, p = _robot_values(ROBOTS_DIR / "fareh_loaded.toml")
    assert spin > 0
    kane = kane_forward_dynamics(vals, 0.0, payloads)  # Kane without the spin
    fd = wmr_sym.load("forward_dynamics", robot="fareh_loaded")
    assert _agree(fd, kane, p, np.random.default_rng(1), n=3) > 1e-3


def random_robot_text(rng: np.random.Generator, i: int) -> str:
    """A random but physical robot file: some with wheel spin, zero to two payloads."""
    lines = [
        f'name = "random_{i}"',
        "[platform]",
        f"mass = {rng.uniform(0.5, 20):.6g}",
        f"inertia = {rng.uniform(0.001, 2):.6g}",
        f"axle_ahead = {rng.uniform(0, 0.3):.6g}",
        "[wheels]",
        f"radius = {rng.uniform(0.02, 0.3):.6g}",
        f"half_track = {rng.uniform(0.05, 0.5):.6g}",
        f"mass = {rng.uniform(0.05, 3):.6g}",
        f"inertia_diameter = {rng.uniform(1e-4, 0.1):.6g}",
    ]
    if i % 2 == 0:
        lines.append(f"inertia_spin = {rng.uniform(1e-4, 0.1):.6g}")
    for _ in range(i % 3):
        lines += [
            "[[payload]]",
            f"mass = {rng.uniform(0.1, 10):.6g}",
            f"inertia = {rng.uniform(0, 0.5):.6g}",
            f"ahead = {rng.uniform(-0.4, 0.4):.6g}",
            f"left = {rng.uniform(-0.3, 0.3):.6g}",
        ]
    return "\n".join(lines) + "\n"


def _toolkit_function(model, name: str):
    """A toolkit function of a robot derived in this process, as export translates it."""
    from derive.export.export import to_casadi
    from derive.export.functions import model_functions

    return to_casadi(next(sp_ for sp_ in model_functions(model) if sp_.name == name))


@pytest.fixture(scope="module")
def random_robots(tmp_path_factory):
    """Three random robot files (spin or not, 0-2 payloads) and their derived models."""
    from derive.model.model import derive_model

    rng = np.random.default_rng(7)
    folder = tmp_path_factory.mktemp("robots")
    out = []
    for i in range(3):
        path = folder / f"random_{i}.toml"
        path.write_text(random_robot_text(rng, i))
        out.append((path, derive_model(str(path))))
    return out


@pytest.mark.slow
def test_random_robots_forward_dynamics_match_kane(random_robots):
    for path, model in random_robots:
        vals, spin, payloads, p = _robot_values(path)
        assert (model.full is not None) == ("inertia_spin" in path.read_text())
        kane = kane_forward_dynamics(vals, spin, payloads)
        fd = _toolkit_function(model, "forward_dynamics")
        worst = _agree(fd, kane, p, np.random.default_rng(11))
        assert worst < TOL, f"{path.name}: max relative difference {worst:.3g}"


# --------------------------------------------------------------------------------------
# Properties of every robot's model (P1, P2, A S = 0, energy balance)
# --------------------------------------------------------------------------------------
def _property_checks(model) -> None:
    zero = sp.zeros
    if model.full is not None:
        assert (model.full.A * model.full.S).applyfunc(sp.simplify) == zero(3, 2)
    assert (model.A * model.S).applyfunc(sp.simplify) == zero(1, 2)
    skew = (model.Mbardot - model.Cbar - model.Cbar.T).applyfunc(sp.simplify)
    assert skew == zero(2, 2)  # dMbar/dt - 2 Cbar skew  <=>  dMbar/dt = Cbar + Cbar^T
    assert (model.Mbar - model.Mbar.T).applyfunc(sp.simplify) == zero(2, 2)
    from derive.checker.robot_claims import energy_rate

    V = sp.Matrix(sp.symbols("v omega", real=True))
    tau = sp.Matrix(sp.symbols("tau_r tau_l", real=True))
    power = (V.T * model.Bbar * tau)[0]
    assert sp.simplify(energy_rate(model)[0] - power) == 0
    assert sp.simplify(power) != 0  # the torques do work: the balance is not 0 = 0
    rng = np.random.default_rng(3)
    f = sp.lambdify(list(model.p) + [sp.Symbol("phi", real=True)], model.Mbar, "numpy")
    for _ in range(20):
        vals = [abs(rng.normal(1, 0.5)) + 1e-3 for _ in model.p]
        assert np.linalg.eigvalsh(np.array(f(*vals, rng.uniform(-3, 3)), float)).min() > 0


@pytest.mark.slow
def test_properties_of_random_robots(random_robots):
    for _, model in random_robots:
        _property_checks(model)


@pytest.mark.parametrize("name", builtin_robots())
def test_properties_of_builtin_robots_numeric(name):
    """On the generated functions: Mbar SPD, skew-symmetry, A S = 0 and the energy balance."""
    rd = wmr_sym.load("reduced_dynamics", robot=name)
    fd = wmr_sym.load("forward_dynamics", robot=name)
    kin = wmr_sym.load("kinematics", robot=name)
    con = wmr_sym.load("constraint", robot=name)
    p = np.array(list(wmr_sym.parameters(name).values()))
    rng = np.random.default_rng(5)
    for q, V, tau in _states(rng, 10):
        Mbar, Cbar, Bbar = (np.array(m) for m in rd(q, V, p))
        assert np.allclose(Mbar, Mbar.T) and np.linalg.eigvalsh(Mbar).min() > 0
        X = rng.normal(size=2)
        # Mbar is constant along the motion here, so P2 says X^T Cbar X = 0
        assert abs(X @ (Cbar + Cbar.T) @ X) < 1e-12 * (1 + np.abs(Cbar).max())
        qdot = np.array(kin(q, V, p)).ravel()
        assert abs(float(con(q, qdot, p))) < 1e-14 * (1 + np.abs(qdot).max())
        Vdot = np.array(fd(q, V, tau, p)).ravel()
        power = V @ Bbar @ tau
        assert math.isclose(V @ Mbar @ Vdot, power, rel_tol=1e-12, abs_tol=1e-12)


@pytest.mark.parametrize("name", builtin_robots())
def test_builtin_robot_claims_hold(name):
    """The model claims P1, P2 and the energy balance as derive recorded them per robot."""
    folder = GENERATED if name == "fareh" else GENERATED / "robots" / name
    claims = {c["id"]: c for c in json.loads((folder / "claims.json").read_text())["claims"]}
    p2 = "eq11" if name == "fareh" else "P2"
    assert claims[p2]["status"] in ("holds", "corrected")
    assert claims["P1"]["status"] in ("holds", "undecided")  # undecided: numeric only
    if name != "fareh":
        assert claims["energy"]["status"] == "holds"


# --------------------------------------------------------------------------------------
# Robot files: data only, one-line errors, named parameters
# --------------------------------------------------------------------------------------
def test_paper_robot_keeps_the_paper_interface():
    assert tuple(wmr_sym.parameters()) == ("m_c", "m_w", "L", "r", "d", "I_c", "I_m")
    assert wmr_sym.parameters("fareh") == wmr_sym.parameters()
    assert wmr_sym.robots()[0] == "fareh" and "fareh_loaded" in wmr_sym.robots()
    loaded = wmr_sym.parameters("fareh_loaded")
    assert list(loaded)[:7] == list(wmr_sym.parameters()) and loaded["I_w"] > 0
    assert {"m_p1", "I_p1", "x_p1", "y_p1"} <= set(loaded)


def test_table_i_lives_in_the_paper_robot_file_only():
    """On the derive side, Table I's numbers appear in derive/robots/fareh.toml only (the
    loaded robot inherits them with base = "fareh")."""
    hits = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "derive").rglob("*")
        if p.is_file() and p.suffix in (".py", ".toml") and "0.0021" in p.read_text()
    ]
    # the claims file records Section V as printed (the paper as data, what the checker
    # compares with); the only robot definition holding Table I is fareh.toml
    assert sorted(hits) == ["derive/claims/fareh.toml", "derive/robots/fareh.toml"]
    assert read_robot(ROBOTS_DIR / "fareh_loaded.toml").defaults["I_m"] == 0.0021


def test_manifest_inputs_in_calling_order_with_names_and_units():
    sig = wmr_sym.signature("dynamic_control_at")
    assert [i["name"] for i in sig["inputs"]] == [
        "q",
        "V",
        "q_r",
        "V_r",
        "Vdot_r",
        "k",
        "K",
        "p",
        "a",
    ]
    fn = wmr_sym.load("dynamic_control_at")
    assert [fn.name_in(i) for i in range(fn.n_in())] == [i["name"] for i in sig["inputs"]]
    p = next(i for i in sig["inputs"] if i["name"] == "p")
    assert p["elements"] == list(wmr_sym.parameters()) and p["units"][0] == "kg"
    assert sig["outputs"] == [
        {"name": "tau", "shape": [2, 1], "elements": ["tau_r", "tau_l"], "units": ["N m", "N m"]}
    ]
    sig2 = wmr_sym.signature("forward_dynamics", robot="fareh_loaded")
    p2 = next(i for i in sig2["inputs"] if i["name"] == "p")
    assert p2["elements"] == list(wmr_sym.parameters("fareh_loaded"))
    for entry in (sig, sig2):
        for io in entry["inputs"] + entry["outputs"]:
            assert len(io["elements"]) == len(io["units"]) == io["shape"][0] * io["shape"][1]


BASE = (
    'name = "t"\n[platform]\nmass = 2.0\ninertia = 0.01\naxle_ahead = 0.02\n'
    "[wheels]\nradius = 0.04\nhalf_track = 0.1\nmass = 0.3\ninertia_diameter = 0.002\n"
)


@pytest.mark.parametrize(
    "text, expected",
    [
        (BASE.replace("mass = 2.0", "mass = -2.0"), "platform.mass = -2.0: must be > 0"),
        (
            BASE.replace("radius = 0.04", 'radius = "big"'),
            "wheels.radius = 'big': must be a number",
        ),
        (BASE.replace("half_track = 0.1\n", ""), "wheels.half_track: missing"),
        (BASE + "colour = 3\n", "wheels.colour = 3: unknown field"),
        ("colour = 1\n" + BASE, "colour = 1: unknown top-level field"),
        (BASE + "inertia_spin = -1.0\n", "wheels.inertia_spin = -1.0: must be >= 0"),
        (
            BASE + "[[payload]]\nmass = 1.0\ninertia = 0.1\nahead = 0.0\n",
            "payload[1].left: missing",
        ),
        (
            BASE + "[[payload]]\nmass = 1.0\ninertia = 0.1\nahead = inf\nleft = 0\n",
            "payload[1].ahead = inf: must be a finite number",
        ),
        (BASE.replace("[platform]", "[platform\n"), "malformed TOML"),
        (BASE.replace('name = "t"', 'name = "../x"'), "name = '../x'"),
    ],
)
def test_bad_robot_file_is_one_line_naming_field_and_value(tmp_path, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(RobotFileError) as info:
        read_robot(path)
    assert expected in str(info.value) and "\n" not in str(info.value)
    out = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", str(path), "--out", str(tmp_path / "o")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert expected in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_robot_file_is_data_only(tmp_path):
    """Reading a robot file runs no code: a Python payload is a malformed TOML."""
    path = tmp_path / "evil.toml"
    path.write_text('__import__("os").system("touch PWNED")\n')
    with pytest.raises(RobotFileError, match="malformed TOML"):
        read_robot(path)
    assert not (tmp_path / "PWNED").exists() and not Path("PWNED").exists()


def test_unknown_robot_is_one_line(tmp_path):
    with pytest.raises(wmr_sym.RobotError) as info:
        wmr_sym.load("forward_dynamics", robot="no_such_robot")
    assert "no_such_robot" in str(info.value) and "fareh" in str(info.value)
    with pytest.raises(wmr_sym.RobotError):
        wmr_sym.parameters(robot=str(tmp_path))  # a folder without a manifest


@pytest.mark.slow
def test_user_robot_one_command_then_load(tmp_path):
    """`python -m derive --robot FILE --out DIR` writes a folder the runtime loads by path."""
    src = tmp_path / "mine.toml"
    src.write_text(BASE.replace('"t"', '"mine"') + "inertia_spin = 0.0005\n")
    out = tmp_path / "mine"
    run = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", str(src), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert (out / "c" / "wmr_controller.c").is_file() and (out / "claims.json").is_file()
    params = wmr_sym.parameters(robot=out)
    assert list(params) == ["m_c", "m_w", "L", "r", "d", "I_c", "I_m", "I_w"]
    fd = wmr_sym.load("forward_dynamics", robot=str(out))
    vals, spin, payloads, p = _robot_values(src)
    kane = kane_forward_dynamics(vals, spin, payloads)
    assert _agree(fd, kane, p, np.random.default_rng(2), n=4) < TOL
    check = subprocess.run(
        [sys.executable, "-m", "derive", "--robot", str(src), "--out", str(out), "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert check.returncode == 0, check.stderr


def test_readme_robot_example_is_a_valid_robot_file(tmp_path):
    import re

    section = (ROOT / "docs" / "tutorials" / "03-robots.md").read_text()
    block = re.search(r"cat > myrobot.toml <<'EOF'\n(.*?\n)EOF\n", section, re.S).group(1)
    path = tmp_path / "myrobot.toml"
    path.write_text(block)
    rb = read_robot(path)
    assert rb.name == "myrobot" and rb.spin is not None and len(rb.payloads) == 1
    assert rb.names == (
        "m_c",
        "m_w",
        "L",
        "r",
        "d",
        "I_c",
        "I_m",
        "I_w",
        "m_p1",
        "I_p1",
        "x_p1",
        "y_p1",
    )


@pytest.mark.parametrize("name", builtin_robots())
def test_manifest_matches_every_functions_calling_convention(name):
    """For every function of every robot, the manifest's inputs and outputs are the
    function's own, in its calling order and with its shapes."""
    man = wmr_sym.manifest(name)
    for fname, entry in man["functions"].items():
        fn = wmr_sym.load(fname, robot=name)
        assert [i["name"] for i in entry["inputs"]] == [fn.name_in(i) for i in range(fn.n_in())]
        assert [o["name"] for o in entry["outputs"]] == [fn.name_out(i) for i in range(fn.n_out())]
        for i, io in enumerate(entry["inputs"]):
            assert tuple(io["shape"]) == fn.size_in(i)
        for i, io in enumerate(entry["outputs"]):
            assert tuple(io["shape"]) == fn.size_out(i)
    assert [q["name"] for q in man["robot"]["parameters"]] == list(wmr_sym.parameters(name))


def test_base_inherits_field_by_field_and_refuses_circles(tmp_path):
    (tmp_path / "a.toml").write_text('base = "fareh"\n[wheels]\nradius = 0.05\n')
    rb = read_robot(tmp_path / "a.toml")
    assert rb.name == "a" and rb.defaults["r"] == 0.05 and rb.defaults["L"] == 0.1
    (tmp_path / "b.toml").write_text('base = "c.toml"\n')
    (tmp_path / "c.toml").write_text('base = "b.toml"\n')
    with pytest.raises(RobotFileError, match="inherit in a circle"):
        read_robot(tmp_path / "b.toml")
    (tmp_path / "d.toml").write_text('base = "nope"\n')
    with pytest.raises(RobotFileError, match="base = 'nope': no such built-in robot or file"):
        read_robot(tmp_path / "d.toml")


def test_paper_layout_constant_is_the_manifests():
    from wmr_sym.loop.scenario import TABLE_I

    assert wmr_sym.PARAM_NAMES == tuple(wmr_sym.parameters()) == tuple(TABLE_I)
