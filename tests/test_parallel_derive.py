"""The processes derive uses with --jobs > 1 give what one process gives (issue 18)."""

from __future__ import annotations

import os

import pytest
import sympy as sp

from derive import model as derive_model_module
from derive.model import parallel_simplify, simplified_matrix
from derive.numeric import lambdified
from derive.pipeline import in_background

# symbols of this file only, so no entry below is in the process's simplify cache yet
u, w, y = sp.symbols("u_par w_par y_par", real=True)


def test_parallel_simplify_gives_the_entries_one_process_gives():
    m = sp.Matrix(
        [
            [sp.sin(u) ** 2 + sp.cos(u) ** 2 + y, (u**2 - 1) / (u - 1)],
            [sp.sin(u) * sp.cos(w) + sp.sin(w) * sp.cos(u), y * (u + w) - y * u],
        ]
    )
    with parallel_simplify(2, preload=("json",)):
        assert derive_model_module._POOL  # the entries go to the processes
        got = simplified_matrix(m)
    assert not derive_model_module._POOL  # and they are gone on leaving
    assert got == m.applyfunc(sp.simplify)
    assert got[0, 0] == y + 1 and got[0, 1] == u + 1 and got[1, 1] == w * y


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
