"""The derive pipeline: derivation -> claims report -> export -> ``generated/``."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from derive.export import HEADER, build_functions, header, manifest_text, write_tree

GENERATED = Path(__file__).resolve().parent.parent / "generated"
SEED = 20240513  # seeds every numeric second opinion of the claims report


def claims_text(claims: list) -> str:
    """generated/claims.json: the report, as `wmr-sym verify --json` prints it."""
    doc = {"header": HEADER, "seed": SEED, "claims": [c.as_dict() for c in claims]}
    return json.dumps(doc, indent=2) + "\n"


def build_tree(seed: int = SEED) -> dict[str, str]:
    """Every file of ``generated/`` (relative path -> text), computed in memory."""
    from derive.pipeline import derive_all

    result = derive_all(seed)
    files, entries = build_functions(result.specs)
    files["__init__.py"] = header("#", ["Package marker so the generated files ship in the wheel."])
    files["claims.json"] = claims_text(result.claims)
    files.update(result.extra_files)
    hashed = {k: v for k, v in files.items() if not k.endswith(".casadi")}
    files["manifest.json"] = manifest_text(entries, hashed)
    return files


def diff_tree(expected: dict[str, str], root: Path) -> list[str]:
    """Lines describing how ``root`` differs from the expected tree (empty when current)."""
    on_disk = {
        str(p.relative_to(root)): p
        for p in root.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    out = []
    for rel in sorted(set(expected) | set(on_disk)):
        if rel not in on_disk:
            out.append(f"missing: {rel}")
        elif rel not in expected:
            out.append(f"extra:   {rel}")
        elif on_disk[rel].read_bytes() != expected[rel].encode():
            out.append(f"stale:   {rel}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    ap.add_argument(
        "--check", action="store_true", help="fail if generated/ is stale; write nothing"
    )
    ap.add_argument(
        "--out", type=Path, default=GENERATED, help="output folder (default: generated/)"
    )
    ap.add_argument("--report", action="store_true", help="print the claims report table")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    files = build_tree()
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            write_tree(Path(tmp), files)  # regenerate into a temporary folder, then compare
            regenerated = {
                str(p.relative_to(tmp)): p.read_text() for p in Path(tmp).rglob("*") if p.is_file()
            }
        problems = diff_tree(regenerated, args.out)
        if problems:
            print(
                f"generated/ is stale ({len(problems)} files); run: python -m derive",
                file=sys.stderr,
            )
            print("\n".join("  " + p for p in problems), file=sys.stderr)
            return 1
        print(f"generated/ is up to date ({len(files)} files, {time.perf_counter() - t0:.1f} s)")
        return 0
    for rel in diff_tree(files, args.out):
        if rel.startswith("extra:"):
            (args.out / rel.split(None, 1)[1]).unlink()
    write_tree(args.out, files)
    print(f"wrote {len(files)} files to {args.out} in {time.perf_counter() - t0:.1f} s")
    if args.report:
        from derive.report import table

        print(table(json.loads(files["claims.json"])["claims"]))
    return 0
