"""The processes derive uses with --jobs > 1 give what one process gives (issue 18)."""

from __future__ import annotations

import os

import pytest
import sympy as sp

from derive.algebra.numeric import lambdified
from derive.pipeline.pipeline import in_background

u, w = sp.symbols("u_par w_par", real=True)


def test_in_background_runs_elsewhere_and_hands_back_value_or_error():
    assert in_background(os.getpid)() != os.getpid()  # another process computed it
    assert in_background(os.getpid, enabled=False)() == os.getpid()

    def bad() -> None:
        raise ValueError("no robot here")

    with pytest.raises(ValueError, match="no robot here"):
        in_background(bad)()


def test_lambdified_compiles_once_and_evaluates_as_lambdify():
    expr = [sp.sin(u) * w, u**2 - w]
    f = lambdified([u, w], expr)
    assert lambdified([u, w], list(expr)) is f  # the same expression: compiled once
    assert f(0.5, 2.0) == sp.lambdify([u, w], expr, modules="numpy")(0.5, 2.0)
    assert lambdified([w, u], expr) is not f  # other arguments: another function
