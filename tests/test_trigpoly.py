"""The cheap zero proof (derive/trigpoly.py): sound on identities, silent on non-identities."""

import numpy as np
import sympy as sp

from derive.trigpoly import is_rational_function, provably_zero, zero_by_trig_polynomials

x, y, a = sp.symbols("x y a")
pos = sp.Symbol("m", positive=True)


def test_proves_trig_and_rational_identities():
    assert zero_by_trig_polynomials(sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)
    assert zero_by_trig_polynomials(sp.tan(x) * sp.cos(x) - sp.sin(x))
    assert zero_by_trig_polynomials(
        sp.sin(x) ** 4 - sp.cos(x) ** 4 - sp.sin(x) ** 2 + sp.cos(x) ** 2
    )
    assert zero_by_trig_polynomials(1 / (pos + 1) - pos / (pos**2 + pos))
    # compound angles are written in their parts first
    assert zero_by_trig_polynomials(sp.sin(x - y) - sp.sin(x) * sp.cos(y) + sp.sin(y) * sp.cos(x))
    assert zero_by_trig_polynomials(sp.sin(2 * x) - 2 * sp.sin(x) * sp.cos(x))


def test_never_proves_a_nonzero_expression():
    rng = np.random.default_rng(3)
    for expr in (
        sp.sin(x),
        sp.sin(x) ** 2 - sp.cos(x) ** 2,
        sp.Integer(3),
        (x + y) ** 2 - x**2 - y**2,
        sp.sqrt(x) - x,
        sp.sin(x / 2) ** 2 - sp.sin(x) ** 2,
        x / (x * (sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)),  # undefined everywhere
    ):
        assert not zero_by_trig_polynomials(expr), expr
        f = sp.lambdify([x, y], expr)
        with np.errstate(all="ignore"):
            vals = [f(*rng.uniform(0.1, 2, 2)) for _ in range(5)]
        assert not np.allclose(np.nan_to_num(vals, nan=1.0), 0), expr  # the test's premise
    assert not zero_by_trig_polynomials(sp.Float(0.5) * x - x / 3)  # floats: not covered


def test_provably_zero_falls_back_on_simplify():
    half = sp.sin(x / 2) ** 2 - (1 - sp.cos(x)) / 2  # related angles: the cheap proof cannot
    assert not zero_by_trig_polynomials(half)
    assert provably_zero(half)


def test_rational_function():
    assert is_rational_function((x + 1) / (y**2 - a))
    assert not is_rational_function(x + sp.sin(y))
    assert not is_rational_function(sp.sqrt(x))
