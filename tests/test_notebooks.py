"""The notebooks run top to bottom on a real Jupyter kernel (nbclient) and show what they claim.

Each notebook is executed in a fresh ``python3`` kernel, which jupyter_client resolves to
this interpreter's ipykernel (checked by ``test_kernel_is_this_interpreter``), so the
notebooks see the installed ``wmr_sym`` and ``derive`` packages, editable or not. They are
committed executed (a code host shows their outputs), by ``notebooks/execute.py``, and
their outputs are deterministic: a re-execution must reproduce the committed ones.
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
_spec = importlib.util.spec_from_file_location("nb_execute", NOTEBOOKS / "execute.py")
nb_execute = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(nb_execute)
NAMES = nb_execute.NAMES
execute = nb_execute.execute
MIN_IMAGES = {"01_derivation.ipynb": 0, "02_section_v.ipynb": 12, "03_beyond_the_paper.ipynb": 4}


def outputs(nb: nbformat.NotebookNode) -> list[dict]:
    return [out for cell in nb.cells if cell.cell_type == "code" for out in cell.get("outputs", [])]


def output_text(nb: nbformat.NotebookNode) -> str:
    """Every textual output of the executed notebook (streams, plain, Markdown, LaTeX)."""
    parts = []
    for out in outputs(nb):
        if out.get("output_type") == "stream":
            parts.append(out.get("text", ""))
        for mime in ("text/plain", "text/markdown", "text/latex"):
            if mime in out.get("data", {}):
                parts.append(out["data"][mime])
    return "\n".join(parts)


def n_images(nb: nbformat.NotebookNode) -> int:
    return sum("image/png" in out.get("data", {}) for out in outputs(nb))


def test_kernel_is_this_interpreter():
    """kernel_name='python3' starts this interpreter (the venv's ipykernel), not another one."""
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell(
            "import json, sys, wmr_sym, derive\n"
            "print(json.dumps({'prefix': sys.prefix, 'wmr_sym': wmr_sym.__file__}))"
        )
    ]
    execute(nb)
    (line,) = [ln for ln in output_text(nb).splitlines() if ln.startswith("{")]
    seen = json.loads(line)
    assert Path(seen["prefix"]).resolve() == Path(sys.prefix).resolve()


@pytest.mark.parametrize("name", NAMES)
def test_committed_notebook_is_executed_and_clean(name):
    """Committed notebooks are valid nbformat 4 on the python3 kernel, executed top to
    bottom without errors, and carry nothing that varies between runs."""
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.nbformat == 4
    assert nb.metadata["kernelspec"]["name"] == "python3"
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), (
        f"{name}: not executed top to bottom; run python notebooks/execute.py"
    )
    assert sum(bool(c.outputs) for c in code) >= len(code) // 2
    assert n_images(nb) >= MIN_IMAGES[name]
    text = output_text(nb)
    assert not [o for o in outputs(nb) if o.get("output_type") == "error"]
    assert "/tmp" not in text and str(ROOT) not in text  # no machine paths
    assert not re.search(r" in \d+(\.\d+)? s\b", text)  # no timings ("... in 1.2 s")
    for cell in code:
        assert "execution" not in cell.metadata  # no timing metadata
        # nothing read from the checkout: the notebooks use the installed packages only
        assert "generated/" not in cell.source and "../" not in cell.source


def run_notebook(name: str) -> tuple[nbformat.NotebookNode, str]:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    committed = nb_execute.outputs_of(nb)
    seconds = execute(nb)
    errors = [out for out in outputs(nb) if out.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    print(f"{name}: executed in {seconds:.1f} s")
    assert nb_execute.outputs_of(nb) == committed, (
        f"{name}: outputs differ from the committed ones; rerun python notebooks/execute.py"
    )
    return nb, output_text(nb)


@pytest.mark.slow  # about 15-25 s: derive_all re-checks every claim of the paper
def test_01_derivation():
    nb, text = run_notebook("01_derivation.ipynb")
    # the derived objects are shown as LaTeX
    for obj in (r"M(q) =", r"\bar M", r"\bar C", r"\bar B", r"S_W = S H^{-1}", r"\dot e\,(a)"):
        assert obj in text, obj
    # the claims report is rendered, by derive.pipeline.report.table and as a Markdown table
    assert "claims checked (seed" in text
    for claim in ("eq13", "eq14", "eq16", "prop2", "prop3"):
        assert claim in text, claim
    assert "| `eq13` |" in text
    assert "Status counts:" in text
    assert "shipped claims.json identical to this recomputation:" in text


@pytest.mark.slow
def test_02_section_v():
    nb, text = run_notebook("02_section_v.ipynb")
    # Figs. 3-9, then V vs V_c, torques and the Lyapunov functions, then the variants
    assert n_images(nb) >= 7 + 3 + 2, n_images(nb)
    for fig in ("fig3_x_tracking", "fig6_x_error", "fig9_xy"):
        assert fig in text, fig
    assert "final error [x~ (m), y~ (m), phi~ (rad)]" in text
    assert "| kanayama | axle |" in text and "| printed | com |" in text
    assert "`converged()` =" in text  # the generated commentary


@pytest.mark.slow
def test_03_beyond_the_paper():
    nb, text = run_notebook("03_beyond_the_paper.ipynb")
    assert n_images(nb) >= 4, n_images(nb)
    for heading in (
        "predicted equilibrium",  # d != 0, com vs axle
        "time with Wc rising (s)",  # composite law against (18)
        "tau_max (N m)",  # saturation
        "plant differs by",  # model mismatch
        "v_r in [",  # figure eight
    ):
        assert heading in text, heading
    assert "notebook computed" in text
