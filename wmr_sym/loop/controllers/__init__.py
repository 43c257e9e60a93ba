"""The controllers, by name (``sim.variant``): the registry ``simulate`` looks them up in.

A controller is a module of this folder holding ``CONTROLLERS``, a dict name ->
:class:`~wmr_sym.loop.controllers.base.Controller`. Its line in :data:`REGISTRY` (module
path, one line for the format reference, whether the batch can run it) is its
registration: the module is imported on first use, so nothing imports a controller by
name (and the NMPC's module loads only when it runs).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from wmr_sym.loop.controllers.base import Controller, SampledRun
from wmr_sym.loop.errors import ScenarioError

__all__ = [
    "LAWS",
    "NAMES",
    "REGISTRY",
    "Controller",
    "Entry",
    "SampledRun",
    "controller",
    "digital_runner",
]


@dataclass(frozen=True)
class Entry:
    """A registered controller: its module, one line for docs/scenario-format.md, and
    whether it is a closed-form law (the batch and sweeps run only those)."""

    module: str
    doc: str
    law: bool = True


REGISTRY: dict[str, Entry] = {
    "printed": Entry("wmr_sym.loop.controllers.lyapunov", "(14) with k_1 = k_y and (18)"),
    "kanayama": Entry("wmr_sym.loop.controllers.lyapunov", "(14) plus k_phi sin(phi~), with (18)"),
    "composite": Entry("wmr_sym.loop.controllers.lyapunov", "the backstepping law"),
    "nmpc": Entry(
        "wmr_sym.loop.controllers.nmpc",
        "nonlinear MPC on the same model (settings in [nmpc])",
        law=False,
    ),
}
#: every controller's name, in the registry's order (the choices of ``sim.variant``)
NAMES = tuple(REGISTRY)
#: the closed-form laws (the batch and sweeps run these only)
LAWS = tuple(name for name, entry in REGISTRY.items() if entry.law)


def controller(name: str) -> Controller:
    """The registered controller ``name`` (its module imported on first use)."""
    entry = REGISTRY.get(name)
    if entry is None:
        raise ScenarioError(f"sim.variant = {name!r}: unknown variant")
    return importlib.import_module(entry.module).CONTROLLERS[name]


def digital_runner():
    """The runner of a law as a digital controller (``sim.sampling`` > 0):
    :func:`wmr_sym.loop.controllers.sampled.run_digital`, imported on first use."""
    return importlib.import_module("wmr_sym.loop.controllers.sampled").run_digital
