"""What derive remembers per process gives what it would compute afresh (s8-derive-paper):
the printed texts (fmt, tex), the trig-polynomial zero proof and its reduction, the time
derivative, and an equals claim's printed form built once per environment."""

from __future__ import annotations

import random

import sympy as sp

from derive.algebra import symbols as s
from derive.algebra import trigpoly
from derive.algebra.symbols import time_derivative
from derive.checker.checker import Checker, Definitions
from derive.export.docgen import SYMBOL_NAMES, tex
from derive.proof.claimfile import ClaimEntry
from derive.proof.reader import fmt


def _floats_and_ints() -> list[sp.Basic]:
    """Expressions that compare unequal but print alike up to a digit or two: a float at
    two precisions, a float against an integer, each in a product."""
    x = s.ex
    return [
        sp.Float("0.1", 15),
        sp.Float("0.1", 30),
        sp.Float(2.0),
        sp.Integer(2),
        sp.Float("0.1", 15) * x,
        sp.Float("0.1", 30) * x,
        sp.Float(2.0) * x,
        sp.Integer(2) * x,
        sp.Rational(1, 3) * x,
    ]


def test_remembered_texts_are_the_printers_own_for_floats_and_integers():
    exprs = _floats_and_ints()
    for _ in range(2):  # the second round reads what the first remembered
        assert [fmt(e) for e in exprs] == [sp.sstr(e) for e in exprs]
        assert [tex(e) for e in exprs] == [sp.latex(e, symbol_names=SYMBOL_NAMES) for e in exprs]
    # the standalone numbers print apart: none is handed another's remembered text
    assert len({fmt(e) for e in exprs[:4]}) == 4
    m = sp.Matrix([[exprs[4], 0], [0, exprs[7]]])
    want = f"[{fmt(exprs[4])}, 0; 0, {fmt(exprs[7])}]"
    assert tex(m) == sp.latex(m, symbol_names=SYMBOL_NAMES) and fmt(m) == want


def test_the_remembered_zero_proof_and_reduction_answer_as_afresh():
    """Seeded sums of trig and rational terms, some identically zero: every answer of the
    zero proof and of the linear and trig-free forms is the same with the memory cleared
    before each call as when it is read back."""
    rng = random.Random(8)
    u, w = s.ephi, s.phi
    pieces = [sp.sin(u) ** 2, sp.cos(u) ** 2, -1, s.d * sp.sin(w), s.k_1 / (1 + s.d**2)]
    exprs = []
    for _ in range(12):
        e = sum(rng.choice([-1, 1, 2]) * rng.choice(pieces) for _ in range(4))
        exprs += [e, e - e.rewrite(sp.cos)]  # the second is 0 as written in other terms
    funcs = (
        trigpoly.zero_by_trig_polynomials,
        trigpoly.linear_trig_form,
        trigpoly.trig_free_form,
    )

    def fresh(f, e):
        trigpoly._reduced_once.cache_clear()
        trigpoly._proven_zero.cache_clear()
        return f(e)

    afresh = [[fresh(f, e) for e in exprs] for f in funcs]
    remembered = [[f(e) for e in exprs] for f in funcs]
    again = [[f(e) for e in exprs] for f in funcs]
    assert afresh == remembered == again
    assert any(afresh[0]) and not all(afresh[0])  # both answers occur


def test_time_derivative_is_the_chain_rule_entry_by_entry():
    e = s.x * sp.sin(s.phi) + s.v**2 * s.omega
    want = sp.sin(s.phi) * s.xdot + s.x * sp.cos(s.phi) * s.phidot
    want += 2 * s.v * s.omega * s.vdot + s.v**2 * s.omegadot
    for _ in range(2):
        assert sp.expand(time_derivative(e, s.Q_RATES) - want) == 0
        m = time_derivative(sp.Matrix([e, s.y]), s.Q_RATES)
        assert m.shape == (2, 1) and sp.expand(m[0] - want) == 0 and m[1] == s.ydot
    # another table of rates is another derivative, not the remembered one
    assert time_derivative(e, {s.x: 2 * s.xdot}) == 2 * s.xdot * sp.sin(s.phi)


def test_a_printed_form_is_built_once_per_environment_and_handed_out_as_a_copy():
    entry = ClaimEntry("t", "equals", "", {"printed": "a_1*e_x"}, "t.toml")
    build = Checker.equals_builder(entry, Definitions({}, "t.toml"))
    env = {"a_1": s.k_1}
    first = build(env)
    first[0, 0] = 0  # the caller's copy: nothing remembered changes
    assert build(env) == sp.Matrix([s.k_1 * s.ex])
    assert build({"a_1": s.k_x}) == sp.Matrix([s.k_x * s.ex])  # another environment
    assert build(env) == sp.Matrix([s.k_1 * s.ex])
