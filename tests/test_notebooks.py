"""The notebooks run top to bottom on a real Jupyter kernel (nbclient) and show what they claim.

Each notebook is executed in a fresh ``python3`` kernel, which jupyter_client resolves to
this interpreter's ipykernel (checked by ``test_kernel_is_this_interpreter``), so the
notebooks see the installed ``wmr_sym`` and ``derive`` packages, editable or not.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
NAMES = ("01_derivation.ipynb", "02_section_v.ipynb", "03_beyond_the_paper.ipynb")
TIMEOUT = 300  # s per cell


def execute(nb: nbformat.NotebookNode) -> float:
    """Run ``nb`` in place on a fresh python3 kernel; returns the wall time in seconds.

    Raises nbclient's CellExecutionError when a cell fails.
    """
    client = NotebookClient(
        nb, timeout=TIMEOUT, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
    )
    t0 = time.perf_counter()
    client.execute()
    return time.perf_counter() - t0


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
def test_committed_notebook_is_clean(name):
    """Committed notebooks are valid nbformat 4, outputs stripped, on the python3 kernel."""
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.nbformat == 4
    assert nb.metadata["kernelspec"]["name"] == "python3"
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, (
                f"{name}: outputs not stripped"
            )
            # nothing read from the checkout: the notebooks use the installed packages only
            assert "generated/" not in cell.source and "../" not in cell.source


def run_notebook(name: str) -> tuple[nbformat.NotebookNode, str]:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    seconds = execute(nb)
    errors = [out for out in outputs(nb) if out.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    print(f"{name}: executed in {seconds:.1f} s")
    return nb, output_text(nb)


@pytest.mark.slow  # about 20-25 s: derive_all re-checks every claim of the paper
def test_01_derivation():
    nb, text = run_notebook("01_derivation.ipynb")
    # the derived objects are shown as LaTeX
    for obj in (r"M(q) =", r"\bar M", r"\bar C", r"\bar B", r"S_W = S H^{-1}", r"\dot e\,(a)"):
        assert obj in text, obj
    # the claims report is rendered, by derive.report.table and as a Markdown table
    assert "claims checked in" in text
    for claim in ("eq13", "eq14", "eq16", "prop2", "prop3"):
        assert claim in text, claim
    assert "| `eq13` |" in text
    assert "Status counts:" in text
    assert "shipped claims.json identical to this recomputation:" in text


def test_02_section_v():
    nb, text = run_notebook("02_section_v.ipynb")
    # Figs. 3-9, then V vs V_c, torques and the Lyapunov functions, then the variants
    assert n_images(nb) >= 7 + 3 + 2, n_images(nb)
    for fig in ("fig3_x_tracking", "fig6_x_error", "fig9_xy"):
        assert fig in text, fig
    assert "final error [x~ (m), y~ (m), phi~ (rad)]" in text
    assert "| kanayama | axle |" in text and "| printed | com |" in text
    assert "`converged()` =" in text  # the generated commentary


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
    assert "notebook computed in" in text
