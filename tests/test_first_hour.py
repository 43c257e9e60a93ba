"""Issue 21, "nothing breaks in the first hour": each fault a new user met, fed again.

Self-healing compiled-library cache, numbers of any numeric type, one error family,
safe outputs, guarded work, meaningful tolerances, one rule for out-of-bound starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wmr_sym
from wmr_sym.integrate.compiled import compiler
from wmr_sym.run.sweep import parse_spec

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


# --------------------------------------------------------------------------------------
# 2. numbers are numbers: numpy scalars accepted, bool refused, everywhere a number is read
# --------------------------------------------------------------------------------------
NUMPY_FOUR = [np.int64(4), np.int32(4), np.float32(4), np.float64(4)]


@pytest.mark.parametrize("four", NUMPY_FOUR, ids=lambda v: type(v).__name__)
def test_numpy_scalars_are_numbers_in_simulate(four):
    """The ordinary ``for k in np.arange(...)`` gain loop: the old code said 'must be a number'."""
    res = wmr_sym.simulate("paper", k_x=four, t_final=four / 8, dt=np.float64(0.05))
    assert res.settings["gains"]["k_x"] == 4 and type(res.settings["gains"]["k_x"]) in (int, float)
    assert res.t[-1] == pytest.approx(0.5)
    json.dumps(res.summary(1e-3))  # settings stay plain data


def test_numpy_scalars_are_numbers_in_sweep_specs():
    spec = parse_spec(
        {
            "base": "paper",
            "runs": np.int64(2),
            "seed": np.int64(3),
            "tol": np.float32(1e-3),
            "gains": {"k_x": {"values": [np.int64(4), np.float64(8)]}},
            "initial": {"x0": {"dist": "normal", "mean": np.float32(0), "std": np.float64(0.1)}},
            "mismatch": {"d": {"linspace": [0, np.float64(0.02), np.int64(3)]}},
        }
    )
    assert (spec.runs, spec.seed, spec.n_runs) == (2, 3, 12)
    assert type(spec.runs) is int and type(spec.tol) is float
    json.dumps(spec.canonical())


@pytest.mark.parametrize(
    "call",
    [
        lambda: wmr_sym.simulate("paper", k_x=True),
        lambda: wmr_sym.simulate("paper", t_final=np.bool_(True)),
        lambda: wmr_sym.simulate("paper", accuracy=True, backend="compiled"),
        lambda: parse_spec({"base": "paper", "runs": True}),
        lambda: parse_spec({"base": "paper", "runs": 2, "gains": {"k_x": False}}),
    ],
)
def test_booleans_are_not_numbers(call):
    with pytest.raises(wmr_sym.Error, match="must be"):
        call()
