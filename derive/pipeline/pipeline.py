"""Everything derive computes, in one call: the model, the control laws, claims, exports."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

from derive.model.model import Model, derive_model
from derive.process.forking import fork_context
from derive.proof.compare import Claim

T = TypeVar("T")
# Nothing is imported ahead for the paper's claims (once, before their processes fork):
# ``sympy.physics.units`` (0.15 s of CPU), which ``sp.simplify`` imports on its first call
# and ``sp.solve``'s ``checksol`` on every call, is no longer imported by them: their
# simplify calls take :func:`derive.algebra.simplify.rational_simplify` and their solves
# :mod:`derive.algebra.solving` (a claim outside those classes imports it on first use).
# Not numpy.testing and numpy.f2py, which ``lambdify``'s namespace imports and
# :func:`derive.algebra.numeric.numpy_namespace` leaves out. Not scipy.optimize (0.2-0.3 s):
# only a claim whose equilibrium Newton's method misses imports it
# (:func:`derive.checker.origin.numeric_equilibrium`).

#: What the robots' derivations import on first use: the
#: model and its control laws, the wheel lists, the exports and the C code, the checkers,
#: the document (1 s of CPU): imported once, before :func:`derive.pipeline.main.build_tree`
#: forks its workers (:func:`import_for_robots`), not in each of them.
ROBOT_IMPORTS = (
    "derive.model.control",
    "derive.checker.robot_claims",
    "derive.checker.checker",
    "derive.export.functions",
    "derive.export.codegen_c",
    "derive.export.docgen",
    "derive.wheels.export",
    "derive.pipeline.listing",
    "derive.proof.claimfile",
)


def import_for_robots() -> None:
    """Import :data:`ROBOT_IMPORTS` now, before forking the processes that derive the
    robots (they inherit the modules)."""
    import importlib

    for name in ROBOT_IMPORTS:
        importlib.import_module(name)


@dataclass
class Derivation:
    files: dict[str, str]  # the exported functions' .casadi files and the C controller
    entries: dict  # the manifest's entry per exported function
    claims: list[Claim]
    extra_files: dict[str, str] = field(default_factory=dict)
    model: Model | None = None


def derive_all(seed: int, robot_file: str | None = None, jobs: int = 1) -> Derivation:
    """Derive model and control laws, check every claim, and list what to export.

    ``robot_file``: a built-in robot's name or a robot file (default: the paper's robot).
    A robot with the paper's parameters gets the paper's whole claims report and the
    derivation document; any other robot the model claims P1, P2 and the energy balance.
    ``jobs``: processes; with more than one the exports are built in a process of their own
    while the claims are checked (the paper's in ``jobs`` processes); the same files
    whatever their number.
    """
    from derive.model.control import control_for
    from derive.model.robot import robot

    paper = (robot() if robot_file is None else robot(robot_file)).is_paper_form
    model = derive_model(robot_file)
    if paper:
        return _paper(model, paper_objects(model), seed, jobs)
    from derive.checker.robot_claims import robot_claims

    # the model claims do not read the control laws: those are derived with the exports
    exports = in_background(lambda: export_files(model, control_for(model)), jobs > 1)
    claims = robot_claims(model, seed)
    files, entries = exports()
    return Derivation(files, entries, claims, {}, model)


def paper_objects(model: Model):
    """The control laws of the paper's robot (``model``: its model, derived first), and
    every object of its model: its claims and its document read them all."""
    from derive.model.control import derive_control

    model.every_object()
    return derive_control()


def export_files(model: Model, ctrl) -> tuple[dict[str, str], dict]:
    """The exported functions (CasADi files and their manifest entries) and the C controller:
    text only, so they come back cheaply from another process."""
    from derive.export.codegen_c import controller_c_files
    from derive.export.export import build_functions
    from derive.export.functions import control_functions, io_entries, model_functions

    specs = model_functions(model) + control_functions(model, ctrl)
    units = {q.name: q.unit for q in model.robot.params}
    built: dict = {}
    files, entries = build_functions(specs, lambda spec: io_entries(spec, units), built)
    files.update(controller_c_files(specs, built))
    return files, entries


def _paper(model: Model, ctrl, seed: int, jobs: int) -> Derivation:
    """The paper's robot: the exports and derivation.md's object sections (in a process of
    their own with ``jobs`` > 1), the claims report, then the document."""
    from derive.checker.checker import check_files
    from derive.export.docgen import derivation_markdown, object_sections
    from derive.model.control import combined_rates
    from derive.proof.claimfile import paper_claims

    rates = combined_rates(ctrl, model)  # shared by the claims and the document

    def exports() -> tuple[dict[str, str], dict, list[str]]:
        return (*export_files(model, ctrl), object_sections(model, ctrl, rates))

    pending = in_background(exports, jobs > 1)
    paper = paper_claims()
    claims = check_files(model, ctrl, [paper], seed, jobs=jobs)
    files, entries, sections = pending()
    doc = derivation_markdown(model, ctrl, claims, rates, paper.title, sections)
    return Derivation(files, entries, claims, {"derivation.md": doc}, model)


def in_background(compute: Callable[[], T], enabled: bool = True) -> Callable[[], T]:
    """Start ``compute()`` in a forked process (it reads this process's memory, so nothing
    is pickled on the way in) and return a function that waits for its result; without
    ``enabled`` or where processes cannot be forked, compute it here, now."""
    ctx = fork_context() if enabled else None
    if ctx is None:
        value = compute()
        return lambda: value
    receive, send = ctx.Pipe(duplex=False)

    def child() -> None:
        try:
            outcome = (True, compute())
        except BaseException as exc:  # noqa: BLE001 - re-raised in the parent
            outcome = (False, exc)
        send.send(outcome)

    proc = ctx.Process(target=child)
    proc.start()
    send.close()  # the parent's copy: the child's exit then ends the pipe

    def result() -> T:
        try:
            ok, value = receive.recv()
        except EOFError:
            raise RuntimeError(
                f"the background process ended without a result (exit {proc.exitcode})"
            ) from None
        finally:
            proc.join()
        if not ok:
            raise value
        return value

    return result
