"""The benchmark's independent baseline: the textbook derivation a user would write without
this toolkit (:mod:`derive.baseline.textbook`, ``wmr-sym bench --symbolic``).

It is no layer of derive and imports nothing of it (SymPy only; an import-linter contract
keeps it so): a ratio to it measures the toolkit only if it shares none of the toolkit's
code.
"""
