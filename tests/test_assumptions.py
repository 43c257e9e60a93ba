"""Stated assumptions (``assume``): read safely, decided on the assumed set, unneeded named."""

from __future__ import annotations

import pytest
import sympy as sp

from derive.checker.checker import VOCAB_VALUES, Checker, ClaimCheckError
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.assumptions import AssumptionError, read_assumptions, substitution
from derive.proof.claimfile import ClaimFileError, parse_claims_text
from derive.proof.reader import ExpressionError

SIGN = """\
[define]
Wk = "e_x**2/2 + e_y**2/2 + (1 - cos(e_phi))/k_y"

[[claim]]
id = "a"
kind = "nonpositive"
object = "Wdot"
law = "kanayama"
lyapunov = "Wk"
point = "axle"
assume = {assume}
"""


def check(model, assume: str):
    cf = parse_claims_text(SIGN.format(assume=assume), "mine.toml")
    return Checker(model, derive_control(), SEED).check_file(cf)[0]


def test_sufficient_assumptions_hold_and_each_is_needed(model):
    c = check(model, '["v_r >= 0"]')
    assert c.status == "holds" and "holds under v_r >= 0; each is needed" in c.note


def test_an_unneeded_assumption_is_named(model):
    c = check(model, '["v_r >= 0", "k_x >= 1"]')
    assert c.status == "holds" and "not needed: k_x >= 1" in c.note


def test_insufficient_assumptions_give_the_missing_condition(model):
    c = check(model, '["k_x >= 1"]')
    assert (c.status, c.condition) == ("conditional", "v_r >= 0")
    assert "under k_x >= 1 it still needs v_r >= 0" in c.note
    assert "v_r" in c.counterexample and c.counterexample["k_x"] >= 1  # back in k_x, not s1


@pytest.mark.parametrize(
    "assume, error, message",
    [
        ('["e_x >= 0"]', ClaimCheckError, "may name parameters and gains only, not e_x"),
        ('["k_x"]', ExpressionError, "must be one comparison"),
        ('["1 < k_x < 2"]', ExpressionError, "must be one comparison"),
        ('["__import__(1) > 0"]', ExpressionError, "mine.toml: claim 'a'"),
        ('["2 > 1"]', ClaimCheckError, "compares numbers only"),
        ('"v_r >= 0"', ClaimFileError, "field 'assume' must be a non-empty list of strings"),
    ],
)
def test_bad_assumptions_are_one_line(model, assume, error, message):
    with pytest.raises(error) as exc:
        check(model, assume)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_assume_is_refused_on_kinds_without_it():
    text = '[[claim]]\nid = "x"\nkind = "equals"\nobject = "M"\nprinted = "M"\nassume = ["d > 0"]'
    with pytest.raises(ClaimFileError, match="unknown field 'assume'"):
        parse_claims_text(text, "mine.toml")


def test_parametrization_is_exact_and_chains():
    asm = read_assumptions(
        ["4*k_x*K_1 >= 1", "4*v_r*k_phi*k_y*K_2 >= 1", "v_r >= 0"], VOCAB_VALUES, "x"
    )
    sub = substitution(asm)
    assert len(sub) == 2  # v_r >= 0 is implied by the second: no third slack
    for a in asm[:2]:
        g = sp.expand((a.relation.lhs - a.relation.rhs).subs(sub))
        assert g.is_nonnegative  # every point of the parametrization satisfies it


def test_a_contradiction_is_refused():
    with pytest.raises(AssumptionError, match="contradicts"):
        substitution(read_assumptions(["k_x == 1", "k_x == 2"], VOCAB_VALUES, "x"))
