"""The mutation run's oracle: is a mutated claim wrong? Numbers only, no proof search
(:mod:`derive.checker.mutation` judges each mutant with the checker and scores it against
this)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sympy as sp

from derive.algebra.numeric import lambdified
from derive.checker.checker import Checker, printed_namespace
from derive.proof.claimfile import ClaimEntry, ClaimFile
from derive.proof.compare import Claim, Printed, _judge, _substitute, evaluate, sample_points
from derive.proof.reader import parse_relation
from derive.proof.vocabulary import is_state


def _equals_parts(checker: Checker, entry: ClaimEntry, cf: ClaimFile, correction=None):
    """(printed, derived, facts) of an equals claim, the printed form after ``correction``."""
    defs = checker._defs(cf)
    loop = checker.loop(entry, defs)
    env = checker.env(loop)
    build = checker.equals_builder(entry, defs)
    raw = correction.apply(Printed(entry.id, "", build), env) if correction else build(env)
    derived = checker.derived(entry, loop, raw.shape)
    return raw, derived, [loop.fact(f) for f in entry.get("facts", [])]


def _same(a: sp.Matrix, b: sp.Matrix, facts, seed: int, tag: str) -> bool:
    # the oracle reads only the numeric opinion: a nonzero residual needs no exact confirmation
    return (
        a.shape == b.shape and _judge(a, b, facts, seed + 1, "oracle:" + tag, confirm=False).numeric
    )


def oracle_wrong(
    checker: Checker,
    mutant: tuple[ClaimEntry, ClaimFile],
    original: tuple[ClaimEntry, ClaimFile, Claim],
    seed: int,
) -> bool | None:
    """True when the mutant is a wrong form: it equals neither the derived object nor, after
    the original's own correction, the original printed form (equivalent mutants: False).
    None where only the checker can say (a sign under a changed law)."""
    entry, cf = mutant
    o_entry, o_cf, o_claim = original
    if entry.kind == "system_rates":  # the file's rates against the derived ones, numerically
        rates, derived, _ = checker.system_tie(entry, cf)
        return derived is None or not _same(rates, derived, [], seed, entry.id)
    if entry.kind == "equals":
        corr = (o_claim.results or {}).get("correction")
        raw, derived, facts = _equals_parts(checker, entry, cf, corr)
        o_raw, o_derived, o_facts = _equals_parts(checker, o_entry, o_cf, corr)
        if raw.shape != derived.shape:
            return True
        error = _substitute(raw - derived, facts)
        if _same(error, sp.zeros(*error.shape), [], seed, entry.id):
            return False  # a correct form: a repair, or an equivalent change
        # the same error as the original's (after its correction): the same truth
        o_error = _substitute(o_raw - o_derived, o_facts)
        return not _same(error, o_error, [], seed, entry.id)
    defs = checker._defs(cf)
    loop = checker.loop(entry, defs)
    env = checker.env(loop)
    relations = _stated_set(checker, entry, cf, o_claim)
    if entry.kind in ("positive_definite", "nonnegative", "nonpositive") and relations:
        if entry.get("expression") is not None:  # false somewhere inside the stated set?
            return _wrong_on_set(checker, entry, cf, relations, seed)
    if entry.kind == "positive_definite" and entry.get("expression") is not None:
        W = checker._printed_parts(entry, "expression", defs, env)[0][0, 0]
        variables = [checker.symbol(entry, "variables", v, defs) for v in entry.get("variables")]
        return not _numerically_pd(W, variables, seed)
    if entry.kind == "positive_definite" and entry.get("matrices") is not None:
        mats = checker._printed_parts(entry, "matrices", defs, env)
        return not all(_numerically_spd(m, seed) for m in mats)
    if entry.kind in ("nonnegative", "nonpositive") and entry.get("object") is not None:
        q = checker.derived(entry, loop, None)
        q0 = checker.derived(o_entry, checker.loop(o_entry, checker._defs(o_cf)), None)
        return False if _same(q, q0, [], seed, entry.id) else None
    return None


#: Parameter points the condition oracle keeps inside a stated condition, and the draws
#: it makes to find them (positive symbols log-uniform over [0.03, 30], so a threshold off
#: by a factor of 2 has points on both sides).
CONDITION_POINTS, CONDITION_DRAWS = 48, 20000


def _assumed_points(
    relations: Sequence[sp.Basic], syms: Sequence[sp.Symbol], seed: int, stability: bool
) -> dict[sp.Symbol, np.ndarray] | None:
    """Seeded parameter points satisfying every relation (None: too few found). Positive
    symbols log-uniform over [0.03, 30]; the others as the checker samples them (for a
    stability claim v_r > 0, the domain of its verdict)."""
    from derive.proof.stability import domain

    rng = np.random.default_rng([seed, 30])
    draws = {}
    for t in syms:
        if t.is_positive or t.is_nonnegative or (stability and t.name == "v_r"):
            draws[t] = 10 ** rng.uniform(-1.5, 1.5, CONDITION_DRAWS)
        else:
            lo, hi = domain(t) if stability else (-1.5, 1.5)
            draws[t] = rng.uniform(lo, hi, CONDITION_DRAWS)
    keep = np.ones(CONDITION_DRAWS, dtype=bool)
    for rel in relations:
        args = sorted(rel.free_symbols, key=str)
        if not set(args) <= set(draws):
            return None
        lhs, rhs = lambdified(args, rel.lhs - rel.rhs)(*[draws[t] for t in args]), 0.0
        keep &= np.broadcast_to(
            {">": lhs > rhs, ">=": lhs >= rhs, "<": lhs < rhs, "<=": lhs <= rhs}.get(
                rel.rel_op, np.isclose(lhs, rhs)
            ),
            keep.shape,
        )
    idx = np.flatnonzero(keep)[:CONDITION_POINTS]
    if len(idx) < 8:
        return None
    return {t: v[idx] for t, v in draws.items()}


def _hessian_min(q: sp.Expr, state: Sequence[sp.Symbol], params: Sequence[sp.Symbol]):
    """The smallest eigenvalue of q's Hessian at state 0, as a function of the parameters."""
    hess = sp.hessian(q, list(state)).subs({v: 0 for v in state})
    if hess.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        return lambda *pv: -np.inf  # undefined at 0: no positive Hessian
    h = lambdified(list(params), hess)

    def smallest(*pv: float) -> float:
        H = np.array(h(*pv), dtype=complex)
        if not np.all(np.isfinite(H)) or np.abs(H.imag).max() > 1e-12:
            return -np.inf  # undefined or not real at 0: no positive Hessian
        return float(np.linalg.eigvalsh((H.real + H.real.T) / 2).min())

    return smallest


def _relations(checker: Checker, entry: ClaimEntry, cf: ClaimFile, texts) -> list | None:
    """The relations of condition texts in the claim's symbols (None: the reader refuses one)."""
    defs = checker._defs(cf)
    ns = printed_namespace(checker.env(checker.loop(entry, defs)), defs)
    try:
        return [parse_relation(t, ns, f"{entry.where}: field 'assume'") for t in texts]
    except ValueError:
        return None


def _stated_set(checker: Checker, entry: ClaimEntry, cf: ClaimFile, original: Claim) -> list:
    """The parameter set a mutant of a sign or positive-definite claim is judged on: the
    claim's stated conditions (``assume``), and, where the original reads ``conditional``,
    the condition it holds under (a mutant true wherever the original is has the original's
    truth: a cross term's sign flipped under Sylvester's k_x < 1). Empty: everywhere."""
    relations = _relations(checker, entry, cf, entry.get("assume") or []) or []
    if original.status == "conditional" and original.condition:
        own = _relations(checker, entry, cf, original.condition.split(" and "))
        relations += own or []
    return relations


def condition_wrong(checker: Checker, entry: ClaimEntry, cf: ClaimFile, seed: int) -> bool | None:
    """The oracle of a claim with stated conditions (``assume``): is it false somewhere on the
    set they describe? Numbers only, at seeded parameter points inside the set
    (:func:`_assumed_points`): a sign claim is false where its quantity has the wrong sign at
    a seeded state or its Hessian at 0 a negative eigenvalue; a positive-definite one where
    W(0) != 0, W < 0 or the Hessian is not positive; a stability claim (without values)
    where f(0) != 0 or the Jacobian at 0 has an eigenvalue with Re > 0 (True), and true when
    every point's eigenvalues have Re < 0 (an eigenvalue on the axis: None, no oracle)."""
    relations = _relations(checker, entry, cf, entry.get("assume"))
    if relations is None:
        return True  # a condition the reader refuses: the checker refuses the claim too
    return _wrong_on_set(checker, entry, cf, relations, seed)


def _wrong_on_set(checker: Checker, entry: ClaimEntry, cf: ClaimFile, relations, seed: int):
    """Is the claim false at a seeded parameter point satisfying ``relations``?
    (:func:`truth_on_set`'s first answer)"""
    return truth_on_set(checker, entry, cf, relations, seed)[0]


def truth_on_set(
    checker: Checker, entry: ClaimEntry, cf: ClaimFile, relations, seed: int
) -> tuple[bool | None, bool]:
    """(wrong, partly): is the claim false at a seeded parameter point satisfying
    ``relations`` (see :func:`condition_wrong`), and, for a sign or positive-definite claim,
    is it true at some of them (a ``conditional`` verdict is then its category)? A value
    that is not real (NaN: a sqrt of a negative number) at a seeded state is a false point
    too: W is no real function there."""
    from derive.checker.stability_claims import _field

    defs = checker._defs(cf)
    loop = checker.loop(entry, defs)
    env = checker.env(loop)
    if entry.kind == "stability":
        if entry.get("values") is not None:
            return None, False
        f, state, _, _ = _field(loop)
        state = list(state)
        quantity = None
    else:
        if entry.kind == "positive_definite":
            if entry.get("expression") is None:
                return None, False
            q = checker._printed_parts(entry, "expression", defs, env)[0][0, 0]
            state = [checker.symbol(entry, "variables", v, defs) for v in entry.get("variables")]
        else:
            if entry.get("expression") is not None:
                q = checker._printed_parts(entry, "expression", defs, env)[0][0, 0]
            else:
                q = checker.derived(entry, loop, None)[0, 0]
            q = -q if entry.kind == "nonpositive" else q
            state = sorted((t for t in q.free_symbols if is_state(t)), key=str)
        quantity, f = q, None
    exprs = [quantity] if f is None else list(f)
    params = set().union(*[e.free_symbols for e in [*exprs, *relations]]) - set(state)
    params = sorted(params, key=str)
    pts = _assumed_points(relations, params, seed, entry.kind == "stability")
    if pts is None:
        return None, False
    rng = np.random.default_rng([seed, 31])
    n = CONDITION_POINTS if not params else len(next(iter(pts.values())))
    if f is not None:
        f0 = lambdified(params, f.subs({v: 0 for v in state}))
        jac = lambdified(params, f.jacobian(state).subs({v: 0 for v in state}))
        undecided = False
        for i in range(n):
            pv = [pts[t][i] for t in params]
            if np.abs(np.array(f0(*pv), dtype=float)).max() > 1e-9:
                return True, False
            top = np.linalg.eigvals(np.array(jac(*pv), dtype=float)).real.max()
            if top > 1e-7:
                return True, False
            undecided |= top > -1e-7
        return (None, False) if undecided else (False, False)
    g = lambdified([state, *params], quantity)
    low = _hessian_min(quantity, state, params)
    floor = 1e-9 if entry.kind == "positive_definite" else -1e-9
    hess = sp.hessian(quantity, list(state)).subs({v: 0 for v in state})
    if entry.kind == "positive_definite" and hess.has(sp.zoo, sp.nan, sp.oo, -sp.oo):

        def low(*pv):  # no Hessian at 0: W > 0 near 0 instead
            return 1.0 if _positive_near_0(g, len(state), pv, rng) else -np.inf

    false_at = 0
    for i in range(n):
        pv = [pts[t][i] for t in params]
        false_at += bool(
            (
                entry.kind == "positive_definite"
                and not abs(_value(g, np.zeros(len(state)), pv)) <= 1e-12
            )
            or _negative_somewhere(g, state, pv, rng)
            or low(*pv) <= floor
        )
    return (False, False) if not false_at else (True, false_at < n)


def _value(g, x, pv) -> complex:
    """g at the state x (a float array: numpy's division, so 0/0 is NaN, not Python's
    ZeroDivisionError) and parameters pv; NaN where it is undefined."""
    with np.errstate(all="ignore"):
        try:
            return complex(g(np.asarray(x, dtype=float), *pv))
        except (ZeroDivisionError, ValueError, OverflowError):
            return complex(np.nan)


#: The scales of the oracle's random states ([-1.5, 1.5] times each; states that are not
#: angles also at 30: a cross term beats sqrt(1 + e^2) - 1 only far from 0).
STATE_SCALES = (0.05, 1.0, 30.0)


def _negative_somewhere(g, state: Sequence[sp.Symbol], pv, rng) -> bool:
    """g(x) < 0 or not real (NaN) at one of 40 seeded states per scale (:data:`STATE_SCALES`;
    angles kept in [-1.5, 1.5])."""
    angle = np.array(["phi" in t.name or "theta" in t.name for t in state])
    for scale in STATE_SCALES:
        for _ in range(40):
            x = rng.uniform(-1.5, 1.5, len(state)) * np.where(angle, min(scale, 1.0), scale)
            val = _value(g, x, pv)
            if not np.isfinite(val) or abs(val.imag) > 1e-12 or val.real < -1e-12:
                return True
    return False


def _positive_near_0(g, n: int, pv, rng) -> bool:
    """g(x) > 0 at 40 seeded directions at radii 1e-3, 1e-2 and 0.1 (W > 0 near 0, x != 0,
    where W has no Hessian at 0: (e_x^2 + e_y^2)/(1 + sqrt(e_x^2 + e_y^2)) is not twice
    differentiable there, yet positive definite)."""
    for radius in (1e-3, 1e-2, 0.1):
        for _ in range(40):
            u = rng.normal(size=n)
            val = _value(g, radius * u / np.linalg.norm(u), pv)
            if not np.isfinite(val) or abs(val.imag) > 1e-12 or val.real <= 0:
                return False
    return True


def _numerically_pd(W: sp.Expr, variables: Sequence[sp.Symbol], seed: int) -> bool:
    """W(0) = 0, W >= 0 at seeded points, and the Hessian at 0 has a positive smallest
    eigenvalue at seeded parameter values (all evaluated numerically; where the Hessian at 0
    is undefined, W > 0 at seeded points near 0 instead: :func:`_positive_near_0`)."""
    hess = sp.hessian(W, list(variables)).subs({v: 0 for v in variables})
    undefined = hess.has(sp.zoo, sp.nan, sp.oo, -sp.oo)
    if undefined:
        hess = sp.zeros(*hess.shape)
    pts = sample_points([W], seed, "oracle-pd", 16)
    params = {k: v for k, v in pts.items() if k not in set(variables)}
    f = lambdified([list(variables), *params], W)
    h = lambdified(list(params), hess)
    rng = np.random.default_rng([seed, 32])
    for i in range(16):
        pv = [params[k][i] for k in params]
        if not abs(_value(f, np.zeros(len(variables)), pv)) <= 1e-12:
            return False  # W(0) != 0, or undefined
        x = [float(pts[v][i]) if v in pts else 0.0 for v in variables]
        val = _value(f, x, pv)
        if not np.isfinite(val) or abs(val.imag) > 1e-12 or val.real < -1e-12:
            return False  # negative, or not real (W is no real function there)
        if _negative_somewhere(f, variables, pv, rng):
            return False
        if undefined:
            if not _positive_near_0(f, len(variables), pv, rng):
                return False
            continue
        H = np.array(h(*pv), dtype=complex)
        if not np.all(np.isfinite(H)) or np.abs(H.imag).max() > 1e-12:
            return False  # (a Hessian undefined or not real at 0: no positive one)
        if np.linalg.eigvalsh((H.real + H.real.T) / 2).min() <= 1e-9:
            return False
    return True


def _numerically_spd(M: sp.Matrix, seed: int) -> bool:
    pts = sample_points(list(M), seed, "oracle-spd", 32)
    vals = evaluate(M, pts, 32)
    for i in range(32):
        A = vals[:, i].reshape(M.rows, M.cols)
        if not np.allclose(A, A.T, atol=1e-12) or np.linalg.eigvalsh((A + A.T) / 2).min() <= 0:
            return False
    return True


def oracle_judgement(
    checker: Checker,
    mutant: tuple[ClaimEntry, ClaimFile],
    original: tuple[ClaimEntry, ClaimFile, Claim],
    seed: int,
    condition: bool,
) -> tuple[bool | None, bool]:
    """(wrong, partly) of a mutant: :func:`condition_wrong` for a mutated stated condition
    (``condition``), else :func:`oracle_wrong`; ``partly``: a sign or positive-definite claim
    false at some seeded parameter points of its set and true at others."""
    entry, cf = mutant
    if condition:
        relations = _relations(checker, entry, cf, entry.get("assume"))
        if relations is None:
            return True, False
        return truth_on_set(checker, entry, cf, relations, seed)
    if (
        entry.kind in ("positive_definite", "nonnegative", "nonpositive")
        and entry.get("expression") is not None
    ):
        relations = _stated_set(checker, entry, cf, original[2])
        if relations:
            return truth_on_set(checker, entry, cf, relations, seed)
    return oracle_wrong(checker, mutant, original, seed), False
