"""The loop at e = 0, before any stability question: is e = 0 an equilibrium (f(0), with the
tracked point's offset at 0), where is the equilibrium near it at numbers, and has the loop
a real linearization there at all (a law undefined, not real or not differentiable at
e = 0 fails its stability claims with that reason, never with a numeric exception)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.numeric import lambdified
from derive.algebra.trigpoly import factor_once, simplify_once
from derive.proof import precise
from derive.proof.compare import fmt
from derive.proof.stability import at_point, jacobian_at


def origin_offset(f: sp.Matrix, state: sp.Matrix) -> list[sp.Expr]:
    """Entries of f(0) that do not vanish even with the offsets (d) at 0: then e = 0 is no
    equilibrium of the loop for any tracked point, and the law is wrong (empty: it is one)."""
    f0 = at_point(f, {**{x: 0 for x in state}, s.d: 0})
    return [factor_once(r) for r in f0 if simplify_once(r) != 0]


def numeric_equilibrium(
    f: sp.Matrix, state: sp.Matrix, at: Mapping[sp.Symbol, float]
) -> np.ndarray | None:
    """A root of f near e = 0 at numeric parameter values, or None when none is found to a
    residual below 1e-9: Newton's method from 0 at the working precision
    (:func:`derive.proof.precise.root`), else scipy's hybrid method from 0. SciPy is imported
    only for that fallback: ``scipy.optimize`` costs 0.2-0.3 s of CPU to import, and Newton
    finds each equilibrium the paper's claims ask for (the same roots as the hybrid method,
    to their last written digit)."""
    fs = f.subs(at)
    fn = lambdified([list(state)], list(fs))

    def residual(x: np.ndarray) -> float:
        with np.errstate(all="ignore"):
            return float(np.abs(np.asarray(fn(x), float)).max())

    try:  # a pole or a complex value on the way: the hybrid method's turn
        newton = precise.root(fs, list(state), [0.0] * len(state))
        x = None if newton is None else np.array([float(v) for v in newton])
    except (ArithmeticError, ValueError, TypeError):
        x = None
    if x is not None and np.all(np.isfinite(x)) and residual(x) < 1e-9:
        return x
    from scipy.optimize import root

    with np.errstate(all="ignore"):
        sol = root(lambda x: np.asarray(fn(x), float), np.zeros(len(state)), method="hybr")
    res = residual(sol.x)
    return sol.x if np.isfinite(res) and res < 1e-9 else None


def singular_at_origin(f: sp.Matrix, state: sp.Matrix) -> str | None:
    """Why the loop has no real linearization at e = 0, as a note, or None: f(0) has no value
    (sin(phi)/e_phi with phi not a state: a singularity no smoothing removes), an entry of
    f(0) or of J(0) is not real (a law with sqrt(-1 + e_x^2)), or an entry of J(0) is
    infinite or undefined (a pole, such as e_y cos(e_phi)/e_phi). Each value is the checker's
    own exact one at e = 0 (:func:`at_point`, :func:`jacobian_at`)."""
    zero = dict.fromkeys(state, 0)
    try:
        f0 = at_point(f, {**zero, s.d: 0})
    except ValueError as exc:
        return f"the loop has no value at e = 0 ({exc}): e = 0 is no equilibrium"
    for x, value in zip(state, f0, strict=True):
        if sp.sympify(value).has(sp.I):
            return f"the loop is not real at e = 0: {x}' = {fmt(value)} there"
    try:
        J = jacobian_at(f, state, zero)
    except ValueError as exc:
        return (
            f"the loop is not differentiable at e = 0: a Jacobian entry has no value there ({exc})"
        )
    for (i, j), value in np.ndenumerate(np.array(J.tolist(), dtype=object)):
        value = sp.sympify(value)
        entry = f"d({state[i]}')/d{state[j]} = {fmt(value)}"
        if value.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
            return f"the loop is not differentiable at e = 0: its Jacobian there has {entry}"
        if value.has(sp.I):
            return f"the loop is not real near e = 0: its Jacobian there has {entry}"
    return undefined_near_origin(f, state)


#: How far along each state axis :func:`undefined_near_origin` looks: x = t, t -> 0.
NEAR = (sp.Rational(1, 10), sp.Rational(1, 100), sp.Rational(1, 1000))


def undefined_near_origin(f: sp.Matrix, state: sp.Matrix) -> str | None:
    """Why the loop is defined in no neighbourhood of e = 0, as a note, or None: along a state
    axis (that state t, the others 0) an entry of f has no finite value at every t of
    :data:`NEAR` (a pole on a line through 0 that f(0) and J(0) do not show: sin(e_lat)/theta_e
    on theta_e = 0). Each value is exact (:func:`at_point`: a removable 0/0, sin(theta_e)/
    theta_e, takes its limit and is no pole)."""
    zero = dict.fromkeys(state, 0)
    for x in state:
        bad = []
        for t in NEAR:
            try:
                values = at_point(f, {**zero, x: t, s.d: 0})
            except ValueError:
                values = [sp.nan]
            hit = [(y, v) for y, v in zip(state, values, strict=False) if _infinite(v)]
            if not hit:
                break
            bad.append(hit[0])
        else:
            y, v = bad[-1]
            return (
                f"the loop has no value near e = 0: {y}' = {fmt(v)} at {x} = {NEAR[-1]} (and at "
                f"{', '.join(str(t) for t in NEAR[:-1])}; the other states 0), so no "
                "neighbourhood of e = 0 is in its domain"
            )
    return None


def _infinite(value: sp.Expr) -> bool:
    value = sp.sympify(value)
    return value.has(sp.zoo, sp.oo, -sp.oo, sp.nan)
