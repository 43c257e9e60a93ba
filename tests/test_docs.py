"""The documentation site cannot rot: it builds with warnings as errors, and what it says of
the code is generated from the code (checked here against what the code does).

The build (``python -m sphinx -W --keep-going -b html docs OUT``) runs once per module, in
a temporary folder; it is marked ``docs`` (and ``slow``) and runs in CI with the rest of the
suite (``.ci/run`` runs ``python -m pytest``, no marker deselected). The checks of the
generated pages go through a second route each: the claim kinds the reader accepts, the
robot-file fields the robot reader accepts, every option of the argparse parser, the
layer list ``tests/test_layers.py`` enforces, the modules in each layer folder.
"""

from __future__ import annotations

import html
import importlib.util
import inspect
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))
import wmr_docs  # noqa: E402  (the site's extension, docs/_ext/)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess, float]:
    out = tmp_path_factory.mktemp("site")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q"]
    t0 = time.perf_counter()
    run = subprocess.run(
        [*cmd, "-d", str(out / ".doctrees"), str(DOCS), str(out / "html")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    return out / "html", run, time.perf_counter() - t0


def _text(page: Path) -> str:
    """The page's text, tags dropped and entities read (what a reader sees)."""
    return html.unescape(re.sub(r"<[^>]+>", "", page.read_text(encoding="utf-8")))


# --------------------------------------------------------------------------------------
# the build
# --------------------------------------------------------------------------------------
@pytest.mark.docs
@pytest.mark.slow
def test_the_site_builds_with_no_warning(site):
    out, run, seconds = site
    assert run.returncode == 0, (
        f"sphinx-build -W failed\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
    )
    assert "WARNING" not in run.stderr, run.stderr[-3000:]
    assert (out / "index.html").is_file()
    print(f"docs build: {seconds:.1f} s")


@pytest.mark.docs
@pytest.mark.slow
def test_every_page_is_built_and_in_the_tree(site):
    """Every docs/**/*.md page becomes an HTML page (none orphaned: Sphinx would warn, and
    -W fails), the pages of docs/incoming/ included through the glob."""
    out, run, _ = site
    assert run.returncode == 0
    pages = [p for p in DOCS.rglob("*.md") if "_build" not in p.parts]
    assert len(pages) > 20
    for page in pages:
        rel = page.relative_to(DOCS).with_suffix(".html")
        assert (out / rel).is_file(), rel
    incoming = (out / "incoming" / "index.html").read_text(encoding="utf-8")
    for page in (DOCS / "incoming").glob("*.md"):
        if page.stem != "index":
            assert f'href="{page.stem}.html"' in incoming, page.name


@pytest.mark.docs
@pytest.mark.slow
def test_the_cli_reference_is_generated_from_the_parser(site):
    """Every subcommand and every option of the parser wmr-sym runs is on the CLI page,
    and the page's source names none of them: it is generated, not copied."""
    from wmr_sym.app.cli import build_parser

    out, _, _ = site
    page = _text(out / "reference" / "cli.html")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    options = 0
    for name, sp in sub.choices.items():
        assert f"wmr-sym {name}" in page, name
        for action in sp._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt != "--help":
                    assert opt in page, (name, opt)
                    options += 1
    assert options > 50
    # a flag inside a help text stays a flag (no smart-quote en dash)
    assert "wmr-sym derive --robot" in page and "derive \u2013robot" not in page
    source = (DOCS / "reference" / "cli.md").read_text()
    assert "--claim-timeout" not in source and ":func: build_parser" in source


@pytest.mark.docs
@pytest.mark.slow
def test_the_claim_kinds_table_is_the_readers(site):
    """The kinds in the generated table are exactly the kinds the claims reader accepts:
    a claim of a listed kind is refused only for a missing field, one of any other kind
    for its kind (the reader's behaviour, not its table)."""
    from derive.proof.claimfile import ClaimFileError, parse_claims_text

    out, _, _ = site
    page = (out / "reference" / "claims-format.html").read_text(encoding="utf-8")
    table = page.split("<table", 1)[1].split("</table>", 1)[0]
    listed = re.findall(r"<tr[^>]*>\s*<td><p><code[^>]*><span class=\"pre\">(\w+)</span>", table)
    assert len(listed) >= 8
    for kind in [*listed, "not_a_kind"]:
        with pytest.raises(ClaimFileError) as err:
            parse_claims_text(f'[[claim]]\nid = "c"\nkind = "{kind}"\n', "t.toml")
        unknown = "field 'kind' must be one of" in str(err.value)
        assert unknown == (kind == "not_a_kind"), (kind, str(err.value))
    # every kind the reader names in its refusal is listed
    named = str(err.value).split("must be one of", 1)[1].split(", got")[0]
    assert sorted(n.strip() for n in named.split(",")) == sorted(listed)


@pytest.mark.docs
@pytest.mark.slow
def test_the_robot_field_table_is_the_readers(site, tmp_path):
    """Each [platform], [wheels] and [limits] field of the generated table is read by the
    robot reader (a file setting it alone reads), and a field not in it is refused."""
    from derive.model.robot import RobotFileError, read_robot

    out, _, _ = site
    page = _text(out / "reference" / "robot-format.html")
    rows = wmr_docs.robot_field_rows()
    checked = 0
    for section, field, *_ in rows:
        name = field.strip("`")
        assert name in page
        if section in ("[platform]", "[wheels]", "[limits]"):
            path = tmp_path / f"{section.strip('[]')}_{name}.toml"
            path.write_text(f'base = "fareh"\n{section}\n{name} = 0.05\n')
            read_robot(path)  # raises on an unknown field
            checked += 1
    assert checked >= 9
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "fareh"\n[wheels]\ncolour = 0.05\n')
    with pytest.raises(RobotFileError, match="unknown field"):
        read_robot(bad)


@pytest.mark.docs
@pytest.mark.slow
def test_the_layer_diagram_shows_the_enforced_layers(site):
    """The architecture page's diagram has every layer the import contracts enforce (the
    layers contracts of pyproject's [tool.importlinter], both packages) and every module
    file of each layer folder."""
    import tomllib

    out, _, _ = site
    page = (out / "architecture.html").read_text(encoding="utf-8")
    svg = page[page.index('aria-label="the layers of wmr_sym and derive"') :]
    svg = svg[: svg.index("</svg>")]
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    folders = [
        (container, layer.strip())
        for c in config["contracts"]
        if c["type"] == "layers"
        for container in c["containers"]
        for entry in c["layers"]
        for layer in entry.split("|")
    ]
    assert {c for c, _ in folders} == {"wmr_sym", "derive"}
    for container, layer in folders:
        assert f">{layer}/<" in svg, layer
        for mod in (ROOT / container / layer).glob("*.py"):
            if mod.stem != "__init__":
                assert re.search(rf"[>, ]{mod.stem}[,<]", svg), (layer, mod.stem)


@pytest.mark.docs
@pytest.mark.slow
def test_the_figures_shown_are_committed(site):
    """Every figure the figures page shows is one docs/figures.py copies, and it is built."""
    spec = importlib.util.spec_from_file_location("docs_figures", DOCS / "figures.py")
    figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures)

    out, _, _ = site
    shown = re.findall(r"_static/figures/([\w.]+\.png)", (DOCS / "figures.md").read_text())
    assert shown and set(shown) == set(figures.FIGURES.values())
    for name in shown:
        assert (DOCS / "_static" / "figures" / name).stat().st_size > 10_000
        assert (out / "_images" / name).is_file() or (out / "_static" / "figures" / name).is_file()


# --------------------------------------------------------------------------------------
# the generators (no build): adding a kind, a field or a layer changes the page
# --------------------------------------------------------------------------------------
def test_a_new_claim_kind_is_a_new_row(monkeypatch, caplog):
    from derive.proof import claimfile

    kinds = {**claimfile.KINDS, "monotone": {"required": ("expression",), "optional": ()}}
    monkeypatch.setattr(claimfile, "KINDS", kinds)
    rows = wmr_docs.claim_kind_rows()
    assert [r[0] for r in rows] == [f"`{k}`" for k in kinds]
    assert rows[-1][1] == "`expression`" and rows[-1][3] == ""
    assert any("monotone" in r.getMessage() for r in caplog.records)  # no verdict line
    monkeypatch.setattr(claimfile, "VERDICTS", {**claimfile.VERDICTS, "monotone": "grows"})
    caplog.clear()
    assert wmr_docs.claim_kind_rows()[-1][3] == "grows"
    assert not [r for r in caplog.records if "monotone" in r.getMessage()]


def test_a_new_robot_field_is_a_new_row(monkeypatch):
    from derive.model import robot

    before = wmr_docs.robot_field_rows()
    wheels = {**robot._WHEELS, "tyre_width": ("w_t", "m", "tyre width", ">0")}
    monkeypatch.setattr(robot, "_WHEELS", wheels)
    after = wmr_docs.robot_field_rows()
    assert len(after) == len(before) + 1
    assert ["[wheels]", "`tyre_width`", "w_t", "m", ">0", "tyre width"] in after


def test_import_linter_layers_contracts_are_read(tmp_path):
    """import-linter's TOML format: containers with relative layers (top first, ``|`` and
    ``:`` siblings, optional layers in parentheses), or full module names without."""
    (tmp_path / "pyproject.toml").write_text(
        "[tool.importlinter]\nroot_packages = ['wmr_sym', 'derive']\n"
        "[[tool.importlinter.contracts]]\nname = 'runtime'\ntype = 'layers'\n"
        "containers = ['wmr_sym']\nlayers = ['app', 'studies | run', 'loop : integrate', "
        "'(model)']\n"
        "[[tool.importlinter.contracts]]\nname = 'derive'\ntype = 'layers'\n"
        "layers = ['derive.pipeline', 'derive.model']\n"
        "[[tool.importlinter.contracts]]\nname = 'no sympy'\ntype = 'forbidden'\n"
        "source_modules = ['wmr_sym']\nforbidden_modules = ['sympy']\n"
    )
    found = wmr_docs.contracts_from_pyproject(tmp_path / "pyproject.toml")
    assert [(c.name, c.container) for c in found] == [("runtime", "wmr_sym"), ("derive", "")]
    assert found[0].layers == (("app",), ("studies", "run"), ("loop", "integrate"), ("model",))
    assert found[1].layers == (("derive.pipeline",), ("derive.model",))
    # both packages covered: no flat column added for derive
    (tmp_path / "wmr_sym").mkdir()
    (tmp_path / "derive" / "model").mkdir(parents=True)
    (tmp_path / "derive" / "model" / "robot.py").write_text("")
    assert [c.name for c in wmr_docs.contracts(tmp_path)] == ["runtime", "derive"]
    svg = wmr_docs.svg_diagram(wmr_docs.contracts(tmp_path), tmp_path)
    assert ">model/<" in svg and ">robot</text>" in svg and ">studies/<" in svg


def test_without_contracts_the_tests_layers_are_drawn(tmp_path):
    """With no [tool.importlinter] the diagram reads tests/test_layers.py's LAYERS (bottom
    first there, top first in the diagram), and a package it does not cut is drawn flat."""
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_layers.py").write_text(
        'PACKAGE = "wmr_sym"\nLAYERS = ("model", "loop", "app")\n'
    )
    for d in ("wmr_sym/model", "wmr_sym/loop", "wmr_sym/app", "derive"):
        (tmp_path / d).mkdir(parents=True)
    (tmp_path / "wmr_sym" / "model" / "loader.py").write_text("")
    found = wmr_docs.contracts(tmp_path)
    assert found[0].layers == (("app",), ("loop",), ("model",))
    assert found[1].container == "derive" and found[1].layers == (("derive",),)
    svg = wmr_docs.svg_diagram(found, tmp_path)
    assert svg.index(">app/<") < svg.index(">loop/<") < svg.index(">model/<")
    assert ">loader</text>" in svg
    assert wmr_docs.svg_diagram(found, tmp_path) == svg  # deterministic
    (tmp_path / "wmr_sym" / "model" / "trig.py").write_text(
        '"""Trig rewrite: see :func:`wmr_sym.x`, ``y`` ... and more. Not this."""\n'
    )
    rows = wmr_docs.layer_module_rows(wmr_docs.contracts(tmp_path), tmp_path)
    assert [
        "wmr_sym",
        "`model`",
        "`trig`",
        "Trig rewrite: see ``wmr_sym.x``, ``y`` ... and more",
    ] in rows
    assert ["wmr_sym", "`model`", "`loader`", ""] in rows


# --------------------------------------------------------------------------------------
# docstrings: every public parameter documented (python-control style)
# --------------------------------------------------------------------------------------
def _documented(doc: str) -> list[str]:
    """The names of a numpydoc ``Parameters`` section (``name : type`` or ``**name``)."""
    doc = inspect.cleandoc(doc)
    m = re.search(r"^Parameters\n-+\n(.*?)(?:^\w[\w ]*\n-+\n|\Z)", doc, re.M | re.S)
    assert m, "no Parameters section"
    return re.findall(r"^(\*{0,2}\w+)(?: :|$)", m.group(1), re.M)


@pytest.mark.parametrize("name", ["simulate", "sweep", "study"])
def test_every_public_parameter_is_documented(name):
    import wmr_sym

    fn = getattr(wmr_sym, name)
    params = []
    for p in inspect.signature(fn).parameters.values():
        stars = {p.VAR_KEYWORD: "**", p.VAR_POSITIONAL: "*"}.get(p.kind, "")
        params.append(stars + p.name)
    documented = _documented(fn.__doc__ or "")
    assert documented == params, f"{name}: documented {documented}, signature {params}"


def test_the_docstring_check_can_fail():
    def f(a, b=1, **kw):
        """Do.

        Parameters
        ----------
        a : int
            The a.
        **kw
            More.

        Returns
        -------
        x : int
        """

    assert _documented(f.__doc__) == ["a", "**kw"]  # b is missing: the test above fails
