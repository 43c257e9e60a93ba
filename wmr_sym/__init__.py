"""wmr-sym runtime: the generated CasADi functions of the Fareh et al. robot, and a simulator.

``load(name)`` gives a generated ``casadi.Function`` (outputs are ``casadi.DM``);
``load_numpy(name)`` the same with numpy in and out; ``simulate(...)`` runs a closed loop
and returns a :class:`~wmr_sym.sim.SimResult` (``.plot()``, ``.to_dataframe()``, ...);
:mod:`wmr_sym.plots` draws the paper's figures. ``robot=`` selects a robot: :func:`robots`
lists the built-ins, :func:`parameters` gives a robot's p with defaults, :func:`signature`
a function's ordered inputs and outputs with names and units. ``import wmr_sym``,
:func:`load` and :func:`simulate` need casadi and numpy only; the symbolic derivation lives
in the separate ``derive`` package (shipped in the wheel as ``wmr_sym._derive``, which the
runtime never imports).
"""

from __future__ import annotations

from typing import Any

from wmr_sym._load import (
    GeneratedFileError,
    RobotError,
    load,
    load_numpy,
    manifest,
    names,
    parameters,
    robots,
    signature,
)

__all__ = [
    "GeneratedFileError",
    "RobotError",
    "DivergenceError",
    "ScenarioError",
    "load",
    "load_numpy",
    "manifest",
    "names",
    "parameters",
    "robots",
    "signature",
    "simulate",
    "PARAM_NAMES",
]
__version__ = "0.1.0"

#: Order of the paper robot's parameter vector p (Table I): its fixed interface, which
#: its manifest records too (a test checks the two agree; ``import wmr_sym`` reads no file).
PARAM_NAMES = ("m_c", "m_w", "L", "r", "d", "I_c", "I_m")


def __getattr__(name: str) -> Any:
    """The simulator and its error types, imported on first use (keeps ``import wmr_sym``
    light); ``wmr_sym.simulate`` is :func:`wmr_sym.sim.simulate` itself, so ``help()``
    shows its real signature and docstring."""
    if name == "simulate":
        from wmr_sym.sim import simulate

        return simulate
    if name == "DivergenceError":
        from wmr_sym.sim import DivergenceError

        return DivergenceError
    if name == "ScenarioError":
        from wmr_sym.scenario import ScenarioError

        return ScenarioError
    raise AttributeError(f"module 'wmr_sym' has no attribute {name!r}")
