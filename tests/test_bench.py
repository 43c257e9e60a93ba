"""wmr_sym.bench at a small size: every path's answer agrees with the reference (no timing asserts)."""

from __future__ import annotations

import json

import pytest

from wmr_sym.compiled import compiler

pytest.importorskip("scipy")
pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def small():
    from wmr_sym.bench import run_bench

    return run_bench(small=True)


def test_every_path_reaches_the_accuracy(small):
    assert small["accuracy_target"] == 1e-6
    for path, err in small["errors"].items():
        assert err <= 1e-6, path
    from wmr_sym.bench import TOLERANCES

    p = small["paths"]
    for key in ("A_rk45", "A_lsoda"):
        assert p[key]["rtol"] in TOLERANCES
    assert p["C"]["best"] in (p["C"]["cvodes"], p["C"]["rk4"])


def test_result_has_the_figures_and_is_json(small):
    for key in ("ratio_vm", "ratio_compiled", "batch_runs_per_s", "import_s", "derive_s"):
        assert key in small
    for key in ("ratio_vm", "ratio_compiled", "batch_runs_per_s", "import_s"):
        assert small[key] > 0
    assert small["derive_s"] is None  # not measured at the small size
    assert small["batch"]["diverged"] == 0
    json.dumps(small)
    from wmr_sym.bench import format_table

    text = format_table(small)
    assert "ratio_compiled" in text and "runs/s" in text


def test_runtime_never_imports_sympy(python):
    code = (
        "import sys, wmr_sym, wmr_sym.compiled, wmr_sym.batch, wmr_sym.sweep, wmr_sym.bench; "
        "assert 'sympy' not in sys.modules, 'sympy imported'"
    )
    out = python("-c", code)
    assert out.returncode == 0, out.stderr
