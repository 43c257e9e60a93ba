"""The model: planar rigid bodies, robot files, the derived dynamics (eqs. 1-10), the
control laws (Section IV) and the URDF importer.

Imports :mod:`derive.algebra` only. :mod:`derive.model.urdf` is NumPy only (no SymPy), so
``wmr-sym robot import`` stays light.
"""
