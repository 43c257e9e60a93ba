"""Process tools of derive: forked workers (``fork_context``) and CPU-time limits.

Imports nothing of derive (standard library only); sits beside :mod:`derive.algebra` at the
bottom, so the checker and the pipeline share one way to fork and to time out.
"""
