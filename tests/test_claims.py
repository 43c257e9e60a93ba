"""The claims report: every current verdict, and the checker's answer to wrong claims.

Part 1 pins each verdict of the report (status, condition, the correction found) and
re-evaluates every counterexample numerically with the generated CasADi functions, not
with the checker's SymPy expressions. Part 2 feeds the checker wrong printed forms (edited
copies of the paper's claims file) and wrong derivations, and requires the verdicts to move
into the category the rules name; Part 3 is the mechanical mutation score.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

# the closed-loop Lyapunov rate built from the generated functions only (tests/test_control.py)
from test_control import loop_rate

import wmr_sym
from derive.algebra import symbols as s
from derive.checker.checker import Checker, check_files
from derive.model import control
from derive.pipeline.main import SEED
from derive.proof.claimfile import paper_claims

GENERATED = Path(__file__).resolve().parent.parent / "generated"
TABLE_I = dict(zip(wmr_sym.PARAM_NAMES, (2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021), strict=True))

_HOLDS = ("holds", "", "symbolic residual 0")
_SIGN = ("holds", "", "sign proven by SymPy's assumptions")
_SWAP = ("corrected", "", "correction: left/right wheel labels swapped")
_D0 = ("conditional", "d = 0", "holds only if d = 0")
_PROP = "d = 0 (local, v_r > 0)"
#: every reported condition is checked on both sides (200 points each)
_CHECKED = "checked at 400 points (100.0 % agree)"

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
    "prop1": ("conditional", "d = 0", "the weakest eq13: conditional"),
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
    "eq14": ("conditional", "k_phi = 0 and k_1 = k_y", "the printed law is kanayama with"),
    "eq15": ("holds", "", "W(0) = 0; W >= 0 proven"),
    "eq16.line1": _HOLDS,
    "eq16.line2": ("conditional", "d = 0", "after correction: theta printed for phi~"),
    "eq16.line3": ("conditional", "d = 0", "after correction: theta printed for phi~"),
    "eq16": _D0,
    "eq16.sign": ("conditional", "d = 0", "sign-definite only if d = 0; " + _CHECKED),
    "eq16.kanayama": ("conditional", "d = 0 and v_r >= 0", "v_r >= 0; " + _CHECKED),
    "prop2": ("conditional", _PROP, "condition d = 0 " + _CHECKED),
    # Section V's numbers decide: e* != 0 (d*omega_r = 0.006), unstable there (the simulation)
    "prop2.section_v": ("fails", "", "unstable there (lambda = 0.0952 ± 3.16i)"),
    # on a straight line e = 0 is an equilibrium, but trace v_r*d*k_1 > 0 of (e_y, e_phi)
    "prop2.line": ("fails", "", "unstable: lambda = 0.1 ± 3.16i"),
    "kanayama.stability": ("conditional", _PROP, "condition d = 0 " + _CHECKED),
    "kanayama.section_v": ("fails", "", "exponentially stable there"),
    "sec5.gains": ("conditional", "k_phi = 0 and k_1 = k_y", "k_phi = 12 contradicts eq14"),
    "eq19": _HOLDS,
    "eq21": ("corrected", "", "correction: spurious subscript: Mbar_11 printed for Mbar"),
    "eq22": _HOLDS,
    "eq23": _HOLDS,
    "eq23.sign": _SIGN,
    "prop3.composite_fn.com": ("fails", "", "sign violated even with v_r >= 0"),
    "prop3.composite_fn.axle": ("fails", "", "sign violated"),
    "composite.com": ("conditional", "d = 0 and v_r >= 0", "v_r >= 0; " + _CHECKED),
    "composite.axle": ("conditional", "v_r >= 0", "only if v_r >= 0; " + _CHECKED),
    "prop3": ("conditional", _PROP, "condition d = 0 " + _CHECKED),
    "prop3.section_v": ("fails", "", "unstable there (lambda = 0.0952 ± 3.16i)"),
}

#: Sign claims with a counterexample: how to evaluate d/dt of their Lyapunov function
#: numerically (controller of loop_rate, tracked point, and the gain vector k used).
SIGN_LOOPS = {
    "eq16.sign": (None, "com", ("k_x", "k_1", None)),  # law (14) = Kanayama with k_phi = 0
    "eq16.kanayama": (None, "com", ("k_x", "k_y", "k_phi")),
    "prop3.composite_fn.com": ("dynamic_control", "com", ("k_x", "k_1", None)),  # (14), W of (15)
    "prop3.composite_fn.axle": ("dynamic_control", "at", ("k_x", "k_1", None)),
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
    """The whole report, computed once for this module (about 10 s)."""
    return check_files(model, ctrl, [paper_claims()], SEED)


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
    args = _loop_args(c.counterexample, SIGN_LOOPS["prop3.composite_fn.axle"][2])
    assert loop_rate("dynamic_control", "at", **args) > 1e-6
    assert loop_rate("composite_control", "at", **args) <= 1e-10


# --------------------------------------------------------------------------------------
# Part 2: wrong printed forms and wrong derivations land in the category the rules name
# --------------------------------------------------------------------------------------
def edited(**define) -> object:
    """The paper's claims file with some [define] entries replaced."""
    cf = paper_claims()
    return dataclasses.replace(cf, define={**cf.define, **define})


def check_ids(model, ctrl, cf, ids, prior=None):
    sub = dataclasses.replace(cf, claims=tuple(c for c in cf.claims if c.id in ids))
    return by_id(Checker(model, ctrl, SEED).check_file(sub, prior))


def test_sign_error_in_an_L_term_fails_not_conditional(model, ctrl):
    cf = edited(H_6=[["1/r", "-L/r"], ["1/r", "-L/r"]], I_1="I_c + 2*m_w*(d**2 - L**2) + 2*I_m")
    got = check_ids(model, ctrl, cf, {"eq6", "eq1.M"})
    assert got["eq6"].status == "fails" and "L = 0" not in got["eq6"].note
    assert got["eq1.M"].status == "fails"


def test_wrong_d_term_is_a_wrong_form_not_d_equals_zero(model, ctrl):
    for S_7 in (
        [["cos(phi)", "-d*sin(phi)"], ["sin(phi)", "-d*cos(phi)"], ["0", "1"]],
        [["cos(phi)", "2*d*sin(phi)"], ["sin(phi)", "-d*cos(phi)"], ["0", "1"]],
    ):
        got = check_ids(model, ctrl, edited(S_7=S_7), {"eq4", "eq7", "eq10"})
        for cid in ("eq4", "eq7", "eq10"):
            assert got[cid].status == "fails", (cid, got[cid].note)
            assert got[cid].condition == ""


def test_m_w_sign_error_fails(model, ctrl):
    got = check_ids(model, ctrl, edited(m_1="m_c - 2*m_w"), {"eq1.M", "eq10", "P1"})
    assert got["eq1.M"].status == "fails" and got["eq10"].status == "fails"


def test_w_not_positive_definite_fails_with_a_counterexample(model, ctrl):
    got = check_ids(model, ctrl, edited(W_15="e_x**2/2 + (1 - cos(e_phi))/k_1"), {"eq15"})
    c = got["eq15"]
    assert c.status == "fails" and c.counterexample
    W = (
        c.counterexample["e_x"] ** 2 / 2
        + (1 - np.cos(c.counterexample["e_phi"])) / c.counterexample["k_1"]
    )
    assert W <= 1e-12 and any(c.counterexample[k] != 0 for k in ("e_x", "e_y", "e_phi"))
    got = check_ids(
        model, ctrl, edited(W_15="e_x**2/2 - e_y**2/2 + (1 - cos(e_phi))/k_1"), {"eq15"}
    )
    assert got["eq15"].status == "fails" and got["eq15"].counterexample


def test_symbol_swap_in_the_law_is_no_state_dependent_gain(model, ctrl):
    cf = edited(V_14=["k_x*e_x + v_r*cos(e_phi)", "omega_r + k_1*v_r*e_x"])
    c = check_ids(model, ctrl, cf, {"eq14"})["eq14"]
    assert c.status == "fails" and "depends on the state" in c.note


def test_the_law_is_read_by_the_claims_that_use_it(model, ctrl, report):
    """(14) with the sign of k_1 flipped: eq16 and its sign, prop2 and prop3 move."""
    cf = edited(V_14=["k_x*e_x + v_r*cos(e_phi)", "omega_r - k_1*v_r*e_y"])
    ids = {"eq16", "eq16.sign", "prop2", "prop3"}
    got = check_ids(model, ctrl, cf, ids)
    base = by_id(report)
    for cid in ids:
        assert (got[cid].status, got[cid].condition, got[cid].derived) != (
            base[cid].status,
            base[cid].condition,
            base[cid].derived,
        ), cid
    assert got["eq16"].status == "fails" and got["eq16.sign"].status == "fails"


def test_prop2_with_a_destabilising_law_fails(model, ctrl):
    cf = edited(V_14=["-k_x*e_x + v_r*cos(e_phi)", "omega_r + k_1*v_r*e_y"])
    c = check_ids(model, ctrl, cf, {"prop2"})["prop2"]
    assert c.status == "fails" and c.counterexample


def test_printed_18_is_read(model, ctrl):
    cf = edited(tau_18="Mbar*Vdot_d + Cbar*V_d + K*z")
    got = check_ids(model, ctrl, cf, {"eq19", "eq23", "eq23.sign"})
    assert got["eq19"].status == "fails" and got["eq23"].status == "fails"
    assert got["eq23.sign"].status == "fails" and got["eq23.sign"].counterexample


def test_citing_claims_cite_computed_statuses(model, ctrl, report):
    """prop1 takes the weakest of what it cites; with a wrong appendix step it fails."""
    cf = paper_claims()
    claims = list(cf.claims)
    i = next(k for k, c in enumerate(claims) if c.id == "A.30")
    claims[i] = dataclasses.replace(
        claims[i], fields={**claims[i].fields, "printed": "omega - omega_r"}
    )
    got = by_id(
        Checker(model, ctrl, SEED).check_file(dataclasses.replace(cf, claims=tuple(claims)))
    )
    assert got["A.30"].status == "fails"
    assert got["prop1"].status == "fails" and "A.30: fails" in got["prop1"].note
    assert "the weakest eq13: conditional" in by_id(report)["prop1"].note


def _without_d(obj):
    return obj.subs(s.d, 0) if hasattr(obj, "subs") else obj


def test_a_model_without_d_makes_the_d_claims_hold(model, ctrl):
    """Derived with d = 0 (the tracked point at the axle), the claims that needed d = 0 hold."""
    m0 = dataclasses.replace(
        model, **{f.name: _without_d(getattr(model, f.name)) for f in dataclasses.fields(model)}
    )
    c0 = dataclasses.replace(ctrl, edot=ctrl.edot.subs(s.d, 0), edot_at=ctrl.edot_at.subs(s.d, 0))
    got = check_ids(m0, c0, paper_claims(), {"eq3", "eq13", "eq16", "eq16.line2", "A.29"})
    assert got["eq3"].status == "holds"
    assert got["eq13"].status == "corrected" and got["eq16.line2"].status == "corrected"
    assert got["eq16"].status == "holds"


# --------------------------------------------------------------------------------------
# The derivation document (derive/export/docgen.py) shows this report
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def document(model, ctrl, report):
    from derive.export.docgen import derivation_markdown

    return derivation_markdown(model, ctrl, report, title=paper_claims().title)


def test_derivation_document_is_generated(document):
    assert document.splitlines()[0] == (
        "<!-- generated by derive, do not edit (regenerate with: python -m derive) -->"
    )
    assert (GENERATED / "derivation.md").read_text() == document
    assert document.count("$$") % 2 == 0
    for lhs in ("T =", "M(q) =", "\\bar C =", "\\dot V =", "\\bar\\tau_{c} ="):
        assert f"\n{lhs}" in document, lhs


def test_derivation_document_lists_every_claim_not_holding(document, report):
    for c in report:
        heading = f"### `{c.id}`: {c.status}"
        assert (heading in document) == (c.status != "holds"), c.id
        assert f"| `{c.id}` | {c.status} |" in document


def test_derivation_document_shows_printed_beside_derived(document, report):
    """Each claim not holding shows the printed form the checker read and what it derived."""
    for c in report:
        if c.status != "holds" and c.printed_expr is not None:
            block = document.split(f"### `{c.id}`: {c.status}")[1].split("### ")[0]
            assert "\nP = " in block, c.id
