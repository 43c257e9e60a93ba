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


def _controller_inputs(with_a: bool):
    ins = [
        ("q", s.q),
        ("V", s.V),
        ("q_r", s.q_r),
        ("V_r", s.V_r),
        ("Vdot_r", s.Vdot_r),
        ("k", s.k),
        ("K", s.K),
        ("p", s.p),
    ]
    return ins + [("a", sp.Matrix([s.a]))] if with_a else ins


def control_functions(model, ctrl) -> list[FunctionSpec]:
    """The controllers of Section IV (issue: control laws), each also for a tracked point a."""
    from derive.control import torques, tracked_point, tracking_error, with_error

    e_in, V_r, k, p = ("e", s.e), ("V_r", s.V_r), ("k", s.k), ("p", s.p)
    a_in = ("a", sp.Matrix([s.a]))
    specs = [
        FunctionSpec(
            "tracking_error",
            "e = R(phi)(q_r - q), Kanayama transform eq. (12)",
            [("q", s.q), ("q_r", s.q_r)],
            [("e", tracking_error(s.q, s.q_r))],
        ),
        FunctionSpec(
            "tracked_point",
            "pose of the point a ahead of C_c (a = 0: C_c, a = d: axle C_0), m",
            [("q", s.q), a_in],
            [("q_P", tracked_point(s.q, s.a))],
        ),
        FunctionSpec(
            "kinematic_control",
            "V_c = [k_x e_x + v_r cos e_phi, omega_r + v_r (k_y e_y + k_phi sin e_phi)]; "
            "k_phi = 0 is (14) with k_1 = k_y",
            [e_in, V_r, k],
            [("V_c", ctrl.V_c)],
        ),
    ]
    rate_ins = [e_in, ("V", s.V), V_r, ("Vdot_r", s.Vdot_r), k, p]
    for suffix, a, extra in (("", 0, []), ("_at", s.a, [a_in])):
        where = "tracking C_c (a = 0)" if not suffix else "tracking the point a ahead of C_c"
        specs.append(
            FunctionSpec(
                f"kinematic_control_rate{suffix}",
                f"exact dV_c/dt along the loop (actual V drives e), {where}",
                rate_ins + extra,
                [("Vdot_c", ctrl.Vdot_c_at.subs(s.a, a))],
            )
        )
        for name, tau_bar, doc in (
            ("dynamic_control", ctrl.tau_bar_at, "eq. (18): taubar = Mbar Vdot_c + Cbar V_c - K z"),
            (
                "composite_control",
                ctrl.tau_bar_comp_at,
                "backstepping: (18) minus G^T grad W, G = d(edot)/dV; d/dt(W + Vz) <= 0 if a = d",
            ),
        ):
            tau = torques(model, with_error(tau_bar.subs(s.a, a), a))
            specs.append(
                FunctionSpec(
                    f"{name}{suffix}",
                    f"tau = [tau_r, tau_l] = Bbar^-1 taubar, {doc}, {where}",
                    _controller_inputs(bool(suffix)),
                    [("tau", tau)],
                )
            )
    specs.append(
        FunctionSpec(
            "lyapunov",
            "W of (15) with k_y, Vz = z^T Mbar z / 2 (20), Wc = W + Vz",
            [e_in, ("z", s.z), ("q", s.q), k, p],
            [
                ("W", sp.Matrix([ctrl.W])),
                ("Vz", sp.Matrix([ctrl.Vz])),
                ("Wc", sp.Matrix([ctrl.W + ctrl.Vz])),
            ],
        )
    )
    return specs
