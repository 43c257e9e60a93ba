"""The derive cache: keyed by content, atomic, self-healing; derive's --out checked first."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from derive.pipeline import cache

ROOT = Path(__file__).resolve().parent.parent
MINE = """
[[claim]]
id = "mine.13"
kind = "equals"
object = "edot"
printed = ["omega*e_y - v + v_r*cos(e_phi)", "-omega*e_x + v_r*sin(e_phi) + d*omega", "omega_r - omega"]
"""


@pytest.fixture
def xdg(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "wmr-sym" / "derive"


def test_cached_computes_once_and_reads_back(xdg):
    calls = []

    def compute():
        calls.append(1)
        return {"a": [1, 2.5, "x"], "b": None}

    name = cache.key("test", "one")
    assert cache.cached(name, compute) == {"a": [1, 2.5, "x"], "b": None}
    assert cache.cached(name, compute) == {"a": [1, 2.5, "x"], "b": None}
    assert len(calls) == 1
    assert not list(xdg.glob(".*.tmp")), "a temporary file was left behind"
    assert cache.cached(name, compute, enabled=False) and len(calls) == 2


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(p.read_bytes()[:20]),  # truncated
        lambda p: p.write_text(p.read_text().replace("[1, 2]", "[1, 3]")),  # edited payload
        lambda p: p.write_bytes(b""),  # empty
    ],
    ids=["truncated", "edited", "empty"],
)
def test_corrupt_entry_is_rebuilt_with_one_warning(xdg, capsys, damage):
    name = cache.key("test", "corrupt")
    cache.cached(name, lambda: [1, 2])
    damage(xdg / f"{name}.json")
    assert cache.cached(name, lambda: [7]) == [7]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupt" in err[0] and name in err[0]
    assert cache.cached(name, lambda: [8]) == [7]  # the rebuilt entry is read back


def test_unwritable_cache_still_computes(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert cache.cached(cache.key("test", "ro"), lambda: {"x": 1}) == {"x": 1}


def test_key_depends_on_request_and_sources(tmp_path, monkeypatch):
    assert cache.key("verify", "a") != cache.key("verify", "b")
    assert cache.key("verify", "a") != cache.key("robot", "a")
    package = tmp_path / "pkg"
    shutil.copytree(ROOT / "derive", package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setattr(cache, "PACKAGE", package)
    cache.source_digest.cache_clear()
    try:
        before = cache.source_digest()
        robots = package / "robots" / "fareh.toml"
        robots.write_text(robots.read_text().replace("mass = 2.3", "mass = 2.4"))
        cache.source_digest.cache_clear()
        assert cache.source_digest() != before, "editing a robot file must invalidate entries"
    finally:
        cache.source_digest.cache_clear()


def test_warm_report_is_the_cold_report_without_deriving(xdg, tmp_path, monkeypatch, model):
    from derive.pipeline import verify

    mine = tmp_path / "mine.toml"
    mine.write_text(MINE)
    cold = verify.report_rows([mine])
    assert [r["status"] for r in cold] == ["holds"]

    def no_derivation(*args, **kwargs):
        raise AssertionError("a warm report must not derive")

    monkeypatch.setattr(verify, "report", no_derivation)
    assert json.dumps(verify.report_rows([mine])) == json.dumps(cold)
    mine.write_text(MINE.replace("+ d*omega", "- d*omega"))  # an edit is a miss
    with pytest.raises(AssertionError, match="must not derive"):
        verify.report_rows([mine])


@pytest.mark.parametrize("where", ["file", "missing_parent"])
def test_derive_out_is_checked_before_deriving(python, tmp_path, where):
    out = tmp_path / "taken" if where == "file" else tmp_path / "no" / "such" / "dir"
    if where == "file":
        out.write_text("a file a user keeps")
    t0 = time.perf_counter()
    res = python("-m", "derive", "--robot", "fareh_loaded", "--out", str(out), "--no-cache")
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and str(out) in res.stderr
    assert time.perf_counter() - t0 < 10, "the check must come before the derivation"
    assert not (tmp_path / "no").exists()
    if where == "file":
        assert out.read_text() == "a file a user keeps"


def test_verify_progress_bar_counts_the_claims(tmp_path, capsys, model):
    from derive.pipeline import verify

    mine = tmp_path / "mine.toml"
    mine.write_text(MINE + MINE.replace("mine.13", "mine.13b"))
    rows = verify.report_rows([mine], use_cache=False, progress=True)
    err = capsys.readouterr().err
    assert [r["status"] for r in rows] == ["holds", "holds"]
    assert "verify" in err and "/2 [" in err and "mine.13b" in err  # a step per claim, stderr
    quiet = verify.report_rows([mine], use_cache=False)
    assert capsys.readouterr().err == "" and quiet == rows
