"""Everything derive computes, in one call: the model, the control laws, claims, exports."""

from __future__ import annotations

from dataclasses import dataclass, field

from derive.codegen_c import controller_c_files
from derive.compare import Claim
from derive.export import FunctionSpec
from derive.functions import control_functions, model_functions
from derive.model import Model, derive_model


@dataclass
class Derivation:
    specs: list[FunctionSpec]
    claims: list[Claim]
    extra_files: dict[str, str] = field(default_factory=dict)
    model: Model | None = None


def derive_all(seed: int, robot_file: str | None = None, jobs: int = 1) -> Derivation:
    """Derive model and control laws, check every claim, and list what to export.

    ``robot_file``: a built-in robot's name or a robot file (default: the paper's robot).
    A robot with the paper's parameters gets the paper's whole claims report and the
    derivation document; any other robot the model claims P1, P2 and the energy balance.
    ``jobs``: processes checking the paper's claims (the same report whatever their number).
    """
    model = derive_model(robot_file)
    if model.robot is not None and model.robot.is_paper_form:
        return _paper(model, seed, jobs)
    from derive.control import control_for
    from derive.robot_claims import robot_claims

    ctrl = control_for(model)
    specs = model_functions(model) + control_functions(model, ctrl)
    return Derivation(specs, robot_claims(model, seed), controller_c_files(specs), model)


def _paper(model: Model, seed: int, jobs: int = 1) -> Derivation:
    from derive.checker import check_files
    from derive.claimfile import paper_claims
    from derive.control import combined_rates, derive_control
    from derive.docgen import derivation_markdown

    ctrl = derive_control()
    rates = combined_rates(ctrl, model)  # shared by the claims and the document
    paper = paper_claims()
    claims = check_files(model, ctrl, [paper], seed, jobs=jobs)
    specs = model_functions(model) + control_functions(model, ctrl)
    extra_files = {
        **controller_c_files(specs),
        "derivation.md": derivation_markdown(model, ctrl, claims, rates, paper.title),
    }
    return Derivation(specs=specs, claims=claims, extra_files=extra_files, model=model)
