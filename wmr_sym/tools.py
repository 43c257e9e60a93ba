"""The tool layer: the only place wmr_sym reaches for the derive package (and SymPy).

``wmr-sym verify`` and the benchmark's path A need the symbolic derivation at run time.
Installed from the wheel, derive is the package ``wmr_sym._derive``; in a source checkout
that is not installed, it is the top-level ``derive``. ``import wmr_sym``, ``load`` and
``simulate`` never come here.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

_PACKAGES = ("wmr_sym._derive", "derive")


def derive_package() -> str:
    """The importable name of the derive package (ImportError when neither is there)."""
    for name in _PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError:
            continue
        return name
    raise ImportError("neither wmr_sym._derive (installed) nor derive (a checkout) is importable")


def derive_module(name: str) -> ModuleType:
    """A module of the derive package, e.g. ``derive_module("pipeline")``."""
    return importlib.import_module(f"{derive_package()}.{name}")


def derive_command() -> list[str]:
    """The command that regenerates the functions: ``python -m <derive package>``."""
    return [sys.executable, "-m", derive_package()]
