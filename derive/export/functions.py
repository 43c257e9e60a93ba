"""What is exported: the function specs, by name, with the paper's equation numbers."""

from __future__ import annotations

import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.trigpoly import expanded
from derive.export.export import FunctionSpec
from derive.model.model import Model


def model_functions(model: Model) -> list[FunctionSpec]:
    """The model's public functions (issue: model and export)."""
    q, V, p, tau, qdot = ("q", s.q), ("V", s.V), ("p", model.p), ("tau", s.tau), ("qdot", s.qdot)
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


def _controller_inputs(with_a: bool, p: sp.Matrix):
    ins = [
        ("q", s.q),
        ("V", s.V),
        ("q_r", s.q_r),
        ("V_r", s.V_r),
        ("Vdot_r", s.Vdot_r),
        ("k", s.k),
        ("K", s.K),
        ("p", p),
    ]
    return ins + [("a", sp.Matrix([s.a]))] if with_a else ins


def control_functions(model, ctrl) -> list[FunctionSpec]:
    """The controllers of Section IV (issue: control laws), each also for a tracked point a."""
    from derive.model.control import torques, tracked_point, tracking_error, with_error

    e_in, V_r, k, p = ("e", s.e), ("V_r", s.V_r), ("k", s.k), ("p", model.p)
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
                    _controller_inputs(bool(suffix), model.p),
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
    specs.append(lyapunov_rate_spec(model, ctrl))
    return specs


def lyapunov_rate_spec(model, ctrl) -> FunctionSpec:
    """d/dt W (15) and d/dt (W + Vz) (15) + (20) along the real loop: e driven by
    V = V_c + z, z by the reduced dynamics (10) under the applied torque tau (saturated or
    not: the caller's), Mbar zdot = Bbar tau - Cbar V - Mbar Vdot_c."""
    from derive.model.control import along, lyapunov_derivative_combined

    Wcdot = lyapunov_derivative_combined(ctrl, model.Bbar * s.tau, model)
    Wdot = expanded(along(ctrl.W, ctrl.edot_at.subs(dict(zip(s.V, ctrl.V_c + s.z, strict=True)))))
    ins = [("e", s.e), ("z", s.z), ("tau", s.tau), ("q", s.q), ("V_r", s.V_r)]
    ins += [("Vdot_r", s.Vdot_r), ("k", s.k), ("p", model.p), ("a", sp.Matrix([s.a]))]
    return FunctionSpec(
        "lyapunov_rate",
        "dW/dt of (15) and d(W + Vz)/dt of (15) + (20) along the loop V = V_c + z under the "
        "applied torque tau, tracking the point a ahead of C_c",
        ins,
        [("Wdot", sp.Matrix([Wdot])), ("Wcdot", sp.Matrix([Wcdot]))],
    )


# --------------------------------------------------------------------------------------
# Element names and units of every input and output, for the manifest
# --------------------------------------------------------------------------------------
#: SI unit of each input element, by symbol name (the robot's parameters carry their own).
UNITS: dict[str, str] = {
    **dict.fromkeys(("x", "y", "x_r", "y_r", "e_x", "e_y", "a"), "m"),
    **dict.fromkeys(("phi", "phi_r", "e_phi"), "rad"),
    **dict.fromkeys(("v", "v_r", "xdot", "ydot", "z_v"), "m/s"),
    **dict.fromkeys(("omega", "omega_r", "phidot", "z_omega"), "rad/s"),
    "vdot_r": "m/s^2",
    "omegadot_r": "rad/s^2",
    **dict.fromkeys(("tau_r", "tau_l"), "N m"),
    "k_x": "1/s",
    "k_y": "1/m^2",
    "k_phi": "1/m",
    "K_1": "N s/m",
    "K_2": "N m s",
}
#: Element names and units of the vector outputs, by output name.
OUTPUT_ELEMENTS: dict[str, tuple[tuple[str, str], ...]] = {
    "qdot": (("xdot", "m/s"), ("ydot", "m/s"), ("phidot", "rad/s")),
    "W": (("omega_R", "rad/s"), ("omega_L", "rad/s")),
    "Vdot": (("vdot", "m/s^2"), ("omegadot", "rad/s^2")),
    "residual": (("A_qdot", "m/s"),),
    "e": (("e_x", "m"), ("e_y", "m"), ("e_phi", "rad")),
    "q_P": (("x_P", "m"), ("y_P", "m"), ("phi_P", "rad")),
    "V_c": (("v_c", "m/s"), ("omega_c", "rad/s")),
    "Vdot_c": (("vdot_c", "m/s^2"), ("omegadot_c", "rad/s^2")),
    "tau": (("tau_r", "N m"), ("tau_l", "N m")),
}
#: Lyapunov values (15), (20): W is in m^2 (k_y in 1/m^2), Vz an energy.
_SCALAR_UNITS = {
    "Vz": "J",
    "Wc": "m^2 + J (a sum of the two, as printed)",
    "Wdot": "m^2/s",
    "Wcdot": "m^2/s + W (J/s)",
}


def _power(base: str, n: int) -> str:
    return "1" if n == 0 else base if n == 1 else f"{base}^{n}"


def _matrix_units(name: str, rows: int, cols: int) -> list[str]:
    """Units of M (on q = [x, y, phi]), Mbar, Cbar (on V = [v, omega]) and Bbar, column-major.

    Entry (i, j) of an inertia matrix is kg m^(a_i + a_j), a = 1 for an angle, 0 for a length.
    """
    ang = [0, 0, 1] if name == "M" else [0, 1]
    out = []
    for j in range(cols):
        for i in range(rows):
            if name == "Bbar":  # row 0 is a force per wheel torque (1/m), row 1 a torque (1)
                out.append("1/m" if ang[i] == 0 else "1")
                continue
            unit = "kg" + ("" if ang[i] + ang[j] == 0 else " " + _power("m", ang[i] + ang[j]))
            out.append(unit + ("/s" if name == "Cbar" else ""))
    return out


def _text(e: sp.Basic) -> str:
    """``str(e)``: a plain Symbol's is its name (StrPrinter's ``_print_Symbol``), without a
    printer made for it."""
    return e.name if type(e) is sp.Symbol else str(e)


def io_entries(spec: FunctionSpec, param_units: dict[str, str]) -> tuple[list, list]:
    """The manifest's ``inputs`` and ``outputs`` of a function: in calling order, each with
    its shape, its element names (column-major) and their SI units."""
    units = {**UNITS, **param_units}
    ins = []
    for n, m in spec.inputs:
        names = [_text(e) for e in m.T.flat()]
        ins.append(
            {
                "name": n,
                "shape": [m.rows, m.cols],
                "elements": names,
                "units": [units[name] for name in names],
            }
        )
    outs = []
    for n, m in spec.outputs:
        if n in OUTPUT_ELEMENTS:
            names, us = (list(col) for col in zip(*OUTPUT_ELEMENTS[n], strict=True))
        elif m.rows * m.cols == 1:
            names, us = [n], [_SCALAR_UNITS.get(n, "m^2")]
        else:
            names = [f"{n}[{i},{j}]" for j in range(m.cols) for i in range(m.rows)]
            us = _matrix_units(n, m.rows, m.cols)
        outs.append({"name": n, "shape": [m.rows, m.cols], "elements": names, "units": us})
    return ins, outs
