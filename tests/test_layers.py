"""The architecture of both packages: import-linter's contracts, and what they cannot say.

The layers of ``wmr_sym`` (bottom to top: model, loop, integrate, run, studies, app) and of
``derive`` (algebra | process, model, proof, checker | export, pipeline), the facade above
them all, SymPy and derive reached through the runtime's one door (``wmr_sym.app.tools``),
the controllers independent of each other and reached through their registry, derive's
benchmark baseline importing nothing of it, and no import cycle between the children of a
package are import contracts in ``pyproject.toml`` (``[tool.importlinter]``), checked here
by running ``lint-imports``; each contract is shown to break on an import planted in a
copy of the tree.

This file keeps what import-linter cannot say: no module of wmr_sym takes another module's
underscore names (it sees modules, not names); no import cycle between modules (its
``acyclic_siblings`` contract sees the children of packages, and skips wmr_sym.loop's);
no module over :data:`MAX_LINES` lines without a reason; the pinned public API and
subcommands. Both read one graph: the imports :func:`imports` reads with ``ast`` are
grimp's (import-linter's graph), edge for edge. Imports inside functions count (they run);
imports under ``if TYPE_CHECKING:`` do not (they never run: ``exclude_type_checking_imports``
in the config). Nothing here imports or runs the code it reads.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("wmr_sym", "derive")
CONTROLLERS = "wmr_sym.loop.controllers"
#: no module is longer than this without a line below saying why
MAX_LINES = 1000
#: module file -> (its own limit, why it is one module)
LONGER = {
    "wmr_sym/studies/figures.py": (
        1600,
        "one function per figure of the studies, sharing one set of plotting helpers; "
        "split by study, each part would import the helpers of the others",
    ),
    "wmr_sym/app/cli.py": (
        1400,
        "the argparse parser of every subcommand and each one's thin handler: the CLI "
        "reference is read from this one parser",
    ),
    "derive/proof/stability.py": (
        1400,
        "Lyapunov, Hurwitz and Routh checks on one per-process memo of Jacobians and "
        "substituted forms (derive.proof.stability.jacobian_at): split, the memo is shared "
        "through a module of its own anyway",
    ),
    "derive/proof/compare.py": (
        1400,
        "every comparison of a printed form with a derived one shares the seeded sampling, "
        "the tolerance and the correction search",
    ),
    "derive/model/urdf.py": (
        1300,
        "the URDF importer end to end (read, find platform and wheels, lump rigid bodies, "
        "refuse with one line, report): numpy only, apart from the SymPy side on purpose",
    ),
}


def modules(root: Path, package: str) -> dict[str, Path]:
    """Dotted name -> file of every module under ``root/package``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _type_checking_lines(tree: ast.AST) -> set[int]:
    """Line numbers of the statements under ``if TYPE_CHECKING:``."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for stmt in node.body:
                lines.update(range(stmt.lineno, (stmt.end_lineno or stmt.lineno) + 1))
    return lines


def imports(name: str, path: Path, known: set[str]) -> list[tuple[str, tuple[str, ...], int]]:
    """(imported module, names taken from it, line) of every import of a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    skip = _type_checking_lines(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            found += [(a.name, (), node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[: len(up) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            taken = []
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in known:  # ``from pkg import module``: an import of that module
                    found.append((sub, (), node.lineno))
                else:
                    taken.append(a.name)
            if taken or base not in known:
                found.append((base, tuple(taken), node.lineno))
    return found


def ast_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules it imports, read with ``ast``: a module of either package by
    its full name, any other by its top-level package (as grimp names external ones)."""
    mods = {m: p for package in PACKAGES for m, p in modules(root, package).items()}
    known = set(mods)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for target, _, _ in imports(name, path, known):
            top = target.split(".")[0]
            if target in known:
                if target != name:
                    graph[name].add(target)
            elif top not in PACKAGES:
                graph[name].add(top)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def private_names(root: Path) -> list[str]:
    """Every import, in wmr_sym, of another module's underscore names, one line each."""
    mods = modules(root, "wmr_sym")
    known = set(mods)
    out = []
    for name, path in mods.items():
        for target, taken, line in imports(name, path, known):
            private = [t for t in taken if t.startswith("_") and not t.startswith("__")]
            if target in known and target != name and private:
                where = f"{path.relative_to(root)}:{line}"
                out.append(f"{where}: {name} takes private {', '.join(private)} from {target}")
    return out


# --------------------------------------------------------------------------------------
# The contracts (lint-imports)
# --------------------------------------------------------------------------------------
def contracts(root: Path = ROOT) -> dict[str, dict]:
    """id -> contract, as pyproject.toml's [tool.importlinter] writes them."""
    doc = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    return {c["id"]: c for c in doc["tool"]["importlinter"]["contracts"]}


def lint(root: Path) -> tuple[int, dict[str, str], str]:
    """Run lint-imports on the tree at ``root`` (its packages, its pyproject.toml, no
    cache): (exit status, contract id -> 'KEPT' or 'BROKEN', the output)."""
    script = Path(sys.executable).with_name("lint-imports")
    command = (
        [str(script)] if script.is_file() else [shutil.which("lint-imports") or "lint-imports"]
    )
    env = {**os.environ, "PYTHONPATH": str(root), "COLUMNS": "400"}
    run = subprocess.run(
        [*command, "--no-cache"],  # reads root/pyproject.toml (the working folder's)
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    out = run.stdout + run.stderr
    names = {c["name"]: cid for cid, c in contracts(root).items()}
    verdicts = {}
    for line in out.splitlines():
        m = re.match(r"(.+?) (KEPT|BROKEN)\b", line)
        if m and m.group(1) in names:
            verdicts[names[m.group(1)]] = m.group(2)
    return run.returncode, verdicts, out


def _copy(tmp_path: Path) -> Path:
    """A copy of the two packages and pyproject.toml (nothing else is read)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.toml", "*.md")
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_the_import_contracts_hold():
    status, verdicts, out = lint(ROOT)
    assert status == 0, out
    assert verdicts == dict.fromkeys(contracts(), "KEPT"), out


#: (file, text appended to it, the contracts it breaks): an upward import between layers also
#: closes a cycle (the upper layer imports the lower), so it breaks the cycle contract too
PLANTS = [
    ("wmr_sym/model/checks.py", "from wmr_sym.run import sim\n", {"wmr-sym-layers", "no-cycles"}),
    ("wmr_sym/loose.py", "", {"wmr-sym-layers"}),  # a module outside the layers
    ("wmr_sym/run/sim.py", "import wmr_sym\n", {"wmr-sym-facade"}),
    ("wmr_sym/run/sim.py", "def f():\n    import sympy\n", {"wmr-sym-door"}),
    ("wmr_sym/app/cli.py", "from derive.pipeline import main\n", {"wmr-sym-door"}),
    (
        "wmr_sym/loop/controllers/lyapunov.py",
        "from wmr_sym.loop.controllers import nmpc\n",
        {"controllers-independent"},
    ),
    (
        "wmr_sym/run/sim.py",
        "from wmr_sym.loop.controllers import lyapunov\n",
        {"controllers-registry"},
    ),
    (
        "derive/algebra/trigpoly.py",
        "from derive.pipeline import main\n",
        {"derive-layers", "no-cycles"},
    ),
    ("derive/checker/objects.py", "from derive.export import export\n", {"derive-layers"}),
    ("derive/loose.py", "", {"derive-layers"}),
    ("derive/baseline/textbook.py", "from derive.algebra import symbols\n", {"derive-baseline"}),
    ("derive/model/urdf.py", "import sympy\n", {"derive-urdf-light"}),
    ("derive/model/robot.py", "def f():\n    import wmr_sym.model\n", {"derive-no-runtime"}),
    ("derive/proof/reader.py", "def f():\n    from derive.proof import compare\n", {"no-cycles"}),
    # an annotation-only import is no edge: upward, under TYPE_CHECKING, it breaks nothing
    (
        "derive/algebra/trigpoly.py",
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from derive.pipeline import main\n",
        set(),
    ),
]


@pytest.mark.parametrize(
    ("file", "text", "breaks"),
    PLANTS,
    ids=[f"{p[0]}-{'+'.join(sorted(p[2])) or 'none'}" for p in PLANTS],
)
def test_a_planted_import_breaks_its_contract(tmp_path, file, text, breaks):
    root = _copy(tmp_path)
    target = root / file
    target.write_text((target.read_text() if target.exists() else "") + "\n" + text)
    status, verdicts, out = lint(root)
    assert set(verdicts) == set(contracts()), out  # every contract was checked
    broken = {cid for cid, v in verdicts.items() if v == "BROKEN"}
    assert broken == breaks, out
    assert (status != 0) == bool(breaks), out


# --------------------------------------------------------------------------------------
# What import-linter cannot say
# --------------------------------------------------------------------------------------
def test_the_two_read_the_same_graph():
    """The edges read here with ``ast`` are grimp's (the graph lint-imports checks) in both
    packages, with the same treatment of imports in functions and under TYPE_CHECKING."""
    # grimp in a fresh interpreter: a worker of this suite may hold ``derive`` under the
    # name ``wmr_sym._derive`` (app/tools.py's door), which grimp's package finder refuses
    script = (
        "import grimp, json, sys\n"
        f"graph = grimp.build_graph(*{PACKAGES!r}, include_external_packages=True,\n"
        "    exclude_type_checking_imports=True, cache_dir=None)\n"
        "json.dump({m: sorted(graph.find_modules_directly_imported_by(m))\n"
        f"    for m in graph.modules if m.split('.')[0] in {PACKAGES!r}}}, sys.stdout)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=True
    )
    theirs = {m: set(v) for m, v in json.loads(out.stdout).items()}
    ours = ast_graph(ROOT)
    assert set(ours) == set(theirs)
    differ = {m: (ours[m] ^ theirs[m]) for m in ours if ours[m] != theirs[m]}
    assert differ == {}, differ
    # the graph is not trivial: the door, a layer's imports and derive's chain are in it
    assert "derive.pipeline.main" in ours["derive.__main__"]
    assert "sympy" in ours["derive.proof.compare"] and "sympy" not in ours["derive.model.urdf"]


def test_no_module_level_import_cycle():
    assert cycles(ast_graph(ROOT)) == []


def test_the_cycle_check_sees_a_cycle(tmp_path):
    for rel, text in {
        "wmr_sym/__init__.py": "",
        "wmr_sym/loop/__init__.py": "",
        "wmr_sym/loop/a.py": "def f():\n    from wmr_sym.loop.b import g\n",
        "wmr_sym/loop/b.py": "from wmr_sym.loop import a\n",
        "derive/__init__.py": "",
    }.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert cycles(ast_graph(tmp_path)) == [["wmr_sym.loop.a", "wmr_sym.loop.b"]]


def test_no_module_takes_private_names():
    found = private_names(ROOT)
    assert found == [], "\n".join(found)


def test_the_private_name_check_sees_one(tmp_path):
    files = {
        "wmr_sym/__init__.py": "",
        "wmr_sym/model/__init__.py": "",
        "wmr_sym/model/m.py": "_helper = 1\n",
        "wmr_sym/run/__init__.py": "",
        "wmr_sym/run/r.py": "from wmr_sym.model.m import _helper, __doc__\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert private_names(tmp_path) == [
        "wmr_sym/run/r.py:1: wmr_sym.run.r takes private _helper from wmr_sym.model.m"
    ]


def test_no_module_is_long_without_a_reason():
    """A module over MAX_LINES lines has its reason (and its own limit) in LONGER; a module
    that shrank below MAX_LINES leaves it."""
    sizes = {
        path.relative_to(ROOT).as_posix(): len(path.read_text(encoding="utf-8").splitlines())
        for package in PACKAGES
        for path in modules(ROOT, package).values()
    }
    long = {rel: n for rel, n in sizes.items() if n > MAX_LINES}
    unexplained = {rel: n for rel, n in long.items() if rel not in LONGER}
    assert unexplained == {}, f"over {MAX_LINES} lines with no reason in LONGER: {unexplained}"
    over = {rel: (n, LONGER[rel][0]) for rel, n in long.items() if n > LONGER[rel][0]}
    assert over == {}, over
    stale = sorted(rel for rel in LONGER if sizes.get(rel, 0) <= MAX_LINES)
    assert stale == [], f"in LONGER but not over {MAX_LINES} lines (or gone): {stale}"


def test_the_registered_controllers_are_the_independent_ones():
    """The registry names its controllers by module path (imported on first use): each path
    is a module of the controllers folder, and the independence contract lists exactly them."""
    tree = ast.parse((ROOT / "wmr_sym/loop/controllers/__init__.py").read_text())
    paths = {
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str)
        if re.fullmatch(rf"{re.escape(CONTROLLERS)}\.\w+", n.value)
    }
    paths -= {f"{CONTROLLERS}.sampled"}  # the digital loop (digital_runner), not a controller
    assert paths, "no controller module registered"
    assert paths <= set(modules(ROOT, "wmr_sym")), paths - set(modules(ROOT, "wmr_sym"))
    assert set(contracts()["controllers-independent"]["modules"]) == paths


# --------------------------------------------------------------------------------------
# The public surface: wmr_sym.__all__ and the CLI's subcommands
# --------------------------------------------------------------------------------------
PUBLIC = [
    "Error",
    "InputError",
    "OutputError",
    "PARAM_NAMES",
    "GeneratedFileError",
    "ParameterError",
    "RobotError",
    "load",
    "load_numpy",
    "manifest",
    "names",
    "parameters",
    "robots",
    "signature",
    "simulate",
    "sweep",
    "study",
    "closed_loop_function",
    "to_dompc",
    "SimResult",
    "CarResult",
    "DivergenceError",
    "ScenarioError",
    "SweepSpecError",
]
SUBCOMMANDS = [
    "simulate",
    "animate",
    "paper",
    "sweep",
    "bench",
    "study",
    "robot",
    "verify",
    "derive",
]


def test_the_public_api_is_pinned():
    code = (
        "import json, wmr_sym; "
        "print(json.dumps([wmr_sym.__all__, [callable(getattr(wmr_sym, n)) or n == 'PARAM_NAMES' "
        "for n in wmr_sym.__all__], wmr_sym.simulate.__module__, wmr_sym.SimResult.__name__]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    names, resolved, sim_module, result = json.loads(out.stdout)
    assert names == PUBLIC
    assert all(resolved)
    # the API of the CLI (a keyword per option; robot files need the tool layer)
    assert sim_module == "wmr_sym.app.api" and result == "SimResult"


def test_import_wmr_sym_imports_neither_casadi_nor_numpy():
    """The facade is light (the loader's names are lazy): ``wmr-sym verify --objects``
    reads the manifest without loading the numerics, and the CLI can set OpenBLAS's
    threads before numpy starts them."""
    code = (
        "import sys, wmr_sym; print(sorted(m for m in ('casadi', 'numpy', 'sympy') "
        "if m in sys.modules)); wmr_sym.load('kinematics'); print('casadi' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "True"]


def test_the_cli_subcommands_are_pinned():
    from wmr_sym.app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == SUBCOMMANDS


@pytest.mark.parametrize("entry", ["wmr_sym.app.cli:entry"])
def test_the_console_script_points_at_the_cli(entry):
    text = (ROOT / "pyproject.toml").read_text()
    assert f'wmr-sym = "{entry}"' in text
