"""Issue 21, "nothing breaks in the first hour": each fault a new user met, fed again.

Self-healing compiled-library cache, numbers of any numeric type, one error family,
safe outputs, guarded work, meaningful tolerances, one rule for out-of-bound starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from wmr_sym.integrate.compiled import compiler

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")

# --------------------------------------------------------------------------------------
# 1. the compiled-library cache heals itself
# --------------------------------------------------------------------------------------
_PROBE = """
import warnings
warnings.simplefilter("always")
import wmr_sym
from wmr_sym.run.sweep import parse_spec, run_sweep
res = wmr_sym.simulate("paper", backend="compiled", t_final=1.0)
print("simulate", *res.final_error())
spec = parse_spec({"base": "paper", "runs": 3, "seed": 1, "overrides": {"t_final": 0.5},
                   "initial": {"x0": {"dist": "normal", "mean": 0, "std": 0.05}}})
print("sweep", run_sweep(spec, None, progress=False).num_rows)
"""


def _probe(cache: Path) -> tuple[list[str], str]:
    env = {**os.environ, "WMR_SYM_CACHE": str(cache)}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]  # the old code died of SIGBUS in dlopen
    return out.stdout.splitlines(), out.stderr


@needs_cc
def test_a_corrupt_cache_entry_is_rebuilt_with_one_warning(tmp_path):
    """One library truncated to a third, the other emptied: simulate and a sweep both run,
    with one warning per entry naming it and the real cause."""
    cache = tmp_path / "cache"
    clean, err = _probe(cache)
    assert "corrupt" not in err
    libs = sorted(cache.glob("*.so"))
    assert len(libs) == 2, libs  # the simulate loop's library and the batch's
    for lib, size in zip(libs, (libs[0].stat().st_size // 3, 0), strict=True):
        with open(lib, "r+b") as fh:
            fh.truncate(size)
    healed, err = _probe(cache)
    assert healed == clean  # the same answers, from rebuilt libraries
    warned = [line for line in err.splitlines() if "CorruptCacheWarning" in line]
    assert len(warned) == 2, err  # one per damaged entry, naming it and the real cause
    assert all("corrupt cache entry" in w and "sha256 does not match" in w for w in warned)
    assert {w.split("corrupt cache entry ")[1].split(":")[0] for w in warned} == set(map(str, libs))
    assert "-fopenmp failed" not in err  # the old false diagnosis
    again, err = _probe(cache)
    assert again == clean and "corrupt" not in err  # healed for good
