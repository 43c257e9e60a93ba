"""Execute the notebooks on a fresh python3 kernel and save them with their outputs.

    python notebooks/execute.py            # all three, written in place
    python notebooks/execute.py --check    # execute, fail if the outputs differ from the files

The outputs are deterministic (seeded, no timings, no temporary paths, no timing metadata),
so a re-run rewrites the same bytes unless the results changed. Needs nbclient and
ipykernel (the test or notebooks extras). ``tests/test_notebooks.py`` uses :func:`execute`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
NAMES = ("01_derivation.ipynb", "02_section_v.ipynb", "03_beyond_the_paper.ipynb")
TIMEOUT = 300  # s per cell


def execute(nb: nbformat.NotebookNode) -> float:
    """Run ``nb`` in place on a fresh python3 kernel; returns the wall time in seconds.

    Raises nbclient's CellExecutionError when a cell fails. No timing metadata is kept.
    """
    client = NotebookClient(
        nb,
        timeout=TIMEOUT,
        kernel_name="python3",
        record_timing=False,
        resources={"metadata": {"path": str(ROOT)}},
    )
    t0 = time.perf_counter()
    client.execute()
    normalize(nb)
    return time.perf_counter() - t0


def normalize(nb: nbformat.NotebookNode) -> None:
    """Drop what varies between runs and machines from the notebook's metadata."""
    nb.metadata.pop("widgets", None)
    info = nb.metadata.get("language_info", {})
    info.pop("version", None)  # the interpreter's patch version
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type == "code":
            cell.outputs = coalesce_streams(cell.outputs)


def coalesce_streams(outputs: list) -> list:
    """Merge consecutive stdout (stderr) chunks: how the kernel splits them varies by run."""
    merged: list = []
    for out in outputs:
        prev = merged[-1] if merged else None
        if (
            out.get("output_type") == "stream"
            and prev is not None
            and prev.get("output_type") == "stream"
            and prev.get("name") == out.get("name")
        ):
            prev["text"] = prev["text"] + out["text"]
        else:
            merged.append(out)
    return merged


def outputs_of(nb: nbformat.NotebookNode) -> list:
    return [cell.get("outputs", []) for cell in nb.cells if cell.cell_type == "code"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("names", nargs="*", default=list(NAMES))
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    stale = []
    for name in args.names:
        path = HERE / name
        nb = nbformat.read(path, as_version=4)
        committed = outputs_of(nb)
        seconds = execute(nb)
        print(f"{name}: executed in {seconds:.1f} s")
        if args.check:
            if outputs_of(nb) != committed:
                stale.append(name)
        else:
            nbformat.write(nb, path)
    if stale:
        print(f"outputs differ: {', '.join(stale)}; rerun python notebooks/execute.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
