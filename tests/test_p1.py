"""P1 (M and Mbar positive definite) for robots with payloads: the structural proof of
derive/checker/robot_claims.py holds where it should and does not where the mass matrix is wrong."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

from derive.checker.robot_claims import body_terms, p1_claim, sum_of_bodies
from derive.model.model import model_of
from derive.model.robot import Param, from_dict

SEED = 20240513
PAPER = {
    "platform": {"mass": 2.3, "inertia": 0.01, "axle_ahead": 0.02},
    "wheels": {"radius": 0.04, "half_track": 0.1, "mass": 0.28, "inertia_diameter": 0.0021},
}
BATTERY = {"mass": 0.6, "inertia": 0.0015, "ahead": 0.05, "left": 0.03}


@pytest.fixture(scope="module")
def loaded():
    """The paper's robot with one off-centre payload (no wheel spin: quick to derive)."""
    return model_of(from_dict({**PAPER, "payload": [BATTERY]}, "one_payload"))


def _with_robot(model, **fields):
    """dataclasses.replace, keeping the robot and full model (not dataclass fields)."""
    out = dataclasses.replace(model, **fields)
    object.__setattr__(out, "robot", model.robot)
    object.__setattr__(out, "full", model.full)
    return out


def test_payload_robot_p1_holds(loaded):
    claim = p1_claim(loaded, SEED)
    assert claim.status == "holds"
    assert "definite by platform" in claim.derived


def test_structure_check_rejects_a_mutated_mass_matrix(loaded):
    """M with the platform's inertia taken away twice is no longer the bodies' sum: P1 must
    not read holds (the numeric search may also find a negative eigenvalue)."""
    M = loaded.M.copy()
    M[2, 2] = M[2, 2] - 2 * sp.Symbol("I_c", positive=True)
    terms = body_terms(loaded)
    ok, why = sum_of_bodies("M", M, terms["M"])
    assert not ok and "not the sum" in why
    assert p1_claim(_with_robot(loaded, M=M), SEED).status != "holds"


def test_negative_payload_inertia_does_not_hold():
    """A payload inertia of unknown sign (default -0.05), through the internal API that the
    file reader would refuse: the weights are not all >= 0, so no proof; and at that value
    M is indefinite."""
    rb = from_dict({**PAPER, "payload": [BATTERY]}, "negative")
    neg = sp.Symbol("I_p1", real=True)
    params = tuple(
        dataclasses.replace(q, symbol=neg, default=-0.05, check="") if q.name == "I_p1" else q
        for q in rb.params
    )
    assert any(isinstance(q, Param) and q.symbol is neg for q in params)
    payload = dataclasses.replace(rb.payloads[0], inertia=neg)
    model = model_of(dataclasses.replace(rb, params=params, payloads=(payload,)))
    claim = p1_claim(model, SEED)
    assert claim.status in ("fails", "undecided")
    ok, why = sum_of_bodies("M", model.M, body_terms(model)["M"])
    assert not ok and "I_p1" in why and "not provably >= 0" in why
    values = {q.symbol: q.default for q in params}
    assert min(model.M.subs(values).evalf().eigenvals()) < 0


def test_support_shortcut_agrees_with_the_rank():
    """Where sum_of_bodies skips the elimination (the rows' rank equals the size of their
    support, and the new rows' support lies in it), ``_rank`` of all the rows is the rank
    it had: on seeded random rows of symbols, sines and integers with zero columns, and the
    shortcut fires on both sides of its condition (it would be wrong without either part)."""
    import random

    from derive.checker.robot_claims import _rank, _support

    rng = random.Random(SEED)
    phi, d, L = sp.symbols("phi d L", real=True)
    pool = [sp.S.One, sp.Integer(-2), d, L * sp.sin(phi), sp.cos(phi), d - L]
    fired = missed = 0
    for _ in range(60):
        cols = rng.randint(2, 5)
        rows, rank, support = [], 0, set()
        for _ in range(4):
            live = rng.sample(range(cols), rng.randint(1, cols))
            picked = [
                sp.Matrix([[rng.choice(pool) if j in live else 0 for j in range(cols)]])
                for _ in range(rng.randint(1, 2))
            ]
            generic = _rank(rows + picked)
            inside = _support(picked) <= support
            if rank == len(support) and inside:
                fired += 1
                assert generic == rank
            elif inside and generic > rank:
                missed += 1  # in the support, yet a new direction: the rank condition matters
            if generic > rank:
                rows, rank = rows + picked, generic
                support |= _support(picked)
    assert fired > 10 and missed > 0
