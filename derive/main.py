"""The derive pipeline: derivation -> claims report -> export -> ``generated/``."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from derive.export import HEADER, build_functions, header, manifest_text, write_tree
from derive.robot import RobotFileError, builtin_robots

#: Where derive writes: ``generated/`` beside ``derive/`` in a checkout; installed from the
#: wheel (package ``wmr_sym._derive``), the ``wmr_sym/generated`` folder the runtime reads.
GENERATED = Path(__file__).resolve().parent.parent / "generated"
ROBOTS = "robots"  # built-in robots other than the paper's: generated/robots/NAME/
SEED = 20240513  # seeds every numeric second opinion of the claims report


def claims_text(claims: list) -> str:
    """generated/claims.json: the report, as `wmr-sym verify --json` prints it."""
    doc = {"header": HEADER, "seed": SEED, "claims": [c.as_dict() for c in claims]}
    return json.dumps(doc, indent=2) + "\n"


def robot_manifest(model) -> dict:
    """The manifest's ``robot`` entry: name, description, and the parameters in calling order."""
    rb = model.robot
    return {
        "name": rb.name,
        "description": rb.description,
        "wheel_spin": rb.spin is not None,
        "payloads": len(rb.payloads),
        "parameters": [
            {
                "name": q.name,
                "default": q.default,
                "unit": q.unit,
                "field": q.field,
                "doc": q.doc,
                "check": q.check,
            }
            for q in rb.params
        ],
    }


def robot_tree(
    robot_file: str | None = None, seed: int = SEED, package: bool = False
) -> dict[str, str]:
    """Every file derive writes for one robot (relative path -> text), computed in memory.

    ``package``: add the ``__init__.py`` that makes generated/ the package wmr_sym.generated.
    """
    from derive.functions import io_entries
    from derive.pipeline import derive_all

    result = derive_all(seed, robot_file)
    units = {q.name: q.unit for q in result.model.robot.params}
    files, entries = build_functions(result.specs, lambda spec: io_entries(spec, units))
    if package:
        files["__init__.py"] = header(
            "#", ["Package marker so the generated files ship in the wheel."]
        )
    files["claims.json"] = claims_text(result.claims)
    files.update(result.extra_files)
    hashed = {k: v for k, v in files.items() if not k.endswith(".casadi")}
    files["manifest.json"] = manifest_text(entries, hashed, robot_manifest(result.model))
    return files


def build_tree(seed: int = SEED) -> dict[str, str]:
    """Every file of ``generated/``: the paper's robot at the top, each other built-in robot
    in ``robots/NAME/``."""
    files = robot_tree(None, seed, package=True)
    for name in builtin_robots()[1:]:
        sub = robot_tree(name, seed)
        files.update({f"{ROBOTS}/{name}/{rel}": text for rel, text in sub.items()})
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


def _command() -> str:
    from derive import COMMAND

    return COMMAND


def _is_generated(path: Path) -> bool:
    """Only files derive wrote (its header near the top) are ever deleted."""
    try:
        return HEADER in path.read_bytes()[:400].decode(errors="replace")
    except OSError:
        return False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=_command(), description=__doc__)
    ap.add_argument(
        "--check", action="store_true", help="fail if the output folder is stale; write nothing"
    )
    ap.add_argument(
        "--robot",
        metavar="FILE",
        help="derive this robot file (TOML) or built-in robot only; needs --out",
    )
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: generated/)")
    ap.add_argument("--report", action="store_true", help="print the claims report table")
    args = ap.parse_args(argv)
    if args.robot is not None and args.out is None:
        print(f"{_command()}: --robot {args.robot} needs --out DIR", file=sys.stderr)
        return 2
    out = GENERATED if args.out is None else args.out
    t0 = time.perf_counter()
    try:
        files = build_tree() if args.robot is None else robot_tree(args.robot)
    except RobotFileError as exc:
        print(f"{_command()}: {exc}", file=sys.stderr)
        return 2
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            write_tree(Path(tmp), files)  # regenerate into a temporary folder, then compare
            regenerated = {
                str(p.relative_to(tmp)): p.read_text() for p in Path(tmp).rglob("*") if p.is_file()
            }
        problems = diff_tree(regenerated, out)
        if problems:
            again = _command() + ("" if args.out is None else f" --out {args.out}")
            again += "" if args.robot is None else f" --robot {args.robot}"
            print(f"{out} is stale ({len(problems)} files); run: {again}", file=sys.stderr)
            print("\n".join("  " + p for p in problems), file=sys.stderr)
            return 1
        print(f"{out} is up to date ({len(files)} files, {time.perf_counter() - t0:.1f} s)")
        return 0
    if out.exists() and not out.is_dir():
        print(f"{_command()}: --out {out}: not a folder", file=sys.stderr)
        return 2
    if out.is_dir():
        for rel in diff_tree(files, out):
            if rel.startswith("extra:") and _is_generated(out / rel.split(None, 1)[1]):
                (out / rel.split(None, 1)[1]).unlink()
    write_tree(out, files)
    print(f"wrote {len(files)} files to {out} in {time.perf_counter() - t0:.1f} s")
    if args.report:
        from derive.report import table

        print(table(json.loads(files["claims.json"])["claims"]))
    return 0
