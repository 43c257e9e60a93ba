"""SymPy symbols shared by the derivation, named after the paper's notation.

Time-dependent quantities are plain symbols; their time derivatives are separate
symbols (``xdot`` for x') and :func:`time_derivative` applies the chain rule with an
explicit table of rates. This keeps every expression free of ``Derivative`` and
``Function`` nodes, so the CasADi translator never meets them.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp
from sympy.core.function import ArgumentIndexError, DefinedFunction

# Physical parameters p = [m_c, m_w, L, r, d, I_c, I_m] (Table I's order), all positive.
m_c, m_w, L, r, d, I_c, I_m = sp.symbols("m_c m_w L r d I_c I_m", positive=True)
p = sp.Matrix([m_c, m_w, L, r, d, I_c, I_m])
PARAM_NAMES: tuple[str, ...] = ("m_c", "m_w", "L", "r", "d", "I_c", "I_m")

# Generalized coordinates q = [x, y, phi]: pose of the centre of mass C_c (Section II).
x, y, phi = sp.symbols("x y phi", real=True)
xdot, ydot, phidot = sp.symbols("xdot ydot phidot", real=True)
xddot, yddot, phiddot = sp.symbols("xddot yddot phiddot", real=True)
q = sp.Matrix([x, y, phi])
qdot = sp.Matrix([xdot, ydot, phidot])
qddot = sp.Matrix([xddot, yddot, phiddot])

# Body velocities V = [v, omega] (eq. 7) and their rates.
v, omega = sp.symbols("v omega", real=True)
vdot, omegadot = sp.symbols("vdot omegadot", real=True)
V = sp.Matrix([v, omega])
Vdot = sp.Matrix([vdot, omegadot])

# Wheel angular rates, right wheel first as in tau = [tau_r, tau_l].
omega_r_w, omega_l_w = sp.symbols("omega_R omega_L", real=True)
tau_r, tau_l = sp.symbols("tau_r tau_l", real=True)
tau = sp.Matrix([tau_r, tau_l])

# Reference (the paper's q_d, V_d): unicycle pose and velocity, possibly time-varying.
x_r, y_r, phi_r = sp.symbols("x_r y_r phi_r", real=True)
q_r = sp.Matrix([x_r, y_r, phi_r])
xdot_r, ydot_r, phidot_r = sp.symbols("xdot_r ydot_r phidot_r", real=True)
qdot_r = sp.Matrix([xdot_r, ydot_r, phidot_r])
v_r, omega_r = sp.symbols("v_r omega_r", real=True)
vdot_r, omegadot_r = sp.symbols("vdot_r omegadot_r", real=True)
V_r = sp.Matrix([v_r, omega_r])
Vdot_r = sp.Matrix([vdot_r, omegadot_r])

# Tracking error e = [x~, y~, phi~] (eq. 12) and its rates.
ex, ey, ephi = sp.symbols("e_x e_y e_phi", real=True)
e = sp.Matrix([ex, ey, ephi])
exdot, eydot, ephidot = sp.symbols("exdot eydot ephidot", real=True)
edot = sp.Matrix([exdot, eydot, ephidot])

# Gains: kinematic k = [k_x, k_y, k_phi]; the paper's k_1 of (14); dynamic K = diag(K_1, K_2).
k_x, k_y, k_phi, k_1 = sp.symbols("k_x k_y k_phi k_1", positive=True)
k = sp.Matrix([k_x, k_y, k_phi])
K_1, K_2 = sp.symbols("K_1 K_2", positive=True)
K = sp.Matrix([K_1, K_2])

# Velocity tracking error z = V - V_d (eq. 17).
z_v, z_omega = sp.symbols("z_v z_omega", real=True)
z = sp.Matrix([z_v, z_omega])

# Glyphs that the paper prints but the model does not have (kept to compare as printed).
theta, thetadot = sp.symbols("theta thetadot", real=True)


def time_derivative(expr: sp.Expr | sp.Matrix, rates: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
    """Total time derivative of ``expr`` by the chain rule, d/dt = sum_s (d/ds) * rates[s].

    Symbols absent from ``rates`` are constant in time.
    """
    if isinstance(expr, sp.MatrixBase):
        pairs = tuple(rates.items())
        return expr.applyfunc(lambda ei: _time_derivative(sp.sympify(ei), pairs))
    return _time_derivative(sp.sympify(expr), tuple(rates.items()))


@lru_cache(maxsize=4096)
def _time_derivative(expr: sp.Basic, rates: tuple[tuple[sp.Symbol, sp.Expr], ...]) -> sp.Expr:
    """:func:`time_derivative` of one expression, remembered per process (the model's
    dMbar/dt, the loop's accelerations along qdot = S V are asked for by several objects and
    claims); ``rates`` in the caller's order, which is the order of the sum's terms."""
    return sp.Add(*[diff(expr, s) * rate for s, rate in rates if expr.has(s)])


#: Rates of the generalized coordinates and body velocities.
Q_RATES: dict[sp.Symbol, sp.Symbol] = {x: xdot, y: ydot, phi: phidot, v: vdot, omega: omegadot}

# Rate of the velocity error z (eq. 19) and the tracked point's offset ahead of C_c.
zdot_v, zdot_omega = sp.symbols("zdot_v zdot_omega", real=True)
zdot = sp.Matrix([zdot_v, zdot_omega])
#: Distance of the tracked point ahead of C_c along the heading: 0 tracks C_c, d tracks C_0.
a = sp.Symbol("a", real=True)

# Wheel spin (robot files with wheels.inertia_spin): the wheels' inertia about their axles
# and the wheel angles, coordinates of the full system whose rolling constraints are
# r thetadot_R = v + L omega, r thetadot_L = v - L omega.
I_w = sp.Symbol("I_w", positive=True)
theta_R, theta_L = sp.symbols("theta_R theta_L", real=True)
thetadot_R, thetadot_L = sp.symbols("thetadot_R thetadot_L", real=True)


def jacobian(f: sp.MatrixBase, state) -> sp.Matrix:
    """``f.jacobian(state)``, remembered per process: a loop at numbers is differentiated
    for Newton's polish of its equilibrium (:func:`derive.proof.precise.root`) and again for
    its linearization there (:func:`derive.proof.stability.jacobian_at`)."""
    f = sp.Matrix(f)
    return sp.Matrix(_jacobian(f.shape, tuple(f), tuple(state)))


@lru_cache(maxsize=1024)
def _jacobian(shape: tuple[int, int], entries: tuple, state: tuple) -> sp.ImmutableMatrix:
    if 1 not in shape or not all(getattr(x, "is_Symbol", False) for x in state):
        return sp.ImmutableMatrix(sp.Matrix(*shape, entries).jacobian(list(state)))
    # by diff, Matrix.jacobian's e.diff(x) entry by entry (the same expressions, faster)
    free = [e.free_symbols for e in entries]
    flat = [
        diff(e, x) if x in fs else sp.S.Zero
        for e, fs in zip(entries, free, strict=True)
        for x in state
    ]
    return sp.ImmutableMatrix(len(entries), len(state), flat)


def matmul(a: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    """``a * b``, the same matrix for finite entries: each entry the ``sp.Add`` of the
    products of the nonzero pairs, as SymPy's sparse product forms it, without its search
    for infinities (``0 * entry`` for every entry, a walk of the assumptions through it)."""
    if a.cols != b.rows:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not match")
    rows = [[(k, v) for k, v in enumerate(r) if v != 0] for r in a.tolist()]
    bt = b.T.tolist()
    cols = [{k: v for k, v in enumerate(c) if v != 0} for c in bt]
    out = [[sp.Add(*[v * col[k] for k, v in row if k in col]) for col in cols] for row in rows]
    # the entries are SymPy expressions already: Matrix's constructor without its sympify
    return sp.Matrix._new(a.rows, b.cols, [e for row in out for e in row], copy=False)


def diff(e: sp.Expr, x: sp.Symbol) -> sp.Expr:
    """``sp.diff(e, x)``, the same expression (SymPy's own rules: the sum of the
    derivatives of a sum's terms, the Leibniz sum of a product's, ``sp.diff`` itself on
    every other node that holds ``x``), 3x faster on the matrices here: SymPy's
    ``Derivative`` asks whether each partial result is zero (a walk of the assumptions
    through it) and rebuilds it, at every node of a sum or product, which changes nothing
    of the result. A variable that is not a symbol (a function of t, say) goes to
    ``sp.diff`` itself."""
    if not x.is_Symbol:
        return sp.diff(e, x)
    if e.is_Add:
        return sp.Add(*[diff(a, x) for a in e.args])
    if e.is_Mul:
        args = e.args
        terms = []
        for i, a in enumerate(args):
            d = diff(a, x)
            if d is not sp.S.Zero:
                terms.append(sp.Mul(*args[:i], d, *args[i + 1 :]))
        return sp.Add(*terms)
    if e.is_Symbol:
        return sp.S.One if e == x else sp.S.Zero
    if e.is_Number or x not in e.free_symbols:
        return sp.S.Zero
    f = type(e)
    if f in _GENERIC or _generic(f):
        # Function._eval_derivative (sin, cos, atan2, ...): the sum over the arguments of
        # fdiff(i) * (the argument's derivative), leaving out those whose derivative is zero
        terms = []
        for i, a in enumerate(e.args, 1):
            da = diff(a, x)
            if da.is_zero:
                continue
            try:
                df = e.fdiff(i)
            except ArgumentIndexError:
                df = sp.Function.fdiff(e, i)
            terms.append(df * da)
        return _as_derivative_returns(sp.Add(*terms))
    if e.is_Pow and e.exp.is_Number:
        # Pow._eval_derivative with dexp = 0: self * (0 * log(base) + dbase * exp / base),
        # 0 * log(base) being 0 when log(base) is finite (a finite base not known to be 0)
        b = e.base
        if b.is_finite is True and b.is_zero is not True:
            return _as_derivative_returns(e * (sp.S.Zero + diff(b, x) * e.exp / b))
    return sp.diff(e, x)


_GENERIC: set[type] = set()


def _generic(f: type) -> bool:
    """True for a defined function (not an undefined one) whose derivative SymPy forms by
    ``Function._eval_derivative``, one order at a time (``Basic._eval_derivative_n_times``)."""
    ok = (
        issubclass(f, DefinedFunction)
        and f._eval_derivative is sp.Function._eval_derivative
        and f._eval_derivative_n_times is sp.Basic._eval_derivative_n_times
    )
    if ok:
        _GENERIC.add(f)
    return ok


def _as_derivative_returns(obj: sp.Expr) -> sp.Expr:
    """What ``Derivative(expr, x)`` returns when ``expr._eval_derivative(x)`` is ``obj``:
    ``obj`` itself when it is zero, else with each ``Derivative`` in it canonical."""
    if not obj.has(sp.Derivative) or obj.is_zero:
        return obj
    return obj.replace(lambda u: isinstance(u, sp.Derivative), lambda u: u.canonical)
