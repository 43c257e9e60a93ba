"""The paper comparison can fail: mutated printed forms, mutated derivations, sign checks."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp
from sympy import cos, sin

from derive import paper
from derive import symbols as s
from derive.claims import PARAMETER_CONDITIONS, model_claims, model_env
from derive.compare import Printed, check_equal, check_positive_definite, check_sign

P = paper.MODEL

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


def verdicts(claims) -> dict[str, tuple[str, str]]:
    return {c.id: (c.status, c.condition) for c in claims}


@pytest.fixture(scope="module")
def base_claims(model):
    return model_claims(model, 0)


@pytest.fixture(scope="module")
def env(model):
    return model_env(model)


def mutate(entry: Printed, fn) -> Printed:
    """A copy of a printed entry whose built matrix is passed through ``fn``."""
    return dataclasses.replace(entry, build=lambda env: fn(sp.Matrix(entry.build(env))))


def residual_at(printed: Printed, derived: sp.Matrix, env, point: dict[str, float]) -> float:
    """max |printed - derived| at a counterexample given by symbol names."""
    res = sp.Matrix(printed.build(env)) - derived
    syms = {t.name: t for t in set().union(*[e.free_symbols for e in res])}
    assert set(syms) <= set(point), "counterexample does not fix every symbol"
    vals = res.subs({syms[n]: point[n] for n in syms})
    return max(abs(float(v)) for v in vals)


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
# Mutated printed forms
# --------------------------------------------------------------------------------------
def _flip_sign_02(M):
    M = M.copy()
    M[0, 2], M[2, 0] = -M[0, 2], -M[2, 0]
    return M


def _drop_Im(M):
    return M.subs(s.I_m, 0)  # drops the 2 I_m of I = I_c + 2 m_w (d^2 + L^2) + 2 I_m


def _wrong_entry_22(M):
    M = M.copy()
    M[2, 2] = M[0, 0]  # m printed where I belongs
    return M


@pytest.mark.parametrize(
    "how, fn, rescue",
    [
        ("flipped sign", _flip_sign_02, "d = 0"),
        ("dropped term", _drop_Im, "I_m = 0"),
        ("wrong entry", _wrong_entry_22, None),
    ],
)
def test_mutated_mass_matrix_fails(model, env, how, fn, rescue):
    bad = mutate(P["eq1.M"], fn)
    claim = check_equal(bad, model.M, env, seed=1)
    assert claim.status == "fails", how
    assert claim.counterexample is not None
    assert residual_at(bad, model.M, env, claim.counterexample) > 1e-6
    # with the parameter conditions the search finds the one that rescues it, or none
    with_cond = check_equal(bad, model.M, env, conditions=PARAMETER_CONDITIONS, seed=1)
    if rescue is None:
        assert with_cond.status == "fails"
    else:
        assert (with_cond.status, with_cond.condition) == ("conditional", rescue)


def test_correct_form_holds(model, env):
    assert check_equal(P["eq1.M"], model.M, env).status == "holds"
    # an equivalent but differently written form is recognised too
    same = mutate(P["eq1.M"], lambda M: M * (sin(s.phi) ** 2 + cos(s.phi) ** 2))
    assert check_equal(same, model.M, env).status == "holds"


def test_wrong_input_matrix_entry_fails(model, env):
    def wrong(B):
        B = B.copy()
        B[2, 1] = -B[2, 1]  # +L/r for the left wheel
        return B

    bad = mutate(P["eq1.B"], wrong)
    claim = check_equal(bad, model.B, env, seed=3)
    assert claim.status == "fails"
    assert residual_at(bad, model.B, env, claim.counterexample) > 1e-6


def test_correction_needs_the_whole_misprint(model, env):
    """theta-dot for phi-dot is corrected; a sign flip on top of it is not."""
    assert check_equal(P["eq1.Cqdot"], model.Cqdot, env).status == "corrected"
    bad = mutate(P["eq1.Cqdot"], lambda c: -c)
    claim = check_equal(bad, model.Cqdot, env, seed=2)
    assert claim.status == "fails"
    assert residual_at(bad, model.Cqdot, env, claim.counterexample) > 1e-6
    cond = check_equal(bad, model.Cqdot, env, conditions=PARAMETER_CONDITIONS, seed=2)
    assert cond.status == "conditional"


def test_eq4_can_fail(model, env):
    """eq4 judges the derived A times the derived S: a basis without d is not in the null space."""
    wrong_env = model_env(_with(model, S=model.S.subs(s.d, 0)))
    claim = check_equal(P["eq4"], sp.zeros(1, 2), wrong_env)
    assert claim.status == "fails"
    assert claim.counterexample is not None and claim.counterexample["d"] != 0
    # and the printed S without d, used as the basis
    bad = dataclasses.replace(P["eq4"], build=lambda env: paper.A1 * paper.S7.subs(s.d, 0))
    claim = check_equal(bad, sp.zeros(1, 2), env)
    assert claim.status == "fails"
    assert claim.counterexample is not None and claim.counterexample["d"] != 0
    cond = check_equal(bad, sp.zeros(1, 2), env, conditions=PARAMETER_CONDITIONS)
    assert (cond.status, cond.condition) == ("conditional", "d = 0")


def test_shape_mismatch_of_nonzero_forms_fails(model, env):
    bad = dataclasses.replace(P["eq1.A"], build=lambda env: paper.A1.T)
    claim = check_equal(bad, model.A, env)
    assert claim.status == "fails" and "shape" in claim.note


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
        # Cbar made symmetric (one sign flipped): P2 no longer holds after the dot correction
        (
            "Cbar sign",
            lambda m: {"Cbar": _entry(m.Cbar, 1, 0, -m.Cbar[1, 0])},
            {"eq11": "conditional"},
        ),
        ("Cbar dropped", lambda m: {"Cbar": _entry(m.Cbar, 0, 1, 0)}, {"eq11": "conditional"}),
        ("M entry", lambda m: {"M": _entry(m.M, 2, 2, 2 * m.M[2, 2])}, {"eq1.M": "fails"}),
        ("Cqdot sign", lambda m: {"Cqdot": -m.Cqdot}, {"eq1.Cqdot": "conditional"}),
        (
            "Mbar indefinite",
            lambda m: {"Mbar": _entry(m.Mbar, 1, 1, -m.Mbar[1, 1])},
            {"P1": "fails"},
        ),
        # A with d dropped: eq1.A breaks, and the paper's eq3 (which has no d) now holds
        # and the derived basis S is no longer in its null space unless d = 0
        (
            "A no d",
            lambda m: {"A": m.A.subs(s.d, 0)},
            {"eq1.A": "conditional", "eq3": "holds", "eq4": "conditional", "eq4.S5": "conditional"},
        ),
        # B columns swapped (left wheel first): only L = 0 would reconcile it
        ("B swapped", lambda m: {"B": m.B[:, [1, 0]]}, {"eq1.B": "conditional"}),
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


def test_wrong_S_changes_kinematic_verdicts(model):
    """S with d dropped: eq7 and eq8 (which use the derived S) no longer hold as before."""
    wrong = _with(model, S=model.S.subs(s.d, 0))
    env = model_env(wrong)
    kin = wrong.kinematics
    c7 = check_equal(P["eq7"], sp.zeros(3, 1), env, facts=[kin], conditions=PARAMETER_CONDITIONS)
    assert (c7.status, c7.condition) == ("conditional", "d = 0")
    qddot = s.time_derivative(wrong.S * s.V, s.Q_RATES).subs(kin)
    c8 = check_equal(P["eq8"], qddot, env, conditions=PARAMETER_CONDITIONS)
    assert (c8.status, c8.condition) == ("conditional", "d = 0")
    assert check_equal(P["eq7"], sp.zeros(3, 1), env, facts=[kin]).status == "fails"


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
