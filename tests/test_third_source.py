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

from derive.checker import Checker
from derive.claimfile import read_claims_file
from derive.control import derive_control
from derive.main import SEED
from derive.vocabulary import VOCABULARY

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
