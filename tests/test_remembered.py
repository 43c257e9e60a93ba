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


def test_a_remembered_reading_is_the_reading_of_the_same_text_and_values():
    """parse and parse_matrix remember a reading by its text and the values of the names it
    reads: the same text over other values (a matrix changed in place too) reads anew, a
    caller's matrix is its own copy, and an error (an unknown name) is never remembered."""
    import pytest

    from derive.proof import reader
    from derive.proof.reader import ExpressionError, parse, parse_matrix

    M = sp.Matrix([[s.k_1, 0], [0, s.k_x]])
    names = {"M_r": M, "a_r": s.ex}
    first = parse("M_r*a_r + transpose(M_r)", names, "t")
    assert first == M * s.ex + M.T
    first[0, 0] = 0  # the caller's copy
    assert parse("M_r*a_r + transpose(M_r)", names, "t") == M * s.ex + M.T
    M[0, 1] = s.k_y  # the same name, another value
    assert parse("M_r*a_r + transpose(M_r)", names, "t") == M * s.ex + M.T
    assert parse("M_r*a_r", {**names, "a_r": s.ey}, "t") == M * s.ey
    column = parse_matrix(["a_r", "2*a_r"], names, "t")
    assert column == sp.Matrix([s.ex, 2 * s.ex])
    column[0] = 0
    assert parse_matrix(["a_r", "2*a_r"], names, "t") == sp.Matrix([s.ex, 2 * s.ex])
    assert parse_matrix(["a_r", "2*a_r"], {"a_r": s.ey}, "t") == sp.Matrix([s.ey, 2 * s.ey])
    with pytest.raises(ExpressionError):
        parse("b_r*a_r", names, "t")
    assert parse("b_r*a_r", {**names, "b_r": s.k_phi}, "t") == s.k_phi * s.ex
    key = reader._reading_key(("parse", "a_r"), ("a_r",), names, None)
    parse("a_r", names, "t")
    try:  # the reader does answer from its memory
        reader._READ[key] = s.k_y
        assert parse("a_r", names, "t") == s.k_y
    finally:
        reader._READ.pop(key, None)


def test_remembered_points_are_a_fresh_draw_each_time():
    """sample_points remembers a draw by its symbols, seed, tag and size: the values are
    those of a fresh draw, each call gets its own arrays, and another tag draws anew."""
    import numpy as np

    from derive.proof import compare

    e = s.k_1 * s.ex**2 + sp.sin(s.ephi) * s.d
    first = compare.sample_points([e, s.ey], 3, "remembered-points", 24)
    rng = compare._rng(3, "remembered-points")
    syms = sorted(e.free_symbols | {s.ey}, key=lambda t: t.name)
    fresh = {t: compare.sample_value(t, rng, 24) for t in syms}
    assert list(first) == syms
    assert all(np.array_equal(first[t], fresh[t]) for t in syms)
    first[s.ex][:] = 0.0  # the caller's own arrays
    again = compare.sample_points([e, s.ey], 3, "remembered-points", 24)
    assert np.array_equal(again[s.ex], fresh[s.ex])
    other = compare.sample_points([e, s.ey], 3, "remembered-points-2", 24)
    assert not np.array_equal(other[s.ex], fresh[s.ex])
