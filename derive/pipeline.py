"""Everything derive computes, in one call: the model, the control laws, claims, exports."""

from __future__ import annotations

from dataclasses import dataclass, field

from derive.claims import model_claims
from derive.compare import Claim
from derive.export import FunctionSpec
from derive.functions import model_functions
from derive.model import derive_model


@dataclass
class Derivation:
    specs: list[FunctionSpec]
    claims: list[Claim]
    extra_files: dict[str, str] = field(default_factory=dict)


def derive_all(seed: int) -> Derivation:
    """Derive the model and its claims; the specs to export; extra generated files."""
    model = derive_model()
    return Derivation(specs=model_functions(model), claims=model_claims(model, seed))
