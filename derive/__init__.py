"""derive: the symbolic side (SymPy). Imports nothing of the runtime (wmr_sym).

In a checkout this is the top-level package ``derive`` (``python -m derive``). The wheel
ships it inside the wmr_sym namespace as ``wmr_sym._derive`` (``python -m wmr_sym._derive``)
and installs no top-level ``derive``; imported under that name, the package registers
itself as ``derive`` in ``sys.modules`` for the running process, so its modules' absolute
``from derive...`` imports resolve to this one copy.
"""

import sys

if __name__ != "derive":  # shipped as wmr_sym._derive
    sys.modules.setdefault("derive", sys.modules[__name__])

#: The command that runs this package (for messages): in a checkout or installed.
COMMAND = "python -m derive" if __name__ == "derive" else f"python -m {__name__}"

#: Seeds every numeric second opinion of the claims report (one definition: derive.pipeline.main,
#: derive.pipeline.verify and the CLI read it here).
SEED = 20240513

#: Verdicts from best to worst (an ``all_of`` claim takes the worst of what it cites); the
#: checker, the report and ``verify --fail-on`` read them here.
STATUSES = ("holds", "corrected", "conditional", "undecided", "fails")
