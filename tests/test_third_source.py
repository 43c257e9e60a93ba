"""Issue 30: the checker on cases of the kinds a third source met (tests/data/third_source.toml).

Each verdict is asserted and confirmed independently of the checker: the axle error
dynamics (Kanayama et al. 1990, eq. 5) written out in numpy, eigenvalues of their
finite-difference Jacobian at e = 0, scipy simulations, and seeded random points.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from derive.checker.checker import Checker
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.claimfile import read_claims_file
from derive.proof.vocabulary import VOCABULARY

THIRD = Path(__file__).parent / "data" / "third_source.toml"


@pytest.fixture(scope="module")
def report(model):
    checker = Checker(model, derive_control(), SEED)
    return {c.id: c for c in checker.check_file(read_claims_file(THIRD))}


# ---------------------------------------------------------------- hand-written error dynamics
def axle_rate(law):
    """e' of the axle point under a law (v, omega) = law(e), reference (v_r, omega_r)."""

    def f(e, v_r, omega_r, **gains):
        v, omega = law(e, v_r, omega_r, **gains)
        return np.array(
            [
                omega * e[1] - v + v_r * np.cos(e[2]),
                -omega * e[0] + v_r * np.sin(e[2]),
                omega_r - omega,
            ]
        )

    return f


def jacobian_eigenvalues(f, **params) -> np.ndarray:
    h = 1e-6
    cols = [(f(h * u, **params) - f(-h * u, **params)) / (2 * h) for u in np.eye(3)]
    return np.linalg.eigvals(np.array(cols).T)


def law_gap(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + v_r * (
        k_y * e[1] + (k_phi - k_x) * np.sin(e[2])
    )


def law_14(e, v_r, omega_r, k_x, k_1):
    return k_x * e[0] + v_r * np.cos(e[2]), omega_r + k_1 * v_r * e[1]


def kanayama(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + v_r * (k_y * e[1] + k_phi * np.sin(e[2]))


def condition_holds(condition: str, point: dict[str, float]) -> bool:
    """A condition "a > b and c > d (local, ...)" evaluated at a point (numbers only)."""
    body = condition.split(" (local")[0]
    env = {"__builtins__": {}}
    return all(eval(part, env, dict(point)) for part in body.split(" and "))  # noqa: S307


# ---------------------------------------------------------------- (1) assumptions
def test_conditions_under_assumptions_are_in_the_users_symbols(report):
    for cid in ("asm.gap", "asm.sign"):
        c = report[cid]
        assert c.status == "conditional", c.note
        names = set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", c.condition)) - {"and", "local"}
        assert names <= set(VOCABULARY), (cid, c.condition)
        assert "_s" not in c.note + c.detail, c.note


def test_a_gain_condition_under_an_assumption_matches_the_eigenvalues(report):
    """asm.gap's condition, in k_x, k_y, k_phi, v_r, omega_r, agrees with the eigenvalues of
    the hand-written loop at random points of the assumed set k_phi >= 2 k_y."""
    cond = report["asm.gap"].condition
    rng = np.random.default_rng(30)
    f = axle_rate(law_gap)
    agree = n = 0
    while n < 300:
        p = dict(
            v_r=rng.uniform(0.2, 2),
            omega_r=rng.uniform(-1.5, 1.5),
            k_x=rng.uniform(0.2, 6),
            k_y=rng.uniform(0.2, 2),
        )
        p["k_phi"] = 2 * p["k_y"] + rng.uniform(0, 3)
        top = jacobian_eigenvalues(f, **p).real.max()
        if abs(top) < 1e-3:
            continue
        n += 1
        agree += (top < 0) == condition_holds(cond, p)
    assert agree / n >= 0.99


def test_a_parameter_is_never_a_state_and_the_slack_keeps_the_sign(report):
    """k_1 < 1 and k_y < 1 (with k_1, k_y > 0) keep the loops stable: every eigenvalue of the
    hand-written loops has Re < 0 at random points of the assumed sets (omega_r != 0)."""
    for cid in ("asm.k1", "asm.ky"):
        assert report[cid].status == "holds", report[cid].note
        assert "depends on the state" not in report[cid].note + report[cid].detail
    rng = np.random.default_rng(31)
    for _ in range(200):
        v_r, omega_r = rng.uniform(0.2, 2), rng.choice([-1, 1]) * rng.uniform(0.1, 1.5)
        k_x, small = rng.uniform(0.2, 2), rng.uniform(0.02, 1)
        ev = jacobian_eigenvalues(axle_rate(law_14), v_r=v_r, omega_r=omega_r, k_x=k_x, k_1=small)
        assert ev.real.max() < 0
        ev = jacobian_eigenvalues(
            axle_rate(kanayama), v_r=v_r, omega_r=omega_r, k_x=k_x, k_y=small, k_phi=k_x
        )
        assert ev.real.max() < 0


def test_a_sign_condition_under_an_assumption_is_the_quadratic_forms(report):
    """asm.sign reads 1 >= k_x: e_x^2/2 + e_y^2/2 - k_x e_x e_y >= 0 iff |k_x| <= 1, checked
    by the form's smallest eigenvalue at random points with k_x >= k_y."""
    cond = report["asm.sign"].condition
    rng = np.random.default_rng(32)
    for _ in range(300):
        k_y = rng.uniform(0.2, 2)
        k_x = k_y + rng.uniform(0, 2)
        if abs(k_x - 1) < 1e-3:
            continue
        low = np.linalg.eigvalsh(np.array([[0.5, -k_x / 2], [-k_x / 2, 0.5]])).min()
        assert (low >= 0) == condition_holds(cond, {"k_x": k_x, "k_y": k_y})


# ---------------------------------------------------------------- (2) no check on sp.limit
def samson(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + k_y * v_r * e[1] * np.sinc(
        e[2] / np.pi
    ) + k_phi * e[2]


def test_removable_singularities_with_a_dynamic_law_are_decided(report):
    """Samson's law (either spelling) under computed torque: z decays, and the kinematic loop
    is exponentially stable at random admissible points (hand-written, numpy eigenvalues)."""
    for cid in ("sinc.dynamic", "sinc.product_dynamic"):
        c = report[cid]
        assert c.status == "holds", c.note
        assert "stopped" not in c.note and "Error" not in c.note
    c = report["sinc.dynamic_circle"]
    assert c.status == "holds", c.note
    mode = float(re.search(r"Re\(lambda\) = (-?[\d.]+)", c.note).group(1))
    kinematic = jacobian_eigenvalues(
        axle_rate(samson_product), v_r=1.0, omega_r=0.3, k_x=8.0, k_y=10.0, k_phi=12.0
    )
    assert abs(mode - kinematic.real.max()) < 1e-3  # z decays faster than the e-loop
    rng = np.random.default_rng(33)
    f = axle_rate(samson)
    for _ in range(200):
        p = dict(
            v_r=rng.uniform(0.2, 2),
            omega_r=rng.uniform(-1.5, 1.5),
            k_x=rng.uniform(0.2, 2),
            k_y=rng.uniform(0.2, 2),
            k_phi=rng.uniform(0.2, 2),
        )
        assert jacobian_eigenvalues(f, **p).real.max() < 0


def test_lasalle_at_d0_on_a_line_is_decided_and_simulated(report):
    """(14) with (18) at d = 0, omega_r = 0: 'holds' (asymptotic), confirmed by a simulation
    of the hand-written (e, z) loop (z' = -Mbar^-1 K z at d = 0, V = V_d + z): the composite
    W + z^T Mbar z/2 decreases and falls by two orders of magnitude in 3000 s."""
    from scipy.integrate import solve_ivp

    c = report["lasalle.prop3_line0"]
    assert c.status == "holds", c.note
    assert "asymptotically" in c.note
    m_c, m_w, L, I_c, I_m = 2.3, 0.28, 0.1, 0.01, 0.0021
    mass, inertia = m_c + 2 * m_w, I_c + 2 * m_w * L**2 + 2 * I_m
    v_r, k_x, k_1, K_1, K_2 = 1.0, 8.0, 10.0, 25.0, 25.0

    def rate(_t, x):
        e, z = x[:3], x[3:]
        v, omega = law_14(e, v_r, 0.0, k_x, k_1)
        v, omega = v + z[0], omega + z[1]
        return [
            omega * e[1] - v + v_r * np.cos(e[2]),
            -omega * e[0] + v_r * np.sin(e[2]),
            -omega,
            -K_1 / mass * z[0],
            -K_2 / inertia * z[1],
        ]

    def Wc(x):
        e, z = x[:3], x[3:]
        W = e[0] ** 2 / 2 + e[1] ** 2 / 2 + (1 - np.cos(e[2])) / k_1
        return W + (mass * z[0] ** 2 + inertia * z[1] ** 2) / 2

    x0 = np.array([0.1, -0.1, 0.2, 0.05, -0.05])
    t = [0, 10, 100, 1000, 3000]
    sol = solve_ivp(rate, (0, 3000), x0, t_eval=t, rtol=1e-10, atol=1e-13, method="LSODA")
    values = [Wc(sol.y[:, i]) for i in range(len(t))]
    assert all(b < a for a, b in zip(values, values[1:], strict=False))
    assert values[-1] < values[0] / 100


# ---------------------------------------------------------------- (3) values first
def com_rate(law, d):
    """e' of the centre of mass C_c (a distance d behind the axle: lateral speed -d omega)."""

    def f(e, v_r, omega_r, **gains):
        v, omega = law(e, v_r, omega_r, **gains)
        return np.array(
            [
                omega * e[1] - v + v_r * np.cos(e[2]),
                -omega * e[0] + v_r * np.sin(e[2]) + d * omega,
                omega_r - omega,
            ]
        )

    return f


@pytest.mark.parametrize("cid", ["values.circle", "values.line", "values.circle_dynamic"])
def test_named_values_decide_before_a_missing_gain(report, cid):
    """k_1 has no value, but d = 0.02 decides: on the circle f(0) = d omega_r != 0 for every
    k_1; on the line the loop is unstable for every k_1 (hand-written, numpy eigenvalues)."""
    c = report[cid]
    assert c.status == "fails", c.note
    assert c.condition == ""
    assert c.counterexample and c.counterexample["d"] == 0.02
    f = com_rate(law_14, 0.02)
    for k_1 in (0.5, 2.0, 10.0, 50.0):
        if cid == "values.line":
            ev = jacobian_eigenvalues(f, v_r=1.0, omega_r=0.0, k_x=8.0, k_1=k_1)
            assert ev.real.max() > 1e-3
        else:
            f0 = f(np.zeros(3), v_r=1.0, omega_r=0.3, k_x=8.0, k_1=k_1)
            assert abs(f0[1] - 0.006) < 1e-12


# ---------------------------------------------------------------- (7) reverse driving
def _point(text: str) -> dict[str, float]:
    """The first {name: value, ...} of a note."""
    body = re.search(r"\{([^}]*)\}", text).group(1)
    return {k.strip(): float(v) for k, v in (item.split(":") for item in body.split(","))}


def test_a_verdict_on_v_r_positive_names_reverse_driving_where_it_fails(report):
    """Kanayama's law holds for v_r > 0 and the note says it is unstable for v_r < 0: at
    v_r = -1 with Section V's gains the hand-written loop has lambda = 11.1, and at the
    note's own example point an eigenvalue with Re > 0. Samson's law is stable reversing
    (random points, hand-written), and its note says nothing of v_r < 0."""
    c = report["reverse.kanayama"]
    assert c.status == "holds" and "v_r > 0" in c.note
    assert "unstable for v_r < 0" in c.note
    f = axle_rate(kanayama)
    ev = jacobian_eigenvalues(f, v_r=-1.0, omega_r=0.3, k_x=8.0, k_y=10.0, k_phi=12.0)
    assert abs(ev.real.max() - 11.1) < 0.05
    example = _point(c.detail.split("reverse driving: ")[1])
    assert example["v_r"] < 0
    assert jacobian_eigenvalues(f, **example).real.max() > 0
    s = report["reverse.samson"]
    assert s.status == "holds" and "v_r < 0" not in s.note + s.detail
    rng = np.random.default_rng(34)
    for _ in range(200):
        p = dict(
            v_r=-rng.uniform(0.2, 2),
            omega_r=rng.uniform(-1.5, 1.5),
            k_x=rng.uniform(0.2, 2),
            k_y=rng.uniform(0.2, 2),
            k_phi=rng.uniform(0.2, 2),
        )
        assert jacobian_eigenvalues(axle_rate(samson), **p).real.max() < 0


# ---------------------------------------------------------------- (6) a cross term in W
def W_cross(e, k_x, k_y):
    return e[0] ** 2 / 2 + e[1] ** 2 / 2 - k_x * e[0] * e[1] + (1 - np.cos(e[2])) / k_y


def test_a_cross_term_gets_sylvesters_condition(report):
    """pd.cross reads conditional: k_x < 1 (as a sign claim's minors would), and so does the
    claim under k_x >= k_y. Confirmed at random gains: the finite-difference Hessian of W at
    0 is positive definite and W > 0 at random e != 0 near 0 iff the condition holds, and
    for k_x > 1 W < 0 at e = (t, t, 0)."""
    for cid in ("pd.cross", "pd.cross_assumed"):
        c = report[cid]
        assert (c.status, c.condition) == ("conditional", "k_x < 1"), c.note
    rng = np.random.default_rng(36)
    h = 1e-4
    for _ in range(200):
        k_x, k_y = rng.uniform(0.2, 2), rng.uniform(0.2, 2)
        if abs(k_x - 1) < 1e-2:
            continue
        H = np.array(
            [
                [
                    (
                        W_cross(h * (a + b), k_x, k_y)
                        - W_cross(h * (a - b), k_x, k_y)
                        - W_cross(h * (b - a), k_x, k_y)
                        + W_cross(-h * (a + b), k_x, k_y)
                    )
                    / (4 * h * h)
                    for b in np.eye(3)
                ]
                for a in np.eye(3)
            ]
        )
        holds = condition_holds(report["pd.cross"].condition, {"k_x": k_x, "k_y": k_y})
        assert (np.linalg.eigvalsh(H).min() > 0) == holds
        es = rng.normal(size=(50, 3)) * 0.1
        assert all(W_cross(e, k_x, k_y) > 0 for e in es) or not holds
        if not holds:
            assert W_cross(np.array([0.1, 0.1, 0.0]), k_x, k_y) < 0


# ---------------------------------------------------------------- (4) what W' = 0 forces
def samson_product(e, v_r, omega_r, k_x, k_y, k_phi):
    spelled = 2 * np.sin(e[2] / 2) * np.cos(e[2] / 2) / e[2] if e[2] != 0 else 1.0
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + k_y * v_r * e[1] * spelled + k_phi * e[2]


def W_S(e, k_y, **_):
    return (e[0] ** 2 + e[1] ** 2) / 2 + e[2] ** 2 / (2 * k_y)


def W_K(e, k_y, **_):
    return (e[0] ** 2 + e[1] ** 2) / 2 + (1 - np.cos(e[2])) / k_y


def W_rate(W, law, e, p):
    """W' = grad W . e' (central differences of W, hand-written error dynamics)."""
    h = 1e-6
    grad = np.array([(W(e + h * u, **p) - W(e - h * u, **p)) / (2 * h) for u in np.eye(3)])
    return float(grad @ axle_rate(law)(e, **p))


NAMES = ("e_x", "e_y", "e_phi")


@pytest.mark.parametrize(
    "cid, W, law",
    [("barbalat.product", W_S, samson_product), ("reverse.kanayama", W_K, kanayama)],
)
def test_barbalat_lists_only_what_w_dot_zero_forces(report, cid, W, law):
    """Each variable the note says W' = 0 forces is forced (W' < 0 at random points where it
    is not 0), each other one is not (W' = 0 at points where only it is nonzero); the note's
    W' has the half angles cancelled."""
    text = report[cid].detail or report[cid].note
    gives = re.search(r"Barbalat gives only ([^;(]*)", text).group(1)
    listed = set(re.findall(r"(e_\w+) -> 0", gives))
    assert "sin(e_phi/2)" not in text
    rng = np.random.default_rng(35)
    for _ in range(100):
        p = dict(v_r=rng.uniform(0.2, 2), omega_r=rng.uniform(-1.5, 1.5), k_x=rng.uniform(0.2, 2))
        p |= dict(k_y=rng.uniform(0.2, 2), k_phi=rng.uniform(0.2, 2))
        for i, name in enumerate(NAMES):
            e = np.zeros(3)
            e[i] = rng.choice([-1, 1]) * rng.uniform(0.05, 1.0)
            rate = W_rate(W, law, e, p)
            if name in listed:
                assert rate < -1e-8, (name, rate)
            else:
                assert abs(rate) < 1e-8, (name, rate)


# ---------------------------------------------------------------- (5) beyond polynomial forms
def test_monotone_transforms_of_squares_are_definite_whatever_the_spelling(report):
    """sqrt(1 + q) - 1 and q/(1 + sqrt(1 + q)) (q = e_x^2 + e_y^2) are one function (equal at
    random points) and both claims hold; so do sqrt(k_x + q) - sqrt(k_x) and 1 - 1/(1 + q):
    W > 0 at random points x != 0 and W(0) = 0. The sign error sqrt(1 + e_x^2 - e_y^2) - 1
    fails, at a counterexample where W < 0 numerically."""
    for cid in ("pd.sqrt", "pd.sqrt_rationalized", "pd.sqrt_gain", "pd.rational"):
        assert report[cid].status == "holds", (cid, report[cid].note)
    rng = np.random.default_rng(37)
    for _ in range(300):
        e = rng.normal(size=3) * rng.choice([0.01, 0.3, 2.0])
        k_x, k_y = rng.uniform(0.2, 2, 2)
        q = e[0] ** 2 + e[1] ** 2
        a = np.sqrt(1 + q) - 1 + (1 - np.cos(e[2])) / k_y
        b = q / (1 + np.sqrt(1 + q)) + (1 - np.cos(e[2])) / k_y
        assert abs(a - b) <= 1e-12 * (1 + abs(a))
        assert b > 0 or abs(np.cos(e[2]) - 1) < 1e-15 and q == 0
        assert np.sqrt(k_x + q) - np.sqrt(k_x) + e[2] ** 2 / 2 > 0
        assert 1 - 1 / (1 + q) + (1 - np.cos(e[2])) / k_y > 0
    c = report["pd.sqrt_wrong"]
    assert c.status == "fails", c.note
    p = c.counterexample
    assert np.sqrt(1 + p["e_x"] ** 2 - p["e_y"] ** 2) - 1 + p["e_phi"] ** 2 < 0


# ---------------------------------------------------------------- spellings
def test_three_spellings_of_a_rate_and_of_a_function_read_alike(report):
    """The rate and W spelled three ways are the same functions (equal at random points) and
    read alike: the rates hold, the Ws are positive definite, the stability claim with the
    second W has the first one's verdict."""
    for cid in ("spelling.rate1", "spelling.rate2", "spelling.rate3"):
        assert report[cid].status == "holds", report[cid].note
    for cid in ("spelling.W2", "spelling.W3"):
        assert report[cid].status == "holds", report[cid].note
    assert report["spelling.stability"].status == report["reverse.kanayama"].status == "holds"
    rng = np.random.default_rng(38)
    for _ in range(200):
        x, k_y = rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 2)
        rates = (
            np.sin(x) ** 2,
            (1 - np.cos(2 * x)) / 2,
            4 * np.sin(x / 2) ** 2 * np.cos(x / 2) ** 2,
        )
        assert np.ptp(rates) < 1e-12
        Ws = (1 - np.cos(x), 2 * np.sin(x / 2) ** 2, 1 - np.cos(x / 2) ** 2 + np.sin(x / 2) ** 2)
        assert np.ptp(np.array(Ws) / k_y) < 1e-12


# ---------------------------------------------------------------- a factor in a condition
def law_heading(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + v_r * (
        k_y * e[1] + (k_phi - 1) * np.sin(e[2])
    )


def _hand_truth(cid: str, condition: str, rng: np.random.Generator) -> bool:
    """Is claim ``cid`` true on the set ``condition`` (one comparison in k_x or k_phi)?
    By hand, at random gains inside the set: the cross-term W's and sign form's 2x2 matrix
    [[1/2, -k_x/2], [-k_x/2, 1/2]] (a negative eigenvalue: false), the heading law's
    Jacobian eigenvalues (one with Re > 0: false)."""
    env = {"__builtins__": {}}
    for _ in range(4000):
        p = {g: 10 ** rng.uniform(-1.5, 1.5) for g in ("k_x", "k_y", "k_phi", "v_r")}
        p["omega_r"] = rng.uniform(-1.5, 1.5)
        if not eval(condition, env, dict(p)):  # noqa: S307 (a condition of the test file)
            continue
        if cid in ("cond.sylvester", "cond.sign"):
            low = np.linalg.eigvalsh([[0.5, -p["k_x"] / 2], [-p["k_x"] / 2, 0.5]]).min()
            if low < (1e-9 if cid == "cond.sylvester" else -1e-9):
                return False
        else:
            top = jacobian_eigenvalues(axle_rate(law_heading), **p).real.max()
            if top > 1e-7:
                return False
    return True


@pytest.fixture(scope="module")
def factor_outcomes(model, report):
    from derive.checker.mutation import run_mutants

    checker = Checker(model, derive_control(), SEED)
    return run_mutants(checker, read_claims_file(THIRD), report, SEED, operators=("factor",))


def test_a_factor_in_a_stated_condition_is_caught(report, factor_outcomes):
    """The mutation run's "factor" operator on the stated conditions of the file (each number
    doubled and halved, k_x >= k_y -> k_x >= 2 k_y): the claims stating the exact condition
    their check derives hold, and of each pair of mutants the loosened one (k_x < 2,
    k_phi > 0.5) is wrong and does not read holds (fails, or conditional on the condition it
    is off from), the tightened one is still true and holds. The oracle's 'wrong' agrees
    with the hand-written matrices and eigenvalues; every wrong mutant is caught, all in
    their category, no check stops."""
    for cid in ("cond.sylvester", "cond.sign", "cond.heading"):
        assert report[cid].status == "holds", report[cid].note
    from derive.checker.mutation import score

    result = score(factor_outcomes)
    assert result["stopped"] == [] and result["missed"] == []
    assert result["category_right"] == result["category_scored"] == len(factor_outcomes)
    rng = np.random.default_rng(39)
    seen = {}
    for o in factor_outcomes:
        if o.mutant.claim_id not in ("cond.sylvester", "cond.sign", "cond.heading"):
            continue
        true = _hand_truth(o.mutant.claim_id, o.mutant.text, rng)
        assert o.wrong is (not true), (o.mutant.change, o.wrong)
        assert (o.status == "holds") is true, (o.mutant.change, o.status, o.note)
        if not true:
            assert o.status in ("fails", "conditional") and o.caught, (o.mutant.change, o.note)
        seen[o.mutant.claim_id, true] = o.mutant.text
    assert len(seen) == 6, seen  # a loosened and a tightened mutant of each
    assert {op for o in factor_outcomes for op in [o.mutant.operator]} == {"factor"}
    assert {o.mutant.claim_id for o in factor_outcomes} >= {"asm.gap", "asm.sign", "asm.k1"}


# ---------------------------------------------------------------- notes are evidence
def W_15(e, k_1, **_):
    return (e[0] ** 2 + e[1] ** 2) / 2 + (1 - np.cos(e[2])) / k_1


#: The hand-written law and W of each printed form the file's kinematic claims name.
HAND_LAWS = {
    "kanayama": kanayama,
    "V_G": law_gap,
    "V_14": law_14,
    "V_S": samson,
    "V_S2": samson_product,
    "V_H": law_heading,
}
HAND_W = {"W_K": W_K, "W_K2": W_K, "W_S": W_S, "W_15": W_15}
NUMBER = r"(-?\d[\d.]*(?:e[+-]?\d+)?)"


def _gains(law, rng) -> dict[str, float]:
    import inspect

    names = [n for n in inspect.signature(law).parameters if n != "e"]
    p = {n: float(rng.uniform(0.2, 2)) for n in names}
    p["omega_r"] = float(rng.uniform(-1.5, 1.5))
    return p


def _only(law, p: dict[str, float]) -> dict[str, float]:
    import inspect

    return {k: v for k, v in p.items() if k in inspect.signature(law).parameters}


def _tuple_point(text: str) -> dict[str, float]:
    """(name = value, ...) of a counterexample in a note."""
    return {k.strip(): float(v) for k, v in (kv.split("=") for kv in text.split(","))}


def test_every_statement_of_a_note_is_computed(report):
    """Each statement the file's notes make, confirmed by hand (numpy, the error dynamics
    written out): every printed W' equals grad W . e' at random points; each "Barbalat gives
    only v -> 0" lists exactly the variables alone making W' negative; each "lambda = x at
    {...}" (an unstable or a reverse-driving example) is the largest real part of the
    hand-written Jacobian's eigenvalues there; each "other equilibria ... e_phi = pi" is an
    equilibrium; each stated stability condition agrees with the eigenvalues at random
    gains of the assumed set; each counterexample "violated at (...)" / "W < 0 at (...)"
    has the printed quantity of the wrong sign there."""
    import sympy as sp

    cf = read_claims_file(THIRD)
    rng = np.random.default_rng(40)
    env = {"__builtins__": {}, "cos": np.cos, "sin": np.sin, "sqrt": np.sqrt}
    seen = dict.fromkeys(("rate", "barbalat", "lambda", "pi", "condition", "counterexample"), 0)
    for entry in cf.claims:
        c = report[entry.id]
        text = c.detail or c.note
        if entry.kind in ("nonnegative", "nonpositive", "positive_definite"):
            m = re.search(r"(?:violated at|W < 0 at) \(([^()]*)\)", text)
            if m and entry.get("expression"):
                p = _tuple_point(m.group(1))
                q = eval(entry.get("expression"), env, dict(p))  # noqa: S307 (the file's text)
                assert (q > 0) if entry.kind == "nonpositive" else (q < 0), (entry.id, q)
                seen["counterexample"] += 1
            continue
        if entry.kind != "stability" or entry.get("dynamic_law"):
            continue
        law = HAND_LAWS[entry.get("law")]
        values = cf.values[entry.get("values")] if entry.get("values") else {}
        f = axle_rate(law) if entry.get("point") == "axle" else com_rate(law, values.get("d", 0))
        W = HAND_W.get(entry.get("lyapunov"))
        rate = re.search(r"W' = (.+?)(?: \(at d = 0: [^)]*\))?: (?:Barbalat|not shown)", text)
        if rate and entry.get("point") == "axle":
            expr = sp.sympify(rate.group(1))
            syms = sorted(expr.free_symbols, key=str)
            fn = sp.lambdify(syms, expr, "numpy")
            for _ in range(30):
                p = _gains(law, rng)
                e = rng.uniform(-1, 1, 3)
                point = {**p, "e_x": e[0], "e_y": e[1], "e_phi": e[2]}
                by_hand = W_rate(W, law, e, p)
                printed = fn(*[point[t.name] for t in syms])
                assert abs(printed - by_hand) < 1e-6 * (1 + abs(by_hand)), (entry.id, rate.group(1))
            seen["rate"] += 1
        gives = re.search(r"Barbalat gives only ([^;(]*)", text)
        if gives and entry.get("point") == "axle":
            listed = set(re.findall(r"(e_\w+) -> 0", gives.group(1)))
            for _ in range(20):
                p = _gains(law, rng)
                for i, name in enumerate(NAMES):
                    e = np.zeros(3)
                    e[i] = rng.choice([-1, 1]) * rng.uniform(0.05, 1.0)
                    assert (W_rate(W, law, e, p) < -1e-8) == (name in listed), (entry.id, name)
            seen["barbalat"] += 1
        for m in re.finditer(r"lambda = " + NUMBER + r"(?: ± [\d.e+-]+i)? at \{([^}]*)\}", text):
            p = {**values, **_point("{" + m.group(2) + "}")}
            top = jacobian_eigenvalues(f, **_only(law, p)).real.max()
            shown = float(m.group(1))
            assert top > 0 and abs(top - shown) < 6e-3 * (1 + abs(shown)), (entry.id, top, shown)
            seen["lambda"] += 1
        if "other equilibria with e_x = e_y = 0: e_phi = pi" in text:
            for _ in range(20):
                p = _gains(law, rng)
                assert np.abs(f(np.array([0.0, 0.0, np.pi]), **p)).max() < 1e-9, entry.id
            seen["pi"] += 1
        if c.status == "conditional" and not values:
            assumed = entry.get("assume") or []
            agree = n = 0
            while n < 200:
                p = _gains(law, rng)
                if not all(eval(a, {"__builtins__": {}}, dict(p)) for a in assumed):  # noqa: S307
                    continue
                top = jacobian_eigenvalues(f, **p).real.max()
                if abs(top) < 1e-3:
                    continue
                n += 1
                agree += (top < 0) == condition_holds(c.condition, p)
            assert agree / n >= 0.99, (entry.id, agree, n)
            seen["condition"] += 1
    assert all(seen.values()), seen


def _hand_pd(text: str, gains: list[dict[str, float]], rng) -> bool:
    """A W written in Python (a mutant's text) positive definite at every gain point: W(0) = 0,
    W >= 0 at random states (far ones too) and a finite-difference Hessian at 0 > 0."""
    env = {"sqrt": np.sqrt, "cos": np.cos, "sin": np.sin, "__builtins__": {}}

    def W(x, p):
        return eval(text, env, {"e_x": x[0], "e_y": x[1], "e_phi": x[2], **p})  # noqa: S307

    for p in gains:
        if abs(W(np.zeros(3), p)) > 1e-12:
            return False
        xs = rng.uniform(-1, 1, (3, 300)) * np.array([[3.0], [3.0], [np.pi]])
        if np.min(W(xs, p)) < -1e-12:
            return False
        h = 1e-4
        H = np.array(
            [
                [
                    (W(h * (u + v), p) - W(h * (u - v), p) - W(h * (v - u), p) + W(-h * (u + v), p))
                    / (4 * h * h)
                    for v in np.eye(3)
                ]
                for u in np.eye(3)
            ]
        )
        if np.linalg.eigvalsh((H + H.T) / 2).min() <= 1e-6:
            return False
    return True


def test_the_oracle_judges_a_definite_mutant_inside_the_stated_set(model, report):
    """Mutants of a positive-definite claim that states k_x < 1 (cond.sylvester) or reads
    conditional on it (pd.cross) are wrong only where they are false inside that set: the
    oracle's answer agrees with a hand-written check at random gains with k_x < 1 (numpy W at
    random states, a finite-difference Hessian), and every wrong one is caught."""
    from derive.checker.mutation import run_mutants

    checker = Checker(model, derive_control(), SEED)
    outcomes = run_mutants(
        checker,
        read_claims_file(THIRD),
        report,
        SEED,
        only=["cond.sylvester", "pd.cross"],
        operators=("flip", "double", "swap", "cross"),
    )
    rng = np.random.default_rng(41)
    gains = [
        {"k_x": float(rng.uniform(0.01, 0.99)), "k_y": float(10 ** rng.uniform(-1, 1))}
        for _ in range(30)
    ]
    truths = set()
    known = {"e_x", "e_y", "e_phi", "k_x", "k_y", "sqrt", "cos", "sin"}
    for o in outcomes:
        if set(re.findall(r"[A-Za-z_]\w*", o.mutant.text)) - known:
            continue  # a swap into a symbol the hand check does not sample
        true = _hand_pd(o.mutant.text, gains, rng)
        assert o.wrong is (not true), (o.mutant.claim_id, o.mutant.change, o.wrong)
        assert o.caught or true, (o.mutant.change, o.status)
        truths.add(true)
    assert truths == {True, False}  # both kinds among them (a flipped cross term is true)
