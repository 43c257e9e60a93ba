"""The runtime's architecture, read from its imports with ``ast`` (nothing is imported or run).

``wmr_sym/`` is cut into layer folders, each importing only from the layers below it:

    app        CLI, bench, format docs, animation
    studies    study specs, runner, figures and tables
    run        simulate, SimResult, plots of a result, batch, sweeps
    integrate  RODAS4, compiled libraries, SUNDIALS failures, diagnosis
    loop       scenarios, references, the closed loop, the controllers (registry)
    model      the generated functions, manifest, robots, trig rewrite, input checks

``wmr_sym/__init__.py`` is the public facade above them all; no module of a layer imports
it. The checks: no import cycle between modules, no module importing another module's
underscore names, SymPy and derive imported by the one tool module only, at most ten
modules loose at the top of ``wmr_sym/``, no import upward between layers, no controller
module imported from outside its folder (``simulate`` reaches them through the registry). Imports inside
functions count (they run); imports under ``if TYPE_CHECKING:`` do not (they never run).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "wmr_sym"
#: bottom to top; a module may import its own layer and the ones before it
LAYERS = ("model", "loop", "integrate", "run", "studies", "app")
#: the only module that may import SymPy or derive (``wmr-sym verify`` needs them)
TOOL_MODULE = "wmr_sym.app.tools"
FORBIDDEN = ("sympy", "derive", "wmr_sym._derive")
MAX_LOOSE = 10
#: the controllers' folder: the registry (its ``__init__``) and the interface (``base``)
#: are for everyone; a controller module is reached through the registry only
CONTROLLERS = "wmr_sym.loop.controllers"
SHARED = (CONTROLLERS, f"{CONTROLLERS}.base")


def modules(root: Path) -> dict[str, Path]:
    """Dotted name -> file of every module under ``root/wmr_sym``."""
    out = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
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


def layer(name: str) -> str:
    """The layer of a module: its folder under wmr_sym ('' for the facade and loose modules)."""
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else ""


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


def problems(root: Path) -> list[str]:
    """Every breach of the layering rules in the tree at ``root``, one line each."""
    mods = modules(root)
    known = set(mods)
    out: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in mods}
    loose = [m for m, p in mods.items() if p.parent == root / PACKAGE and p.name != "__init__.py"]
    if len(loose) > MAX_LOOSE:
        out.append(f"{len(loose)} modules loose at the top of {PACKAGE}/ (at most {MAX_LOOSE})")
    for name, path in mods.items():
        for target, taken, line in imports(name, path, known):
            where = f"{path.relative_to(root)}:{line}"
            top = target.split(".")[0]
            if name != TOOL_MODULE and (
                top in ("sympy", "derive") or target.startswith("wmr_sym._derive")
            ):
                out.append(f"{where}: {name} imports {target} (only {TOOL_MODULE} may)")
            if target not in known or target == name:
                continue
            graph[name].add(target)
            private = [t for t in taken if t.startswith("_") and not t.startswith("__")]
            if private:
                out.append(f"{where}: {name} takes private {', '.join(private)} from {target}")
            if target == PACKAGE and name != PACKAGE:
                out.append(f"{where}: {name} imports the facade {PACKAGE}; import from its layer")
            if (
                target.startswith(CONTROLLERS + ".")
                and target not in SHARED
                and not name.startswith(CONTROLLERS)
            ):
                out.append(f"{where}: {name} imports the controller {target}; use the registry")
            lo, hi = layer(name), layer(target)
            if name != PACKAGE and hi and (not lo or LAYERS.index(hi) > LAYERS.index(lo)):
                out.append(f"{where}: {name} ({lo or 'top'}) imports {target} ({hi}): upward")
    out += [f"import cycle: {' <-> '.join(c)}" for c in cycles(graph)]
    return out


# --------------------------------------------------------------------------------------
def test_the_runtime_keeps_its_layers():
    found = problems(ROOT)
    assert found == [], "\n".join(found)


def test_every_module_sits_in_a_layer():
    loose = [m for m in modules(ROOT) if m != PACKAGE and not layer(m)]
    assert loose == [], f"modules outside the layer folders {LAYERS}: {loose}"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in {"wmr_sym/__init__.py": "", **files}.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for folder in {p.parent for p in tmp_path.rglob("*.py")}:
        (folder / "__init__.py").touch()
    return tmp_path


def test_the_check_sees_a_cycle(tmp_path):
    root = _tree(
        tmp_path,
        {
            "wmr_sym/loop/a.py": "def f():\n    from wmr_sym.loop.b import g\n",
            "wmr_sym/loop/b.py": "from wmr_sym.loop import a\n",
        },
    )
    assert problems(root) == ["import cycle: wmr_sym.loop.a <-> wmr_sym.loop.b"]


def test_the_check_sees_each_breach(tmp_path):
    root = _tree(
        tmp_path,
        {
            "wmr_sym/model/m.py": "from wmr_sym.run.r import simulate\nimport sympy\n",
            "wmr_sym/run/r.py": "from wmr_sym.model.m import _helper\n"
            "from wmr_sym import PARAM_NAMES\n"
            "from wmr_sym.loop.controllers import nmpc, base\n",
            "wmr_sym/loop/controllers/nmpc.py": "from wmr_sym.loop.controllers import base\n",
            "wmr_sym/app/cli.py": "from derive import pipeline\n"
            "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n    from wmr_sym.model import _m\n",
            "wmr_sym/app/tools.py": "import sympy\n",  # the tool module may
            **{f"wmr_sym/loose{i}.py": "" for i in range(11)},
        },
    )
    found = problems(root)
    expected = [
        "11 modules loose at the top of wmr_sym/",
        "wmr_sym/model/m.py:1: wmr_sym.model.m (model) imports wmr_sym.run.r (run): upward",
        "wmr_sym/model/m.py:2: wmr_sym.model.m imports sympy",
        "wmr_sym/run/r.py:1: wmr_sym.run.r takes private _helper from wmr_sym.model.m",
        "wmr_sym/run/r.py:2: wmr_sym.run.r imports the facade wmr_sym",
        "wmr_sym/run/r.py:3: wmr_sym.run.r imports the controller wmr_sym.loop.controllers.nmpc",
        "wmr_sym/app/cli.py:1: wmr_sym.app.cli imports derive",
        "import cycle: wmr_sym.model.m <-> wmr_sym.run.r",
    ]
    for line in expected:
        assert any(f.startswith(line) for f in found), (line, found)
    assert len(found) == len(expected), found


def test_the_registered_controllers_exist():
    """The registry names its controllers by module path (imported on first use): each
    path is a module of the loop layer's controllers folder."""
    tree = ast.parse((ROOT / "wmr_sym/loop/controllers/__init__.py").read_text())
    paths = {
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str)
        if re.fullmatch(r"wmr_sym\.loop\.controllers\.\w+", n.value)
    }
    assert paths, "no controller module registered"
    assert paths <= set(modules(ROOT)), paths - set(modules(ROOT))


# --------------------------------------------------------------------------------------
# The public surface: wmr_sym.__all__ and the CLI's subcommands
# --------------------------------------------------------------------------------------
PUBLIC = [
    "Error",
    "GeneratedFileError",
    "RobotError",
    "DivergenceError",
    "ScenarioError",
    "SweepSpecError",
    "InputError",
    "OutputError",
    "ParameterError",
    "load",
    "load_numpy",
    "manifest",
    "names",
    "parameters",
    "robots",
    "signature",
    "simulate",
    "closed_loop_function",
    "to_dompc",
    "study",
    "sweep",
    "PARAM_NAMES",
    "SimResult",
    "CarResult",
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


def test_the_cli_subcommands_are_pinned():
    from wmr_sym.app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == SUBCOMMANDS


@pytest.mark.parametrize("entry", ["wmr_sym.app.cli:main"])
def test_the_console_script_points_at_the_cli(entry):
    text = (ROOT / "pyproject.toml").read_text()
    assert f'wmr-sym = "{entry}"' in text
