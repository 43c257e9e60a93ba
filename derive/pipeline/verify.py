"""What `wmr-sym verify` computes: claims reports, the vocabulary, and the mutation score.

This is the tool layer that needs SymPy at run time; the command line (``wmr_sym.app.cli``)
parses arguments and calls these functions, which return data or text.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from derive import SEED, STATUSES  # noqa: F401 (STATUSES: the CLI's --fail-on reads it here)
from derive.pipeline.listing import VOCABULARY_FILE, object_rows, symbol_rows
from derive.pipeline.main import default_jobs  # noqa: F401 (the CLI's --jobs default reads it here)
from derive.process.collector import collector_paused
from derive.process.forking import fork_context

if TYPE_CHECKING:
    from derive.proof.claimfile import ClaimFile
    from derive.proof.compare import Claim

# The derivation's modules (and SymPy) are imported by the functions that need them, so a
# warm report (read from the derive cache) imports none of them.


def claim_files(paths: Sequence[str | Path], with_paper: bool) -> list[ClaimFile]:
    """The files a report checks: the user's (alone), the paper's first with ``with_paper``,
    and the paper's alone when no file is given."""
    from derive.proof.claimfile import paper_claims, read_claims_file

    files = [read_claims_file(p) for p in paths]
    if with_paper or not files:
        files.insert(0, paper_claims())
    return files


def error_system(robot: str) -> Any:
    """A robot's derived error system, for ``system_rates`` claims
    (:func:`derive.wheels.control.error_system`, imported when a claim asks for one)."""
    from derive.wheels.control import error_system as derive_it

    return derive_it(robot)


@collector_paused()  # a bounded job of acyclic SymPy nodes: see its module
def report(
    paths: Sequence[str | Path] = (),
    with_paper: bool = False,
    seed: int = SEED,
    claim_timeout: float | None = None,
    progress: bool = False,
    jobs: int = 1,
) -> list[Claim]:
    """Check the claims of ``paths`` (and/or the paper's) against the derivation
    (``claim_timeout``: seconds one claim may take; past it the claim reads undecided;
    ``progress``: a bar on stderr, one step per claim; ``jobs``: processes checking claims
    at once, the same report whatever their number)."""
    from derive.checker.checker import check_files
    from derive.model.model import derive_model
    from derive.pipeline.pipeline import paper_objects

    def derived():
        model = derive_model()
        return model, paper_objects(model)

    files = claim_files(paths, with_paper)
    if not progress:
        return check_files(*derived(), files, seed, claim_timeout, None, jobs, error_system)
    from tqdm import tqdm

    total = sum(len(cf.claims) for cf in files)
    with tqdm(total=total, unit="claim", desc="verify", file=sys.stderr, leave=False) as bar:
        bar.set_postfix_str("deriving the model")
        model, ctrl = derived()

        def step(claim_id: str) -> None:
            bar.set_postfix_str(claim_id)
            bar.update()

        return check_files(model, ctrl, files, seed, claim_timeout, step, jobs, error_system)


def report_rows(
    paths: Sequence[str | Path] = (),
    with_paper: bool = False,
    seed: int = SEED,
    use_cache: bool = True,
    claim_timeout: float | None = None,
    progress: bool = False,
    jobs: int = 1,
) -> list[dict[str, Any]]:
    """:func:`report` as rows (``Claim.as_dict``), from the derive cache (:mod:`derive.pipeline.cache`)
    when the derive sources, the claims files' bytes and the seed are those of an earlier run
    (``jobs`` is not part of the key: the report does not depend on it)."""
    from derive.pipeline.cache import cached, key

    def compute() -> list[dict[str, Any]]:
        claims = report(paths, with_paper, seed, claim_timeout, progress, jobs)
        return [c.as_dict() for c in claims]

    try:
        contents = [part for p in paths for part in (str(p), Path(p).read_bytes())]
    except OSError:  # report() names the unreadable file in one line
        return compute()
    name = key("verify", str(with_paper), str(seed), str(claim_timeout), *contents)
    return cached(name, compute, enabled=use_cache)


def user_errors() -> tuple[type[Exception], ...]:
    """The exceptions that mean a bad claims file or seed (one line each), not a bug."""
    from derive.checker.checker import ClaimCheckError
    from derive.proof.claimfile import ClaimFileError
    from derive.proof.reader import ExpressionError

    return (ClaimFileError, ExpressionError, ClaimCheckError)


def objects(use_cache: bool = False) -> list[dict[str, str]]:
    """The derived objects a claim's ``object`` may name, with shapes and meaning: as derive
    wrote them to ``generated/vocabulary.json`` (``use_cache``, the default of the CLI), else
    derived afresh."""
    return _written("objects") if use_cache else object_rows()


def _written(kind: str) -> list[dict[str, str]]:
    """``kind`` ('objects' or 'symbols') from the vocabulary derive wrote; derived (and kept
    in the derive cache) when that file is missing or unreadable."""
    import json

    from derive.pipeline.main import GENERATED

    try:
        return json.loads((GENERATED / VOCABULARY_FILE).read_text(encoding="utf-8"))[kind]
    except (OSError, ValueError, KeyError, TypeError):
        from derive.pipeline.cache import cached, key

        return cached(key(kind), object_rows if kind == "objects" else symbol_rows, enabled=True)


def symbols(use_cache: bool = False) -> list[dict[str, str]]:
    """The symbol and vector names a claim's strings may use (as derive wrote them with
    ``use_cache``, else from the vocabulary module)."""
    return _written("symbols") if use_cache else symbol_rows()


def table(rows: list[dict[str, str]], columns: Sequence[str]) -> str:
    """Rows as an aligned text table (no column is cut)."""
    widths = [max(len(c), *(len(str(r[c])) for r in rows)) for c in columns]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    for r in rows:
        lines.append(
            "  ".join(str(r[c]).ljust(w) for c, w in zip(columns, widths, strict=True)).rstrip()
        )
    return "\n".join(lines)


#: CPU seconds one check of the mutation run may take (the mutant's own, a dependent's, the
#: oracle): past it the check reads "timed out after N s" and the mutant is not judged.
#: Counted in CPU time, so the score does not depend on the machine's load.
MUTANT_TIMEOUT = 60.0


#: What the mutation run's processes share, made once before they fork: the claims file,
#: the paper's baseline report and the checker (with the derivation).
_RUN: dict[str, Any] = {}


def _prepare(
    seed: int, timeout: float | None, paths: Sequence[str | Path] = (), with_paper: bool = False
) -> None:
    from derive.checker.checker import Checker, check_files
    from derive.model.control import derive_control
    from derive.model.model import derive_model

    model, ctrl = derive_model(), derive_control()
    files = claim_files(paths, with_paper)
    baselines = [
        {c.id: c for c in check_files(model, ctrl, [cf], seed, systems=error_system)}
        for cf in files
    ]
    checker = Checker(
        model, ctrl, seed, claim_timeout=timeout, timeout_cpu=True, systems=error_system
    )
    _RUN.update(files=files, baselines=baselines, checker=checker, seed=seed)


def _judge_task(task: tuple[int, str, int, bool]) -> tuple[int, str, list, list, float]:
    """One claim's mutants of file ``k`` (``every``, ``with_dependents`` as in
    :func:`mutation_report`), or the file's reads when the id is "reads":
    (k, id, outcomes, reads, CPU seconds)."""
    from derive.checker.mutation import reads, run_mutants

    k, cid, every, with_dependents = task
    t0 = time.process_time()
    checker, seed = _RUN["checker"], _RUN["seed"]
    cf, baseline = _RUN["files"][k], _RUN["baselines"][k]
    if cid == "reads":
        return k, cid, [], reads(checker, cf, baseline), time.process_time() - t0
    outcomes = run_mutants(
        checker, cf, baseline, seed, only=[cid], every=every, with_dependents=with_dependents
    )
    return k, cid, outcomes, [], time.process_time() - t0


def mutation_report(
    seed: int = SEED,
    workers: int = 1,
    every: int = 1,
    with_dependents: bool = True,
    timeout: float | None = MUTANT_TIMEOUT,
    progress: Callable[[str, list, float], None] | None = None,
    paths: Sequence[str | Path] = (),
    with_paper: bool = False,
) -> dict[str, Any]:
    """Mutants of the paper's claims file (or of the files ``paths``, the paper's first with
    ``with_paper``, as :func:`claim_files` picks them): the score, the exceptions, and what
    reads what.

    One task per claim with mutants (:func:`derive.checker.mutation.judged_mutants`; and one per file
    for the reads), the costliest first (mutants times the claims checked again with each),
    handed to ``workers`` forked processes as each frees up (the result is the same for any
    number); ``every`` = k > 1 judges a deterministic sample (every k-th mutant per string
    and operator, at least one each; see :func:`derive.checker.mutation.mutants_of`); with
    ``with_dependents`` the claims that read or cite a mutated form are checked again too,
    and any check that stopped on an exception is listed; ``timeout``: CPU seconds one check
    may take (None: no limit), past which it is named and its mutant not judged;
    ``progress(id, outcomes, CPU seconds)`` is called as each task ends."""
    from derive.checker.mutation import apply, dependents, judged_mutants, owners, score

    _prepare(seed, timeout, paths, with_paper)
    files = _RUN["files"]
    tasks = []
    for k, cf in enumerate(files):
        owner = owners(cf)

        def cost(entry, cf=cf, owner=owner) -> int:
            ms = judged_mutants(entry, cf, owner, every)
            if not with_dependents:
                return len(ms)
            return sum(1 + len(dependents(apply(cf, m)[0], m)) for m in ms)

        costs = {c.id: cost(c) for c in cf.claims}
        claims = [c for c in cf.claims if costs[c.id]]
        tasks += [(k, c.id, every, with_dependents, costs[c.id]) for c in claims]
        tasks.append((k, "reads", every, with_dependents, 0))
    tasks = [t[:4] for t in sorted(tasks, key=lambda t: -t[4])]  # stable: reads last
    ctx = fork_context() if workers > 1 else None
    if ctx is None:
        parts = map(_judge_task, tasks)
        pool = None
    else:
        pool = ctx.Pool(workers)
        parts = pool.imap_unordered(_judge_task, tasks)
    outcomes, pairs = [], []
    try:
        for k, cid, outs, part, cpu in parts:
            outcomes += [(k, o) for o in outs]
            pairs += part
            if progress is not None:
                progress(cid, outs, cpu)
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
    order = {(k, c.id): i for k, cf in enumerate(files) for i, c in enumerate(cf.claims)}
    # stable: each claim's in order, the files in order
    outcomes.sort(key=lambda ko: (ko[0], order[ko[0], ko[1].mutant.claim_id]))
    result = score([o for _, o in outcomes])
    result["reads"] = pairs
    result["outcomes"] = [o for _, o in outcomes]
    return result


def mutation_progress(cid: str, outcomes: list, cpu: float) -> str:
    """One line per finished task of the mutation run (a partial score, for a long run)."""
    if cid == "reads":
        return f"reads done ({cpu:.0f} s CPU)"
    wrong = [o for o in outcomes if o.wrong is not False]
    stopped = sum(len(o.stopped) for o in outcomes)
    right = sum(bool(o.category_right) for o in outcomes)
    scored = sum(o.category_right is not None for o in outcomes)
    return (
        f"{cid}: {len(outcomes)} mutants, caught {sum(o.caught for o in wrong)}/{len(wrong)}, "
        f"category {right}/{scored}, {stopped} checks stopped or timed out ({cpu:.0f} s CPU)"
    )


def mutation_text(result: dict[str, Any]) -> str:
    """The mutation score as a few lines, with every exception listed."""
    lines = [
        f"mutants: {result['mutants']} ({result['wrong']} wrong by the oracle, "
        f"{result['equivalent']} equivalent: still true)",
        f"judged: {result['judged']}/{result['mutants']} (the others' own check stopped or "
        "timed out: counted wrong, not caught, in no category)",
        f"caught: {result['caught']}/{result['wrong']} = {100 * result['caught_fraction']:.1f} %",
        f"category right: {result['category_right']}/{result['category_scored']} = "
        f"{100 * result['category_fraction']:.1f} %",
    ]
    deps = sum(len(o.dependents) for o in result["outcomes"])
    if deps:
        lines.append(f"dependents checked again: {deps} (claims reading or citing a mutated form)")
    lines.append(f"checks stopped on an exception or timed out: {len(result['stopped'])}")
    for o in result["stopped"]:
        for cid, note in o.stopped.items():
            lines.append(f"  stopped {cid} under {o.mutant.claim_id}: {o.mutant.change}: {note}")
    for o in result["missed"]:
        lines.append(f"  missed  {o.mutant.claim_id}: {o.mutant.change} -> {o.status}")
    for o in result["wrong_category"]:
        where = f"{o.mutant.site.kind} {o.mutant.site.name}"
        lines.append(
            f"  category {o.mutant.claim_id} ({where}): {o.mutant.change} -> {o.status}"
            + (f" ({o.condition})" if o.condition else "")
        )
    if result["reads"]:
        n = sum(1 for r in result["reads"] if r.changed)
        lines.append(
            f"reads: {n}/{len(result['reads'])} (claim, definition) pairs change when the "
            "definition's first term is flipped"
        )
        for r in result["reads"]:
            if r.stopped:
                lines.append(f"  undecided {r.claim_id} when {r.name} is flipped: {r.stopped}")
            elif not r.changed:
                why = (
                    "still true: the claim holds whatever that term" if r.invariant else "NOT READ"
                )
                lines.append(f"  unchanged {r.claim_id} when {r.name} is flipped ({why})")
    return "\n".join(lines)
