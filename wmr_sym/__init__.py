"""wmr-sym runtime: the generated CasADi functions of the Fareh et al. robot, and a simulator.

``load(name)`` gives a generated ``casadi.Function`` (outputs are ``casadi.DM``);
``load_numpy(name)`` the same with numpy in and out; ``simulate(...)`` runs a closed loop
and returns a :class:`~wmr_sym.sim.SimResult` (``.plot()``, ``.to_dataframe()``, ...);
:mod:`wmr_sym.plots` draws the paper's figures. ``import wmr_sym``, :func:`load` and
:func:`simulate` need casadi and numpy only; the symbolic derivation lives in the separate
``derive`` package.
"""

from __future__ import annotations

from typing import Any

from wmr_sym._load import GeneratedFileError, load, load_numpy, manifest, names

__all__ = [
    "GeneratedFileError",
    "DivergenceError",
    "ScenarioError",
    "load",
    "load_numpy",
    "manifest",
    "names",
    "simulate",
    "PARAM_NAMES",
]
__version__ = "0.1.0"

#: Order of the parameter vector p (Table I).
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
