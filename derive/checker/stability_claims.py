"""Stability claims (kind ``stability``): does the claim's closed loop bring e to 0?

The loop is the claim's kinematic law on the error dynamics of its tracked point (with a
dynamic law: the (e, z) loop), with a constant reference and d kept; removable
singularities (sin x/x, ...) are smoothed first (:func:`derive.proof.stability.removable`).

* A loop whose f(0) does not vanish even at d = 0 has no equilibrium at e = 0: ``fails``,
  with the numeric e* it settles at.
* With ``values`` the numbers decide: e* there, the eigenvalues of J(e*); on the imaginary
  axis a curve of equilibria through 0 (not asymptotic) or LaSalle with W (asymptotic).
* Without, the verdict is the condition under which e = 0 is an equilibrium *and* stable:
  per zero set of f(0) (d = 0 when the printed forms allow it; others, such as
  omega_r = 0, are analysed and reported), Routh-Hurwitz on the Jacobian at 0 with LaSalle
  where eigenvalues reach the axis, each condition checked at seeded points on both sides.

Every sentence of the note is built from these results; the note is short, the full text
is the claim's ``detail``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache

import numpy as np
import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.numeric import lambdified
from derive.algebra.trigpoly import factor_once, provably_zero, simplify_once
from derive.checker.objects import Loop
from derive.checker.origin import numeric_equilibrium, origin_offset, singular_at_origin
from derive.proof import precise
from derive.proof.assumptions import back as back_point
from derive.proof.assumptions import in_user_symbols, slack_inverse
from derive.proof.centre import CentreVerdict, centre_manifold
from derive.proof.claimfile import ClaimEntry
from derive.proof.compare import (
    CONDITION_AGREEMENT,
    CONDITION_POINTS,
    Claim,
    fmt,
    full_angles,
    short_note,
)
from derive.proof.definite import Agreement, two_sided
from derive.proof.stability import (
    CONSTANT_REFERENCE,
    DEFAULT_DOMAINS,
    HurwitzTooLarge,
    admissible_points,
    analyse,
    at_point,
    domain,
    equilibria_on_axis,
    equilibrium,
    hurwitz_conditions,
    jacobian_at,
    lasalle,
    linearize_at,
    origin_residual,
    provably_positive,
    removable,
    sampled_spectrum,
    verdict,
)
from derive.proof.substitution import expanded_form, substituted
from derive.proof.vocabulary import VOCABULARY, is_state


def _conds(exprs, back=None) -> str:
    return " and ".join(_positive_text(in_user_symbols(c, back or {})) for c in exprs)


def _positive_text(c: sp.Expr) -> str:
    """``c > 0`` as a polynomial inequality: provably positive factors dropped (v_r, gains),
    terms of either sign on their own side (k_phi > d*k_y)."""
    try:
        coeff, factors = sp.factor_list(factor_once(c))
    except sp.PolynomialError:  # a rational function SymPy does not factor (PolificationFailed too)
        num, den = sp.fraction(sp.together(c))
        if den != 1 and provably_positive(den):  # its sign is the numerator's
            return _positive_text(num)
        return f"{fmt(c)} > 0"
    kept = [b**e for b, e in factors if not provably_positive(b**e)]
    g = sp.expand(sp.sign(coeff) * sp.Mul(*kept))
    if g.is_number:
        return f"{fmt(c)} > 0"
    pos = [a for a in sp.Add.make_args(g) if not a.could_extract_minus_sign()]
    neg = [-a for a in sp.Add.make_args(g) if a.could_extract_minus_sign()]
    return f"{fmt(sp.Add(*pos))} > {fmt(sp.Add(*neg))}"


def _point_text(point: Mapping) -> str:
    return "{" + ", ".join(f"{k}: {v:.4g}" for k, v in sorted(point.items(), key=str)) + "}"


def _values(
    entry: ClaimEntry,
    values: Mapping[str, float],
    free: set,
    done: Mapping[str, Claim],
    names: Mapping[str, sp.Symbol] | None = None,
):
    """Numbers for the loop's symbols: the claim's values (of the vocabulary's names and the
    file's [system]'s, ``names``), plus unknowns of a gain map that an earlier claim found
    (k_1 = k_y by eq14). Returns (symbol -> value, notes)."""
    names = names or {}
    at = {VOCABULARY[k].value: v for k, v in values.items() if k in VOCABULARY}
    at.update({names[k]: v for k, v in values.items() if k in names})
    notes = []
    for sym in sorted(free - set(at), key=str):
        for c in done.values():
            mapping = (c.results or {}).get("map", {})
            if sym in mapping:
                value = mapping[sym].subs(at)
                if value.is_number and value.is_extended_real and value.is_finite:
                    at[sym] = float(value)  # (k_1 = k_y*v_r/omega_r at omega_r = 0: none)
                    notes.append(f"{sym} = {fmt(mapping[sym])} = {float(value):g} by {c.id}")
    missing = sorted(t.name for t in free - set(at))
    return at, notes, missing


def _asymptotic_conditions(lin, verdict) -> list[sp.Expr]:
    """Exponential conditions, less those whose zero set is an asymptotic boundary."""
    covered = [b["at"] for b in verdict.boundary if b.get("status") == "asymptotic"]
    out = []
    for c in lin.conditions:
        if c in lin.open_conditions and not any(simplify_once(c.subs(z)) == 0 for z in covered):
            out.append(c)
    return out


def _field(loop: Loop) -> tuple[sp.Matrix, sp.Matrix, sp.Expr | None, bool]:
    """The claim's closed loop f (constant reference, removable singularities smoothed), its
    state (e, or (e, z) with a dynamic law) and the Lyapunov function (W, or W + Vz); once
    per loop and process (a loop's claims in general and at Section V's values share it)."""
    coupled = loop.dynamic is not None
    rates = (*loop.edot, *loop.zdot_loop) if coupled else tuple(loop.edot)
    W = loop.W if loop.W is None or not coupled else loop.W + loop.Vz
    f, W_smooth = _smoothed_field(rates, W, coupled)
    state = sp.Matrix([*s.e, *s.z]) if coupled else loop.state
    return sp.Matrix(f), state, W_smooth, coupled


@lru_cache(maxsize=256)  # the mutation run checks thousands of loops in one process
def _smoothed_field(rates, W, coupled: bool) -> tuple[sp.ImmutableMatrix, sp.Expr | None]:
    f = removable(substituted(sp.Matrix(rates), CONSTANT_REFERENCE)).applyfunc(expanded_form)
    if W is not None and coupled:
        W = sp.expand(W)
    return sp.ImmutableMatrix(f), None if W is None else removable(W)


def stability_claim(
    entry: ClaimEntry,
    loop: Loop,
    values: Mapping[str, float],
    done: Mapping[str, Claim],
    seed: int,
    zeroable: tuple[sp.Symbol, ...] = (s.d,),
    assumed: Mapping | None = None,
) -> Claim:
    """Is the claim's loop asymptotically stable at e = 0? (see the module docstring)

    With ``values`` the numbers are substituted first and decide (exponential, asymptotic,
    unstable, not asymptotic); without, the verdict is the condition on the parameters
    under which e = 0 is an equilibrium *and* stable there. ``zeroable``: the symbols a
    condition may set to 0 (those of d, k_phi the printed forms do not contain); ``assumed``:
    the parametrization of the claim's stated assumptions (:mod:`derive.proof.assumptions`)."""
    f, state, W, coupled = _field(loop)
    back = slack_inverse(assumed) if assumed and not values else {}
    if assumed and not values:
        f = f.subs(assumed).applyfunc(sp.expand)
        W = None if W is None else W.subs(assumed)
    try:
        off = origin_offset(f, state)
        if off:
            return _no_equilibrium_claim(entry, f, state, off, values, done, seed, loop.names)
        lyap = _lyapunov_parts(loop, coupled) if loop.W is not None else []
        if values:
            free = set(f.free_symbols) - set(state)
            at, notes, missing = _values(entry, values, free, done, loop.names)
            if not missing:
                name = entry.get("values") if isinstance(entry.get("values"), str) else "values"
                return _at_values(entry, f, state, W, at, notes, lyap, seed, name)
            return _partial_values(
                entry, loop, f, state, W, coupled, zeroable, at, missing, lyap, seed
            )
        return _general(entry, loop, f, state, W, coupled, zeroable, lyap, seed, back, assumed)
    except (np.linalg.LinAlgError, ValueError, TypeError):
        # a matrix of infs or NaNs, a value that is not there, a complex number compared:
        # is the loop singular or not real at e = 0? (anything else is the checker's fault)
        singular = singular_at_origin(f, state)
        if singular is None:
            raise
        return _claim(entry, f, state, "fails", "", [singular])


def _partial_values(entry, loop, f, state, W, coupled, zeroable, at, missing, lyap, seed):
    """Values first: a claim whose values leave symbols without a number (a gain no map
    gives) is decided with the values it names substituted (exactly, as rationals), for
    every value of the others: a condition that the named values already violate (d = 0 at
    d = 0.02) is a ``fails``, whatever else is unknown."""
    exact = {k: sp.Rational(str(v)) for k, v in at.items()}
    fk = substituted(f, exact).applyfunc(sp.expand)
    Wk = None if W is None else substituted(W, exact)
    zeroable = tuple(t for t in zeroable if t not in exact)
    head = f"at [values] with {', '.join(missing)} free (no value for it)"
    claim = _general(entry, loop, fk, state, Wk, coupled, zeroable, lyap, seed)
    claim.note = f"{head}: {claim.note}"
    if claim.detail:
        claim.detail = f"{head}: {claim.detail}"
    if claim.counterexample is not None or claim.status == "fails":
        claim.counterexample = {**_named(at), **(claim.counterexample or {})}
    return claim


# ---------------------------------------------------------------- at named values
def _eigen_text(lead) -> str:
    """An eigenvalue (:func:`derive.proof.precise.slowest`), as 're ± im i'."""
    re, im = float(lead.real), abs(float(lead.imag))
    return f"{re:.3g} ± {im:.3g}i" if im > 1e-9 else f"{re:.3g}"


def _jacobian_at(f: sp.Matrix, state: sp.Matrix, x: Sequence) -> sp.Matrix:
    """The Jacobian of a loop with numeric parameters at the state x (numbers of
    :mod:`derive.proof.precise`, or exact), as a numeric SymPy matrix at the working precision."""
    at = {xi: sp.Float(str(v), precise.WORKING_DIGITS) for xi, v in zip(state, x, strict=True)}
    return jacobian_at(f, state, at).evalf(precise.WORKING_DIGITS)


def _continuum(f: sp.Matrix, state: sp.Matrix, J: sp.Matrix) -> list[float] | None:
    """A direction n of the kernel of J(0) along which f = 0 has solutions x with n.x = t for
    t = 0.05 and 0.2 (a curve of equilibria through 0: no asymptotic stability), or None."""
    from scipy.optimize import least_squares

    fn = lambdified([list(state)], list(f))
    for n in map(np.array, precise.kernel(J)):
        basis = np.linalg.svd(n.reshape(1, -1))[2][1:]  # the complement of n
        ok = True
        for t in (0.05, 0.2):

            def res(y, t=t, n=n, basis=basis):
                return np.asarray(fn(t * n + basis.T @ y), float)

            with np.errstate(all="ignore"):
                sol = least_squares(res, np.zeros(len(basis)), xtol=1e-14, ftol=1e-14)
            ok &= bool(np.abs(res(sol.x)).max() < 1e-10)
        if ok:
            return [float(v) for v in n]
    return None


def _precise_equilibrium(fv: sp.Matrix, state: sp.Matrix) -> list | None:
    """The loop's equilibrium nearest e = 0 at numeric parameters: exactly 0 when f(0)
    vanishes there, else the root :func:`numeric_equilibrium` finds from 0 (Newton's, or
    SciPy's hybrid method's where Newton misses) polished at :mod:`derive.proof.precise`'s
    working precision (the same digits on every machine); None when neither finds one."""
    origin = dict(zip(state, [0] * len(state), strict=True))
    r0 = [sp.N(r, precise.WORKING_DIGITS) for r in at_point(fv, origin)]
    if all(r == 0 or abs(r) < 1e-25 for r in r0):
        return [0] * len(state)
    guess = numeric_equilibrium(fv, state, at={})
    return None if guess is None else precise.root(fv, list(state), guess)


def _at_values(entry, f, state, W, at, notes, lyap, seed, name="values") -> Claim:
    """The verdict at numbers: e* there, the eigenvalues of J(e*), and on the imaginary axis
    a curve of equilibria (not asymptotic) or LaSalle with W."""
    memos: dict = {}  # fv's replacements, most of which f0's repeat
    fv = substituted(f, at, memos).applyfunc(expanded_form)
    data: dict[str, float] = {}
    where = "at the values (" + "; ".join(notes or ["as given"]) + ")"
    zero = [0] * len(state)
    star = _precise_equilibrium(fv, state)
    parts: list[str] = []
    if star is None:
        return _claim(
            entry,
            f,
            state,
            "fails",
            "",
            [*parts, f"{where} e = 0 is no equilibrium and none was found near it"],
            cex=_named(at),
        )
    J = _jacobian_at(fv, state, star)
    lead = precise.slowest(precise.eigenvalues(J))
    top = float(lead.real)
    data[f"{name}_slowest_mode"] = precise.rounded(lead.real)
    if s.d in at and at[s.d] != 0:
        f0 = substituted(f, {**at, s.d: 0}, memos)
        ev0 = precise.eigenvalues(_jacobian_at(f0, state, zero))
        data[f"{name}_slowest_mode_d0"] = precise.rounded(precise.slowest(ev0).real)
    if max(abs(v) for v in star) > 1e-9:
        for x, v in zip(state, star, strict=True):
            if abs(v) > 1e-12:
                data[f"{name}_{x.name}_star"] = precise.rounded(v)
        how = (
            f"exponentially stable there, {_mode(top)}"
            if top < -1e-9
            else f"unstable there (lambda = {_eigen_text(lead)})"
            if top > 1e-9
            else "eigenvalues on the imaginary axis there"
        )
        parts.append(
            f"{where} e = 0 is not an equilibrium: the loop's equilibrium is {fmt(state)} = "
            + "["
            + ", ".join(f"{float(v):.4g}" if abs(v) > 1e-12 else "0" for v in star)
            + "]^T, "
            + how
        )
        return _claim(entry, f, state, "fails", "", parts + lyap, cex=_named(at), data=data)
    if top < -1e-9:
        parts.append(f"{where} exponentially stable: {_mode(top)}")
        return _claim(entry, f, state, "holds", "", parts + lyap, data=data)
    if top > 1e-9:
        parts.append(f"{where} unstable: lambda = {_eigen_text(lead)}")
        return _claim(entry, f, state, "fails", "", parts + lyap, cex=_named(at), data=data)
    J0 = J if all(v == 0 for v in star) else _jacobian_at(fv, state, zero)
    line = _continuum(fv, state, J0)
    if line is not None:
        direction = ", ".join(f"{v:.3g}" for v in line)
        parts.append(
            f"{where} not asymptotic: eigenvalues on the imaginary axis and a curve of "
            f"equilibria through 0 along [{direction}]^T (that direction neither grows nor decays)"
        )
        return _claim(entry, f, state, "fails", "", parts + lyap, cex=_named(at), data=data)
    if W is not None:
        eq0 = equilibrium(fv, state, seed=seed, tag=entry.id + ".values")
        res = _lasalle_at_values(f, fv, state, eq0, W, at, seed, entry.id + ".values")
        if res["status"] == "not asymptotic":
            parts.append(f"{where} not asymptotic: {res['reason']}")
            return _claim(entry, f, state, "fails", "", parts + lyap, cex=_named(at), data=data)
        if res["status"] == "asymptotic":
            parts.append(
                f"{where} eigenvalues reach the imaginary axis; {res.get('via', '')}LaSalle with W' = "
                f"{_brief(res['Wdot'])} leaves only e = 0: asymptotically, not exponentially, stable"
            )
            return _claim(entry, f, state, "holds", "", parts + lyap, data=data)
        tried = f"LaSalle: {res['reason']}"
    else:
        tried = "no W for LaSalle"
    cm = _centre(fv, state, [0.0] * len(state))
    if cm.status == "asymptotic":
        parts.append(f"{where} asymptotically, not exponentially, stable: {cm.reason}")
        return _claim(entry, f, state, "holds", "", parts + lyap, data=data)
    if cm.status in ("unstable", "not asymptotic"):
        parts.append(f"{where} {cm.status}: {cm.reason}")
        return _claim(entry, f, state, "fails", "", parts + lyap, cex=_named(at), data=data)
    parts.append(f"{where} eigenvalues on the imaginary axis; {tried}; {cm.reason}")
    return _claim(entry, f, state, "undecided", "", parts + lyap, data=data)


def _lasalle_at_values(f, fv, state, eq0, W, at, seed: int, tag: str) -> dict:
    """LaSalle at numbers (:func:`derive.proof.stability.lasalle`); an (e, z) loop whose z' does not
    depend on e (at the values as exact rationals) and decays exponentially is a cascade:
    locally as stable as its e-loop at z = 0 (Vidyasagar 1980), where LaSalle runs with W at
    z = 0 (three variables, not five). A SymPy failure in the step is a reason, never an
    exception."""
    rows = list(state)
    Wv = substituted(W, at)
    exact = {k: sp.Rational(str(v)) for k, v in at.items()}
    if len(rows) == 5 and _free_of(f[3:, :], exact, s.e):
        Jz = _jacobian_at(fv[3:, :].subs(dict.fromkeys(s.e, 0)), sp.Matrix(rows[3:]), [0, 0])
        lead = precise.slowest(precise.eigenvalues(Jz))
        zs = sp.Matrix(rows[3:])
        if float(lead.real) >= -1e-9 and all(
            provably_zero(sp.expand(g)) for g in fv[3:, :].subs(dict.fromkeys(s.e, 0)) - Jz * zs
        ):  # z' = A z exactly, free of e, with a mode that does not decay: z does not tend to 0
            # (a cheap, final answer where LaSalle's restriction of five variables ran past
            # the time limit: eq. tau with its K z dropped)
            return {
                "status": "not asymptotic",
                "reason": (
                    "z' = A z does not depend on e and A has an eigenvalue with Re >= 0 "
                    f"(lambda = {_eigen_text(lead)}): z does not tend to 0"
                ),
            }
        if float(lead.real) < -1e-9:
            kin = fv[:3, :].subs({s.z_v: 0, s.z_omega: 0})
            Wk = Wv.subs({s.z_v: 0, s.z_omega: 0})
            try:
                eqk = equilibrium(kin, s.e, seed=seed, tag=tag + ".kinematic")
                res = lasalle(kin, s.e, eqk, Wk, seed=seed, tag=tag + ".kinematic")
            except (NotImplementedError, ValueError) as exc:
                res = {"status": "undecided", "reason": f"{type(exc).__name__}: {exc}"}
            if res["status"] == "asymptotic":
                res["via"] = "z' = g(z) decays exponentially (a cascade); at z = 0 "
                return res
    try:  # the restriction has its own CPU limit (LASALLE_CPU): past it, a reason
        return lasalle(fv, state, eq0, Wv, seed=seed, tag=tag)
    except (NotImplementedError, ValueError) as exc:
        return {"status": "undecided", "reason": f"{type(exc).__name__}: {str(exc)[:80]}"}


def _free_of(rows: sp.Matrix, at: Mapping, xs) -> bool:
    """Do the rows at ``at`` (exact) not depend on the variables ``xs``?"""
    for g in rows:
        g = sp.expand(substituted(g, at))
        if any(not provably_zero(sp.diff(g, x)) for x in xs if g.has(x)):
            return False
    return True


def _centre(f: sp.Matrix, state: sp.Matrix, x: Sequence[float]) -> CentreVerdict:
    """The centre-manifold step (:func:`derive.proof.centre.centre_manifold`), never raising."""
    try:
        return centre_manifold(f, list(state), x)
    except (ValueError, np.linalg.LinAlgError, TypeError) as exc:
        return CentreVerdict("undecided", f"centre manifold: {exc}")


# ---------------------------------------------------------------- for all admissible values
def _branches(f: sp.Matrix, state: sp.Matrix, zeroable, seed: int, tag: str):
    """Where e = 0 is an equilibrium: f(0) = 0 identically ([{}]), or the single symbols
    whose zero makes it one (e.g. d = 0, omega_r = 0), split into those a condition may set
    (``zeroable``) and the others (analysed, reported, never offered as the condition)."""
    r = [e for e in origin_residual(f, state) if e != 0]
    if not r:
        return [{}], [], []
    cands = sorted(set().union(*[e.free_symbols for e in r]), key=str)
    admissible, other = [], []
    for t in cands:
        lo, hi = domain(t)
        if lo <= 0 <= hi and all(simplify_once(e.subs(t, 0)) == 0 for e in r):
            (admissible if t in zeroable else other).append({t: sp.Integer(0)})
    return admissible, other, r


def _branch(f, state, W, z, coupled, loop, seed, tag, back=None):
    """The loop at a zero set z (e* = 0 there): (status, conditions, text, unstable point).

    status: 'stable' (exponential or asymptotic for all admissible values), 'conditional'
    (exponential where ``conditions`` > 0), 'unstable', 'undecided'. ``back``: the slacks
    of stated assumptions in the claim's own symbols (:func:`derive.proof.assumptions.slack_inverse`):
    conditions are stated in those symbols, and one that their signs imply is met."""
    fz = substituted(f, z)
    Wz = None if W is None else substituted(W, z)
    try:  # analyse's first two steps; its verdict only where the loop is no cascade
        eq = equilibrium(fz, state, seed=seed, tag=tag)
        lin = linearize_at(fz, state, eq, seed, tag)
    except HurwitzTooLarge as big:  # decided by its eigenvalues at seeded points
        return _sampled_branch(fz, state, big, seed, tag)
    text: list[str] = []
    pre = ""
    if coupled and lin.block_triangular and _upstream_proven(lin, state):
        # the (e, z) verdict would be replaced by the kinematic loop's: it is not formed
        kin = fz[:3, :].subs({s.z_v: 0, s.z_omega: 0})
        Wk = None if loop.W is None else removable(loop.W).subs(z)
        _, lin, ver = analyse(kin, s.e, W=Wk, seed=seed, tag=tag + ".kinematic")
        pre = "z decays whatever e does, so by the cascade argument as e at z = 0: "
    else:
        ver = verdict(fz, state, eq, lin, W=Wz, seed=seed, tag=tag)
    traces = _traces(lin)
    if ver.status in ("exponential", "asymptotic"):
        kind = (
            "exponentially"
            if ver.status == "exponential" and not ver.boundary
            else "asymptotically"
        )
        text.append(f"{pre}{kind} stable" + _boundary_brief(ver))
        return "stable", [], text, None
    if ver.status == "unstable":
        u = ver.unstable
        text.append(f"{pre}unstable" + (f" ({traces})" if traces else ""))
        if u is None:  # unstable where no point was sampled with Re(lambda) > 0 shown
            return "unstable", [], text, None
        text.append(
            f"e.g. lambda = {u['eigenvalue'][0]:.3g} ± {abs(u['eigenvalue'][1]):.3g}i at "
            + _point_text(u["point"])
        )
        return "unstable", [], text, u["point"]
    if ver.status == "conditional":
        conds = _asymptotic_conditions(lin, ver)
        if back:  # met by the signs of the user's symbols (k_y > 0 beside k_y < 1): no condition
            conds = [c for c in conds if not provably_positive(in_user_symbols(c, back))]
            if not conds:
                text.append(f"{pre}exponentially stable" + _boundary_brief(ver))
                return "stable", [], text, None
        if any(is_state(t) for c in conds for t in c.free_symbols):  # issue 8: never stated
            text.append(
                f"{pre}Hurwitz iff {_brief(_conds(conds, back), 160)}, which depends on the state"
            )
            return "undecided", [], text, None
        forced = [c for c in conds if _nonnegative(-c)]
        if forced:  # c > 0 holds for no admissible value (a gain forced to 0): no condition
            text.append(
                f"{pre}exponentially stable only if {_conds(forced)}, which no admissible value "
                "meets"
            )
            return "unstable", [], text, (ver.unstable or {}).get("point")
        conds, where, bad = _degenerate_reduced(fz, state, conds, seed, tag)
        if bad is not None:
            return bad[0], [], [*text, *(f"{pre}{w}" for w in where)], bad[1]
        if not conds:  # exponential, except where LaSalle or the centre manifold says asymptotic
            text.append(f"{pre}exponentially stable" + _boundary_brief(ver))
            return "stable", [], [*text, *where], None
        text += where
        agreement = hurwitz_checked(fz, state, conds, seed, tag)
        text.append(
            f"{pre}exponentially stable iff {_brief(_conds(conds, back), 160)}"
            + _boundary_brief(ver)
            + f", {agreement.text()}"
        )
        if not agreement.ok(CONDITION_AGREEMENT):
            return "undecided", [], text, None
        return "conditional", conds, text, (ver.unstable or {}).get("point")
    if not at_point(fz, dict.fromkeys(state, 0)).is_zero_matrix:
        text.append(f"{pre}undecided" + _boundary_brief(ver))
        return "undecided", [], text, None
    status, reason, point = _centre_sampled(fz, state, seed, tag, critical_only=True)
    if status == "asymptotic":
        text.append(f"{pre}asymptotically stable: the centre manifold {reason}")
        return "stable", [], text, None
    text.append(f"{pre}{status}: the centre manifold {reason}" + _boundary_brief(ver))
    return ("unstable" if point is not None else "undecided"), [], text, point


def _sampled_branch(fz, state, big, seed: int, tag: str):
    """:func:`_branch` for a loop whose Hurwitz conditions are too large to derive
    (:class:`derive.proof.stability.HurwitzTooLarge`): unstable where a seeded point has an
    eigenvalue with Re > 0 (named), else undecided, saying why (no condition is stated)."""
    n, bad = sampled_spectrum(fz, state, seed, tag)
    names = ", ".join(t.name for t in big.block)
    why = (
        f"Hurwitz conditions not derived (the block ({names}) has a characteristic polynomial "
        f"of degree {big.degree} with {big.ops} operations)"
    )
    if bad is not None:
        re, im = bad["eigenvalue"]
        return (
            "unstable",
            [],
            [
                f"unstable ({why})",
                f"e.g. lambda = {re:.3g} ± {abs(im):.3g}i at {_point_text(bad['point'])}",
            ],
            bad["point"],
        )
    return "undecided", [], [f"{why}; Re(lambda) < 0 at all {n} seeded points"], None


def _nonnegative(c: sp.Expr) -> bool:
    """c >= 0 for every admissible value, by SymPy's sign assumptions (factored or not)."""
    return any(form.is_nonnegative for form in (c, factor_once(c)))


#: Sampled points at which the centre-manifold step decides a degenerate zero set.
CENTRE_POINTS = 8


def _centre_sampled(f, state, seed: int, tag: str, critical_only: bool = False):
    """The centre-manifold step at :data:`CENTRE_POINTS` seeded admissible points of a loop
    with e = 0 an equilibrium: ('asymptotic' at all, a reason, None), ('unstable' or 'not
    asymptotic' at one, a reason, that point by name), or ('undecided', a reason, None);
    ``critical_only``: undecided unless J(0) is critical at every point."""
    pts = admissible_points(list(f), seed, f"{tag}.centre", CENTRE_POINTS, exclude=list(state))
    verdicts = []
    for i in range(len(next(iter(pts.values()))) if pts else 1):
        p = {t: float(v[i]) for t, v in pts.items()}
        verdicts.append(
            ({k.name: x for k, x in p.items()}, _centre(f.subs(p), state, [0.0] * len(state)))
        )
    if critical_only and any(v.reason.startswith("no critical") for _, v in verdicts):
        return "undecided", "J(0) is not critical at every sampled point", None
    if {v.status for _, v in verdicts} == {"asymptotic"}:
        return "asymptotic", f"at {len(verdicts)} sampled points ({verdicts[0][1].reason})", None
    for p, v in verdicts:
        if v.status in ("unstable", "not asymptotic"):
            return v.status, f"{v.reason}, at {_point_text(p)}", p
    reason = next((v.reason for _, v in verdicts if v.status == "undecided"), "")
    return "undecided", reason, None


def _degenerate_reduced(f, state, conds, seed: int, tag: str):
    """Issue 8's rule for derived conditions: ``c > 0`` with c >= 0 for all admissible values
    (k_x*omega_r**2 > 0) only excludes the zero set of c (omega_r = 0), a value no condition
    may exclude. The zero set is decided by the centre-manifold step at seeded points there:
    asymptotic at all: the condition goes; unstable or not asymptotic at one: the claim fails
    there; else undecided. Returns (kept conditions, sentences, (status, point) or None)."""
    kept, text = [], []
    for c in conds:
        zero = _zero_set(c) if _nonnegative(c) else None
        if zero is None:
            kept.append(c)
            continue
        at = " and ".join(f"{k} = 0" for k in zero)
        status, reason, point = _centre_sampled(substituted(f, zero), state, seed, f"{tag}.{at}")
        label = f"{fmt(c)} > 0 excludes only {at}"
        if status == "asymptotic":
            text.append(f"{label}, where the centre manifold gives asymptotic stability {reason}")
            continue
        text.append(f"{label}: {status} there ({reason})")
        if point is not None:
            return kept, text, ("unstable", {**point, **{k.name: 0.0 for k in zero}})
        return kept, text, ("undecided", None)
    return kept, text, None


def _zero_set(c: sp.Expr) -> dict | None:
    """The symbol whose zero makes c = 0 (a factor omega_r**2 of k_x*omega_r**2), or None."""
    _, factors = sp.factor_list(factor_once(c))
    for b, _e in factors:
        if isinstance(b, sp.Symbol) and not provably_positive(b):
            return {b: sp.Integer(0)}
    return None


def stability_truth(f: sp.Matrix, state: sp.Matrix):
    """``truth(point)`` for :func:`derive.proof.definite.two_sided`: at numeric parameters, e = 0
    is an equilibrium of the loop (else False: e settles elsewhere or nowhere) and every
    eigenvalue of J(0) has Re < 0; None where |f(0)| or max Re(lambda) is too near 0 to say."""
    params = sorted(set().union(*[e.free_symbols for e in f]) - set(state), key=str)
    origin = dict.fromkeys(state, 0)
    f0 = lambdified(params, list(at_point(f, origin)))
    J0 = lambdified(params, jacobian_at(f, state, origin))

    def truth(point: Mapping[sp.Symbol, float]) -> bool | None:
        p = [point[t] for t in params]
        with np.errstate(all="ignore"):
            r0 = float(np.abs(np.asarray(f0(*p), dtype=float)).max())
            J = np.asarray(J0(*p), dtype=float)
        if not np.isfinite(r0) or not np.all(np.isfinite(J)):
            return None
        if r0 > 1e-6:
            return False
        if r0 > 1e-12:
            return None
        ev = np.linalg.eigvals(J)
        tol = 1e-6 * (1 + float(np.abs(ev).max()))
        top = float(ev.real.max())
        return True if top < -tol else False if top > tol else None

    return truth


def hurwitz_checked(
    f: sp.Matrix,
    state: sp.Matrix,
    conds: Sequence[sp.Basic],
    seed: int,
    tag: str,
    per_side: int = CONDITION_POINTS,
) -> Agreement:
    """Agreement of the conditions (expressions c meaning c > 0, or relations such as d = 0)
    with the loop's truth (:func:`stability_truth`) at seeded admissible points, up to
    ``per_side`` on each side of them (:func:`derive.proof.definite.two_sided`)."""
    exprs = [*f, *(c if isinstance(c, sp.Expr) else c.lhs - c.rhs for c in conds)]

    def draw(batch: int, n: int):
        return admissible_points(exprs, seed, f"{tag}.hurwitz{batch or ''}", n, exclude=list(state))

    return two_sided(conds, draw, stability_truth(f, state), per_side)


def _traces(lin) -> str:
    """Traces of the 2x2 cascade blocks whose Hurwitz conditions fail somewhere (the sum of
    their eigenvalues: positive means unstable)."""
    out = []
    for b in lin.blocks:
        if len(b) == 2:
            ids = [list(s.e).index(x) for x in b if x in s.e]
            if len(ids) == 2:
                tr = factor_once(lin.jacobian[ids[0], ids[0]] + lin.jacobian[ids[1], ids[1]])
                if tr != 0 and not provably_positive(-tr):
                    out.append(f"trace of the ({b[0]}, {b[1]}) block {fmt(tr)}")
    return "; ".join(out)


def _boundary_brief(ver) -> str:
    lasalle_at = [
        ", ".join(f"{k} = {v}" for k, v in b["at"].items())
        for b in ver.boundary
        if b.get("status") == "asymptotic"
    ]
    return f" (asymptotic by LaSalle with W at {' / '.join(lasalle_at)})" if lasalle_at else ""


def _head(text: list[str]) -> list[str]:
    return [x for x in text if not x.startswith("e.g. ")]


def _examples(text: list[str]) -> list[str]:
    return [x for x in text if x.startswith("e.g. ")]


def _general(
    entry, loop, f, state, W, coupled, zeroable, lyap, seed, back=None, forward=None
) -> Claim:
    """The condition under which e = 0 is an equilibrium and (locally) stable."""
    admissible, other, r = _branches(f, state, zeroable, seed, entry.id)
    parts: list[str] = []
    if r and all(e.is_number for e in r):  # at values: f(0) is a nonzero number
        parts.append(
            "e = 0 is no equilibrium: f(0) has "
            + ", ".join(f"{fmt(e)} = {float(e):.3g} != 0" for e in r)
        )
    elif r:
        parts.append(
            "e = 0 is an equilibrium only if "
            + " and ".join(f"{fmt(factor_once(e))} = 0" for e in r)
        )
    results = []
    tail: list[str] = []  # reported after the other zero sets
    for z in admissible:
        tag = entry.id + ("" if not z else "." + "".join(k.name for k in z) + "0")
        res = _branch(f, state, W, z, coupled, loop, seed, tag, back)
        results.append((z, res))
        at = " and ".join(f"{k} = {v}" for k, v in z.items())
        parts.append((f"at {at}: " if at else "") + ", ".join(_head(res[2])))
        tail += _examples(res[2])
        if not coupled and res[0] != "unstable":
            others = [c for c in equilibria_on_axis(substituted(f, z), seed, tag) if c != 0]
            if others:
                tail.append(
                    "other equilibria with e_x = e_y = 0: "
                    + ", ".join(f"e_phi = {fmt(c)}" for c in others)
                    + ", so not global"
                )
    for z in other:
        k = next(iter(z))
        rest = [t for t in sorted(set().union(*[e.free_symbols for e in r]), key=str) if t != k]
        res = _branch(f, state, W, z, coupled, loop, seed, entry.id + f".{k}0", back)
        gt = ", ".join(f"{t} {'> 0' if domain(t)[0] >= 0 else '!= 0'}" for t in rest)
        parts.append(f"at {k} = 0 ({gt}): " + ", ".join(_head(res[2])))
        tail += [f"at {k} = 0, {x}" for x in _examples(res[2])]
    parts += tail
    if not r:
        status, conds, _, cex = results[0][1]
        return _verdict(entry, f, state, status, {}, conds, cex, parts + lyap, seed, back, forward)
    if not admissible:
        parts.append("no admissible condition makes e = 0 an equilibrium")
        return _claim(entry, f, state, "fails", "", parts + lyap)
    z, (status, conds, _, cex) = results[0]
    return _verdict(entry, f, state, status, z, conds, cex, parts + lyap, seed, back, forward)


def _verdict(
    entry, f, state, status, zero, conds, cex, parts, seed, back=None, forward=None
) -> Claim:
    """The claim's verdict from its branch; a condition is stated only if it agrees with the
    loop's truth on both sides (:func:`hurwitz_checked`), else the claim is undecided."""
    if status == "unstable":
        return _claim(entry, f, state, "fails", "", parts, cex=cex)
    if status == "undecided":
        return _claim(entry, f, state, "undecided", "", parts)
    cond = [
        *(f"{k} = 0" for k in zero),
        *(f"{fmt(in_user_symbols(c, back or {}))} > 0" for c in conds),
    ]
    reverse = _reverse_driving(f, state, zero, conds, seed, entry.id, forward)
    if not cond:
        return _claim(entry, f, state, "holds", "", [f"local{_assumed()}", *_with(parts, reverse)])
    text = " and ".join(cond)
    rels = [*(sp.Eq(k, 0, evaluate=False) for k in zero), *conds]
    agreement = hurwitz_checked(f, state, rels, seed, entry.id + ".condition")
    if not agreement.ok(CONDITION_AGREEMENT):
        head = f"{text} does not match the loop's eigenvalues: {agreement.text()}"
        return _claim(entry, f, state, "undecided", "", [head, *parts])
    condition = f"{text} (local{_assumed()})"
    head = f"condition {text} {agreement.text()}"
    return _claim(
        entry, f, state, "conditional", condition, [head, *_with(parts, reverse)], cex=cex
    )


def _with(parts: list[str], reverse: list[str]) -> list[str]:
    """The reverse-driving sentences after the verdict's own (before examples, other
    equilibria and what W' says)."""
    tail = ("other equilibria", "W'", "Vz'", "e.g. ")
    i = next((k for k, p in enumerate(parts) if p.startswith(tail) or ", e.g. " in p), len(parts))
    return [*parts[:i], *reverse, *parts[i:]]


#: Seeded points of the reverse-driving check (v_r < 0) of a claim decided on v_r > 0.
REVERSE_POINTS = 48


def _reverse_driving(f, state, zero, conds, seed: int, tag: str, forward=None) -> list[str]:
    """The verdict is stated on v_r > 0 (:data:`derive.proof.stability.DEFAULT_DOMAINS`); where
    the loop is unstable at v_r < 0 (reverse driving) under the same conditions, a sentence
    that says so with the largest eigenvalue found (numpy eigenvalues of J(0) at seeded
    points, v_r in [-2, -0.2]); nothing where it is stable there or v_r does not enter."""
    fz = substituted(f, zero)
    if s.v_r not in fz.free_symbols:
        return []
    origin = dict.fromkeys(state, 0)
    params = sorted(set().union(*[e.free_symbols for e in fz]) - set(state), key=str)
    f0 = lambdified(params, list(at_point(fz, origin)))
    J0 = lambdified(params, jacobian_at(fz, state, origin))
    pts = admissible_points(
        [*fz, *conds],
        seed,
        tag + ".reverse",
        REVERSE_POINTS,
        domains={s.v_r: (-2.0, -0.2)},
        conditions=[sp.Gt(c, 0) for c in conds],
        exclude=list(state),
    )
    n = len(next(iter(pts.values()))) if pts else 0
    worst, unstable = None, 0
    for i in range(n):
        p = [float(pts[t][i]) for t in params]
        with np.errstate(all="ignore"):
            r0 = np.abs(np.asarray(f0(*p), dtype=float)).max()
            J = np.asarray(J0(*p), dtype=float)
        if not (np.isfinite(r0) and np.all(np.isfinite(J))) or r0 > 1e-12:
            continue
        ev = np.linalg.eigvals(J)
        if ev.real.max() > 1e-6 * (1 + np.abs(ev).max()):
            unstable += 1
            if worst is None or ev.real.max() > worst[0].real.max():
                worst = (ev, {t.name: float(pts[t][i]) for t in params})
    if worst is None:
        return []
    k = int(np.argmax(worst[0].real))
    lam = worst[0][k]
    lam_text = f"{lam.real:.3g}" + (f" ± {abs(lam.imag):.3g}i" if abs(lam.imag) > 1e-9 else "")
    point = back_point(worst[1], forward or {})  # in the user's symbols
    return [
        f"unstable for v_r < 0 ({unstable}/{n} points)",
        f"e.g. reverse driving: lambda = {lam_text} at {_point_text(point)}",
    ]


def _claim(entry, f, state, status, condition, parts, cex=None, data=None) -> Claim:
    note, detail = short_note(parts)
    return Claim(
        entry.id,
        entry.text,
        f"closed loop {fmt(state)}' = {_brief(fmt(f), 200)}",
        status,
        condition=condition,
        note=note,
        detail=detail,
        counterexample=cex,
        data=data or None,
        derived_expr=f,
    )


def _brief(expr, limit: int = 80) -> str:
    text = expr if isinstance(expr, str) else fmt(expr)
    return text if len(text) <= limit else text[: limit - 3].rsplit(" ", 1)[0] + " ..."


def _named(at: Mapping) -> dict[str, float]:
    return {k.name: round(float(v), 6) for k, v in sorted(at.items(), key=lambda kv: kv[0].name)}


def _no_equilibrium_claim(entry, f, state, off, values, done, seed, names=None) -> Claim:
    """A law whose loop has no equilibrium at e = 0 (even at d = 0): the claim fails; the note
    gives f(0) and, at the claim's values (or seeded admissible ones), the equilibrium e*."""
    free = set(f.free_symbols) - set(state)
    at, _notes, missing = _values(entry, values, free, done, names)
    where = "at the values of [values]"
    if missing:
        pts = admissible_points(list(f), seed, entry.id + ".e_star", 1, exclude=list(state))
        at = {t: float(v[0]) for t, v in pts.items()}
        where = f"at {_point_text({k.name: v for k, v in at.items()})}"
    guess = numeric_equilibrium(f, state, at)
    star = None if guess is None else precise.root(f.subs(at), list(state), guess)
    found = (
        f"the loop's equilibrium near 0 is {fmt(state)} = "
        + "["
        + ", ".join(f"{float(x):.4g}" for x in star)
        + "]^T"
        if star is not None
        else "no equilibrium found near 0"
    )
    note = (
        f"e = 0 is not an equilibrium, even at d = 0: f(0) = [{', '.join(fmt(o) for o in off)}]; "
        f"{where} {found}"
    )
    return Claim(
        entry.id,
        entry.text,
        f"closed loop {fmt(state)}' = {fmt(f)}",
        "fails",
        note=note,
        counterexample={k.name: round(v, 6) for k, v in sorted(at.items(), key=str)},
        derived_expr=f,
    )


def _upstream_proven(lin, state) -> bool:
    """Are the blocks upstream of the error e exactly the velocity error z, each with proven
    Hurwitz conditions (z decays exponentially whatever e does)?"""
    upstream = [b for b in lin.blocks if not set(b) & set(s.e)]
    if set().union(*map(set, upstream)) != set(s.z) or lin.blocks[-1] in upstream:
        return False
    lam = sp.Symbol("lambda")
    for block in upstream:
        ids = [list(state).index(x) for x in block]
        poly = sp.Poly(lin.jacobian.extract(ids, ids).charpoly(lam).as_expr(), lam)
        if not all(provably_positive(c) for c in hurwitz_conditions(poly) if c != 1):
            return False
    return True


def _mode(re_lambda: float) -> str:
    tc = f", time constant {-1 / re_lambda:.3g} s" if re_lambda < 0 else " (not decaying)"
    return f"Re(lambda) = {re_lambda:.3g} 1/s{tc}"


def _lyapunov_parts(loop: Loop, coupled: bool) -> list[str]:
    """What W' says along the loop: the variables it vanishes in (Barbalat's limit).
    Remembered per process by what it reads (the state, W', and with a dynamic law Vz'):
    a law's claims in general and at values say the same of one loop."""
    Vzdot = loop.Vzdot if coupled else None  # read with a dynamic law only, as before
    return list(_lyapunov_said(tuple(loop.state), loop.Wdot, Vzdot, coupled))


@lru_cache(maxsize=256)
def _lyapunov_said(state: tuple, Wdot: sp.Expr, Vzdot: sp.Expr | None, coupled: bool):
    return tuple(_lyapunov_sentences(state, Wdot, Vzdot, coupled))


def _lyapunov_sentences(state: tuple, Wdot_loop, Vzdot_loop, coupled: bool) -> list[str]:
    out = []
    e_and_z = set(state) | set(s.z)
    if coupled:
        Vzdot = factor_once(Vzdot_loop)
        if Vzdot.free_symbols & e_and_z <= set(s.z):
            forced, nonpositive = _forced(Vzdot, set(s.z))
            if nonpositive and set(forced) == set(s.z):
                out.append(f"Vz' = {fmt(Vzdot)}: Barbalat gives z -> 0, nothing of e")
            elif nonpositive and forced:
                gives = ", ".join(f"{v} -> 0" for v in forced)
                out.append(f"Vz' = {fmt(Vzdot)}: Barbalat gives only {gives}, nothing of e")
            else:  # Vz' = 0 (tau without its K z): z is not forced to 0
                out.append(f"Vz' = {fmt(Vzdot)}: Barbalat forces no z to 0")
        cross = factor_once(sp.expand(Wdot_loop - Wdot_loop.subs({s.z_v: 0, s.z_omega: 0})))
        if cross != 0:
            out.append(f"W' along the coupled loop has the cross terms {fmt(cross)}")
        return out
    Wdot = factor_once(full_angles(Wdot_loop))  # 2 sin(x/2) cos(x/2) - sin x cancels
    Wdot0 = factor_once(full_angles(Wdot_loop.subs(s.d, 0)))
    vars_, nonpositive = _forced(Wdot0, e_and_z)
    at_d0 = f" (at d = 0: {fmt(Wdot0)})" if Wdot_loop.has(s.d) else ""
    if not nonpositive:
        out.append(f"W' = {fmt(Wdot)}{at_d0}: not shown <= 0, so no Barbalat step")
    elif vars_:
        gives = ", ".join(f"{v} -> 0" for v in vars_)
        out.append(f"W' = {fmt(Wdot)}{at_d0}: Barbalat gives only {gives}")
    else:
        out.append(f"W' = {fmt(Wdot)}{at_d0}: Barbalat forces no single variable to 0")
    return out


def _forced(Wdot: sp.Expr, state: set) -> tuple[list[sp.Symbol], bool]:
    """The state variables that W' = 0 forces to 0 near 0: W' (simplified; the numerator over
    a positive denominator) a sum of terms each <= 0 (v_r > 0), and a term in one variable
    alone (-k_x*e_x**2, sin(e_phi)**2); a term in several (-(e_x - e_y)**2, e_x**2 sin(e_phi)**2)
    forces none of them on its own."""
    pos = {t: sp.Symbol(t.name, positive=True) for t in Wdot.free_symbols if t == s.v_r}
    num, den = sp.fraction(sp.together(Wdot))
    if not den.xreplace(pos).is_positive:  # a denominator of no known sign: W' as it is
        num = Wdot
    terms = sp.Add.make_args(sp.expand(num))
    nonpositive = True
    if not all((-sp.factor(u.xreplace(pos))).is_nonnegative for u in terms):
        terms = (Wdot,)
        w = Wdot.xreplace(pos)
        nonpositive = any(bool(g.is_nonnegative) for g in (-w, -sp.factor(w), -full_angles(w)))
        if not nonpositive:  # SymPy's assumptions cannot say: the numbers at seeded states
            nonpositive = _numerically_nonpositive(Wdot)
    out = set()
    for u in terms:
        vs = u.free_symbols & state
        if len(vs) == 1:
            out |= vs
    return sorted(out, key=str), nonpositive


def _numerically_nonpositive(Wdot: sp.Expr) -> bool:
    """W' <= 0 at 256 seeded admissible points (v_r > 0), for the note's Barbalat wording."""
    pts = admissible_points([Wdot], 0, "barbalat", 256)
    vals = np.asarray(
        lambdified(sorted(pts, key=str), Wdot)(*[pts[t] for t in sorted(pts, key=str)])
    )
    return bool(np.all(np.asarray(vals, float) <= 1e-12))


def _assumed() -> str:
    """Sign assumptions of the stability analysis beyond the symbols' own (v_r > 0)."""
    extra = [t.name for t, (lo, _) in DEFAULT_DOMAINS.items() if lo > 0 and not t.is_positive]
    return f", {' and '.join(f'{n} > 0' for n in extra)}" if extra else ""
