"""generated/derivation.md: every derived object in LaTeX, and the claims that do not hold.

The document is a pure function of the derivation and the claims report (no timestamps,
no dependence on set or dict iteration order beyond the fixed lists below), so
``python -m derive --check`` can compare it byte for byte.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import sympy as sp
from sympy.printing.latex import LatexPrinter

from derive.algebra import symbols as s
from derive.algebra.trigpoly import factor_once
from derive.export.export import HEADER
from derive.model.control import Control, combined_rates
from derive.model.model import Model
from derive.proof.compare import Claim

#: Subscripts of the composite-function rates: the law and the tracked point.
LAW_TEX = {"eq18": "18", "composite": "c"}
POINT_TEX = {"com": "C_c", "axle": "C_0"}

#: The paper writes the tracking error with tildes.
SYMBOL_NAMES = {s.ex: r"\tilde{x}", s.ey: r"\tilde{y}", s.ephi: r"\tilde{\phi}"}


class _Latex(LatexPrinter):
    """SymPy's LaTeX printer, each subexpression printed once per process.

    The printer keeps no state while it prints (its settings are fixed when it is made), so
    a node's text is a function of the node alone when no keyword (``exp=``) comes with it;
    the derived objects and the claims share most of their subexpressions. Keyed by the
    node's class and the node (SymPy's equality is structural); a node holding a Float is
    printed afresh (a Float prints to its own precision)."""

    def __init__(self, settings: dict):
        super().__init__(settings)
        self._memo: dict[Any, str] = {}
        self._no_float: dict[Any, bool] = {}

    def _float_free(self, expr: sp.Basic, key) -> bool:
        free = self._no_float.get(key)
        if free is None:
            if expr.is_Float:
                free = False
            else:
                free = all(
                    self._float_free(a, (type(a), a)) for a in expr.args if isinstance(a, sp.Basic)
                )
            self._no_float[key] = free
        return free

    def _print(self, expr, **kwargs) -> str:
        if kwargs or not isinstance(expr, sp.Basic):
            return super()._print(expr, **kwargs)
        key = (type(expr), expr)
        text = self._memo.get(key)
        if text is None:
            text = super()._print(expr)
            if self._float_free(expr, key):
                self._memo[key] = text
        return text


#: ``sympy.latex(obj, symbol_names=SYMBOL_NAMES)`` is ``LatexPrinter(settings).doprint(obj)``
_PRINTER: _Latex | None = None


def tex(obj: Any) -> str:
    """``sympy.latex(obj, symbol_names=SYMBOL_NAMES)``, remembered per process (a claim's
    printed and derived forms are often the objects of the model sections, or each other):
    keyed by the object's class and, for a matrix, its shape and entries (SymPy's equality
    is structural), so a remembered text is the text ``latex`` writes."""
    global _PRINTER
    if _PRINTER is None:
        _PRINTER = _Latex({"symbol_names": SYMBOL_NAMES})
    if isinstance(obj, sp.MatrixBase):
        key: Any = (type(obj), obj.shape, tuple(obj))
    elif isinstance(obj, sp.Basic):
        key = (type(obj), obj)
    else:
        return _PRINTER.doprint(obj)
    text = _TEX.get(key)
    if text is None:
        text = _TEX[key] = _PRINTER.doprint(obj)
    return text


#: (class, object) -> :func:`tex` (one document per derivation: a few hundred entries)
_TEX: dict[Any, str] = {}


def _eq(lhs: str, obj: Any) -> str:
    return f"$$\n{lhs} = {tex(obj)}\n$$\n"


def _objects(model: Model, ctrl: Control, rates: dict) -> dict[str, Any]:
    """Section -> [(lhs in LaTeX, one-line description, object)], in the paper's order."""
    a0 = {s.a: 0}
    W_of = sp.Matrix([s.omega_r_w, s.omega_l_w])
    model_objs = [
        ("T", "kinetic energy of platform and wheels", model.T),
        ("M(q)", "inertia matrix of (1): the Hessian of T in qdot", model.M),
        ("C(q, \\dot q)", "Coriolis/centripetal matrix by Christoffel symbols", model.C),
        ("C(q, \\dot q)\\,\\dot q", "", model.Cqdot),
        ("G", "gravity (flat terrain)", model.G),
        ("A(q)", "no side slip of the axle midpoint C_0, A(q) qdot = 0 (2)", model.A),
        ("B(q)", "input matrix from the virtual work of the wheel torques", model.B),
        ("S(q)", "qdot = S V, V = [v, omega] (7)", model.S),
        ("S_W(q)", "qdot = S_W [omega_R, omega_L] (5), S_W = S H^-1", model.S_W),
        ("S_W(q) \\begin{bmatrix}\\omega_R \\\\ \\omega_L\\end{bmatrix}", "", model.S_W * W_of),
        ("H", "[omega_R, omega_L] = H V (6), right wheel first", model.H),
        ("\\bar M", "S^T M S (10)", model.Mbar),
        ("\\dot{\\bar M}", "along qdot = S V", model.Mbardot),
        ("\\bar C", "S^T M Sdot + S^T C S (10)", model.Cbar),
        ("\\bar B", "S^T B (10)", model.Bbar),
        ("\\dot V", "Mbar^-1 (Bbar tau - Cbar V), the reduced dynamics (10)", model.Vdot),
    ]
    # factor_once: the claims about these rates (check_sign) factor the same expressions
    comp = {key: factor_once(rate) for key, rate in rates.items()}
    control_objs = [
        ("\\dot e", "error dynamics of C_c (a = 0), d kept symbolic (13)", ctrl.edot),
        ("\\dot e_a", "error dynamics of the point a ahead of C_c", ctrl.edot_at),
        ("V_c", "Kanayama's law; k_phi = 0 gives (14) with k_1 = k_y", ctrl.V_c),
        ("\\dot V_c", "exact rate of V_c along the loop (actual V), point a", ctrl.Vdot_c_at),
        ("W", "Lyapunov function (15) with k_y in place of k_1", ctrl.W),
        ("\\dot W|_{V = V_c}", "along the kinematic loop of point a (z = 0)", ctrl.Wdot_at),
        ("\\dot W|_{V = V_c,\\,a = 0}", "", ctrl.Wdot_at.subs(a0)),
        ("G_a", "d(edot)/dV: how z enters the error dynamics", ctrl.G_at),
        ("\\bar\\tau_{18}", "law (18): Mbar Vdot_c + Cbar V_c - K z", ctrl.tau_bar_at),
        ("\\bar\\tau_{c}", "composite law: (18) minus G^T grad W", ctrl.tau_bar_comp_at),
        ("V_z", "(20): z^T Mbar z / 2", ctrl.Vz),
    ]
    for (label, point), rate in comp.items():
        law = "(18)" if label == "eq18" else "the composite law"
        where = "C_c (a = 0)" if point == "com" else "the axle midpoint C_0 (a = d)"
        control_objs.append(
            (
                f"\\frac{{d}}{{dt}}(W + V_z)|_{{{LAW_TEX[label]},\\,{POINT_TEX[point]}}}",
                f"along the real loop V = V_c + z under {law}, tracking {where}",
                rate,
            )
        )
    return {"model": model_objs, "control": control_objs}


def _section(title: str, intro: str, items: Sequence[tuple[str, str, Any]]) -> list[str]:
    out = [f"## {title}\n", intro + "\n"]
    for lhs, what, obj in items:
        if what:
            out.append(f"{what}:\n")
        out.append(_eq(lhs, obj))
    return out


def _claim_block(claim: Claim) -> list[str]:
    out = [f"### `{claim.id}`: {claim.status}\n"]
    out.append(f"Paper: {claim.statement}\n")
    if claim.printed_expr is not None:
        out.append(
            "Printed, as read from `derive/claims/fareh.toml` (named objects such as Mbar, "
            "Cbar bound to the derived ones; an identity lhs = rhs is written lhs - rhs):\n"
        )
        out.append(_eq("P", claim.printed_expr))
    if claim.derived_expr is not None:
        out.append("Derived:\n")
        out.append(_eq("D", claim.derived_expr))
    out.append(f"Derived, as the report states it:\n\n```\n{claim.derived}\n```\n")
    if claim.condition:
        out.append(f"Condition: `{claim.condition}`\n")
    if claim.note:
        out.append(f"Note: {claim.note}\n")
    return out


def object_sections(model: Model, ctrl: Control, rates: dict | None = None) -> list[str]:
    """The document's two sections of derived objects in LaTeX (they do not depend on the
    claims; ``rates``: see :func:`derive.model.control.combined_rates`, computed when not given)."""
    objs = _objects(model, ctrl, combined_rates(ctrl, model) if rates is None else rates)
    return _section(
        "Model (Sections II-III, eqs. 1-10)", "Derived from the kinetic energy.", objs["model"]
    ) + _section(
        "Error dynamics and controllers (Section IV, eqs. 12-23)",
        "Derived with d kept symbolic; a is the tracked point's distance ahead of C_c.",
        objs["control"],
    )


def derivation_markdown(
    model: Model,
    ctrl: Control,
    claims: Sequence[Claim],
    rates: dict | None = None,
    title: str = "",
    sections: list[str] | None = None,
) -> str:
    """The derivation document written to generated/derivation.md (``sections``: those of
    :func:`object_sections`, computed here from ``rates`` when not given)."""
    if sections is None:
        sections = object_sections(model, ctrl, rates)
    counts = Counter(c.status for c in claims)
    lines = [
        f"<!-- {HEADER} -->\n",
        "# Derivation of the two-wheeled robot model and controllers\n",
        f"{title}: every object below is derived by `derive` from first principles and "
        "checked against the paper's printed forms (see `claims.json`). Notation: "
        "q = [x, y, phi] is the pose of the centre of mass C_c; the axle midpoint C_0 lies d "
        "ahead of it; V = [v, omega]; e = [x~, y~, phi~] is the tracking error (12) of the "
        "point a ahead of C_c; z = V - V_c; the reference is [x_r, y_r, phi_r] with "
        "velocities [v_r, omega_r] (the paper's v_d, omega_d).\n",
        "Claims: " + ", ".join(f"{n} {st}" for st, n in sorted(counts.items())) + ".\n",
    ]
    lines += sections
    lines.append("## Claims that do not hold as printed\n")
    lines.append(
        "Every claim whose status is not `holds`, in the order of the report: the paper's "
        "printed form beside the derived object, the status, condition and note.\n"
    )
    for claim in claims:
        if claim.status != "holds":
            lines += _claim_block(claim)
    lines.append("## All claims\n")
    lines.append("| claim | status | condition |\n|---|---|---|")
    lines += [
        f"| `{c.id}` | {c.status} | {('`' + c.condition + '`') if c.condition else ''} |"
        for c in claims
    ]
    return "\n".join(lines) + "\n"
