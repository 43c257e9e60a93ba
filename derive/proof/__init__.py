"""The proof engine: the claim reader and vocabulary, claims files, the comparisons of a
printed form with a derived one, definiteness, assumptions, stability (Lyapunov, Hurwitz,
Routh), the centre manifold and the high-precision root finder.

Imports :mod:`derive.algebra` only; it knows no robot or model (the
checker hands it the derived objects).
"""
