"""The equilibrium near e = 0 at numbers (derive.checker.origin.numeric_equilibrium): Newton's
method from 0 at the working precision first, SciPy's hybrid method from 0 where Newton
misses; a derivation whose equilibria Newton finds never imports scipy.optimize."""

import subprocess
import sys

import numpy as np
import sympy as sp

from derive.checker.origin import numeric_equilibrium
from derive.proof import precise

x, y = sp.symbols("e_x e_y")


def test_newton_finds_a_root_off_zero_to_its_last_digit():
    f = sp.Matrix([x**2 + y - 1, y**2 - x - 1])  # roots (-0.618.., 0.618..) and others
    got = numeric_equilibrium(f, sp.Matrix([x, y]), {})
    golden = (np.sqrt(5) - 1) / 2
    assert got is not None
    np.testing.assert_allclose(got, [-golden, golden], rtol=0, atol=1e-15)
    assert np.abs([float(r) for r in f.subs({x: got[0], y: got[1]})]).max() < 1e-9


def test_parameters_are_substituted_before_the_search():
    a = sp.Symbol("a")
    got = numeric_equilibrium(sp.Matrix([sp.sin(x) - a]), sp.Matrix([x]), {a: 0.5})
    assert got is not None and abs(got[0] - np.arcsin(0.5)) < 1e-14


def test_where_newton_diverges_the_hybrid_method_finds_the_root():
    f = sp.Matrix([sp.atan(x - 2)])  # Newton from 0 overshoots to -12 and diverges
    assert precise.root(f, [x], [0.0]) is None
    got = numeric_equilibrium(f, sp.Matrix([x]), {})
    assert got is not None and abs(got[0] - 2) < 1e-9


def test_no_equilibrium_near_zero_is_none():
    assert numeric_equilibrium(sp.Matrix([x**2 + 1]), sp.Matrix([x]), {}) is None


def test_the_papers_equilibria_need_no_scipy():
    """The paper's claims (one asks for the equilibrium at Section V's values, off e = 0):
    checked in a fresh process, scipy.optimize is never imported (0.2-0.3 s of CPU)."""
    code = (
        "import sys\n"
        "from derive import SEED\n"
        "from derive.model.model import derive_model\n"
        "from derive.model.control import derive_control\n"
        "from derive.checker.checker import check_files\n"
        "from derive.proof.claimfile import paper_claims\n"
        "claims = check_files(derive_model(), derive_control(), [paper_claims()], SEED)\n"
        "print(len(claims), 'scipy.optimize' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["58", "False"]
