"""The comparison can fail: mutated derivations move their own verdicts, sign and
definiteness checks find counterexamples."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

from derive.algebra import symbols as s
from derive.checker.checker import Checker
from derive.model.control import derive_control
from derive.proof.claimfile import paper_claims
from derive.proof.compare import Printed, check_equal, check_positive_definite, check_sign

#: What the claims report says about the current derivation (id -> status, condition, note).
EXPECTED = {
    "eq1.M": ("holds", "", ""),
    "eq1.Cqdot": ("corrected", "", "theta-dot printed for phi-dot"),
    "eq1.G": ("corrected", "", "shape (4, 1)"),
    "eq1.A": ("holds", "", ""),
    "eq1.B": ("holds", "", ""),
    "eq3": ("conditional", "d = 0", ""),
    "eq4": ("holds", "", ""),
    "eq4.S5": ("holds", "", ""),
    "eq5": ("corrected", "", "left/right wheel labels swapped"),
    "eq6": ("corrected", "", "left/right wheel labels swapped"),
    "eq7": ("corrected", "", "y-dot printed for phi-dot (entry 3)"),
    "eq8": ("holds", "", ""),
    "eq10": ("holds", "", ""),
    "P1": ("holds", "", ""),
    "eq11": ("corrected", "", "dot dropped: Mbar printed for dMbar/dt"),
}


def model_claims(model, seed):
    """The Section III claims of the paper's file, checked against ``model``."""
    cf = paper_claims()
    cf = dataclasses.replace(cf, claims=tuple(c for c in cf.claims if c.id in EXPECTED))
    return Checker(model, derive_control(), seed).check_file(cf)


def verdicts(claims) -> dict[str, tuple[str, str]]:
    return {c.id: (c.status, c.condition) for c in claims}


@pytest.fixture(scope="module")
def base_claims(model):
    return model_claims(model, 0)


# --------------------------------------------------------------------------------------
# The current report
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 20240513])
def test_model_claim_statuses(model, seed, base_claims):
    claims = base_claims if seed == 0 else model_claims(model, seed)
    got = {c.id: c for c in claims}
    assert set(EXPECTED) <= set(got)
    for cid, (status, condition, note) in EXPECTED.items():
        c = got[cid]
        assert (c.status, c.condition) == (status, condition), (cid, c.note)
        assert note in c.note, (cid, c.note)
    # no claim of the model is left undecided
    assert all(c.status != "undecided" for c in claims)


# --------------------------------------------------------------------------------------
# Mutated derivations change the verdicts
# --------------------------------------------------------------------------------------
def _with(model, **changes):
    return dataclasses.replace(model, **changes)


def _entry(mat, i, j, value):
    mat = mat.copy()
    mat[i, j] = value
    return mat


@pytest.mark.parametrize(
    "label, changes, expect",
    [
        # Cbar made symmetric (one sign flipped), or an entry dropped: P2 fails; d = 0 is no
        # rescue, since the printed form uses Cbar, which contains d
        ("Cbar sign", lambda m: {"Cbar": _entry(m.Cbar, 1, 0, -m.Cbar[1, 0])}, {"eq11": "fails"}),
        ("Cbar dropped", lambda m: {"Cbar": _entry(m.Cbar, 0, 1, 0)}, {"eq11": "fails"}),
        # a wrong M: eq1.M fails, and so does eq10, whose derived side projects the model's M
        (
            "M entry",
            lambda m: {"M": _entry(m.M, 2, 2, 2 * m.M[2, 2])},
            {"eq1.M": "fails", "eq10": "fails"},
        ),
        # the printed C qdot contains d and m_w: zeroing them is no rescue, so it fails
        ("Cqdot sign", lambda m: {"Cqdot": -m.Cqdot}, {"eq1.Cqdot": "fails"}),
        # A with d dropped: eq1.A (whose printed form has d) fails, the paper's eq3 (no d) holds;
        # eq4 reads the printed A and S, so it does not move
        ("A no d", lambda m: {"A": m.A.subs(s.d, 0)}, {"eq1.A": "fails", "eq3": "holds"}),
        # B columns swapped (left wheel first): L = 0 is degenerate, so eq1.B fails (and eq10)
        ("B swapped", lambda m: {"B": m.B[:, [1, 0]]}, {"eq1.B": "fails", "eq10": "fails"}),
        # H left wheel first: the paper's eqs 5 and 6 then hold without the label correction
        ("H swapped", lambda m: {"H": m.H[[1, 0], :]}, {"eq5": "holds", "eq6": "holds"}),
    ],
)
def test_wrong_derivation_changes_verdicts(model, base_claims, label, changes, expect):
    base = verdicts(base_claims)
    got = verdicts(model_claims(_with(model, **changes(model)), 0))
    for cid, status in expect.items():
        assert got[cid][0] == status, (label, cid, got[cid])
        assert got[cid] != base[cid]
    # nothing else moved: the verdicts are local to what was changed
    untouched = {k for k in base if k not in expect}
    assert {k: got[k] for k in untouched} == {k: base[k] for k in untouched}


def test_model_claims_survive_a_wrong_S(model, base_claims):
    got = verdicts(model_claims(_with(model, S=model.S.subs(s.d, 0)), 0))
    base = verdicts(base_claims)
    for cid in ("eq5", "eq7", "eq8"):
        assert got[cid] != base[cid]


def test_condition_with_zero_denominator_is_rejected():
    printed = Printed("t", "qdot = r v / L", lambda env: sp.Matrix([s.r * s.v / s.L]))
    claim = check_equal(printed, sp.Matrix([s.v]), {}, conditions=(s.L,))
    assert claim.status == "fails"


# --------------------------------------------------------------------------------------
# Definiteness and signs
# --------------------------------------------------------------------------------------
def test_positive_definite_checks(model):
    assert check_positive_definite("pd", "", {"M": model.M, "Mbar": model.Mbar}).status == "holds"
    diag = sp.diag(s.m_c, s.I_c)
    assert check_positive_definite("pd", "", {"D": diag}).status == "holds"
    indefinite = sp.Matrix([[s.m_c, 0], [0, -s.I_c]])
    claim = check_positive_definite("pd", "", {"X": indefinite})
    assert claim.status == "fails" and "eigenvalue" in claim.note
    # positive definite for some parameters only (det = m_c I_c - L^2)
    sometimes = sp.Matrix([[s.m_c, s.L], [s.L, s.I_c]])
    assert check_positive_definite("pd", "", {"X": sometimes}).status == "fails"
    asym = sp.Matrix([[s.m_c, s.L], [0, s.I_c]])
    claim = check_positive_definite("pd", "", {"X": asym})
    assert claim.status == "fails" and "symmetric" in claim.note
    # one bad matrix among good ones is enough
    assert check_positive_definite("pd", "", {"M": model.M, "X": indefinite}).status == "fails"


def test_sign_check_finds_counterexample():
    positive = s.m_c * s.v**2 + s.I_c
    claim = check_sign("neg", "m_c v^2 + I_c <= 0", positive, sign=-1)
    assert claim.status == "fails"
    cex = claim.counterexample
    assert cex is not None
    assert cex["m_c"] * cex["v"] ** 2 + cex["I_c"] > 0
    # the same quantity claimed non-negative holds, and a negative one claimed negative too
    assert check_sign("pos", "", positive, sign=+1).status == "holds"
    assert check_sign("neg", "", -s.k_x * s.ex**2, sign=-1).status == "holds"


def test_sign_check_condition():
    quantity = -s.k_x * s.ex**2 + s.d * s.ex * s.ey  # <= 0 only when the cross term vanishes
    claim = check_sign("c", "", quantity, sign=-1, conditions=(s.d,))
    assert (claim.status, claim.condition) == ("conditional", "d = 0")
    assert check_sign("c", "", quantity, sign=-1).status == "fails"


def test_a_clearly_wrong_correction_is_rejected_before_its_residual_is_compiled():
    """_clearly_nonzero screens a correction whose P - D, from P's and D's values, is over
    CLEAR_FACTOR times the tolerance at a sampled point; a right form, one off by rounding
    and one undefined at the points go on to zero_opinion, which decides them as before."""
    from derive.proof.compare import _clearly_nonzero

    x, y = sp.symbols("x_cn y_cn", real=True)
    D = sp.Matrix([sp.sin(x) * y, x**2])
    assert _clearly_nonzero(sp.Matrix([sp.cos(x) * y, x**2]), D, (), 1, "t")
    assert not _clearly_nonzero(sp.Matrix([y * sp.sin(x), x * x]), D, (), 1, "t")
    assert not _clearly_nonzero(D + sp.Matrix([1e-14 * x, 0]), D, (), 1, "t")
    assert not _clearly_nonzero(sp.Matrix([sp.zoo * x, x**2]), D, (), 1, "t")
