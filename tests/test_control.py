"""The exported controllers: generated code vs SymPy, exact rates, (19), and the Lyapunov loops.

The closed-loop checks below use only the generated CasADi functions: a Lyapunov function
is differentiated along the closed-loop vector field by CasADi's forward AD (``jtimes``),
with the plant from ``kinematics`` and ``forward_dynamics`` and the reference a unicycle.
:func:`closed_loop_rate` is shared with ``test_claims.py``.
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import wmr_sym
from derive.algebra import symbols as s
from derive.export.codegen_c import CONTROLLER_FUNCTIONS
from tests.conftest import rk4_step

N_POINTS = 30

#: The SymPy symbols of each named input of the generated functions.
INPUT_SYMBOLS = {
    "q": s.q,
    "V": s.V,
    "q_r": s.q_r,
    "V_r": s.V_r,
    "Vdot_r": s.Vdot_r,
    "k": s.k,
    "K": s.K,
    "p": s.p,
    "a": sp.Matrix([s.a]),
    "e": s.e,
    "z": s.z,
}


@pytest.fixture(scope="module")
def ctrl():
    from derive.model.control import derive_control

    return derive_control()


def _flat(x) -> np.ndarray:
    return np.asarray(x, dtype=float).reshape(-1)


def _assert_close(got, want, rtol=1e-12):
    got, want = _flat(got), _flat(want)
    assert got.shape == want.shape
    scale = max(1.0, float(np.abs(want).max()))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale)


def _lam(names: tuple[str, ...], expr):
    """Numeric function of named vector inputs (a dict) evaluating a SymPy matrix."""
    syms = [t for n in names for t in INPUT_SYMBOLS[n]]
    f = sp.lambdify(syms, sp.Matrix(expr), modules="numpy")
    return lambda vals: _flat(f(*np.concatenate([_flat(vals[n]) for n in names])))


def draw_inputs(rng: np.random.Generator, sampler, names) -> dict[str, np.ndarray]:
    """Seeded random values for the named inputs (gains positive, the rest signed)."""
    p = sampler.p()
    draw = {
        "q": sampler.q,
        "V": sampler.V,
        "q_r": sampler.q,
        "V_r": lambda: rng.uniform(-2, 2, 2),
        "Vdot_r": lambda: rng.uniform(-2, 2, 2),
        "k": lambda: rng.uniform(0.2, 3, 3),
        "K": lambda: rng.uniform(0.2, 3, 2),
        "p": lambda: p,
        "a": lambda: np.array([rng.uniform(-1.5, 1.5) * p[4]]),
        "e": lambda: rng.uniform(-2, 2, 3),
        "z": lambda: rng.uniform(-2, 2, 2),
    }
    return {n: draw[n]() for n in names}


# --------------------------------------------------------------------------------------
# Generated functions vs the SymPy expressions, composed numerically
# --------------------------------------------------------------------------------------
def _references(model, ctrl):
    """name -> function(inputs) -> {output: value}, from the SymPy objects of derive.model.control."""
    from derive.model.control import tracked_point, tracking_error

    track = _lam(("q", "a"), tracked_point(s.q, s.a))
    err = _lam(("q", "q_r"), tracking_error(s.q, s.q_r))
    V_c = _lam(("e", "V_r", "k"), ctrl.V_c)
    rate = _lam(("e", "V", "V_r", "Vdot_r", "k", "p", "a"), ctrl.Vdot_c_at)
    bbar = _lam(("p",), model.Bbar)
    taubar = {
        name: _lam(("e", "q", "V", "V_r", "Vdot_r", "k", "K", "p", "a"), expr)
        for name, expr in (("dynamic", ctrl.tau_bar_at), ("composite", ctrl.tau_bar_comp_at))
    }
    W = _lam(("e", "k"), sp.Matrix([ctrl.W]))
    Vz = _lam(("z", "q", "p"), sp.Matrix([ctrl.Vz]))

    def at(x):
        return {**x, "a": x.get("a", np.zeros(1))}

    def error_at(x):
        x = at(x)
        return err({"q": track({"q": x["q"], "a": x["a"]}), "q_r": x["q_r"]})

    def torque(kind):
        def f(x):
            x = at(x)
            tb = taubar[kind]({**x, "e": error_at(x)})
            return {"tau": np.linalg.solve(bbar(x).reshape(2, 2), tb)}

        return f

    out = {
        "tracking_error": lambda x: {"e": err(x)},
        "tracked_point": lambda x: {"q_P": track(x)},
        "kinematic_control": lambda x: {"V_c": V_c(x)},
        "kinematic_control_rate": lambda x: {"Vdot_c": rate(at(x))},
        "kinematic_control_rate_at": lambda x: {"Vdot_c": rate(x)},
        "lyapunov": lambda x: {"W": W(x), "Vz": Vz(x), "Wc": W(x) + Vz(x)},
    }
    for kind in ("dynamic", "composite"):
        out[f"{kind}_control"] = out[f"{kind}_control_at"] = torque(kind)
    return out


CONTROLLERS = (*CONTROLLER_FUNCTIONS, "lyapunov")


@pytest.fixture(scope="module")
def references(model, ctrl):
    return _references(model, ctrl)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_generated_controller_matches_sympy(name, references, sampler):
    fn = wmr_sym.load(name)
    ref = references[name]
    rng = sampler.rng
    for _ in range(N_POINTS):
        x = draw_inputs(rng, sampler, fn.name_in())
        got = fn(**x)
        want = ref(x)
        assert set(got) == set(want)
        for out in want:
            _assert_close(got[out], want[out])


def test_at_variants_reduce_to_com_at_a_zero(sampler):
    """The _at functions with a = 0 are the plain ones (tracking C_c)."""
    rng = sampler.rng
    for base in ("kinematic_control_rate", "dynamic_control", "composite_control"):
        plain, at = wmr_sym.load(base), wmr_sym.load(base + "_at")
        for _ in range(5):
            x = draw_inputs(rng, sampler, plain.name_in())
            _assert_close(at(**x, a=0)[at.name_out(0)], plain(**x)[plain.name_out(0)], 1e-14)


# --------------------------------------------------------------------------------------
# kinematic_control_rate is the exact time derivative of kinematic_control
# --------------------------------------------------------------------------------------
def _trajectory(q0, qr0, Vr0, Vdot_r, V0, Vdot, p, dt, steps):
    """RK4 along the open loop: the robot driven by V(t) = V0 + t Vdot, a unicycle reference
    with V_r(t) = V_r0 + t Vdot_r. Returns times and the states (q, q_r, V, V_r)."""
    kin = wmr_sym.load("kinematics")

    def f(t, x):
        q, qr = x[:3], x[3:]
        V, Vr = V0 + t * Vdot, Vr0 + t * Vdot_r
        qd = _flat(kin(q, V, p))
        return np.concatenate([qd, [Vr[0] * np.cos(qr[2]), Vr[0] * np.sin(qr[2]), Vr[1]]])

    x = np.concatenate([q0, qr0])
    xs, ts = [x], [0.0]
    for i in range(steps):
        t = i * dt
        x = rk4_step(f, t, x, dt)
        xs.append(x)
        ts.append(t + dt)
    ts = np.array(ts)
    xs = np.array(xs)
    return ts, xs[:, :3], xs[:, 3:], V0 + ts[:, None] * Vdot, Vr0 + ts[:, None] * Vdot_r


@pytest.mark.parametrize("variant", ["", "_at"])
def test_kinematic_control_rate_is_the_time_derivative(variant, sampler):
    rng = sampler.rng
    err, track = wmr_sym.load("tracking_error"), wmr_sym.load("tracked_point")
    law = wmr_sym.load("kinematic_control")
    rate = wmr_sym.load("kinematic_control_rate" + variant)
    dt, steps = 5e-4, 600  # 0.3 s of trajectory
    checked = 0
    for _ in range(3):
        p = sampler.p()
        a = rng.uniform(-1.5, 1.5) * p[4] if variant else 0.0
        q0 = sampler.q()
        qr0 = q0 + rng.uniform(-1, 1, 3)
        k = rng.uniform(0.2, 3, 3)
        Vr0, Vdot_r = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        V0, Vdot = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        ts, qs, qrs, Vs, Vrs = _trajectory(q0, qr0, Vr0, Vdot_r, V0, Vdot, p, dt, steps)

        def e_at(i, qs=qs, qrs=qrs, a=a):
            return _flat(err(track(qs[i], a), qrs[i]))

        def Vc_at(i, k=k, Vrs=Vrs, e_at=e_at):
            return _flat(law(e_at(i), Vrs[i], k))

        for i in range(1, steps, 100):  # points along the trajectory
            fd = (Vc_at(i + 1) - Vc_at(i - 1)) / (2 * dt)
            args = {"e": e_at(i), "V": Vs[i], "V_r": Vrs[i], "Vdot_r": Vdot_r, "k": k, "p": p}
            exact = _flat(rate(**args, **({"a": a} if variant else {}))["Vdot_c"])
            np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-6)
            checked += 1
    assert checked == 18


def test_k_phi_zero_is_law_14(sampler):
    """kinematic_control with k = [k_x, k_y, 0] is (14): [k_x x~ + v_d cos phi~, omega_d + k_1 v_d y~]."""
    law = wmr_sym.load("kinematic_control")
    rng = sampler.rng
    for _ in range(N_POINTS):
        e, Vr = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 2)
        k_x, k_1 = rng.uniform(0.2, 3, 2)
        want = [k_x * e[0] + Vr[0] * np.cos(e[2]), Vr[1] + k_1 * Vr[0] * e[1]]
        _assert_close(law(e, Vr, [k_x, k_1, 0.0]), want, 1e-14)
        # k_phi adds v_d k_phi sin(phi~) to the turn rate, which (14) does not have
        extra = _flat(law(e, Vr, [k_x, k_1, 0.7]))[1] - want[1]
        _assert_close(extra, 0.7 * Vr[0] * np.sin(e[2]), 1e-12)


# --------------------------------------------------------------------------------------
# (19): Mbar z' + Cbar z + K z = 0 under (18)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["", "_at"])
def test_dynamic_control_gives_eq19(variant, sampler):
    ctrl_fn = wmr_sym.load("dynamic_control" + variant)
    fwd, red = wmr_sym.load("forward_dynamics"), wmr_sym.load("reduced_dynamics")
    err, track = wmr_sym.load("tracking_error"), wmr_sym.load("tracked_point")
    law, rate = wmr_sym.load("kinematic_control"), wmr_sym.load("kinematic_control_rate_at")
    rng = sampler.rng
    for _ in range(N_POINTS):
        x = draw_inputs(rng, sampler, ctrl_fn.name_in())
        a = float(x["a"][0]) if variant else 0.0
        q, V, p, K = x["q"], x["V"], x["p"], x["K"]
        tau = ctrl_fn(**x)["tau"]
        Vdot = _flat(fwd(q, V, tau, p))
        e = err(track(q, a), x["q_r"])
        z = V - _flat(law(e, x["V_r"], x["k"]))
        Vdot_c = _flat(rate(e, V, x["V_r"], x["Vdot_r"], x["k"], p, a))
        Mbar, Cbar, _ = (np.array(m) for m in red(q, V, p))
        lhs = Mbar @ (Vdot - Vdot_c)
        res = lhs + Cbar @ z + np.diag(K) @ z
        scale = 1 + np.abs(lhs).max() + np.abs(np.diag(K) @ z).max()
        assert np.abs(res).max() < 1e-12 * scale


# --------------------------------------------------------------------------------------
# d/dt (W + Vz) along the real loop
# --------------------------------------------------------------------------------------
@cache
def closed_loop_rate(controller: str | None, point: str) -> ca.Function:
    """(q, V, q_r, V_r, Vdot_r, k, K, p, a) -> (Wc, dWc/dt) along a closed loop.

    ``controller``: "dynamic_control" (law 18) or "composite_control" with the real dynamics
    (forward_dynamics), or None for the kinematic loop V = V_c (then Wc = W, z = 0).
    ``point``: "com" uses the plain functions (a ignored), "at" the _at ones with a.
    """
    L = wmr_sym.load
    q, V, q_r = ca.SX.sym("q", 3), ca.SX.sym("V", 2), ca.SX.sym("q_r", 3)
    V_r, Vdot_r = ca.SX.sym("V_r", 2), ca.SX.sym("Vdot_r", 2)
    k, K, p, a = ca.SX.sym("k", 3), ca.SX.sym("K", 2), ca.SX.sym("p", 7), ca.SX.sym("a")
    P = L("tracked_point")(q=q, a=a)["q_P"] if point == "at" else q
    e = L("tracking_error")(q=P, q_r=q_r)["e"]
    V_c = L("kinematic_control")(e=e, V_r=V_r, k=k)["V_c"]
    V_used = V_c if controller is None else V
    Wc = L("lyapunov")(e=e, z=V_used - V_c, q=q, k=k, p=p)["Wc"]
    qr_dot = ca.vertcat(V_r[0] * ca.cos(q_r[2]), V_r[0] * ca.sin(q_r[2]), V_r[1])
    state = [q, q_r, V_r]
    rates = [L("kinematics")(q=q, V=V_used, p=p)["qdot"], qr_dot, Vdot_r]
    if controller is not None:
        name = controller + ("_at" if point == "at" else "")
        args = {"q": q, "V": V, "q_r": q_r, "V_r": V_r, "Vdot_r": Vdot_r, "k": k, "K": K, "p": p}
        tau = L(name)(**args, **({"a": a} if point == "at" else {}))["tau"]
        state.append(V)
        rates.append(L("forward_dynamics")(q=q, V=V, tau=tau, p=p)["Vdot"])
    Wc_dot = ca.jtimes(Wc, ca.vertcat(*state), ca.vertcat(*rates))
    return ca.Function(
        "Wc_rate",
        [q, V, q_r, V_r, Vdot_r, k, K, p, a],
        [Wc, Wc_dot],
        ["q", "V", "q_r", "V_r", "Vdot_r", "k", "K", "p", "a"],
        ["Wc", "Wc_dot"],
    )


def state_from_error(e, z, V_r, k, p, a, q=(0.4, -0.3, 0.6)):
    """A robot pose q and a reference pose q_r with tracking error e at the point a ahead,
    and the actual velocity V = V_c(e) + z."""
    q = np.asarray(q, dtype=float)
    P = _flat(wmr_sym.load("tracked_point")(q, a))
    c, sn = np.cos(q[2]), np.sin(q[2])
    q_r = np.array([P[0] + c * e[0] - sn * e[1], P[1] + sn * e[0] + c * e[1], q[2] + e[2]])
    V = _flat(wmr_sym.load("kinematic_control")(e, V_r, k)) + np.asarray(z, dtype=float)
    return q, q_r, V


def loop_rate(controller, point, *, e, z, V_r, Vdot_r, k, K, p, a=0.0) -> float:
    """d/dt (W + Vz) at the state with tracking error e and velocity error z."""
    q, q_r, V = state_from_error(e, z, V_r, k, p, a if point == "at" else 0.0)
    out = closed_loop_rate(controller, point)(
        q=q, V=V, q_r=q_r, V_r=V_r, Vdot_r=Vdot_r, k=k, K=K, p=p, a=a
    )
    return float(out["Wc_dot"])


def _random_loop_state(rng, sampler, v_r_nonnegative=True):
    p = sampler.p()
    V_r = np.array(
        [rng.uniform(0, 2) if v_r_nonnegative else rng.uniform(-2, 2), rng.uniform(-2, 2)]
    )
    return {
        "e": rng.uniform(-1.5, 1.5, 3),
        "z": rng.uniform(-1.5, 1.5, 2),
        "V_r": V_r,
        "Vdot_r": rng.uniform(-2, 2, 2),
        "k": rng.uniform(0.2, 3, 3),
        "K": rng.uniform(0.2, 3, 2),
        "p": p,
        "a": p[4],  # the axle midpoint C_0
    }


def test_closed_loop_rate_matches_finite_difference(sampler):
    """The AD rate is the slope of W + Vz along a simulated trajectory (checks the helper)."""
    rng = sampler.rng
    x = _random_loop_state(rng, sampler)
    q, q_r, V = state_from_error(x["e"], x["z"], x["V_r"], x["k"], x["p"], x["a"])
    fn = closed_loop_rate("composite_control", "at")
    tau_fn, fwd, kin = (
        wmr_sym.load(n) for n in ("composite_control_at", "forward_dynamics", "kinematics")
    )
    args = {k: x[k] for k in ("Vdot_r", "k", "K", "p", "a")}

    def f(t, y):
        q, V, q_r, V_r = y[:3], y[3:5], y[5:8], y[8:]
        tau = tau_fn(q=q, V=V, q_r=q_r, V_r=V_r, **args)["tau"]
        return np.concatenate(
            [
                _flat(kin(q, V, x["p"])),
                _flat(fwd(q, V, tau, x["p"])),
                [V_r[0] * np.cos(q_r[2]), V_r[0] * np.sin(q_r[2]), V_r[1]],
                x["Vdot_r"],
            ]
        )

    def rk4(y, h):
        k1 = f(0, y)
        k2 = f(0, y + h / 2 * k1)
        k3 = f(0, y + h / 2 * k2)
        k4 = f(0, y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def Wc(y):
        return float(fn(q=y[:3], V=y[3:5], q_r=y[5:8], V_r=y[8:], **args)["Wc"])

    y0 = np.concatenate([q, V, q_r, x["V_r"]])
    h = 1e-4
    fd = (Wc(rk4(y0, h)) - Wc(rk4(y0, -h))) / (2 * h)
    exact = float(fn(q=q, V=V, q_r=q_r, V_r=x["V_r"], **args)["Wc_dot"])
    assert abs(exact - fd) < 1e-6 * (1 + abs(exact))


def test_composite_law_decreases_W_plus_Vz_at_the_axle(sampler):
    """Composite law, tracked point a = d, v_r >= 0: d/dt (W + Vz) <= 0 at every sampled state."""
    rng = sampler.rng
    worst = -np.inf
    for _ in range(200):
        x = _random_loop_state(rng, sampler)
        rate = loop_rate("composite_control", "at", **x)
        worst = max(worst, rate)
        assert rate <= 1e-10, x
    assert worst < 0  # strictly negative at random states (zero only on a thin set)


def test_law_18_does_not_decrease_W_plus_Vz(sampler):
    """Law (18) at the same kind of states: a seeded point where d/dt (W + Vz) > 0."""
    rng = sampler.rng
    for _ in range(200):
        x = _random_loop_state(rng, sampler)
        if loop_rate("dynamic_control", "at", **x) > 1e-3:
            break
    else:
        pytest.fail("no state found where (18) increases W + Vz")
    # the composite law at the very same state does decrease it
    assert loop_rate("composite_control", "at", **x) <= 1e-10
    # and so does (18) once z = 0: the increase comes from the cross terms grad W . G z
    assert loop_rate("dynamic_control", "at", **{**x, "z": np.zeros(2)}) <= 1e-10


def test_composite_law_at_the_com_needs_d_zero(sampler):
    """Tracking C_c (a = 0) the composite law's guarantee is lost unless d = 0 (composite.com)."""
    rng = sampler.rng
    found = False
    for _ in range(200):
        x = _random_loop_state(rng, sampler)
        x["a"] = 0.0
        if loop_rate("composite_control", "com", **x) > 1e-6:
            found = True
            p0 = x["p"].copy()
            p0[4] = 0.0
            assert loop_rate("composite_control", "com", **{**x, "p": p0}) <= 1e-10
            break
    assert found
