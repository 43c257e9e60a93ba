"""Interval evaluation of a CasADi SX function, for proofs by branch and bound (issue 29).

:func:`interval_eval` walks a :class:`casadi.Function`'s algorithm (``n_instructions``,
``instruction_id``, ``instruction_input``, ``instruction_output``, ``instruction_constant``)
and evaluates every operation on intervals, so no sympy is needed at runtime. Two
arithmetics share the walk:

* :class:`NumpyIntervals` (the prover): many boxes at once, each bound a numpy array;
  every result is rounded outward by :data:`ULPS` units in the last place (sin and cos,
  whose libm results are within a few ulps, and every +, -, *, / whose IEEE result is
  within half an ulp), so the enclosure holds in exact arithmetic;
* :class:`MpmathIntervals` (the independent check): one box at a time in ``mpmath.iv``
  (directed rounding at :data:`MP_PREC` bits), a second interval library.

Saturation (fmin, fmax, fabs, sign, if_else) has exact interval extensions here: the
saturated loops are evaluated as they are simulated. ``atan``, ``atan2`` (exact where the
second argument is surely positive; else all of [-pi, pi], marked as a kink) and logical
``not`` cover the car law's steering demand and its wrapped heading error.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

#: outward rounding of every numpy result, in units in the last place
ULPS = 4
#: mpmath's working precision for the independent check (bits)
MP_PREC = 80


class UnsupportedOp(ValueError):
    """An operation of the function with no interval extension here."""


def _program(f: ca.Function) -> list[tuple[int, list[int], list[int], float]]:
    return [
        (
            int(f.instruction_id(k)),
            list(f.instruction_input(k)),
            list(f.instruction_output(k)),
            float(f.instruction_constant(k)) if f.instruction_id(k) == ca.OP_CONST else 0.0,
        )
        for k in range(f.n_instructions())
    ]


class NumpyIntervals:
    """Interval arithmetic on (lo, hi) pairs of numpy arrays (one entry per box)."""

    def __init__(self, n: int) -> None:
        self.n = n
        #: per box: some kink (fmin, fmax, fabs, sign, if_else) lies inside it (per op
        #: while walking; at the end, the outputs' taint: see IntervalFunction._run)
        self.kinked = np.zeros(n, bool)
        self.out_taint = np.zeros(n, bool)

    @staticmethod
    def _out(lo: np.ndarray, hi: np.ndarray, ulps: int = ULPS) -> tuple[np.ndarray, np.ndarray]:
        # outward by ulps ulps: lo - ulps * spacing(lo), hi + ulps * spacing(hi)
        lo = lo - ulps * np.abs(np.spacing(lo))
        hi = hi + ulps * np.abs(np.spacing(hi))
        return lo, hi

    def const(self, v: float):
        return float(v), float(v)  # a Python float: mul's fast path, broadcast elsewhere

    def _out_sum(self, lo, hi):
        # a sum or difference that is exactly 0 in floats is exact (Sterbenz): kept
        lo2, hi2 = self._out(lo, hi)
        return np.where(lo == 0, 0.0, lo2), np.where(hi == 0, 0.0, hi2)

    def add(self, a, b):
        return self._out_sum(a[0] + b[0], a[1] + b[1])

    def sub(self, a, b):
        return self._out_sum(a[0] - b[1], a[1] - b[0])

    def neg(self, a):
        return -a[1], -a[0]

    def mul(self, a, b):
        if isinstance(a[0], float):  # a constant factor (folded when the program is read)
            a, b = b, a
        if isinstance(b[0], float):
            k = b[0]
            return self._out(a[0] * k, a[1] * k) if k >= 0 else self._out(a[1] * k, a[0] * k)
        with np.errstate(invalid="ignore"):  # 0 * inf is NaN: fmin/fmax skip it; all-NaN
            p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])  # stays NaN (unproven)
            lo = np.fmin(np.fmin(p[0], p[1]), np.fmin(p[2], p[3]))
            hi = np.fmax(np.fmax(p[0], p[1]), np.fmax(p[2], p[3]))
        lo, hi = self._out(lo, hi)
        zero = _zero(a) | _zero(b)  # a factor exactly [0, 0]: the product is exactly 0
        return np.where(zero, 0.0, lo), np.where(zero, 0.0, hi)

    def sq(self, a):
        lo2, hi2 = a[0] * a[0], a[1] * a[1]
        hi = np.maximum(lo2, hi2)
        lo = np.where((a[0] <= 0) & (a[1] >= 0), 0.0, np.minimum(lo2, hi2))
        lo, hi = self._out(lo, hi)
        return np.maximum(lo, 0.0), hi

    def inv(self, a):
        zero = (a[0] <= 0) & (a[1] >= 0)
        with np.errstate(divide="ignore"):
            lo, hi = 1.0 / a[1], 1.0 / a[0]
        lo, hi = self._out(lo, hi)
        return np.where(zero, -np.inf, lo), np.where(zero, np.inf, hi)

    def div(self, a, b):
        return self.mul(a, self.inv(b))

    def twice(self, a):
        return 2.0 * a[0], 2.0 * a[1]

    def sqrt(self, a):
        lo, hi = self._out(np.sqrt(np.maximum(a[0], 0.0)), np.sqrt(np.maximum(a[1], 0.0)))
        return np.maximum(lo, 0.0), np.where(a[1] < 0, np.nan, hi)

    def cos(self, a):
        return self.sin((a[0] + math.pi / 2, a[1] + math.pi / 2), shift=True)

    def sin(self, a, shift: bool = False):
        lo, hi = a
        if shift:  # the + pi/2 of cos: rounding of the shift is absorbed below
            lo, hi = self._out(lo, hi)
        s_lo, s_hi = np.sin(lo), np.sin(hi)
        out_lo, out_hi = np.minimum(s_lo, s_hi), np.maximum(s_lo, s_hi)
        # a maximum at pi/2 + 2 k pi inside [lo, hi], a minimum at -pi/2 + 2 k pi
        k_max = np.ceil((lo - math.pi / 2) / (2 * math.pi))
        has_max = math.pi / 2 + 2 * math.pi * k_max <= hi
        k_min = np.ceil((lo + math.pi / 2) / (2 * math.pi))
        has_min = -math.pi / 2 + 2 * math.pi * k_min <= hi
        wide = (hi - lo) >= 2 * math.pi
        out_lo, out_hi = self._out(out_lo, out_hi)
        out_lo = out_lo - 4e-16  # libm's sin near its zeros: an absolute margin too
        out_hi = out_hi + 4e-16
        out_hi = np.where(has_max | wide, 1.0, np.minimum(out_hi, 1.0))
        out_lo = np.where(has_min | wide, -1.0, np.maximum(out_lo, -1.0))
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        return np.where(bad, -1.0, out_lo), np.where(bad, 1.0, out_hi)

    def atan(self, a):
        lo, hi = self._out(np.arctan(a[0]), np.arctan(a[1]))
        return np.maximum(lo, -math.pi / 2), np.minimum(hi, math.pi / 2)

    def atan2(self, y, x):
        # atan(y / x) where x > 0 surely; else the whole circle (and a kink: the branch cut)
        right = np.broadcast_to(np.asarray(x[0]) > 0, (self.n,))
        self.kinked |= ~right
        lo, hi = self.atan(self.div(y, x))
        whole = (-math.pi - 1e-15, math.pi + 1e-15)
        return np.where(right, lo, whole[0]), np.where(right, hi, whole[1])

    def not_(self, a):
        # logical not of a comparison's [0, 1] enclosure (1 surely true, 0 surely false)
        return 1.0 - np.asarray(a[1], float), 1.0 - np.asarray(a[0], float)

    def _overlap(self, a, b) -> None:
        self.kinked |= (a[0] <= b[1]) & (b[0] <= a[1])

    def fmin(self, a, b):
        self._overlap(a, b)
        return np.minimum(a[0], b[0]), np.minimum(a[1], b[1])

    def fmax(self, a, b):
        self._overlap(a, b)
        return np.maximum(a[0], b[0]), np.maximum(a[1], b[1])

    def fabs(self, a):
        self.kinked |= (a[0] <= 0) & (a[1] >= 0)
        lo = np.where(a[0] >= 0, a[0], np.where(a[1] <= 0, -a[1], 0.0))
        return lo, np.maximum(np.abs(a[0]), np.abs(a[1]))

    def sign(self, a):
        self.kinked |= (a[0] <= 0) & (a[1] >= 0)
        return np.sign(a[0]), np.sign(a[1])

    def if_else_zero(self, c, x):
        # c != 0 ? x : 0
        self.kinked |= (c[0] <= 0) & (c[1] >= 0) & (c[0] < c[1])
        surely = (c[0] > 0) | (c[1] < 0)
        never = (c[0] == 0) & (c[1] == 0)
        lo = np.where(surely, x[0], np.where(never, 0.0, np.minimum(x[0], 0.0)))
        hi = np.where(surely, x[1], np.where(never, 0.0, np.maximum(x[1], 0.0)))
        return lo, hi

    def cmp(self, a, b, op: int):
        # 1 where surely true, 0 where surely false, [0, 1] where unknown
        self._overlap(a, b)
        if op == ca.OP_LT:
            t, f = a[1] < b[0], a[0] >= b[1]
        elif op == ca.OP_LE:
            t, f = a[1] <= b[0], a[0] > b[1]
        elif op == ca.OP_EQ:
            t, f = (a[0] == a[1]) & (b[0] == b[1]) & (a[0] == b[0]), (a[1] < b[0]) | (a[0] > b[1])
        else:  # OP_NE
            t, f = (a[1] < b[0]) | (a[0] > b[1]), (a[0] == a[1]) & (b[0] == b[1]) & (a[0] == b[0])
        return np.where(t, 1.0, 0.0), np.where(f, 0.0, 1.0)

    def constpow(self, a, b):
        p = float(np.asarray(b[0]).ravel()[0])
        if p == 2:
            return self.sq(a)
        if p == int(p) and p > 0:
            out = a
            for _ in range(int(p) - 1):
                out = self.mul(out, a)
            return out
        raise UnsupportedOp(f"constpow with exponent {p}")


class MpmathIntervals:
    """The same operations in ``mpmath.iv`` (one box): the independent arithmetic."""

    def __init__(self) -> None:
        from mpmath import iv

        self.iv = iv
        iv.prec = MP_PREC

    def const(self, v: float):
        return self.iv.mpf(v)

    def add(self, a, b):
        return a + b

    def sub(self, a, b):
        return a - b

    def neg(self, a):
        return -a

    def mul(self, a, b):
        return a * b

    def sq(self, a):
        return a**2

    def inv(self, a):
        return 1 / a

    def div(self, a, b):
        return a / b

    def twice(self, a):
        return 2 * a

    def sqrt(self, a):
        return self.iv.sqrt(a)

    def sin(self, a):
        return self.iv.sin(a)

    def cos(self, a):
        return self.iv.cos(a)

    def atan(self, a):
        return self.iv.atan2(a, self.iv.mpf(1))

    def atan2(self, y, x):
        if x.a > 0:
            return self.iv.atan2(y, x)
        return self._mk(-self.iv.pi.b, self.iv.pi.b)

    def not_(self, a):
        return self._mk(1 - a.b, 1 - a.a)

    def _lohi(self, a):
        return a.a, a.b

    def _mk(self, lo, hi):
        return self.iv.mpf([lo, hi])

    def fmin(self, a, b):
        return self._mk(min(a.a, b.a), min(a.b, b.b))

    def fmax(self, a, b):
        return self._mk(max(a.a, b.a), max(a.b, b.b))

    def fabs(self, a):
        if a.a >= 0:
            return a
        if a.b <= 0:
            return -a
        return self._mk(0, max(-a.a, a.b))

    def sign(self, a):
        def s(v):
            return 1 if v > 0 else (-1 if v < 0 else 0)

        return self._mk(s(a.a), s(a.b))

    def if_else_zero(self, c, x):
        if c.a > 0 or c.b < 0:
            return x
        if c.a == 0 and c.b == 0:
            return self._mk(0, 0)
        return self._mk(min(x.a, 0), max(x.b, 0))

    def cmp(self, a, b, op: int):
        if op == ca.OP_LT:
            t, f = a.b < b.a, a.a >= b.b
        elif op == ca.OP_LE:
            t, f = a.b <= b.a, a.a > b.b
        else:
            raise UnsupportedOp(f"comparison {op}")
        return self._mk(1 if t else 0, 0 if f else 1)

    def constpow(self, a, b):
        p = float(b.a)
        if p == int(p) and p > 0:
            return a ** int(p)
        raise UnsupportedOp(f"constpow with exponent {p}")


_BINARY = {ca.OP_ADD: "add", ca.OP_SUB: "sub", ca.OP_MUL: "mul", ca.OP_DIV: "div",
           ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_CONSTPOW: "constpow",
           ca.OP_IF_ELSE_ZERO: "if_else_zero", ca.OP_ATAN2: "atan2"}  # fmt: skip
_UNARY = {ca.OP_NEG: "neg", ca.OP_SQ: "sq", ca.OP_INV: "inv", ca.OP_TWICE: "twice",
          ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_FABS: "fabs",
          ca.OP_SIGN: "sign", ca.OP_ATAN: "atan", ca.OP_NOT: "not_"}  # fmt: skip
_CMP = (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE)


def _zero(a) -> Any:
    """Where an interval is exactly [0, 0]."""
    return (np.asarray(a[0]) == 0) & (np.asarray(a[1]) == 0)


class IntervalFunction:
    """A CasADi SX function (inputs dense column vectors) evaluated on boxes.

    ``f(lo, hi)``: lo, hi (N, n_in) the boxes' corners (one input: the concatenation of
    the function's inputs); returns (lo, hi) of each output's nonzeros, (N, n_out)."""

    def __init__(self, f: ca.Function) -> None:
        if not f.is_a("SXFunction"):
            f = f.expand()
        self.f = f
        self.prog = _program(f)
        ops = {op for op, *_ in self.prog} - {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN}
        unknown = ops - set(_BINARY) - set(_UNARY) - set(_CMP)
        if unknown:
            raise UnsupportedOp(f"no interval extension of CasADi ops {sorted(unknown)}")
        self.offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
        self.n_out = [f.nnz_out(i) for i in range(f.n_out())]
        self.n_work = f.sz_w()
        kinks = {ca.OP_FMIN, ca.OP_FMAX, ca.OP_FABS, ca.OP_SIGN, ca.OP_IF_ELSE_ZERO, ca.OP_ATAN2,
                 *_CMP}  # fmt: skip
        self.has_kinks = bool(ops & kinks)

    def _run(self, A: Any, inputs: list, out: list) -> None:
        """Walk the algorithm. With ``A.kinked`` (numpy), every value also carries a taint:
        the boxes where a kink (fmin, fmax, fabs, sign, a comparison, if_else) it depends
        on lies inside the box; a product with an exact 0 clears it (e.g. the envelope's
        braking term times 1 - g = 0 below 0.9 W_max is 0, smooth). ``A.kinked`` ends as
        the taint of the outputs."""
        w: list[Any] = [None] * self.n_work
        track = isinstance(A, NumpyIntervals) and self.has_kinks
        t: list[Any] = [False] * self.n_work
        for op, i, o, c in self.prog:
            if op == ca.OP_INPUT:
                w[o[0]] = inputs[self.offsets[i[0]] + i[1]]
                t[o[0]] = False
            elif op == ca.OP_OUTPUT:
                out[o[0]][o[1]] = w[i[0]]
                if track:
                    A.out_taint |= t[i[0]]
            elif op == ca.OP_CONST:
                w[o[0]] = A.const(c)
                t[o[0]] = False
            elif op == ca.OP_ASSIGN:
                w[o[0]] = w[i[0]]
                t[o[0]] = t[i[0]]
            else:
                args = [w[k] for k in (i if op not in _UNARY else i[:1])]
                if track:
                    A.kinked = np.zeros(A.n, bool)
                if op in _BINARY:
                    res = getattr(A, _BINARY[op])(*args)
                elif op in _UNARY:
                    res = getattr(A, _UNARY[op])(*args)
                else:
                    res = A.cmp(*args, op)
                if track:
                    if op == ca.OP_MUL:
                        za, zb = (_zero(args[0]), _zero(args[1]))
                        tt = (t[i[0]] & ~zb) | (t[i[1]] & ~za)
                    else:
                        tt = t[i[0]] | (t[i[1]] if len(i) > 1 and op not in _UNARY else False)
                    t[o[0]] = tt | A.kinked
                w[o[0]] = res
        if track:
            A.kinked = A.out_taint

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        A = NumpyIntervals(lo.shape[0])
        inputs = [(lo[:, j].copy(), hi[:, j].copy()) for j in range(lo.shape[1])]
        out: list[list[Any]] = [[None] * n for n in self.n_out]
        self._run(A, inputs, out)
        #: per box: a kink of the function inside it (one its outputs depend on)
        self.kinked = A.kinked
        res = []
        for o in out:
            los = [
                np.broadcast_to(v[0], (lo.shape[0],)) if v is not None else np.zeros(lo.shape[0])
                for v in o
            ]
            his = [
                np.broadcast_to(v[1], (lo.shape[0],)) if v is not None else np.zeros(lo.shape[0])
                for v in o
            ]
            res.append((np.column_stack(los), np.column_stack(his)))
        return res

    def mpmath(self, lo: np.ndarray, hi: np.ndarray) -> list[list[tuple[float, float]]]:
        """One box in ``mpmath.iv``: each output's nonzeros as (lo, hi) floats rounded
        outward (the independent check)."""
        A = MpmathIntervals()
        iv = A.iv
        inputs = [iv.mpf([float(a), float(b)]) for a, b in zip(lo, hi, strict=True)]
        out: list[list[Any]] = [[None] * n for n in self.n_out]
        self._run(A, inputs, out)
        res = []
        for o in out:
            row = []
            for v in o:
                if v is None:
                    row.append((0.0, 0.0))
                else:  # outward to doubles
                    a, b = float(v.a), float(v.b)
                    row.append((float(np.nextafter(a, -np.inf)), float(np.nextafter(b, np.inf))))
            res.append(row)
        return res


__all__ = ["IntervalFunction", "MpmathIntervals", "NumpyIntervals", "UnsupportedOp"]
