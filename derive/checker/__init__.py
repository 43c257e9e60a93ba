"""The checker: the objects a claim may name, each claim kind judged against the derived
model (:mod:`derive.checker.checker`), the stability and robot claims, and mutation testing
of the checker itself.

Imports the proof engine, the model and the layers below; independent of
:mod:`derive.export`.
"""
