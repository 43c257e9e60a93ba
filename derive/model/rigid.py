"""Rigid bodies fixed to one another, combined into one (plain Python: no SymPy, no numpy).

The planar model (Section II, eq. 1) sees a body fixed to the platform only through its mass
m, its centre (x ahead of C_c, y to the left) and its inertia I about the vertical through
that centre. Bodies fixed to the platform move as one rigid body, so their kinetic energy
sum_i (m_i |v_Cc + omega e_z x r_i|^2 + I_i omega^2) / 2 is exactly that of one body with

    m = sum m_i,   r = sum m_i r_i / m   (the first moment over the mass),
    I = sum (I_i + m_i |r_i - r|^2)      (the parallel-axis theorem),

since sum m_i |r_i|^2 + sum I_i = m |r|^2 + I. Combining them before anything symbolic makes
a robot with 30 payloads derive as fast as one with one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class PlanarBody:
    """A rigid body as the planar model sees it: mass (kg), centre (m), yaw inertia (kg m^2)."""

    mass: float
    ahead: float
    left: float
    inertia: float  # about the vertical through its own centre

    def inertia_about(self, x: float, y: float) -> float:
        """Its yaw inertia about the vertical through (x, y) (parallel-axis theorem)."""
        return self.inertia + self.mass * ((self.ahead - x) ** 2 + (self.left - y) ** 2)


def combine(bodies: Iterable[PlanarBody]) -> PlanarBody:
    """The one rigid body that a set of bodies fixed to one another are (see the module)."""
    items = list(bodies)
    if not items:
        raise ValueError("combine: no bodies")
    m = sum(b.mass for b in items)
    if not m > 0:
        raise ValueError(f"combine: total mass {m} must be > 0")
    x = sum(b.mass * b.ahead for b in items) / m
    y = sum(b.mass * b.left for b in items) / m
    inertia = sum(b.inertia_about(x, y) for b in items)
    return PlanarBody(m, x, y, inertia)
