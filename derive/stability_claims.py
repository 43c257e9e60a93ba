"""Stability claims (kind ``stability``): what a closed loop's equilibrium and linearization say.

PRELIMINARY: replaced by the true-equilibrium analysis.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp

from derive import symbols as s
from derive.claimfile import ClaimEntry
from derive.compare import Claim, fmt
from derive.objects import Loop
from derive.stability import CONSTANT_REFERENCE, linearize, origin_residual


def stability_claim(
    entry: ClaimEntry, loop: Loop, values: Mapping[str, float], done: Mapping[str, Claim], seed: int
) -> Claim:
    if loop.dynamic is None:
        f = loop.edot.subs(CONSTANT_REFERENCE)
        state = s.e
    else:
        f = sp.Matrix([*loop.edot, *loop.zdot_loop]).subs(CONSTANT_REFERENCE)
        state = sp.Matrix([*s.e, *s.z])
    origin = origin_residual(f, state)
    if loop.dynamic is None:
        lin = linearize(f.subs(s.d, 0), state, seed, entry.id)
        oc = lin.open_conditions
    else:
        oc = []
    cond = " and ".join(
        [f"{fmt(sp.factor(r))} = 0" for r in origin if r != 0] + [f"{fmt(c)} > 0" for c in oc]
    )
    return Claim(entry.id, entry.text, f"closed loop = {fmt(f)}", "conditional", condition=cond)
