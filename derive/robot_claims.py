"""The model claims every robot must satisfy: P1, P2 (eq. 11) and the energy balance.

The paper's robot gets the whole claims report (:mod:`derive.checker` reading the printed
forms in ``derive/claims/fareh.toml``); for any other robot the printed forms do not apply, and these three properties
of the derived reduced model (10) are checked with the same machinery
(:func:`derive.compare.check_equal`, :func:`derive.compare.check_positive_definite`).
"""

from __future__ import annotations

import sympy as sp

from derive import symbols as s
from derive.compare import Claim, Printed, check_equal, check_positive_definite
from derive.model import Model

#: An arbitrary vector X of P2.
X = sp.Matrix(sp.symbols("X_1 X_2", real=True))


def energy_rate(model: Model) -> sp.Matrix:
    """d/dt (V^T Mbar V / 2) along the reduced dynamics (10), Vdot = Mbar^-1 (Bbar tau - Cbar V)."""
    V = s.V
    rate = (V.T * model.Mbar * model.Vdot)[0] + (V.T * model.Mbardot * V)[0] / 2
    return sp.Matrix([rate])


def robot_claims(model: Model, seed: int = 0) -> list[Claim]:
    """P1 (Mbar, M symmetric positive definite), P2 and the energy balance for ``model``."""
    mats = {"M": model.M, "Mbar": model.Mbar}
    if model.full is not None:
        mats["M_f"] = model.full.M
    p2 = Printed(
        "P2",
        "X^T (dMbar/dt - 2 Cbar) X = 0 for all X (skew-symmetry, eq. 11 as meant)",
        lambda env: X.T * (env["Mbardot"] - 2 * env["Cbar"]) * X,
    )
    energy = Printed(
        "energy",
        "d/dt (V^T Mbar V / 2) = V^T Bbar tau along (10): the kinetic energy changes by the "
        "torques' power only",
        lambda env: env["energy_rate"],
    )
    env = {"Mbardot": model.Mbardot, "Cbar": model.Cbar, "energy_rate": energy_rate(model)}
    return [
        check_positive_definite(
            "P1", "M(q) and Mbar(q) are symmetric positive definite", mats, seed=seed
        ),
        check_equal(p2, sp.zeros(1, 1), env, seed=seed, derived_text="0"),
        check_equal(
            energy,
            sp.Matrix([(s.V.T * model.Bbar * s.tau)[0]]),
            env,
            seed=seed,
            derived_text="V^T Bbar tau",
        ),
    ]
