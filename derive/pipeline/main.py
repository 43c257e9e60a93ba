"""The derive pipeline: derivation -> claims report -> export -> ``generated/``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from derive import SEED
from derive.process.collector import collector_paused
from derive.process.forking import fork_context

# derive.export.export and derive.model.robot import CasADi and SymPy: each function imports what it
# needs, so that building the command line (``wmr-sym derive --help``) stays light.

#: The files this copy of derive ships beside it: ``generated/`` beside ``derive/`` in a
#: checkout; installed from the wheel (package ``wmr_sym._derive``), the
#: ``wmr_sym/generated`` folder the runtime reads. Where derive writes by default is
#: :func:`default_out`'s answer (the checkout the command runs in).
GENERATED = Path(__file__).resolve().parents[2] / "generated"
ROBOTS = "robots"  # built-in robots other than the paper's: generated/robots/NAME/


def checkout_root(start: Path) -> Path | None:
    """The wmr-sym checkout holding ``start`` (``start`` or a parent with wmr-sym's
    pyproject.toml, derive/ and generated/), or None: where ``wmr-sym derive`` writes by
    default, whichever copy of derive (the checkout's, or an installed one) runs."""
    import tomllib

    for folder in (start, *start.parents):
        project = folder / "pyproject.toml"
        if not (project.is_file() and (folder / "derive").is_dir()):
            continue
        if not (folder / "generated").is_dir():
            continue
        try:
            name = tomllib.loads(project.read_text()).get("project", {}).get("name")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            continue
        if name == "wmr-sym":
            return folder
    return None


def default_out(check: bool) -> tuple[Path | None, str | None]:
    """``--out``'s default, or why there is none: the generated/ of the checkout the command
    runs in (the current folder or a parent); outside a checkout ``--check`` checks the
    files this derive package ships beside it (the ones ``wmr_sym.load`` reads), and
    writing needs ``--out`` (an install's files are rewritten only when named)."""
    root = checkout_root(Path.cwd().resolve())
    if root is not None:
        return root / "generated", None
    if check:
        return GENERATED, None
    return None, (
        "not in a wmr-sym checkout (no pyproject.toml of wmr-sym with derive/ and generated/ "
        f"here or above): give --out DIR (the files wmr_sym.load reads: --out {GENERATED})"
    )


def claims_text(claims: list) -> str:
    """generated/claims.json: the report, as `wmr-sym verify --json` prints it."""
    from derive.export.export import HEADER
    from derive.proof.precise import DATA_DIGITS

    # data_digits: each number of a claim's ``data`` is computed at derive.proof.precise's working
    # precision and written to this many significant digits, the same on every machine
    doc = {
        "header": HEADER,
        "seed": SEED,
        "data_digits": DATA_DIGITS,
        "claims": [c.as_dict() for c in claims],
    }
    return json.dumps(doc, indent=2) + "\n"


def robot_manifest(model) -> dict:
    """The manifest's ``robot`` entry: name, description, and the parameters in calling order."""
    rb = model.robot
    return {
        "name": rb.name,
        "description": rb.description,
        "wheel_spin": rb.spin is not None,
        "payloads": len(rb.payloads),
        **(
            {}
            if rb.combined is None
            else {
                "combined_payload": {
                    "mass": rb.combined.mass,
                    "ahead": rb.combined.ahead,
                    "left": rb.combined.left,
                    "inertia": rb.combined.inertia,
                    "of": rb.combined_count,
                }
            }
        ),
        **({} if not rb.limits else {"limits": dict(rb.limits)}),
        **({} if not rb.gains else {"gains": dict(rb.gains)}),
        "parameters": [q.row() for q in rb.params],
    }


def robot_tree(
    robot_file: str | None = None, seed: int = SEED, package: bool = False, jobs: int = 1
) -> dict[str, str]:
    """Every file derive writes for one robot (relative path -> text), computed in memory.

    ``package``: add the ``__init__.py`` that makes generated/ the package wmr_sym.generated;
    ``jobs``: processes (:func:`derive.pipeline.pipeline.derive_all`; the files do not depend on it).
    """
    from derive.export.export import header, manifest_text
    from derive.pipeline.pipeline import derive_all

    if robot_file is not None:  # a [[wheel]] list: derive.wheels (class, S^T M S, export)
        from derive.wheels.export import tree
        from derive.wheels.spec import document, is_wheel_list, read_wheeled

        if is_wheel_list(document(robot_file)):
            return tree(read_wheeled(robot_file))
    result = derive_all(seed, robot_file, jobs)
    files = dict(result.files)
    if package:
        files["__init__.py"] = header(
            "#", ["Package marker so the generated files ship in the wheel."]
        )
    files["claims.json"] = claims_text(result.claims)
    if robot_file is None:  # the paper's tree: what verify --objects / --symbols read
        from derive.pipeline.listing import VOCABULARY_FILE, vocabulary_text

        files[VOCABULARY_FILE] = vocabulary_text()
    files.update(result.extra_files)
    hashed = {k: v for k, v in files.items() if not k.endswith(".casadi")}
    files["manifest.json"] = manifest_text(result.entries, hashed, robot_manifest(result.model))
    return files


def _bar(items, total: int, show: bool):
    """``items``, with a progress bar on stderr when ``show`` (one step per robot)."""
    if not show:
        return items
    from tqdm import tqdm

    return tqdm(items, total=total, desc="derive", unit="robot", file=sys.stderr, leave=False)


def robot_key(robot_file: str | None, seed: int, package: bool) -> str:
    """The cache entry of one robot's tree: the robot's document after ``base`` (a built-in
    robot's file is part of the source digest already), its path, the seed, ``package``."""
    from derive.model.robot import robot_document
    from derive.pipeline.cache import key

    doc = "" if robot_file is None else json.dumps(robot_document(robot_file), sort_keys=True)
    return key("robot", str(robot_file), doc, str(seed), str(package))


def cached_robot_tree(
    robot_file: str | None = None,
    seed: int = SEED,
    package: bool = False,
    use_cache: bool = True,
    jobs: int = 1,
) -> dict[str, str]:
    """:func:`robot_tree`, from the content-addressed cache (:mod:`derive.pipeline.cache`) when
    ``use_cache`` and an entry exists (``jobs`` is not part of the key)."""
    from derive.pipeline.cache import cached

    if not use_cache:
        return robot_tree(robot_file, seed, package, jobs)
    name = robot_key(robot_file, seed, package)
    return cached(name, lambda: robot_tree(robot_file, seed, package, jobs))


def _robot_tree_job(job: tuple[str | None, int, bool, bool, int]) -> dict[str, str]:
    return cached_robot_tree(*job)


def build_tree(
    seed: int = SEED, jobs: int = 1, use_cache: bool = False, progress: bool = False
) -> dict[str, str]:
    """Every file of ``generated/``: the paper's robot at the top, each other built-in robot
    (the wheel-list ones too) in ``robots/NAME/``. ``jobs`` > 1 derives the robots in that
    many processes (each robot's files do not depend on the others'), forked after the
    modules they need are imported: the paper's in one (its claims in ``jobs`` - 1), the
    others in the rest; ``use_cache`` reads the derive cache first (only the robots it
    misses are derived) and fills it; ``progress``: a bar on stderr, one step per robot
    derived."""
    from derive.model.robot import builtin_robots
    from derive.wheels.spec import wheel_list_robots

    # the two-wheel robots, then those that list their wheels (derive.wheels: one per class)
    others = builtin_robots()[1:] + wheel_list_robots()
    names: list[str | None] = [None, *others]
    trees: list[dict[str, str] | None] = [None] * len(names)
    if use_cache:  # the cached trees first, here: a warm run forks and imports nothing
        from derive.pipeline.cache import load

        trees = [load(robot_key(n, seed, n is None)) for n in names]
    todo = [i for i, tree in enumerate(trees) if tree is None]
    # the paper's robot, the longest, in one process and the other robots in the other(s):
    # disjoint shares, none repeating another's setup (splitting the paper's claims over
    # processes costs CPU: each re-derives what they share); with more than 2 processes the
    # paper's claims take all but one (the other robots' share), alone all of them
    paper_jobs = max(1, jobs - 1) if len(todo) > 1 else jobs
    work = [
        (names[i], seed, names[i] is None, use_cache, paper_jobs if names[i] is None else 1)
        for i in todo
    ]
    ctx = fork_context() if jobs > 1 and len(work) > 1 else None
    if ctx is not None:
        import concurrent.futures as cfut

        from derive.pipeline.pipeline import import_for_robots

        import_for_robots()  # once here: the forked workers inherit the modules
        with cfut.ProcessPoolExecutor(min(jobs, len(work)), mp_context=ctx) as pool:
            # read in order, never cancelled: pool.map's iterator cancels the queued trees on
            # Ctrl-C while the pool's manager thread, seeing its workers gone, marks them
            # broken, and CPython before 3.12 then prints that thread's InvalidStateError
            # traceback (gh-107219); the workers end on SIGINT, so the pool ends with them
            futures = [pool.submit(_robot_tree_job, job) for job in work]
            done = list(_bar((f.result() for f in futures), len(work), progress))
    else:
        done = list(_bar(map(_robot_tree_job, work), len(work), progress))
    for i, tree in zip(todo, done, strict=True):
        trees[i] = tree
    files = dict(trees[0])
    for name, sub in zip(others, trees[1:], strict=True):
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


def regenerated(files: dict[str, str]) -> dict[str, str]:
    """The tree as ``--check`` compares it: each file as written (UTF-8, :func:`write_tree`)
    and read back as text (the locale's encoding, universal newlines). Where that round trip
    is the identity (a UTF-8 locale, no carriage return in any text, every path a plain
    relative one, none a folder of another, "/" the separator), ``files`` themselves; else
    through a temporary folder, as written."""
    import locale

    utf8 = locale.getpreferredencoding(False).lower().replace("-", "") == "utf8"
    if utf8 and os.sep == "/" and os.altsep is None:
        folders = {rel.rsplit("/", 1)[0] for rel in files if "/" in rel}
        folders |= {f.rsplit("/", i)[0] for f in list(folders) for i in range(f.count("/") + 1)}
        if folders.isdisjoint(files) and all(
            _plain_path(rel) and "\r" not in text for rel, text in files.items()
        ):
            return dict(files)
    from derive.export.export import write_tree

    with tempfile.TemporaryDirectory() as tmp:
        write_tree(Path(tmp), files)  # regenerate into a temporary folder, then compare
        return {str(p.relative_to(tmp)): p.read_text() for p in Path(tmp).rglob("*") if p.is_file()}


def _plain_path(rel: str) -> bool:
    """A relative path that names itself: no empty, ``.`` or ``..`` part, not absolute."""
    parts = rel.split("/")
    return bool(rel) and not rel.startswith("/") and all(p not in ("", ".", "..") for p in parts)


def _command() -> str:
    from derive import COMMAND

    return COMMAND


def _is_generated(path: Path) -> bool:
    """Only files derive wrote (its header near the top) are ever deleted."""
    from derive.export.export import HEADER

    try:
        return HEADER in path.read_bytes()[:400].decode(errors="replace")
    except OSError:
        return False


def _check_out(out: Path) -> str | None:
    """Why ``out`` cannot receive the files (checked before any derivation), or None.

    Refuses a file, a path under a file, a folder whose parent does not exist, and any
    place where a file cannot actually be created: the test is a probe folder made and
    removed there (``os.access`` says yes to root in a read-only folder and in ``/proc``)."""
    if out.exists() and not out.is_dir():
        return f"--out {out}: exists and is not a folder"
    parent = out if out.is_dir() else out.parent
    anc = parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        return f"--out {out}: {anc} is a file, not a folder"
    if not parent.is_dir():
        return f"--out {out}: the folder {parent} does not exist"
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".derive-probe-", dir=parent))
    except OSError as exc:
        return f"--out {out}: cannot write in {parent} ({exc.strerror or exc})"
    return None


def default_jobs() -> int:
    """Processes for the built-in robots: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def parser() -> argparse.ArgumentParser:
    """The arguments of ``wmr-sym derive`` and ``python -m derive`` (one definition)."""
    ap = argparse.ArgumentParser(prog=_command(), description=__doc__)
    add_arguments(ap)
    return ap


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """Add derive's flags to ``ap``."""
    ap.add_argument(
        "--check", action="store_true", help="fail if the output folder is stale; write nothing"
    )
    ap.add_argument(
        "--robot",
        metavar="FILE",
        help="derive this robot file (TOML) or built-in robot only; needs --out",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: generated/ of the checkout the command runs in; "
        "outside a checkout --out is needed, but --check checks the installed files)",
    )
    ap.add_argument("--report", action="store_true", help="print the claims report table")
    ap.add_argument(
        "--no-cache",
        action="store_true",
        help="derive everything afresh: neither read nor fill the derive cache "
        "($XDG_CACHE_HOME/wmr-sym/derive)",
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="processes (default: the number of cores): the built-in robots, the model's "
        "entries, the exports beside the claims; the files do not depend on it",
    )
    ap.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no progress bar)"
    )
    ap.set_defaults(
        prog=ap.prog
    )  # names the command in messages: python -m derive or wmr-sym derive


def main(argv: list[str] | None = None) -> int:
    """``python -m derive``: :func:`run`; Ctrl-C is one line and exit 130, no traceback
    (the forked workers end quietly, :mod:`derive.process.forking`)."""
    args = parser().parse_args(argv)
    try:
        return run(args)
    except KeyboardInterrupt:
        print(f"{args.prog}: interrupted", file=sys.stderr)
        return 130


def run(args: argparse.Namespace) -> int:
    """Derive, then write or check (``args`` as :func:`add_arguments` defines them)."""
    say = (lambda *a: None) if args.quiet else print
    if args.robot is not None and args.out is None:
        print(f"{args.prog}: --robot {args.robot} needs --out DIR", file=sys.stderr)
        return 2
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        print(f"{args.prog}: --jobs {args.jobs}: must be at least 1", file=sys.stderr)
        return 2
    out, problem = (args.out, None) if args.out is not None else default_out(args.check)
    if problem is None:
        problem = None if args.check else _check_out(out)
    if problem is None and args.check and not out.is_dir():
        problem = f"--out {out}: no such folder to check"
    if problem:
        print(f"{args.prog}: {problem}", file=sys.stderr)
        return 2
    use_cache = not args.no_cache
    t0 = time.perf_counter()
    # a bounded job of acyclic SymPy nodes (see the module): the imports too, SymPy's and
    # CasADi's, whose objects live as long as the process (collections during them freed
    # nothing and cost 11 % of their CPU: 12 interleaved pairs of ``import sympy, casadi``)
    with collector_paused():
        from derive.export.export import write_tree
        from derive.model.robot import RobotFileError

        try:
            if args.robot is None:
                show = not args.quiet and sys.stderr.isatty()
                files = build_tree(jobs=jobs, use_cache=use_cache, progress=show)
            else:
                files = cached_robot_tree(args.robot, use_cache=use_cache, jobs=jobs)
        except RobotFileError as exc:
            print(f"{args.prog}: {exc}", file=sys.stderr)
            return 2
    if args.check:
        problems = diff_tree(regenerated(files), out)
        if problems:
            again = args.prog + ("" if args.out is None else f" --out {args.out}")
            again += "" if args.robot is None else f" --robot {args.robot}"
            print(f"{out} is stale ({len(problems)} files); run: {again}", file=sys.stderr)
            print("\n".join("  " + p for p in problems), file=sys.stderr)
            return 1
        say(f"{out} is up to date ({len(files)} files, {time.perf_counter() - t0:.1f} s)")
        return 0
    try:
        if out.is_dir():
            for rel in diff_tree(files, out):
                if rel.startswith("extra:") and _is_generated(out / rel.split(None, 1)[1]):
                    (out / rel.split(None, 1)[1]).unlink()
        write_tree(out, files)
    except OSError as exc:  # a disk that filled up on the way, a folder made read-only
        where = exc.filename or out
        why = exc.strerror or exc
        print(f"{args.prog}: --out {out}: cannot write {where} ({why})", file=sys.stderr)
        return 2
    say(f"wrote {len(files)} files to {out} in {time.perf_counter() - t0:.1f} s")
    if args.report:
        from derive.pipeline.report import table

        print(table(json.loads(files["claims.json"])["claims"]))
    return 0
