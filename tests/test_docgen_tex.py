"""derivation.md's LaTeX printer remembers each subexpression's text: the texts are
sympy.latex's own, for shared subexpressions, printed exponents and Floats alike."""

from __future__ import annotations

import random

import sympy as sp

from derive.export import docgen
from derive.export.docgen import SYMBOL_NAMES, tex


def test_remembered_subexpression_texts_are_latex_own(monkeypatch):
    monkeypatch.setattr(docgen, "_PRINTER", None)
    monkeypatch.setattr(docgen, "_TEX", {})
    rng = random.Random(10)
    x, y, z = sp.symbols("x y z", real=True)
    pieces = [
        sp.sin(x) ** 2,
        sp.cos(y + z),
        1 / (x + y),
        sp.sqrt(z**2 + 1),
        sp.Float(0.1, 15) * x,
        sp.Float(0.1, 30) * x,
        sp.Rational(1, 3) * y,
        -x * y,
        sp.Symbol("e_x"),
    ]
    exprs = []
    for _ in range(30):
        e = sum(rng.choice([-2, -1, 1, 3]) * rng.choice(pieces) for _ in range(3))
        exprs += [e, e * rng.choice(pieces), sp.cos(e) ** 2, sp.Matrix([[e, 0], [x, e**2]])]
    for _ in range(2):  # the second round reads what the first remembered
        assert [tex(e) for e in exprs] == [sp.latex(e, symbol_names=SYMBOL_NAMES) for e in exprs]
