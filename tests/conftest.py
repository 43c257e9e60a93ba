"""Shared fixtures: the derived model, seeded samplers, a scratch copy of generated/."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"

#: Table I of the paper, in the order of p = [m_c, m_w, L, r, d, I_c, I_m].
TABLE_I = np.array([2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021])


#: The longest test files (CI, quiet machine: the --small studies, the mutation runs, the
#: pasted docs blocks), queued first for the workers: with ``--dist loadfile`` a file runs
#: on one worker, and a long file started last would leave the other worker idle until it
#: ends (longest first, then the rest in their order fills both workers). pyproject's
#: addopts pass --no-loadscope-reorder, so xdist keeps this order instead of sorting the
#: files by their number of tests (which queued the 6-test roa file among the last).
LONGEST_FIRST = (
    "test_study.py",
    "test_study_roa.py",
    "test_mutation.py",
    "test_readme.py",
    "test_reproducible.py",
    "test_wheels.py",
    "test_cli.py",
)


def pytest_collection_modifyitems(config, items):
    """Queue the files of LONGEST_FIRST first, each file's tests in their own order."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable


@pytest.fixture(scope="session")
def model():
    """The SymPy model, derived once for the whole session."""
    from derive.model.model import derive_model

    return derive_model()


class Sampler:
    """Seeded random states, inputs and physical parameters."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def q(self) -> np.ndarray:
        return np.array([*self.rng.uniform(-5, 5, 2), self.rng.uniform(-2 * np.pi, 2 * np.pi)])

    def V(self) -> np.ndarray:
        return self.rng.uniform(-2, 2, 2)

    def qdot(self) -> np.ndarray:
        return self.rng.uniform(-2, 2, 3)

    def tau(self) -> np.ndarray:
        return self.rng.uniform(-1, 1, 2)

    def p(self) -> np.ndarray:
        """Half the draws scale Table I entry-wise, half are O(1) values."""
        if self.rng.random() < 0.5:
            return TABLE_I * self.rng.uniform(0.3, 3.0, 7)
        return self.rng.uniform(0.1, 3.0, 7)


@pytest.fixture
def sampler(request) -> Sampler:
    """A sampler seeded from the test's name, so every test sees its own fixed points."""
    return Sampler(zlib.crc32(request.node.nodeid.encode()))


@pytest.fixture(scope="session")
def bicycle(tmp_path_factory) -> str:
    """The car-like (1,1) bicycle, derived once per session (python -m derive --robot
    bicycle --out DIR): tests/test_car.py and tests/test_car_study.py."""
    out = tmp_path_factory.mktemp("car") / "bicycle"
    cmd = [sys.executable, "-m", "derive", "--robot", "bicycle", "--out", str(out)]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True)
    return str(out)


@pytest.fixture(scope="session")
def small_runs(tmp_path_factory):
    """``small_runs(name)``: the folder of study ``name`` run once per session with --small
    through the CLI. Each study is read by one test file only (roa: tests/test_study_roa.py;
    torque, mismatch: tests/test_study.py), so under ``--dist loadfile`` each runs once."""
    from wmr_sym.app.cli import main

    done: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in done:
            d = tmp_path_factory.mktemp(f"study_{name}")
            assert main(["study", name, "--small", "--quiet", "--out", str(d)]) == 0
            done[name] = d
        return done[name]

    return get


@pytest.fixture
def generated_copy(tmp_path: Path) -> Path:
    """A scratch copy of generated/ (without caches)."""
    dst = tmp_path / "generated"
    shutil.copytree(GENERATED, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


@pytest.fixture
def fresh_load_caches():
    """Clear wmr_sym's caches before and after a test that points the loader elsewhere."""
    from wmr_sym.model import loader as _load

    _load.load.cache_clear()
    _load.manifest.cache_clear()
    yield _load
    _load.load.cache_clear()
    _load.manifest.cache_clear()


def run_python(*args: str, cwd: Path = ROOT, env: dict | None = None, timeout: float = 300):
    """Run the venv's interpreter in a subprocess; returns the CompletedProcess."""
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, *args],
        cwd=cwd,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def python():
    return run_python


def rk4_step(f, t: float, x: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of x' = f(t, x), for the tests' own integrations."""
    k1 = f(t, x)
    k2 = f(t + dt / 2, x + dt / 2 * k1)
    k3 = f(t + dt / 2, x + dt / 2 * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
