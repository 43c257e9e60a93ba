"""The generated files ship in a non-editable install and load from there."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wmr_sym

ROOT = Path(__file__).resolve().parent.parent
#: Not part of the source tree: the venv, VCS data, build and cache by-products.
IGNORE = shutil.ignore_patterns(
    ".venv",
    ".git",
    "*.egg-info",
    "__pycache__",
    "build",
    "dist",
    ".pytest_cache",
    ".ruff_cache",
    "out",
    "jit_tmp*",
    "tmp_casadi_compiler_*",
)
P_TABLE_I = [2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]


def _pip_install(src: Path, target: Path) -> subprocess.CompletedProcess:
    base = [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target), str(src)]
    run = subprocess.run(
        [*base[:4], "--no-build-isolation", *base[4:]], capture_output=True, text=True, timeout=600
    )
    if run.returncode != 0:  # setuptools/wheel missing from the venv: let pip build in isolation
        shutil.rmtree(target, ignore_errors=True)
        run = subprocess.run(base, capture_output=True, text=True, timeout=600)
    return run


def run_installed(code: str, target, cwd) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter that sees only the installed wheel (``target``)."""
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
def test_generated_files_ship_in_a_plain_install(tmp_path):
    # Build from a copy of the checkout: pip builds in-tree, and the checkout is shared.
    src, target = tmp_path / "src", tmp_path / "target"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    run = _pip_install(src, target)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]

    code = (
        "import json, sys, wmr_sym\n"
        "from wmr_sym.model.loader import generated_dir\n"
        "f = wmr_sym.load('forward_dynamics')\n"
        "print(f)\n"
        f"vdot = f([0.0, 0.0, 0.3], [1.0, 0.2], [0.1, -0.05], {P_TABLE_I})\n"
        "print(json.dumps({'file': wmr_sym.__file__, 'dir': str(generated_dir()),"
        " 'vdot': [float(v) for v in vdot.full().ravel()],"
        " 'names': wmr_sym.names(), 'sympy': 'sympy' in sys.modules}))\n"
    )
    out = run_installed(code, target, tmp_path)
    assert out.returncode == 0, out.stderr
    first, info = out.stdout.splitlines()[0], json.loads(out.stdout.splitlines()[-1])
    assert first.startswith("forward_dynamics:(q[3],V[2],tau[2],p[7])->(Vdot[2])")
    assert Path(info["file"]).resolve().is_relative_to(target.resolve())
    gen = Path(info["dir"]).resolve()
    assert gen.is_relative_to(target.resolve())
    assert not info["sympy"]
    # the installed functions are the checked-in ones
    assert info["names"] == wmr_sym.names()
    here = wmr_sym.load("forward_dynamics")([0.0, 0.0, 0.3], [1.0, 0.2], [0.1, -0.05], P_TABLE_I)
    np.testing.assert_allclose(info["vdot"], np.array(here).ravel(), rtol=1e-15)
    # every generated file is in the install, byte for byte
    shipped = {
        str(p.relative_to(gen))
        for p in gen.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    source = {
        str(p.relative_to(ROOT / "generated"))
        for p in (ROOT / "generated").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert source <= shipped
    for rel in source:
        assert (gen / rel).read_bytes() == (ROOT / "generated" / rel).read_bytes(), rel

    # every runtime module and data file of every layer ships (the packages list and the
    # package-data globs of pyproject.toml), and the scenarios and studies load from there
    runtime = {
        str(p.relative_to(ROOT / "wmr_sym"))
        for p in (ROOT / "wmr_sym").rglob("*")
        if p.is_file() and p.suffix in (".py", ".toml", ".csv") and "__pycache__" not in p.parts
    }
    installed = {str(p.relative_to(target / "wmr_sym")) for p in (target / "wmr_sym").rglob("*")}
    assert runtime - installed == set()
    code = (
        "from wmr_sym.loop.scenario import builtin_names, load_scenario\n"
        "from wmr_sym.studies.spec import STUDY_NAMES, load_study\n"
        "from wmr_sym.app.cli import build_parser\n"
        "print([load_scenario(n).name for n in builtin_names()], "
        "[load_study(n).name for n in STUDY_NAMES])\n"
    )
    out = run_installed(code, target, tmp_path)
    assert out.returncode == 0, out.stderr
    assert "csv_path" in out.stdout and "mismatch" in out.stdout, out.stdout


@pytest.mark.slow
def test_wheel_ships_derive_inside_wmr_sym_and_regenerates_in_place(tmp_path):
    """No top-level `derive` is installed; derive ships as wmr_sym._derive with its robot
    files, `wmr-sym derive --check` and `python -m wmr_sym._derive --check` find the
    installed generated/ current, and
    the refusal of an edited file names that command (the one that works installed)."""
    src, target = tmp_path / "src", tmp_path / "target"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    run = _pip_install(src, target)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert not (target / "derive").exists()
    assert (target / "wmr_sym" / "_derive" / "robots" / "fareh.toml").is_file()
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "XDG_CACHE_HOME": str(tmp_path)}

    def py(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    out = py(
        "-c",
        "import importlib.util as u, wmr_sym; print(u.find_spec('derive'), "
        "wmr_sym.robots(), wmr_sym.load('forward_dynamics', robot='fareh_loaded'))",
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("None ['fareh', 'fareh_loaded'] forward_dynamics:")
    # the notebooks' first cell: `derive` importable from the install, as wmr_sym._derive
    nb = py(
        "-c",
        "from wmr_sym.app.tools import derive_package; derive_package(); "
        "import derive.model.control, derive.checker.checker; print(derive.__name__)",
    )
    assert nb.returncode == 0 and nb.stdout.strip() == "wmr_sym._derive", nb.stderr
    # `wmr-sym derive --check` from the install (an empty derive cache: a cold derivation),
    # then the package's own entry point, which reads what the first filled
    for cmd in (
        ("-m", "wmr_sym.app.cli", "derive", "--check"),
        ("-m", "wmr_sym._derive", "--check"),
    ):
        check = py(*cmd)
        assert check.returncode == 0, check.stderr
        assert str(target / "wmr_sym" / "generated") in check.stdout
    assert list((tmp_path / "wmr-sym" / "derive").glob("robot-*.json"))
    edited = target / "wmr_sym" / "generated" / "kinematics.casadi"
    edited.write_text(edited.read_text().replace("instructions", "instruction", 1))
    refused = py("-c", "import wmr_sym; wmr_sym.load('kinematics')")
    assert refused.returncode != 0
    assert "regenerate with: wmr-sym derive" in refused.stderr.splitlines()[-1]


@pytest.mark.slow
def test_installed_derive_writes_the_checkout_it_runs_in(tmp_path):
    """After a non-editable install, `wmr-sym derive` run in a checkout (or a folder of it)
    writes that checkout's generated/, never the installed package's; outside a checkout it
    writes nothing and asks for --out in one line (exit 2)."""
    src, target = tmp_path / "src", tmp_path / "target"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    run = _pip_install(src, target)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    installed = target / "wmr_sym" / "generated"
    before = {p: p.read_bytes() for p in installed.rglob("*") if p.is_file()}
    entry = target / "bin" / "wmr-sym"
    command = [str(entry)] if entry.is_file() else [sys.executable, "-m", "wmr_sym.app.cli"]
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    env.update({k: os.environ[k] for k in ("HOME", "XDG_CACHE_HOME") if k in os.environ})

    def derive(*args: str, cwd: Path) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*command, "derive", "--quiet", *args],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )

    gone = src / "generated" / "kinematics.casadi"
    gone.unlink()
    wrote = derive(cwd=src / "tests")  # a folder inside the checkout
    assert wrote.returncode == 0, wrote.stderr
    assert gone.is_file()  # the checkout's generated/ was rewritten
    check = subprocess.run(
        [*command, "derive", "--check"], cwd=src, env=env, capture_output=True, text=True
    )
    assert check.returncode == 0 and str(src / "generated") in check.stdout, check.stderr
    # outside a checkout: nothing derived, nothing written, one line naming --out
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    refused = derive(cwd=outside)
    assert refused.returncode == 2
    assert len(refused.stderr.splitlines()) == 1 and "--out" in refused.stderr, refused.stderr
    assert "not in a wmr-sym checkout" in refused.stderr
    assert list(outside.iterdir()) == []
    after = {p: p.read_bytes() for p in installed.rglob("*") if p.is_file()}
    assert after == before  # the install was never written
