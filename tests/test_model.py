"""The model: generated code vs SymPy, vs an independent numeric model, and its properties.

The independent model below is written from the physics only (it imports nothing from
derive/ or the generated code): rigid-body velocities of the platform and wheels, the
kinetic energy, Lagrange's equations with a multiplier for the no-side-slip constraint,
all derivatives taken numerically by the complex step (exact to rounding).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import wmr_sym
from derive.algebra import symbols as s
from tests.conftest import rk4_step

N_POINTS = 50
EPS = 1e-30  # complex-step size


def _dm(x) -> np.ndarray:
    return np.array(x, dtype=float)


def _assert_close(got, want, rtol):
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    scale = max(1.0, float(np.abs(want).max()))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale)


# --------------------------------------------------------------------------------------
# Generated functions vs the SymPy expressions they were exported from
# --------------------------------------------------------------------------------------
def _sympy_reference(model):
    """name -> (input names, input symbols, output expressions), written out independently."""
    q, V, p, tau, qdot = s.q, s.V, s.p, s.tau, s.qdot
    return {
        "kinematics": (("q", "V", "p"), (q, V, p), [model.S * V]),
        "wheel_speeds": (("V", "p"), (V, p), [model.H * V]),
        "mass_matrix": (("q", "p"), (q, p), [model.M]),
        "reduced_dynamics": (("q", "V", "p"), (q, V, p), [model.Mbar, model.Cbar, model.Bbar]),
        "forward_dynamics": (("q", "V", "tau", "p"), (q, V, tau, p), [model.Vdot]),
        "constraint": (("q", "qdot", "p"), (q, qdot, p), [model.A * qdot]),
    }


@pytest.mark.parametrize(
    "name",
    [
        "kinematics",
        "wheel_speeds",
        "mass_matrix",
        "reduced_dynamics",
        "forward_dynamics",
        "constraint",
    ],
)
def test_generated_matches_sympy(name, model, sampler):
    in_names, in_syms, outs = _sympy_reference(model)[name]
    fn = wmr_sym.load(name)
    assert tuple(fn.name_in()) == in_names
    assert fn.n_out() == len(outs)
    flat_syms = [sym for group in in_syms for sym in group]
    lam = [sp.lambdify(flat_syms, out, modules="numpy") for out in outs]
    draw = {
        "q": sampler.q,
        "V": sampler.V,
        "p": sampler.p,
        "tau": sampler.tau,
        "qdot": sampler.qdot,
    }
    for _ in range(N_POINTS):
        args = [draw[n]() for n in in_names]
        got = fn(*args)
        got = got if isinstance(got, tuple) else (got,)
        flat_args = np.concatenate(args)
        for out_i, (g, f) in enumerate(zip(got, lam, strict=True)):
            want = np.array(f(*flat_args), dtype=float)
            assert _dm(g).shape == want.shape, (name, out_i)
            _assert_close(_dm(g), want, 1e-12)


# --------------------------------------------------------------------------------------
# An independent numeric model from the physics
# --------------------------------------------------------------------------------------
def heading(phi):
    return np.array([np.cos(phi), np.sin(phi)])


def left_normal(phi):
    return np.array([-np.sin(phi), np.cos(phi)])


def cross(w, rel):
    """Planar omega x r for a rotation rate w about the vertical."""
    return w * np.array([-rel[1], rel[0]])


def body_points(q, p):
    """Positions of C_c, C_0, right wheel centre, left wheel centre."""
    m_c, m_w, L, r, d, I_c, I_m = p
    cc = np.array([q[0], q[1]])
    c0 = cc + d * heading(q[2])  # the axle midpoint lies d ahead of C_c
    return cc, c0, c0 - L * left_normal(q[2]), c0 + L * left_normal(q[2])


def body_velocities(q, qdot, p):
    """Velocities of the same points by rigid-body kinematics v_P = v_Cc + w x (P - C_c)."""
    pts = body_points(q, p)
    return [qdot[:2] + cross(qdot[2], pt - pts[0]) for pt in pts]


def _sq(u):
    return u[0] * u[0] + u[1] * u[1]  # analytic in complex arguments (complex step)


def kinetic_energy(q, qdot, p):
    m_c, m_w, L, r, d, I_c, I_m = p
    v_cc, _, v_r, v_l = body_velocities(q, qdot, p)
    w = qdot[2]
    return (
        0.5 * m_c * _sq(v_cc)
        + 0.5 * I_c * w * w
        + 0.5 * m_w * (_sq(v_r) + _sq(v_l))
        + 2 * 0.5 * I_m * w * w  # each wheel turns with the platform about a vertical diameter
    )


def mass_matrix_num(q, p):
    """Hessian of the quadratic form T in qdot, by polarization (exact for a quadratic)."""
    e = np.eye(3)
    M = np.empty((3, 3), dtype=np.result_type(q, float))
    for i in range(3):
        M[i, i] = 2 * kinetic_energy(q, e[i], p)
        for j in range(i):
            M[i, j] = M[j, i] = (
                kinetic_energy(q, e[i] + e[j], p)
                - kinetic_energy(q, e[i], p)
                - kinetic_energy(q, e[j], p)
            )
    return M


def complex_step(f, x, direction):
    """Directional derivative of f at x along direction, exact to rounding."""
    return np.imag(f(x + 1j * EPS * np.asarray(direction))) / EPS


def constraint_row(q, p):
    """a(q): lateral velocity of C_0 is a(q) qdot (no side slip: a qdot = 0)."""
    e = np.eye(3)
    return np.array([left_normal(q[2]) @ body_velocities(q, e[k], p)[1] for k in range(3)])


def generalized_forces(q, p, tau):
    """Virtual power of the forces tau_i / r along the heading at the two wheels."""
    e = np.eye(3)
    f_r, f_l = (tau[0] / p[3]) * heading(q[2]), (tau[1] / p[3]) * heading(q[2])
    out = []
    for k in range(3):
        _, _, v_r, v_l = body_velocities(q, e[k], p)
        out.append(f_r @ v_r + f_l @ v_l)
    return np.array(out)


def christoffel(q, qdot, p):
    dM = [complex_step(lambda z: mass_matrix_num(z, p), q, np.eye(3)[i]) for i in range(3)]
    C = np.zeros((3, 3))
    for k in range(3):
        for j in range(3):
            C[k, j] = sum(
                0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * qdot[i] for i in range(3)
            )
    return C


def qdot_from_V(q, V, p):
    """C_0 moves along the heading at v; C_c = C_0 - d h, so v_Cc = v h + w x (C_c - C_0)."""
    cc, c0, _, _ = body_points(q, p)
    v_cc = V[0] * heading(q[2]) + cross(V[1], cc - c0)
    return np.array([v_cc[0], v_cc[1], V[1]])


def S_num(q, p):
    return np.column_stack([qdot_from_V(q, e, p) for e in np.eye(2)])


def qddot_lagrange(q, qdot, tau, p):
    """Solve [M a^T; a 0][qddot; lambda] = [Q - Mdot qdot + dT/dq; -adot qdot]."""
    M = mass_matrix_num(q, p)
    Mdot = complex_step(lambda z: mass_matrix_num(z, p), q, qdot)
    dTdq = np.array([complex_step(lambda z: kinetic_energy(z, qdot, p), q, e) for e in np.eye(3)])
    a = constraint_row(q, p)
    adot = complex_step(lambda z: constraint_row(z, p), q, qdot)
    kkt = np.zeros((4, 4))
    kkt[:3, :3], kkt[:3, 3], kkt[3, :3] = M, a, a
    rhs = np.concatenate([generalized_forces(q, p, tau) - Mdot @ qdot + dTdq, [-adot @ qdot]])
    return np.linalg.solve(kkt, rhs)[:3]


def Vdot_independent(q, V, tau, p):
    """v = h . v_C0, so vdot = h . a_C0 (v_C0 is along h) with a_C0 = a_Cc + d phidd n - d phid^2 h."""
    d = p[4]
    qdot = qdot_from_V(q, V, p)
    qdd = qddot_lagrange(q, qdot, tau, p)
    a_c0 = qdd[:2] + d * qdd[2] * left_normal(q[2]) - d * qdot[2] ** 2 * heading(q[2])
    return np.array([heading(q[2]) @ a_c0, qdd[2]])


def test_independent_model_is_consistent(sampler):
    """Sanity of the test's own model: the constraint holds along qdot_from_V and is kept."""
    for _ in range(10):
        q, V, tau, p = sampler.q(), sampler.V(), sampler.tau(), sampler.p()
        qdot = qdot_from_V(q, V, p)
        assert abs(constraint_row(q, p) @ qdot) < 1e-12
        # the constraint acceleration: d/dt (a qdot) = 0 along the solution
        qdd = qddot_lagrange(q, qdot, tau, p)
        adot = complex_step(lambda z, p=p: constraint_row(z, p), q, qdot)
        assert abs(constraint_row(q, p) @ qdd + adot @ qdot) < 1e-10
        # the forward speed of C_0 is v
        assert heading(q[2]) @ body_velocities(q, qdot, p)[1] == pytest.approx(V[0], abs=1e-12)


def test_forward_dynamics_matches_lagrange(sampler):
    fd = wmr_sym.load("forward_dynamics")
    for _ in range(N_POINTS):
        q, V, tau, p = sampler.q(), sampler.V(), sampler.tau(), sampler.p()
        _assert_close(_dm(fd(q, V, tau, p)).ravel(), Vdot_independent(q, V, tau, p), 1e-9)


def test_kinematics_matches_rigid_body(sampler):
    kin = wmr_sym.load("kinematics")
    for _ in range(N_POINTS):
        q, V, p = sampler.q(), sampler.V(), sampler.p()
        _assert_close(_dm(kin(q, V, p)).ravel(), qdot_from_V(q, V, p), 1e-9)


def test_wheel_speeds_right_first(sampler):
    """Rolling without slip: omega_i = (h . v_wheel_i) / r, right wheel (at C_0 - L n) first."""
    ws = wmr_sym.load("wheel_speeds")
    for _ in range(N_POINTS):
        q, V, p = sampler.q(), sampler.V(), sampler.p()
        _, _, v_r, v_l = body_velocities(q, qdot_from_V(q, V, p), p)
        want = np.array([heading(q[2]) @ v_r, heading(q[2]) @ v_l]) / p[3]
        _assert_close(_dm(ws(V, p)).ravel(), want, 1e-9)
        L, r = p[2], p[3]
        _assert_close(want, [(V[0] + L * V[1]) / r, (V[0] - L * V[1]) / r], 1e-12)


def test_mass_matrix_matches_kinetic_energy(sampler):
    mm = wmr_sym.load("mass_matrix")
    for _ in range(N_POINTS):
        q, p = sampler.q(), sampler.p()
        _assert_close(_dm(mm(q, p)), mass_matrix_num(q, p), 1e-9)


def test_constraint_is_lateral_slip_of_axle_midpoint(sampler):
    """residual = A qdot with the paper's sign, A^T = [sin, -cos, -d]: minus n . v_C0."""
    con = wmr_sym.load("constraint")
    for _ in range(N_POINTS):
        q, qdot, p = sampler.q(), sampler.qdot(), sampler.p()
        lateral = left_normal(q[2]) @ body_velocities(q, qdot, p)[1]
        _assert_close(_dm(con(q, qdot, p)).ravel(), [-lateral], 1e-9)


def test_reduced_dynamics_matches_projection(sampler):
    """Mbar = S^T M S, Cbar = S^T M Sdot + S^T C S, Bbar = S^T B from the numeric model."""
    rd = wmr_sym.load("reduced_dynamics")
    for _ in range(N_POINTS):
        q, V, tau, p = sampler.q(), sampler.V(), sampler.tau(), sampler.p()
        qdot = qdot_from_V(q, V, p)
        S = S_num(q, p)
        Sdot = complex_step(lambda z, p=p: S_num(z, p), q, qdot)
        M = mass_matrix_num(q, p)
        B = np.column_stack([generalized_forces(q, p, e) for e in np.eye(2)])
        Mbar, Cbar, Bbar = (_dm(x) for x in rd(q, V, p))
        _assert_close(Mbar, S.T @ M @ S, 1e-9)
        _assert_close(Cbar, S.T @ M @ Sdot + S.T @ christoffel(q, qdot, p) @ S, 1e-9)
        _assert_close(Bbar, S.T @ B, 1e-9)
        # and together they reproduce the Lagrange accelerations: Mbar Vdot + Cbar V = Bbar tau
        _assert_close(Mbar @ Vdot_independent(q, V, tau, p) + Cbar @ V, Bbar @ tau, 1e-9)


# --------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------
def test_S_spans_null_space_of_A_symbolic(model):
    AS = (model.A * model.S).applyfunc(sp.simplify)
    assert AS.shape == (1, 2)
    assert AS.is_zero_matrix
    assert model.S.rank() == 2  # a basis, not just any null vectors
    # eq (5) form: S_W H = S, i.e. the wheel-rate basis describes the same motion
    assert (model.S_W * model.H - model.S).applyfunc(sp.simplify).is_zero_matrix


def test_S_spans_null_space_of_A_numeric(sampler):
    kin, con = wmr_sym.load("kinematics"), wmr_sym.load("constraint")
    for _ in range(N_POINTS):
        q, V, p = sampler.q(), sampler.V(), sampler.p()
        assert abs(float(con(q, kin(q, V, p), p))) < 1e-12 * (1 + np.abs(V).max() * p.max())
        # a velocity that violates the constraint is seen: sideways motion of C_0
        side = np.array([*left_normal(q[2]), 0.0])
        assert abs(float(con(q, side, p))) == pytest.approx(1.0, rel=1e-12)


def test_mass_matrices_symmetric_positive_definite(sampler):
    mm, rd = wmr_sym.load("mass_matrix"), wmr_sym.load("reduced_dynamics")
    for _ in range(N_POINTS):
        q, V, p = sampler.q(), sampler.V(), sampler.p()
        for mat in (_dm(mm(q, p)), _dm(rd(q, V, p)[0])):
            np.testing.assert_allclose(mat, mat.T, rtol=0, atol=1e-14 * np.abs(mat).max())
            assert np.linalg.eigvalsh(mat).min() > 0


def test_energy_balance_numeric(sampler):
    """d/dt (1/2 V^T Mbar V) = V^T Bbar tau pointwise, and along an RK4 trajectory."""
    kin, rd, fd = (wmr_sym.load(n) for n in ("kinematics", "reduced_dynamics", "forward_dynamics"))
    for _ in range(N_POINTS):
        q, V, tau, p = sampler.q(), sampler.V(), sampler.tau(), sampler.p()
        Mbar, _, Bbar = (_dm(x) for x in rd(q, V, p))
        qdot = _dm(kin(q, V, p)).ravel()
        h = 1e-6
        Mbar_dot = (_dm(rd(q + h * qdot, V, p)[0]) - _dm(rd(q - h * qdot, V, p)[0])) / (2 * h)
        Vdot = _dm(fd(q, V, tau, p)).ravel()
        power = V @ Bbar @ tau
        dE = V @ Mbar @ Vdot + 0.5 * V @ Mbar_dot @ V
        assert dE == pytest.approx(power, rel=1e-7, abs=1e-7 * (1 + abs(V @ Mbar @ Vdot)))

    # along a trajectory with time-varying torques: E(T) - E(0) = integral of the power
    p = sampler.p()
    p[4] = 0.3  # a sizeable d, so Cbar matters

    def tau_of(t):
        return np.array([np.sin(3 * t), 0.5 * np.cos(2 * t) - 0.2]) * 0.05

    def rhs(t, x):
        q, V = x[:3], x[3:5]
        Bbar = _dm(rd(q, V, p)[2])
        return np.concatenate(
            [_dm(kin(q, V, p)).ravel(), _dm(fd(q, V, tau_of(t), p)).ravel(), [V @ Bbar @ tau_of(t)]]
        )

    def energy(x):
        return 0.5 * x[3:5] @ _dm(rd(x[:3], x[3:5], p)[0]) @ x[3:5]

    x = np.array([0.1, -0.2, 0.3, 0.5, 1.5, 0.0])
    e0, dt = energy(x), 2e-3
    for i in range(1000):
        t = i * dt
        x = rk4_step(rhs, t, x, dt)
    assert abs(x[5]) > 1e-3  # the torques did work: the check below is not 0 = 0
    assert energy(x) - e0 == pytest.approx(x[5], rel=1e-8, abs=1e-10)


def test_energy_balance_symbolic(model):
    E = (s.V.T * model.Mbar * s.V)[0] / 2
    rates = {**s.Q_RATES}
    dE = s.time_derivative(E, rates)
    along = dE.subs(model.kinematics).subs(dict(zip(s.Vdot, model.Vdot, strict=True)))
    power = (s.V.T * model.Bbar * s.tau)[0]
    assert sp.simplify(along - power) == 0
    # the check is not vacuous: with the wheel labels swapped in Vdot it breaks
    swapped = model.Vdot.subs({s.tau_r: s.tau_l, s.tau_l: s.tau_r}, simultaneous=True)
    wrong = dE.subs(model.kinematics).subs(dict(zip(s.Vdot, swapped, strict=True)))
    assert sp.simplify(wrong - power) != 0
    # P2 in its correct form: dMbar/dt = Cbar + Cbar^T along the motion
    Mbar_dot = s.time_derivative(model.Mbar, rates).subs(model.kinematics)
    assert (Mbar_dot - model.Cbar - model.Cbar.T).applyfunc(sp.simplify).is_zero_matrix


# --------------------------------------------------------------------------------------
# The robot route: the paper's interface, and the wheel-angle route with zero spin
# --------------------------------------------------------------------------------------
def test_paper_model_keeps_its_fields_and_parameters(model):
    """derive_model() is the paper's robot: its fields, the objects derived on first use,
    p of Table I's order."""
    import dataclasses

    from derive.model.model import LAZY_OBJECTS

    names = [f.name for f in dataclasses.fields(model)]
    assert names == [
        "T", "M", "C", "Cqdot", "G", "A", "B", "S", "Sdot", "H", "S_W",
        "Mbar", "Cbar", "Bbar", "Vdot",
    ]  # fmt: skip
    assert LAZY_OBJECTS == ("C", "Cqdot", "B", "Sdot", "S_W")  # derived on first use
    assert model.p == s.p and model.full is None and model.robot.name == "fareh"


def test_objects_derived_on_first_use_wait_for_it():
    """A spin robot's C, B, Sdot, Cqdot, S_W wait for their first use (its exports and model
    claims read none of them); every_object derives them, C as M's Christoffel matrix."""
    import dataclasses

    from derive.model.control import control_for
    from derive.model.model import LAZY_OBJECTS, christoffel_matrix, model_of
    from derive.model.robot import robot
    from derive.pipeline.pipeline import export_files

    m = model_of(robot("fareh_loaded"))
    export_files(m, control_for(m))
    derived = {f"_{name}" for name in LAZY_OBJECTS}  # where a derived field keeps its value
    assert not set(vars(m)) & derived
    assert m.every_object() is m and derived <= set(vars(m))
    assert m.C == christoffel_matrix(m.M) and m.Cqdot.shape == (3, 1)
    # a copy keeps the original's objects, as for any field (the checker's tests change one)
    wrong = dataclasses.replace(m, M=2 * m.M)
    assert wrong.C == m.C and wrong.S_W == m.S_W


def test_wheel_angle_route_with_zero_spin_is_the_paper_model(model):
    """The full model (wheel angles as coordinates, torques on the wheel angles) projected
    on S_f = [S; H] gives the paper's Mbar, Cbar, Bbar when I_w = 0: the two routes agree."""
    from derive.model.model import full_model, reduced_full

    full = full_model(model.T, model.S, model.H, s.I_w)
    Mbar, Cbar, Bbar = reduced_full(full)
    spin = {s.I_w: 0}
    for got, want in ((Mbar, model.Mbar), (Cbar, model.Cbar), (Bbar, model.Bbar)):
        assert (got.subs(spin) - want).applyfunc(sp.simplify) == sp.zeros(2, 2)
    # and the spin adds H^T diag(I_w, I_w) H to Mbar: 2 I_w / r^2 and 2 I_w L^2 / r^2
    extra = (Mbar - model.Mbar).applyfunc(sp.simplify)
    assert extra == sp.diag(2 * s.I_w / s.r**2, 2 * s.I_w * s.L**2 / s.r**2)
    assert (full.A * full.S).applyfunc(sp.simplify) == sp.zeros(3, 2)


def test_the_paper_model_is_derived_once_however_it_is_asked_for():
    """derive_model() and derive_model(None) are the same cached model (the paper's pipeline
    asks for both: its own model and derive_control's)."""
    from derive.model.control import derive_control
    from derive.model.model import derive_model

    assert derive_model() is derive_model(None)
    assert derive_control() is derive_control()


def test_time_derivative_and_jacobian_by_diff_are_sympys_expressions(model):
    """time_derivative and symbols.jacobian differentiate by derive.algebra.symbols.diff:
    sp.diff's very expression (same tree) on the model's and the control laws' entries, for
    every coordinate, rate and error variable; a non-symbol variable goes to SymPy."""
    from derive.algebra.symbols import _jacobian, diff, jacobian
    from derive.model.control import derive_control

    ctrl = derive_control()
    corpus = [*model.Mbar, *model.Cbar, *model.S, *ctrl.edot_at, *ctrl.V_c, ctrl.W]
    corpus += [*ctrl.Vdot_c_at[:1], *ctrl.tau_bar_comp_at[:1]]
    variables = [*s.q, *s.qdot, *s.V, *s.e, *s.q_r, s.v_r, s.omega_r, s.a]
    for e in corpus:
        for x in variables:
            assert sp.srepr(diff(e, x)) == sp.srepr(sp.diff(e, x)), (e, x)
    f = sp.Matrix(ctrl.edot_at)
    assert jacobian(f, s.e) == f.jacobian(s.e) and jacobian(f, s.V) == f.jacobian(s.V)
    g = sp.Function("g")(s.x)
    _jacobian.cache_clear()
    assert jacobian(sp.Matrix([g**2]), [g]) == sp.Matrix([[2 * g]])
