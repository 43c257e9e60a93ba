"""The car law's claims file (derive/claims/deluca1998.toml), checked by the same checker.

The file states its own error dynamics ([system]); they must be the ones derive/wheels
derives for the bicycle and Ackermann robots (symbolically and at seeded points), its law
the one the car's exported controller runs, and every verdict is confirmed independently of
the checker: V' sampled at seeded points, finite-difference eigenvalues and scipy
simulations of the error dynamics written out in numpy (the published form, not derived).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from derive.checker.checker import Checker
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.claimfile import PAPER_CLAIMS, ClaimFileError, parse_claims_text, read_claims_file
from derive.proof.vocabulary import VOCABULARY

CAR = PAPER_CLAIMS.parent / "deluca1998.toml"

#: (status, text in the note) per claim, as De Luca, Oriolo and Samson state them (and the
#: wrong variant, the lateral term's sign flipped, fails everywhere).
EXPECTED = {
    "car.rates.bicycle": ("holds", "symbolic residual 0"),
    "car.rates.ackermann": ("holds", "symbolic residual 0"),
    "car.V": ("holds", "W(0) = 0"),
    "car.loop": ("holds", "symbolic residual 0"),
    "car.Vdot": ("holds", "symbolic residual 0"),
    "car.Vdot.sign": ("holds", "sign proven"),
    "car.stability": ("holds", "exponentially stable"),
    "car.circle": ("holds", "exponentially stable"),
    "car.line": ("holds", "exponentially stable"),
    "car.reverse": ("holds", "exponentially stable"),
    "car.stop": ("fails", "not asymptotic"),
    "car.wrong.Vdot": ("fails", "residual"),
    "car.wrong.Vdot.sign": ("fails", "sign violated"),
    "car.wrong.stability": ("fails", "unstable"),
    "car.wrong.circle": ("fails", "unstable"),
}


@pytest.fixture(scope="module")
def checker(model):
    from derive.wheels.control import error_system

    return Checker(model, derive_control(), SEED, systems=error_system)


@pytest.fixture(scope="module")
def report(checker):
    return {c.id: c for c in checker.check_file(read_claims_file(CAR))}


def test_verdicts_read_as_the_literature_says(report):
    assert set(report) == set(EXPECTED)
    for cid, (status, note) in EXPECTED.items():
        c = report[cid]
        assert c.status == status, (cid, c.note)
        assert note in c.note, (cid, c.note)
    # the general claim is stable driving backward too: no "unstable for v_r < 0" sentence
    assert "v_r < 0" not in report["car.stability"].note


# ---------------------------------------------------------------- the derived dynamics
@pytest.mark.parametrize("robot", ["bicycle", "ackermann"])
def test_the_files_error_dynamics_are_the_derived_ones(checker, robot):
    from derive.wheels import control
    from derive.wheels.spec import wheeled
    from derive.wheels.theory import Kinematics

    cf = read_claims_file(CAR)
    defs = checker._defs(cf)
    state, rates = checker.system(defs)
    n = defs.names
    to_derived = {
        n["e_lat"]: control.e,
        n["theta_e"]: control.th_e,
        n["kappa"]: control.kappa,
        VOCABULARY["v"].value: control.v,
        VOCABULARY["omega"].value: control.omega,
    }
    stated = rates.xreplace(to_derived)
    derived = control.path_error_rates(Kinematics(wheeled(robot)))
    assert list(state) == [n["e_lat"], n["theta_e"]]
    assert (stated - derived).applyfunc(sp.simplify) == sp.zeros(2, 1)
    # and at seeded points (|kappa e| < 1), to 1e-12
    syms = [control.e, control.th_e, control.kappa, control.v, control.omega]
    f_stated, f_derived = sp.lambdify(syms, stated), sp.lambdify(syms, derived)
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        pt = rng.uniform([-0.9, -3, -1, -2, -2], [0.9, 3, 1, 2, 2])
        a, b = np.array(f_stated(*pt), float), np.array(f_derived(*pt), float)
        assert np.abs(a - b).max() < 1e-12


def test_the_files_law_is_the_one_the_car_controller_runs(checker):
    """omega of the file's law V_C = v_r * control.law_per_speed() (|v| = v sign(v)), the
    expression derive exports as car_control, at seeded points of either speed sign."""
    from derive.wheels import control

    cf = read_claims_file(CAR)
    defs = checker._defs(cf)
    loop = checker.loop(next(c for c in cf.claims if c.id == "car.Vdot"), defs)
    n = defs.names
    v_r = VOCABULARY["v_r"].value
    file_law = sp.lambdify(
        [n["e_lat"], n["theta_e"], n["kappa"], n["k_e"], n["k_theta"], v_r], loop.law
    )
    exported = control.v * control.law_per_speed(lambda a: sp.sin(a) / a)
    toolkit = sp.lambdify(
        [control.e, control.th_e, control.kappa, control.k_e, control.k_th, control.v], exported
    )
    rng = np.random.default_rng(SEED + 1)
    for _ in range(50):
        pt = rng.uniform([-0.9, -3, -1, 0.2, 0.2, -2], [0.9, 3, 1, 5, 5, 2])
        law = np.array(file_law(*pt), float).ravel()
        assert law[0] == pt[5]  # R drives at the reference speed
        assert abs(law[1] - toolkit(*pt)) < 1e-12


# ---------------------------------------------------------------- independent numerics
def omega_law(e, th, kappa, k_e, k_th, v, sign=-1.0):
    """De Luca et al.'s law, written out (sign=+1: the wrong variant's lateral term)."""
    sinc = np.sinc(th / np.pi)
    return v * kappa * np.cos(th) / (1 - kappa * e) + sign * k_e * v * e * sinc - k_th * abs(v) * th


def rates(x, kappa, k_e, k_th, v, sign=-1.0):
    """The path-frame error of R, as published: e' = v sin th, th' = omega - kappa s'."""
    e, th = x
    w = omega_law(e, th, kappa, k_e, k_th, v, sign)
    return np.array([v * np.sin(th), w - kappa * v * np.cos(th) / (1 - kappa * e)])


def vdot(x, kappa, k_e, k_th, v, sign=-1.0):
    e, th = x
    f = rates(x, kappa, k_e, k_th, v, sign)
    return 2 * e * f[0] + 2 * th / k_e * f[1]


VALUES = {  # (kappa, k_e, k_theta, v_r), the file's [values] tables
    "circle": (0.5, 4.0, 2.0, 1.0),
    "line": (0.0, 4.0, 2.0, 1.0),
    "reverse": (0.5, 4.0, 2.0, -1.0),
    "stop": (0.5, 4.0, 2.0, 0.0),
}


def jacobian(params, sign=-1.0):
    h = 1e-6
    cols = [
        (rates(h * u, *params, sign) - rates(-h * u, *params, sign)) / (2 * h) for u in np.eye(2)
    ]
    return np.array(cols).T


def test_vdot_sampled_confirms_the_sign_claims(report):
    rng = np.random.default_rng(SEED + 2)
    worst_right, worst_wrong = -np.inf, -np.inf
    for _ in range(2000):
        kappa, k_e, k_th, v = rng.uniform([-1, 0.2, 0.2, -2], [1, 5, 5, 2])
        x = rng.uniform([-0.9, -3], [0.9, 3])
        right = vdot(x, kappa, k_e, k_th, v)
        assert abs(right - (-2 * k_th * abs(v) * x[1] ** 2 / k_e)) < 1e-9  # car.Vdot's form
        worst_right = max(worst_right, right)
        worst_wrong = max(worst_wrong, vdot(x, kappa, k_e, k_th, v, sign=+1.0))
    assert worst_right <= 1e-12 and report["car.Vdot.sign"].status == "holds"
    assert worst_wrong > 0.1 and report["car.wrong.Vdot.sign"].status == "fails"


def test_eigenvalues_and_simulations_confirm_the_stability_claims(report):
    x0 = np.array([0.3, 0.4])
    for name, params in VALUES.items():
        ev = np.linalg.eigvals(jacobian(params))
        sol = solve_ivp(lambda _t, x, p=params: rates(x, *p), (0, 30), x0, rtol=1e-10, atol=1e-12)
        final = np.abs(sol.y[:, -1]).max()
        claim = report[f"car.{name}"]
        if name == "stop":  # nothing moves: not asymptotic
            assert np.abs(ev).max() < 1e-9 and np.allclose(sol.y[:, -1], x0)
            assert claim.status == "fails"
        else:
            assert ev.real.max() < -0.5 and final < 1e-6
            assert claim.status == "holds"
            assert abs(claim.data[f"{name}_slowest_mode"] - ev.real.max()) < 1e-6
    # the wrong variant on the circle: an eigenvalue with Re > 0, and the error leaves
    ev = np.linalg.eigvals(jacobian(VALUES["circle"], sign=+1.0))
    sol = solve_ivp(
        lambda _t, x: rates(x, *VALUES["circle"], sign=+1.0), (0, 5), [0.01, 0.0], rtol=1e-10
    )
    assert ev.real.max() > 0.5 and np.abs(sol.y[:, -1]).max() > 0.1
    assert report["car.wrong.circle"].status == "fails"


def test_stable_for_every_reference_speed_but_zero(report):
    """car.stability (holds, on v_r > 0, with no reverse-driving sentence): eigenvalues with
    Re < 0 at seeded gains, curvatures and speeds of either sign; the wrong law has one > 0."""
    rng = np.random.default_rng(SEED + 3)
    for _ in range(200):
        kappa, k_e, k_th, speed = rng.uniform([-1, 0.2, 0.2, 0.2], [1, 5, 5, 2])
        for v in (speed, -speed):
            assert np.linalg.eigvals(jacobian((kappa, k_e, k_th, v))).real.max() < 0
            assert np.linalg.eigvals(jacobian((kappa, k_e, k_th, v), sign=+1.0)).real.max() > 0
    assert report["car.stability"].status == "holds"
    assert report["car.wrong.stability"].status == "fails"


# ---------------------------------------------------------------- refusals
SYSTEM = """
[system]
states = ["e_lat", "theta_e"]
rates = ["v*sin(theta_e)", "omega"]
"""
CLAIM = """
[[claim]]
id = "x"
kind = "positive_definite"
expression = "e_lat**2 + theta_e**2"
variables = ["e_lat", "theta_e"]
"""


STABILITY = """
[[claim]]
id = "s"
kind = "stability"
law = ["v_r", "-theta_e"]
"""


@pytest.mark.parametrize(
    "text, message",
    [
        (SYSTEM.replace('"omega"]', '"omega", "v"]'), "one rate per state (2), got 3"),
        (
            SYSTEM.replace('"e_lat", "theta_e"]\n', '"e_lat", "e_lat"]\n'),
            "name 'e_lat' appears twice",
        ),
        (SYSTEM + "gain = 1\n", "unknown field 'gain'"),
        (SYSTEM.replace("states", "staets"), "unknown field 'staets'"),
        (SYSTEM + STABILITY + 'point = "axle"\n', "field 'point' has no meaning"),
    ],
)
def test_a_bad_system_is_refused_in_one_line(text, message):
    with pytest.raises(ClaimFileError, match=re.escape(message)) as exc:
        parse_claims_text(text + (CLAIM if "[[claim]]" not in text else ""), "f.toml")
    assert "\n" not in str(exc.value)


def test_a_system_name_may_not_shadow_the_vocabulary(checker):
    cf = parse_claims_text(
        SYSTEM.replace('"e_lat", "theta_e"]\n', '"e_x", "theta_e"]\n') + CLAIM, "f.toml"
    )
    with pytest.raises(ClaimFileError, match="name 'e_x' shadows a symbol"):
        checker._defs(cf)


def test_a_loop_with_a_pole_at_the_origin_fails_in_one_line(checker):
    """The mutation run's sin -> cos of sin(theta_e)/theta_e: cos(theta_e)/theta_e has a pole
    at e = 0 that no smoothing removes; the claim fails (it stopped on a LinAlgError), and
    the finite-difference Jacobian near 0 grows as 1/theta_e."""
    text = SYSTEM.replace('"omega"]', '"omega - kappa*v*cos(theta_e)/(1 - kappa*e_lat)"]')
    text = text.replace(
        'states = ["e_lat", "theta_e"]', 'states = ["e_lat", "theta_e"]\nparameters = ["kappa"]'
    )
    law = (
        '"v_r*kappa*cos(theta_e)/(1 - kappa*e_lat) - 4*v_r*e_lat*cos(theta_e)/theta_e - 2*theta_e"'
    )
    cf = parse_claims_text(
        text + STABILITY.replace('["v_r", "-theta_e"]', f'["v_r", {law}]'), "f.toml"
    )
    claim = checker.check_file(cf)[0]
    assert claim.status == "fails" and "not differentiable at e = 0" in claim.note, claim.note

    # independently, in numpy: d(theta_e')/d(e_lat) near e = 0 grows as 1/theta_e under
    # cos, and stays bounded under the published sin
    def slope(trig, th, h=1e-7):
        def rate(e):
            w = 0.5 * np.cos(th) / (1 - 0.5 * e) - 4 * e * trig(th) / th - 2 * th
            return w - 0.5 * np.cos(th) / (1 - 0.5 * e)

        return (rate(h) - rate(-h)) / (2 * h)

    assert abs(slope(np.cos, 1e-4) / slope(np.cos, 1e-2)) > 50
    assert abs(slope(np.sin, 1e-4) / slope(np.sin, 1e-2)) < 1.01


# ---------------------------------------------------------------- the rates tied, mutated
def published_rates(x, kappa, v, omega):
    """The path-frame error of R as De Luca et al. publish it (the file's [system] text)."""
    e, th = x
    return np.array([v * np.sin(th), omega - kappa * v * np.cos(th) / (1 - kappa * e)])


def test_a_mutated_rate_fails_the_tie_and_the_oracle_agrees_with_numpy(checker, report):
    """Every mutant of the [system]'s rates (the mutation run's operators) is judged by the
    oracle and the checker; independently, each mutated rate is read by SymPy's own parser
    and compared with the published rates in numpy at seeded points: wrong exactly where
    they differ, and then car.rates.bicycle does not hold (it fails, the operators'
    category)."""
    from derive.checker.mutation import run_mutants, score

    cf = read_claims_file(CAR)
    outs = run_mutants(checker, cf, report, SEED, only=["car.rates.bicycle"])
    rate_mutants = [o for o in outs if o.mutant.site.kind == "system"]
    assert len(rate_mutants) == len(outs) >= 30
    assert {o.mutant.operator for o in outs} >= {"flip", "drop", "swap", "trig", "cross", "kind"}
    names = {n: sp.Symbol(n, real=True) for n in ("e_lat", "theta_e", "kappa", "v", "omega")}
    names |= {"v_r": sp.Symbol("v_r"), "omega_r": sp.Symbol("omega_r")}
    rng = np.random.default_rng(SEED + 4)
    pts = rng.uniform([-0.9, -3, -1, -2, -2, -2, -2], [0.9, 3, 1, 2, 2, 2, 2], (40, 7))
    for o in outs:
        rates = list(cf.system.rates)
        rates[o.mutant.site.path[0]] = o.mutant.text
        exprs = [sp.sympify(r, locals=names) for r in rates]
        f = sp.lambdify(list(names.values()), exprs)
        gap = max(
            np.abs(np.array(f(*p), float) - published_rates(p[:2], *p[2:5])).max() for p in pts
        )
        assert o.wrong == (gap > 1e-9), (o.mutant.change, gap)
        assert o.caught == o.wrong and o.category_right, (o.mutant.change, o.status, o.note)
        if o.wrong:
            assert o.status == "fails"
    sc = score(outs)
    assert sc["equivalent"] >= 1 and not sc["stopped"]  # 2 sin(x/2) cos(x/2): still true


def test_a_rate_the_loop_claims_miss_is_caught_by_the_tie(checker, report):
    """e_lat' = v sin(2 theta_e) instead of v sin(theta_e): the loop on the circle is still
    exponentially stable about that system (numpy's eigenvalues of the mutated loop agree),
    so car.circle holds under it; only the tie to the derived rates fails."""
    import dataclasses

    cf = read_claims_file(CAR)
    system = dataclasses.replace(cf.system, rates=("v*sin(2*theta_e)", cf.system.rates[1]))
    mcf = dataclasses.replace(cf, system=system)
    got = {c.id: c for c in checker.check_file(mcf)}
    assert got["car.rates.bicycle"].status == "fails", got["car.rates.bicycle"].note
    assert got["car.rates.ackermann"].status == "fails"
    assert got["car.circle"].status == "holds"
    kappa, k_e, k_th, v = VALUES["circle"]

    def mutated(x):
        w = omega_law(x[0], x[1], kappa, k_e, k_th, v)
        return published_rates(x, kappa, v, w) + [v * np.sin(2 * x[1]) - v * np.sin(x[1]), 0]

    h = 1e-6
    jac = np.array([(mutated(h * u) - mutated(-h * u)) / (2 * h) for u in np.eye(2)]).T
    assert np.linalg.eigvals(jac).real.max() < -0.1
    assert (
        abs(got["car.circle"].data["circle_slowest_mode"] - np.linalg.eigvals(jac).real.max())
        < 1e-6
    )


@pytest.mark.parametrize(
    "text, message",
    [
        (SYSTEM + '[[claim]]\nid = "r"\nkind = "system_rates"\n', "needs field 'robot'"),
        (
            '[[claim]]\nid = "r"\nkind = "system_rates"\nrobot = "bicycle"\n',
            "kind 'system_rates' needs a [system] table",
        ),
    ],
)
def test_a_bad_tie_is_refused_in_one_line(text, message):
    with pytest.raises(ClaimFileError, match=re.escape(message)) as exc:
        parse_claims_text(text, "f.toml")
    assert "\n" not in str(exc.value)


TIE = '[[claim]]\nid = "r"\nkind = "system_rates"\nrobot = "ROBOT"\n'


@pytest.mark.parametrize(
    "robot, message", [("omni3", "car-like law needs a (1,1) robot"), ("nosuch", "nosuch")]
)
def test_a_tie_to_a_robot_without_a_path_error_is_refused_in_one_line(checker, robot, message):
    text = SYSTEM.replace("[system]", '[system]\nparameters = ["kappa"]') + TIE.replace(
        "ROBOT", robot
    )
    cf = parse_claims_text(text, "f.toml")
    with pytest.raises(ClaimFileError, match=re.escape(message)) as exc:
        checker.check_file(cf)
    assert "\n" not in str(exc.value) and "field 'robot'" in str(exc.value)


def test_a_tie_needs_the_robots_derivation(model):
    cf = parse_claims_text(SYSTEM + TIE.replace("ROBOT", "bicycle"), "f.toml")
    with pytest.raises(ClaimFileError, match="needs the robots' derivation"):
        Checker(model, derive_control(), SEED).check_file(cf)


def test_system_names_take_part_in_swaps_and_cross_terms():
    """The operators treat a [system]'s names as they treat the vocabulary's: a state is
    swapped for the next state, a gain for the next gain, and the cross term is of the two
    declared states."""
    from derive.checker.mutation import form_mutants, swap_mutants
    from derive.proof.vocabulary import VOCABULARY as VOC

    cf = read_claims_file(CAR)
    swaps = {text for text, *_ in swap_mutants("e_lat**2 + theta_e**2/k_e", VOC, cf.system)}
    assert swaps == {
        "theta_e ** 2 + theta_e ** 2 / k_e",
        "e_lat ** 2 + e_lat ** 2 / k_e",
        "e_lat ** 2 + theta_e ** 2 / k_theta",
    }
    cross = [
        t for op, t, *_ in form_mutants("e_lat**2 + theta_e**2/k_e", cf.system) if op == "cross"
    ]
    assert cross == ["e_lat ** 2 + theta_e ** 2 / k_e + e_lat * theta_e / 10"]
    assert not [op for op, *_ in form_mutants("e_lat**2 + theta_e**2/k_e") if op == "cross"]


# ---------------------------------------------------------------- gaps the new mutants found
def _circle_with(checker, law):
    """car.circle with the file's law V_C replaced by [v_r, law] (a mutant of the run)."""
    import dataclasses

    cf = read_claims_file(CAR)
    mcf = dataclasses.replace(cf, define={**cf.define, "V_C": ["v_r", law]})
    return checker.check(next(c for c in cf.claims if c.id == "car.circle"), mcf, {})


PUBLISHED = (
    "v_r*kappa*cos(theta_e)/(1 - kappa*e_lat) - k_e*v_r*e_lat*sin(theta_e)/theta_e"
    " - k_theta*Abs(v_r)*theta_e"
)


def test_a_pole_on_a_line_through_the_origin_fails_in_one_line(checker):
    """The mutant sin(theta_e) -> sin(e_lat) of the lateral term: theta_e' holds
    k_e v_r e_lat sin(e_lat)/theta_e, finite at e = 0 (and so is its Jacobian there, taken
    with the other state at 0) but infinite on the whole line theta_e = 0, e_lat != 0. It
    stopped on SciPy's "residuals are not finite"; it fails, naming the line. numpy: the
    rate at (t, 0) is not finite for every t, and finite at (t, 1e-3)."""
    claim = _circle_with(checker, PUBLISHED.replace("e_lat*sin(theta_e)", "e_lat*sin(e_lat)"))
    assert claim.status == "fails" and "no value near e = 0" in claim.note, claim.note
    kappa, k_e, k_th, v = VALUES["circle"]

    def theta_rate(e, th):
        with np.errstate(all="ignore"):
            w = v * kappa * np.cos(th) / (1 - kappa * e) - k_e * v * e * np.sin(e) / th
            return w - k_th * abs(v) * th - kappa * v * np.cos(th) / (1 - kappa * e)

    for t in (1e-1, 1e-2, 1e-3, 1e-6):
        assert not np.isfinite(theta_rate(t, 0.0)) and np.isfinite(theta_rate(t, 1e-3))


def test_a_centre_with_an_undefined_second_derivative_is_not_called_unstable(checker):
    """The mutant theta_e -> e_lat in the heading term: e' = v sin(theta_e), theta_e' =
    -(k_e v sin(theta_e)/theta_e + k_theta |v|) e. A centre (+-i sqrt(6) on the circle) with
    a first integral, e^2/2 + F(theta_e), F' = sin/(k_e sinc + k_theta): its orbits neither
    grow nor decay. sin(theta_e)/theta_e has no value at 0 by plain substitution, which made
    the first Lyapunov coefficient NaN and the verdict "unstable"; a NaN l_1 now reads no
    sign, and the claim is not called unstable. scipy: the orbit from (0.1, 0) keeps its
    first integral and its amplitude over 60 s."""
    law = PUBLISHED.replace("k_theta*Abs(v_r)*theta_e", "k_theta*Abs(v_r)*e_lat")
    claim = _circle_with(checker, law)
    assert claim.status != "holds" and "unstable" not in claim.note, claim.note
    assert "imaginary axis" in claim.note and "coefficient not finite" in claim.note
    kappa, k_e, k_th, v = VALUES["circle"]

    def f(_t, x):
        e, th = x
        return [v * np.sin(th), -(k_e * v * np.sinc(th / np.pi) + k_th * abs(v)) * e]

    sol = solve_ivp(f, (0, 60), [0.1, 0.0], rtol=1e-11, atol=1e-13, dense_output=True)
    from scipy.integrate import quad

    def first_integral(x):
        F = quad(lambda a: np.sin(a) / (k_e * np.sinc(a / np.pi) + k_th), 0, x[1])[0]
        return x[0] ** 2 / 2 + v * F

    h0 = first_integral(sol.y[:, 0])
    drift = max(abs(first_integral(sol.sol(t)) - h0) for t in np.linspace(0, 60, 25))
    assert drift < 1e-8 * h0 and np.abs(sol.y[0, -200:]).max() > 0.05
    jac = np.array([[0, v], [-(k_e * v + k_th * abs(v)), 0]])
    assert (
        np.allclose(np.linalg.eigvals(jac).real, 0)
        and abs(np.linalg.eigvals(jac).imag.max() - np.sqrt(6)) < 1e-12
    )


def test_every_loop_claim_reads_the_system_rates(checker, report):
    """The reads of the mutation run: for each loop claim but the tie that owns the rates,
    flipping the first rate's first term (e_lat' = -v sin(theta_e)) changes its result;
    the tie on the Ackermann robot reads them too."""
    from derive.checker.mutation import SYSTEM, owners, reads

    cf = read_claims_file(CAR)
    assert owners(cf)[SYSTEM] == "car.rates.bicycle"
    pairs = {r.claim_id: r for r in reads(checker, cf, report) if r.name == SYSTEM}
    assert set(pairs) == {"car.rates.ackermann", "car.loop", "car.Vdot", "car.Vdot.sign"} | {
        "car.wrong.Vdot",
        "car.wrong.Vdot.sign",
    }
    assert all(r.changed and not r.stopped for r in pairs.values()), pairs
