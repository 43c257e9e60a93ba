"""Claims files a user writes: the format's errors are one line, and verify runs them."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_cli import _one_error_line, cli, run

from derive.checker.checker import Checker, ClaimCheckError
from derive.model.control import derive_control
from derive.proof.claimfile import ClaimFileError, paper_claims, parse_claims_text
from derive.proof.reader import ExpressionError

ROOT = Path(__file__).resolve().parent.parent
#: The README's worked example (kept in step with it by test_readme_example_is_this_file).
EXAMPLE = """\
[[claim]]
id = "mine.13"
kind = "equals"
object = "edot"
printed = ["omega*e_y - v + v_r*cos(e_phi)", "-omega*e_x + v_r*sin(e_phi) + d*omega", "omega_r - omega"]

[[claim]]
id = "mine.W"
kind = "positive_definite"
expression = "e_x**2/2 + e_y**2/2 + (1 - cos(e_phi))/k_y"
variables = ["e_x", "e_y", "e_phi"]
"""


def test_readme_example_is_this_file():
    """The claims tutorial's mine.toml (the heredoc its commands paste) is EXAMPLE, whose
    verdicts (both hold, as the page says) test_example_verdicts asserts."""
    root = Path(__file__).resolve().parent.parent
    readme = (root / "docs" / "tutorials" / "02-claims.md").read_text()
    block = re.search(r"cat > mine.toml <<'EOF'\n(.*?\n)EOF\n", readme, re.S)
    assert block is not None and block.group(1) == EXAMPLE


def check(model, text: str):
    cf = parse_claims_text(text, "mine.toml")
    return {c.id: c for c in Checker(model, derive_control(), 1).check_file(cf)}


def test_example_verdicts(model):
    got = check(model, EXAMPLE)
    assert got["mine.13"].status == "holds"
    assert got["mine.W"].status == "holds"


@pytest.mark.parametrize(
    "text, message",
    [
        ("[[claim]\nid = 1", "not valid TOML"),
        ("x = 1\n[[claim]]\nid='a'\nkind='all_of'\nof=['b']", "unknown top-level key 'x'"),
        ("title = 'no claims'", "no [[claim]] entries"),
        ("[[claim]]\nid = 'a b'\nkind = 'equals'", "field 'id' must be"),
        ("[[claim]]\nid = 'a'\nkind = 'equal'", "field 'kind' must be one of"),
        ("[[claim]]\nid = 'a'\nkind = 'equals'\nprinted = 'x'", "needs field 'object'"),
        ("[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'M'", "either 'printed' or both"),
        (
            "[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'M'\nprinted = 'x'\ncolour = 1",
            "unknown field 'colour'",
        ),
        (
            "[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'edot'\nprinted = 'x'\npoint = 'nose'",
            "field 'point' must be one of com, axle, got 'nose'",
        ),
        (
            "[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'M'\nprinted = 'x'\nfacts = ['magic']",
            "field 'facts' must be a list",
        ),
        (
            "[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'M'\nprinted = 3",
            "field 'printed' must be",
        ),
        (
            "[[claim]]\nid = 'a'\nkind = 'all_of'\nof = ['b']\n[[claim]]\nid = 'a'\nkind = 'all_of'\nof = ['b']",
            "claim id 'a' appears twice",
        ),
        (
            "[[claim]]\nid = 'a'\nkind = 'positive_definite'\nexpression = 'e_x**2'",
            "needs 'variables'",
        ),
        (
            "[values.t]\nm = 'heavy'\n[[claim]]\nid = 'a'\nkind = 'all_of'\nof = ['b']",
            "'m' must be a finite number",
        ),
    ],
)
def test_format_errors_are_one_line(text, message):
    with pytest.raises(ClaimFileError) as err:
        parse_claims_text(text, "mine.toml")
    assert message in str(err.value) and str(err.value).startswith("mine.toml")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "body, error, message",
    [
        ("object = 'Mbarr'\nprinted = 'x'", ExpressionError, "unknown name 'Mbarr'"),
        ("object = 'M'\nprinted = 'sin(x'", ExpressionError, "cannot parse"),
        (
            "object = 'Wdot'\nprinted = 'x'",
            ClaimCheckError,
            "object 'Wdot' needs the field 'lyapunov'",
        ),
        ("object = 'M'\nprinted = 'open(1)'", ExpressionError, "unknown function 'open'"),
    ],
)
def test_check_errors_name_the_claim(model, body, error, message):
    with pytest.raises(error) as err:
        check(model, f"[[claim]]\nid = 'mine.x'\nkind = 'equals'\n{body}\n")
    assert "claim 'mine.x'" in str(err.value) and message in str(err.value)


def test_define_may_not_shadow_a_derived_object(model):
    with pytest.raises(ClaimFileError, match="'Mbar' shadows"):
        check(
            model,
            "[define]\nMbar = 'x'\n[[claim]]\nid = 'a'\nkind = 'equals'\nobject = 'M'\nprinted = 'Mbar'",
        )


def test_wrong_user_claims_do_not_hold(model):
    wrong = EXAMPLE.replace("+ d*omega", "- d*omega").replace("e_y**2/2 + ", "")
    got = check(model, wrong)
    assert got["mine.13"].status == "fails"  # a wrong d term is a wrong form, not "d = 0"
    assert got["mine.W"].status == "fails" and got["mine.W"].counterexample  # W(0, y, 0) = 0


def test_paper_file_is_the_only_source_of_printed_forms():
    """Every built-in claim is one entry of the file (no printed form lives in code)."""
    cf = paper_claims()
    assert len({c.id for c in cf.claims}) == len(cf.claims) >= 50


# --------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_verify_user_file_json(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(EXAMPLE)
    proc = run("verify", "--claims", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [c["id"] for c in doc["claims"]] == ["mine.13", "mine.W"]
    assert set(doc["claims"][0]) >= {"id", "statement", "derived", "status", "condition", "note"}
    assert all(c["status"] == "holds" for c in doc["claims"])


def test_verify_with_paper_and_listings(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(EXAMPLE.replace('kind = "positive_definite"', 'kind = "positive_definite"'))
    assert cli.main(["verify", "--objects"]) == 0
    out = capsys.readouterr().out
    for name in ("M", "S", "Mbar", "Cbar", "Bbar", "edot", "Wdot"):
        assert f"\n{name} " in out
    assert cli.main(["verify", "--symbols"]) == 0
    out = capsys.readouterr().out
    for name in (
        "x y phi v omega v_r omega_r e_x e_y e_phi k_x k_y k_phi k_1 m_c m_w L r d I_c I_m".split()
    ):
        assert f"\n{name} " in out


@pytest.mark.slow
def test_verify_with_paper_adds_the_paper(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(EXAMPLE)
    proc = run("verify", "--claims", str(path), "--with-paper", "--json")
    ids = [c["id"] for c in json.loads(proc.stdout)["claims"]]
    assert ids[0] == "eq1.M" and ids[-2:] == ["mine.13", "mine.W"]


@pytest.mark.parametrize(
    "content, message",
    [
        (
            "[[claim]]\nid='evil'\nkind='equals'\nobject='M'\nprinted=\"__import__('os').system('touch PWNED')\"",
            "attribute access",
        ),
        ("[[claim]]\nid='x'\nkind='nope'", "field 'kind' must be one of"),
    ],
)
def test_verify_refuses_bad_files_in_one_line(tmp_path, content, message):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    proc = run("verify", "--claims", str(path), cwd=tmp_path)
    assert proc.returncode == 2
    assert message in _one_error_line(proc)
    assert not (tmp_path / "PWNED").exists()


def test_verify_missing_file_and_bad_seed(tmp_path):
    proc = run("verify", "--claims", str(tmp_path / "none.toml"))
    assert proc.returncode == 2 and "no such claims file" in _one_error_line(proc)
    proc = run("verify", "--seed", "-1")
    assert proc.returncode == 2 and "--seed" in _one_error_line(proc)


def test_listings_read_what_derive_wrote_without_sympy(tmp_path):
    """verify --objects / --symbols print generated/vocabulary.json, which equals the rows
    derived afresh, and a cold run (empty derive cache) imports no SymPy to print them."""
    from derive.pipeline import verify

    written = json.loads((ROOT / "generated" / verify.VOCABULARY_FILE).read_text())
    assert written["objects"] == verify.objects(use_cache=False)
    assert written["symbols"] == verify.symbols(use_cache=False)
    code = (
        "import sys; from wmr_sym.app import cli; cli.main(['verify', '--objects']); "
        "cli.main(['verify', '--symbols']); print('sympy' in sys.modules)"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "False"
    assert "\nMbar " in proc.stdout and "\nk_phi " in proc.stdout
