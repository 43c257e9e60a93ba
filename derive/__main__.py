"""Regenerate ``generated/``: ``python -m derive [--check] [--robot FILE] [--out DIR] [--report]``.

Installed from the wheel, the package is ``wmr_sym._derive``: ``python -m wmr_sym._derive``.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":
    # numpy's and scipy's OpenBLAS would start a spinning thread per core at import (0.05-0.1
    # s of CPU each, for no work: derive's numerics are small); as in ``wmr-sym`` (its CLI)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # SymPy's expression cache: 1000 entries by default, which the derivation overflows; as
    # in ``wmr-sym`` (its CLI), before SymPy is imported
    os.environ.setdefault("SYMPY_CACHE_SIZE", "100000")
    # Output was verified byte-identical under different hash seeds; fixing the seed guards
    # against set-order dependence creeping in with a future SymPy.
    if os.environ.get("PYTHONHASHSEED") != "0":
        os.environ["PYTHONHASHSEED"] = "0"
        os.execv(sys.executable, [sys.executable, "-m", __package__, *sys.argv[1:]])
    # the collector off for the whole command, which ends by os._exit below: re-enabled
    # after the derivation (derive.process.collector), its first collection walked every
    # node made meanwhile, 0.17 s of CPU for a process about to end (as in ``wmr-sym``)
    import gc

    gc.disable()
    from derive.pipeline.main import main

    code = main()
    # end at once, output flushed: the interpreter's teardown of the derivation's millions
    # of SymPy nodes is 13 % of the CPU of ``derive --check`` (as in ``wmr-sym``'s entry)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:
        code = code or 120
    os._exit(code)
