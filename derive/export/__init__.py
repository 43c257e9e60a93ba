"""The export: SymPy -> CasADi functions and their serialization, the function lists of
the model and the control laws, C code of the controller and the derivation document.

Imports the model, the proof engine (the report objects the document prints) and below;
independent of :mod:`derive.checker`.
"""
