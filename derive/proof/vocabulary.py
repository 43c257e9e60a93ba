"""The names a claims file may use: symbols, vectors, and what the checker may assume of them.

These names are fixed so that claims files carry over between versions. Each symbol has a
*kind* (a mutant may swap a symbol only for another of its kind) and the admissible
restrictions a verdict may rest on (:data:`MAY_VANISH`, :data:`MAY_BE_NONNEGATIVE`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import sympy as sp

from derive.algebra import symbols as s


@dataclass(frozen=True)
class Name:
    """One name of the vocabulary: a SymPy symbol or vector, its kind and meaning."""

    name: str
    value: sp.Basic | sp.Matrix
    kind: str
    meaning: str
    unit: str = ""


def _sym(sym: sp.Symbol, kind: str, meaning: str, unit: str = "") -> Name:
    return Name(sym.name, sym, kind, meaning, unit)


def _vec(name: str, value: sp.Matrix, kind: str, meaning: str) -> Name:
    return Name(name, value, kind, meaning)


#: Every symbol a claim may name, in the order `wmr-sym verify --symbols` lists them.
SYMBOLS: tuple[Name, ...] = (
    _sym(s.x, "position", "x of the centre of mass C_c", "m"),
    _sym(s.y, "position", "y of C_c", "m"),
    _sym(s.phi, "angle", "heading phi", "rad"),
    _sym(s.xdot, "pose_rate", "x'", "m/s"),
    _sym(s.ydot, "pose_rate", "y'", "m/s"),
    _sym(s.phidot, "pose_rate", "phi'", "rad/s"),
    _sym(s.xddot, "pose_accel", "x''", "m/s^2"),
    _sym(s.yddot, "pose_accel", "y''", "m/s^2"),
    _sym(s.phiddot, "pose_accel", "phi''", "rad/s^2"),
    _sym(s.v, "velocity", "forward speed v of the axle midpoint C_0", "m/s"),
    _sym(s.omega, "velocity", "angular velocity omega", "rad/s"),
    _sym(s.vdot, "accel", "v'", "m/s^2"),
    _sym(s.omegadot, "accel", "omega'", "rad/s^2"),
    _sym(s.omega_r_w, "wheel_rate", "right wheel rate omega_R (W = [omega_R, omega_L])", "rad/s"),
    _sym(s.omega_l_w, "wheel_rate", "left wheel rate omega_L", "rad/s"),
    _sym(s.tau_r, "torque", "right wheel torque", "N m"),
    _sym(s.tau_l, "torque", "left wheel torque", "N m"),
    _sym(s.x_r, "position", "reference x_r (the paper's x_d)", "m"),
    _sym(s.y_r, "position", "reference y_r", "m"),
    _sym(s.phi_r, "angle", "reference heading phi_r", "rad"),
    _sym(s.xdot_r, "pose_rate", "x_r'", "m/s"),
    _sym(s.ydot_r, "pose_rate", "y_r'", "m/s"),
    _sym(s.v_r, "ref_velocity", "reference speed v_r (the paper's v_d)", "m/s"),
    _sym(s.omega_r, "ref_velocity", "reference angular velocity omega_r (omega_d)", "rad/s"),
    _sym(s.vdot_r, "ref_accel", "v_r'", "m/s^2"),
    _sym(s.omegadot_r, "ref_accel", "omega_r'", "rad/s^2"),
    _sym(s.ex, "error", "tracking error x~ (eq. 12, robot frame)", "m"),
    _sym(s.ey, "error", "tracking error y~", "m"),
    _sym(s.ephi, "angle", "heading error phi~", "rad"),
    _sym(s.exdot, "error_rate", "x~'", "m/s"),
    _sym(s.eydot, "error_rate", "y~'", "m/s"),
    _sym(s.ephidot, "error_rate", "phi~'", "rad/s"),
    _sym(s.k_x, "gain", "kinematic gain k_x", "1/s"),
    _sym(s.k_y, "gain", "kinematic gain k_y", "1/m^2"),
    _sym(s.k_phi, "gain", "kinematic gain k_phi", "1/m"),
    _sym(s.k_1, "gain", "the gain k_1 of (14)", "1/m^2"),
    _sym(s.K_1, "dyn_gain", "dynamic gain K = diag(K_1, K_2)", "N s"),
    _sym(s.K_2, "dyn_gain", "dynamic gain K_2", "N m s"),
    _sym(s.z_v, "vel_error", "velocity error z_v = v - v_d (eq. 17)", "m/s"),
    _sym(s.z_omega, "vel_error", "z_omega = omega - omega_d", "rad/s"),
    _sym(s.zdot_v, "vel_error_rate", "z_v'", "m/s^2"),
    _sym(s.zdot_omega, "vel_error_rate", "z_omega'", "rad/s^2"),
    _sym(s.m_c, "mass", "platform mass m_c", "kg"),
    _sym(s.m_w, "mass", "wheel (and rotor) mass m_w", "kg"),
    _sym(s.L, "length", "half track L", "m"),
    _sym(s.r, "length", "wheel radius r", "m"),
    _sym(s.d, "length", "distance d from C_c to the axle midpoint C_0", "m"),
    _sym(s.I_c, "inertia", "platform inertia I_c about C_c", "kg m^2"),
    _sym(s.I_m, "inertia", "wheel inertia I_m about a diameter", "kg m^2"),
    _sym(s.theta, "angle", "theta: a glyph the paper prints, not a model coordinate", "rad"),
    _sym(s.thetadot, "pose_rate", "theta': printed, not a model coordinate", "rad/s"),
    _sym(sp.Symbol("X_1", real=True), "free", "entry of an arbitrary vector X (P2)"),
    _sym(sp.Symbol("X_2", real=True), "free", "entry of an arbitrary vector X (P2)"),
)
_X = sp.Matrix([sp.Symbol("X_1", real=True), sp.Symbol("X_2", real=True)])

#: Vectors (columns) and the gain matrix, by name.
VECTORS: tuple[Name, ...] = (
    _vec("q", s.q, "vec3", "pose [x, y, phi]"),
    _vec("qdot", s.qdot, "vec3", "[x', y', phi']"),
    _vec("qddot", s.qddot, "vec3", "[x'', y'', phi'']"),
    _vec("q_r", s.q_r, "vec3", "reference pose [x_r, y_r, phi_r]"),
    _vec("e", s.e, "vec3", "tracking error [e_x, e_y, e_phi] (eq. 12)"),
    _vec("V", s.V, "vec2", "[v, omega]"),
    _vec("Vdot", s.Vdot, "vec2", "[v', omega']"),
    _vec("V_r", s.V_r, "vec2", "[v_r, omega_r]"),
    _vec("tau", s.tau, "vec2", "[tau_r, tau_l]"),
    _vec("z", s.z, "vec2", "[z_v, z_omega] = V - V_d (eq. 17)"),
    _vec("zdot", s.zdot, "vec2", "[z_v', z_omega']"),
    _vec("X", _X, "vec2", "an arbitrary vector [X_1, X_2] (P2)"),
    _vec("K", sp.diag(*s.K), "gainmat", "diag(K_1, K_2) of (18)"),
)

VOCABULARY: dict[str, Name] = {n.name: n for n in (*SYMBOLS, *VECTORS)}
BY_SYMBOL: dict[sp.Symbol, Name] = {n.value: n for n in SYMBOLS}

#: Symbols a verdict may set to zero: d = 0 puts C_0 at C_c (the paper's appendix assumes it),
#: k_phi = 0 is Kanayama's law without its heading term. Setting a mass, an inertia, L or r
#: to zero is degenerate and is never a rescue.
MAY_VANISH: tuple[sp.Symbol, ...] = (s.d, s.k_phi)
#: Symbols a sign verdict may restrict to be non-negative: v_r >= 0 (a reference driven forward).
MAY_BE_NONNEGATIVE: tuple[sp.Symbol, ...] = (s.v_r,)
#: What a verdict may never depend on: the state.
STATE_KINDS = frozenset(
    {
        "position",
        "angle",
        "pose_rate",
        "pose_accel",
        "velocity",
        "accel",
        "wheel_rate",
        "torque",
        "error",
        "error_rate",
        "vel_error",
        "vel_error_rate",
        "free",
    }
)


class DeclaredState(sp.Symbol):
    """A state a claims file names in its ``[system]`` table (a car's path-frame error e,
    theta_e): a state wherever the checker asks (:func:`is_state`), with no entry in the
    fixed vocabulary. Its class, not a registry, says so, so two files never share one."""


def declared(
    states: Sequence[str], parameters: Sequence[str], gains: Sequence[str] = ()
) -> dict[str, sp.Symbol]:
    """The symbols of a ``[system]``'s names: its states :class:`DeclaredState`, its
    parameters real symbols of either sign (a path's curvature), its gains positive."""
    out: dict[str, sp.Symbol] = {n: DeclaredState(n, real=True) for n in states}
    out.update({n: sp.Symbol(n, real=True) for n in parameters})
    out.update({n: sp.Symbol(n, positive=True) for n in gains})
    return out


def is_state(sym: sp.Symbol) -> bool:
    """Is ``sym`` a state (pose, velocity, error, ...) rather than a parameter or gain?

    Only the vocabulary's state kinds and a file's declared states are states: a symbol
    outside them (the slack s >= 0 of an assumption, :mod:`derive.proof.assumptions`) is a
    parameter of the claim, never a state."""
    if isinstance(sym, DeclaredState):
        return True
    entry = BY_SYMBOL.get(sym)
    return entry is not None and entry.kind in STATE_KINDS


def same_kind(name: str) -> list[str]:
    """Other names of the kind of ``name`` (the symbol swaps of a mutant), in vocabulary order."""
    kind = VOCABULARY[name].kind
    if kind == "free":
        return []
    return [n for n, e in VOCABULARY.items() if e.kind == kind and n != name]
