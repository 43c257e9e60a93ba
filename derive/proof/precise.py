"""Numbers that derive writes, the same on every machine (issue 28).

A double from LAPACK (an eigenvalue, a root found by MINPACK) depends in its last digits
on the BLAS/LAPACK kernel the CPU selects, and numpy's own sin/cos on the SIMD level the
CPU has. Every number that ``generated/`` holds is therefore computed here instead, with
mpmath (pure Python arbitrary precision: the same digits on every CPU, kernel and core
count) at :data:`WORKING_DIGITS` digits, from inputs that are exact or are themselves
such numbers, and written with :data:`DATA_DIGITS` significant digits, far fewer than the
working precision guarantees. A float from the machine's arithmetic only ever serves as a
starting guess (rounded first to :data:`GUESS_DECIMALS` decimal places, so the start is
the same too) or as a decision with a wide margin, never as a written value.
"""

from __future__ import annotations

from collections.abc import Sequence

import mpmath as mp
import sympy as sp

from derive.algebra.numeric import mpmath_printer
from derive.algebra.symbols import jacobian

#: decimal digits of the computations below
WORKING_DIGITS = 30
#: significant digits written for each number of a claim's ``data`` (claims.json says so)
DATA_DIGITS = 15
#: decimal places a floating-point starting guess keeps before it is polished (a root
#: found to a residual of 1e-9: its noise, some 1e-15, is far below them)
GUESS_DECIMALS = 10


def rounded(x: float | mp.mpf, digits: int = DATA_DIGITS) -> float:
    """``x`` to ``digits`` significant digits, as the double nearest that decimal."""
    if isinstance(x, mp.mpf):
        with mp.workdps(WORKING_DIGITS):
            text = mp.nstr(x, digits, min_fixed=-mp.inf, max_fixed=mp.inf)
        return float(text)
    return float(f"{float(x):.{digits}g}")


def _mp_matrix(M: sp.Matrix) -> mp.matrix:
    with mp.workdps(WORKING_DIGITS):
        return mp.matrix(
            [
                [mp.mpmathify(sp.N(M[i, j], WORKING_DIGITS)) for j in range(M.cols)]
                for i in range(M.rows)
            ]
        )


def eigenvalues(M: sp.Matrix) -> list[mp.mpc]:
    """The eigenvalues of a numeric SymPy matrix, to :data:`WORKING_DIGITS` digits, sorted by
    real part then imaginary part (largest first)."""
    with mp.workdps(WORKING_DIGITS):
        ev = mp.eig(_mp_matrix(M), left=False, right=False)
        return sorted((mp.mpc(z) for z in ev), key=lambda z: (-z.real, -z.imag))


def slowest(ev: Sequence[mp.mpc]) -> mp.mpc:
    """The eigenvalue of largest real part (with nonnegative imaginary part of a pair)."""
    top = max(z.real for z in ev)
    return max((z for z in ev if z.real == top), key=lambda z: z.imag)


def kernel(M: sp.Matrix, rel_tol: float = 1e-9) -> list[list[float]]:
    """An orthonormal basis of the numerical kernel of a numeric square matrix (singular
    values below ``rel_tol`` times the largest, at least 1), each vector's largest entry
    made positive, as doubles."""
    with mp.workdps(WORKING_DIGITS):
        _u, sv, v = mp.svd_r(_mp_matrix(M))
        big = max([mp.mpf(1)] + [abs(x) for x in sv])
        out = []
        for i in range(len(sv)):
            if sv[i] < rel_tol * big:
                row = [v[i, j] for j in range(v.cols)]
                lead = max(row, key=abs)
                sign = 1 if lead > 0 else -1
                out.append([float(sign * x) for x in row])
        return out


#: (system, state) -> its residual and Jacobian as mpmath functions, for this process: the
#: equilibrium near e = 0 is searched from 0, then polished from the root found
_NEWTON: dict[tuple, tuple] = {}


def _newton_functions(f: sp.ImmutableMatrix, xs: tuple) -> tuple:
    """f and its Jacobian in ``xs``, compiled for mpmath once per process (keyed by both)."""
    key = (f, xs)
    if key not in _NEWTON:
        J = jacobian(sp.Matrix(f), list(xs))
        # no docstring: lambdify would print str() of the whole system into it, for nobody
        # (the printer lambdify makes for mpmath, remembering the terms f and J share)
        printer = mpmath_printer()
        fn = sp.lambdify([list(xs)], list(f), modules="mpmath", docstring_limit=0, printer=printer)
        jn = sp.lambdify(
            [list(xs)], J.tolist(), modules="mpmath", docstring_limit=0, printer=printer
        )
        _NEWTON[key] = (fn, jn)
    return _NEWTON[key]


def root(
    f: sp.Matrix, state: Sequence[sp.Symbol], guess: Sequence[float], tol_digits: int = 25
) -> list[mp.mpf] | None:
    """A root of the numeric system f(state) = 0 polished by Newton's method at
    :data:`WORKING_DIGITS` digits from ``guess`` (rounded to :data:`GUESS_DECIMALS` decimal
    places), or None if Newton does not converge to a residual below 10**-tol_digits. Where
    the Jacobian
    is singular (a root that is not isolated, e.g. on a curve of equilibria) Newton cannot
    go on: the iterate reached is returned when its residual is below 1e-8 (then only its
    first :data:`GUESS_DECIMALS` decimal places are sure, the same on every machine), else
    None."""
    xs = list(state)
    fn, jn = _newton_functions(sp.ImmutableMatrix(f), tuple(xs))
    with mp.workdps(WORKING_DIGITS):
        x = mp.matrix([mp.mpf(f"{float(g):.{GUESS_DECIMALS}f}") for g in guess])
        for _ in range(60):
            fx = mp.matrix(fn(list(x)))
            if mp.norm(fx, mp.inf) < mp.mpf(10) ** -tol_digits:
                return [x[i] for i in range(len(xs))]
            try:
                step = mp.lu_solve(mp.matrix(jn(list(x))), fx)
            except (ZeroDivisionError, TypeError, ValueError):  # singular: mpmath's LU fails
                ok = mp.norm(fx, mp.inf) < mp.mpf("1e-8")
                return [x[i] for i in range(len(xs))] if ok else None
            x = x - step
        return None
