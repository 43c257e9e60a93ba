"""Stability claims (kind ``stability``): what the closed loop's true equilibrium says.

The loop is the claim's kinematic law on the error dynamics of its tracked point (with a
dynamic law: the (e, z) loop), with a constant reference and d kept. Its equilibrium e* is
solved for (:func:`derive.stability.equilibrium`), the Jacobian is taken there, and the verdict
separates exponential stability (Routh-Hurwitz), instability (a point and an eigenvalue) and
the boundary, where LaSalle with the claim's W decides or the verdict is undecided. The claim
itself, that e -> 0, needs e* = 0; every sentence of the note is built from these results.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import sympy as sp

from derive import symbols as s
from derive.claimfile import ClaimEntry
from derive.compare import Claim, fmt
from derive.objects import Loop
from derive.stability import (
    CONSTANT_REFERENCE,
    DEFAULT_DOMAINS,
    analyse,
    equilibria_on_axis,
    hurwitz_conditions,
    origin_residual,
    provably_positive,
    slowest_mode,
)
from derive.vocabulary import VOCABULARY


def _conds(exprs) -> str:
    return " and ".join(f"{fmt(c)} > 0" for c in exprs)


def _point_text(point: Mapping) -> str:
    return "{" + ", ".join(f"{k}: {v:.4g}" for k, v in sorted(point.items(), key=str)) + "}"


def _values(entry: ClaimEntry, values: Mapping[str, float], free: set, done: Mapping[str, Claim]):
    """Numbers for the loop's symbols: the claim's values, plus unknowns of a gain map that an
    earlier claim found (k_1 = k_y by eq14). Returns (symbol -> value, notes)."""
    at = {VOCABULARY[k].value: v for k, v in values.items() if k in VOCABULARY}
    notes = []
    for sym in sorted(free - set(at), key=str):
        for c in done.values():
            mapping = (c.detail or {}).get("map", {})
            if sym in mapping:
                value = mapping[sym].subs(at)
                if value.is_number:
                    at[sym] = float(value)
                    notes.append(f"{sym} = {fmt(mapping[sym])} = {float(value):g} by {c.id}")
    missing = sorted(t.name for t in free - set(at))
    return (at if not missing else None), notes, missing


def _asymptotic_conditions(lin, verdict) -> list[sp.Expr]:
    """Exponential conditions, less those whose zero set is an asymptotic boundary."""
    covered = [b["at"] for b in verdict.boundary if b.get("status") == "asymptotic"]
    out = []
    for c in lin.conditions:
        if c in lin.open_conditions and not any(sp.simplify(c.subs(z)) == 0 for z in covered):
            out.append(c)
    return out


def _boundary_text(verdict) -> list[str]:
    out = []
    for b in verdict.boundary:
        at = ", ".join(f"{k} = {v}" for k, v in b["at"].items())
        if b.get("status") == "asymptotic":
            las = b.get("lasalle", {})
            steps = ", ".join(f"{k} = {fmt(v)}" for k, v in las.get("steps", []))
            out.append(
                f"at {at} eigenvalues reach the imaginary axis; LaSalle with W' = "
                f"{fmt(las.get('Wdot'))} leaves only the equilibrium ({steps}): asymptotically, "
                "not exponentially, stable"
            )
        else:
            out.append(f"at {at}: {b.get('status')} ({'; '.join(b.get('tried', []))})")
    for sf in verdict.surfaces:
        out.append(
            f"{fmt(sf['condition'])} changes sign inside the admissible set (eigenvalues cross "
            "the imaginary axis there; a centre manifold would decide, not attempted)"
        )
    return out


def stability_claim(
    entry: ClaimEntry,
    loop: Loop,
    values: Mapping[str, float],
    done: Mapping[str, Claim],
    seed: int,
) -> Claim:
    """Is the claim's loop asymptotically stable at e = 0? (see the module docstring)"""
    coupled = loop.dynamic is not None
    if coupled:
        f = sp.Matrix([*loop.edot, *loop.zdot_loop]).subs(CONSTANT_REFERENCE)
        state = sp.Matrix([*s.e, *s.z])
        W = None if loop.W is None else sp.expand(loop.W + loop.Vz)
    else:
        f = loop.edot.subs(CONSTANT_REFERENCE)
        state = s.e
        W = loop.W
    f = f.applyfunc(sp.expand)
    eq, lin, verdict = analyse(f, state, W=W, seed=seed, tag=entry.id)
    origin = [sp.factor(r) for r in origin_residual(f, state) if r != 0]
    parts: list[str] = []
    data: dict[str, float] = {}

    if loop.W is not None:
        parts += _lyapunov_parts(loop, coupled)
    star = fmt(eq.point)
    exist = f" (exists iff {' and '.join(fmt(c) for c in eq.existence)})" if eq.existence else ""
    parts.append(f"equilibrium {fmt(state)} = {star}{exist}")
    if origin:
        parts.append(
            f"e = 0 is an equilibrium only if {' and '.join(f'{fmt(o)} = 0' for o in origin)}"
        )
    if lin.block_triangular:
        blocks = " -> ".join("(" + ", ".join(t.name for t in b) + ")" for b in lin.blocks)
        parts.append(f"the linearization is a cascade {blocks}")
    parts.append(
        f"at the equilibrium: exponentially stable iff {_hurwitz_text(lin)}"
        + (" (proven)" if verdict.exponential.get("proven") else "")
    )
    if verdict.unstable:
        u = verdict.unstable
        parts.append(
            f"unstable at {_point_text(u['point'])} (eigenvalue {u['eigenvalue'][0]:.3g} "
            f"± {abs(u['eigenvalue'][1]):.3g}i)"
        )
    parts += _boundary_text(verdict)

    # the claim is about e = 0: where e* = 0, i.e. at the offsets' zero set
    sub0 = {s.d: 0} if origin else {}
    f0 = f.subs(sub0)
    eq0, lin0, verdict0 = (
        (eq, lin, verdict)
        if not origin
        else analyse(
            f0, state, W=None if W is None else W.subs(sub0), seed=seed, tag=entry.id + ".d0"
        )
    )
    if origin:
        parts.append(f"at d = 0 (e* = 0): exponentially stable iff {_conds(lin0.conditions)}")
        parts += [f"at d = 0, {t}" for t in _boundary_text(verdict0)]
        kinematic = f0[:3, :].subs({s.z_v: 0, s.z_omega: 0})
        others = [c for c in equilibria_on_axis(kinematic, seed, entry.id) if c != 0]
        if others and not coupled:
            parts.append(
                "other equilibria with e_x = e_y = 0: "
                + ", ".join(f"e_phi = {fmt(c)}" for c in others)
                + ", so not global"
            )

    if values:
        free = set(lin.jacobian.free_symbols) | set(lin0.jacobian.free_symbols)
        free |= set().union(*[p.free_symbols for p in eq.point])
        at, notes, missing = _values(entry, values, free, done)
        if at is not None:
            data["section_v_slowest_mode"] = slowest_mode(lin.jacobian, at)
            data["section_v_slowest_mode_d0"] = slowest_mode(lin0.jacobian, at)
            for sym, expr in zip(state, eq.point, strict=True):
                if expr != 0:
                    data[f"section_v_{sym.name}_star"] = float(expr.subs(at))
            parts.append(
                "at the values of [values] ("
                + "; ".join(notes or ["as given"])
                + "): slowest mode at the equilibrium "
                + _mode(data["section_v_slowest_mode"])
                + (f", at d = 0 {_mode(data['section_v_slowest_mode_d0'])}" if origin else "")
            )
        else:
            parts.append(f"no figures at [values]: no value for {', '.join(missing)}")

    if coupled and lin0.block_triangular and _upstream_proven(lin0, state):
        # a cascade: z is driven by nothing of e and decays exponentially, so locally the
        # loop is as stable as its kinematic block at z = 0 (the cascade argument)
        kin = f0[:3, :].subs({s.z_v: 0, s.z_omega: 0})
        _, lin_k, verdict_k = analyse(
            kin,
            s.e,
            W=loop.W.subs(sub0) if loop.W is not None else None,
            seed=seed,
            tag=entry.id + ".kinematic",
        )
        parts.append(
            "z decays exponentially whatever e does, so by the cascade argument the local "
            f"verdict is that of the kinematic block at z = 0: {verdict_k.status}"
            + (f" ({'; '.join(_boundary_text(verdict_k))})" if verdict_k.boundary else "")
        )
        lin0, verdict0 = lin_k, verdict_k
    status, condition, cex = _status(origin, lin0, verdict0, verdict)
    return Claim(
        entry.id,
        entry.text,
        f"closed loop {fmt(state)}' = {fmt(f)}",
        status,
        condition=condition,
        note="; ".join(parts),
        counterexample=cex,
        data=data or None,
        derived_expr=f,
    )


def _hurwitz_text(lin) -> str:
    """The Hurwitz conditions, in sin/cos of the equilibrium angle when that is shorter."""
    full = _conds(lin.conditions)
    compact = lin.compact
    if compact and compact.get("conditions"):
        S, C = compact["S"], compact["C"]
        short = _conds(compact["conditions"])
        where = f" with {S} = {fmt(compact['values'][S])}, {C} = {fmt(compact['values'][C])}"
        if len(short) + len(where) < len(full):
            return short + where
    return full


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
    """What W' says along the loop: the variables it vanishes in (Barbalat's limit)."""
    out = []
    e_and_z = set(s.e) | set(s.z)
    if coupled:
        Vzdot = sp.factor(loop.Vzdot)
        if Vzdot.free_symbols & e_and_z <= set(s.z):
            out.append(f"Vz' = {fmt(Vzdot)}: Barbalat gives z -> 0, nothing of e")
        cross = sp.factor(sp.expand(loop.Wdot - loop.Wdot.subs({s.z_v: 0, s.z_omega: 0})))
        if cross != 0:
            out.append(f"W' along the coupled loop has the cross terms {fmt(cross)}")
        return out
    Wdot0 = sp.factor(loop.Wdot.subs(s.d, 0))
    vars_ = sorted((Wdot0.free_symbols & e_and_z), key=str)
    out.append(
        f"W' = {fmt(sp.factor(loop.Wdot))} (at d = 0: {fmt(Wdot0)}): Barbalat gives only "
        + ", ".join(f"{v} -> 0" for v in vars_)
    )
    return out


def _status(origin, lin0, verdict0, verdict) -> tuple[str, str, Any]:
    """The claim's verdict: e -> 0 needs e* = 0 and (asymptotic) stability there."""
    if verdict0.status == "unstable" and not origin:
        return "fails", "", verdict0.unstable["point"]
    if verdict0.status == "undecided":
        return "undecided", "", None
    if not origin and verdict0.status in ("exponential", "asymptotic"):
        return "holds", "", None
    if verdict0.status == "unstable":
        return "fails", "", verdict0.unstable["point"]
    conds = [f"{fmt(o)} = 0" for o in origin]
    conds += [f"{fmt(c)} > 0" for c in _asymptotic_conditions(lin0, verdict0)]
    cex = verdict.unstable["point"] if verdict.unstable else None
    return "conditional", " and ".join(conds) + f" (local{_assumed()})", cex


def _assumed() -> str:
    """Sign assumptions of the stability analysis beyond the symbols' own (v_r > 0)."""
    extra = [t.name for t, (lo, _) in DEFAULT_DOMAINS.items() if lo > 0 and not t.is_positive]
    return f", {' and '.join(f'{n} > 0' for n in extra)}" if extra else ""
