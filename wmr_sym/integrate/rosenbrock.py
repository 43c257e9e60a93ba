"""RODAS4: an L-stable, stiffly accurate Rosenbrock method of order 4, written in CasADi SX.

Hairer & Wanner, *Solving Ordinary Differential Equations II* (2nd ed., 1996), Sec. IV.7,
method RODAS (coefficients of their ``rodas.f``, METH = 1): six stages, each a linear
solve with the one matrix ``E = I / (gamma h) - J``, ``J = d(ode)/dx`` at the step's start;
order 4, an embedded order-3 solution (the error estimate is the last stage), and a
dense output of order 3 inside the step::

    x(t0 + s h) = (1 - s) x0 + s (x1 + (1 - s) (d1 + s d2)),   0 <= s <= 1.

:func:`step_function` returns one step as an SX function ``(x, t, h, p) -> (x1, d1, d2,
err)`` with the right-hand side, its Jacobian and the linear solves inlined, so it
compiles to straight-line C and maps over threads. ``h`` is an input: the step size,
the final time and the output grid never enter the compiled code.

The linear solves exploit the structure of the closed loop: the states whose rows of J
have a structurally zero diagonal and depend on one another acyclically (the poses: q'
depends on phi and V, q_r' on phi_r) are eliminated first with the exact pivot
1 / (gamma h); the remaining block (the velocities V) is solved by Gaussian elimination
on its Schur complement. :func:`schedule` gives the step sizes of a run: a geometric
start-up from ``h0`` (the fast velocity mode, lambda ~ -1207 1/s on the paper loop, is
resolved in its first milliseconds), then equal steps of at most ``H``, and a landing of
halving steps at the end (see :func:`schedule`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

import casadi as ca
import numpy as np

from wmr_sym.model.trig import share_angle_differences

GAMMA = 0.25
ALPHA = (0.0, 0.386, 0.21, 0.63, 1.0, 1.0)  # stage times c_i
GAMMA_I = (0.25, -0.1043, 0.1035, -0.0362)  # d_i (the f_t terms), rodas.f D1..D4
A = (
    (),
    (1.544,),
    (0.9466785280815826, 0.2557011698983284),
    (3.314825187068521, 2.896124015972201, 0.9986419139977817),
    (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950),
)
C = (
    (),
    (-5.6688,),
    (-2.430093356833875, -0.2063599157091915),
    (-0.1073529058151375, -9.594562251023355, -20.47028614809616),
    (7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160),
    (
        8.083246795921522,
        -7.981132988064893,
        -31.52159432874371,
        16.31930543123136,
        -6.058818238834054,
    ),
)
D_DENSE = (
    (10.12623508344586, -7.487995877610167, -34.80091861555747, -7.992771707568823, 1.025137723295662),
    (-0.6762803392801253, 6.087714651680015, 16.43084320892478, 24.76722511418386, -6.594389125716872),
)  # fmt: skip
ORDER = 4


def _elimination_order(sp: ca.Sparsity) -> tuple[list[int], list[int]]:
    """(eliminated first, the rest): rows with zero diagonal in J whose couplings are acyclic."""
    n = sp.size1()
    deps = {i: set() for i in range(n)}
    for i, j in zip(*sp.get_triplet(), strict=True):
        deps[i].add(j)
    cand = {i for i in range(n) if i not in deps[i]}
    order: list[int] = []
    placed: set[int] = set()
    changed = True
    while changed:  # topological order inside cand: dependencies first
        changed = False
        for i in sorted(cand - placed):
            if all(j in placed or j not in cand for j in deps[i]):
                order.append(i)
                placed.add(i)
                changed = True
    rest = [i for i in range(n) if i not in placed]
    return order, rest


class _Solver:
    """Solves (c I - J) k = b for many b, the factorisation built once in SX."""

    def __init__(self, J: ca.SX, c: ca.SX):
        n = J.size1()
        self.n = n
        first, rest = _elimination_order(J.sparsity())
        self.perm = first + rest
        self.n_first = len(first)
        E = [[None] * n for _ in range(n)]
        for a, i in enumerate(self.perm):
            for b, j in enumerate(self.perm):
                v = -J[i, j] if J.sparsity().has_nz(i, j) else None
                if i == j:
                    v = c if v is None else c + v
                E[a][b] = v
        # LU without pivoting in the permuted order (pivots of the first block are c exactly)
        self.L = [[None] * n for _ in range(n)]
        for k in range(n):
            piv = E[k][k]
            if piv is None:
                raise ValueError("structurally singular Rosenbrock matrix")
            inv = 1 / piv
            E[k][k] = inv
            for i in range(k + 1, n):
                if E[i][k] is None:
                    continue
                m = E[i][k] * inv
                self.L[i][k] = m
                for j in range(k + 1, n):
                    if E[k][j] is None:
                        continue
                    E[i][j] = -m * E[k][j] if E[i][j] is None else E[i][j] - m * E[k][j]
        self.U = E  # diagonal holds 1 / pivot

    def solve(self, b: ca.SX) -> ca.SX:
        n, U, L = self.n, self.U, self.L
        y = [b[i] for i in self.perm]
        for i in range(n):
            for k in range(i):
                if L[i][k] is not None:
                    y[i] = y[i] - L[i][k] * y[k]
        for i in reversed(range(n)):
            for j in range(i + 1, n):
                if U[i][j] is not None:
                    y[i] = y[i] - U[i][j] * y[j]
            y[i] = y[i] * U[i][i]
        out = [None] * n
        for a, i in enumerate(self.perm):
            out[i] = y[a]
        return ca.vertcat(*out)


def step_function(
    rhs: ca.Function,
    name: str = "rodas4_step",
    frozen: Callable[[ca.SX, ca.SX], ca.SX] | None = None,
    share_trig: bool = True,
) -> ca.Function:
    """One RODAS4 step of ``x' = rhs(t, x, p)``: ``(x, t, h, p) -> (x1, coef, err)``.

    ``x1`` is the order-4 solution at t + h, ``coef = [x, x1, d1, d2]`` the dense output
    (module docstring; :func:`dense_weights`) and ``err`` the difference to the embedded
    order-3 solution. ``frozen(x, p)`` (optional, an SX condition): where it holds at the
    step's start the step leaves x unchanged (x1 = x, a constant dense output, err = 0).
    One test per step costs less than the same test inside every evaluation of the
    right-hand side and of its Jacobian (the paper loop's step: 1,946 operations against
    2,219). ``share_trig``: sines and cosines of angle differences from those of the
    angles (:func:`wmr_sym.model.trig.share_angle_differences`; the paper loop's step: 12 sin
    and 12 cos instead of 18 and 18).
    """
    nx, n_p = rhs.size1_in(1), rhs.size1_in(2)
    x, t, h, p = ca.SX.sym("x", nx), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("p", n_p)
    f0 = rhs(t, x, p)
    J = ca.jacobian(f0, x)
    ft = ca.jacobian(f0, t)
    has_ft = ft.nnz() > 0 and not all(ft[i].is_zero() for i in range(nx))
    solver = _Solver(J, 1 / (GAMMA * h))
    k: list[ca.SX] = []
    y = x
    for i in range(6):
        if i == 0:
            fi = f0
        else:
            y = x + sum((A[min(i, 4)][j] * k[j] for j in range(min(i, 4))), ca.SX.zeros(nx))
            if i == 5:
                y = y + k[4]
            fi = rhs(t + ALPHA[i] * h, y, p)
        r = fi + sum((C[i][j] / h * k[j] for j in range(i)), ca.SX.zeros(nx))
        if has_ft and i < 4:
            r = r + GAMMA_I[i] * h * ft
        k.append(solver.solve(r))
    x1 = y + k[5]
    d1 = sum(D_DENSE[0][j] * k[j] for j in range(5))
    d2 = sum(D_DENSE[1][j] * k[j] for j in range(5))
    err = k[5]
    if frozen is not None:
        stop, zero = frozen(x, p), ca.SX.zeros(nx)
        x1, d1, d2, err = (
            ca.if_else(stop, v, w) for v, w in ((x, x1), (zero, d1), (zero, d2), (zero, err))
        )
    x1, d1, d2, err = ca.vertsplit(ca.cse(ca.vertcat(x1, d1, d2, err)), nx)
    step = ca.Function(
        name,
        [x, t, h, p],
        [x1, ca.vertcat(x, x1, d1, d2), err],
        ["x", "t", "h", "p"],
        ["x1", "coef", "err"],
    )
    return share_angle_differences(step) if share_trig else step


def dense_weights(s: np.ndarray) -> np.ndarray:
    """Rows [1 - s, s, s (1 - s), s^2 (1 - s)]: x(t0 + s h) = weights . [x0, x1, d1, d2]."""
    s = np.asarray(s, dtype=float)
    return np.column_stack([1.0 - s, s, s * (1.0 - s), s * s * (1.0 - s)])


def dense_state(w: ca.SX, coef: ca.SX, nx: int) -> ca.SX:
    """The dense output in SX from the weights ``w`` (4) and ``coef = [x0, x1, d1, d2]``."""
    return sum((w[j] * coef[j * nx : (j + 1) * nx] for j in range(4)), ca.SX.zeros(nx))


# --------------------------------------------------------------------------------------
# Step sizes
# --------------------------------------------------------------------------------------
DEFAULT_STEP = 0.16  # s, the largest step H
DEFAULT_H0 = 2e-6  # s, the first step of the geometric start-up (scaled with H)
DEFAULT_GROWTH = 1.2  # ratio of consecutive start-up steps below DEFAULT_H_SLOW
DEFAULT_H_SLOW = 1e-3  # s, where the start-up slows to DEFAULT_GROWTH_SLOW (scaled with H)
DEFAULT_GROWTH_SLOW = 1.08  # ratio of consecutive start-up steps from DEFAULT_H_SLOW to H
DEFAULT_LANDING = 1e-4  # s, the last run of the landing (scaled with H)


def schedule(
    t_final: float,
    H: float = DEFAULT_STEP,
    h0: float = DEFAULT_H0,
    growth: float = DEFAULT_GROWTH,
    landing: float = DEFAULT_LANDING,
    h_slow: float = DEFAULT_H_SLOW,
    growth_slow: float = DEFAULT_GROWTH_SLOW,
) -> np.ndarray:
    """Step sizes from 0 to ``t_final``: h0, h0 g, h0 g^2, ... below H (ratio ``growth``
    below ``h_slow``, ``growth_slow`` from there), then equal steps <= H, the last of them
    replaced by a landing: halves of it down to ``landing`` (0: none).

    The slower growth is for the trajectory in the transient. At one ratio 1.2 the
    start-up steps are about t / 6, and from 0.05 to 1 s of the paper run (the tracking
    error's transient, after the fast velocity mode has settled) the solution on the
    output grid is off by up to 1.1e-3 (omega, relative) at H = 80 ms; growing by 1.08
    from 1 ms (steps about t / 13, reaching 160 ms at 2 s) it is off by 1.1e-4, on 222
    steps where one ratio and 80 ms took 313 (the larger H costs the final state 1.8e-9
    instead of 6.5e-10; six Monte-Carlo runs of the bench against CVODES at 1e-12).

    The landing is for the final state. On this stiff loop the fast velocity mode sits on
    its slow manifold with an offset that grows with the step (order ~1 in h, not 4: the
    Rosenbrock order reduction in the stiff component); it is the largest part of the
    final-state error at equal steps and, as it hardly changes when every step is doubled,
    step doubling cannot see it. Ending with steps that resolve the fast mode removes it:
    on the paper run the final-state error falls from 6.6e-9 to 3.9e-10, and the
    doubling estimate (2.9e-9) bounds it again. The steps sum to ``t_final``.
    """
    if not (
        t_final > 0 and H > 0 and h0 > 0 and growth >= 1 and landing >= 0 and h_slow > 0
        and growth_slow > 1
    ):  # fmt: skip
        raise ValueError(
            f"schedule: t_final={t_final}, H={H}, h0={h0}, growth={growth}, landing={landing}"
            f", h_slow={h_slow}, growth_slow={growth_slow}"
        )
    start: list[float] = []
    h, total = min(h0, H), 0.0
    while h < H and total + h < t_final and growth > 1:
        start.append(h)
        total += h
        h *= growth if h < h_slow else growth_slow
    rest = t_final - total
    n = max(1, int(math.ceil(rest / H - 1e-9)))
    last, land = rest / n, []
    if landing > 0:
        h, left = last / 2, last
        while h > landing:
            land.append(h)
            left -= h
            h /= 2
        land.append(left)
    return np.array([*start, *([last] * (n - 1)), *(land or [last])])


CONFIRM_STEP = 0.01  # s: a divergence counts once two step sizes this small agree on it


def same_crossing(t_fine, t_coarse, h, dt: float):
    """Whether runs at steps h and 2 h left the divergence bound at the same time (within
    two of the coarser steps and one output interval ``dt``) at a step h <= CONFIRM_STEP;
    works on arrays. A blow-up of the fixed step where the torque leaves saturation (the
    Jacobian there misses the stiff mode) happens at the same instant at 80 and 40 ms, so
    agreement alone does not make a divergence: seen on 35 runs of the ROA study, which
    CVODES and 10 ms steps keep bounded."""
    with np.errstate(invalid="ignore"):
        near = np.abs(np.asarray(t_fine) - np.asarray(t_coarse)) <= 4 * np.asarray(h) + dt
        return near & (np.asarray(h) <= CONFIRM_STEP * (1 + 1e-9))


_SCHEDULES: dict[tuple[float, float, int], np.ndarray] = {}


def cached_schedule(t_final: float, H: float = DEFAULT_STEP, level: int = 0) -> np.ndarray:
    """The steps of a run at refinement ``level``, cached.

    Level 0 is :func:`schedule` (``t_final``, H, h0 = DEFAULT_H0 H / DEFAULT_STEP); level
    k > 0 splits every one of its steps into 2^k equal steps, level -1 merges its steps in
    pairs. Consecutive levels are a true step doubling (every step halved, the start-up
    included), which is what the error estimate compares.
    """
    key = (float(t_final), float(H), int(level))
    steps = _SCHEDULES.get(key)
    if steps is None:
        if len(_SCHEDULES) > 128:
            _SCHEDULES.clear()
        scale = H / DEFAULT_STEP
        base = schedule(
            t_final, H, DEFAULT_H0 * scale, landing=DEFAULT_LANDING * scale,
            h_slow=DEFAULT_H_SLOW * scale,
        )  # fmt: skip
        if level > 0:
            steps = np.repeat(base / 2**level, 2**level)
        elif level < 0:
            pairs = base[: base.size // 2 * 2].reshape(-1, 2).sum(axis=1)
            steps = np.concatenate([pairs, base[base.size // 2 * 2 :]])
        else:
            steps = base
        steps = _SCHEDULES[key] = np.ascontiguousarray(steps)
        steps.flags.writeable = False
    return steps


def step_times(steps: Sequence[float] | np.ndarray) -> np.ndarray:
    """Start time of every step (0, h_0, h_0 + h_1, ...)."""
    steps = np.asarray(steps, dtype=float)
    return np.concatenate([[0.0], np.cumsum(steps)[:-1]])


def locate(
    grid: np.ndarray, starts: np.ndarray, steps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each grid time: the index of the step it lies in and its fraction s of that step."""
    idx = np.clip(np.searchsorted(starts, grid, side="right") - 1, 0, starts.size - 1)
    s = np.clip((grid - starts[idx]) / steps[idx], 0.0, 1.0)
    return idx, s


# --------------------------------------------------------------------------------------
# Compiled integration of a closed loop
# --------------------------------------------------------------------------------------
def _recipe(*fns: ca.Function, extra: str = "") -> str:
    """What a compiled library is made of: the serialized ingredients and this module."""
    import hashlib
    from pathlib import Path

    src = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    return "\0".join([src, extra, *(f.serialize() for f in fns)])


def loop_functions(loop, flags: Sequence[str] | None = None) -> tuple[Runner, ca.Function]:
    """(RODAS4 runner, stacked outputs) of a :class:`~wmr_sym.loop.closed_loop.ClosedLoop`, compiled and
    cached (:class:`CompiledRunner`; :func:`grid_outputs`).

    One library per loop structure; the cache key is the serialized right-hand side and
    outputs (and this module's source), so a warm cache loads without building the step.
    Without a compiler: the VM's (:func:`vm_functions`).
    """
    import hashlib
    from pathlib import Path

    from wmr_sym.integrate import lanes
    from wmr_sym.integrate.compiled import DEFAULT_FLAGS, build_library
    from wmr_sym.integrate.lanes import lanes_source

    flags = DEFAULT_FLAGS if flags is None else tuple(flags)
    key = ("rodas4", flags)
    fns = loop.cache.get(key)
    if fns is None:
        tag = f"{loop.variant}_{loop.point}_{loop.ref_key[0]}"
        names = [f"rodas4_step_{tag}", f"outputs_{tag}", f"etau_{tag}"]
        lanes_hash = hashlib.sha256(Path(lanes.__file__).read_bytes()).hexdigest()
        (step, outputs, _), lib = build_library(
            f"wmr_{tag}",
            _recipe(loop.flow, loop.stacked, extra=f"driver dense grid reduce4 etau {lanes_hash}"),
            lambda: _loop_builders(loop, names),
            flags,
            names=names,
            patch=lambda source, built: (
                source
                + lanes_source(source, built[2], f"{names[2]}_lanes", shared=(1, 3))
                + _driver_source(*built)
            ),  # fmt: skip
        )
        run = (
            VMRunner(loop, step)
            if lib is None
            else CompiledRunner(
                lib, names[0], step, outputs.name(), outputs.size1_out(0), etau_name=names[2]
            )
        )
        fns = loop.cache[key] = (run, outputs)
    return fns


def vm_functions(loop) -> tuple[Runner, ca.Function]:
    """(RODAS4 runner, grid outputs) on the CasADi VM (no compiler; same answers, slower)."""
    fns = loop.cache.get("rodas4_vm")
    if fns is None:
        step, outputs = _loop_builders(loop, ["rodas4_step_vm", "outputs_vm"])
        fns = loop.cache["rodas4_vm"] = (VMRunner(loop, step), outputs)
    return fns


def _loop_builders(loop, names: list[str]) -> list[ca.Function]:
    """The step, the grid outputs ``[x; outputs]`` of (w, coef, t, p) and, with a third
    name, ``[e; tau]`` of the same arguments: the only outputs ``<outputs>_reduce`` reads,
    the same expressions (so the same doubles) without the rest (two of the six sin/cos
    and a fifth of the operations per grid time on the paper loop)."""
    step = step_function(loop.flow, names[0], loop.beyond)
    nx, n_p = loop.rhs.size1_in(1), loop.rhs.size1_in(2)
    w, coef = ca.SX.sym("w", 4), ca.SX.sym("coef", 4 * nx)
    t, p = ca.SX.sym("t"), ca.SX.sym("p", n_p)
    x = dense_state(w, coef, nx)
    stacked = loop.stacked(t, x, p)
    col = ca.cse(ca.vertcat(x, stacked))
    args = ([w, coef, t, p], ["w", "coef", "t", "p"])
    fns = [step, ca.Function(names[1], args[0], [col], args[1], ["out"])]
    if len(names) > 2:
        etau = ca.cse(ca.vertcat(*(stacked[loop.slices[k]] for k in ("e", "tau"))))
        fns.append(ca.Function(names[2], args[0], [etau], args[1], ["etau"]))
    return fns


_DRIVER = """
/* generated by wmr_sym.integrate.rosenbrock: n chained steps of {step}, each step's results
   written in place (row k of x1, coef, err); the state of step k is row k - 1 of x1. */
CASADI_SYMBOL_EXPORT int {step}_run(const casadi_real* x0, const casadi_real* t,
    const casadi_real* h, const casadi_real* p, casadi_int n,
    casadi_real* x1, casadi_real* coef, casadi_real* err) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int iw[{sz_iw}];
  casadi_real w[{sz_w}];
  casadi_int k;
  for (k = 0; k < n; ++k) {{
    arg[0] = k ? x1 + (k - 1) * {nx} : x0;
    arg[1] = t + k;
    arg[2] = h + k;
    arg[3] = p;
    res[0] = x1 + k * {nx};
    res[1] = coef + k * {ncoef};
    res[2] = err + k * {nx};
    if ({step}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}

/* the dense output at n times: row j of x is weights row j of w (dense_weights) times the
   coefficients row idx[j] of coef, summed in grid_states' order (the same doubles). */
CASADI_SYMBOL_EXPORT int {step}_dense(const casadi_real* coef, const casadi_int* idx,
    const casadi_real* w, casadi_int n, casadi_real* x) {{
  casadi_int i, j;
  for (j = 0; j < n; ++j) {{
    const casadi_real* c = coef + idx[j] * {ncoef};
    const casadi_real* wj = w + 4 * j;
    casadi_real* xj = x + j * {nx};
    for (i = 0; i < {nx}; ++i)
      xj[i] = ((wj[0] * c[i] + wj[1] * c[{nx} + i]) + wj[2] * c[{nx2} + i]) + wj[3] * c[{nx3} + i];
  }}
  return 0;
}}

/* {outputs} at n times: row j of out from weights row j of w, the coefficients row idx[j]
   of coef, time t[j] and parameters p (grid_outputs' map, without CasADi's loop). */
CASADI_SYMBOL_EXPORT int {outputs}_grid(const casadi_real* coef, const casadi_int* idx,
    const casadi_real* w, const casadi_real* t, const casadi_real* p, casadi_int n,
    casadi_real* out) {{
  const casadi_real* arg[{o_arg}];
  casadi_real* res[{o_res}];
  casadi_int iw[{o_iw}];
  casadi_real work[{o_w}];
  casadi_int j;
  for (j = 0; j < n; ++j) {{
    arg[0] = w + 4 * j;
    arg[1] = coef + idx[j] * {ncoef};
    arg[2] = t + j;
    arg[3] = p;
    res[0] = out + j * {nout};
    if ({outputs}(arg, res, iw, work, 0)) return 1;
  }}
  return 0;
}}

/* the reductions of SimResult.summary() over n times, without storing the series: {etau}
   ([e; tau], the expressions of {outputs}) at up to WMR_LANES consecutive times of one
   step at once ({etau}_lanes, wmr_sym.integrate.lanes: each lane the scalar function bit
   for bit; the step's coefficients and p one value for all lanes), then each row in time
   order: e = row[ce..ce+3] with phi~ wrapped as numpy's (a + pi) % (2 pi) - pi,
   tau = row[ct..ct+2]. acc: the sums of the wrapped e squared (3, in time order), max |tau|
   (2), the last wrapped e (3), per sub-window sub[j] >= 0 the largest (3 x nsub) then
   smallest (3 x nsub) wrapped e, and 1.0 when every row was finite (else 0.0: the caller
   computes the series instead). */
CASADI_SYMBOL_EXPORT int {outputs}_reduce(const casadi_real* coef, const casadi_int* idx,
    const casadi_real* w, const casadi_real* t, const casadi_real* p, casadi_int n,
    const casadi_int* sub, casadi_int nsub, casadi_int ce, casadi_int ct, casadi_real* acc) {{
  const casadi_real* larg[4];
  casadi_real* lres[1];
  casadi_real lw[4 * WMR_LANES], lt[WMR_LANES], lrow[{nred} * WMR_LANES];
  casadi_real row[{nred}], e[3], m, a, chk = 0.0;
  const casadi_real pi = 3.14159265358979311600, two_pi = 6.28318530717958623200;
  casadi_real *sq = acc, *peak = acc + 3, *last = acc + 5, *wmax = acc + 8;
  casadi_real *wmin = acc + 8 + 3 * nsub, *finite = acc + 8 + 6 * nsub;
  casadi_int i, j, k, j0, l, q, nl, jl;
  for (i = 0; i < 3; ++i) sq[i] = 0.0;
  for (i = 0; i < 2; ++i) peak[i] = 0.0;
  for (i = 0; i < 3 * nsub; ++i) {{ wmax[i] = -INFINITY; wmin[i] = INFINITY; }}
  larg[0] = lw; larg[2] = lt; larg[3] = p; lres[0] = lrow;
  for (j0 = 0; j0 < n; j0 += nl) {{
    nl = 1;  /* the next times of the same step, up to WMR_LANES */
    while (nl < WMR_LANES && j0 + nl < n && idx[j0 + nl] == idx[j0]) ++nl;
    for (l = 0; l < WMR_LANES; ++l) {{  /* lanes past the last time repeat it */
      jl = j0 + (l < nl ? l : nl - 1);
      for (q = 0; q < 4; ++q) lw[WMR_LANES * q + l] = w[4 * jl + q];
      lt[l] = t[jl];
    }}
    larg[1] = coef + idx[j0] * {ncoef};
    if ({etau}_lanes(larg, lres)) return 1;
    for (l = 0; l < nl; ++l) {{
      j = j0 + l;
      for (i = 0; i < {nred}; ++i) row[i] = lrow[WMR_LANES * i + l];
      for (i = 0; i < {nred}; ++i) chk += row[i] - row[i];  /* NaN from an inf or a NaN */
      e[0] = row[ce];
      e[1] = row[ce + 1];
      a = row[ce + 2] + pi;
      m = (a >= 0.0 && a < two_pi) ? a : fmod(a, two_pi);  /* fmod is a there, exactly */
      if (m != 0.0) {{ if (m < 0.0) m += two_pi; }} else m = 0.0;
      e[2] = m - pi;
      for (i = 0; i < 3; ++i) sq[i] += e[i] * e[i];
      for (i = 0; i < 2; ++i) {{ a = fabs(row[ct + i]); if (a > peak[i]) peak[i] = a; }}
      for (i = 0; i < 3; ++i) last[i] = e[i];
      k = sub[j];
      if (k >= 0) for (i = 0; i < 3; ++i) {{
        if (e[i] > wmax[3 * k + i]) wmax[3 * k + i] = e[i];
        if (e[i] < wmin[3 * k + i]) wmin[3 * k + i] = e[i];
      }}
    }}
  }}
  *finite = chk == 0.0 ? 1.0 : 0.0;
  return 0;
}}
"""


N_ETAU = 5  # the rows <outputs>_reduce evaluates: [e (3); tau (2)]


def _driver_source(step: ca.Function, outputs: ca.Function, etau: ca.Function) -> str:
    """The C of ``<step>_run``, ``<step>_dense``, ``<outputs>_grid`` and ``<outputs>_reduce``
    (see ``_DRIVER``), appended to the library of the step, the outputs and ``[e; tau]``
    (and of ``[e; tau]`` in lanes, :func:`wmr_sym.integrate.lanes.lanes_source`, its
    coefficients and parameters shared by the lanes, before it)."""
    from wmr_sym.integrate.compiled import work_sizes

    nx = step.size1_in(0)
    o = {f"o_{k[3:]}": v for k, v in work_sizes(outputs).items()}
    return _DRIVER.format(
        step=step.name(), nx=nx, ncoef=4 * nx, nx2=2 * nx, nx3=3 * nx, outputs=outputs.name(),
        nout=outputs.size1_out(0), etau=etau.name(), nred=etau.size1_out(0),
        **work_sizes(step), **o,
    )  # fmt: skip


class Trajectory:
    """A RODAS4 run: the state at every step end and each step's dense output."""

    def __init__(
        self,
        steps: np.ndarray,
        x1: np.ndarray,
        coef: np.ndarray,
        err: np.ndarray,
        starts: np.ndarray | None = None,
    ):
        self.steps = steps
        self.starts = step_times(steps) if starts is None else starts
        self.x1, self.coef, self.err = x1, coef, err  # (N, nx), (N, 4 nx), (N, nx)

    @property
    def final(self) -> np.ndarray:
        return self.x1[-1]

    @classmethod
    def of_states(cls, grid: np.ndarray, X: np.ndarray) -> Trajectory:
        """States known on a grid (rows of X): each interval's 'dense output' is its start."""
        nx = X.shape[1]
        coef = np.zeros((grid.size - 1, 4 * nx))
        coef[:, :nx], coef[:, nx : 2 * nx] = X[:-1], X[1:]
        return cls(np.diff(grid), X[1:], coef, np.zeros_like(X[1:]))


def _cached_buffer(loop, key, make: Callable[[], ca.Function]):
    entry = loop.cache.get(key)
    if entry is None:
        f = make()
        entry = loop.cache[key] = (f, *f.buffer())
    return entry


def _run(buf, run, args, res) -> None:
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for i, r in enumerate(res):
        buf.set_res(i, memoryview(r))
    run()


class Runner(Protocol):
    """Integrates a closed loop over given steps: ``run(X0, P, steps) -> Trajectory``."""

    def __call__(self, X0: np.ndarray, P: np.ndarray, steps: np.ndarray) -> Trajectory: ...


class CompiledRunner:
    """The library's ``<step>_run`` through ctypes: the loop over the steps is C, each
    step writes its results straight into the numpy arrays, and the number of steps is an
    argument (a new schedule, ``t_final`` or output grid compiles nothing). On the paper
    loop chaining the same compiled step with CasADi's ``mapaccum`` cost about a third
    more, in the VM's per-step calls and the copies of its work vectors."""

    def __init__(
        self, lib, step_name: str, step: ca.Function, outputs_name: str = "", n_out: int = 0,
        etau_name: str = "",
    ):  # fmt: skip
        import ctypes

        from wmr_sym.integrate.compiled import c_function

        self.nx, self.n_p, self.n_out = step.size1_in(0), step.size1_in(3), n_out
        ptr = ctypes.c_void_p
        ll = ctypes.c_longlong
        self._outputs = self._reduce = None
        if outputs_name:
            grid_args = [ptr, ptr, ptr, ptr, ptr, ll, ptr]
            self._outputs = c_function(lib, f"{outputs_name}_grid", grid_args)[1]
        if outputs_name and etau_name:  # <outputs>_reduce evaluates [e; tau] alone
            reduce_args = [ptr, ptr, ptr, ptr, ptr, ll, ptr, ll, ll, ll, ptr]
            self._reduce = c_function(lib, f"{outputs_name}_reduce", reduce_args)[1]
        argtypes = [ptr, ptr, ptr, ptr, ll, ptr, ptr, ptr]
        self._keep, self._fn = c_function(lib, f"{step_name}_run", argtypes)  # library kept
        self._dense = c_function(lib, f"{step_name}_dense", [ptr, ptr, ptr, ll, ptr])[1]
        # id -> (steps, starts, their addresses): cached_schedule's arrays are read-only
        self._schedules: dict[int, tuple[np.ndarray, np.ndarray, int, int]] = {}

    def _schedule(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
        cached = self._schedules.get(id(steps))
        if cached is not None and cached[0] is steps:
            return cached
        starts = np.ascontiguousarray(step_times(steps))
        entry = (steps, starts, steps.ctypes.data, starts.ctypes.data)
        if not steps.flags.writeable:  # one of cached_schedule's: the fine and coarse runs
            if len(self._schedules) >= 16:
                self._schedules.clear()
            self._schedules[id(steps)] = entry
        return entry

    def __call__(self, X0: np.ndarray, P: np.ndarray, steps: np.ndarray) -> Trajectory:
        steps = np.ascontiguousarray(steps, dtype=float)
        n, nx = steps.size, self.nx
        if np.size(X0) != nx or np.size(P) != self.n_p:
            raise ValueError(
                f"rodas4: x0 has {np.size(X0)} entries (expected {nx}), p {np.size(P)} ({self.n_p})"
            )
        steps, starts, h_at, t_at = self._schedule(steps)
        xp = np.concatenate([np.ravel(X0), np.ravel(P)]).astype(float, copy=False)
        out = np.empty(6 * n * nx)  # x1, coef, err: one block, one address (each costs ~2 us)
        xp_at, at = xp.ctypes.data, out.ctypes.data
        rc = self._fn(xp_at, t_at, h_at, xp_at + 8 * nx, n, at, at + 8 * n * nx, at + 40 * n * nx)
        if rc:
            raise RuntimeError(f"rodas4: the compiled step failed (code {rc})")
        x1 = out[: n * nx].reshape(n, nx)
        coef = out[n * nx : 5 * n * nx].reshape(n, 4 * nx)
        err = out[5 * n * nx :].reshape(n, nx)
        return Trajectory(steps, x1, coef, err, starts=starts)

    def outputs(
        self, traj: Trajectory, idx: np.ndarray, w: np.ndarray, t: np.ndarray, P: np.ndarray
    ) -> np.ndarray | None:
        """The stacked outputs at step indices ``idx``, weights ``w`` (rows) and times ``t``
        (rows of the result), in C (None when the library has no outputs)."""
        if self._outputs is None:
            return None
        coef, idx = _coefficients_at(traj, idx, "an output index")
        w, t, P = (np.ascontiguousarray(a, dtype=float) for a in (w, t, P))
        if w.shape != (idx.size, 4) or t.size != idx.size or P.size != self.n_p:
            raise ValueError(f"rodas4 outputs: w {w.shape}, t {t.size}, p {P.size}")
        out = np.empty((idx.size, self.n_out))
        rc = self._outputs(
            coef.ctypes.data, idx.ctypes.data, w.ctypes.data, t.ctypes.data, P.ctypes.data,
            idx.size, out.ctypes.data,
        )  # fmt: skip
        if rc:
            raise RuntimeError(f"rodas4: the compiled outputs failed (code {rc})")
        return out

    def reduce(
        self, traj: Trajectory, idx: np.ndarray, w: np.ndarray, t: np.ndarray, P: np.ndarray,
        sub: np.ndarray, nsub: int, ce: int, ct: int,
    ) -> np.ndarray | None:  # fmt: skip
        """``<outputs>_reduce`` (see ``_DRIVER``): the summary's sums, maxima and window
        statistics over the times ``t``, without the series (None: no outputs in the library)."""
        if self._reduce is None:
            return None
        coef, idx = _coefficients_at(traj, idx, "an output index")
        w, t, P = (np.ascontiguousarray(a, dtype=float) for a in (w, t, P))
        sub = np.ascontiguousarray(sub, dtype=np.int64)
        if w.shape != (idx.size, 4) or t.size != idx.size or sub.size != idx.size:
            raise ValueError(f"rodas4 reduce: w {w.shape}, t {t.size}, sub {sub.size}")
        if P.size != self.n_p or not (0 <= ce <= N_ETAU - 3 and 0 <= ct <= N_ETAU - 2):
            raise ValueError(f"rodas4 reduce: p {P.size}, columns {ce}, {ct}")
        if sub.size and sub.max() >= nsub:
            raise ValueError("rodas4 reduce: a sub-window index out of range")
        acc = np.empty(9 + 6 * nsub)
        rc = self._reduce(
            coef.ctypes.data, idx.ctypes.data, w.ctypes.data, t.ctypes.data, P.ctypes.data,
            idx.size, sub.ctypes.data, nsub, ce, ct, acc.ctypes.data,
        )  # fmt: skip
        if rc:
            raise RuntimeError(f"rodas4: the compiled outputs failed (code {rc})")
        return acc

    def dense(self, traj: Trajectory, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The dense output of ``traj`` at step indices ``idx`` with weights ``w`` (rows), in C:
        :func:`grid_states`' sums, a tenth of their time in numpy on the paper grid."""
        coef, idx = _coefficients_at(traj, idx, "a dense-output index")
        w = np.ascontiguousarray(w, dtype=float)
        x = np.empty((idx.size, self.nx))
        self._dense(coef.ctypes.data, idx.ctypes.data, w.ctypes.data, idx.size, x.ctypes.data)
        return x


def _coefficients_at(traj: Trajectory, idx: np.ndarray, what: str):
    """(``traj.coef``, ``idx``) as the compiled grid functions take them (contiguous doubles,
    int64 step indices), every index checked to lie within the trajectory."""
    coef = np.ascontiguousarray(traj.coef, dtype=float)
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    if idx.size and not (0 <= idx.min() and idx.max() < coef.shape[0]):
        raise ValueError(f"rodas4: {what} outside the trajectory")
    return coef, idx


class VMRunner:
    """The step on CasADi's VM, chained ``len(steps)`` times with ``mapaccum``."""

    def __init__(self, loop, step: ca.Function):
        self.loop, self.step = loop, step

    def __call__(self, X0: np.ndarray, P: np.ndarray, steps: np.ndarray) -> Trajectory:
        step, loop = self.step, self.loop
        n, nx = steps.size, X0.size

        def make() -> ca.Function:
            x, p = ca.MX.sym("x", nx), ca.MX.sym("p", step.size1_in(3))
            t, h = ca.MX.sym("t", 1, n), ca.MX.sym("h", 1, n)
            outs = step.mapaccum(f"{step.name()}_x{n}", n)(x, t, h, p)  # p is not repeated
            return ca.Function(f"{step.name()}_run{n}", [x, t, h, p], list(outs))

        args = (
            np.ascontiguousarray(X0, dtype=float),
            np.ascontiguousarray(step_times(steps)),
            np.ascontiguousarray(steps, dtype=float),
            np.ascontiguousarray(P, dtype=float),
        )
        res = (np.empty((n, nx)), np.empty((n, 4 * nx)), np.empty((n, nx)))  # column-major
        with loop.lock:  # one buffer per (loop, n): its evaluations must not overlap
            _, buf, run = _cached_buffer(loop, ("rodas4_run", step.name(), n), make)
            _run(buf, run, args, res)
        return Trajectory(args[2], *res, starts=args[1])


def integrate(loop, X0: np.ndarray, P: np.ndarray, steps: np.ndarray, run=None) -> Trajectory:
    """Integrate the closed loop over ``steps`` (sizes, from t = 0) with RODAS4.

    ``run``: a :class:`Runner` (default: the compiled one of ``loop``, :func:`loop_functions`).
    """
    if run is None:
        run = loop_functions(loop)[0]
    return run(X0, P, steps)


def _located(loop, traj: Trajectory, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each grid time's step index and dense-output weights (cached per schedule and grid)."""
    steps = traj.steps
    if not (steps.flags.writeable or grid.flags.writeable):  # cached_schedule's and a cached
        # grid: found by identity (the entry holds both, so their ids cannot be reused),
        # without hashing their bytes (a tenth of reading .state on the paper grid)
        entry = loop.cache.get(("grid_weights_of", id(steps), id(grid)))
        if entry is not None and entry[0] is steps and entry[1] is grid:
            return entry[2]
        located = _located_by_value(loop, traj, grid)
        loop.cache[("grid_weights_of", id(steps), id(grid))] = (steps, grid, located)
        return located
    return _located_by_value(loop, traj, grid)


def _located_by_value(loop, traj: Trajectory, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    key = ("grid_weights", traj.steps.tobytes(), grid.tobytes())
    located = loop.cache.get(key)
    if located is None:
        idx, s = locate(grid, traj.starts, traj.steps)
        # the run's end (the steps sum to t_final up to rounding): its state exactly, the
        # final state the result reports before its series are computed
        end = float(traj.starts[-1] + traj.steps[-1])
        at_end = (idx == traj.steps.size - 1) & (np.abs(grid - end) <= 1e-9 * max(1.0, end))
        s = np.where(at_end, 1.0, s)
        located = loop.cache[key] = (idx, np.ascontiguousarray(dense_weights(s)))
        if len(loop.cache) > 256:  # schedules are few; never let this grow without bound
            loop.cache.pop(next(k for k in loop.cache if k[0].startswith("grid_weights")))
    return located


def grid_states(loop, traj: Trajectory, grid: np.ndarray, run=None) -> np.ndarray:
    """The states alone on the grid (rows), from the dense output: the sum of
    :func:`dense_state` in its order, so equal to the states :func:`grid_outputs` gives; in
    C when ``run`` is a :class:`CompiledRunner`, else in numpy."""
    idx, w = _located(loop, traj, grid)
    if isinstance(run, CompiledRunner):
        return run.dense(traj, idx, w)
    nx = traj.x1.shape[1]
    coef = np.take(traj.coef, idx, axis=0)
    x = w[:, 0:1] * coef[:, 0:nx]
    for j in range(1, 4):
        x = x + w[:, j : j + 1] * coef[:, j * nx : (j + 1) * nx]
    return x


def grid_outputs(
    loop, traj: Trajectory, grid: np.ndarray, P: np.ndarray, fn=None, run=None
) -> np.ndarray:
    """``[x; outputs]`` (rows: grid times) from the dense output, in one compiled call: the
    library's C loop when ``run`` is a :class:`CompiledRunner` (a third of the time of
    CasADi's ``map`` of the same function on the paper grid), else that map."""
    if fn is None:
        fn = loop_functions(loop)[1]
    n = grid.size
    idx, w = _located(loop, traj, grid)
    if isinstance(run, CompiledRunner):
        out = run.outputs(traj, idx, w, grid, P)
        if out is not None:
            return out

    def make() -> ca.Function:
        W, G = ca.MX.sym("w", 4, n), ca.MX.sym("coef", fn.size1_in(1), n)
        T, p = ca.MX.sym("t", 1, n), ca.MX.sym("p", fn.size1_in(3))
        return ca.Function(f"{fn.name()}_map{n}", [W, G, T, p], [fn.map(n)(W, G, T, p)])

    coef = np.take(traj.coef, idx, axis=0)
    out = np.empty((n, fn.size1_out(0)))
    args = (w, coef, np.ascontiguousarray(grid, dtype=float), np.ascontiguousarray(P, dtype=float))
    with loop.lock:
        _, buf, run = _cached_buffer(loop, ("grid_outputs", fn.name(), n), make)
        _run(buf, run, args, (out,))
    return out


def grid_reductions(
    loop, traj: Trajectory, grid: np.ndarray, P: np.ndarray, run, sub: np.ndarray, nsub: int
) -> dict[str, np.ndarray] | None:
    """The reductions of :meth:`wmr_sym.run.results.SimResult.summary` over the grid in one
    compiled pass that keeps no series (``<outputs>_reduce``): ``sq`` (sums of the squared
    e, phi~ wrapped, 3), ``peak`` (max |tau|, 2), ``e_final`` (3), ``wmax``/``wmin``
    (``nsub`` x 3, per sub-window ``sub`` of each grid time, -1: none). None when ``run``
    is not a :class:`CompiledRunner` or an output is not finite (compute the series)."""
    if not isinstance(run, CompiledRunner):
        return None
    idx, w = _located(loop, traj, grid)
    acc = run.reduce(traj, idx, w, grid, P, sub, nsub, 0, 3)  # the rows are [e; tau]
    if acc is None or acc[-1] != 1.0:
        return None
    k = 3 * nsub
    return {
        "sq": acc[0:3],
        "peak": acc[3:5],
        "e_final": acc[5:8],
        "wmax": acc[8 : 8 + k].reshape(nsub, 3),
        "wmin": acc[8 + k : 8 + 2 * k].reshape(nsub, 3),
    }
