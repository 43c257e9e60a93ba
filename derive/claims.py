"""Assemble the claims report: each printed form of :mod:`derive.paper` against the derivation."""

from __future__ import annotations

from typing import Any

import sympy as sp

from derive import paper
from derive import symbols as s
from derive.compare import Claim, check_equal, check_positive_definite, fmt
from derive.model import Model

#: Symbols a claim may silently assume to be zero (the search tries them in this order).
PARAMETER_CONDITIONS = (s.d, s.L, s.m_w, s.m_c, s.I_m, s.I_c)


def model_env(model: Model) -> dict[str, Any]:
    """The paper's named objects, bound to what the toolkit derived."""
    return {
        "A": model.A,
        "S": model.S,
        "S_W": model.S_W,
        "Sdot": model.Sdot,
        "M": model.M,
        "C": model.C,
        "B": model.B,
        "Mbar": model.Mbar,
        "Mbardot": model.Mbardot,
        "Mbar11": model.Mbar[0, 0],
        "Mbardot11": model.Mbardot[0, 0],
        "Cbar": model.Cbar,
        "Cbar_T": model.Cbar.T,
    }


def model_claims(model: Model, seed: int = 0) -> list[Claim]:
    """Claims of Section III and of eqs. (8)-(11), P1 and P2."""
    env = model_env(model)
    kin = model.kinematics
    P = paper.MODEL
    qddot = s.time_derivative(model.S * s.V, s.Q_RATES).subs(kin)
    eq9 = model.S.T * (model.M * qddot + model.C.subs(kin) * model.S * s.V - model.B * s.tau)
    zero = sp.zeros
    common = {"env": env, "conditions": PARAMETER_CONDITIONS, "seed": seed}
    return [
        check_equal(P["eq1.M"], model.M, **common),
        check_equal(P["eq1.Cqdot"], model.Cqdot, **common),
        check_equal(P["eq1.G"], model.G, **common),
        check_equal(P["eq1.A"], model.A, **common),
        check_equal(P["eq1.B"], model.B, **common),
        check_equal(
            P["eq3"],
            model.A * s.qdot,
            derived_text=f"A(q) qdot = {fmt(model.A * s.qdot)}",
            **common,
        ),
        check_equal(P["eq4"], zero(1, 2), derived_text=f"A S = {fmt(model.A * model.S)}", **common),
        check_equal(
            P["eq4.S5"], zero(1, 2), derived_text=f"A S_W = {fmt(model.A * model.S_W)}", **common
        ),
        check_equal(
            P["eq5"],
            zero(3, 1),
            facts=[kin, model.wheel_rates],
            derived_text=f"qdot = S_W [omega_R, omega_L]^T, S_W = {fmt(model.S_W)}",
            **common,
        ),
        check_equal(
            P["eq6"],
            zero(2, 1),
            facts=[model.wheel_rates],
            derived_text=f"[omega_R, omega_L]^T = H V, H = {fmt(model.H)}",
            **common,
        ),
        check_equal(
            P["eq7"],
            zero(3, 1),
            facts=[kin],
            derived_text=f"qdot = S V, S = {fmt(model.S)}",
            **common,
        ),
        check_equal(P["eq8"], qddot, **common),
        check_equal(
            P["eq10"],
            eq9,
            facts=[kin],
            derived_text=(
                f"S^T (M qddot + C qdot - B tau) along qdot = S V; Mbar = {fmt(model.Mbar)}, "
                f"Cbar = {fmt(model.Cbar)}, Bbar = {fmt(model.Bbar)}"
            ),
            **common,
        ),
        check_positive_definite(
            "P1",
            "M(q) and Mbar(q) are symmetric positive definite",
            {"M": model.M, "Mbar": model.Mbar},
            seed=seed,
        ),
        check_equal(
            P["eq11"],
            zero(1, 1),
            derived_text=f"dMbar/dt = {fmt(env['Mbardot'])}, Cbar + Cbar^T = {fmt(model.Cbar + model.Cbar.T)}",
            **common,
        ),
    ]
