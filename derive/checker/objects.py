"""The derived objects a claim may name, and the closed loop a claim may be about.

:func:`model_objects` binds the names of the model (``M``, ``S``, ``Mbar``, ``edot``, ...)
to what :mod:`derive.model.model` and :mod:`derive.model.control` derived. :class:`Loop` builds, from a
claim's ``point``, ``law``, ``lyapunov`` and ``dynamic_law``, the closed-loop objects
(``Wdot``, ``Vzdot``, ``Wcdot``, ``zdot_loop``, ...) and the facts that go with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.trigpoly import expanded
from derive.model.control import (
    Control,
    along,
    error_dynamics,
    input_gain,
    law_rate,
    raw_error_rate,
    tracked_point,
    tracking_error,
    unicycle_rates,
)
from derive.model.model import Model


@dataclass(frozen=True)
class Obj:
    """A derived object: its value and a one-line meaning (with its equation)."""

    value: sp.Basic | sp.Matrix
    meaning: str
    needs: str = ""  # the claim fields it needs ("lyapunov", "law", "dynamic_law")


#: Tracked points: distance ahead of C_c.
POINT_OFFSET = {"com": sp.S.Zero, "axle": s.d}


def reduced_residual(model: Model) -> sp.Matrix:
    """S^T (M qddot + C qdot - B tau) along qdot = S V: the projected dynamics (9)."""
    kin = model.kinematics
    qddot = s.time_derivative(model.S * s.V, s.Q_RATES).subs(kin)
    mm = s.matmul
    inner = mm(model.M, qddot) + mm(mm(model.C.subs(kin), model.S), s.V) - mm(model.B, s.tau)
    return mm(model.S.T, inner)


def model_objects(model: Model, ctrl: Control) -> dict[str, Obj]:
    """Every context-free derived object, by the name claims use."""
    kin = model.kinematics
    return {
        "M": Obj(model.M, "inertia matrix M(q) of (1), 3x3"),
        "C": Obj(model.C, "Coriolis matrix C(q, qdot) of (1) (Christoffel), 3x3"),
        "Cqdot": Obj(model.Cqdot, "C(q, qdot) qdot, 3x1"),
        "G": Obj(model.G, "gravity vector G of (1) (flat terrain), 3x1"),
        "A": Obj(model.A, "constraint matrix A(q) of (2): A qdot = 0, 1x3"),
        "B": Obj(model.B, "input matrix B(q) of (1), 3x2"),
        "S": Obj(model.S, "S(q) of (7), body form qdot = S V, 3x2"),
        "Sdot": Obj(model.Sdot, "dS/dt along qdot = S V, 3x2"),
        "S_W": Obj(model.S_W, "S of (5), wheel form qdot = S_W [omega_R, omega_L], 3x2"),
        "H": Obj(model.H, "H of (6): [omega_R, omega_L] = H V, 2x2"),
        "Mbar": Obj(model.Mbar, "S^T M S of (10), 2x2"),
        "Cbar": Obj(model.Cbar, "S^T M Sdot + S^T C S of (10), 2x2"),
        "Bbar": Obj(model.Bbar, "S^T B of (10), 2x2"),
        "Mbardot": Obj(model.Mbardot, "dMbar/dt along qdot = S V, 2x2"),
        "Mbar11": Obj(model.Mbar[0, 0], "entry (1,1) of Mbar, scalar"),
        "Mbardot11": Obj(model.Mbardot[0, 0], "entry (1,1) of dMbar/dt, scalar"),
        "Cbar_T": Obj(model.Cbar.T, "Cbar transposed, 2x2"),
        "Vdot_model": Obj(model.Vdot, "Vdot = Mbar^-1 (Bbar tau - Cbar V) of (10), 2x1"),
        "qddot_model": Obj(
            s.time_derivative(model.S * s.V, s.Q_RATES).subs(kin),
            "qddot = d/dt (S V) along qdot = S V (8), 3x1",
        ),
        "reduced": Obj(
            reduced_residual(model), "S^T (M qddot + C qdot - B tau) along qdot = S V (9), 2x1"
        ),
        "edot_raw": Obj(
            raw_error_rate(model, 0),
            "d/dt of (12) at C_c in q, q_r, along qdot = S V and a unicycle reference, 3x1",
        ),
        "kanayama": Obj(ctrl.V_c, "Kanayama's law V_c(e) with gains k_x, k_y, k_phi, 2x1"),
    }


#: Objects that exist only in a claim's closed-loop context (documented for --objects).
LOOP_OBJECTS: dict[str, tuple[str, str]] = {
    "edot": (
        "error dynamics e' of the claim's point (default C_c), d kept, 3x1; in a file with "
        "a [system], its rates",
        "",
    ),
    "V_d": ("the claim's kinematic law V_d(e), 2x1", "law"),
    "Vdot_d": ("exact rate of V_d along the loop, 2x1", "law"),
    "Wdot": ("rate of the claim's lyapunov W along the loop, scalar", "lyapunov"),
    "Vz": ("z^T Mbar z / 2 (20), scalar", ""),
    "Vzdot": ("rate of Vz: with zdot free, or along the loop under dynamic_law, scalar", ""),
    "Wcdot": ("rate of W + Vz along the real loop V = V_d + z, scalar", "dynamic_law"),
    "zdot_loop": ("z' under the claim's dynamic_law, 2x1", "dynamic_law"),
    "taubar": ("the claim's dynamic law (reduced torque), 2x1", "dynamic_law"),
    "G_e": ("d(e')/dV: how z enters the error dynamics, 3x2", ""),
}


@dataclass
class Loop:
    """The closed loop a claim is about: tracked point, kinematic law, W and dynamic law.

    With no law, V is free; with a law and no dynamic law, V = V_d(e) (the kinematic loop);
    with a dynamic law, V = V_d(e) + z and z moves under the reduced dynamics (10).
    """

    model: Model
    ctrl: Control
    point: str = "com"
    law: sp.Matrix | None = None
    W: sp.Expr | None = None
    dynamic: sp.Matrix | str | None = None  # a printed taubar, or "composite"
    with_z: bool = False  # V = V_d + z (a dynamic law is given), else V = V_d
    #: a claims file's own error dynamics ([system]): its state and rates x' = f(x, V),
    #: in place of e and the tracked point's (12)-(13); None: the toolkit's
    system: tuple[sp.Matrix, sp.Matrix] | None = None
    #: the symbols of the [system]'s names (states and parameters), by name
    names: dict[str, sp.Symbol] = field(default_factory=dict)

    @cached_property
    def a(self) -> sp.Expr:
        return POINT_OFFSET[self.point]

    @cached_property
    def state(self) -> sp.Matrix:
        """The error the loop moves: the file's [system] states, else e = [e_x, e_y, e_phi]."""
        return s.e if self.system is None else self.system[0]

    @cached_property
    def edot_free(self) -> sp.Matrix:
        """e'(e, V) of the tracked point (or the file's system), V free."""
        if self.system is not None:
            return self.system[1]
        if self.point == "com":
            return self.ctrl.edot
        return self.ctrl.edot_at.subs(s.a, self.a)

    @cached_property
    def V_of(self) -> dict:
        """V as a function of the loop's coordinates."""
        if self.law is None:
            return {}
        target = self.law + (s.z if self.with_z else sp.zeros(2, 1))
        return dict(zip(s.V, target, strict=True))

    @cached_property
    def edot(self) -> sp.Matrix:
        return self.edot_free.subs(self.V_of) if self.V_of else self.edot_free

    @cached_property
    def Vdot_d(self) -> sp.Matrix:
        """dV_d/dt along the loop (e moves with the actual V)."""
        return law_rate(self.law, self.edot_free).applyfunc(sp.expand).subs(self.V_of)

    @cached_property
    def G_e(self) -> sp.Matrix:
        return input_gain(self.edot_free)

    @cached_property
    def taubar(self) -> sp.Matrix:
        """The dynamic law, in the loop coordinates (e, z)."""
        m = self.model
        V_d = self.law
        Vdot_d = self.Vdot_d
        Cbar = m.Cbar.subs(self.V_of)
        Kmat = sp.diag(*s.K)
        if isinstance(self.dynamic, str) and self.dynamic == "composite":
            grad = sp.Matrix([self.W]).jacobian(s.e)
            G = self.G_e.subs(self.V_of)
            mm = s.matmul
            return mm(m.Mbar, Vdot_d) + mm(Cbar, V_d) - mm(Kmat, s.z) - mm(G.T, grad.T)
        return sp.Matrix(self.dynamic).subs(self.V_of)

    @cached_property
    def zdot_loop(self) -> sp.Matrix:
        """z' = Vdot - Vdot_d with Vdot from (10) under the dynamic law."""
        m = self.model
        Cbar = m.Cbar.subs(self.V_of)
        Vdot = m.Mbar.LUsolve(self.taubar - Cbar * (self.law + s.z))
        return (Vdot - self.Vdot_d).applyfunc(sp.expand)

    @cached_property
    def Wdot(self) -> sp.Expr:
        return expanded(along(self.W, self.edot, self.state))

    @cached_property
    def Vz(self) -> sp.Expr:
        return expanded((s.z.T * self.model.Mbar * s.z)[0] / 2)

    @cached_property
    def Vzdot(self) -> sp.Expr:
        m = self.model
        Mbardot = m.Mbardot.subs(self.V_of) if self.V_of else m.Mbardot
        if self.dynamic is None:
            Mbar_zdot = s.matmul(m.Mbar, s.zdot)
        else:  # Mbar z' = taubar - Cbar V - Mbar Vdot_d by (10): z' without Mbar's inverse
            V = self.law + s.z
            Mbar_zdot = (
                self.taubar - s.matmul(m.Cbar.subs(self.V_of), V) - s.matmul(m.Mbar, self.Vdot_d)
            )
        mm = s.matmul
        return expanded(mm(s.z.T, Mbar_zdot)[0] + mm(mm(s.z.T, Mbardot), s.z)[0] / 2)

    @cached_property
    def Wcdot(self) -> sp.Expr:
        return expanded(self.Wdot + self.Vzdot)

    def objects(self) -> dict[str, sp.Basic]:
        """The loop's objects that this claim's fields make available (lazily evaluated)."""
        out: dict[str, object] = {"edot": lambda: self.edot, "Vz": lambda: self.Vz}
        out["Vzdot"] = lambda: self.Vzdot
        out["G_e"] = lambda: self.G_e
        if self.law is not None:
            out["V_d"] = lambda: self.law
            out["Vdot_d"] = lambda: self.Vdot_d
        if self.W is not None:
            out["Wdot"] = lambda: self.Wdot
        if self.dynamic is not None:
            out["zdot_loop"] = lambda: self.zdot_loop
            out["taubar"] = lambda: self.taubar
            if self.W is not None:
                out["Wcdot"] = lambda: self.Wcdot
        return out

    # ---------------------------------------------------------------- facts
    def fact(self, name: str) -> dict:
        """A named substitution applied to both sides of an equality claim."""
        m = self.model
        if name == "kinematics":
            return m.kinematics
        if name == "wheel_rates":
            return m.wheel_rates
        if name == "error":
            e_def = tracking_error(tracked_point(s.q, self.a), s.q_r)
            return dict(zip(s.e, e_def, strict=True))
        if name == "reference":
            rates = unicycle_rates()
            return {s.xdot_r: rates[s.x_r], s.ydot_r: rates[s.y_r]}
        if name == "error_rates":
            return dict(zip((s.exdot, s.eydot, s.ephidot), self.edot, strict=True))
        if name == "loop":
            if self.dynamic is None:
                return dict(self.V_of)
            return {**dict(zip(s.zdot, self.zdot_loop, strict=True)), **self.V_of}
        raise KeyError(name)


def error_dynamics_at(model: Model, point: str) -> sp.Matrix:
    """e' of a tracked point (for callers outside a claim)."""
    return error_dynamics(model, POINT_OFFSET[point])
