"""Copy the figures ``wmr-sym paper`` makes into ``docs/_static/figures/`` (committed), or,
with ``--check``, fail when the committed ones differ from what the command makes now.

    python docs/figures.py           # run wmr-sym paper into a temporary folder, copy
    python docs/figures.py --check   # the same, compare byte for byte (exit 1 if stale)

The figures are deterministic: two runs of ``wmr-sym paper`` on one machine write the same
bytes (matplotlib's Agg backend, seeded runs, no timestamps in the PNGs); another
matplotlib or FreeType release may draw other pixels, hence committed files rather than a
build step (the build stays well under a minute and needs no simulation).
"""

from __future__ import annotations

import argparse
import filecmp
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "_static" / "figures"
#: file written by ``wmr-sym paper --out DIR`` (relative to DIR) -> name in _static/figures
FIGURES = {
    "fig3_x_tracking.png": "fig3_x_tracking.png",
    "fig6_x_error.png": "fig6_x_error.png",
    "fig8_phi_error.png": "fig8_phi_error.png",
    "fig9_xy.png": "fig9_xy.png",
    "printed_law/fig9_xy.png": "printed_law_fig9_xy.png",
    "printed_law/fig8_phi_error.png": "printed_law_fig8_phi_error.png",
    "variants_xy.png": "variants_xy.png",
    "variants_error_norm.png": "variants_error_norm.png",
    "torques.png": "torques.png",
    "lyapunov.png": "lyapunov.png",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare, do not copy")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "wmr_sym.app.cli", "paper", "--out", tmp]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        stale = []
        for src, dst in FIGURES.items():
            made, kept = Path(tmp) / src, OUT / dst
            if args.check:
                if not kept.is_file() or not filecmp.cmp(made, kept, shallow=False):
                    stale.append(dst)
            else:
                OUT.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(made, kept)
    if stale:
        print(f"stale: {', '.join(stale)} (run python docs/figures.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
