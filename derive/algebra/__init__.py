"""The bottom of derive: the symbols of the paper (Table I), trigonometric-polynomial
algebra (cheap zero proofs, expansion, linear trig forms) and SymPy -> NumPy compilation.

Imports nothing of derive (only SymPy and NumPy): every other layer stands on it.
"""
