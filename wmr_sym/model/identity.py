"""The package's version and the paper robot's parameter order: constants that
``import wmr_sym`` gives without importing CasADi or numpy (:mod:`wmr_sym.model.loader`
re-exports them)."""

from __future__ import annotations

#: Order of the paper robot's parameter vector p (Table I): its fixed interface, which
#: its manifest records too (a test checks the two agree; ``import wmr_sym`` reads no file).
PARAM_NAMES = ("m_c", "m_w", "L", "r", "d", "I_c", "I_m")
#: the package version (``wmr_sym.__version__``), recorded in the tables the sweeps write
VERSION = "0.1.0"
