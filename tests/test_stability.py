"""derive.proof.stability: equilibria off the origin, Hurwitz conditions there, LaSalle on the
boundary, each cross-checked by a simulation of the closed loop (scipy solve_ivp)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from derive.algebra import symbols as s
from derive.algebra.trigpoly import is_monomial
from derive.model.control import derive_control, lyapunov_W
from derive.proof import stability as st
from derive.proof import substitution as sub
from derive.proof.claimfile import paper_claims
from derive.proof.vocabulary import VOCABULARY

SEED = 20261214
#: Section V's values for (14) tracking C_c: k_1 = k_y = 10, k_phi = 0 (claim eq14).
SECTION_V = {VOCABULARY[k].value: v for k, v in paper_claims().values["section_v"].items()}
SECTION_V_14 = {k: v for k, v in SECTION_V.items() if k != s.k_phi}
#: The issue's admissible point where linearizing at e = 0 says unstable.
EXAMPLE = {
    s.k_x: sp.Rational("0.427"),
    s.k_y: sp.Rational("1.81"),
    s.v_r: sp.Rational("0.416"),
    s.omega_r: sp.Rational("0.898"),
    s.d: sp.Rational("0.45"),
}


@pytest.fixture(scope="module")
def ctrl():
    return derive_control()


@pytest.fixture(scope="module")
def kanayama(ctrl) -> sp.Matrix:
    """e' = edot(e, V = V_c(e)) of C_c (d kept), constant reference, k_phi free."""
    return ctrl.edot.subs(dict(zip(s.V, ctrl.V_c, strict=True))).subs(st.CONSTANT_REFERENCE)


@pytest.fixture(scope="module")
def loop14(kanayama) -> sp.Matrix:
    """(14) tracking C_c: Kanayama's law with k_phi = 0 and k_1 = k_y."""
    return kanayama.subs(s.k_phi, 0)


@pytest.fixture(scope="module")
def analysed14(loop14):
    eq = st.equilibrium(loop14, s.e, seed=SEED, tag="14")
    return eq, st.linearize_at(loop14, s.e, eq, SEED, "14")


def rhs(f: sp.Matrix, state: sp.Matrix, values: dict):
    fn = sp.lambdify([list(state)], list(f.subs(values)), modules="numpy")
    return lambda t, x: np.asarray(fn(x), float)


def simulate(f, state, values, x0, t_end, n=4001):
    t = np.linspace(0, t_end, n)
    sol = solve_ivp(
        rhs(f, state, values), (0, t_end), x0, t_eval=t, method="DOP853", rtol=1e-11, atol=1e-14
    )
    assert sol.success
    return sol.t, sol.y.T


def envelope_rate(t, dev, early, late) -> float:
    """Growth rate (1/s) of max |x - x*| between two time windows."""

    def peak(w):
        return dev[(t >= w[0]) & (t < w[1])].max()

    return float(np.log(peak(late) / peak(early)) / (late[0] - early[0]))


# --------------------------------------------------------------------------------------
def test_equilibrium_of_14_at_com_is_off_the_origin(analysed14):
    eq, _ = analysed14
    assert sp.simplify(eq.point - sp.Matrix([0, 0, -sp.asin(s.d * s.omega_r / s.v_r)])) == sp.zeros(
        3, 1
    )
    inside = {s.d: 0.5, s.omega_r: -1.0, s.v_r: 1.0}
    outside = {s.d: 1.5, s.omega_r: -1.0, s.v_r: 1.0}  # |d omega_r / v_r| > 1: no e*
    assert all(bool(c.subs(inside)) for c in eq.existence)
    assert not all(bool(c.subs(outside)) for c in eq.existence)
    assert eq.residual < 1e-12 and eq.points_checked >= 10
    assert not eq.at_origin


def test_kanayama_equilibrium_with_k_phi(kanayama):
    eq = st.equilibrium(kanayama, s.e, seed=SEED, tag="kan")
    sin_star = -s.d * s.k_x * s.k_y * s.omega_r / (s.k_x * s.k_y * s.v_r + s.k_phi * s.omega_r**2)
    ey = -s.k_phi * sin_star / s.k_y
    expected = sp.Matrix([s.omega_r * ey / s.k_x, ey, sp.asin(sin_star)])
    assert sp.simplify(eq.point - expected) == sp.zeros(3, 1)
    assert sp.simplify(eq.point.subs(s.k_phi, 0)[2] + sp.asin(s.d * s.omega_r / s.v_r)) == 0
    assert eq.residual < 1e-12


def test_linearization_at_the_equilibrium_carries_cos_phi_star(analysed14):
    eq, lin = analysed14
    c = sp.sqrt(1 - (s.d * s.omega_r / s.v_r) ** 2)
    expected = sp.Matrix(
        [
            [-s.k_x, s.omega_r, 0],
            [-s.omega_r, s.d * s.k_y * s.v_r, s.v_r * c],
            [0, -s.k_y * s.v_r, 0],
        ]
    )
    assert sp.simplify(lin.jacobian - expected) == sp.zeros(3, 3)
    assert len(lin.conditions) == 3
    assert sp.simplify(lin.conditions[0] - (s.k_x - s.d * s.k_y * s.v_r)) == 0
    assert lin.numeric["hurwitz_agrees"] and lin.numeric["eigenvalue_diff_max"] < 1e-6
    assert lin.numeric["residual_max"] < 1e-12


def test_hurwitz_conditions_of_degree_five_match_roots():
    rng = np.random.default_rng(SEED)
    outcomes = []
    for _ in range(60):
        pair = rng.uniform(-1, 0.3) + 1j * rng.uniform(0.2, 2)
        roots = np.array([*rng.uniform(-2, 0.4, 3), pair, np.conj(pair)])
        coeffs = np.real(np.poly(roots))
        p = sp.Poly(sum(sp.Float(c) * st.lam ** (5 - i) for i, c in enumerate(coeffs)), st.lam)
        conds = [float(c) for c in st.hurwitz_conditions(p)]
        stable = bool(np.all(roots.real < 0))
        assert (min(conds) > 0) == stable
        outcomes.append(stable)
    assert 5 < sum(outcomes) < 55  # both kinds were drawn


def test_cascade_blocks_order_upstream_first():
    a, b, c = sp.symbols("a b c", real=True)
    J = sp.Matrix([[-1, 0, 0], [1, -2, 3], [0, 1, -1]])  # a drives (b, c); (b, c) coupled
    assert st.cascade_blocks(J, [a, b, c]) == [[a], [b, c]]


# --------------------------------------------------------------------------------------
def test_a_section_v_slowest_mode_at_e_star_matches_simulated_growth(loop14, analysed14):
    eq, lin = analysed14
    predicted = st.slowest_mode(lin.jacobian, SECTION_V_14)
    J0 = loop14.jacobian(s.e).subs({xi: 0 for xi in s.e})
    at_origin = st.slowest_mode(J0, SECTION_V_14)
    assert 0.09 < predicted < 0.10  # unstable: the printed law tracking C_c
    assert abs(predicted - at_origin) < 1e-6  # d omega_r / v_r = 0.006: tiny difference here
    x_star = np.array(eq.point.subs(SECTION_V_14).evalf(), float).ravel()
    t, x = simulate(loop14, s.e, SECTION_V_14, x_star + 1e-6, 80.0)
    dev = np.abs(x - x_star).max(axis=1)
    measured = envelope_rate(t, dev, (20.0, 30.0), (60.0, 70.0))
    assert abs(measured - predicted) < 0.03 * predicted


def test_b_example_point_is_exponentially_stable_about_e_star(loop14, analysed14):
    eq, lin = analysed14
    J0 = loop14.jacobian(s.e).subs({xi: 0 for xi in s.e})
    assert st.slowest_mode(J0, EXAMPLE) > 0  # the linearization at e = 0 says unstable
    predicted = st.slowest_mode(lin.jacobian, EXAMPLE)
    assert predicted < 0
    f, eq_x = st.equilibrium_at(loop14, eq, EXAMPLE, seed=SEED, tag="ex")
    assert eq_x.residual < 1e-12
    lin_x = st.linearize_at(f, s.e, eq_x, SEED, "ex")
    v = st.verdict(f, s.e, eq_x, lin_x, seed=SEED, tag="ex")
    assert v.status == "exponential" and v.exponential["proven"] and v.unstable is None
    x_star = np.array(eq_x.point.evalf(), float).ravel()
    t, x = simulate(loop14, s.e, EXAMPLE, x_star + 0.05, 400.0)
    dev = np.abs(x - x_star).max(axis=1)
    assert dev[-1] < 1e-3 * dev[0]  # converges to e* (exp(-0.0225 * 400) = 1.2e-4), not to 0
    assert np.abs(x[-1]).max() > 1.0  # e_phi* = -1.33 rad
    measured = envelope_rate(t, dev, (150.0, 200.0), (300.0, 350.0))
    assert abs(measured - predicted) < 0.1 * abs(predicted)


def test_c_boundary_is_asymptotic_by_lasalle_with_w_like_one_over_t(loop14):
    f = loop14.subs({s.d: 0, s.omega_r: 0})
    W = lyapunov_W(s.e, s.k_y)
    eq = st.equilibrium(f, s.e, seed=SEED, tag="c")
    lin = st.linearize_at(f, s.e, eq, SEED, "c")
    v = st.verdict(f, s.e, eq, lin, W=W, seed=SEED, tag="c")
    assert v.status == "asymptotic"
    assert any(c == 0 for c in v.exponential["conditions"])  # not exponential
    (b,) = v.boundary
    assert b["lasalle"]["status"] == "asymptotic" and b["lasalle"]["free"] == []
    assert sp.simplify(b["lasalle"]["Wdot"] + s.k_x * s.ex**2) == 0
    # without W, the boundary is undecided
    assert st.verdict(f, s.e, eq, lin, seed=SEED, tag="c").status == "undecided"
    # simulation: W decays like 1/t
    vals = {s.k_x: 8.0, s.k_y: 10.0, s.v_r: 1.0}
    t, x = simulate(f, s.e, vals, np.array([0.2, 0.2, 0.2]), 1000.0, n=20001)
    Wn = sp.lambdify([list(s.e)], W.subs(vals), modules="numpy")(x.T)
    late = t >= 100.0
    slope = np.polyfit(np.log(t[late]), np.log(Wn[late]), 1)[0]
    assert -1.3 < slope < -0.7
    rate = np.polyfit(t[late], np.log(Wn[late]), 1)[0]
    assert abs(rate) < 0.01  # no exponential decay at any rate above 0.01 1/s


def test_c_verdict_of_d0_loop_splits_exponential_and_boundary(loop14):
    f = loop14.subs(s.d, 0)
    eq = st.equilibrium(f, s.e, seed=SEED, tag="c0")
    lin = st.linearize_at(f, s.e, eq, SEED, "c0")
    v = st.verdict(f, s.e, eq, lin, W=lyapunov_W(s.e, s.k_y), seed=SEED, tag="c0")
    assert v.status == "conditional" and v.unstable is None
    assert [sp.factor(c) for c in v.exponential["open"]] == [s.k_x * s.omega_r**2]
    assert [(b["at"], b["status"]) for b in v.boundary] == [({s.omega_r: 0}, "asymptotic")]


def test_d_destabilising_law_reads_unstable_with_counterexample(loop14):
    f = loop14.subs(s.k_x, -s.k_x)
    eq = st.equilibrium(f, s.e, seed=SEED, tag="d")
    lin = st.linearize_at(f, s.e, eq, SEED, "d")
    v = st.verdict(f, s.e, eq, lin, seed=SEED, tag="d")
    assert v.status == "unstable" and v.exponential["witness"] is None
    point = {getattr(s, k): val for k, val in v.unstable["point"].items()}
    assert v.unstable["eigenvalue"][0] > 0
    # independent opinion: finite-difference Jacobian at the numeric e*
    x_star = np.array(eq.point.subs(point).evalf(), float).ravel()
    fn = rhs(f, s.e, point)
    ev = np.linalg.eigvals(st.fd_jacobian(lambda y: fn(0, y), x_star))
    assert ev.real.max() > 0
    assert abs(ev.real.max() - v.unstable["eigenvalue"][0]) < 1e-3


# --------------------------------------------------------------------------------------
def test_e_prop3_loop_equilibrium_and_cascade(ctrl):
    from derive.model.model import derive_model

    model = derive_model()
    V_of = dict(zip(s.V, ctrl.V_c + s.z, strict=True))
    edot = ctrl.edot_at.subs(s.a, 0).subs(V_of)
    tau_bar = ctrl.tau_bar_at.subs(s.a, 0)
    Vdot = model.Mbar.inv() * (tau_bar - model.Cbar * s.V)
    zdot = (Vdot - ctrl.Vdot_c_at.subs(s.a, 0)).subs(V_of)
    state = sp.Matrix([*s.e, *s.z])
    loop = sp.Matrix([*edot, *zdot]).subs(st.CONSTANT_REFERENCE).subs(s.k_phi, 0)
    eq = st.equilibrium(loop, state, seed=SEED, tag="prop3")
    expected = sp.Matrix([0, 0, -sp.asin(s.d * s.omega_r / s.v_r), 0, 0])
    assert sp.simplify(eq.point - expected) == sp.zeros(5, 1)
    lin = st.linearize_at(loop, state, eq, SEED, "prop3")
    assert lin.blocks == [[s.z_v, s.z_omega], [s.ex, s.ey, s.ephi]]  # z drives e, not back
    assert lin.block_triangular
    z_conds = lin.conditions[:2]
    assert all(st.provably_positive(c) for c in z_conds)  # the z-loop is always Hurwitz
    assert lin.numeric["hurwitz_agrees"] and lin.numeric["eigenvalue_diff_max"] < 1e-6
    # numeric opinion on the structure: d zdot / d e = 0 at e* (finite differences)
    vals = {**SECTION_V_14}
    x_star = np.array(eq.point.subs(vals).evalf(), float).ravel()
    fn = rhs(loop, state, vals)
    J = st.fd_jacobian(lambda y: fn(0, y), x_star)
    assert np.abs(J[3:, :3]).max() < 1e-8 and np.abs(J[:3, 3:]).max() > 0.1
    # the verdict of the cascade is the kinematic block's: conditional, same open conditions
    v = st.verdict(loop, state, eq, lin, seed=SEED, tag="prop3")
    assert v.status == "conditional" and v.unstable["eigenvalue"][0] > 0
    assert not any(c.has(s.K_1) for c in v.exponential["open"])


def test_lasalle_undecided_without_damping_and_refuses_indefinite_w():
    x, y = sp.symbols("x y", real=True)
    state = sp.Matrix([x, y])
    f = sp.Matrix([y, -x])  # a centre: W' = 0 everywhere
    eq = st.equilibrium(f, state, offsets=(), seed=SEED, tag="osc")
    res = st.lasalle(f, state, eq, (x**2 + y**2) / 2, seed=SEED, tag="osc")
    assert res["status"] == "undecided" and set(res["free"]) == {x, y}
    res = st.lasalle(f, state, eq, (x**2 - y**2) / 2, seed=SEED, tag="osc")
    assert res["status"] == "undecided" and "Hessian" in res["reason"]
    damped = sp.Matrix([y, -x - y**3])
    res = st.lasalle(damped, state, eq, (x**2 + y**2) / 2, seed=SEED, tag="damped")
    assert res["status"] == "asymptotic"


def test_compact_form_in_sin_cos_of_phi_star_matches_the_full_conditions(kanayama):
    eq = st.equilibrium(kanayama, s.e, seed=SEED, tag="kan.compact")
    lin = st.linearize_at(kanayama, s.e, eq, SEED, "kan.compact")
    c = lin.compact
    assert c and len(c["conditions"]) == len(lin.conditions) == 3
    assert not any(x.has(sp.asin) for x in c["conditions"])
    full = [x.subs(c["values"]) for x in c["conditions"]]
    pts = st.admissible_points(full + lin.conditions, SEED, "compact", conditions=eq.existence)
    assert len(next(iter(pts.values()))) >= 10
    assert np.allclose(st.evaluate(full, pts), st.evaluate(lin.conditions, pts), atol=1e-9)


def test_boundary_of_14_at_com_is_the_axle_without_turning(loop14, analysed14, kanayama):
    eq, lin = analysed14
    W = lyapunov_W(s.e, s.k_y)
    v = st.verdict(loop14, s.e, eq, lin, W=W, seed=SEED, tag="14.verdict")
    assert v.status == "conditional" and v.unstable["eigenvalue"][0] > 0
    assert v.exponential["witness"] is not None
    assert [(b["at"], b["status"]) for b in v.boundary] == [({s.d: 0, s.omega_r: 0}, "asymptotic")]
    # with k_phi > 0, omega_r = 0 is not a boundary: the heading term damps the centre
    eqk = st.equilibrium(kanayama, s.e, seed=SEED, tag="kan.v")
    link = st.linearize_at(kanayama, s.e, eqk, SEED, "kan.v")
    assert st.verdict(kanayama, s.e, eqk, link, W=W, seed=SEED, tag="kan.v").boundary == []


def test_printed_14_with_k_1_through_analyse(ctrl):
    """The printed law (14) with its own gain k_1 and W of (15) with k_1, as the claims use it."""
    from derive.proof.reader import parse_matrix
    from derive.proof.vocabulary import VOCABULARY

    names = {k: v.value for k, v in VOCABULARY.items()}
    cf = paper_claims()
    V_14 = parse_matrix(cf.define["V_14"], names, "V_14")  # the printed law, from the file
    W1 = parse_matrix(cf.define["W_15"], names, "W_15")[0, 0]
    loop = ctrl.edot.subs(dict(zip(s.V, V_14, strict=True))).subs(st.CONSTANT_REFERENCE)
    eq, lin, v = st.analyse(loop, s.e, W=W1, seed=SEED, tag="printed14")
    assert sp.simplify(eq.point[2] + sp.asin(s.d * s.omega_r / s.v_r)) == 0
    assert v.status == "conditional"
    assert [(b["at"], b["status"]) for b in v.boundary] == [({s.d: 0, s.omega_r: 0}, "asymptotic")]
    surfaces = [sp.expand(x["condition"]) for x in v.surfaces]
    assert sp.expand(s.k_x - s.d * s.k_1 * s.v_r) in surfaces  # a1 changes sign: d k_1 v_r = k_x
    for x in v.surfaces:
        pos = {getattr(s, k): val for k, val in x["positive_at"].items()}
        neg = {getattr(s, k): val for k, val in x["negative_at"].items()}
        assert float(x["condition"].subs(pos)) > 0 > float(x["condition"].subs(neg))


def test_substituted_floats_round_as_subs_does():
    """substituted() replaces floats one at a time in subs's own order: the same expression,
    bit for bit, as ``subs`` (three floats multiplied in another order round differently)."""
    rng = np.random.default_rng(18)
    a, b, c, x = sp.symbols("a b c x")
    expr = a * b * c * x + sp.sin(a * x) / (b + c) + (a + x) ** 2 * c + sp.sinc(b * x)
    for _ in range(20):
        at = {c: rng.uniform(-2, 2), a: rng.uniform(-2, 2), b: rng.uniform(-2, 2)}
        assert sp.srepr(sub.substituted(expr, at)) == sp.srepr(expr.subs(at))
    exact = {a: sp.Rational(1, 3), b: 2}
    assert sub.substituted(expr, exact) == expr.subs(exact)
    mixed = {a: sp.Float(0.5), b + c: 1}  # a non-symbol key: left to subs
    assert sub.substituted(expr, mixed) == expr.subs(mixed)


def test_substituted_floats_in_a_matrix_entry_by_entry():
    """Of a matrix, each entry gets only the floats of the symbols it holds (a symbol replaced
    by a number brings no other in): the same matrix, bit for bit, as ``subs``, and the
    matrix itself when it holds none of them."""
    rng = np.random.default_rng(19)
    a, b, c, x = sp.symbols("a b c x")
    m = sp.Matrix([a * b * c * x + sp.cos(c * x), (a + x) ** 2 / b, 7 * x, sp.sin(b) * c])
    for _ in range(10):
        at = {c: rng.uniform(-2, 2), a: rng.uniform(-2, 2), b: rng.uniform(-2, 2)}
        got = sub.substituted(m, at)
        assert type(got) is type(m)
        assert [sp.srepr(e) for e in got] == [sp.srepr(e) for e in m.subs(at)]
    assert sub.substituted(m, {sp.Symbol("q"): 0.5}) is m
    bound = sp.Matrix([sp.Subs(sp.sin(a * x), x, b)])  # a bound symbol is replaced too
    assert sub.substituted(bound, {x: 0.25, b: 0.5}) == bound.subs({x: 0.25, b: 0.5})


def test_a_monomials_simplify_is_itself():
    """simplified_value returns a product of a rational and symbols to integer powers as it
    is: what simplify returns for it, checked on random products of symbols of every kind
    of assumption (a symbol declared 0 and a noncommuting one are left to simplify)."""
    rng = np.random.default_rng(20)
    kinds = [{}, {"positive": True}, {"real": True}, {"nonnegative": True}]
    kinds += [{"negative": True}, {"integer": True}, {"nonzero": True}]
    syms = [sp.Symbol(f"m{i}_mono", **k) for i, k in enumerate(kinds)]
    seen = 0
    for _ in range(40):
        e = sp.Rational(int(rng.choice([1, -1, 2, -3])), int(rng.choice([1, 2, 7])))
        for _ in range(int(rng.integers(1, 4))):
            e *= syms[int(rng.integers(len(syms)))] ** int(rng.choice([1, 2, -1, -2, 3]))
        if is_monomial(e):
            seen += 1
            assert sp.srepr(st.simplified_value(e)) == sp.srepr(sp.simplify(e))
    assert seen > 20
    zero, nc = sp.Symbol("z_mono", zero=True), sp.Symbol("n_mono", commutative=False)
    assert not is_monomial(2 * zero * syms[0]) and not is_monomial(nc * syms[0])
    assert not is_monomial(syms[0] * sp.sin(syms[1])) and not is_monomial(0.5 * syms[0])
    assert not is_monomial(syms[0] ** sp.Rational(1, 2) * syms[1])


def test_jacobian_at_the_origin_is_the_whole_derivative_there(kanayama):
    """jacobian_at differentiates each entry with the other state variables already 0: the
    same entries as the whole Jacobian taken at the origin, including a sinc whose derivative
    is 0/0 there (a limit), rational entries that cancel to 0, terms left out as flat at 0
    (x**2, sin(x)**2, x sin(x) cos(x) times the rest) beside one that is not (x**2/sin(x),
    0/0: a limit); floats are left alone."""
    x, y = sp.symbols("x_jac y_jac", real=True)
    a, b = sp.symbols("a_jac b_jac", positive=True)
    toy = sp.Matrix(
        [
            a * x / (a + b) + b * x / (a + b) - x + b * sp.sinc(x) + y * sp.sinc(x) + x * y**2,
            sp.sin(x + a * y) * sp.cos(y) / (1 + b) + b**2 * x * y - a * sp.sinc(y) * x,
            a * x**2 / (a + b)
            + b * sp.sin(x) ** 2 * sp.cos(y)
            + a * x * sp.sin(x) * sp.cos(x)
            + x**2 / sp.sin(x)
            + b * x,
        ]
    )
    loops = [
        (st.removable(kanayama.subs(s.d, 0)).applyfunc(sp.expand), list(s.e)),
        (toy, [x, y]),
        (toy.subs(a, 0.3), [x, y]),  # floats: the whole derivative, as before
    ]
    for f, state in loops:
        origin = dict.fromkeys(state, 0)
        whole = st.at_point(f.jacobian(state), origin)
        assert st.jacobian_at(f, state, origin) == whole
        assert st.jacobian_at(f, state, origin) is not st.jacobian_at(f, state, origin)
    assert st.jacobian_at(toy, [x, y], dict.fromkeys([x, y], 0))[0, 0] == 0  # a limit, 0
    assert st.jacobian_at(toy, [x, y], dict.fromkeys([x, y], 0))[2, 0] == 1 + b  # 1: a limit
    assert not st._flat_at_zero(x**2 / sp.sin(x), x) and st._flat_at_zero(x * sp.sin(x), x)
    assert st.simplified_value(a * x / (a + b) + b * x / (a + b) - x) == 0


def test_headings_of_a_product_are_solvesets_own():
    """equilibria_on_axis solves c * g for phi~ as g when c is a product of symbols and
    rationals (solveset's own first step on a product): the same set as ``sp.solveset`` of
    the product, on seeded products; a coefficient with a function keeps the whole product."""
    rng = np.random.default_rng(SEED)
    x = s.ephi
    cores = [sp.sin(x), sp.cos(x), sp.sin(x) - sp.cos(x), sp.sin(2 * x), x * sp.sin(x)]
    coefficients = [s.v_r, -s.k_phi * s.v_r, sp.Rational(3, 2) * s.d, s.k_x * s.omega_r]
    interval = sp.Interval.Lopen(-sp.pi, sp.pi)
    for _ in range(4):
        c = coefficients[rng.integers(len(coefficients))]
        g = cores[rng.integers(len(cores))]
        assert st._headings(c * g) == sp.solveset(c * g, x, interval)
    odd = sp.exp(s.v_r) * sp.sin(x)  # not a plain product of symbols: solved as it is
    assert st._headings(odd) == sp.solveset(odd, x, interval)


def test_values_remembered_by_type_and_precision():
    """_value_at remembers values keyed by each number's type and precision: a Float is not
    the Integer it equals, and Float equality ignores the precision that the value keeps."""
    x, y = sp.symbols("x y")
    expr = x * y + x
    one_int = st._value_at(expr, {x: sp.Integer(1)})
    one_float = st._value_at(expr, {x: sp.Float(1.0)})
    assert one_int == y + 1 and one_float.has(sp.Float)
    lo = st._value_at(expr, {x: sp.Float("0.5", 15)})
    hi = st._value_at(expr, {x: sp.Float("0.5", 30)})
    assert {f._prec for f in lo.atoms(sp.Float)} != {f._prec for f in hi.atoms(sp.Float)}
    assert st._value_at(expr, {x: sp.Float("0.5", 30)}) is hi


def _in_turn_reference(expr, at):
    """substituted's float path as it was: every key in turn on the whole expression."""
    from sympy.core.sorting import _nodes, default_sort_key, ordered

    new = {k: sp.sympify(v) for k, v in at.items()}
    for k in ordered(new, default=False, keys=(lambda x: -_nodes(x), default_sort_key)):
        if expr.has(k):
            expr = expr.xreplace({k: new[k]})
    return expr


def test_float_substitution_is_xreplace_in_turn():
    """substituted takes a sum term by term between the steps that merge terms: the same
    expression, tree for tree, as replacing each float in turn in the whole sum (and as
    ``subs``), on seeded sums whose terms merge as their parameters become numbers (a*x and
    b*x), over a shared denominator, with sines, products of sums and constants."""
    rng = np.random.default_rng(SEED)
    syms = sp.symbols("a b c d e x y", real=True)
    a, b, c, d, _, x, y = syms

    def term():
        coeff = sp.Rational(int(rng.integers(-5, 6)) or 1, int(rng.integers(1, 4)))
        picks = rng.choice(len(syms), int(rng.integers(0, 4)), replace=False)
        t = coeff * sp.Mul(*[syms[i] ** int(rng.integers(1, 3)) for i in picks])
        r = rng.random()
        if r < 0.3:
            t = t / (a + 2 * b + c**2 * d)
        elif r < 0.45:
            t = t * sp.sin(x)
        elif r < 0.55:
            t = t * sp.cos(y + a)
        elif r < 0.6:
            t = t * (b + c)
        return t

    checked = 0
    for n in range(30):
        expr = sp.Add(*[term() for _ in range(int(rng.integers(2, 14)))])
        if rng.random() < 0.2:
            expr += sp.Rational(1, 3)
        keys = rng.choice(len(syms), int(rng.integers(1, len(syms) + 1)), replace=False)
        at = {}
        for i in keys:
            r = rng.random()
            at[syms[i]] = (
                0
                if r < 0.1
                else sp.Rational(int(rng.integers(1, 9)), 3)
                if r < 0.2
                else float(np.round(rng.uniform(-3, 3), int(rng.integers(1, 4))))
            )
        if all(sp.sympify(v).is_Rational for v in at.values()):
            continue
        got = sub.substituted(expr, at)
        assert sp.srepr(got) == sp.srepr(_in_turn_reference(expr, at))
        if n % 3 == 0:
            assert sp.srepr(got) == sp.srepr(expr.subs(at))
        checked += 1
    assert checked > 20


def test_float_substitution_shares_its_replacements():
    """substituted replaces each subtree once per number across the entries of a matrix and,
    with a ``memos`` dict kept by the caller, across calls (a loop at two sets of values
    that share most numbers, the entries of a Jacobian at one point): each entry the same
    tree, float for float, as replacing each key in turn in that entry alone, on seeded
    matrices whose entries share a denominator and sines, at values that differ in one key
    (a float, an integer 0, the same float at 30 digits)."""
    rng = np.random.default_rng(SEED + 1)
    a, b, c, d, x, y = sp.symbols("a b c d x y", real=True)
    syms = (a, b, c, d, x, y)
    P = a + 2 * b + c**2 * d

    def term():
        coeff = sp.Rational(int(rng.integers(-5, 6)) or 1, int(rng.integers(1, 4)))
        picks = rng.choice(len(syms), int(rng.integers(1, 4)), replace=False)
        t = coeff * sp.Mul(*[syms[i] ** int(rng.integers(1, 3)) for i in picks])
        r = rng.random()
        return t / P if r < 0.4 else t * sp.sin(x) if r < 0.6 else t * sp.cos(y) if r < 0.7 else t

    for _ in range(12):
        M = sp.Matrix(3, 2, lambda i, j: sp.Add(*[term() for _ in range(int(rng.integers(1, 8)))]))
        at = {t: float(np.round(rng.uniform(-3, 3), 3)) for t in syms if rng.random() < 0.8}
        at[d] = float(np.round(rng.uniform(0.1, 2), 3))
        memos: dict = {}
        for values in (at, {**at, d: 0}, {**at, d: sp.Float(str(at[d]), 30)}, at):
            got = sub.substituted(M, values, memos)
            for g, e in zip(got, M, strict=True):
                assert sp.srepr(g) == sp.srepr(_in_turn_reference(e, values))
        assert memos  # the record was kept


def test_headings_of_sin_are_solvesets():
    """The heading equation sin(phi~) = 0 is answered without solveset: the same set, tree for
    tree, as solveset on (-pi, pi]; other equations still go to solveset."""
    interval = sp.Interval.Lopen(-sp.pi, sp.pi)
    st._headings_once.cache_clear()
    for fi in (sp.sin(s.ephi), sp.sin(s.ephi) - sp.Rational(1, 2), sp.sin(2 * s.ephi)):
        got = st._headings_once(fi)
        assert sp.srepr(got) == sp.srepr(sp.solveset(fi, s.ephi, interval))
    assert st._headings(-s.k_phi * s.v_r * sp.sin(s.ephi)) == {0, sp.pi}


def test_expanded_form_is_expand():
    """expanded_form returns a sum that expand leaves as it is without expanding it: on
    seeded sums of products of numbers, symbols, sines and one denominator sum, whatever the
    class says is expand's own result, and the forms expand changes (a rational over a sum,
    a squared denominator, a product with a sum) are not in it."""
    rng = np.random.default_rng(SEED)
    a, b, c, x = sp.symbols("a b c x", real=True)
    P = a + 2 * b + c**2 * a
    pieces = [a, b**2, 1 / c, sp.sin(x), sp.cos(x) ** 2, sp.Float(0.25), -3]
    inside = 0
    for _ in range(40):
        terms = []
        for _ in range(int(rng.integers(1, 6))):
            picks = rng.choice(len(pieces), int(rng.integers(1, 4)), replace=False)
            t = sp.Mul(*[pieces[i] for i in picks])
            r = rng.random()
            if r < 0.3:
                t = t / P
            elif r < 0.4:
                t = sp.Rational(3, 2) * t / P  # 3/(2P): expand writes 2P out
            elif r < 0.5:
                t = t / P**2
            elif r < 0.6:
                t = t * (a + x)
            terms.append(t)
        expr = sp.Add(*terms)
        assert sp.srepr(sub.expanded_form(expr)) == sp.srepr(sp.expand(expr))
        if sub._expands_to_itself(expr):
            inside += 1
            assert sp.expand(expr) == expr
    assert 5 < inside < 40
    assert not sub._expands_to_itself(sp.Rational(3, 2) * a / P)
    assert sp.expand(sp.Rational(3, 2) * a / P) != sp.Rational(3, 2) * a / P
