"""The README's commands work when pasted: every fenced ``bash``, ``console`` and ``python``
block of README.md and of the site's pages, docs/**/*.md (docs/incoming/ included), run in
order in one scratch copy of the checkout.

Each block is one test (its id: ``README.md:LINE``, the line of its opening fence), run in
the order of the files, so a block sees the files the blocks before it wrote (``my/``,
``myrobot.toml``, ...). A ``bash`` block runs in ``bash -e -o pipefail`` (its first failing
command fails it, the README line of that command named); a ``python`` block in a fresh
interpreter (so each snippet must be complete, its imports included); a ``console`` block
runs its ``$ `` lines (a line ending in ``\\`` continues on the next), the other lines
being the output a reader sees. ``wmr-sym`` is this
interpreter's entry point, ``python``/``python3`` this interpreter; the caches are the
user's (``$XDG_CACHE_HOME``, ``$WMR_SYM_CACHE``), as in a pasting user's shell.

An HTML comment on the line before a block's fence annotates it (the README shows nothing):

- ``<!-- readme-test: long -->``: takes minutes (a full study, ``verify --mutations``, the
  benchmark): marked ``readme_long``, run only when ``-m`` names it (``pytest -m
  readme_long tests/test_readme.py``), skipped with that reason otherwise;
- ``<!-- readme-test: skip REASON -->``: never run, skipped with the reason;
- ``<!-- readme-test: file NAME -->`` before a block of another language: its text is
  written to NAME in the copy, for the blocks after it (the C example, ``example.c``).

A block that installs (``python3 -m venv``, ``pip install``) is skipped, and says so: the
suite runs inside an install already.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the site's build output and a docs venv are no pages
NOT_PAGES = ("_build", ".venv")
DOCS = (
    ROOT / "README.md",
    *sorted(
        p
        for p in (ROOT / "docs").rglob("*.md")
        if not set(p.relative_to(ROOT / "docs").parts) & set(NOT_PAGES)
    ),
)
RUN = ("bash", "console", "python")
ANNOTATION = re.compile(r"^<!--\s*readme-test:\s*(.*?)\s*-->\s*$")
FENCE = re.compile(r"^```(\S*)\s*$")
INSTALLS = re.compile(r"python3? -m venv|pip install")
#: Not copied: what a clone does not have (the venv, VCS data, build and cache by-products).
IGNORE = shutil.ignore_patterns(
    ".venv", ".git", "*.egg-info", "__pycache__", "build", "dist", ".pytest_cache",
    ".ruff_cache", "out", "*.so",
)  # fmt: skip


@dataclass(frozen=True)
class Block:
    """One fenced block: its file, the line of its opening fence, language, text, note."""

    doc: Path
    line: int
    lang: str
    text: str
    note: str  # the readme-test annotation, "" if none
    note_line: int = 0  # its line, 0 if none

    @property
    def where(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"


def fenced_blocks(path: Path) -> list[Block]:
    """Every fenced block of a Markdown file, with the annotation on the line before it."""
    lines = path.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        start = i
        i += 1
        while i < len(lines) and lines[i].rstrip() != "```":
            i += 1
        if i == len(lines):
            raise AssertionError(f"{path.name}:{start + 1}: fence never closed")
        at = next((k for k in range(start - 1, -1, -1) if lines[k].strip()), None)
        note = None if at is None else ANNOTATION.match(lines[at].strip())
        text = "\n".join(lines[start + 1 : i]) + "\n"
        kind = note.group(1) if note else ""
        out.append(Block(path, start + 1, m.group(1), text, kind, at + 1 if note else 0))
        i += 1
    return out


def console_commands(text: str) -> str:
    """The commands of a ``console`` block: its ``$ `` lines and their ``\\`` continuations
    (the rest is output), one per line, as a bash script."""
    out, more = [], False
    for ln in text.splitlines():
        if more:
            out.append(ln)
        elif ln.startswith("$ "):
            out.append(ln[2:])
        else:
            continue
        more = ln.rstrip().endswith("\\")
    return "\n".join(out) + "\n"


def all_blocks() -> list[Block]:
    return [b for doc in DOCS for b in fenced_blocks(doc)]


def _note_kind(note: str) -> str:
    return note.split(None, 1)[0] if note else ""


def _selected_blocks() -> list:
    params = []
    for b in all_blocks():
        kind = _note_kind(b.note)
        if b.lang not in RUN and kind != "file":
            continue
        marks = [pytest.mark.readme_long] if kind == "long" else []
        params.append(pytest.param(b, marks=marks, id=f"{b.where}-{b.lang}"))
    return params


def test_annotations_are_known_and_precede_a_block():
    """A misspelt annotation or one before no block would leave a block running (or not)
    other than the README says: each is one of the three forms, on the line before a fence."""
    annotated = {(b.doc, b.note_line) for b in all_blocks() if b.note}
    seen = 0
    for doc in DOCS:
        for n, ln in enumerate(doc.read_text().splitlines(), 1):
            m = ANNOTATION.match(ln.strip())
            if not (ln.lstrip().startswith("<!--") and "readme-test" in ln):
                continue  # prose may name the annotation in `code`
            assert m, f"{doc.name}:{n}: malformed readme-test comment: {ln}"
            kind, _, arg = m.group(1).partition(" ")
            assert kind in ("long", "skip", "file"), f"{doc.name}:{n}: unknown {kind!r}"
            assert kind == "long" or arg.strip(), f"{doc.name}:{n}: {kind} needs an argument"
            assert (doc, n) in annotated, f"{doc.name}:{n}: no fenced block follows it"
            seen += 1
    blocks = all_blocks()
    assert seen == sum(1 for b in blocks if b.note)
    for b in blocks:
        if _note_kind(b.note) == "file":
            assert b.lang not in RUN, f"{b.where}: a {b.lang} block runs; it is no file"


def test_the_blocks_are_found():
    """The extraction sees the README's blocks (an extraction that found none would pass)."""
    blocks = fenced_blocks(ROOT / "README.md")
    runs = [b for b in blocks if b.lang in RUN]
    assert {b.lang for b in runs} == {"bash", "python"}
    urdf = next(b for b in runs if "robot import tests/data/urdf/burger.urdf" in b.text)
    assert urdf.lang == "bash" and not urdf.note
    assert any(_note_kind(b.note) == "long" and "study roa" in b.text for b in blocks)
    # the C example moved to the site's C tutorial; the extraction sees the pages too
    pages = all_blocks()
    assert [b.text.splitlines()[0] for b in pages if b.lang == "c"] == ["#include <stdio.h>"]
    c_page = next(b.doc for b in pages if b.lang == "c")
    assert c_page.relative_to(ROOT).parts[0] == "docs"


def test_the_pages_are_found():
    """docs/**/*.md, the tutorials and docs/incoming/ included, in the order of their paths
    after the README; the build output is no page."""
    rel = [str(d.relative_to(ROOT)) for d in DOCS]
    assert rel[0] == "README.md" and rel[1:] == sorted(rel[1:])
    assert "docs/tutorials/02-claims.md" in rel and "docs/incoming/about.md" in rel
    assert not any("_build" in r for r in rel)
    by_page = {b.doc for b in all_blocks() if b.lang in RUN}
    assert ROOT / "docs/tutorials/04-urdf.md" in by_page


def test_console_blocks_run_their_prompts_only():
    text = "$ wmr-sym verify --json \\\n    --quiet\nholds\n$ echo done\ndone\n"
    assert console_commands(text) == "wmr-sym verify --json \\\n    --quiet\necho done\n"
    assert console_commands("output only\n") == "\n"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A copy of the checkout (what a clone has, plus files not yet committed) and the
    environment of a shell whose wmr-sym, python and python3 are this interpreter's."""
    base = tmp_path_factory.mktemp("readme")
    work, bin_dir = base / "checkout", base / "bin"
    listed = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        text=True,
    )
    if listed.returncode == 0 and listed.stdout:
        for rel in filter(None, listed.stdout.split("\0")):
            src = ROOT / rel
            if src.is_file():
                (work / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, work / rel)
    else:  # not a git checkout (an unpacked archive): copy the tree
        shutil.copytree(ROOT, work, ignore=IGNORE)
    bin_dir.mkdir()
    entry = Path(sys.executable).parent / "wmr-sym"
    commands = {
        "python": f'exec "{sys.executable}" "$@"',
        "python3": f'exec "{sys.executable}" "$@"',
        "wmr-sym": f'exec "{entry}" "$@"'
        if entry.is_file()
        else f'exec "{sys.executable}" -m wmr_sym.app.cli "$@"',
    }
    xacro = Path(sys.executable).parent / "xacro"  # the test extra's: "From a ROS ..."
    if xacro.is_file():
        commands["xacro"] = f'exec "{xacro}" "$@"'
    lint = Path(sys.executable).parent / "lint-imports"  # the test extra's: the architecture page
    if lint.is_file():
        commands["lint-imports"] = f'exec "{lint}" "$@"'
    for name, line in commands.items():
        script = bin_dir / name
        script.write_text(f"#!/bin/sh\n{line}\n")
        script.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTHONPATH", None)
    return work, env


@pytest.fixture(scope="module")
def ran() -> dict[str, subprocess.CompletedProcess]:
    """Each block's finished run, by ``Block.where``, for the tests after the blocks."""
    return {}


def _failing_line(block: Block, stderr: str) -> int | None:
    """The README line of the command that failed: bash's trace (PS4) or Python's traceback."""
    marks = re.findall(r"^\+BLOCK:(\d+): ", stderr, re.M) if block.lang == "bash" else []
    if not marks:
        marks = re.findall(r'File "<string>", line (\d+)', stderr)
    return block.line + int(marks[-1]) if marks else None


def _tail(text: str, n: int = 25) -> str:
    kept = [ln for ln in text.splitlines() if not ln.startswith("+BLOCK:")]
    return "\n".join(kept[-n:])


@pytest.mark.slow
@pytest.mark.parametrize("block", _selected_blocks())
def test_block_runs_when_pasted(block: Block, workspace, ran, request):
    work, env = workspace
    kind, _, arg = block.note.partition(" ")
    if kind == "file":
        (work / arg.strip()).write_text(block.text)
        assert (work / arg.strip()).read_text() == block.text
        return
    if kind == "skip":
        pytest.skip(f"{block.where}: {arg.strip()}")
    if kind == "long" and "readme_long" not in (request.config.option.markexpr or ""):
        pytest.skip(f"{block.where}: long (<!-- readme-test: long -->): run with -m readme_long")
    text = console_commands(block.text) if block.lang == "console" else block.text
    code = "\n".join(ln.split("#", 1)[0] for ln in text.splitlines())
    if INSTALLS.search(code):
        pytest.skip(
            f"{block.where}: installs (python3 -m venv / pip install): the suite runs in one"
        )
    if block.lang in ("bash", "console"):
        # the trace names each command's line in the block (PS4 is set on the block's first
        # line, so the lines keep their numbers; bash run as root ignores PS4 in the environment)
        trace = "PS4='+BLOCK:${LINENO}: '; set -x; "
        cmd, run_env = ["bash", "-e", "-o", "pipefail", "-c", trace + text], env
    else:
        cmd, run_env = [sys.executable, "-c", block.text], env
    timeout = 7200 if kind == "long" else 600
    run = subprocess.run(
        cmd, cwd=work, env=run_env, capture_output=True, text=True, timeout=timeout
    )
    if run.returncode != 0:
        line = _failing_line(block, run.stderr)
        at = f", {block.doc.name} line {line}" if line is not None else ""
        pytest.fail(
            f"{block.where}: the {block.lang} block exited {run.returncode}{at}\n"
            f"--- stdout\n{_tail(run.stdout)}\n--- stderr\n{_tail(run.stderr)}",
            pytrace=False,
        )
    ran[block.where] = run


#: The paper tutorial's block: Section V, run once by the suite (the block above).
PAPER = "wmr-sym paper --out out/paper"


@pytest.mark.slow
def test_paper_writes_figures_and_summary(workspace, ran, tmp_path):
    """``wmr-sym paper --out DIR``: Figs. 3-9 twice (Kanayama's law and (14) as printed),
    the other figures, summary.json and what it prints. Read from the paper tutorial's
    block's run (test_block_runs_when_pasted, same module, before this test), else (that
    block not selected) run here."""
    work, env = workspace
    block = next(b for b in all_blocks() if b.lang == "bash" and b.text.startswith(PAPER + " "))
    assert block.doc == ROOT / "docs" / "tutorials" / "01-paper.md"
    proc, out = ran.get(block.where), work / "out" / "paper"
    if proc is None:
        out = tmp_path / "paper"
        cmd = ["bash", "-c", f"wmr-sym paper --out {out}"]
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    for n in (3, 4, 5, 6, 7, 8, 9):
        assert list(out.glob(f"fig{n}_*.png")), n
    for name in ("velocities", "torques", "lyapunov", "variants_errors", "variants_xy"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    for n in (3, 4, 5, 6, 7, 8, 9):  # the same figures with (14) as printed
        assert list((out / "printed_law").glob(f"fig{n}_*.png")), n
    doc = json.loads((out / "summary.json").read_text())
    assert doc["figures_of"]["law"].startswith("Kanayama's law, k_φ = 12")
    assert doc["printed_law_figures_of"]["variant"] == "printed"
    assert "Figs. 3-9" in proc.stdout and "(14) as printed" in proc.stdout
    runs = {(r["variant"], r["point"]): r for r in doc["runs"]}
    assert set(runs) == {
        (v, p) for v in ("printed", "kanayama", "composite", "nmpc") for p in ("com", "axle")
    }
    assert (out / "variants_error_norm.png").stat().st_size > 10_000
    assert "nmpc/axle: nmpc: 1000 solves, 0 failed" in proc.stdout
    assert runs[("kanayama", "axle")]["converged"] and runs[("composite", "axle")]["converged"]
    assert not runs[("kanayama", "com")]["converged"]
    assert "kanayama" in proc.stdout and "converges" in proc.stdout
