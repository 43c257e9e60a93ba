"""The site's generated parts: tables and a diagram read from the code that defines them.

Each directive reads one source of truth at build time, so adding a claim kind, a
robot-file field or a layer changes the page without a hand edit:

- ``claim-kinds``: every kind of :data:`derive.proof.claimfile.KINDS`, its required and optional
  fields and its verdict (:data:`derive.proof.claimfile.VERDICTS`); a kind without a verdict
  line is a build warning (``-W``: an error);
- ``robot-fields``: every section and field of a robot file, from the tables
  :mod:`derive.model.robot` validates files with (symbol, unit, rule, meaning);
- ``layers-diagram``: the layers of both packages, top to bottom, drawn as SVG from the
  import contracts: ``[tool.importlinter]`` ``layers`` contracts in ``pyproject.toml`` when
  there are any, else the layer list ``tests/test_layers.py`` enforces; each layer's
  modules are listed from the source tree.

Nothing here runs at import time of ``wmr_sym``; the build imports ``derive`` (SymPy), as
``wmr-sym verify`` does.
"""

from __future__ import annotations

import ast
import html
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

ROOT = Path(__file__).resolve().parents[2]
LOG = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------
def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A GitHub/MyST table, one line per row (cells escaped for ``|``)."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def _code(names: tuple[str, ...] | list[str]) -> str:
    return ", ".join(f"`{n}`" for n in names) if names else "—"


def claim_kind_rows() -> list[list[str]]:
    """Kind, required fields, optional fields, verdict: from derive.proof.claimfile."""
    from derive.proof import claimfile

    verdicts: dict[str, str] = getattr(claimfile, "VERDICTS", {})
    rows = []
    for kind, spec in claimfile.KINDS.items():
        verdict = verdicts.get(kind)
        if verdict is None:
            LOG.warning(
                "claim kind %r has no line in derive.proof.claimfile.VERDICTS: add one",
                kind,
                type="wmr_docs",
                subtype="claim_kinds",
            )
            verdict = ""
        rows.append([f"`{kind}`", _code(spec["required"]), _code(spec["optional"]), verdict])
    return rows


def robot_field_rows() -> list[list[str]]:
    """Section, field, symbol, unit, rule, meaning: from the tables derive.model.robot checks."""
    from derive.model import robot

    rows: list[list[str]] = []
    for top in robot.TOP_LEVEL:
        if top in ("name", "description", "base"):
            meaning = {
                "name": "the robot's name (default: the file's stem); not inherited",
                "description": "free text; not inherited",
                "base": "a built-in robot or a robot file (relative to this one) to start "
                "from; this file gives only what differs",
            }[top]
            rows.append(["top level", f"`{top}`", "", "", "string", meaning])
    sections = (
        ("[platform]", robot._PLATFORM),
        ("[wheels]", robot._WHEELS),
        ("[[payload]]", robot._PAYLOAD),
    )
    for section, table in sections:
        for field, (symbol, unit, meaning, rule) in table.items():
            rows.append([section, f"`{field}`", symbol, unit, rule or "any (signed)", meaning])
    for field, (unit, meaning) in robot._LIMITS.items():
        rows.append(["[limits]", f"`{field}`", "", unit, ">0", meaning])
    return rows


class _TableDirective(SphinxDirective):
    has_content = False
    header: list[str] = []

    def rows(self) -> list[list[str]]:  # pragma: no cover - overridden
        raise NotImplementedError

    def run(self) -> list[nodes.Node]:
        for dep in self.depends:
            self.env.note_dependency(str(ROOT / dep))
        lines = markdown_table(self.header, self.rows())
        node = nodes.container()
        self.state.nested_parse(StringList(lines, source=self.get_source_info()[0]), 0, node)
        return node.children

    depends: tuple[str, ...] = ()


class ClaimKinds(_TableDirective):
    header = ["kind", "required fields", "optional fields", "verdict"]
    depends = ("derive/proof/claimfile.py",)

    def rows(self) -> list[list[str]]:
        return claim_kind_rows()


class RobotFields(_TableDirective):
    header = ["section", "field", "symbol", "unit", "accepted", "meaning"]
    depends = ("derive/model/robot.py",)

    def rows(self) -> list[list[str]]:
        return robot_field_rows()


def contract_rows(pyproject: Path = ROOT / "pyproject.toml") -> list[list[str]]:
    """One row per import-linter contract of ``[tool.importlinter]``: its id, its type and
    its name (what it says), in the file's order."""
    data = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    contracts = data.get("tool", {}).get("importlinter", {}).get("contracts", [])
    return [[f"`{c.get('id', '')}`", c["type"], c["name"].replace("|", "\\|")] for c in contracts]


class ImportContracts(_TableDirective):
    header = ["id", "type", "says"]
    depends = ("pyproject.toml",)

    def rows(self) -> list[list[str]]:
        return contract_rows()


# --------------------------------------------------------------------------------------
# the layer diagram
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Layers:
    """One layers contract: a container package and its layers, top first; a layer is a
    tuple of sibling modules (import-linter's ``a | b`` independent, ``a : b`` not)."""

    name: str
    container: str
    layers: tuple[tuple[str, ...], ...]
    source: str


def _siblings(entry: str) -> tuple[str, ...]:
    sep = "|" if "|" in entry else ":"
    return tuple(p.strip().strip("()").strip() for p in entry.split(sep) if p.strip())


def contracts_from_pyproject(pyproject: Path) -> list[Layers]:
    """The ``layers`` contracts of ``[tool.importlinter]`` (import-linter's TOML format:
    ``[[tool.importlinter.contracts]]`` with ``type = "layers"``, ``layers`` top first and
    ``containers`` optional; without containers the layers are full module names)."""
    data = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    config = data.get("tool", {}).get("importlinter", {})
    out = []
    for c in config.get("contracts", []):
        if c.get("type") != "layers":
            continue
        layers = tuple(_siblings(e) for e in c.get("layers", []))
        for container in c.get("containers") or [""]:
            out.append(Layers(c.get("name", container), container, layers, "pyproject.toml"))
    return out


def contracts_from_test(test: Path) -> list[Layers]:
    """The layer list ``tests/test_layers.py`` enforces (``PACKAGE``, ``LAYERS`` bottom
    first), read with ``ast``: the fallback until pyproject.toml has import contracts."""
    tree = ast.parse(test.read_text(encoding="utf-8"))
    found: dict[str, Any] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Name) and node.value is not None:
                    try:
                        found[t.id] = ast.literal_eval(node.value)
                    except ValueError:
                        pass
    out = []
    for pkg_key, layers_key in (("PACKAGE", "LAYERS"), ("DERIVE_PACKAGE", "DERIVE_LAYERS")):
        if pkg_key in found and layers_key in found:
            layers = tuple((name,) for name in reversed(found[layers_key]))
            out.append(Layers(found[pkg_key], found[pkg_key], layers, "tests/test_layers.py"))
    return out


def contracts(root: Path = ROOT) -> list[Layers]:
    """The layers contracts of the checkout: pyproject's when it has any, else the test's;
    a package the contracts do not cover (``derive`` before it is cut) is shown flat."""
    found = contracts_from_pyproject(root / "pyproject.toml")
    if not found:
        found = contracts_from_test(root / "tests" / "test_layers.py")
    covered = {c.container.split(".")[0] for c in found if c.container}
    covered |= {
        name.split(".")[0] for c in found if not c.container for s in c.layers for name in s
    }
    for pkg in ("wmr_sym", "derive"):
        if pkg not in covered and (root / pkg).is_dir():
            found.append(Layers(pkg, pkg, ((pkg,),), "flat: no layers contract yet"))
    return found


def modules_of(root: Path, container: str, layer: str) -> list[str]:
    """The module names (no package prefix) in one layer, from the source tree."""
    dotted = f"{container}.{layer}" if container and layer != container else layer
    path = root / Path(*dotted.split("."))
    if path.with_suffix(".py").is_file():
        return [path.name]
    if not path.is_dir():
        return []
    mods = sorted(
        str(p.relative_to(path).with_suffix("")).replace("/", ".")
        for p in path.rglob("*.py")
        if p.name != "__init__.py" and "__pycache__" not in p.parts
    )
    return mods


def _wrap(words: list[str], width: int) -> list[str]:
    lines, cur = [], ""
    for w in words:
        piece = f"{cur}, {w}" if cur else w
        if len(piece) > width and cur:
            lines.append(cur + ",")
            cur = w
        else:
            cur = piece
    if cur:
        lines.append(cur)
    return lines


def _origin(c: Layers) -> str:
    return f"from {c.source}" if c.source.endswith((".py", ".toml")) else c.source


def svg_diagram(found: list[Layers], root: Path = ROOT) -> str:
    """Both packages side by side, each a column of layer boxes, top layer first, an arrow
    down between boxes (a layer may import the ones below it). Deterministic text."""
    col_w, gap, char_w, line_h, pad = 330, 40, 7.0, 15, 8
    width = col_w * len(found) + gap * (len(found) + 1)
    columns, height = [], 0
    for i, c in enumerate(found):
        x = gap + i * (col_w + gap)
        y = 50
        parts = [
            f'<text x="{x + col_w / 2}" y="28" text-anchor="middle" font-weight="bold">'
            f"{html.escape(c.container or c.name)}</text>",
            f'<text x="{x + col_w / 2}" y="42" text-anchor="middle" font-size="10" '
            f'fill="#666">{html.escape(_origin(c))}</text>',
        ]
        for k, layer in enumerate(c.layers):
            sibs = []
            for name in layer:
                mods = modules_of(root, c.container, name)
                label = name if name == c.container else name.rpartition(".")[2] + "/"
                body = _wrap(mods, int((col_w / len(layer) - 2 * pad) / char_w))
                sibs.append((label, body))
            rows = max(len(b) for _, b in sibs)
            h = (rows + 1) * line_h + 2 * pad
            sw = col_w / len(layer)
            for j, (label, body) in enumerate(sibs):
                bx = x + j * sw
                parts.append(
                    f'<rect x="{bx + 2}" y="{y}" width="{sw - 4}" height="{h}" rx="6" '
                    'fill="#eef3fb" stroke="#4a6fa5"/>'
                )
                parts.append(
                    f'<text x="{bx + pad}" y="{y + pad + 11}" font-weight="bold">'
                    f"{html.escape(label)}</text>"
                )
                for n, text in enumerate(body):
                    parts.append(
                        f'<text x="{bx + pad}" y="{y + pad + 11 + (n + 1) * line_h}" '
                        f'font-size="10.5" font-family="monospace">{html.escape(text)}</text>'
                    )
            y += h
            if k < len(c.layers) - 1:
                mid = x + col_w / 2
                parts.append(
                    f'<line x1="{mid}" y1="{y + 2}" x2="{mid}" y2="{y + 16}" stroke="#333" '
                    'marker-end="url(#down)"/>'
                )
                y += 20
        columns.append("\n".join(parts))
        height = max(height, y + 10)
    head = (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" '
        f'width="100%" font-family="sans-serif" font-size="12" role="img" '
        'aria-label="the layers of wmr_sym and derive">'
        '<defs><marker id="down" markerWidth="8" markerHeight="8" refX="4" refY="7" '
        'orient="0"><path d="M0,0 L8,0 L4,7 z" fill="#333"/></marker></defs>'
    )
    return head + "\n".join(columns) + "</svg>"


def module_summary(path: Path) -> str:
    """The first sentence of a module's docstring, read with ``ast`` (nothing imported)."""
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    first = " ".join(doc.split("\n\n", 1)[0].split())
    first = re.sub(r":\w+:`~?([^`]+)`", r"``\1``", first)  # RST roles as code
    sentence = re.split(r"(?<!\.)\. ", first, maxsplit=1)[0]  # not at an ellipsis
    return sentence.rstrip(":").removesuffix(".") if first else ""


def layer_module_rows(found: list[Layers], root: Path = ROOT) -> list[list[str]]:
    """Package, layer, module, what it is (its docstring's first sentence), top first."""
    rows = []
    for c in found:
        for layer in c.layers:
            for name in layer:
                dotted = f"{c.container}.{name}" if c.container and name != c.container else name
                folder = root / Path(*dotted.split("."))
                for mod in modules_of(root, c.container, name):
                    path = folder / Path(*mod.split("."))
                    path = path.with_suffix(".py") if folder.is_dir() else folder.with_suffix(".py")
                    label = name if name == c.container else name.rpartition(".")[2]
                    summary = module_summary(path) if path.is_file() else ""
                    rows.append([c.container or c.name, f"`{label}`", f"`{mod}`", summary])
    return rows


class LayersDiagram(SphinxDirective):
    """The diagram, and under it each contract as a list (for text builders and search)."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        self.env.note_dependency(str(ROOT / "pyproject.toml"))
        self.env.note_dependency(str(ROOT / "tests" / "test_layers.py"))
        found = contracts()
        out: list[nodes.Node] = [nodes.raw("", svg_diagram(found), format="html")]
        lines = []
        for c in found:
            names = [" | ".join(layer) for layer in c.layers]
            lines.append(
                f"- `{c.container or c.name}` ({_origin(c)}), top to bottom: "
                + " → ".join(f"`{n}`" for n in names)
            )
        lines += [
            "",
            *markdown_table(["package", "layer", "module", "what it is"], layer_module_rows(found)),
        ]
        node = nodes.container()
        self.state.nested_parse(StringList(lines), 0, node)
        return out + node.children


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("claim-kinds", ClaimKinds)
    app.add_directive("robot-fields", RobotFields)
    app.add_directive("layers-diagram", LayersDiagram)
    app.add_directive("import-contracts", ImportContracts)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
