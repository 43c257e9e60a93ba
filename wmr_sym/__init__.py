"""wmr-sym runtime: the generated CasADi functions of the Fareh et al. robot, and a simulator.

``load(name)`` gives a generated ``casadi.Function`` (outputs are ``casadi.DM``);
``load_numpy(name)`` the same with numpy in and out; both check a numeric call's inputs
(names, shapes) and its physical parameters ``p`` by the simulator's rules (a negative
mass or ``r = 0``: :class:`ParameterError`); ``simulate(...)`` runs a closed loop
and returns a :class:`~wmr_sym.run.results.SimResult` (``.plot()``, ``.to_dataframe()``, ...;
on a car-like wheel-list robot a :class:`~wmr_sym.run.car.CarResult`),
``sweep(...)`` and ``study(...)`` run sweeps and studies (every CLI option is a keyword);
:mod:`wmr_sym.run.plots` draws the paper's figures. ``robot=`` selects a robot: :func:`robots`
lists the built-ins, :func:`parameters` gives a robot's p with defaults, :func:`signature`
a function's ordered inputs and outputs with names and units. ``import wmr_sym``,
:func:`load` and :func:`simulate` need casadi and numpy only; the symbolic derivation lives
in the separate ``derive`` package (shipped in the wheel as ``wmr_sym._derive``, which the
runtime never imports).

This module is the public facade over the layers (README, "Layout"): ``model`` (the
generated functions), ``loop`` (scenarios, references, closed loop, controllers),
``integrate``, ``run`` (simulate, SimResult, batch, sweeps), ``studies`` and ``app`` (the
CLI). No module of a layer imports it.
"""

from __future__ import annotations

from typing import Any

from wmr_sym.model.checks import InputError, OutputError
from wmr_sym.model.errors import Error
from wmr_sym.model.identity import PARAM_NAMES, VERSION

__version__ = VERSION

#: what :func:`__getattr__` imports on first use: module -> its names here
_LAZY_BY_MODULE = {
    "wmr_sym.model.loader": (
        "GeneratedFileError",
        "ParameterError",
        "RobotError",
        "load",
        "load_numpy",
        "manifest",
        "names",
        "parameters",
        "robots",
        "signature",
    ),
    "wmr_sym.app.api": ("simulate", "sweep", "study", "closed_loop_function"),
    "wmr_sym.app.dompc": ("to_dompc",),
    "wmr_sym.run.results": ("SimResult",),
    "wmr_sym.run.car": ("CarResult",),  # simulate's result on a car-like (1,1) robot
    "wmr_sym.loop.errors": ("DivergenceError", "ScenarioError"),
    "wmr_sym.run.sweep": ("SweepSpecError",),
}
_LAZY = {name: module for module, names in _LAZY_BY_MODULE.items() for name in names}
__all__ = ["Error", "InputError", "OutputError", "PARAM_NAMES", *_LAZY]


def __getattr__(name: str) -> Any:
    """The loader's functions, the simulator, its result and its error types, imported on
    first use (``import wmr_sym`` imports neither CasADi nor numpy); ``wmr_sym.simulate``,
    ``sweep`` and ``study`` are the functions of :mod:`wmr_sym.app.api` themselves (a
    keyword per CLI option: ``robot=``, ``plant=``, ...), so ``help()`` shows their real
    signatures and docstrings."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'wmr_sym' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)
