"""Stated assumptions of a claim (``assume = ["4*k_x*K_1 >= 1", "v_r >= 0"]``).

Each entry is one comparison between expressions of parameters and gains, read by the safe
reader (:func:`derive.proof.reader.parse_relation`). A claim is decided *on* the set an assumption
describes by parametrizing that set exactly: ``a >= b`` becomes ``a - b = s`` with a slack
``s >= 0`` (``s > 0`` for ``>``, ``s = 0`` for ``==``), solved for one symbol that enters
linearly; an upper bound 0 < t <= h (h > 0) of a positive symbol is written t = h/(1 + s),
which covers exactly that interval. The claim's expressions are rewritten in the slack, so SymPy's sign assumptions
and the seeded sampling see exactly the assumed set (or, when the solved symbol's own sign
is not implied, a superset: a proof there still holds on the set).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy as sp

from derive.algebra.trigpoly import factor_once
from derive.proof.reader import fmt, parse_relation
from derive.proof.vocabulary import is_state


class AssumptionError(ValueError):
    """An assumption that is no admissible comparison (one line naming claim and entry)."""


@dataclass(frozen=True)
class Assumption:
    text: str  # as written
    relation: sp.Basic  # the SymPy relational
    index: int  # its place in the field (names its slack s<index>)

    def __str__(self) -> str:
        return self.text


def _slack(rel: sp.Basic, k: int) -> tuple[sp.Expr, sp.Expr]:
    """(g, s): the assumption is g = s, s the slack of its kind."""
    g = sp.expand(rel.lhs - rel.rhs)
    if isinstance(rel, sp.Eq):
        return g, sp.Integer(0)
    if isinstance(rel, (sp.StrictLessThan, sp.LessThan)):
        g = -g
    strict = isinstance(rel, (sp.StrictGreaterThan, sp.StrictLessThan))
    return g, sp.Dummy(f"s{k}", positive=True) if strict else sp.Dummy(f"s{k}", nonnegative=True)


def implied(rel: sp.Basic) -> bool:
    """Does the relation hold by the symbols' sign assumptions alone?"""
    g, s = _slack(rel, 0)
    if s == 0:
        return sp.simplify(g) == 0
    want = "is_positive" if s.is_positive else "is_nonnegative"
    return any(getattr(form, want) is True for form in (g, sp.factor(g)))


def parametrize(
    rel: sp.Basic, k: int, prefer: Sequence[sp.Symbol] = (), exclude: Sequence = ()
) -> dict:
    """symbol -> expression: the set {rel} written with a slack (see the module docstring).

    Solves g = s for a symbol in which g is linear with a state-free coefficient, preferring
    ``prefer`` (the claim's own symbols) and then the simplest, never one of ``exclude`` or a
    slack; raises AssumptionError if there is none."""
    g, s = _slack(rel, k)
    free = [t for t in g.free_symbols if t not in exclude and not isinstance(t, sp.Dummy)]
    cands = sorted(free, key=lambda t: (t not in prefer, sp.count_ops(g.coeff(t)), t.name))
    for t in cands:
        poly = sp.Poly(g, t) if g.is_polynomial(t) else None
        if poly is None or poly.degree() != 1:
            continue
        coeff = poly.coeff_monomial(t)
        if coeff.free_symbols and coeff.is_nonzero is not True and not coeff.is_positive:
            continue
        h = sp.expand(-(g - coeff * t) / coeff)  # the bound: t >= h (coeff > 0) or t <= h
        if t.is_positive and s != 0 and coeff.is_negative and h.is_positive:
            # 0 < t <= h: t = h/(1 + s) covers exactly that interval (t = h - s would
            # reach t <= 0, outside the admissible set, and sampling would see it)
            return {t: h / (1 + s)}
        return {t: sp.expand((s - (g - coeff * t)) / coeff)}
    raise AssumptionError(f"no symbol enters {fmt(rel)} linearly")


def read_assumptions(
    texts: Sequence[str], names: Mapping, where: str, prefer: Sequence[sp.Symbol] = ()
) -> list[Assumption]:
    """The assumptions of a claim's field ``assume``: comparisons of parameters and gains,
    each checked to be one the parametrization can express."""
    out = [Assumption(text, _relation(text, names, where), k + 1) for k, text in enumerate(texts)]
    try:
        substitution(out, prefer)
    except AssumptionError as exc:
        raise AssumptionError(f"{where}: field 'assume': {exc}") from None
    return out


def _relation(text: str, names: Mapping, where: str) -> sp.Basic:
    at = f"{where}: field 'assume' entry {text!r}"
    rel = parse_relation(text, names, at)
    if rel in (sp.true, sp.false) or not rel.free_symbols:
        raise AssumptionError(f"{at}: compares numbers only")
    state = sorted(t.name for t in rel.free_symbols if is_state(t))
    if state:
        raise AssumptionError(f"{at}: may name parameters and gains only, not {state[0]}")
    return rel


def substitution(assumptions: Sequence[Assumption], prefer: Sequence[sp.Symbol] = ()) -> dict:
    """One substitution for several assumptions, parametrized in order: each relation is
    written in the earlier ones' slacks first, and skipped if they already imply it."""
    out: dict = {}
    for a in assumptions:
        rel = a.relation.subs(out)
        if rel is sp.true or (rel is not sp.false and implied(rel)):
            continue
        if rel is sp.false:
            raise AssumptionError(f"{a.text!r} contradicts the assumptions before it")
        try:
            sub = parametrize(rel, a.index, prefer, exclude=list(out))
        except AssumptionError as exc:
            raise AssumptionError(f"{a.text!r}: {exc}") from None
        out = {t: sp.expand(e.subs(sub)) for t, e in out.items()}
        out.update(sub)
    return out


def slack_inverse(subs: Mapping) -> dict:
    """slack -> its value in the claim's own symbols (s = a - b for ``a >= b``), from a
    :func:`substitution`: the solved symbols t = e(s, ...) solved back for the slacks, so a
    condition derived on the assumed set is stated in the user's symbols."""
    slacks = sorted(
        {u for e in subs.values() for u in sp.sympify(e).free_symbols if isinstance(u, sp.Dummy)},
        key=str,
    )
    if not slacks:
        return {}
    sol = sp.solve([sp.Eq(t, e) for t, e in subs.items()], slacks, dict=True)
    if not sol:
        return {}
    return {u: sp.expand(v) for u, v in sol[0].items() if not v.free_symbols & set(slacks)}


def in_user_symbols(expr: sp.Expr, inverse: Mapping) -> sp.Expr:
    """``expr`` (in slack coordinates) written in the claim's own symbols."""
    if not inverse:
        return expr
    return factor_once(sp.expand(sp.sympify(expr).xreplace(dict(inverse))))


def back(point: Mapping[str, float] | None, subs: Mapping) -> Mapping[str, float] | None:
    """A counterexample in slack coordinates with the solved symbols' values added."""
    if not point:
        return point
    out = {k: v for k, v in point.items() if not k.startswith("s") or not k[1:].isdigit()}
    for t, e in subs.items():
        vals = {u: point[u.name] for u in e.free_symbols if u.name in point}
        if set(vals) == e.free_symbols:
            out[t.name] = round(float(e.subs(vals)), 6)
    return dict(sorted(out.items()))
