"""The format reference pages in docs/ are generated from the validating schemas, complete,
and their examples pass the validators."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from wmr_sym.app import formats
from wmr_sym.loop import scenario as S
from wmr_sym.run import sweep

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _page(name: str) -> str:
    return (DOCS / name).read_text()


def _documented(text: str) -> set[str]:
    """Names in the first column of the page's tables."""
    return set(re.findall(r"^\| `([A-Za-z_0-9]+)` \|", text, flags=re.M))


@pytest.mark.parametrize("name", sorted(formats.PAGES))
def test_committed_page_is_what_the_schema_gives(name):
    assert _page(name) == formats.PAGES[name](), "stale: run python -m wmr_sym.app.formats"


def test_check_mode_detects_a_stale_page(tmp_path):
    assert formats.main(["--docs", str(tmp_path)]) == 0
    assert formats.main(["--docs", str(tmp_path), "--check"]) == 0
    page = tmp_path / "sweep-format.md"
    page.write_text(page.read_text().replace("`seed`", "`sead`"))
    assert formats.main(["--docs", str(tmp_path), "--check"]) == 1


def test_every_scenario_field_the_validator_accepts_is_documented():
    text = _page("scenario-format.md")
    names = _documented(text)
    for section, rules in S.SCHEMA.items():
        if section != "plant":  # [plant]: the [params] fields, said so in the page
            assert set(rules) <= names, section
        assert f"## [{section}]" in text
    for kind, spec in S.REFERENCE_SCHEMA.items():
        assert f'### kind = "{kind}"' in text
        assert set(spec) <= names, kind
    for key in S.TOP_LEVEL:
        assert f"`{key}`" in text


def test_every_sweep_key_the_validator_accepts_is_documented():
    text = _page("sweep-format.md")
    assert set(formats.SWEEP_KEY_DOCS) == set(sweep.TOP_LEVEL)
    assert set(sweep.TOP_LEVEL) <= _documented(text)
    for section, names in sweep.SECTION_FIELDS.items():
        assert f"`[{section}]`" in text
        assert all(f"`{n}`" in text for n in names), section
    assert "[overrides]" in text
    for form in ('dist = "normal"', 'dist = "uniform"', "values = [", "linspace = ["):
        assert form in text


def test_sweep_defaults_shown_are_the_validators():
    spec = sweep.parse_spec({"runs": 1})
    text = _page("sweep-format.md")
    assert f"| `chunk` | integer | `{spec.chunk}` |" in text
    assert f"| `tol` | number | `{spec.tol:g}` |" in text
    assert f'| `base` | string | `"{spec.base}"` |' in text


def test_scenario_defaults_shown_are_the_validators():
    text = _page("scenario-format.md")
    sc = S.from_dict({"reference": {"kind": "line", "v_r": 1.0}}, "x")
    for section in ("params", "gains", "initial", "sim"):
        for name, value in getattr(sc, section).items():
            shown = f'`"{value}"`' if isinstance(value, str) else f"`{value:g}`"
            assert re.search(rf"^\| `{name}` \|[^\n]*\| {re.escape(shown)} \|", text, re.M), name


def _toml_blocks(text: str) -> list[str]:
    return re.findall(r"```toml\n(.*?)```", text, flags=re.S)


def test_examples_pass_the_validators():
    (example,) = _toml_blocks(_page("scenario-format.md"))
    sc = S.from_dict(tomllib.loads(example), "example")
    assert sc.reference["kind"] == "line" and sc.sim["point"] == "axle"
    (spec_text,) = _toml_blocks(_page("sweep-format.md"))
    spec = sweep.parse_spec(tomllib.loads(spec_text))
    assert spec.n_runs == 200
    plan = sweep.plan(spec)
    assert plan.scenario.plant["m_c"] == 2.5


@pytest.mark.parametrize(("toml", "meaning"), formats.SWEEP_VALUE_FORMS)
def test_each_value_form_is_accepted(toml, meaning):
    name = toml.split("=")[0].strip()
    section = next(s for s, names in sweep.SECTION_FIELDS.items() if name in names)
    doc = tomllib.loads(f"runs = 1\n[{section}]\n{toml}\n")
    (field,) = sweep.parse_spec(doc).fields
    assert field.kind in ("fixed", "normal", "uniform", "grid"), meaning


def test_readme_links_both_pages():
    readme = (DOCS.parent / "README.md").read_text()
    assert "docs/scenario-format.md" in readme and "docs/sweep-format.md" in readme
    # and the site's reference lists both in its table of contents
    index = (DOCS / "reference" / "index.md").read_text()
    assert "/scenario-format" in index and "/sweep-format" in index
