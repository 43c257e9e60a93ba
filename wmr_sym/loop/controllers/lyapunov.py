"""The Lyapunov-based laws of the paper, each a generated function of derive:

* ``printed``: (14) as printed (k_phi = 0, so k_1 = k_y) with the dynamic law (18),
  ``dynamic_control_at``;
* ``kanayama``: (14) plus k_phi sin(phi~) (Kanayama's law), with (18);
* ``composite``: the backstepping law whose W + 1/2 z' Mbar z decreases,
  ``composite_control_at``.
"""

from __future__ import annotations

from wmr_sym.loop.controllers.base import Controller

CONTROLLERS = {
    "printed": Controller("printed", "dynamic_control_at", k_phi=False),
    "kanayama": Controller("kanayama", "dynamic_control_at"),
    "composite": Controller("composite", "composite_control_at"),
}
