"""generated/ is the same tree on every machine (issue 28).

A machine differs from this one in the BLAS/LAPACK kernel OpenBLAS picks for its CPU, in
its core count (OpenBLAS's threads) and in the SIMD level numpy dispatches to. One machine
can play all of them: OPENBLAS_CORETYPE forces a kernel, OPENBLAS_NUM_THREADS the threads,
NPY_DISABLE_CPU_FEATURES turns numpy's dispatched SIMD levels off. The derivation is run
afresh (no cache) under each, and every file must equal the committed generated/ byte for
byte. Before derive.proof.precise, the Haswell and SkylakeX kernels wrote different digits of
prop3.section_v's slowest mode (0.0952340286152297 and ...2953; the value to 15 digits is
0.0952340286152299).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from derive.proof.precise import DATA_DIGITS, WORKING_DIGITS, rounded

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"

#: OpenBLAS kernels and the CPU flags each needs to run here (a kernel the CPU lacks would
#: die of an illegal instruction, so it is skipped, and says so)
KERNELS = {
    "Prescott": {"pni"},  # SSE3, "pni" in /proc/cpuinfo
    "Haswell": {"avx2", "fma"},
    "Zen": {"avx2", "fma"},
    "SkylakeX": {"avx512f", "avx512bw", "avx512vl", "avx512dq"},
}


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def _numpy_dispatched() -> list[str]:
    """numpy's SIMD levels above its baseline that this CPU has (those the environment
    variable may switch off)."""
    code = (
        "import numpy as np\n"
        "try:\n from numpy._core import _multiarray_umath as m\n"
        "except ImportError:\n from numpy.core import _multiarray_umath as m\n"
        "print(' '.join(f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return out.stdout.split() if out.returncode == 0 else []


def _machines() -> list:
    flags = _cpu_flags()
    cases = []
    for name, needs in KERNELS.items():
        skip = pytest.mark.skipif(
            not needs <= flags, reason=f"this CPU lacks {sorted(needs - flags)} for {name}"
        )
        cases.append(pytest.param({"OPENBLAS_CORETYPE": name}, id=name, marks=skip))
    cases.append(pytest.param({"OPENBLAS_NUM_THREADS": "1"}, id="1-thread"))
    simd = _numpy_dispatched()
    cases.append(
        pytest.param(
            {"NPY_DISABLE_CPU_FEATURES": " ".join(simd)},
            id="numpy-baseline-simd",
            marks=pytest.mark.skipif(not simd, reason="numpy dispatches nothing above baseline"),
        )
    )
    return cases


def _python(args: list[str], env: dict[str, str]) -> str:
    """Run this interpreter with ``args`` in the checkout under ``env``; its stdout (the
    test fails with its stderr's tail when it exits non-zero)."""
    run = subprocess.run(
        [sys.executable, *args], cwd=ROOT, env={**os.environ, **env}, capture_output=True,
        text=True, timeout=900,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-1000:] + run.stderr[-2000:]
    return run.stdout


def _tree(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and "__pycache__" not in p.parts and p.name != "__init__.py"
    }


@pytest.mark.slow
@pytest.mark.parametrize("machine", _machines())
def test_generated_is_the_same_tree_under_every_kernel(machine, tmp_path):
    """`python -m derive --no-cache --out DIR` under this 'machine' writes generated/."""
    out = tmp_path / "generated"
    _python(["-m", "derive", "--no-cache", "--quiet", "--out", str(out)], machine)
    want, got = _tree(GENERATED), _tree(out)
    assert sorted(got) == sorted(want)
    differ = [name for name in want if got[name] != want[name]]
    assert not differ, f"{machine}: these files differ from generated/: {differ}"


def test_rounded_keeps_the_digits_it_promises():
    """rounded() writes DATA_DIGITS significant digits of a WORKING_DIGITS value: the
    nearest double to that decimal, whatever the last bits of a float input were."""
    import mpmath as mp

    with mp.workdps(WORKING_DIGITS):
        x = mp.mpf(1) / 3
        assert rounded(x) == float("0." + "3" * DATA_DIGITS)
        # two doubles one ulp apart (as two LAPACK kernels give) round to one number
    a = 0.09523402861522967
    b = 0.09523402861522953
    assert a != b and rounded(a, 12) == rounded(b, 12)
    assert rounded(mp.mpf("-0.00600003600058321234")) == -0.00600003600058321


def test_precise_eigenvalues_and_root_match_closed_forms():
    """derive.proof.precise against answers known in closed form: the eigenvalues of a rotation
    generator scaled and shifted (-a ± b i), and the root of x^3 = 2 (its cube root)."""
    import mpmath as mp
    import sympy as sp

    from derive.proof import precise

    a, b = sp.Rational(3, 7), sp.sqrt(2)
    ev = precise.eigenvalues(sp.Matrix([[-a, b], [-b, -a]]))
    top = precise.slowest(ev)
    with mp.workdps(WORKING_DIGITS):
        assert abs(top - mp.mpc(-3 / mp.mpf(7), mp.sqrt(2))) < mp.mpf(10) ** -25
    x = sp.Symbol("x")
    r = precise.root(sp.Matrix([x**3 - 2]), [x], [1.3])
    with mp.workdps(WORKING_DIGITS):
        assert abs(r[0] - mp.cbrt(2)) < mp.mpf(10) ** -25
    assert precise.root(sp.Matrix([x**2 + 1]), [x], [0.5]) is None  # no real root
    # a root that is not isolated (singular Jacobian, where mpmath's LU raised TypeError in a
    # mutant of the paper's eq14): the guess's noise (two machines' last bits) rounds away
    y = sp.Symbol("y")
    line = sp.Matrix([x * y, x * y])  # every (0, y) is a root
    a, b = (precise.root(line, [x, y], [g, 0.5]) for g in (1e-13, -3e-14))
    assert a is not None and a == b and a[0] == 0
    (n,) = precise.kernel(sp.Matrix([[1, 1], [2, 2]]))
    assert n[0] == pytest.approx(2**-0.5) and n[1] == pytest.approx(-(2**-0.5))


@pytest.mark.slow
def test_notebook_outputs_are_the_same_on_the_most_different_machine():
    """The committed notebooks' outputs (numbers, tables, figures' PNG bytes) again under the
    oldest OpenBLAS kernel this CPU runs and numpy on its baseline SIMD only: what
    tests/test_notebooks.py compares byte for byte must not depend on the machine."""
    flags = _cpu_flags()
    env = {"NPY_DISABLE_CPU_FEATURES": " ".join(_numpy_dispatched())}
    kernel = next((k for k in KERNELS if KERNELS[k] <= flags), None)
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    _python([str(ROOT / "notebooks" / "execute.py"), "--check"], env)


_AT_60 = """
import json
from derive.proof import precise
precise.WORKING_DIGITS = 60
from derive.pipeline.pipeline import derive_all
d = derive_all(20240513, jobs=1)
print(json.dumps({c.id: c.data for c in d.claims if getattr(c, "data", None)}))
"""


@pytest.mark.slow
def test_written_data_digits_are_guaranteed_by_twice_the_precision(tmp_path):
    """Every `data` number of claims.json equals, to its DATA_DIGITS digits, the same
    computation at 60 digits instead of WORKING_DIGITS (run afresh: an empty derive cache)."""
    import json

    out = _python(["-c", _AT_60], {"XDG_CACHE_HOME": str(tmp_path)})
    at60 = json.loads(out.strip().splitlines()[-1])
    doc = json.loads((GENERATED / "claims.json").read_text())
    assert doc["data_digits"] == DATA_DIGITS
    written = {c["id"]: c["data"] for c in doc["claims"] if c.get("data")}
    assert written and written == at60
