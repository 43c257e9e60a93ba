"""Everything derive computes, in one call: the model, the control laws, claims, exports."""

from __future__ import annotations

from dataclasses import dataclass, field

from derive.checker import check_files
from derive.claimfile import paper_claims
from derive.codegen_c import controller_c_files
from derive.compare import Claim
from derive.control import combined_rates, derive_control
from derive.docgen import derivation_markdown
from derive.export import FunctionSpec
from derive.functions import control_functions, model_functions
from derive.model import derive_model


@dataclass
class Derivation:
    specs: list[FunctionSpec]
    claims: list[Claim]
    extra_files: dict[str, str] = field(default_factory=dict)


def derive_all(seed: int) -> Derivation:
    """Derive model and control laws, check every claim, and list what to export."""
    model = derive_model()
    ctrl = derive_control()
    rates = combined_rates(ctrl, model)  # shared by the claims and the document
    paper = paper_claims()
    claims = check_files(model, ctrl, [paper], seed)
    specs = model_functions(model) + control_functions(model, ctrl)
    extra_files = {
        **controller_c_files(specs),
        "derivation.md": derivation_markdown(model, ctrl, claims, rates, paper.title),
    }
    return Derivation(specs=specs, claims=claims, extra_files=extra_files)
