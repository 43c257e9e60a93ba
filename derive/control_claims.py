"""Claims of Section IV and the appendix: error dynamics, both controllers, Propositions 1-3."""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from derive import paper
from derive import symbols as s
from derive.claims import PARAMETER_CONDITIONS, model_env
from derive.compare import (
    Claim,
    check_equal,
    check_positive_definite,
    check_sign,
    fmt,
    zero_opinion,
)
from derive.control import (
    Control,
    along,
    combined_rates,
    lyapunov_W,
    raw_error_rate,
    tracking_error,
    vz_rate,
)
from derive.model import Model
from derive.stability import (
    CONSTANT_REFERENCE,
    equilibria_on_axis,
    linearize,
    origin_residual,
    unstable_point,
)

#: Symbols a sign claim may need restricted (zero, or non-negative).
#: v_r = 0 (no reference motion) and omega_r restrictions would be degenerate rescues.
SIGN_CONDITIONS = ((s.d, "zero"), (s.v_r, "nonneg"), (s.k_phi, "zero"))


def control_env(model: Model) -> dict[str, Any]:
    return {**model_env(model), "K": sp.diag(*s.K)}


def at_com(expr):
    """Specialise an expression of the tracked-point family to C_c (a = 0), as the paper."""
    return expr.subs(s.a, 0)


def law_14_as_V(ctrl: Control) -> dict:
    return dict(zip(s.V, ctrl.V_14, strict=True))


def error_facts(a: sp.Expr = 0) -> dict:
    """e written in q and q_r (eq. 12), to compare the appendix's raw-coordinate steps."""
    from derive.control import tracked_point

    return dict(zip(s.e, tracking_error(tracked_point(s.q, a), s.q_r), strict=True))


def reference_facts() -> dict:
    return {s.xdot_r: s.v_r * sp.cos(s.phi_r), s.ydot_r: s.v_r * sp.sin(s.phi_r)}


# --------------------------------------------------------------------------------------
def error_claims(model: Model, ctrl: Control, seed: int) -> list[Claim]:
    """(13) and the appendix's proof of Proposition 1, step by step."""
    env = control_env(model)
    common = {"env": env, "conditions": PARAMETER_CONDITIONS, "seed": seed}
    out = [check_equal(paper.CONTROL["eq13"], ctrl.edot, **common)]
    raw = raw_error_rate(model, 0)
    facts = [error_facts(), model.kinematics, reference_facts()]
    for pid, printed in paper.APPENDIX.items():
        if pid.startswith("A.28"):
            target = sp.Matrix([raw[0]])
        elif pid.startswith("A.29"):
            target = sp.Matrix([raw[1]])
        elif pid == "A.30":
            target = sp.Matrix([raw[2]])
        else:
            target = sp.zeros(*printed.build(env).shape)
        out.append(
            check_equal(
                printed, target, facts=facts, derived_text=_appendix_text(pid, raw), **common
            )
        )
    return out


def _appendix_text(pid: str, raw: sp.Matrix) -> str:
    if pid.startswith(("A.28", "A.29", "A.30")):
        row = {"A.28": 0, "A.29": 1, "A.30": 2}[pid[:4]]
        return (
            f"d/dt of (12), row {row + 1}, along qdot = S V (d symbolic) and a unicycle reference"
        )
    return "identity along qdot = S V (d symbolic) and a unicycle reference"


def prop1_claim(claims: dict[str, Claim]) -> Claim:
    """Proposition 1 holds exactly as far as (13) and the appendix's steps do."""
    steps = [c for k, c in claims.items() if k.startswith("A.")]
    bad = [c.id for c in steps if c.status not in ("holds", "corrected")]
    e13 = claims["eq13"]
    note = f"(13): {e13.status}" + (f" ({e13.note})" if e13.note else "")
    if bad:
        note += f"; appendix steps needing more than a correction: {', '.join(bad)}"
    return Claim(
        "prop1",
        "Using (2), (3) and (12), the error dynamics are (13)",
        e13.derived,
        e13.status,
        condition=e13.condition,
        note=note,
    )


# --------------------------------------------------------------------------------------
def kinematic_claims(model: Model, ctrl: Control, seed: int) -> list[Claim]:
    """(14)-(16), Section V's gains and Proposition 2."""
    env = control_env(model)
    common = {"env": env, "conditions": PARAMETER_CONDITIONS, "seed": seed}
    out = [gain_claim(ctrl, seed)]
    W1 = lyapunov_W(s.e, s.k_1)
    out.append(lyapunov_candidate_claim(paper.CONTROL["eq15"], seed))
    Wdot_free = sp.expand(along(W1, ctrl.edot))  # along (13) before a law is chosen
    for pid in ("eq16.line2", "eq16.line3"):
        out.append(check_equal(paper.CONTROL[pid], sp.Matrix([Wdot_free]), **common))
    Wdot_14 = sp.expand(Wdot_free.subs(law_14_as_V(ctrl)))
    out.append(check_equal(paper.CONTROL["eq16"], sp.Matrix([Wdot_14]), **common))
    out.append(
        check_sign(
            "eq16.sign",
            "W' <= 0 under (14): 'negative because k_x is a positive gain'",
            Wdot_14,
            conditions=SIGN_CONDITIONS,
            seed=seed,
        )
    )
    Wdot_kan = at_com(ctrl.Wdot_at)
    out.append(
        check_sign(
            "eq16.kanayama",
            "W' <= 0 under Kanayama's law (W with k_y in place of k_1)",
            Wdot_kan,
            conditions=SIGN_CONDITIONS,
            seed=seed,
        )
    )
    return out


def lyapunov_candidate_claim(printed, seed: int) -> Claim:
    """(15) as printed is a Lyapunov candidate: W >= 0, and positive definite at e = 0."""
    W = printed.build({})[0]
    sign = check_sign(printed.id, printed.statement, W, sign=+1, seed=seed)
    hess = sp.hessian(W, s.e).subs({xi: 0 for xi in s.e})
    pd = check_positive_definite(
        printed.id, printed.statement, {"Hessian of W at e = 0": hess}, seed=seed
    )
    if sign.status != "holds":
        return sign
    if pd.status != "holds":
        pd.note = f"W >= 0 but not positive definite at e = 0: {pd.note}"
        return pd
    return Claim(
        printed.id,
        printed.statement,
        f"W = {fmt(W)}; {pd.derived}",
        "holds",
        note=f"W >= 0: {sign.note}; {pd.note}",
    )


def slowest_mode(J: sp.Matrix, values: dict) -> float:
    """Largest real part of the eigenvalues of a Jacobian at numeric values (1/s)."""
    lam = np.linalg.eigvals(np.array(J.subs(values), dtype=float))
    return float(lam.real.max())


def mode_text(re_lambda: float) -> str:
    tc = f", time constant {-1 / re_lambda:.3g} s" if re_lambda < 0 else " (not decaying)"
    return f"Re(lambda) = {re_lambda:.3g} 1/s{tc}"


def gain_claim(ctrl: Control, seed: int) -> Claim:
    """How (14)'s gains (k_x, k_1) relate to Section V's (k_x, k_y, k_phi)."""
    printed = paper.CONTROL["eq14"]
    residual = printed.build({}) - ctrl.V_c
    sols = sp.solve(list(residual.subs(s.k_phi, 0)), [s.k_1], dict=True)
    full = sp.solve(list(residual), [s.k_1], dict=True)
    text = f"Kanayama law V_c = {fmt(ctrl.V_c)}"
    if not sols:
        return Claim(
            "eq14", printed.statement, text, "fails", note="no gain map makes (14) a Kanayama law"
        )
    sol = sols[0]
    check = zero_opinion(residual.subs(s.k_phi, 0).subs(sol), sp.Matrix([1]), seed, "eq14")
    if check.zero is not True:
        return Claim(
            "eq14", printed.statement, text, "undecided", note="gain map not confirmed numerically"
        )
    cond = f"k_phi = 0 and k_1 = {fmt(sol[s.k_1])}"
    note = f"(14) is Kanayama's law with {cond}; Section V's k_phi = 12 has no place in (14)" + (
        "" if not full else f" (a k_phi-dependent k_1 = {fmt(full[0][s.k_1])} is not constant)"
    )
    return Claim("eq14", printed.statement, text, "conditional", condition=cond, note=note)


def prop2_claim(ctrl: Control, claims: dict[str, Claim], seed: int) -> Claim:
    """Proposition 2: what W' = -k_x x~^2 proves, and what the linearization adds."""
    loop = ctrl.edot.subs(law_14_as_V(ctrl)).subs(CONSTANT_REFERENCE)
    origin = origin_residual(loop, s.e)
    loop0 = loop.subs(s.d, 0)
    lin = linearize(loop0, s.e, seed, "prop2")
    equil = equilibria_on_axis(loop0, seed, "prop2")
    others = [c for c in equil if c != 0]
    W1 = lyapunov_W(s.e, s.k_1)
    kan = ctrl.edot.subs(dict(zip(s.V, ctrl.V_c, strict=True))).subs(s.d, 0)
    lin_kan = linearize(kan.subs(CONSTANT_REFERENCE), s.e, seed, "prop2.kan")
    origin_conds = [f"{fmt(sp.factor(r))} = 0" for r in origin if r != 0]
    cond = " and ".join(origin_conds + [f"{fmt(c)} > 0" for c in lin.open_conditions])
    parts = [
        f"W' = {claims['eq16'].derived} ({claims['eq16.sign'].status}"
        + (f": {claims['eq16.sign'].condition}" if claims["eq16.sign"].condition else "")
        + "); Barbalat gives x~ -> 0 only, not y~ or phi~",
        f"e = 0 under (14) gives e' = {fmt(origin)}" if origin_conds else "e = 0 is an equilibrium",
        f"linearization (d = 0, constant reference): {fmt(lin.charpoly)}; Hurwitz iff "
        + ", ".join(f"{fmt(c)} > 0" for c in lin.conditions),
        f"numeric eigenvalues {'agree' if lin.numeric_agrees else 'DISAGREE'}",
    ]
    if others:
        vals = ", ".join(
            f"phi~ = {fmt(c)} (W = {fmt(W1.subs({s.ex: 0, s.ey: 0, s.ephi: c}))})" for c in others
        )
        parts.append(f"other equilibria with x~ = y~ = 0: {vals}, so not global")
    parts.append(
        "Kanayama's law: Hurwitz iff " + ", ".join(f"{fmt(c)} > 0" for c in lin_kan.conditions)
    )
    gains = {**paper.SECTION_V, s.k_1: paper.SECTION_V[s.k_y]}  # k_1 = k_y (claim eq14)
    lin_d = linearize(loop, s.e, seed, "prop2.d")  # tracking C_c, d kept
    data = {
        "section_v_slowest_mode_printed_d0": slowest_mode(lin.jacobian, gains),
        "section_v_slowest_mode_kanayama_d0": slowest_mode(lin_kan.jacobian, gains),
        "section_v_slowest_mode_printed_com": slowest_mode(lin_d.jacobian, gains),
    }
    parts.append(
        "at Section V's values: slowest mode of (14) "
        + mode_text(data["section_v_slowest_mode_printed_d0"])
        + ", of Kanayama's law "
        + mode_text(data["section_v_slowest_mode_kanayama_d0"])
    )
    parts.append(
        "with d kept (tracking C_c, Jacobian at e = 0): Hurwitz iff "
        + ", ".join(f"{fmt(c)} > 0" for c in lin_d.conditions)
        + "; at Section V's values (14) has "
        + mode_text(data["section_v_slowest_mode_printed_com"])
    )
    status, cex = stability_status(lin, origin_conds, seed, "prop2")
    return Claim(
        "prop2",
        "The error dynamics (13) are asymptotically stable under (14) (Barbalat on W' = -k_x x~^2)",
        f"closed loop e' = {fmt(loop)}",
        status,
        condition=cond + " (local)" if status == "conditional" else "",
        note="; ".join(parts),
        counterexample=cex,
        data=data,
    )


def stability_status(lin, origin_conds: list[str], seed: int, tag: str):
    """Local verdict from the linearization: a Hurwitz condition that can never hold fails."""
    if not lin.numeric_agrees:
        return "undecided", None
    impossible = [c for c in lin.conditions if c.is_nonpositive]
    if impossible:
        return "fails", unstable_point(lin.jacobian, seed, tag)
    if not origin_conds and not lin.open_conditions:
        return "holds", None
    return "conditional", None


# --------------------------------------------------------------------------------------
def dynamic_claims(model: Model, ctrl: Control, seed: int) -> list[Claim]:
    """(19), (21)-(23) and the sign of V'."""
    env = control_env(model)
    common = {"env": env, "conditions": PARAMETER_CONDITIONS, "seed": seed}
    tau_bar = at_com(ctrl.tau_bar_at)
    Vdot = model.Mbar.inv() * (tau_bar - model.Cbar * s.V)
    zdot_loop = dict(zip(s.zdot, Vdot - at_com(ctrl.Vdot_c_at), strict=True))
    z_of = ctrl.z_of
    out = [
        check_equal(
            paper.CONTROL["eq19"],
            sp.zeros(2, 1),
            facts=[zdot_loop, z_of],
            derived_text="zdot = Vdot(tau of (18)) - Vdot_c, z = V - V_c",
            **common,
        )
    ]
    Vz_rate = vz_rate(model)
    out.append(check_equal(paper.CONTROL["eq21"], sp.Matrix([Vz_rate]), **common))
    zdot_19 = -model.Mbar.inv() * (model.Cbar + sp.diag(*s.K)) * s.z
    Vz_19 = sp.expand(Vz_rate.subs(dict(zip(s.zdot, zdot_19, strict=True))))
    out.append(check_equal(paper.CONTROL["eq22"], sp.Matrix([Vz_19]), **common))
    out.append(check_equal(paper.CONTROL["eq23"], sp.Matrix([Vz_19]), **common))
    out.append(
        check_sign(
            "eq23.sign",
            "V' <= 0 since K is positive definite",
            Vz_19,
            conditions=SIGN_CONDITIONS,
            seed=seed,
        )
    )
    return out


def composite_claims(
    model: Model, ctrl: Control, seed: int, rates: dict | None = None
) -> tuple[list[Claim], dict]:
    """Beyond the paper: W + Vz along the real loop (V = V_c + z), for (18) and the composite law.

    ``rates`` are :func:`derive.control.combined_rates` when the caller already has them."""
    rates = combined_rates(ctrl, model) if rates is None else rates
    out = []
    for (label, point), Wc_dot in rates.items():
        cid = f"{'prop3.composite_fn' if label == 'eq18' else 'composite'}.{point}"
        what = "(14)/(18)" if label == "eq18" else "the composite law"
        out.append(
            check_sign(
                cid,
                f"d/dt (W + 1/2 z^T Mbar z) <= 0 along the real loop under {what}, "
                f"tracking {'C_c' if point == 'com' else 'C_0'}",
                Wc_dot,
                conditions=SIGN_CONDITIONS,
                seed=seed,
            )
        )
    return out, rates


def cross_terms(ctrl: Control) -> sp.Expr:
    """The terms the paper's two separate proofs leave out: grad W . G z."""
    grad = sp.Matrix([ctrl.W]).jacobian(s.e)
    return sp.expand((grad * at_com(ctrl.G_at) * s.z)[0])


def prop3_claim(model: Model, ctrl: Control, claims: dict[str, Claim], seed: int) -> Claim:
    """Proposition 3: (23) proves z -> 0; the combined loop needs the cascade argument."""
    V_of = dict(zip(s.V, ctrl.V_c + s.z, strict=True))
    edot = at_com(ctrl.edot_at).subs(V_of)
    tau_bar = at_com(ctrl.tau_bar_at)
    Vdot = model.Mbar.inv() * (tau_bar - model.Cbar * s.V)
    zdot = (Vdot - at_com(ctrl.Vdot_c_at)).subs(V_of)
    state = sp.Matrix([*s.e, *s.z])
    # (14) is Kanayama's law with k_phi = 0, k_1 = k_y (claim eq14)
    loop = sp.Matrix([*edot, *zdot]).subs(CONSTANT_REFERENCE).subs(s.k_phi, 0).applyfunc(sp.expand)
    origin = origin_residual(loop, state)
    J = loop.subs(s.d, 0).jacobian(state).subs({xi: 0 for xi in state}).applyfunc(sp.simplify)
    triangular = J[3:, :3].is_zero_matrix
    lin_z = linearize(
        zdot.subs(CONSTANT_REFERENCE).subs({s.ex: 0, s.ey: 0, s.ephi: 0}), s.z, seed, "prop3.z"
    )
    cross = cross_terms(ctrl)
    comp = claims["prop3.composite_fn.com"]
    kin = claims["prop2"]
    cond = kin.condition.removesuffix(" (local)")
    parts = [
        f"(23): {claims['eq23'].status}, so z -> 0; it says nothing of e",
        f"(e, z) = 0 gives (e, z)' = {fmt(origin)}",
        f"cross terms left out, grad W . G z = {fmt(cross)}",
        f"d/dt(W + Vz) along (14)+(18): {comp.status}"
        + (f", violated at {comp.counterexample}" if comp.counterexample else ""),
        "linearization of (e, z) at 0 (d = 0): "
        + ("block-triangular (z-loop does not see e), so a cascade" if triangular else "coupled"),
        "z-loop Hurwitz iff "
        + ", ".join(f"{fmt(c)} > 0" for c in lin_z.conditions)
        + (" (always, for positive parameters)" if not lin_z.open_conditions else ""),
        f"so the local verdict is Proposition 2's: {kin.status}",
    ]
    if not (triangular and lin_z.numeric_agrees and not lin_z.open_conditions):
        status = "undecided"
    else:
        status = kin.status  # a cascade is as stable as its kinematic loop
    return Claim(
        "prop3",
        "The closed loop with (14) and (18) is asymptotically stable (from V' = -z^T K z)",
        f"closed loop (e, z)' = {fmt(loop)}",
        status,
        condition=cond + " (local, by cascade)" if status == "conditional" else "",
        note="; ".join(parts),
        counterexample=kin.counterexample,
    )


def section_v_claim(claims: dict[str, Claim]) -> Claim:
    """Section V lists k_x, k_y, k_phi for a law (14) with gains k_x, k_1."""
    g = claims["eq14"]
    return Claim(
        "sec5.gains",
        "Section V: the kinematic controller (14) with gains k_x = 8, k_y = 10, k_phi = 12",
        g.derived,
        g.status,
        condition=g.condition,
        note=g.note
        + "; the `printed` variant runs (14) with k_1 = k_y = 10, `kanayama` uses k_phi",
    )


def control_claims(
    model: Model, ctrl: Control, seed: int, rates: dict | None = None
) -> list[Claim]:
    """All of Section IV's claims, with the propositions assembled from them."""
    out: list[Claim] = []
    out += error_claims(model, ctrl, seed)
    by_id = {c.id: c for c in out}
    out.insert(1, prop1_claim(by_id))
    kin = kinematic_claims(model, ctrl, seed)
    out += kin
    by_id.update({c.id: c for c in kin})
    out.append(prop2_claim(ctrl, by_id, seed))
    out.append(section_v_claim(by_id))
    dyn = dynamic_claims(model, ctrl, seed)
    out += dyn
    comp, _ = composite_claims(model, ctrl, seed, rates)
    out += comp
    by_id.update({c.id: c for c in out})
    out.append(prop3_claim(model, ctrl, by_id, seed))
    return out
