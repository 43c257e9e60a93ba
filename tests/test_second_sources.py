"""Second sources: published laws beyond the paper, as claims files, read as the literature says.

Each file's verdicts are asserted, and each verdict is confirmed independently of the checker:
the axle error dynamics (Kanayama et al. 1990, eq. 5) written out in numpy, eigenvalues of a
finite-difference Jacobian at the reference, and scipy simulations of the closed loop.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from derive.checker.checker import Checker
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.claimfile import PAPER_CLAIMS, read_claims_file

CLAIMS = PAPER_CLAIMS.parent

#: (status, condition, text in the note) per claim, as the literature says.
EXPECTED = {
    "kanayama1990.toml": {
        "kanayama1990.V": ("holds", "", "W(0) = 0"),
        "kanayama1990.Vdot": ("holds", "", "symbolic residual 0"),
        "kanayama1990.Vdot.sign": ("conditional", "v_r >= 0", "sign-definite only if v_r >= 0"),
        "kanayama1990.stability": ("holds", "", "exponentially stable"),
        "kanayama1990.circle": ("holds", "", "Re(lambda) = -0.915 1/s"),
        "kanayama1990.stop": ("fails", "", "not asymptotic"),
    },
    "fierro_lewis1997.toml": {
        "fierro.Wcdot": ("holds", "", "symbolic residual 0"),
        "fierro.gains": ("holds", "", "not needed: v_r >= 0"),
        "fierro.one_gain": ("conditional", "4*K_2*k_phi*k_y*v_r >= 1", "checked at 400 points"),
        "fierro.derived": (
            "conditional",
            "4*K_1*k_x >= 1 and 4*K_2*k_phi*k_y*v_r >= 1",
            "principal minors of the quadratic form",
        ),
        "fierro.circle": ("holds", "", "exponentially stable"),
    },
    "samson.toml": {
        "samson.V": ("holds", "", "W(0) = 0"),
        "samson.Vdot": ("holds", "", "symbolic residual 0"),
        "samson.Vdot.sign": ("holds", "", "sign proven"),
        "samson.stability": ("holds", "", "exponentially stable"),
        "samson.circle": ("holds", "", "exponentially stable"),
        "samson.reverse": ("holds", "", "exponentially stable"),
        "samson.stop": ("fails", "", "not asymptotic"),
    },
    "lee2001.toml": {
        "lee.V": ("holds", "", "W(0) = 0"),
        "lee.Vdot": ("holds", "", "symbolic residual 0"),
        "lee.Vdot.sign": ("holds", "", "sign proven"),
        "lee.stability": ("holds", "", "exponentially stable"),
        "lee.circle": ("holds", "", "Re(lambda) = -0.915 1/s"),
        "lee.reverse": ("holds", "", "exponentially stable"),
        "lee.stop": ("fails", "", "not asymptotic"),
    },
    "canudas1993.toml": {
        "canudas.Vdot": ("holds", "", "symbolic residual 0"),
        "canudas.Vdot.sign": ("fails", "", "sign violated at"),
        "canudas.stability": ("holds", "", "exponentially stable"),
        "canudas.circle": ("holds", "", "Re(lambda) = -0.915 1/s"),
        "canudas.line": ("holds", "", "exponentially stable"),
    },
}


@pytest.fixture(scope="module")
def reports(model):
    checker = Checker(model, derive_control(), SEED)
    return {
        name: {c.id: c for c in checker.check_file(read_claims_file(CLAIMS / name))}
        for name in EXPECTED
    }


@pytest.mark.parametrize("name, cid", [(n, c) for n, claims in EXPECTED.items() for c in claims])
def test_verdicts_read_as_the_literature_says(reports, name, cid):
    c = reports[name][cid]
    status, condition, note = EXPECTED[name][cid]
    assert (c.status, c.condition) == (status, condition), c.note
    assert note in c.note, c.note
    assert len(c.note) <= 300


# ---------------------------------------------------------------- independent numerics
def kanayama(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + v_r * (k_y * e[1] + k_phi * np.sin(e[2]))


def samson(e, v_r, omega_r, k_x, k_y, k_phi):
    sinc = np.sinc(e[2] / np.pi)  # sin(x)/x, 1 at 0
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + k_y * v_r * e[1] * sinc + k_phi * e[2]


def error_rate(law, params):
    """Kanayama et al.'s error dynamics of the axle point, written out (not derived)."""
    v_r, omega_r = params[0], params[1]

    def f(_t, e):
        v, omega = law(e, *params)
        return [
            omega * e[1] - v + v_r * np.cos(e[2]),
            -omega * e[0] + v_r * np.sin(e[2]),
            omega_r - omega,
        ]

    return f


def eigenvalues(law, params):
    f = error_rate(law, params)
    h = 1e-6
    J = np.array([(np.array(f(0, h * u)) - np.array(f(0, -h * u))) / (2 * h) for u in np.eye(3)]).T
    return np.linalg.eigvals(J)


CIRCLE = (1.0, 0.3, 8.0, 10.0, 12.0)
REVERSE = (-1.0, 0.3, 8.0, 10.0, 12.0)
STOP = (0.0, 0.0, 8.0, 10.0, 12.0)
E0 = np.array([0.1, -0.1, 0.2])


def final_error(law, params, t_final=20.0):
    sol = solve_ivp(error_rate(law, params), (0, t_final), E0, rtol=1e-10, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize("law, params", [(kanayama, CIRCLE), (samson, CIRCLE), (samson, REVERSE)])
def test_holds_is_confirmed_by_eigenvalues_and_simulation(reports, law, params):
    ev = eigenvalues(law, params)
    assert ev.real.max() < -0.5
    assert np.abs(final_error(law, params)).max() < 1e-6
    if law is kanayama:  # the same slowest mode as the report quotes
        data = reports["kanayama1990.toml"]["kanayama1990.circle"].data
        assert abs(data["circle_slowest_mode"] - ev.real.max()) < 1e-4


@pytest.mark.parametrize("law, frozen", [(kanayama, 2), (samson, 1)])
def test_not_asymptotic_at_a_standing_reference(law, frozen):
    """At v_r = omega_r = 0: an eigenvalue 0, and the loop settles at another equilibrium of
    the curve through 0 (e_phi never moves under Kanayama's law; e_y stops under Samson's)."""
    ev = eigenvalues(law, STOP)
    assert abs(ev.real.max()) < 1e-6
    e = final_error(law, STOP)
    assert abs(e[frozen]) > 0.05
    assert abs(e[0]) < 1e-6  # e_x is still corrected
    if law is kanayama:
        assert abs(e[frozen] - E0[frozen]) < 1e-12


def test_kanayamas_vdot_needs_v_r_nonnegative_samsons_does_not():
    rng = np.random.default_rng(SEED)
    worst = {kanayama: -np.inf, samson: -np.inf}
    for _ in range(400):
        e = rng.uniform(-1, 1, 3)
        params = (-rng.uniform(0.2, 2), rng.uniform(-1, 1), *rng.uniform(0.2, 2, 3))
        k_y = params[3]
        for law, dV in ((kanayama, np.sin(e[2]) / k_y), (samson, e[2] / k_y)):
            f = error_rate(law, params)(0, e)
            worst[law] = max(worst[law], e[0] * f[0] + e[1] * f[1] + dV * f[2])
    assert worst[kanayama] > 1e-3 and worst[samson] <= 1e-12


def lee(e, v_r, omega_r, k_x, k_y, k_phi):
    root = np.sqrt(1 + e[0] ** 2 + e[1] ** 2)
    return (
        v_r * np.cos(e[2]) + k_x * e[0] / root,
        omega_r + k_y * v_r * e[1] / root + k_phi * np.sin(e[2]),
    )


def canudas(e, v_r, omega_r, k_x, k_y, k_phi):
    return v_r * np.cos(e[2]) + k_x * e[0], omega_r + k_y * v_r * e[1] + k_phi * e[2]


LINE = (1.0, 0.0, 8.0, 10.0, 12.0)


@pytest.mark.parametrize(
    "law, params", [(lee, CIRCLE), (lee, REVERSE), (canudas, CIRCLE), (canudas, LINE)]
)
def test_lee_and_canudas_hold_by_eigenvalues_and_simulation(law, params):
    """Lee et al.'s saturated law and Canudas de Wit et al.'s linear law, hand-written: the
    Jacobian at 0 is Hurwitz (the slowest mode the reports quote) and the error of a
    simulation from E0 decays; Lee's stops at a standing reference (e_y frozen)."""
    ev = eigenvalues(law, params)
    assert ev.real.max() < -0.5
    assert np.abs(final_error(law, params)).max() < 1e-6
    if params in (CIRCLE, REVERSE):
        assert abs(ev.real.max() + 0.915) < 1e-3
    stop = eigenvalues(lee, STOP)
    assert abs(stop.real.max()) < 1e-6 and abs(final_error(lee, STOP)[1]) > 0.05


def test_lee_vdot_is_nonpositive_either_way_canudas_quadratic_v_is_not(reports):
    """V' by hand (grad V . e') at random states: Lee's never positive, also for v_r < 0;
    for Canudas' law with the quadratic V, positive at the report's own counterexample."""
    rng = np.random.default_rng(SEED)
    worst = -np.inf
    for _ in range(400):
        e = rng.uniform(-3, 3, 3)
        params = (rng.choice([-1, 1]) * rng.uniform(0.2, 2), rng.uniform(-1, 1))
        params += tuple(rng.uniform(0.2, 2, 3))
        k_y = params[3]
        root = np.sqrt(1 + e[0] ** 2 + e[1] ** 2)
        f = error_rate(lee, params)(0, e)
        worst = max(worst, (e[0] * f[0] + e[1] * f[1]) / root + np.sin(e[2]) / k_y * f[2])
    assert worst <= 1e-12
    p = reports["canudas1993.toml"]["canudas.Vdot.sign"].counterexample
    e = np.array([p["e_x"], p["e_y"], p["e_phi"]])
    params = (p["v_r"], 0.0, p["k_x"], p["k_y"], p["k_phi"])
    f = error_rate(canudas, params)(0, e)
    assert e[0] * f[0] + e[1] * f[1] + e[2] / p["k_y"] * f[2] > 0


def fierro_rate(e, z, v_r, k_x, k_y, k_phi, K_1, K_2):
    """d/dt (W + 1/2 z^T Mbar z) along Fierro & Lewis' loop at the axle, worked out by hand
    (W' under V = V_d + z, plus -z^T K z by the skew-symmetry of Mbar' - 2 Cbar)."""
    s = np.sin(e[2])
    return (
        -k_x * e[0] ** 2
        - e[0] * z[0]
        - K_1 * z[0] ** 2
        - v_r * k_phi * s**2 / k_y
        - s * z[1] / k_y
        - K_2 * z[1] ** 2
    )


def test_fierro_lewis_gain_condition_is_the_sign_of_the_rate():
    """At seeded gains on both sides of 4 k_x K_1 >= 1 and 4 v_r k_phi k_y K_2 >= 1, the
    hand-written rate has a positive value somewhere exactly where a condition fails
    (searched along its worst direction, which the 2x2 blocks give in closed form)."""
    rng = np.random.default_rng(SEED)
    agree = n = 0
    for _ in range(400):
        v_r, k_x, k_y, k_phi, K_1, K_2 = rng.uniform(0.1, 2.0, 6)
        ok = 4 * k_x * K_1 >= 1 and 4 * v_r * k_phi * k_y * K_2 >= 1
        worst = -np.inf
        for _ in range(300):
            e, z = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 2)
            worst = max(worst, fierro_rate(e, z, v_r, k_x, k_y, k_phi, K_1, K_2))
        # the direction of each block's smallest eigenvalue
        for a, b, c, pick in (
            (k_x, 0.5, K_1, lambda x, y: ([x, 0, 0], [y, 0])),
            (v_r * k_phi / k_y, 0.5 / k_y, K_2, lambda x, y: ([0, 0, np.arcsin(x)], [0, y])),
        ):
            w, v = np.linalg.eigh([[a, b], [b, c]])
            e, z = pick(*(0.1 * v[:, 0]))
            worst = max(
                worst, fierro_rate(np.array(e), np.array(z), v_r, k_x, k_y, k_phi, K_1, K_2)
            )
        agree += (worst <= 1e-12) == ok
        n += 1
    assert agree / n >= 0.99


def test_claims_checked_in_two_processes_give_the_same_report(model, reports):
    """verify --jobs 2: the claims of a file (samson's: every kind of the parallel steps,
    stability claims included) in two forked processes, the report as with one."""
    checker = Checker(model, derive_control(), SEED, jobs=2)
    seen: list[str] = []
    checker.progress = seen.append
    parallel = checker.check_file(read_claims_file(CLAIMS / "samson.toml"))
    sequential = list(reports["samson.toml"].values())
    assert [c.as_dict() for c in parallel] == [c.as_dict() for c in sequential]
    assert sorted(seen) == sorted(c.id for c in sequential)  # each claim counted once


# ---------------------------------------------------------------- notes are evidence
#: The hand-written law and W of each axle source, by file.
HAND = {
    "kanayama1990.toml": (
        kanayama,
        lambda e, k_y: (e[0] ** 2 + e[1] ** 2) / 2 + (1 - np.cos(e[2])) / k_y,
    ),
    "samson.toml": (samson, lambda e, k_y: (e[0] ** 2 + e[1] ** 2) / 2 + e[2] ** 2 / (2 * k_y)),
    "lee2001.toml": (
        lee,
        lambda e, k_y: np.sqrt(1 + e[0] ** 2 + e[1] ** 2) - 1 + (1 - np.cos(e[2])) / k_y,
    ),
    "canudas1993.toml": (
        canudas,
        lambda e, k_y: (e[0] ** 2 + e[1] ** 2) / 2 + e[2] ** 2 / (2 * k_y),
    ),
}
GAINS = ("v_r", "omega_r", "k_x", "k_y", "k_phi")


def _statements(reports):
    for name, (law, W) in HAND.items():
        cf = read_claims_file(CLAIMS / name)
        for entry in cf.claims:
            c = reports[name][entry.id]
            if entry.kind == "stability":
                yield name, entry, c, law, W, cf


def test_every_number_and_barbalat_statement_of_a_note_is_computed(reports):
    """Sampled over the second sources' stability notes: each 'Re(lambda) = x' is the largest
    real part of the hand-written loop's eigenvalues at the claim's values; each 'Barbalat
    gives only v -> 0' lists exactly the variables whose being nonzero alone makes the
    hand-written W' negative (random gains, v_r > 0); each 'unstable for v_r < 0' has its
    example point unstable by hand."""
    seen = {"mode": 0, "barbalat": 0, "reverse": 0}
    rng = np.random.default_rng(SEED)
    for _name, entry, c, law, W, cf in _statements(reports):
        text = c.detail or c.note
        mode = re.search(r"Re\(lambda\) = (-?[\d.e+-]+) 1/s", text)
        if mode and isinstance(entry.get("values"), str):
            vals = cf.values[entry.get("values")]
            ev = eigenvalues(law, tuple(vals[g] for g in GAINS))
            assert abs(ev.real.max() - float(mode.group(1))) < 5e-3 * (1 + abs(ev.real.max()))
            seen["mode"] += 1
        gives = re.search(r"Barbalat gives only ([^;(]*)", text)
        if gives:
            listed = set(re.findall(r"(e_\w+) -> 0", gives.group(1)))
            for _ in range(30):
                params = (rng.uniform(0.2, 2), rng.uniform(-1, 1), *rng.uniform(0.2, 2, 3))
                for i, var in enumerate(("e_x", "e_y", "e_phi")):
                    e = np.zeros(3)
                    e[i] = rng.choice([-1, 1]) * rng.uniform(0.05, 1)
                    h = 1e-6
                    grad = [
                        (W(e + h * u, params[3]) - W(e - h * u, params[3])) / (2 * h)
                        for u in np.eye(3)
                    ]
                    rate = float(np.dot(grad, error_rate(law, params)(0, e)))
                    assert (rate < -1e-8) == (var in listed), (entry.id, var, rate)
            seen["barbalat"] += 1
        if "reverse driving: " in text:
            body = re.search(r"reverse driving: [^{]*\{([^}]*)\}", text).group(1)
            point = {k.strip(): float(v) for k, v in (kv.split(":") for kv in body.split(","))}
            ev = eigenvalues(law, tuple(point[g] for g in GAINS))
            assert point["v_r"] < 0 and ev.real.max() > 0
            seen["reverse"] += 1
    assert seen["mode"] >= 6 and seen["barbalat"] >= 6 and seen["reverse"] >= 1, seen


def test_fierro_lewis_conditions_off_by_a_factor_are_caught(model, reports):
    """The "factor" mutants of Fierro and Lewis' stated gain conditions (4 k_x K_1 >= 1 ->
    8 k_x K_1 >= 1, 2 k_x K_1 >= 1, ...): the oracle calls a mutant wrong exactly when the
    hand-written 2x2 blocks of the rate ([[k_x, 1/2], [1/2, K_1]] and [[v_r k_phi/k_y,
    1/(2 k_y)], [1/(2 k_y), K_2]]) have a negative eigenvalue at random gains meeting the
    mutated conditions; every wrong one is caught in its category (fails, or conditional on
    the condition it is off from), every still-true one holds."""
    from derive.checker.mutation import run_mutants, score

    cf = read_claims_file(CLAIMS / "fierro_lewis1997.toml")
    checker = Checker(model, derive_control(), SEED)
    outcomes = run_mutants(
        checker, cf, reports["fierro_lewis1997.toml"], SEED, operators=("factor",)
    )
    result = score(outcomes)
    assert len(outcomes) >= 8 and result["stopped"] == [] and result["missed"] == []
    assert result["category_right"] == result["category_scored"] == len(outcomes)
    rng = np.random.default_rng(SEED)
    env = {"__builtins__": {}}
    for o in outcomes:
        entry = next(c for c in cf.claims if c.id == o.mutant.claim_id)
        stated = list(entry.get("assume"))
        stated[o.mutant.site.path[0]] = o.mutant.text
        true = True
        for _ in range(4000):
            p = {g: 10 ** rng.uniform(-1.5, 1.5) for g in ("k_x", "k_y", "k_phi", "K_1", "K_2")}
            p["v_r"] = 10 ** rng.uniform(-1.5, 1.5)
            if not all(eval(c, env, dict(p)) for c in stated):  # noqa: S307 (the file's text)
                continue
            a, b = p["v_r"] * p["k_phi"] / p["k_y"], 0.5 / p["k_y"]
            blocks = ([[p["k_x"], 0.5], [0.5, p["K_1"]]], [[a, b], [b, p["K_2"]]])
            if min(np.linalg.eigvalsh(B).min() for B in blocks) < -1e-9:
                true = False
                break
        assert o.wrong is (not true), (o.mutant.change, o.wrong)
        assert (o.status == "holds") is true, (o.mutant.change, o.status, o.note)


def test_every_printed_rate_example_and_equilibrium_of_a_note_is_computed(reports):
    """The second sources' stability notes, the statements the test above leaves: each
    printed W' equals grad W . e' of the hand-written loop at random points; each
    "lambda = x at {...}" (an unstable or a reverse-driving example) is the largest real part of the
    hand-written eigenvalues there; each "other equilibria ... e_phi = pi" is an
    equilibrium of the hand-written loop at random gains."""
    import sympy as sp

    rng = np.random.default_rng(SEED + 1)
    seen = {"rate": 0, "lambda": 0, "pi": 0}
    for _name, entry, c, law, W, _cf in _statements(reports):
        text = c.detail or c.note
        rate = re.search(r"W' = (.+?)(?: \(at d = 0: [^)]*\))?: (?:Barbalat|not shown)", text)
        if rate:
            expr = sp.sympify(rate.group(1))
            syms = sorted(expr.free_symbols, key=str)
            fn = sp.lambdify(syms, expr, "numpy")
            for _ in range(30):
                params = (rng.uniform(-2, 2), rng.uniform(-1, 1), *rng.uniform(0.2, 2, 3))
                e = rng.uniform(-1, 1, 3)
                point = dict(zip(GAINS, params, strict=True)) | dict(zip(NAMES, e, strict=True))
                h = 1e-6
                grad = [
                    (W(e + h * u, params[3]) - W(e - h * u, params[3])) / (2 * h) for u in np.eye(3)
                ]
                by_hand = float(np.dot(grad, error_rate(law, params)(0, e)))
                printed = float(fn(*[point[t.name] for t in syms]))
                assert abs(printed - by_hand) < 1e-6 * (1 + abs(by_hand)), (entry.id, rate.group(1))
            seen["rate"] += 1
        for m in re.finditer(r"lambda = (-?[\d.e+-]+)(?: ± [\d.e+-]+i)? at \{([^}]*)\}", text):
            body = m.group(2)
            point = {k.strip(): float(v) for k, v in (kv.split(":") for kv in body.split(","))}
            top = eigenvalues(law, tuple(point[g] for g in GAINS)).real.max()
            shown = float(m.group(1))
            assert top > 0 and abs(top - shown) < 6e-3 * (1 + abs(shown)), (entry.id, top, shown)
            seen["lambda"] += 1
        if "other equilibria with e_x = e_y = 0: e_phi = pi" in text:
            for _ in range(20):
                params = (rng.uniform(0.2, 2), rng.uniform(-1, 1), *rng.uniform(0.2, 2, 3))
                assert np.abs(error_rate(law, params)(0, np.array([0, 0, np.pi]))).max() < 1e-9
            seen["pi"] += 1
    assert all(seen.values()), seen


NAMES = ("e_x", "e_y", "e_phi")
