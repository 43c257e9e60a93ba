"""The comparison machinery: what the paper prints against what the toolkit derives.

Every verdict comes from two independent opinions that must agree:

* symbolic: the residual simplifies to zero (or a sign is proven by SymPy's assumptions);
* numeric: the residual evaluated at seeded random points (or, for a sign, the quantity
  sampled for a counterexample).

When the printed form is not an identity, the checker searches, mechanically, for
(a) a *correction*: one typesetting confusion from a fixed, equation-independent table
(a dropped tilde or dot, one Greek letter for another, swapped left/right labels, ...),
applied to the printed form; and (b) a *condition*: a symbol of the residual set to zero
(for signs, a symbol restricted to be non-negative). Nothing here knows which equation
has which misprint: the verdict is whatever the search finds.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.numeric import lambdified, real_values, remembered
from derive.algebra.trigpoly import (
    expanded,
    factor_once,
    is_rational_function,
    provably_zero,
    simplify_once,
    trig_free_form,
    zero_by_trig_polynomials,
)
from derive.proof.definite import (
    Truth,
    checked_condition,
    condition_sides,
    quadratic_condition,
    quadratic_nonnegative,
)
from derive.proof.reader import fmt
from derive.proof.vocabulary import is_state

STATUSES = ("holds", "corrected", "conditional", "fails", "undecided")
NUMERIC_POINTS = 24
REL_TOL = 1e-9
#: the numeric zero test's bound as notes state it (:func:`zero_opinion`)
_TOL_TEXT = f"{REL_TOL:.0e}".replace("e-0", "e-") + " (1 + |P| + |D|)"


# --------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------
def agreed(symbolic: bool | None, numeric: bool) -> bool | None:
    """The verdict of a symbolic and a numeric opinion: True or False when they agree, None
    when they do not (or SymPy gave none)."""
    if symbolic is True and numeric:
        return True
    if symbolic is False and not numeric:
        return False
    return None


@dataclass(frozen=True)
class Printed:
    """One claim as the paper prints it.

    ``build`` turns an environment of named objects (the paper's own definitions such as
    ``Mbar``, ``Cbar``, ``S``) into a SymPy matrix meant to equal the derived object.
    """

    id: str
    statement: str
    build: Callable[[Mapping[str, Any]], sp.Matrix]


@dataclass
class Claim:
    """One entry of the claims report."""

    id: str
    statement: str
    derived: str
    status: str
    condition: str = ""
    note: str = ""
    counterexample: dict[str, float] | None = field(default=None, repr=False)
    data: dict[str, float] | None = field(default=None, repr=False)  # figures the note quotes
    detail: str = ""  # the full text (expressions) a short note leaves out
    # not serialized: the printed and derived SymPy objects (for the derivation document) and
    # structured results other claims cite (e.g. a gain map)
    printed_expr: Any = field(default=None, repr=False, compare=False)
    derived_expr: Any = field(default=None, repr=False, compare=False)
    results: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        out = {
            "id": self.id,
            "statement": self.statement,
            "derived": self.derived,
            "status": self.status,
            "condition": self.condition,
            "note": self.note,
        }
        if self.counterexample is not None:
            out["counterexample"] = self.counterexample
        if self.data is not None:
            out["data"] = self.data
        if self.detail:
            out["detail"] = self.detail
        return out


#: Longest note of the report; what does not fit is in the claim's ``detail``.
NOTE_CHARS = 300
_MORE = " (more in detail)"


def short_note(parts: Sequence[str], limit: int = NOTE_CHARS) -> tuple[str, str]:
    """(note, detail): the parts joined by '; ' as far as they fit in ``limit`` characters
    (whole parts, the first one cut at a word if it alone is too long), and the full text
    as detail when something was left out (else '')."""
    full = "; ".join(p for p in parts if p)
    if len(full) <= limit:
        return full, ""
    room = limit - len(_MORE)
    kept: list[str] = []
    for p in (p for p in parts if p):
        if len("; ".join([*kept, p])) > room:
            break
        kept.append(p)
    note = "; ".join(kept)
    if not kept:
        note = full[:room].rsplit(" ", 1)[0].rstrip(",;:")
    return note + _MORE, full


def capped(claim: Claim) -> Claim:
    """The claim with its note at most :data:`NOTE_CHARS` long, the full note in ``detail``."""
    if len(claim.note) <= NOTE_CHARS:
        return claim
    note, full = short_note(claim.note.split("; "))
    claim.note = note
    claim.detail = claim.detail or full
    return claim


@dataclass(frozen=True)
class Opinion:
    """Symbolic and numeric opinions on whether a residual is identically zero."""

    symbolic: bool | None  # True: proven zero; False: proven nonzero; None: not decided
    numeric: bool  # True: zero at every sample point within tolerance
    max_residual: float
    counterexample: dict[str, float] | None

    @property
    def zero(self) -> bool | None:
        """True/False when both opinions agree, None when they do not."""
        return agreed(self.symbolic, self.numeric)


# --------------------------------------------------------------------------------------
# Numeric sampling
# --------------------------------------------------------------------------------------
def _rng(seed: int, tag: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(tag.encode())])


def sample_value(sym: sp.Symbol, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random values for one symbol, respecting its assumptions.

    Positive symbols (parameters, gains) lie in [0.2, 2]; angles in [-pi, pi]; other reals
    in [-1.5, 1.5].
    """
    if sym.is_positive:
        return rng.uniform(0.2, 2.0, n)
    if sym.is_nonnegative:
        return rng.uniform(0.0, 2.0, n)
    if "phi" in sym.name or "theta" in sym.name:
        return rng.uniform(-math.pi, math.pi, n)
    return rng.uniform(-1.5, 1.5, n)


def evaluate(exprs: sp.Matrix, points: Mapping[sp.Symbol, np.ndarray], n: int) -> np.ndarray:
    """Evaluate every entry of a matrix at n points; returns an (entries, n) array."""
    if any(_undefined(ei) for ei in exprs):
        # e.g. a condition that zeroes a denominator: undefined, so never "zero"
        return np.full((len(exprs), n), np.nan)
    syms = sorted(points, key=lambda t: t.name)
    f = lambdified(syms, list(exprs))
    with np.errstate(all="ignore"):
        vals = f(*[points[t] for t in syms])
    return real_values(vals, n)


def sample_points(exprs: Iterable[sp.Basic], seed: int, tag: str, n: int = NUMERIC_POINTS):
    """Seeded random points covering the free symbols of ``exprs``.

    The points of one draw (its symbols, seed, tag and size) are remembered per process: a
    claim's checks sample the same symbols under the same tag again and again (a residual's
    check and its scale, a correction's quick rejection and its judgement); each call gets
    its own arrays."""
    syms = tuple(sorted(set().union(*[_free_symbols(e) for e in exprs]), key=lambda t: t.name))
    pts = remembered(_POINTS, (syms, seed, tag, n), _draw)
    return {t: v.copy() for t, v in pts.items()}


def _draw(key: tuple) -> dict[sp.Symbol, np.ndarray]:
    syms, seed, tag, n = key
    rng = _rng(seed, tag)
    return {t: sample_value(t, rng, n) for t in syms}


#: (symbols, seed, tag, n) -> the draw of :func:`sample_points`, for this process
_POINTS: dict[tuple, dict[sp.Symbol, np.ndarray]] = {}
#: expression -> its free symbols, the set ``free_symbols`` built (so a union of them
#: iterates, and sorts symbols of one name, exactly as a union of fresh ones), for this process
_FREE: dict[sp.Basic, set] = {}
#: expression -> does it hold zoo, nan or an infinity (:func:`evaluate`), for this process
_UNDEFINED: dict[sp.Basic, bool] = {}


def _free_symbols(expr: sp.Basic) -> set:
    """``expr.free_symbols``, remembered per process (a walk of the whole expression)."""
    return remembered(_FREE, expr, lambda e: e.free_symbols)


def _undefined(expr: sp.Basic) -> bool:
    """``expr.has(zoo, nan, oo, -oo)``, remembered per process."""
    return remembered(_UNDEFINED, expr, lambda e: bool(e.has(sp.zoo, sp.nan, sp.oo, -sp.oo)))


def _point(points: Mapping[sp.Symbol, np.ndarray], i: int) -> dict[str, float]:
    return {
        t.name: round(float(v[i]), 6) for t, v in sorted(points.items(), key=lambda kv: kv[0].name)
    }


# --------------------------------------------------------------------------------------
# Zero tests
# --------------------------------------------------------------------------------------
def symbolic_zero(expr: sp.Expr) -> bool | None:
    """True if ``expr`` is proven 0, False if SymPy proves it nonzero, else None.

    The cheap proof first (polynomial arithmetic with sin, cos as variables and
    sin^2 + cos^2 = 1, :mod:`derive.algebra.trigpoly`), then SymPy's expand, trigsimp and simplify."""
    if zero_by_trig_polynomials(expr):
        return True
    for step in (sp.expand, lambda t: sp.trigsimp(sp.expand(t)), sp.simplify):
        reduced = step(expr)
        if reduced == 0:
            return True
    if reduced.is_zero is False:
        return False
    return None


def exact_point(point: Mapping[str, float]) -> dict[sp.Symbol, sp.Rational]:
    """A sample point as exact rationals, for evaluating SymPy expressions to high precision."""
    return {sp.Symbol(k): sp.Rational(str(v)) for k, v in point.items()}


def _at_point(expr: sp.Expr, point: Mapping[str, float]) -> sp.Expr:
    """``expr`` at the (rational) point to 30 digits: SymPy's evalf with the point's exact
    values substituted as it evaluates (adaptive precision; faster than exact rational
    arithmetic over the whole expression, then evalf)."""
    # match by name: the point's keys name symbols whatever their assumptions
    by_name = {str(k): v for k, v in exact_point(point).items()}
    at = {t: by_name[t.name] for t in expr.free_symbols if t.name in by_name}
    return expr.evalf(30, subs=at)


def exact_nonzero(
    residual: sp.Matrix, point: Mapping[str, float] | None, order: Sequence[int] | None = None
) -> bool:
    """Symbolic confirmation of a numeric counterexample: some entry, evaluated exactly at the
    (rational) point to 30 digits, is clearly nonzero. ``order``: the entries to try first
    (e.g. by their numeric residual there; the answer does not depend on it)."""
    if point is None:
        return False
    entries = list(residual)
    for i in order if order is not None else range(len(entries)):
        val = _at_point(entries[i], point)
        if val.is_number and val.is_finite and abs(val) > 1e-20:
            return True
    return False


def zero_opinion(
    residual: sp.Matrix, scale: Sequence[sp.Matrix], seed: int, tag: str, confirm: bool = True
) -> Opinion:
    """Is ``residual`` identically zero? ``scale`` sets the numeric tolerance: matrices whose
    absolute values, added up numerically at each point, give the magnitude (P and D: |P| + |D|;
    never a symbolic ``Abs``, whose construction costs more than the whole numeric test).
    Without ``confirm`` a numeric counterexample is not confirmed exactly (symbolic None: for
    a search that keeps only the numerically zero residuals)."""
    residual = sp.Matrix(residual)
    n = NUMERIC_POINTS
    pts = sample_points([*residual, *(e for m in scale for e in m)], seed, tag, n)
    res = np.abs(evaluate(residual, pts, n))
    mag = sum((np.abs(evaluate(sp.Matrix(m), pts, n)) for m in scale if len(m)), np.zeros_like(res))
    tol = REL_TOL * (1.0 + mag.max(axis=0))
    bad = ~(res <= tol)  # NaN counts as bad
    numeric_zero = not bad.any()
    cex = None
    if not numeric_zero:
        col = int(np.argwhere(bad)[0][1])
        cex = _point(pts, col)
        # the entry furthest from zero there first (undefined ones last)
        order = [int(i) for i in np.argsort(-np.nan_to_num(res[:, col], nan=-1.0), kind="stable")]
        symbolic: bool | None = False if confirm and exact_nonzero(residual, cex, order) else None
    else:
        verdicts = [symbolic_zero(r) for r in residual]
        symbolic = True if all(v is True for v in verdicts) else None
    return Opinion(symbolic, numeric_zero, float(np.nan_to_num(res.max(), nan=np.inf)), cex)


# --------------------------------------------------------------------------------------
# Corrections: an equation-independent table of typesetting confusions
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Correction:
    """One mechanical change to a printed form: rename a glyph, or swap two."""

    description: str
    symbol_map: tuple[tuple[sp.Symbol, sp.Basic], ...] = ()
    env_map: tuple[tuple[str, str], ...] = ()
    entry: int | None = None  # apply to one matrix entry only (None: everywhere)
    simultaneous: bool = False

    def apply(self, printed: Printed, env: Mapping[str, Any]) -> sp.Matrix:
        if self.env_map:
            env = {**env, **{a: env[b] for a, b in self.env_map}}
        mat = sp.Matrix(printed.build(env))
        if not self.symbol_map:
            return mat
        sub = dict(self.symbol_map)

        def fix(ei: sp.Expr) -> sp.Expr:
            return replaced(ei, sub, simultaneous=self.simultaneous)

        if self.entry is None:
            return mat.applyfunc(fix)
        flat = list(mat)
        flat[self.entry] = fix(flat[self.entry])
        return sp.Matrix(mat.rows, mat.cols, flat)


#: Glyph confusions a typesetter or OCR makes, as (printed, meant, why). Symmetric pairs
#: are listed once per direction that is plausible in print.
SYMBOL_CONFUSIONS: tuple[tuple[sp.Symbol, sp.Symbol, str], ...] = (
    (s.theta, s.phi, "theta printed for phi"),
    (s.thetadot, s.phidot, "theta-dot printed for phi-dot"),
    (s.theta, s.ephi, "theta printed for phi~"),
    (s.phi, s.ephi, "tilde dropped: phi printed for phi~"),
    (s.ephi, s.phi, "spurious tilde: phi~ printed for phi"),
    (s.xdot, s.ydot, "x-dot printed for y-dot"),
    (s.xdot, s.phidot, "x-dot printed for phi-dot"),
    (s.ydot, s.xdot, "y-dot printed for x-dot"),
    (s.ydot, s.phidot, "y-dot printed for phi-dot"),
    (s.phidot, s.ydot, "phi-dot printed for y-dot"),
)
#: Pairs of glyphs whose labels a printed form may have swapped.
SWAPS: tuple[tuple[sp.Symbol, sp.Symbol, str], ...] = (
    (s.omega_l_w, s.omega_r_w, "left/right wheel labels swapped: W is [omega_r, omega_l]"),
)
#: Confusions between named objects of the environment: (printed, meant, why).
ENV_CONFUSIONS: tuple[tuple[tuple[tuple[str, str], ...], str], ...] = (
    ((("Mbar", "Mbardot"),), "dot dropped: Mbar printed for dMbar/dt"),
    (
        (("Mbar11", "Mbar"), ("Mbardot11", "Mbardot")),
        "spurious subscript: Mbar_11 printed for Mbar (and its rate)",
    ),
    ((("Cbar", "Cbar_T"),), "transpose dropped: Cbar printed for Cbar^T"),
)


def candidate_corrections(printed: Printed, env: Mapping[str, Any]) -> list[Correction]:
    """Every single correction from the tables that touches the printed form."""
    base = sp.Matrix(printed.build(env))
    syms = set().union(*[ei.free_symbols for ei in base])
    out: list[Correction] = []
    for a, b, why in SYMBOL_CONFUSIONS:
        hits = [i for i, ei in enumerate(base) if ei.has(a)]
        if not hits:
            continue
        out.append(Correction(why, ((a, b),)))
        if len(hits) > 1:
            out += [Correction(f"{why} (entry {i + 1})", ((a, b),), entry=i) for i in hits]
    for a, b, why in SWAPS:
        if a in syms or b in syms:
            out.append(Correction(why, ((a, b), (b, a)), simultaneous=True))
    for pairs, why in ENV_CONFUSIONS:
        used = tuple((a, b) for a, b in pairs if a in env and b in env and _uses(printed, env, a))
        if used:
            out.append(Correction(why, env_map=used))
    return out


def _uses(printed: Printed, env: Mapping[str, Any], name: str) -> bool:
    """Does the printed form depend on env[name]? (probe by replacing it with a marker)."""
    obj = env[name]
    marker = (
        sp.Matrix(obj.rows, obj.cols, lambda i, j: sp.Symbol(f"_probe{i}{j}"))
        if isinstance(obj, sp.MatrixBase)
        else sp.Symbol("_probe")
    )
    built = sp.Matrix(printed.build({**env, name: marker}))
    return any(str(t).startswith("_probe") for ei in built for t in ei.free_symbols)


# --------------------------------------------------------------------------------------
# The check of one printed equality
# --------------------------------------------------------------------------------------
def _substitute(mat: sp.Matrix, facts: Sequence[Mapping[sp.Symbol, sp.Expr]]) -> sp.Matrix:
    """``mat`` with each of ``facts`` substituted in turn (remembered: a claim's derived side
    is substituted once for all the corrections tried against it)."""
    key = tuple(tuple(f.items()) for f in facts)
    return sp.Matrix(_substituted(sp.ImmutableMatrix(mat), key))


@lru_cache(maxsize=512)
def _substituted(mat: sp.ImmutableMatrix, facts: tuple) -> sp.ImmutableMatrix:
    for f in facts:
        mat = replaced(mat, dict(f))
    return mat


#: Nodes whose ``subs`` does more than replace symbols (a derivative's variable, a piece's
#: condition).
_BOUND = (sp.Derivative, sp.Subs, sp.Integral, sp.Lambda, sp.Piecewise)


def replaced(expr, at: Mapping, simultaneous: bool = False):
    """``expr.subs(at, simultaneous=simultaneous)``, by ``xreplace`` where the two are one:
    every key a symbol, no value holding a key unless ``simultaneous`` (else ``subs``
    replaces the keys one after the other, so a key inside an earlier value would be
    replaced too), no node that binds a symbol. Then both put each value in place of its
    symbol and rebuild the same nodes, evaluated alike, and ``xreplace`` skips ``subs``'
    search for subexpressions (several times faster on the facts of an equality claim,
    qdot = S V and the like)."""
    pairs = {k: sp.sympify(v) for k, v in at.items()}
    keys = list(pairs)
    chained = not simultaneous and any(v.has(*keys) for v in pairs.values())
    if chained or not all(isinstance(k, sp.Symbol) for k in keys) or expr.has(*_BOUND):
        return expr.subs(at, simultaneous=simultaneous)
    return expr.xreplace(pairs)


def _condition_candidates(residual: sp.Matrix, preferred: Sequence[sp.Symbol]) -> list[sp.Symbol]:
    free = set().union(*[ei.free_symbols for ei in residual])
    return [t for t in preferred if t in free]


def at_text(point: Mapping[str, float] | None) -> str:
    """A point as plain text: (d = 1.82, e_x = 0.28, ...), values to 4 digits."""
    if not point:
        return "(no point)"
    return "(" + ", ".join(f"{k} = {v:.4g}" for k, v in sorted(point.items())) + ")"


def check_equal(
    printed: Printed,
    derived: sp.Matrix,
    env: Mapping[str, Any],
    *,
    facts: Sequence[Mapping[sp.Symbol, sp.Expr]] = (),
    conditions: Sequence[sp.Symbol] = (),
    seed: int = 0,
    derived_text: str | None = None,
) -> Claim:
    """Compare a printed form with the derived object; find a correction or condition.

    ``facts`` are substitutions applied to both sides (e.g. the kinematics qdot = S V);
    ``conditions`` are symbols that may be set to zero to make the claim hold.
    """
    derived = sp.Matrix(derived)
    text = derived_text or fmt(derived)
    raw = sp.Matrix(printed.build(env))
    if raw.shape != derived.shape:
        return _shape_claim(printed, raw, derived, text)
    first = _judge(raw, derived, facts, seed, printed.id)
    if first.zero is True:
        return Claim(printed.id, printed.statement, text, "holds", note=_agree_note(first))
    if first.zero is None:
        return _undecided(printed, text, first)
    # the corrections that touch the printed form, found once for both searches (each
    # probe of an object's use reads the printed form again)
    corrections = candidate_corrections(printed, env)
    corrected = _search_corrections(printed, env, derived, facts, seed, raw, corrections)
    if corrected is not None:
        corr, op = corrected
        if op.zero is True:
            return Claim(
                printed.id,
                printed.statement,
                text,
                "corrected",
                note=f"correction: {corr.description}",
                results={"correction": corr},
            )
        return _undecided(printed, text, op, f"after '{corr.description}': ")

    def forms():  # each corrected form when its turn comes (the search stops at the first)
        yield None, raw
        for c in corrections:
            yield c, c.apply(printed, env)

    for corr, form in forms():
        found = _search_conditions(form, derived, facts, conditions, seed, printed.id)
        if found is not None and not (corr and merges_terms(corr, raw, form)):
            cond, op = found
            after = f", after correction: {corr.description}" if corr else ""
            if op.zero is True:
                return Claim(
                    printed.id,
                    printed.statement,
                    text,
                    "conditional",
                    condition=cond,
                    note=f"holds only if {cond}{after}",
                    results={"correction": corr},
                )
    res = _substitute(raw - derived, facts)
    return Claim(
        printed.id,
        printed.statement,
        text,
        "fails",
        note=f"residual printed - derived = {fmt(res.applyfunc(sp.simplify))}",
        counterexample=first.counterexample,
    )


def _judge(form, derived, facts, seed, tag, confirm: bool = True) -> Opinion:
    P, D = _substitute(form, facts), _substitute(derived, facts)
    return zero_opinion(P - D, [P, D], seed, tag, confirm)


def merges_terms(corr: Correction, raw: sp.Matrix, form: sp.Matrix) -> bool:
    """Does a glyph correction (a renamed symbol) merge or cancel printed terms, e.g. turn
    x' cos(phi) - y' cos(phi) into x' cos(phi) - x' cos(phi) = 0? No author prints t - t or
    t + t, so such a rename is no typesetting confusion and is not offered as a correction
    (the form is judged as printed). Object renames (``env_map``) are not glyph renames."""
    if not corr.symbol_map:
        return False
    return any(
        len(sp.Add.make_args(expanded(b))) < len(sp.Add.make_args(expanded(a)))
        for a, b in zip(raw, form, strict=True)
    )


#: A correction (or a condition) whose P - D, computed from P's and D's values, exceeds the
#: tolerance this many times over at a sampled point is not judged further
#: (:func:`_clearly_nonzero`).
CLEAR_FACTOR = 1e3


def _clearly_nonzero(form, derived, facts, seed, tag) -> bool:
    """Is the residual of ``form`` far from zero at one of the points :func:`_judge` samples?
    P's and D's values there (the functions :func:`zero_opinion` compiles for its scale),
    their difference over CLEAR_FACTOR times the tolerance at a point where both are finite:
    rounding, some 1e-16 of |P| + |D|, cannot bring P - D within it, so zero_opinion's own
    residual is not numerically zero either and the correction is rejected as before, without
    compiling P - D. Anything else: False (zero_opinion decides)."""
    P, D = _substitute(form, facts), _substitute(derived, facts)
    if any(e.has(sp.zoo, sp.nan, sp.oo, -sp.oo) for e in (*P, *D)):
        return False
    n = NUMERIC_POINTS
    pts = sample_points([*P, *D], seed, tag, n)  # the points of zero_opinion(P - D, [P, D])
    p, d = evaluate(P, pts, n), evaluate(D, pts, n)
    tol = REL_TOL * (1.0 + (np.abs(p) + np.abs(d)).max(axis=0))
    with np.errstate(invalid="ignore"):
        far = np.isfinite(p) & np.isfinite(d) & (np.abs(p - d) > CLEAR_FACTOR * tol)
    return bool(far.any())


def _search_corrections(printed, env, derived, facts, seed, raw, corrections=None):
    if corrections is None:
        corrections = candidate_corrections(printed, env)
    for corr in corrections:
        form = corr.apply(printed, env)
        if form.shape != derived.shape:
            continue
        tag = printed.id + corr.description
        if _clearly_nonzero(form, derived, facts, seed, tag):
            continue
        op = _judge(form, derived, facts, seed, tag, confirm=False)
        if op.numeric and not merges_terms(corr, raw, form):
            return corr, op
    return None


def _search_conditions(form, derived, facts, conditions, seed, tag):
    residual = _substitute(form - derived, facts)
    for sym in _condition_candidates(residual, conditions):
        sub = {sym: 0}
        at = (
            replaced(form, sub),
            replaced(derived, sub),
            [{k: replaced(v, sub) for k, v in f.items()} for f in facts],
        )
        if _clearly_nonzero(*at, seed, tag + sym.name):
            continue
        op = _judge(*at, seed, tag + sym.name, confirm=False)
        if op.numeric:
            return f"{sym.name} = 0", op
    return None


def _shape_claim(printed, raw, derived, text) -> Claim:
    if raw.is_zero_matrix and derived.is_zero_matrix:
        note = f"correction: printed with shape {raw.shape}, the object has shape {derived.shape}"
        return Claim(printed.id, printed.statement, text, "corrected", note=note)
    note = f"shape mismatch: printed {raw.shape}, derived {derived.shape}"
    return Claim(printed.id, printed.statement, text, "fails", note=note)


def _agree_note(op: Opinion) -> str:
    return f"symbolic residual 0; {_residual_text(op)}"


def _residual_text(op: Opinion) -> str:
    """The numeric residual as a note states it: the bound when it is numerically zero
    (its size at the points is rounding noise of this machine's arithmetic, whose digits
    change with the CPU's SIMD level), else its size to two digits."""
    if op.numeric:
        return f"numeric residual within {_TOL_TEXT} at {NUMERIC_POINTS} seeded points"
    return f"max residual {op.max_residual:.1e}"


def _undecided(printed, text, op: Opinion, prefix: str = "") -> Claim:
    why = (
        "numerically zero but SymPy found no proof"
        if op.numeric
        else "SymPy reduced it to zero but the numeric check disagrees"
    )
    return Claim(
        printed.id,
        printed.statement,
        text,
        "undecided",
        note=f"{prefix}{why} ({_residual_text(op)})",
    )


# --------------------------------------------------------------------------------------
# Sign checks (Lyapunov derivatives, definiteness)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SignOpinion:
    symbolic: bool | None
    numeric: bool
    counterexample: dict[str, float] | None
    how: str = "SymPy's assumptions"  # what proved the sign

    @property
    def holds(self) -> bool | None:
        """True/False when both opinions agree, None when they do not."""
        return agreed(self.symbolic, self.numeric)


def _is_half(h: sp.Expr) -> bool:
    """Is the argument h = u/2 (a coefficient with an even denominator)?"""
    c, rest = h.as_coeff_Mul()
    return bool(rest.free_symbols) and c.is_Rational and c.q % 2 == 0


def full_angles(expr: sp.Expr) -> sp.Expr:
    """Even products of half-angle sines and cosines in full angles: sin(u/2)^2 =
    (1 - cos u)/2, cos(u/2)^2 = (1 + cos u)/2, sin(u/2) cos(u/2) = sin(u)/2, so spellings
    of one function get one form (odd products are left as they are)."""
    expr = sp.expand(expr)
    halves = {a.args[0] for a in expr.atoms(sp.sin, sp.cos) if _is_half(a.args[0])}
    for h in sorted(halves, key=str):
        u = sp.expand(2 * h)
        sh, ch = sp.Dummy("sh"), sp.Dummy("ch")
        try:
            poly = sp.Poly(expr.xreplace({sp.sin(h): sh, sp.cos(h): ch}), sh, ch)
        except sp.PolynomialError:
            continue
        if any((i + j) % 2 for i, j in poly.monoms()):
            continue
        out = sp.Integer(0)
        for (i, j), c in zip(poly.monoms(), poly.coeffs(), strict=True):
            term = c * (sp.sin(u) / 2) ** min(i, j)
            i, j = i - min(i, j), j - min(i, j)
            term *= ((1 - sp.cos(u)) / 2) ** (i // 2) * ((1 + sp.cos(u)) / 2) ** (j // 2)
            out += term
        expr = sp.expand(out)
    return expr


def nonnegative_opinion(expr: sp.Expr, seed: int, tag: str) -> SignOpinion:
    """Is ``expr`` >= 0 for every value of its symbols allowed by their assumptions?"""
    expr = full_angles(expr)
    n = 4 * NUMERIC_POINTS
    pts = sample_points([expr], seed, tag, n)
    vals = evaluate(sp.Matrix([expr]), pts, n)[0]
    bad = ~(vals >= -REL_TOL * (1 + np.abs(vals)))
    real_bad = bad & np.isfinite(vals)  # a point where expr is real: a counterexample to read
    cex = _point(pts, int(np.argmax(real_bad if real_bad.any() else bad))) if bad.any() else None
    symbolic = None
    if cex is not None:  # confirm the counterexample exactly (the point is rational)
        val = _at_point(expr, cex)
        real = val.is_number and val.is_extended_real
        symbolic = False if (real and val < -1e-20) else None
    if not bad.any():
        for form in _sign_forms(expr):
            symbolic = form.is_nonnegative
            if symbolic is not None:
                break
        if symbolic is None:  # a quadratic form in state terms: principal minors
            symbolic = quadratic_nonnegative(expr)
            if symbolic:
                how = "the principal minors of its quadratic form in the state terms"
                return SignOpinion(symbolic, not bad.any(), cex, how)
    return SignOpinion(symbolic, not bad.any(), cex)


def _sign_forms(expr: sp.Expr) -> Iterator[sp.Expr]:
    """The spellings of ``expr`` whose sign SymPy's assumptions are asked in turn: the
    expression, its factored form, its half-angle form (cos u = 1 - 2 sin(u/2)^2) and that
    factored. Each is built when its turn comes: the first whose sign they read decides, and
    most are decided by the expression itself, so factoring the rest would buy nothing."""
    yield expr
    yield factor_once(expr)
    half_angle = sp.expand(expr.replace(sp.cos, lambda u: 1 - 2 * sp.sin(u / 2) ** 2))
    yield half_angle
    yield factor_once(half_angle)


def as_nonnegative(sym: sp.Symbol) -> sp.Symbol:
    """A stand-in for ``sym`` restricted to non-negative values."""
    return sp.Symbol(sym.name, nonnegative=True)


def check_sign(
    claim_id: str,
    statement: str,
    quantity: sp.Expr,
    *,
    sign: int = -1,
    conditions: Sequence[sp.Symbol | tuple[sp.Symbol, str]] = (),
    seed: int = 0,
) -> Claim:
    """Check ``sign * quantity >= 0`` (sign=-1: negative semi-definite) for all admissible values.

    Only a claim with a confirmed counterexample is searched for a condition: one symbol, then
    two, of ``conditions`` restricted to be non-negative (tried first) or set to zero. An entry
    ``(symbol, "zero")`` or ``(symbol, "nonneg")`` allows only that restriction.
    """
    expr = full_angles(-quantity if sign < 0 else quantity)
    text = fmt(factor_once(quantity))
    op = nonnegative_opinion(expr, seed, claim_id)
    if op.holds is True:
        return Claim(
            claim_id,
            statement,
            text,
            "holds",
            note=f"sign proven by {op.how}; no counterexample at seeded points",
        )
    if op.holds is None and op.numeric:  # before undecided: states farther from 0
        far = _far_counterexample(expr, seed, claim_id)
        if far is not None:
            return Claim(
                claim_id,
                statement,
                text,
                "fails",
                note=f"sign violated at {at_text(far)} (no counterexample with states within "
                f"1.5 of 0; found with states up to {FAR_STATES:g})",
                counterexample=far,
            )
    if op.holds is None and op.numeric:  # then where a principal minor is negative
        thin = _minor_counterexample(expr, seed, claim_id)
        if thin is not None:
            op = SignOpinion(False, False, thin)
    if op.holds is None:  # no counterexample, no proof: never rescued by a condition
        return Claim(
            claim_id,
            statement,
            text,
            "undecided",
            note=(
                f"no counterexample at {4 * NUMERIC_POINTS} seeded points; SymPy's assumptions "
                "prove the sign of neither the expression, its factored form, nor its "
                "half-angle form"
            ),
        )
    unproven = None  # a condition under which no counterexample is found, but no proof
    for combo in _sign_conditions(expr, conditions):
        sub = replaced(expr, {sym: make(sym) for sym, make, _, _ in combo})
        cond = " and ".join(label.format(sym.name) for sym, _, label, _ in combo)
        cop = nonnegative_opinion(sub, seed, claim_id + cond)
        if cop.holds is None and cop.numeric and unproven is None:
            unproven = cond
        if cop.holds is True:
            note = f"sign-definite only if {cond}"
            if op.counterexample:
                note += f"; without it, violated at {at_text(op.counterexample)}"
            return Claim(
                claim_id,
                statement,
                text,
                "conditional",
                condition=cond,
                note=note,
                counterexample=op.counterexample,
            )
    derived = _derived_condition(claim_id, statement, text, expr, op, seed)
    if derived is not None:
        return derived
    if unproven is not None:  # true there, perhaps: never 'fails' for want of a proof
        return Claim(
            claim_id,
            statement,
            text,
            "undecided",
            note=f"violated without conditions, at {at_text(op.counterexample)}; with {unproven} no "
            f"counterexample at {4 * NUMERIC_POINTS} seeded points, but the proof does not close",
            counterexample=op.counterexample,
        )
    # No condition rescues it: show it fails even under all of them at once, when it does.
    firsts = (next(_sign_conditions(expr, [c]), None) for c in conditions)
    combo = [single[0] for single in firsts if single]  # each condition's weakest restriction
    if combo:
        sub = replaced(expr, {sym: make(sym) for sym, make, _, _ in combo})
        cond = " and ".join(label.format(sym.name) for sym, _, label, _ in combo)
        strict = nonnegative_opinion(sub, seed, claim_id + "all:" + cond)
        if strict.holds is False:
            # a symbol set to zero is absent from the sampled point: record its value 0
            zeros = {sym.name: 0.0 for sym, _, _, is_zero in combo if is_zero}
            cex = dict(sorted({**strict.counterexample, **zeros}.items()))
            return Claim(
                claim_id,
                statement,
                text,
                "fails",
                note=f"sign violated even with {cond}, at {at_text(cex)}",
                counterexample=cex,
            )
    return Claim(
        claim_id,
        statement,
        text,
        "fails",
        note=f"sign violated at {at_text(op.counterexample)}",
        counterexample=op.counterexample,
    )


def _minor_counterexample(expr: sp.Expr, seed: int, tag: str) -> dict[str, float] | None:
    """A point where expr < 0, confirmed exactly, sought where a principal minor of expr's
    quadratic form in state terms is negative: seeded parameter points on the far side of
    :func:`derive.proof.definite.quadratic_condition`, the states along the form's smallest
    eigenvector there (:class:`derive.proof.definite.Truth`). For a form whose minors fail only on
    a thin slice of the sampled parameters (a stated condition off by a factor of 2, issue
    30), which the first searches miss; None if expr is no such form or none is found."""
    conds = quadratic_condition(expr)
    if not conds:
        return None
    params = {t for t in expr.free_symbols if not is_state(t)}
    params = sorted(params.union(*[c.free_symbols for c in conds]), key=lambda t: t.name)
    pts = sample_points([sp.Mul(*params)], seed, tag + ":minors", FAR_POINTS)
    _, _, off = condition_sides(conds, pts, FAR_POINTS)
    truth = Truth(expr, params, seed)
    for i in np.flatnonzero(off)[:16]:
        at = {t.name: round(float(pts[t][i]), 6) for t in params}
        for col in truth.directions([at[t.name] for t in params]).T:
            point = {
                **at,
                **{t.name: round(float(x), 6) for t, x in zip(truth.states, col, strict=True)},
            }
            val = _at_point(expr, point)
            if val.is_number and val.is_extended_real and val < -1e-20:
                return dict(sorted(point.items()))
    return None


#: How far from 0 the states of the second counterexample search reach (angles stay in
#: (-pi, pi]), and its points.
FAR_STATES = 6.0
FAR_POINTS = 512


def _far_counterexample(
    expr: sp.Expr, seed: int, tag: str, reach: float = FAR_STATES
) -> dict[str, float] | None:
    """A point where expr < 0, confirmed exactly, with the non-angle states drawn in
    [-FAR_STATES, FAR_STATES] (a cubic term such as v_r e_y (sin e_phi - e_phi) beats the
    squares only far from 0), or None. Only a claim the first search leaves undecided."""
    pts = sample_points([expr], seed, tag + ":far", FAR_POINTS)
    rng = _rng(seed, tag + ":far-states")
    for t in pts:
        if is_state(t) and "phi" not in t.name and "theta" not in t.name:
            pts[t] = np.round(rng.uniform(-reach, reach, FAR_POINTS), 4)
    vals = evaluate(sp.Matrix([expr]), pts, FAR_POINTS)[0]
    bad = np.isfinite(vals) & (vals < -REL_TOL * (1 + np.abs(vals)))
    for i in np.argsort(vals)[: min(8, int(bad.sum()))]:
        cex = _point(pts, int(i))
        val = _at_point(expr, cex)
        if val.is_number and val.is_extended_real and val < -1e-20:
            return cex
    return None


#: Agreement a derived condition needs with the sampled truth, and points per side.
CONDITION_AGREEMENT = 0.99
CONDITION_POINTS = 200


def condition_text(conditions: Sequence[sp.Basic]) -> str:
    return " and ".join(f"{fmt(c.lhs)} >= {fmt(c.rhs)}" for c in conditions)


def _derived_condition(claim_id, statement, text, expr, op, seed) -> Claim | None:
    """A sign claim refuted without conditions, as a quadratic form in state terms: the
    condition on the gains from its open principal minors (sufficient by Sylvester's
    criterion), checked numerically on both sides. None if that does not apply."""
    conds = quadratic_condition(expr)
    if not conds:
        return None
    cond = condition_text(conds)
    agreement = checked_condition(expr, conds, sample_points, seed, claim_id, CONDITION_POINTS)
    checked = agreement.text()
    if not agreement.ok(CONDITION_AGREEMENT):
        return Claim(
            claim_id,
            statement,
            text,
            "undecided",
            note=f"sufficient by principal minors: {cond}, but not necessary: {checked}",
            counterexample=op.counterexample,
        )
    note = (
        f"principal minors of the quadratic form in the state terms: {cond}; {checked}; "
        f"without it, violated at {at_text(op.counterexample)}"
    )
    return _conditional(claim_id, statement, text, conds, cond, note, op.counterexample)


def _conditional(claim_id, statement, text, conds, cond: str, note: str, cex) -> Claim:
    """A claim that holds under the derived conditions ``conds`` (``cond``: their text),
    refuted without them at ``cex``."""
    return Claim(
        claim_id,
        statement,
        text,
        "conditional",
        condition=cond,
        note=note,
        counterexample=cex,
        results={"conditions": conds},
    )


def relation_text(relations: Sequence[sp.Basic]) -> str:
    """Relations as text, each with its own operator (a >= b, a > b, a < b)."""
    ops = {
        sp.GreaterThan: ">=",
        sp.StrictGreaterThan: ">",
        sp.StrictLessThan: "<",
        sp.LessThan: "<=",
    }
    return " and ".join(f"{fmt(c.lhs)} {ops[type(c)]} {fmt(c.rhs)}" for c in relations)


def _strict(c: sp.Basic) -> sp.Basic:
    """``a >= b`` as the strict ``a > b``, written with positive terms where it can be
    (-k_x > -1 as k_x < 1)."""
    lhs, rhs = c.lhs, c.rhs
    if lhs.could_extract_minus_sign() and (rhs == 0 or rhs.could_extract_minus_sign()):
        return sp.StrictLessThan(-lhs, -rhs, evaluate=False)
    return sp.StrictGreaterThan(lhs, rhs, evaluate=False)


def _definite_condition(claim_id, statement, text, W, sign, seed) -> Claim | None:
    """A function refuted as positive definite that is a quadratic form in state terms (x,
    sin x, sin(x/2) of 1 - cos x): the condition on the gains under which its matrix is
    positive definite (Sylvester, the same minors as a sign claim's, strict), checked
    numerically on both sides like a sign claim's. None if that does not apply."""
    conds = quadratic_condition(W)
    if not conds:
        return None
    agreement = checked_condition(W, conds, sample_points, seed, claim_id, CONDITION_POINTS)
    if not agreement.ok(CONDITION_AGREEMENT):
        return None
    strict = [_strict(c) for c in conds]
    cond = relation_text(strict)
    note = (
        f"positive definite where its quadratic form in the state terms is (Sylvester): "
        f"{cond}; {agreement.text()}; without it, W < 0 at {at_text(sign.counterexample)}"
    )
    return _conditional(claim_id, statement, text, strict, cond, note, sign.counterexample)


def _sign_conditions(expr: sp.Expr, conditions: Sequence[sp.Symbol | tuple[sp.Symbol, str]]):
    """Single conditions, then pairs: a symbol set to zero, or restricted to be non-negative."""
    weaker = (as_nonnegative, "{} >= 0", False)  # tried first: a weaker assumption is better
    zero = (lambda t: sp.S.Zero, "{} = 0", True)

    def kinds(entry):
        sym, only = entry if isinstance(entry, tuple) else (entry, None)
        allowed = {"nonneg": (weaker,), "zero": (zero,)}.get(only, (weaker, zero))
        return sym, [k for k in allowed if not (k is weaker and sym.is_nonnegative)]

    singles = [
        (sym, make, label, is_zero)
        for sym, ks in map(kinds, conditions)
        if expr.has(sym)
        for make, label, is_zero in ks
    ]
    yield from ([c] for c in singles)
    for i, c1 in enumerate(singles):
        for c2 in singles[i + 1 :]:
            if c1[0] != c2[0]:
                yield [c1, c2]


def _factored(expr: sp.Expr) -> sp.Expr:
    """factor(simplify(expr)), without simplify where it cannot change the factored form: a
    rational function of symbols, or one once sin^2 + cos^2 = 1 removes its trig functions
    (a minor of M(q): its angle cancels); factor's form of a rational function is canonical."""
    if is_rational_function(expr):
        return factor_once(expr)
    free = trig_free_form(expr)
    return factor_once(free if free is not None else simplify_once(expr))


def check_positive_definite(
    claim_id: str, statement: str, matrices: Mapping[str, sp.Matrix], *, seed: int = 0
) -> Claim:
    """Symmetric positive definite for every admissible parameter value?

    Symbolic: symmetry, and every leading principal minor positive by SymPy's assumptions
    (Sylvester's criterion). Numeric: the smallest eigenvalue at seeded random points.
    """
    parts = []
    for name, mat in matrices.items():
        if any(ei.has(sp.zoo, sp.nan, sp.oo, -sp.oo) for ei in mat):  # (0/0 at x = 0 ...)
            return Claim(claim_id, statement, name, "undecided", note=f"{name} is undefined")
        if not all(provably_zero(ei) for ei in mat - mat.T):
            return Claim(claim_id, statement, name, "fails", note=f"{name} is not symmetric")
        minors = [_factored(mat[:i, :i].det()) for i in range(1, mat.rows + 1)]
        symbolic = [mi.is_positive for mi in minors]
        n = NUMERIC_POINTS
        pts = sample_points(list(mat), seed, claim_id + name, n)
        vals = evaluate(mat, pts, n)
        bad = np.flatnonzero(~np.all(np.isfinite(vals), axis=0))
        if bad.size:  # not real (a complex entry: evidence) or undefined at a seeded point
            point = _point(pts, int(bad[0]))
            unreal = [u for u in (_not_real_at(ei, point) for ei in mat) if u is not None]
            if unreal:
                return Claim(
                    claim_id,
                    statement,
                    name,
                    "fails",
                    note=f"{name} is not real at {at_text(point)} (an entry {unreal[0]})",
                    counterexample=point,
                )
            return Claim(
                claim_id,
                statement,
                name,
                "undecided",
                note=f"{name} is undefined at {at_text(point)}",
            )
        low = min(
            np.linalg.eigvalsh(vals[:, i].reshape(mat.rows, mat.cols)).min() for i in range(n)
        )
        if low <= 0:
            return Claim(
                claim_id, statement, name, "fails", note=f"{name} has eigenvalue {low:.3g}"
            )
        if not all(v is True for v in symbolic):
            return Claim(claim_id, statement, name, "undecided", note=f"minors of {name}: {minors}")
        parts.append(f"{name}: leading minors {', '.join(fmt(mi) for mi in minors)}")
    return Claim(
        claim_id,
        statement,
        "; ".join(parts),
        "holds",
        note="Sylvester's criterion with positive parameters; smallest eigenvalue > 0 at seeded points",
    )


def _vanishing_point(
    W: sp.Expr, variables: Sequence[sp.Symbol], hess: sp.Matrix, seed: int, tag: str
):
    """A point x != 0 with W(x) <= 0 (a witness that W is not positive definite), or None.

    Tried: each variable's axis and each null direction of the Hessian at 0 (at seeded
    parameter values), at radii 1e-3 ... 1, then seeded random points near 0."""
    params = sample_points([W], seed, tag + ":pd", 8)
    params = {k: v for k, v in params.items() if k not in set(variables)}
    f = lambdified([list(variables), *params], W)
    hf = lambdified(list(params), hess)
    rng = _rng(seed, tag + ":pdpts")
    n = len(variables)
    for i in range(8):
        pv = [params[k][i] for k in params]
        with np.errstate(all="ignore"):
            Hn = np.array(hf(*pv), dtype=float)
        dirs = list(np.eye(n))
        if np.all(np.isfinite(Hn)):
            lam, vec = np.linalg.eigh(Hn)
            dirs += [vec[:, j] for j in range(n) if lam[j] <= 1e-9 * max(1.0, abs(lam).max())]
        dirs += list(rng.normal(size=(16, n)))
        for direction in dirs:
            for radius in (1e-3, 1e-2, 1e-1, 0.5, 1.0):
                for sign in (1.0, -1.0):
                    x = sign * radius * np.asarray(direction) / np.linalg.norm(direction)
                    with np.errstate(all="ignore"):
                        val = float(f(list(x), *pv))
                    if np.isfinite(val) and val <= 1e-14 * radius**2:
                        point = {t.name: float(v) for t, v in zip(variables, x, strict=True)}
                        point.update({k.name: float(params[k][i]) for k in params})
                        point = {k: round(v, 6) for k, v in sorted(point.items())}
                        exact = _at_point(W, point)
                        if (
                            any(point[t.name] != 0 for t in variables)
                            and exact.is_number
                            and exact.is_extended_real
                            and exact <= 1e-20
                        ):
                            return point
    return None


def _numerically_zero(expr: sp.Expr) -> bool:
    """|expr| < 1e-12 at 16 seeded points of its symbols (a hidden 0 such as
    1 - cos(u)^2 - sin(u)^2)."""
    pts = sample_points([expr], 0, "zero?", 16)
    vals = evaluate(sp.Matrix([expr]), pts, 16)[0]
    return bool(np.all(np.abs(vals) < 1e-12))


def even_order_bound(W: sp.Expr, variables: Sequence[sp.Symbol]) -> str | None:
    """Definiteness beyond the Hessian: W = sum of terms, each proven >= 0, and for every
    variable x one term in x alone whose Taylor series at 0 starts with c x^(2k), c > 0
    (so it vanishes near 0 only at x = 0); then W > 0 near 0 for x != 0. Returns those terms
    as text, or None."""
    terms = sp.Add.make_args(W)  # as written: (1 - cos x)^2 stays one term
    grouped: dict[frozenset, sp.Expr] = {}
    for term in terms:  # terms in the same variables taken together ((1 - cos x)^2 expanded)
        key = frozenset(term.free_symbols & set(variables))
        grouped[key] = grouped.get(key, 0) + term
    if frozenset() in grouped:  # a constant apart from the terms: not this argument
        return None
    if not all(
        any(f.is_nonnegative for f in (g, factor_once(g), factor_once(full_angles(g))))
        for g in grouped.values()
    ):
        return None
    witnesses = []
    for x in variables:
        g = grouped.get(frozenset({x}))
        if g is None:
            return None
        # in full angles first: a term that is 0 as spelled (1 - cos(x/2)^2 - sin(x/2)^2)
        # is 0, and a term 0 at sampled points gets no series (SymPy's series of a hidden 0
        # ran past any time limit): it vanishes away from 0, so it is no witness
        h = full_angles(g)
        if _numerically_zero(h):
            return None
        lead = sp.series(h, x, 0, 9).removeO().as_poly(x)
        if lead is None or lead.is_zero:
            return None
        k = min(m[0] for m in lead.monoms())
        if k % 2 or not lead.coeff_monomial(x**k).is_positive:
            return None
        witnesses.append(fmt(factor_once(g)))
    return ", ".join(witnesses)


def _rationalized(W: sp.Expr, variables: Sequence[sp.Symbol]) -> sp.Expr:
    """Each sqrt(A) of a state written sqrt(A0) + (A - A0)/(sqrt(A) + sqrt(A0)), A0 = A at
    x = 0 (when provably positive): sqrt(1 + q) - 1 becomes q/(sqrt(1 + q) + 1), whose sign
    SymPy reads from that of q."""
    origin = {v: 0 for v in variables}
    subs = {}
    for node in W.atoms(sp.Pow):
        if node.exp != sp.Rational(1, 2) or not node.base.has(*variables):
            continue
        A0 = simplify_once(node.base.subs(origin))
        if A0.is_positive:
            subs[node] = sp.sqrt(A0) + (node.base - A0) / (node + sp.sqrt(A0))
    return W.xreplace(subs) if subs else W


def _spellings(W: sp.Expr, variables: Sequence[sp.Symbol]) -> list[sp.Expr]:
    """Other spellings of W whose sign SymPy's assumptions may read where W's they do not:
    monotone transforms of squares rationalized (:func:`_rationalized`), and the terms in
    the same state variables taken over one denominator (1 - 1/(1 + q) as q/(1 + q))."""
    out = []
    for form in (W, _rationalized(W, variables)):
        groups: dict[frozenset, sp.Expr] = {}
        for term in sp.Add.make_args(form):
            key = frozenset(term.free_symbols & set(variables))
            groups[key] = groups.get(key, 0) + term
        together = sp.Add(*(sp.factor(sp.together(g)) for g in groups.values()))
        out += [f for f in (form, together) if f != W and f not in out]
    return out


#: How far (each state that is not an angle in [-PD_REACH, PD_REACH]) a positive-definite
#: claim without a proof of W >= 0 is searched for W < 0.
PD_REACH = 30.0


def _not_real_at(expr: sp.Expr, point: Mapping[str, float] | None) -> str | None:
    """The value of ``expr`` at the (rational) point, as text, when it is not real there
    (evaluated to 30 digits: an imaginary part that is clearly nonzero), else None."""
    if point is None:
        return None
    val = _at_point(expr, point)
    if not val.is_number:
        return None
    re, im = val.as_real_imag()
    if not (im.is_number and abs(float(im)) > 1e-20):
        return None
    return f"{float(re):.4g} {'+' if float(im) >= 0 else '-'} {abs(float(im)):.4g} i"


def check_positive_function(
    claim_id: str,
    statement: str,
    W: sp.Expr,
    variables: Sequence[sp.Symbol],
    *,
    seed: int = 0,
) -> Claim:
    """Is W a Lyapunov candidate in ``variables``: W(0) = 0, W >= 0, and W > 0 near 0 (x != 0)?

    Positive definiteness near 0 is shown by a positive definite Hessian at 0; it is refuted
    by a point x != 0 with W(x) <= 0, confirmed exactly at a rational point."""
    origin = {v: 0 for v in variables}
    text = f"W = {fmt(W)}"
    at0 = simplify_once(W.subs(origin))
    if at0 != 0:
        return Claim(claim_id, statement, text, "fails", note=f"W(0) = {fmt(at0)}, not 0")
    sign = nonnegative_opinion(W, seed, claim_id)
    unreal = _not_real_at(W, sign.counterexample)
    if unreal is not None:  # no real candidate: a complex value is evidence of its own
        return Claim(
            claim_id,
            statement,
            text,
            "fails",
            note=f"W is not real at {at_text(sign.counterexample)} (W = {unreal})",
            counterexample=sign.counterexample,
        )
    for form in _spellings(W, variables) if sign.holds is None else ():
        other = nonnegative_opinion(form, seed, claim_id)
        if other.holds is True:  # the same function, a spelling SymPy's assumptions read
            sign = other
            break
    far = _far_counterexample(W, seed, claim_id, PD_REACH) if sign.holds is None else None
    if far is not None:  # W >= 0 is claimed everywhere: a cross term beats sqrt(1 + q) - 1 far
        # out; a counterexample as any other (a quadratic form's condition is still derived)
        sign = SignOpinion(False, False, far)
    if sign.holds is False:
        derived = _definite_condition(claim_id, statement, text, W, sign, seed)
        if derived is not None:
            return derived
        return Claim(
            claim_id,
            statement,
            text,
            "fails",
            note=f"W < 0 at {at_text(sign.counterexample)}",
            counterexample=sign.counterexample,
        )
    hess = sp.hessian(W, list(variables)).subs(origin).applyfunc(simplify_once)
    pd = check_positive_definite(claim_id, statement, {"Hessian of W at 0": hess}, seed=seed)
    if pd.status == "holds" and sign.holds is True:
        return Claim(
            claim_id,
            statement,
            f"{text}; {pd.derived}",
            "holds",
            note=(
                f"W(0) = 0; W >= 0 proven by {sign.how}, no counterexample at seeded "
                f"points; {pd.note}, so W > 0 near 0 (x != 0)"
            ),
        )
    if sign.holds is not False and pd.status != "holds":  # numeric: no counterexample
        lower = even_order_bound(W, variables)
        if lower is not None:
            return Claim(
                claim_id,
                statement,
                text,
                "holds",
                note=(
                    "W(0) = 0; the Hessian at 0 is singular, but W is a sum of proven "
                    f"terms >= 0 of which {lower} vanish near 0 only at 0 (each of even leading "
                    "order with a positive coefficient), so W > 0 near 0 (x != 0)"
                ),
            )
    witness = _vanishing_point(W, variables, hess, seed, claim_id)
    if witness is not None:
        return Claim(
            claim_id,
            statement,
            text,
            "fails",
            note=f"not positive definite: W = 0 or less at x != 0, at {at_text(witness)}",
            counterexample=witness,
        )
    tried = []
    if sign.holds is None:
        tried.append("no proof that W >= 0 and no counterexample")
    if pd.status != "holds":
        tried.append(f"Hessian at 0 not shown positive definite ({pd.note})")
    tried.append("no x != 0 with W(x) <= 0 along the axes, the Hessian's null directions or near 0")
    tried.append("no lower bound by terms of even leading order in one variable each")
    return Claim(claim_id, statement, text, "undecided", note="; ".join(tried))
