"""generated/vocabulary.json: the objects and symbols a claim may name, as rows.

``python -m derive`` writes them beside the claims report (:func:`derive.pipeline.main.build_tree`);
``wmr-sym verify --objects`` and ``--symbols`` print them (:mod:`derive.pipeline.verify`),
from that file or derived afresh. Both read them here, so neither imports the other for them.
"""

from __future__ import annotations

from derive import SEED

#: What derive writes of the vocabulary (the rows ``verify --objects`` and ``--symbols``
#: print), beside the claims report: reading it derives nothing and imports no SymPy.
VOCABULARY_FILE = "vocabulary.json"


def vocabulary_text() -> str:
    """generated/vocabulary.json: the objects and symbols a claim may name."""
    import json

    from derive.export.export import HEADER

    doc = {"header": HEADER, "objects": object_rows(), "symbols": symbol_rows()}
    return json.dumps(doc, indent=2) + "\n"


def object_rows() -> list[dict[str, str]]:
    """The derived objects a claim's ``object`` may name (shape, meaning), then the loop
    objects (what they need), derived afresh from the paper's model and control laws."""
    from derive.checker.checker import LOOP_OBJECTS, Checker
    from derive.model.control import derive_control
    from derive.model.model import derive_model

    model, ctrl = derive_model(), derive_control()
    checker = Checker(model, ctrl, SEED)
    rows = []
    for name, obj in checker.objects.items():
        v = obj.value
        shape = "x".join(map(str, v.shape)) if hasattr(v, "shape") else "scalar"
        rows.append({"name": name, "shape": shape, "meaning": obj.meaning, "needs": ""})
    for name, (meaning, needs) in LOOP_OBJECTS.items():
        rows.append({"name": name, "shape": "", "meaning": meaning, "needs": needs})
    return rows


def symbol_rows() -> list[dict[str, str]]:
    """The symbol and vector names a claim's strings may use, from the vocabulary module."""
    from derive.proof.vocabulary import SYMBOLS, VECTORS

    rows = [{"name": n.name, "kind": n.kind, "meaning": n.meaning, "unit": n.unit} for n in SYMBOLS]
    rows += [{"name": n.name, "kind": n.kind, "meaning": n.meaning, "unit": ""} for n in VECTORS]
    return rows
