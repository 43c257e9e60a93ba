"""What is exported: the function specs, by name, with the paper's equation numbers."""

from __future__ import annotations

import sympy as sp

from derive import symbols as s
from derive.export import FunctionSpec
from derive.model import Model


def model_functions(model: Model) -> list[FunctionSpec]:
    """The model's public functions (issue: model and export)."""
    q, V, p, tau, qdot = ("q", s.q), ("V", s.V), ("p", s.p), ("tau", s.tau), ("qdot", s.qdot)
    W = model.H * s.V
    return [
        FunctionSpec("kinematics", "qdot = S(q) V, eq. (7)", [q, V, p], [("qdot", model.S * s.V)]),
        FunctionSpec(
            "wheel_speeds",
            "W = [omega_r, omega_l] = H V, wheel angular rates in rad/s, right wheel first (eq. 6)",
            [V, p],
            [("W", W)],
        ),
        FunctionSpec("mass_matrix", "inertia matrix M(q) of eq. (1)", [q, p], [("M", model.M)]),
        FunctionSpec(
            "reduced_dynamics",
            "Mbar = S^T M S, Cbar = S^T M Sdot + S^T C S, Bbar = S^T B (eq. 10)",
            [q, V, p],
            [("Mbar", model.Mbar), ("Cbar", model.Cbar), ("Bbar", model.Bbar)],
        ),
        FunctionSpec(
            "forward_dynamics",
            "Vdot = Mbar^-1 (Bbar tau - Cbar V), eq. (10)",
            [q, V, tau, p],
            [("Vdot", model.Vdot)],
        ),
        FunctionSpec(
            "constraint",
            "residual A(q) qdot of the nonholonomic constraint (2)",
            [q, qdot, p],
            [("residual", sp.Matrix(model.A * s.qdot))],
        ),
    ]
