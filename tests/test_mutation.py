"""Mutation testing of the checker: mechanical wrong forms of the paper's printed claims.

Each mutant changes one term (sign flipped, doubled, dropped) or one symbol (swapped for the
next of its kind) in a string a claim owns; an oracle independent of the checker's search
(plain numeric evaluation) says whether the mutant is wrong or equivalent.
"""

from __future__ import annotations

import copy
import re

import pytest

from derive.checker.checker import Checker, check_files
from derive.checker.mutation import (
    CITING,
    apply,
    mutants_of,
    owners,
    run_mutants,
    score,
    term_mutants,
)
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.claimfile import paper_claims

#: Wrong mutants whose verdict is not the operator's category, each for a stated reason.
#: eq19: with Cbar skew, -Cbar z is exactly Cbar^T z, which the correction table names
#: ("transpose dropped"), so the flipped term reads `corrected`, not `fails`.
KNOWN_CATEGORY_EXCEPTIONS = {("eq19", "flip term 'Cbar * z'")}


def test_term_operators():
    got = {(op, text) for op, text, _, _ in term_mutants("a + b*c - 2*d")}
    assert ("flip", "a - b * c - 2 * d") in got
    assert ("flip", "a + b * c + 2 * d") in got
    assert ("flip", "-a + b * c - 2 * d") in got
    assert ("double", "a + 2 * (b * c) - 2 * d") in got
    assert ("drop", "a - 2 * d") in got and ("drop", "b * c - 2 * d") in got
    assert ("drop", "a + b * c") in got
    assert {op for op, *_ in term_mutants("m_1")} == {"flip", "double", "drop"}
    assert term_mutants("0") == []


@pytest.fixture(scope="module")
def setup(model):
    ctrl = derive_control()
    cf = paper_claims()
    base = {c.id: c for c in check_files(model, ctrl, [cf], SEED)}
    return Checker(model, ctrl, SEED), cf, base


def test_every_claim_with_printed_strings_has_mutants(setup):
    _, cf, _ = setup
    owner = owners(cf)
    for entry in cf.claims:
        if entry.kind in ("all_of", "gains", "stability") or entry.id == "eq1.G":
            continue
        has = mutants_of(entry, cf, owner) or any(o == entry.id for o in owner.values())
        reads_only = entry.get("object") in ("Wdot", "Vzdot", "Wcdot") and entry.kind != "equals"
        assert has or reads_only, entry.id


def _check(outcomes):
    result = score(outcomes)
    assert result["missed"] == [], [
        (o.mutant.claim_id, o.mutant.change, o.status) for o in result["missed"]
    ]
    for o in outcomes:
        if o.wrong:
            assert o.status != "holds", (o.mutant.claim_id, o.mutant.change)
            if o.mutant.operator in ("flip", "double"):
                key = (o.mutant.claim_id, o.mutant.change)
                assert o.status == "fails" or key in KNOWN_CATEGORY_EXCEPTIONS, key
    odd = {(o.mutant.claim_id, o.mutant.change) for o in result["wrong_category"]}
    assert odd <= KNOWN_CATEGORY_EXCEPTIONS, odd - KNOWN_CATEGORY_EXCEPTIONS
    return result


def test_mutants_of_a_few_claims(setup):
    checker, cf, base = setup
    outcomes = run_mutants(checker, cf, base, SEED, only=["eq1.A", "eq3", "eq13", "eq15", "eq16"])
    result = _check(outcomes)
    assert result["wrong"] > 40 and result["caught_fraction"] == 1.0


@pytest.mark.slow
def test_mutants_of_every_claim_are_caught():
    """Every sixth mutant per claim and operator of the whole file (flip, double, drop, swap,
    sin <-> cos, argument scaled, exponent, other kind, cross term; every transposed matrix
    and entry swap, sin u spelled as a product, the reference reversed), so at least one of
    each operator on every claim: 420 of the 1,469 that ``wmr-sym verify --mutations``
    judges (388 of 1,409 before the last two operators: some five minutes on two
    processes), keeping the suite in its CI budget."""
    from derive.pipeline.verify import mutation_report

    result = mutation_report(SEED, workers=2, every=6, with_dependents=False)
    cf, owner = paper_claims(), owners(paper_claims())
    full = sum(len(mutants_of(c, cf, owner)) for c in cf.claims if c.kind not in CITING)
    assert 0.2 * full < result["mutants"] < 0.4 * full
    _check(result["outcomes"])
    assert result["caught_fraction"] == 1.0
    assert result["category_fraction"] >= 0.98
    assert result["stopped"] == []  # no check stopped on an exception
    # every claim reads the definitions it names: flipping one changes its result, or the
    # oracle shows the claim true whatever that term (e.g. (19) holds for any law V_d)
    assert result["reads"]
    assert all(r.changed or r.invariant for r in result["reads"])
    assert sum(r.changed for r in result["reads"]) > 0.8 * len(result["reads"])
    # the sample holds mutants of the claims the full run once could not finish
    assert {"eq19", "eq22"} <= {o.mutant.claim_id for o in result["outcomes"]}
    assert result["judged"] == result["mutants"]


@pytest.mark.slow
def test_claims_citing_a_mutated_form_never_stop(setup):
    """The forms that the citing claims read (V_14 of eq14, W_15 of eq15, W_ky of
    eq16.kanayama, tau_18 of eq19), a seeded sample of their mutants, with every claim that
    reads or cites them (prop1-3, sec5.gains, the Section V claims ...) checked again: each
    gets a verdict, none stops on an exception."""
    checker, cf, base = setup
    owned = ["eq14", "eq15", "eq16.kanayama", "eq19"]
    outcomes = run_mutants(checker, cf, base, SEED, only=owned, every=6, with_dependents=True)
    assert len(outcomes) >= 12
    cited = set().union(*[o.dependents for o in outcomes])
    assert {"prop2", "prop3", "sec5.gains", "prop2.section_v", "kanayama.stability"} <= cited
    assert [o.stopped for o in outcomes if o.stopped] == []
    for o in outcomes:
        assert all(
            st in ("holds", "corrected", "conditional", "undecided", "fails")
            for st, _ in o.dependents.values()
        )


def test_a_glyph_correction_that_cancels_printed_terms_is_not_offered(setup):
    """sin <-> cos in A.24 (x' sin(phi) - y' sin(phi)) and A.29.step2 (x' sin(phi) -
    y' sin(phi) ...): renaming y-dot to x-dot would cancel the two terms, leaving a form that
    holds (at d = 0). No author prints t - t, so that is no typesetting confusion: the mutants
    read `fails`, as the operator calls for (they read `corrected` and `conditional` before)."""
    checker, cf, base = setup
    owner = owners(cf)
    for cid in ("A.24", "A.29.step2"):
        entry = next(c for c in cf.claims if c.id == cid)
        trig = [m for m in mutants_of(entry, cf, owner) if m.operator == "trig"]
        assert len(trig) >= 2
        for m in trig:
            mcf, mentry = apply(cf, m)
            claim = checker.check(mentry, mcf, base)
            assert claim.status == "fails", (cid, m.change, claim.status, claim.note)
    # a real misprint with a condition keeps its correction: eq13's tilde, eq16's theta
    assert base["eq13"].status == "conditional" and "tilde dropped" in base["eq13"].note
    assert "theta printed for phi~" in base["eq16.line2"].note


def test_a_check_past_its_time_limit_is_named_and_not_judged(setup):
    """With a CPU-time limit no check can meet, every mutant of eq3 times out: none is
    caught or in a category, each is named with "timed out after", and judged is 0."""
    from derive.pipeline.verify import mutation_text

    checker, cf, base = setup
    slow = copy.copy(checker)
    slow.claim_timeout, slow.timeout_cpu = 1e-3, True
    outcomes = run_mutants(slow, cf, base, SEED, only=["eq3"], every=3)
    assert outcomes
    result = score(outcomes)
    assert result["judged"] == 0 and len(result["not_judged"]) == len(outcomes)
    assert result["caught"] == 0 and result["category_right"] == 0
    for o in outcomes:
        assert not o.caught and "timed out after 0.001 s of CPU time" in o.stopped["eq3"]
    text = mutation_text({**result, "reads": [], "outcomes": outcomes})
    assert f"judged: 0/{len(outcomes)}" in text and "timed out after" in text


def test_issue_30_traps_spelled_products_and_reversed_references(setup):
    """The two operators of issue 30 on claims that own sin and v_r (eq13's error dynamics,
    eq16's rate): sin u spelled 2 sin(u/2) cos(u/2) is an equivalent form, so the oracle
    calls it right and the verdict stays; v_r -> -v_r is wrong and caught, in category
    (fails or conditional); no check stops."""
    checker, cf, base = setup
    outcomes = run_mutants(
        checker, cf, base, SEED, only=["eq13", "eq16.line1"], operators=("spelled", "reverse")
    )
    ops = {o.mutant.operator for o in outcomes}
    assert ops == {"spelled", "reverse"}
    for o in outcomes:
        assert not o.stopped, (o.mutant.change, o.stopped)
        if o.mutant.operator == "spelled":
            assert o.wrong is False and o.status == base[o.mutant.claim_id].status
        else:
            assert o.wrong and o.caught and o.category_right, (o.mutant.change, o.status)


def test_factor_operator_doubles_and_halves_a_stated_condition():
    from derive.checker.mutation import factor_mutants

    got = {text for _, text, _, _ in factor_mutants("k_y < 1")}
    assert got == {"k_y < 2", "k_y < 0.5"}
    got = {text for _, text, _, _ in factor_mutants("k_phi >= 2*k_y")}
    assert got == {"k_phi >= 4 * k_y", "k_phi >= k_y"}  # 2*k -> k
    got = {text for _, text, _, _ in factor_mutants("k_x >= k_y")}
    assert got == {"k_x >= 2 * k_y", "k_x >= k_y / 2"}
    assert factor_mutants("v_r >= 0") == []  # no number but 0: nothing to scale
    assert {text for _, text, _, _ in factor_mutants("k_x**2 < 1")} == {
        "k_x ** 2 < 2",
        "k_x ** 2 < 0.5",
    }  # an exponent is no factor


def test_prop3_under_eq19s_mbar_vdot_mutants_is_decided_well_within_the_limit(setup):
    """The three mutants of eq19's 'Mbar * Vdot_d' (flipped, doubled, dropped) couple z to e:
    the (e, z) loop has a dense degree-5 block whose Hurwitz determinants ran past 60 s of
    CPU (the last full run's 3 time-outs). Now each prop3 check ends within 20 s of CPU
    with a verdict whose reason is true: where it reads fails, the named point has an
    eigenvalue with Re > 0 by numpy on the loop's Jacobian there (central differences of f
    evaluated at the point, no symbolic Jacobian)."""
    import time

    import numpy as np
    import sympy as sp

    from derive.checker.stability_claims import _field

    checker, cf, base = setup
    eq19 = next(c for c in cf.claims if c.id == "eq19")
    ms = [m for m in mutants_of(eq19, cf, owners(cf)) if "'Mbar * Vdot_d'" in m.change]
    assert {m.operator for m in ms} == {"flip", "double", "drop"}
    prop3 = next(c for c in cf.claims if c.id == "prop3")
    statuses = []
    for m in ms:
        mcf, mentry = apply(cf, m)
        done = {**base, "eq19": checker.check(mentry, mcf, base)}
        t0 = time.process_time()
        claim = checker.check(prop3, mcf, done)
        assert time.process_time() - t0 < 20, m.change
        assert not claim.note.startswith(("the check stopped", "the check timed out")), claim.note
        statuses.append(claim.status)
        if claim.status != "fails":
            assert "Hurwitz conditions not derived" in claim.detail + claim.note
            continue
        body = re.search(r"lambda = (-?[\d.e+-]+)[^{]*\{([^}]*)\}", claim.detail or claim.note)
        point = {k.strip(): float(v) for k, v in (kv.split(":") for kv in body.group(2).split(","))}
        f, state, _, _ = _field(checker.loop(prop3, checker._defs(mcf)))
        f = f.subs({s: point.get(s.name, 0.0) for s in f.free_symbols if s not in state})
        fn = sp.lambdify(list(state), list(f), "numpy")
        h = 1e-6
        cols = [
            (np.array(fn(*(h * u)), float) - np.array(fn(*(-h * u)), float)) / (2 * h)
            for u in np.eye(len(state))
        ]
        top = np.linalg.eigvals(np.array(cols).T).real.max()
        assert top > 0 and abs(top - float(body.group(1))) < 1e-2 * (1 + abs(top)), (m.change, top)
    assert "fails" in statuses


def test_a_mutation_run_over_a_claims_file_with_stated_conditions():
    """verify --mutations --claims FILE: the run mutates that file's claims (not the
    paper's), its stated conditions included (the factor operator on fierro.gains and
    fierro.one_gain); a sample (every 50th mutant per claim and operator) is judged with no
    check stopping, every wrong mutant caught."""
    from derive.pipeline.verify import mutation_report
    from derive.proof.claimfile import PAPER_CLAIMS

    path = PAPER_CLAIMS.parent / "fierro_lewis1997.toml"
    result = mutation_report(SEED, every=50, with_dependents=False, paths=[path])
    ids = {o.mutant.claim_id for o in result["outcomes"]}
    assert ids and all(i.startswith("fierro.") for i in ids)
    factor = [o for o in result["outcomes"] if o.mutant.operator == "factor"]
    assert {o.mutant.claim_id for o in factor} == {"fierro.gains", "fierro.one_gain"}
    assert result["stopped"] == [] and result["caught_fraction"] == 1.0
    assert result["judged"] == result["mutants"]
