"""The SymPy -> CasADi translator: refusals, shared subexpressions, numeric correctness."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from derive.export.export import FunctionSpec, Translator, UnsupportedNode, to_casadi

x, y, z = sp.symbols("x y z", real=True)
XYZ = sp.Matrix([x, y, z])


def spec(*outputs: sp.Expr, inputs=(("u", XYZ),)) -> FunctionSpec:
    return FunctionSpec(
        "f", "test", list(inputs), [(f"o{i}", sp.Matrix([e])) for i, e in enumerate(outputs)]
    )


def evaluate(expr: sp.Expr, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(CasADi value, numpy value of lambdify) of one expression at points (n, 3)."""
    fn = to_casadi(spec(expr))
    ref = sp.lambdify((x, y, z), expr, modules="numpy")
    got = np.array([float(fn(pt)) for pt in pts])
    want = np.array([float(ref(*pt)) for pt in pts])
    return got, want


# --------------------------------------------------------------------------------------
# Unsupported nodes
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "expr, name",
    [
        (sp.gamma(x), "gamma"),
        (sp.Piecewise((x, y > 0), (-x, True)), "Piecewise"),
        (sp.floor(x) + y, "floor"),
        (sp.besselj(0, x), "besselj"),
        (sp.I * x, "ImaginaryUnit"),
    ],
)
def test_unsupported_node_is_named(expr, name):
    with pytest.raises(UnsupportedNode) as info:
        to_casadi(spec(expr))
    assert name in str(info.value)
    assert isinstance(info.value, TypeError)  # UnsupportedNode is a TypeError


def test_unsupported_node_deep_inside_is_found():
    """A node nested in shared subexpressions of several outputs is still refused."""
    inner = sp.sin(x) * sp.loggamma(y + z)
    with pytest.raises(UnsupportedNode, match="loggamma"):
        to_casadi(spec(inner + 1, inner**2, sp.cos(inner)))


def test_free_symbol_and_non_real_refused():
    with pytest.raises(UnsupportedNode, match="free symbol w"):
        to_casadi(spec(x + sp.Symbol("w")))
    with pytest.raises(UnsupportedNode, match="oo"):
        to_casadi(spec(sp.oo * x))
    with pytest.raises(UnsupportedNode):
        Translator({})(sp.nan)


# --------------------------------------------------------------------------------------
# Common subexpressions are shared
# --------------------------------------------------------------------------------------
def test_common_subexpressions_shared():
    big = sum(sp.sin(k * x + y) * sp.exp(z / k) * sp.cos(x * y + k) for k in range(1, 9))
    n = 30
    # (a numeric factor would distribute over big's terms: SymPy's 2*(a+b) is 2*a + 2*b)
    outputs = [big * (y + k) if k % 2 else big + k * x for k in range(1, n + 1)]
    single = to_casadi(spec(big)).n_instructions()
    assert single > 60  # big really is big
    fn = to_casadi(
        FunctionSpec(
            "f", "", [("u", XYZ)], [("a", sp.Matrix(outputs[:15])), ("b", sp.Matrix(outputs[15:]))]
        )
    )
    naive = n * single
    # big is computed once; each output adds a handful of instructions
    assert fn.n_instructions() < single + 6 * n
    assert fn.n_instructions() < naive / 5
    # and the shared function is still right
    pt = np.array([0.3, -0.7, 1.1])
    ref = sp.lambdify((x, y, z), outputs, modules="numpy")(*pt)
    got = np.concatenate([np.array(fn(pt)[0]).ravel(), np.array(fn(pt)[1]).ravel()])
    np.testing.assert_allclose(got, ref, rtol=1e-13)


def test_translator_memoizes_repeated_nodes():
    u = ca.SX.sym("u", 3)
    tr = Translator({x: u[0], y: u[1], z: u[2]})
    e = sp.sin(x * y) + sp.exp(z)
    assert tr(e) is tr(e)  # the same SX object, not a rebuilt copy
    before = len(tr.memo)
    tr(e + 1)
    assert len(tr.memo) == before + 2  # only the new Add and the constant 1


# --------------------------------------------------------------------------------------
# Numeric correctness
# --------------------------------------------------------------------------------------
@pytest.fixture
def points():
    rng = np.random.default_rng(7)
    return rng.uniform(-3, 3, (40, 3))


@pytest.mark.parametrize(
    "expr",
    [
        sp.sqrt(x**2 + y**2 + 1),
        (x**2 + 1) ** sp.Rational(3, 2),
        (x**2 + 1) ** sp.Rational(-1, 2),
        (z**2 + 2) ** sp.Rational(1, 3),
        x**3 - y**5,
        1 / x,
        x**-2,
        y**-3,
        x / (y**2 + 1) ** 2,
        sp.Abs(x) * sp.sign(y) + sp.Max(x, y, z) - sp.Min(x, z),
        sp.exp(-(x**2)) * sp.log(y**2 + 1) + sp.tan(z / 4),
        sp.pi * x + sp.E * y + sp.Rational(2, 7),
        (y**2 + 1) ** (x / 3),
    ],
    ids=str,
)
def test_translation_numerically_correct(expr, points):
    got, want = evaluate(expr, points)
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)


def test_atan2_every_quadrant(points):
    pts = points.copy()
    # the four quadrants, the four half-axes, and the branch cut y = -0.0 / +0.0 at x < 0
    pts[:10, :2] = [
        [1, 1],
        [-1, 1],
        [-1, -1],
        [1, -1],
        [0, 1],
        [0, -1],
        [1, 0],
        [-1, 0],
        [-2, 1e-300],
        [-2, -1e-300],
    ]
    for expr in (sp.atan2(y, x), sp.atan2(x * y, z + x), sp.atan2(y, x) ** 2):
        got, want = evaluate(expr, pts)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)
    got, _ = evaluate(sp.atan2(y, x), pts[:8])
    np.testing.assert_allclose(got, np.pi * np.array([1, 3, -3, -1, 2, -2, 0, 4]) / 4, atol=1e-15)


def test_matrix_inputs_and_outputs_are_column_major():
    """A non-symmetric 2x3 input and a 3x2 output keep their entries in place."""
    A = sp.Matrix(2, 3, sp.symbols("a0:6", real=True))
    out = A.T * sp.Matrix([[1, 2], [3, 5]])  # 3x2, every entry distinct
    fn = to_casadi(FunctionSpec("g", "", [("A", A)], [("out", out)]))
    rng = np.random.default_rng(11)
    val = rng.normal(size=(2, 3))
    got = np.array(fn(val))
    want = val.T @ np.array([[1, 2], [3, 5]])
    assert got.shape == (3, 2)
    np.testing.assert_allclose(got, want, rtol=1e-14)
    assert fn.name_in() == ["A"] and fn.name_out() == ["out"]
