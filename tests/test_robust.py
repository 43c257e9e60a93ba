"""Every claim gets a verdict: no claims file can crash the report (issue 17, items 1 and 7).

The three crashes of the issue (Samson's sin(e_phi)/e_phi read as 0/0; a law whose loop has
no equilibrium at 0; a gains claim citing a failing gain map), an exception inside a check,
short notes, the table's width and ``verify --fail-on``.
"""

from __future__ import annotations

import json

import pytest
from test_cli import _one_error_line, run

import derive.checker.checker as checker_module
from derive.checker.checker import Checker
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.pipeline.report import table
from derive.proof.claimfile import ClaimFileError, parse_claims_text
from derive.proof.compare import NOTE_CHARS, short_note

SAMSON = """\
[[claim]]
id = "samson"
kind = "stability"
law = ["k_x*e_x + v_r*cos(e_phi)", "omega_r + k_y*v_r*e_y*sin(e_phi)/e_phi + k_phi*e_phi"]
point = "axle"
"""

NO_EQUILIBRIUM = """\
[[claim]]
id = "wrong"
kind = "stability"
law = ["k_x*e_x + v_r*cos(e_phi) + 1", "omega_r + k_y*v_r*e_y + k_phi*sin(e_phi)"]
point = "axle"
values = { v_r = 1.0, omega_r = 0.0, k_x = 2.0, k_y = 1.0, k_phi = 1.0 }
"""

FAILING_MAP = """\
[[claim]]
id = "map"
kind = "gain_map"
printed = ["k_x*e_x + v_r*cos(e_phi) + e_y", "omega_r + k_1*v_r*e_y"]
object = "kanayama"
unknowns = ["k_1"]

[[claim]]
id = "g"
kind = "gains"
law = ["k_x*e_x + v_r*cos(e_phi) + e_y", "omega_r + k_1*v_r*e_y"]
map = "map"
values = { k_x = 8.0, k_y = 10.0 }
"""


def check(model, text: str):
    cf = parse_claims_text(text, "mine.toml")
    return {c.id: c for c in Checker(model, derive_control(), SEED).check_file(cf)}


def test_sin_x_over_x_is_a_removable_singularity(model):
    c = check(model, SAMSON)["samson"]
    assert c.status == "holds", c.note
    assert "exponentially stable" in c.note


def test_a_law_without_an_equilibrium_at_0_fails_with_e_star(model):
    c = check(model, NO_EQUILIBRIUM)["wrong"]
    assert c.status == "fails"
    assert "e = 0 is not an equilibrium" in c.note and "f(0) = [-1]" in c.note
    # e_x' = -k_x e_x - 1 at e_y = e_phi = 0: e* = (-1/k_x, 0, 0) = (-0.5, 0, 0)
    assert "[-0.5, 0, 0]^T" in c.note, c.note


def test_a_failing_gain_map_makes_the_gains_claim_fail_not_the_file(model):
    got = check(model, FAILING_MAP)
    assert got["map"].status == "fails"
    assert got["g"].status == "fails" and "no gain map" in got["g"].note


def test_a_gains_map_naming_another_kind_is_refused_up_front():
    text = FAILING_MAP.replace('kind = "gain_map"', 'kind = "positive_definite"')
    text = text.replace('printed = ["k_x', 'expression = "e_x**2"\nvariables = ["e_x"]\n#')
    text = text.replace('object = "kanayama"\nunknowns = ["k_1"]\n', "")
    with pytest.raises(ClaimFileError, match="field 'map' must name a gain_map claim"):
        parse_claims_text(text, "mine.toml")


def test_an_exception_inside_a_check_is_undecided_in_one_line(model, monkeypatch):
    def boom(*args, **kwargs):
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(checker_module, "stability_claim", boom)
    got = check(model, SAMSON + "\n" + FAILING_MAP)
    c = got["samson"]
    assert c.status == "undecided"
    assert c.note == "the check stopped (ZeroDivisionError: division by zero)"
    assert "\n" not in c.note and "second line" in c.detail
    assert got["map"].status == "fails"  # the others are still checked


def test_notes_are_short_and_the_rest_is_in_detail():
    parts = ["a" * 100, "b" * 150, "c" * 200]
    note, detail = short_note(parts)
    assert len(note) <= NOTE_CHARS and note.startswith("a" * 100 + "; " + "b" * 150)
    assert detail == "; ".join(parts)
    assert short_note(["short"]) == ("short", "")


def test_the_table_wraps_to_the_width():
    rows = [{"id": "x.1", "status": "fails", "condition": "", "note": "word " * 200}]
    lines = table(rows, width=100).splitlines()
    assert max(len(ln) for ln in lines) <= 100 and len(lines) > 10


@pytest.mark.slow
def test_verify_fail_on_and_width(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text(SAMSON + "\n" + NO_EQUILIBRIUM)
    proc = run("verify", "--claims", str(mine), "--fail-on", "fails,undecided")
    assert proc.returncode == 1, proc.stderr
    assert max(len(ln) for ln in proc.stdout.splitlines()) <= 100  # not a terminal: 100
    proc = run("verify", "--claims", str(mine), "--fail-on", "undecided", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert {c["id"]: c["status"] for c in doc["claims"]} == {"samson": "holds", "wrong": "fails"}
    assert all(len(c["note"]) <= NOTE_CHARS for c in doc["claims"])
    proc = run("verify", "--claims", str(mine), "--fail-on", "fials")
    assert proc.returncode == 2
    assert "--fail-on: unknown status 'fials'" in _one_error_line(proc)


SPELLINGS = """\
[define]
Wa = "e_x**2/2 + e_y**2/2 + (1 - cos(e_phi))/k_y"
Wb = "e_x**2/2 + e_y**2/2 + 2*sin(e_phi/2)**2/k_y"

[[claim]]
id = "a"
kind = "nonpositive"
object = "Wdot"
lyapunov = "Wa"
law = "kanayama"
point = "com"

[[claim]]
id = "b"
kind = "nonpositive"
object = "Wdot"
lyapunov = "Wb"
law = "kanayama"
point = "com"

[[claim]]
id = "sa"
kind = "stability"
lyapunov = "Wa"
law = "kanayama"
point = "com"

[[claim]]
id = "sb"
kind = "stability"
lyapunov = "Wb"
law = "kanayama"
point = "com"

[[claim]]
id = "singular"
kind = "positive_definite"
expression = "e_x**2/2 + e_y**2/2 + (1 - cos(e_phi))**2"
variables = ["e_x", "e_y", "e_phi"]

[[claim]]
id = "quartic_only"
kind = "positive_definite"
expression = "e_x**2/2 + e_y**2/2 + e_phi**3"
variables = ["e_x", "e_y", "e_phi"]
"""


def test_spelling_never_changes_a_verdict(model):
    """2 sin^2(x/2)/k_y is (1 - cos x)/k_y: the same verdict and condition (it read 'fails')."""
    got = check(model, SPELLINGS)
    assert (got["a"].status, got["a"].condition) == ("conditional", "d = 0 and v_r >= 0")
    assert (got["b"].status, got["b"].condition) == (got["a"].status, got["a"].condition)
    assert (got["sb"].status, got["sb"].condition) == (got["sa"].status, got["sa"].condition)


def test_definiteness_beyond_the_hessian(model):
    got = check(model, SPELLINGS)
    assert got["singular"].status == "holds", got["singular"].note
    assert "Hessian at 0 is singular" in got["singular"].note
    assert got["quartic_only"].status == "fails"  # e_phi^3 < 0 for e_phi < 0


def test_a_condition_without_a_proof_reads_undecided_not_fails():
    """Under v_r >= 0 the sign holds at every sampled point, but nothing proves it (a term
    SymPy cannot bound): the verdict is undecided, never fails."""
    import sympy as sp

    from derive.algebra import symbols as s
    from derive.proof.compare import check_sign

    q = -s.v_r * sp.sin(s.ephi) ** 2 * (2 + sp.cos(s.ex * s.ey)) - s.k_x * s.ex**2
    c = check_sign("x", "", q, sign=-1, conditions=[(s.v_r, "nonneg")], seed=SEED)
    assert c.status == "undecided", c.note
    assert "the proof does not close" in c.note
