"""The claims report: every current verdict, and the checker's answer to wrong claims.

Part 1 pins each verdict of the report (status, condition, the correction found) and
re-evaluates every counterexample numerically with the generated CasADi functions, not
with the checker's SymPy expressions. Part 2 feeds the checker wrong control laws, wrong
printed forms, a model without the offset d and a wrong Cbar, and requires the verdicts
to move. Mutated objects are copies (dataclasses.replace, a re-run of the uncached
derivation body): the functools.cache'd derive_model() / derive_control() are never touched.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

# the closed-loop Lyapunov rate built from the generated functions only (tests/test_control.py)
from test_control import loop_rate

import wmr_sym
from derive import control, paper
from derive import symbols as s
from derive.claims import PARAMETER_CONDITIONS, model_claims, model_env
from derive.compare import Printed, check_equal, check_sign
from derive.control_claims import (
    composite_claims,
    control_claims,
    dynamic_claims,
    error_claims,
    kinematic_claims,
    prop2_claim,
)
from derive.main import SEED

GENERATED = Path(__file__).resolve().parent.parent / "generated"
TABLE_I = dict(zip(wmr_sym.PARAM_NAMES, (2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021), strict=True))

_HOLDS = ("holds", "", "symbolic residual 0")
_SIGN = ("holds", "", "sign proven by SymPy's assumptions")
_SWAP = ("corrected", "", "correction: left/right wheel labels swapped")
_D0 = ("conditional", "d = 0", "holds only if d = 0")
_PROP = "d*omega_r = 0 and k_1*k_x*v_r**2 > 0 and k_x*omega_r**2 > 0"

#: The report at SEED: id -> (status, condition, a substring of the note).
EXPECTED: dict[str, tuple[str, str, str]] = {
    "eq1.M": _HOLDS,
    "eq1.Cqdot": ("corrected", "", "correction: theta-dot printed for phi-dot"),
    "eq1.G": (
        "corrected",
        "",
        "correction: printed with shape (4, 1), the object has shape (3, 1)",
    ),
    "eq1.A": _HOLDS,
    "eq1.B": _HOLDS,
    "eq3": _D0,
    "eq4": _HOLDS,
    "eq4.S5": _HOLDS,
    "eq5": _SWAP,
    "eq6": _SWAP,
    "eq7": ("corrected", "", "correction: y-dot printed for phi-dot (entry 3)"),
    "eq8": _HOLDS,
    "eq10": _HOLDS,
    "P1": ("holds", "", "Sylvester's criterion"),
    "eq11": ("corrected", "", "correction: dot dropped: Mbar printed for dMbar/dt"),
    "eq13": ("conditional", "d = 0", "after correction: tilde dropped: phi printed for phi~"),
    "prop1": ("conditional", "d = 0", "(13): conditional"),
    "A.24": _D0,
    "A.25": _HOLDS,
    "A.27": _HOLDS,
    **{f"A.28.step{i}": _HOLDS for i in range(1, 6)},
    "A.28": _HOLDS,
    "A.29.step1": _HOLDS,
    "A.29.step2": _HOLDS,
    **{f"A.29.step{i}": _D0 for i in range(3, 6)},
    "A.29": _D0,
    "A.30": _HOLDS,
    "eq14": ("conditional", "k_phi = 0 and k_1 = k_y", "Section V's k_phi = 12 has no place"),
    "eq15": _SIGN,
    "eq16.line2": ("conditional", "d = 0", "after correction: theta printed for phi~"),
    "eq16.line3": ("conditional", "d = 0", "after correction: theta printed for phi~"),
    "eq16": _D0,
    "eq16.sign": ("conditional", "d = 0", "sign-definite only if d = 0; without it, violated"),
    "eq16.kanayama": ("conditional", "d = 0 and v_r >= 0", "sign-definite only if"),
    "prop2": ("conditional", _PROP + " (local)", "Barbalat gives x~ -> 0 only"),
    "sec5.gains": ("conditional", "k_phi = 0 and k_1 = k_y", "the `printed` variant"),
    "eq19": _HOLDS,
    "eq21": ("corrected", "", "correction: spurious subscript: Mbar_11 printed for Mbar"),
    "eq22": _HOLDS,
    "eq23": _HOLDS,
    "eq23.sign": _SIGN,
    "prop3.composite_fn.com": ("fails", "", "sign violated even with d = 0 and v_r >= 0"),
    "prop3.composite_fn.axle": ("fails", "", "sign violated even with v_r >= 0"),
    "composite.com": ("conditional", "d = 0 and v_r >= 0", "sign-definite only if"),
    "composite.axle": ("conditional", "v_r >= 0", "sign-definite only if v_r >= 0"),
    "prop3": ("conditional", _PROP + " (local, by cascade)", "cross terms left out"),
}

#: Sign claims with a counterexample: how to evaluate d/dt of their Lyapunov function
#: numerically (controller of loop_rate, tracked point, and the gain vector k used).
SIGN_LOOPS = {
    "eq16.sign": (None, "com", ("k_x", "k_1", None)),  # law (14) = Kanayama with k_phi = 0
    "eq16.kanayama": (None, "com", ("k_x", "k_y", "k_phi")),
    "prop3.composite_fn.com": ("dynamic_control", "com", ("k_x", "k_y", "k_phi")),
    "prop3.composite_fn.axle": ("dynamic_control", "at", ("k_x", "k_y", "k_phi")),
    "composite.com": ("composite_control", "com", ("k_x", "k_y", "k_phi")),
    "composite.axle": ("composite_control", "at", ("k_x", "k_y", "k_phi")),
}


def verdicts(claims) -> dict[str, tuple[str, str]]:
    return {c.id: (c.status, c.condition) for c in claims}


def by_id(claims):
    return {c.id: c for c in claims}


@pytest.fixture(scope="module")
def ctrl():
    return control.derive_control()


@pytest.fixture(scope="module")
def report(model, ctrl):
    """The whole report, computed once for this module (about 6 s)."""
    return model_claims(model, SEED) + control_claims(model, ctrl, SEED)


# --------------------------------------------------------------------------------------
# Part 1: the current report
# --------------------------------------------------------------------------------------
def test_every_claim_is_pinned(report):
    ids = [c.id for c in report]
    assert len(ids) == len(set(ids)), "duplicate claim ids"
    assert set(ids) == set(EXPECTED)
    assert all(c.status != "undecided" for c in report)


@pytest.mark.parametrize("cid", list(EXPECTED))
def test_verdict(report, cid):
    c = by_id(report)[cid]
    status, condition, note = EXPECTED[cid]
    assert (c.status, c.condition) == (status, condition), c.note
    assert note in c.note, c.note
    if status in ("holds", "corrected"):
        assert c.condition == ""
    if status == "fails":
        assert c.counterexample, "a failed claim must come with a counterexample"


def test_generated_claims_json_is_this_report(report):
    doc = json.loads((GENERATED / "claims.json").read_text())
    assert doc["seed"] == SEED
    assert doc["claims"] == [c.as_dict() for c in report]


def _loop_args(point: dict[str, float], gains) -> dict:
    """Arguments of loop_rate from a counterexample; symbols it leaves free get fixed values
    (the quantity does not depend on them)."""
    g = {"e_x": 0.3, "e_y": -0.2, "e_phi": 0.5, "z_v": 0.0, "z_omega": 0.0, "v_r": 0.8}
    g |= {"omega_r": 0.4, "vdot_r": 0.3, "omegadot_r": -0.2, "K_1": 1.0, "K_2": 1.0}
    g |= {"k_x": 1.0, "k_y": 1.2, "k_phi": 0.7, "k_1": 1.1, **TABLE_I, **point}
    p = np.array([g[n] for n in wmr_sym.PARAM_NAMES])
    return {
        "e": np.array([g["e_x"], g["e_y"], g["e_phi"]]),
        "z": np.array([g["z_v"], g["z_omega"]]),
        "V_r": np.array([g["v_r"], g["omega_r"]]),
        "Vdot_r": np.array([g["vdot_r"], g["omegadot_r"]]),
        "k": np.array([g[n] if n else 0.0 for n in gains]),
        "K": np.array([g["K_1"], g["K_2"]]),
        "p": p,
        "a": g["d"],
    }


def _impose(point: dict[str, float], condition: str) -> dict[str, float]:
    """The counterexample moved into the condition: X = 0 sets X to 0, X >= 0 takes |X|."""
    out = dict(point)
    for part in condition.split(" and "):
        name, op, _ = part.split()
        out[name] = 0.0 if op == "=" else abs(out[name])
    return out


def _violates(point: dict[str, float], condition: str) -> bool:
    for part in condition.split(" and "):
        name, op, _ = part.split()
        if (op == "=" and point[name] != 0) or (op == ">=" and point[name] < 0):
            return True
    return False


@pytest.mark.parametrize("cid", list(SIGN_LOOPS))
def test_counterexample_really_violates(report, cid):
    """Each sign counterexample, re-evaluated with the generated functions, has rate > 0;
    for a conditional claim it lies outside the condition, and inside it the sign holds."""
    c = by_id(report)[cid]
    assert c.counterexample
    controller, point, gains = SIGN_LOOPS[cid]
    rate = loop_rate(controller, point, **_loop_args(c.counterexample, gains))
    assert rate > 1e-6, (cid, rate)
    if c.status == "conditional":
        assert _violates(c.counterexample, c.condition)
        inside = _impose(c.counterexample, c.condition)
        assert loop_rate(controller, point, **_loop_args(inside, gains)) <= 1e-10


def test_axle_counterexample_separates_the_laws(report):
    """The counterexample of (18) at the axle lies inside the composite law's condition
    (v_r >= 0), and there the composite law's rate is <= 0: it tells the two laws apart."""
    c = by_id(report)["prop3.composite_fn.axle"]
    assert c.counterexample.get("v_r", 0.0) >= 0
    args = _loop_args(c.counterexample, SIGN_LOOPS["composite.axle"][2])
    assert loop_rate("dynamic_control", "at", **args) > 1e-6
    assert loop_rate("composite_control", "at", **args) <= 1e-10


# --------------------------------------------------------------------------------------
# Part 2: wrong claims must change the verdict
# --------------------------------------------------------------------------------------
def _numeric_W_rate_14(point: dict[str, float], sign: int) -> float:
    """W' (W of (15) with k_1) along the kinematic loop under law (14) with sign * k_1 v_d y~,
    from the generated kinematics: an independent evaluation of a mutated claim."""
    g = _loop_args(point, ("k_x", "k_1", None))
    q, q_r = ca.SX.sym("q", 3), ca.SX.sym("q_r", 3)
    e = wmr_sym.load("tracking_error")(q=q, q_r=q_r)["e"]
    (v_r, w_r), (k_x, k_1, _) = g["V_r"], g["k"]
    V = ca.vertcat(k_x * e[0] + v_r * ca.cos(e[2]), w_r + sign * k_1 * v_r * e[1])
    W = e[0] ** 2 / 2 + e[1] ** 2 / 2 + (1 - ca.cos(e[2])) / k_1
    qdot = wmr_sym.load("kinematics")(q=q, V=V, p=g["p"])["qdot"]
    qr_dot = ca.vertcat(v_r * ca.cos(q_r[2]), v_r * ca.sin(q_r[2]), w_r)
    rate = ca.Function("r", [q, q_r], [ca.jtimes(W, ca.vertcat(q, q_r), ca.vertcat(qdot, qr_dot))])
    # a pose with the given error: q = 0, q_r = e
    return float(rate([0, 0, 0], g["e"]))


def _at(expr: sp.Expr, point: dict[str, float]) -> float:
    """Value of a SymPy expression at a point given by symbol names."""
    return float(expr.subs({t: point[t.name] for t in expr.free_symbols}))


# (a) a wrong control law -------------------------------------------------------------
@pytest.fixture(scope="module")
def base_kin(model, ctrl):
    kin = kinematic_claims(model, ctrl, SEED)
    return kin, prop2_claim(ctrl, by_id(kin), SEED)


@pytest.fixture(scope="module")
def flipped_14(model, ctrl):
    """Law (14) with -k_1 v_d y~ for +k_1 v_d y~."""
    V_14 = sp.Matrix([ctrl.V_14[0], s.omega_r - s.k_1 * s.v_r * s.ey])
    bad = dataclasses.replace(ctrl, V_14=V_14)
    kin = kinematic_claims(model, bad, SEED)
    return bad, kin, prop2_claim(bad, by_id(kin), SEED)


def test_flipped_law_14_changes_eq16_and_prop2(base_kin, flipped_14):
    (base, base_p2), (_, kin, p2) = base_kin, flipped_14
    before, after = verdicts(base), verdicts(kin)
    assert after["eq16"][0] == "fails" and before["eq16"][0] == "conditional"
    assert after["eq16.sign"] != before["eq16.sign"]
    assert after["eq16.sign"] == ("fails", "")  # v_r = 0 (no reference motion) is no rescue
    assert p2.condition != base_p2.condition
    # the flipped law's linearization can never be Hurwitz (-k_1 k_x v_r^2 > 0 is impossible)
    assert p2.status == "fails" and p2.counterexample is not None
    assert "-k_1*k_x*v_r**2 > 0" in p2.note
    # what does not use (14) does not move
    for cid in ("eq14", "eq15", "eq16.line2", "eq16.line3", "eq16.kanayama"):
        assert after[cid] == before[cid], cid
    # the counterexample of eq16, evaluated from the generated kinematics: W' != -k_x x~^2
    cex = by_id(kin)["eq16"].counterexample
    assert cex is not None
    W_rate = _numeric_W_rate_14(cex, sign=-1)
    assert abs(W_rate - (-cex["k_x"] * cex["e_x"] ** 2)) > 1e-6
    # while the correct law (14) at the same point, with d = 0, gives exactly -k_x x~^2
    assert _numeric_W_rate_14({**cex, "d": 0.0}, sign=+1) == pytest.approx(
        -cex["k_x"] * cex["e_x"] ** 2, abs=1e-12
    )


def test_prop2_with_a_destabilising_law_fails(flipped_14):
    assert flipped_14[2].status == "fails"


def _flipped_kanayama(e, V_r, k):
    return sp.Matrix(
        [k[0] * e[0] + V_r[0] * sp.cos(e[2]), V_r[1] - V_r[0] * (k[1] * e[1] + k[2] * sp.sin(e[2]))]
    )


@pytest.fixture(scope="module")
def flipped_kanayama():
    """Control re-derived (uncached body of derive_control) with the omega term of V_c flipped."""
    mp = pytest.MonkeyPatch()
    mp.setattr(control, "kanayama_law", _flipped_kanayama)
    try:
        bad = control.derive_control.__wrapped__()
    finally:
        mp.undo()
    assert bad.V_c != control.derive_control().V_c  # the cached one is intact
    return bad


def test_flipped_kanayama_law_changes_eq14_and_eq16_kanayama(model, base_kin, flipped_kanayama):
    kin = kinematic_claims(model, flipped_kanayama, SEED)
    before, after = verdicts(base_kin[0]), verdicts(kin)
    assert after["eq14"][0] == "fails"  # no k_1 > 0 maps (14) to it
    assert after["eq16.kanayama"] != before["eq16.kanayama"]
    assert after["eq16.kanayama"] == ("fails", "")
    for cid in ("eq15", "eq16", "eq16.sign"):  # built on (14), not on V_c
        assert after[cid] == before[cid], cid


@pytest.mark.slow
def test_flipped_kanayama_law_changes_the_composite_verdicts(model, flipped_kanayama):
    after = verdicts(composite_claims(model, flipped_kanayama, SEED)[0])
    assert after["composite.axle"] == ("fails", "")
    assert after["composite.axle"] != EXPECTED["composite.axle"][:2]
    assert after["composite.com"] != EXPECTED["composite.com"][:2]


# (b) a wrong Lyapunov derivative, and misprints that must not hold ---------------------
@pytest.mark.parametrize(
    "label, build",
    [
        ("+ y~^2", lambda env: sp.Matrix([-s.k_x * s.ex**2 + s.ey**2])),
        ("2 k_x", lambda env: sp.Matrix([-2 * s.k_x * s.ex**2])),
        ("+ k_x", lambda env: sp.Matrix([s.k_x * s.ex**2])),
    ],
)
def test_wrong_printed_eq16_fails(model, ctrl, monkeypatch, label, build):
    monkeypatch.setitem(paper.CONTROL, "eq16", Printed("eq16", label, build))
    c = by_id(kinematic_claims(model, ctrl, SEED))["eq16"]
    assert c.status == "fails", (label, c.note)
    assert c.counterexample is not None
    # the counterexample: the printed value is not W' under (14), evaluated numerically
    printed = _at(build({})[0], c.counterexample)
    assert abs(_numeric_W_rate_14(c.counterexample, sign=+1) - printed) > 1e-6


@pytest.mark.parametrize(
    "cid, build, expect",
    [
        ("eq23", lambda env: s.z.T * env["K"] * s.z, "fails"),  # + z^T K z
        pytest.param(  # a factor 1/2 too many
            "eq23", lambda env: -s.z.T * env["K"] * s.z / 2, "fails", marks=pytest.mark.slow
        ),
        pytest.param(  # + K z for - K z
            "eq22",
            lambda env: s.z.T * (-env["Cbar"] * s.z + env["K"] * s.z),
            "fails",
            marks=pytest.mark.slow,
        ),
        pytest.param(
            "eq19",
            lambda env: env["Mbar"] * s.zdot + env["Cbar"] * s.z - env["K"] * s.z,
            "fails",
            marks=pytest.mark.slow,
        ),
    ],
)
def test_misprinted_dynamic_claims_do_not_hold(model, ctrl, monkeypatch, cid, build, expect):
    monkeypatch.setitem(paper.CONTROL, cid, Printed(cid, "misprint", build))
    c = by_id(dynamic_claims(model, ctrl, SEED))[cid]
    assert c.status == expect, c.note
    assert c.counterexample is not None


@pytest.mark.slow
def test_misprinted_error_dynamics_fail(model, ctrl, monkeypatch):
    """(13) with +v for -v is not a typesetting confusion nor rescued by d = 0."""
    bad = Printed(
        "eq13",
        "x~' = omega y~ + v + v_d cos(phi~) ...",
        lambda env: sp.Matrix(
            [
                s.omega * s.ey + s.v + s.v_r * sp.cos(s.ephi),
                -s.omega * s.ex + s.v_r * sp.sin(s.ephi),
                s.omega_r - s.omega,
            ]
        ),
    )
    monkeypatch.setitem(paper.CONTROL, "eq13", bad)
    c = error_claims(model, ctrl, SEED)[0]
    assert c.id == "eq13" and c.status == "fails"
    assert c.counterexample["v"] != 0


def test_wrong_printed_eq15_changes_the_verdict(model, ctrl, monkeypatch):
    wrong = lambda env: sp.Matrix([s.ex**2 / 2 - s.ey**2 / 2])  # noqa: E731  indefinite
    monkeypatch.setitem(paper.CONTROL, "eq15", Printed("eq15", "W indefinite", wrong))
    assert by_id(kinematic_claims(model, ctrl, SEED))["eq15"].status != "holds"


def test_true_but_unproven_sign_is_not_conditional():
    # x^2 + v^2 - 2 x v cos(phi) >= (|x| - |v|)^2 >= 0 for all values: -(...) <= 0 always
    q = -(s.ex**2 + s.v_r**2 - 2 * s.ex * s.v_r * sp.cos(s.ephi))
    c = check_sign("t", "", q, conditions=(s.v_r,), seed=SEED)
    assert c.counterexample is None  # no sample violates it ...
    assert c.status in ("holds", "undecided")  # ... yet it is reported 'conditional v_r = 0'


# (c) a dropped d ------------------------------------------------------------------------
def _subs_d0(obj):
    if isinstance(obj, dict):
        return {k: _subs_d0(v) for k, v in obj.items()}
    return obj.subs(s.d, 0)


@pytest.fixture(scope="module")
def no_d(model, ctrl):
    """The model and the controllers with d = 0 substituted in every field (copies)."""
    m0 = dataclasses.replace(
        model, **{f.name: _subs_d0(getattr(model, f.name)) for f in dataclasses.fields(model)}
    )
    c0 = dataclasses.replace(
        ctrl, **{f.name: _subs_d0(getattr(ctrl, f.name)) for f in dataclasses.fields(ctrl)}
    )
    return m0, c0


def test_dropped_d_makes_eq3_hold(model, no_d, report):
    # model_claims(m0) itself stops at eq5: the zoo-in-lambdify bug of
    # tests/test_compare.py::test_condition_with_zero_denominator_is_rejected; eq3 alone:
    m0, _ = no_d
    c = check_equal(
        paper.MODEL["eq3"], m0.A * s.qdot, model_env(m0), conditions=PARAMETER_CONDITIONS, seed=SEED
    )
    assert by_id(report)["eq3"].status == "conditional"
    assert (c.status, c.condition) == ("holds", "")


def test_dropped_d_makes_the_error_dynamics_hold(no_d, report):
    m0, c0 = no_d
    got, base = verdicts(error_claims(m0, c0, SEED)), verdicts(report)
    assert base["eq13"] == ("conditional", "d = 0")
    assert got["eq13"] == ("corrected", "")  # only the dropped tilde remains
    for cid in ("A.24", "A.29.step3", "A.29.step4", "A.29.step5", "A.29"):
        assert base[cid] == ("conditional", "d = 0")
        assert got[cid] == ("holds", ""), cid


def test_dropped_d_makes_eq16_hold(no_d, report):
    m0, c0 = no_d
    got, base = verdicts(kinematic_claims(m0, c0, SEED)), verdicts(report)
    assert got["eq16"] == ("holds", "")
    assert got["eq16.sign"] == ("holds", "")
    assert got["eq16.line2"] == got["eq16.line3"] == ("corrected", "")
    assert got["eq16.kanayama"] == ("conditional", "v_r >= 0")
    for cid in ("eq16", "eq16.sign", "eq16.line2", "eq16.line3", "eq16.kanayama"):
        assert got[cid] != base[cid], cid


@pytest.mark.slow
def test_dropped_d_composite_at_the_com(no_d):
    m0, c0 = no_d
    got = verdicts(composite_claims(m0, c0, SEED)[0])
    assert got["composite.com"] == ("conditional", "v_r >= 0")
    assert got["composite.com"] != EXPECTED["composite.com"][:2]


# (d) a wrong Cbar ------------------------------------------------------------------------
def _cbar_sign(m):  # one sign flipped: symmetric, not skew
    C = m.Cbar.copy()
    C[1, 0] = -C[1, 0]
    return C


def _cbar_extra(m):  # a term no parameter condition removes
    return m.Cbar + sp.Matrix([[0, 0], [0, s.omega / s.r]])


CBAR_MUTATIONS = {
    "sign": (_cbar_sign, ("conditional", "d = 0")),
    "abs": (lambda m: m.Cbar.applyfunc(sp.Abs), ("conditional", "d = 0")),
    "extra": (_cbar_extra, ("fails", "")),
}


@pytest.mark.parametrize(
    "label",
    [
        "sign",
        pytest.param("abs", marks=pytest.mark.slow),
        pytest.param("extra", marks=pytest.mark.slow),
    ],
)
def test_wrong_cbar_changes_eq11_and_eq23(model, ctrl, label):
    make, expect = CBAR_MUTATIONS[label]
    bad = dataclasses.replace(model, Cbar=make(model))
    assert not (bad.Cbar + bad.Cbar.T).is_zero_matrix  # really not skew
    base = {k: v[:2] for k, v in EXPECTED.items()}
    eq11 = by_id(model_claims(bad, SEED))["eq11"]
    dyn = verdicts(dynamic_claims(bad, ctrl, SEED))
    assert (eq11.status, eq11.condition) == expect
    assert dyn["eq23"] == expect
    assert dyn["eq23.sign"][0] == expect[0]
    for cid in ("eq11", "eq23", "eq23.sign"):
        got = (eq11.status, eq11.condition) if cid == "eq11" else dyn[cid]
        assert got != base[cid], cid
    # the controller was built with the true Cbar, so (19) no longer holds in this plant
    assert dyn["eq19"] != base["eq19"]


# --------------------------------------------------------------------------------------
# The derivation document (derive/docgen.py) shows this report
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def document(model, ctrl, report):
    from derive.docgen import derivation_markdown

    return derivation_markdown(model, ctrl, report)


def test_derivation_document_is_generated(document):
    assert document.splitlines()[0] == (
        "<!-- generated by derive, do not edit (regenerate with: python -m derive) -->"
    )
    assert (GENERATED / "derivation.md").read_text() == document
    assert document.count("$$") % 2 == 0
    for lhs in ("T =", "M(q) =", "\\bar C =", "\\dot V =", "V_{14} =", "\\bar\\tau_{c} ="):
        assert f"\n{lhs}" in document, lhs


def test_derivation_document_lists_every_claim_not_holding(document, report):
    for c in report:
        heading = f"### `{c.id}`: {c.status}"
        assert (heading in document) == (c.status != "holds"), c.id
        assert f"| `{c.id}` | {c.status} |" in document


def test_derivation_document_derived_forms_are_the_report(model, ctrl, report):
    """The objects docgen shows beside the printed forms are those the checker judged."""
    from derive.control import combined_rates
    from derive.docgen import _objects

    names = {t.name: t for t in vars(s).values() if isinstance(t, sp.Symbol)}
    claims = by_id(report)
    for cid, (_, obj) in _objects(model, ctrl, combined_rates(ctrl, model))["claims"].items():
        if cid == "eq11" or cid.startswith("A."):  # stated in words / as two objects
            continue
        text = claims[cid].derived.rsplit(" = ", 1)[-1].removesuffix("^T")
        parsed = sp.Matrix(sp.flatten([sp.sympify(text, locals=names)]))
        want = sp.Matrix(sp.flatten([obj]))
        assert (parsed - want).applyfunc(sp.simplify).is_zero_matrix, cid
