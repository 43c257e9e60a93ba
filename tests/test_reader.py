"""The claims-file expression reader admits arithmetic on known names and nothing else."""

from __future__ import annotations

import pytest
import sympy as sp

from derive.algebra import symbols as s
from derive.proof.reader import ExpressionError, parse, parse_matrix

NAMES = {"e_x": s.ex, "e_phi": s.ephi, "k_1": s.k_1, "z": s.z, "M": sp.eye(2)}
WHERE = "claim 'c1'"


def test_arithmetic_and_functions():
    got = parse("k_1*e_x**2/2 - 3*sin(e_phi) + atan2(e_x, 1) + Abs(e_x)", NAMES, WHERE)
    want = s.k_1 * s.ex**2 / 2 - 3 * sp.sin(s.ephi) + sp.atan2(s.ex, 1) + sp.Abs(s.ex)
    assert sp.simplify(got - want) == 0


def test_decimals_are_exact():
    assert parse("0.1 + 0.2", NAMES, WHERE) == sp.Rational(3, 10)


def test_matrix_forms():
    assert parse("transpose(z)*M*z", NAMES, WHERE) == sp.Matrix([s.z_v**2 + s.z_omega**2])
    m = parse_matrix([["e_x", "0"], ["0", "k_1"]], NAMES, WHERE)
    assert m == sp.diag(s.ex, s.k_1)
    assert parse_matrix(["e_x", "k_1"], NAMES, WHERE).shape == (2, 1)


@pytest.mark.parametrize(
    "text, token",
    [
        ("__import__('os').system('echo x')", "attribute access '.system'"),
        ("e_x.__class__", "attribute access '.__class__'"),
        ("__builtins__", "name '__builtins__'"),
        ("open('f')", "unknown function 'open'"),
        ("eval('1')", "unknown function 'eval'"),
        ("lambda: 1", "lambda"),
        ("'text'", "constant 'text'"),
        ("e_x ^ 2", "'^'"),
        ("e_x[0]", "subscript"),
        ("[e_x for e_x in z]", "comprehension"),
        ("sin(x=e_x)", "keyword or starred argument"),
        ("e_x if k_1 else 0", "conditional expression"),
        ("e_x < 1", "comparison"),
        ("y_r", "unknown name 'y_r'"),
        ("True", "constant True"),
        ("1j", "constant 1j"),
        ("(e_x := 1)", "assignment expression"),
        ("e_x +", "cannot parse"),
    ],
)
def test_refused(text, token):
    with pytest.raises(ExpressionError) as err:
        parse(text, NAMES, WHERE)
    msg = str(err.value)
    assert msg.startswith(WHERE) and token in msg and "\n" not in msg


def test_nothing_is_evaluated(tmp_path):
    marker = tmp_path / "ran"
    with pytest.raises(ExpressionError):
        parse(f"__import__('pathlib').Path('{marker}').touch()", NAMES, WHERE)
    assert not marker.exists()


def test_deep_nesting_and_length_are_refused():
    with pytest.raises(ExpressionError, match="nested too deeply|longer than"):
        parse("(" * 5000 + "e_x" + ")" * 5000, NAMES, WHERE)
    with pytest.raises(ExpressionError, match="longer than"):
        parse("e_x+" * 2000 + "e_x", NAMES, WHERE)


def test_shape_errors_are_one_line():
    with pytest.raises(ExpressionError, match="claim 'c1'"):
        parse("M*e_x + z", NAMES, WHERE)
    with pytest.raises(ExpressionError, match="divide by or raise to a matrix"):
        parse("e_x/M", NAMES, WHERE)
    with pytest.raises(ExpressionError, match="rows of unequal length"):
        parse_matrix([["e_x"], ["e_x", "k_1"]], NAMES, WHERE)
