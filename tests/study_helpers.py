"""Helpers shared by tests/test_study.py and tests/test_study_roa.py (the built-in studies'
tests, in two files so that CI's two workers can run them side by side)."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from wmr_sym.run.outcome import OUTCOMES
from wmr_sym.studies.spec import read_table

needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="needs a C compiler"
)


def rows(md: str, heading: str) -> list[list[str]]:
    """The body cells of the first Markdown table after ``heading``."""
    lines = md.split(heading, 1)[1].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[start + 2 : end]]


def law(v: str) -> str:
    """The summary's name of law ``v``."""
    from wmr_sym.studies.figures import _law

    return _law(v)


def check_small_study(small_runs: Callable[[str], Path], name: str) -> None:
    """Study ``name`` --small wrote its table, figures (PNGs over 10 kB) and summary."""
    d = small_runs(name)
    table = d / f"{name}.parquet"
    assert table.is_file() and (d / "summary.md").is_file()
    pngs = list(d.glob("*.png"))
    assert pngs and all(p.stat().st_size > 10_000 for p in pngs)
    data = read_table(table)
    assert set(data["outcome"]) <= set(OUTCOMES) and len(data["outcome"]) > 0
    md = (d / "summary.md").read_text()
    assert re.search(r"Wall time: \d+\.\d s", md)
