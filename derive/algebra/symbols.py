"""SymPy symbols shared by the derivation, named after the paper's notation.

Time-dependent quantities are plain symbols; their time derivatives are separate
symbols (``xdot`` for x') and :func:`time_derivative` applies the chain rule with an
explicit table of rates. This keeps every expression free of ``Derivative`` and
``Function`` nodes, so the CasADi translator never meets them.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp
from sympy.core.basic import _args_sortkey
from sympy.core.function import ArgumentIndexError, DefinedFunction
from sympy.core.parameters import global_parameters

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
    # an entry is 0 (``v != 0`` is False) only as SymPy's one zero, S.Zero: the test by
    # identity, without sympifying 0 for every entry
    rows = [[(k, v) for k, v in enumerate(r) if v is not ZERO] for r in a.tolist()]
    bt = b.T.tolist()
    cols = [{k: v for k, v in enumerate(c) if v is not ZERO} for c in bt]
    out = [
        [construct(Add, [construct(Mul, [v, col[k]]) for k, v in row if k in col]) for col in cols]
        for row in rows
    ]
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
        return construct(Add, [diff(a, x) for a in e.args])
    if e.is_Mul:
        args = e.args
        terms = []
        for i, a in enumerate(args):
            d = diff(a, x)
            if d is not sp.S.Zero:
                terms.append(construct(Mul, [*args[:i], d, *args[i + 1 :]]))
        return construct(Add, terms)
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


# ---- sums and products whose flattening only sorts ---------------------------------------
Add, Mul = sp.Add, sp.Mul
NEG_ONE, ZERO, ONE = sp.S.NegativeOne, sp.S.Zero, sp.S.One
#: the SymPy whose Add/Mul.flatten :func:`construct` follows
_SYMPY_1_14 = sp.__version__.split(".")[:2] == ["1", "14"]


def construct(func: type, args: list) -> sp.Expr:
    """``func(*args)``, the same expression: for a sum or product whose flattening only
    sorts (:func:`_sum`, :func:`_product`, SymPy 1.14's Add and Mul.flatten) the sorted
    arguments themselves, without flatten's collecting passes; else (and under any other
    SymPy) SymPy's constructor."""
    if not _SYMPY_1_14:
        return func(*args)
    if func is Mul:
        out = _product(args)
    elif func is Add:
        out = _sum(args)
    else:
        out = None
    return func(*args) if out is None else out


def flattened_apart(a: sp.Basic) -> bool:
    """Is ``a`` an argument that SymPy 1.14's Add/Mul.flatten treats apart from plain
    sorting and collecting: ``zoo`` (it absorbs a sum), an Order, a noncommutative object, a
    matrix or tensor expression, accumulation bounds (kept as the number part), or an
    instance of a class whose constructor postprocessors ``_from_args`` would skip? The
    shortcuts that build a sum or product from sorted arguments (:func:`construct`,
    :func:`derive.proof.substitution.substituted`'s terms) decline such an argument."""
    if a is sp.zoo or a.is_Order or not a.is_commutative:
        return True
    classes = _SPECIAL[1] if _SPECIAL[0] == len(_MAPPING) else _special_classes()
    kind = type(a)
    try:
        return _APART[kind]
    except KeyError:
        out = _APART[kind] = isinstance(a, classes)
        return out


#: (the size of SymPy's constructor postprocessor mapping, the classes of
#: :func:`flattened_apart`) as last computed: a module imported since (tensor) registers more
_SPECIAL: list = [-1, ()]
#: type -> isinstance of it in :func:`_special_classes` (a question of the type alone,
#: asked of every argument: the tuple holds abstract classes, whose check is slow)
_APART: dict[type, bool] = {}


#: SymPy's constructor postprocessor mapping (one dict, which modules extend in place)
_MAPPING = sp.Basic._constructor_postprocessor_mapping


def _special_classes() -> tuple[type, ...]:
    if _SPECIAL[0] != len(_MAPPING):
        from sympy.tensor.tensor import TensExpr  # Add.flatten imports it too

        _SPECIAL[:] = [len(_MAPPING), (sp.MatrixExpr, sp.AccumBounds, TensExpr, *_MAPPING)]
        for memo in (_APART, _PART, _BASE):  # answers that read the classes
            memo.clear()
    return _SPECIAL[1]


#: term -> its part for :func:`_sum` (None: a term it declines), remembered
_PART: dict = {}
#: factor -> its base for :func:`_product` (None: a factor it declines), remembered
_BASE: dict = {}
_UNSEEN = object()


def _term_part(a: sp.Basic):
    """What :func:`_sum` reads of a term that is no number: the part besides its rational
    coefficient, or None for a term it declines (a sum, one flatten treats apart, a
    product with another coefficient or of a sum, a power of a number)."""
    if a.is_Add or flattened_apart(a):
        return None
    if a.is_Mul:
        c, part = a.as_coeff_Mul()
        return None if not c.is_Rational or part.is_Add else part
    return None if a.is_Pow and a.base.is_Number else a


def _factor_base(a: sp.Basic):
    """What :func:`_product` reads of a factor that is neither a number nor a commutative
    product: its base, or None for a factor it declines (a product, one flatten treats
    apart, a power whose base is a number or a power)."""
    if a.is_Mul or flattened_apart(a):
        return None
    b = a.as_base_exp()[0]
    return None if b.is_number or b.is_Pow else b


def _sum(args: list):
    """``Add(*args)`` where Add.flatten only sorts (SymPy 1.14): commutative terms, none a
    sum, an Order or a power of a number, at most one number (a rational, put first),
    no two with the same part besides their rational coefficient (nothing to collect);
    then the terms in ``Basic.compare``'s order (``_addsort``), each as it is (flatten
    writes c * s back as the same product). Else None."""
    if not global_parameters.evaluate:
        return None
    if _SPECIAL[0] != len(_MAPPING):
        _special_classes()  # forgets the remembered parts when the classes change
    coeff, rest, parts = None, [], set()
    for a in args:
        if a is ZERO:
            continue  # the identity, dropped before flatten
        if a.is_Number:
            if coeff is not None or not a.is_Rational:
                return None
            coeff = a
            continue
        part = _PART.get(a, _UNSEEN)
        if part is _UNSEEN:
            part = _PART[a] = _term_part(a)
        if part is None or part in parts:
            return None
        parts.add(part)
        rest.append(a)
    return _node(Add, coeff, rest, ZERO)


def _product(args: list):
    """``Mul(*args)`` where Mul.flatten only sorts (SymPy 1.14): commutative factors (a
    product's own factors in its place, as flatten takes them), none an Order, rational
    numbers (their product, neither 0 nor 1, put first), bases
    (``as_base_exp``) pairwise distinct and none a number or a power (nothing to combine,
    no number powers, each factor rebuilt as itself), and not a number times one sum
    (which flatten distributes); then the factors in ``Basic.compare``'s order
    (``_mulsort``). Else None."""
    if not (global_parameters.evaluate and global_parameters.distribute):
        return None
    if _SPECIAL[0] != len(_MAPPING):
        _special_classes()  # forgets the remembered bases when the classes change
    factors = [a for a in args if a is not ONE]  # the identity, dropped before flatten
    if len(factors) == 1:
        return factors[0]
    if len(factors) == 2:  # flatten's two-argument rules: a number times a sum
        a, b = factors
        if b.is_Rational:
            a, b = b, a
        if a is NEG_ONE and b.is_Add and b.is_commutative:
            # -(x + y): flatten distributes, Add(*[_keep_coeff(-1, t) for t in b.args]),
            # _keep_coeff(-1, t) being -t
            return construct(Add, [-t for t in b.args])
        if a.is_Rational and b.as_coeff_Mul()[1].is_Add:
            return None
    coeff, rest, bases = None, [], set()
    for a in factors:
        if a.is_Mul and a.is_commutative:
            factors.extend(a.args)  # flatten's own step: a product's factors join the rest
            continue
        if a.is_Number:
            if not a.is_Rational or a is ZERO:
                return None
            coeff = a if coeff is None else coeff * a
            continue
        b = _BASE.get(a, _UNSEEN)
        if b is _UNSEEN:
            b = _BASE[a] = _factor_base(a)
        if b is None or b in bases:
            return None
        bases.add(b)
        rest.append(a)
    if coeff is not None and (coeff is ONE or coeff is ZERO):
        return None  # numbers that cancel: flatten's own business
    if coeff is not None and len(rest) == 1 and rest[0].is_Add:
        return None
    return _node(Mul, coeff, rest, ONE)


def _node(func: type, coeff, rest: list, identity: sp.Expr) -> sp.Expr:
    """The commutative sum or product (``func``) of ``coeff`` (a rational or None) and
    ``rest``, as Add/Mul.flatten leaves it when it only sorts: ``rest`` in
    ``Basic.compare``'s order (``_addsort``/``_mulsort``), the number first; one argument
    is itself, none the identity."""
    if len(rest) > 1:
        rest = compare_sorted(rest)
    if coeff is not None:
        rest.insert(0, coeff)
    if len(rest) < 2:
        return rest[0] if rest else identity
    return func._from_args(rest, True)


# ---- Basic.compare as a sort key -----------------------------------------------------------
def compare_sorted(items: list) -> list:
    """``sorted(items, key=cmp_to_key(Basic.compare))`` (SymPy's ``_addsort``/``_mulsort``
    order), the same list: by :func:`compare_key` when every item has one (a key per node,
    remembered, instead of a recursive ``Basic.compare`` per comparison), else by
    ``Basic.compare`` itself."""
    keys = [compare_key(a) for a in items]
    if None not in keys:
        try:
            order = sorted(range(len(items)), key=keys.__getitem__)
        except TypeError:  # keys of two shapes met: Basic.compare decides
            pass
        else:
            return [items[i] for i in order]
    return sorted(items, key=_args_sortkey)


#: expression -> :func:`compare_key` (None: it has none)
_CKEY: dict = {}
#: class -> its part of the key (None: a class whose name another class has too)
_CLASS_KEY: dict[type, tuple | None] = {}
_CLASS_NAMES: dict[str, type] = {}


def compare_key(e: sp.Basic) -> tuple | None:
    """A key whose order is ``Basic.compare``'s (SymPy 1.14: the class by
    ``ordering_of_classes``, known names by position before the others by name; then the
    length of ``_hashable_content()``; then its items in turn, a node's by its key, a
    number's or name's as Python orders them), for the nodes where every item of the
    hashable content is a node (sums, products, powers, function applications) or every
    one a plain value (symbols, rationals, named constants); None for any other node (a
    Float, a frozenset in the content, two classes of one name), and for a node holding
    one. Remembered per node."""
    try:
        return _CKEY[e]
    except KeyError:
        pass
    kind = type(e)
    try:
        head = _CLASS_KEY[kind]
    except KeyError:
        head = _class_key(kind)
    out = None
    if head is not None and not e.is_Float:
        content = e._hashable_content()
        if all(isinstance(c, sp.Basic) for c in content):
            parts = [compare_key(c) for c in content]
            if None not in parts:
                out = (head, len(content), tuple(parts))
        elif all(isinstance(c, _PLAIN_VALUES) for c in content):
            out = (head, len(content), content)
    _CKEY[e] = out
    return out


#: the plain values of a symbol's, a number's hashable content (names, integers, and the
#: (assumption, value) pairs of a symbol)
_PLAIN_VALUES = (str, int, tuple)


def _class_key(kind: type) -> tuple | None:
    """A class's place in ``Basic.compare`` (``_cmp_name``): (its index in
    ``ordering_of_classes``, "") or (past the end, its name); None, and None for the other
    class too, when two classes have one name (``_cmp_name`` ties them)."""
    from sympy.core.basic import ordering_of_classes

    name = kind.__name__
    other = _CLASS_NAMES.setdefault(name, kind)
    if other is not kind:
        _CLASS_KEY[kind] = _CLASS_KEY[other] = None
        _CKEY.clear()  # keys formed with the other class's head
        return None
    try:
        head = (ordering_of_classes.index(name), "")
    except ValueError:
        head = (len(ordering_of_classes) + 1, name)
    _CLASS_KEY[kind] = head
    return head
