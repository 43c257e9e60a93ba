"""The cheap zero proof (derive/algebra/trigpoly.py): sound on identities, silent on non-identities."""

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import derive.model.control as dc
import derive.model.model as dm
from derive.algebra import symbols as s
from derive.algebra.trigpoly import (
    expanded,
    is_laurent_polynomial,
    is_rational_function,
    linear_trig_form,
    linear_trig_simplified,
    monomial_form,
    polynomial_hessian,
    polynomial_simplified,
    provably_zero,
    simplify_once,
    zero_by_trig_polynomials,
)
from derive.model.control import control_for
from derive.model.robot import robot
from derive.model.urdf import import_urdf

URDF = Path(__file__).parent / "data" / "urdf"

x, y, a = sp.symbols("x y a")
pos = sp.Symbol("m", positive=True)


def test_proves_trig_and_rational_identities():
    assert zero_by_trig_polynomials(sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)
    assert zero_by_trig_polynomials(sp.tan(x) * sp.cos(x) - sp.sin(x))
    assert zero_by_trig_polynomials(
        sp.sin(x) ** 4 - sp.cos(x) ** 4 - sp.sin(x) ** 2 + sp.cos(x) ** 2
    )
    assert zero_by_trig_polynomials(1 / (pos + 1) - pos / (pos**2 + pos))
    # compound angles are written in their parts first
    assert zero_by_trig_polynomials(sp.sin(x - y) - sp.sin(x) * sp.cos(y) + sp.sin(y) * sp.cos(x))
    assert zero_by_trig_polynomials(sp.sin(2 * x) - 2 * sp.sin(x) * sp.cos(x))


def test_never_proves_a_nonzero_expression():
    rng = np.random.default_rng(3)
    for expr in (
        sp.sin(x),
        sp.sin(x) ** 2 - sp.cos(x) ** 2,
        sp.Integer(3),
        (x + y) ** 2 - x**2 - y**2,
        sp.sqrt(x) - x,
        sp.sin(x / 2) ** 2 - sp.sin(x) ** 2,
        x / (x * (sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)),  # undefined everywhere
    ):
        assert not zero_by_trig_polynomials(expr), expr
        f = sp.lambdify([x, y], expr)
        with np.errstate(all="ignore"):
            vals = [f(*rng.uniform(0.1, 2, 2)) for _ in range(5)]
        assert not np.allclose(np.nan_to_num(vals, nan=1.0), 0), expr  # the test's premise
    assert not zero_by_trig_polynomials(sp.Float(0.5) * x - x / 3)  # floats: not covered


def test_provably_zero_falls_back_on_simplify():
    half = sp.sin(x / 2) ** 2 - (1 - sp.cos(x)) / 2  # related angles: the cheap proof cannot
    assert not zero_by_trig_polynomials(half)
    assert provably_zero(half)


def test_rational_function():
    assert is_rational_function((x + 1) / (y**2 - a))
    assert not is_rational_function(x + sp.sin(y))
    assert not is_rational_function(sp.sqrt(x))


def _entries(monkeypatch, robot_file) -> dict:
    """Every expression the derivation of ``robot_file``'s model and control laws simplifies
    (the memo of derive.model.model, emptied first), with what it made of each."""
    monkeypatch.setattr(dm, "_SIMPLIFIED", {})
    control_for(dm.model_of(robot() if robot_file is None else robot(robot_file)))
    return dict(dm._SIMPLIFIED)


def _urdf_robot(tmp_path: Path, name: str) -> str:
    text, _ = import_urdf(URDF / f"{name}.urdf")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    "which",
    [None, "fareh_loaded", "burger", pytest.param("pioneer", marks=pytest.mark.slow)],
)
def test_linear_trig_shortcut_is_simplify_on_every_model_entry(monkeypatch, tmp_path, which):
    """The shortcut past trigsimp (linear_trig_simplified) gives sp.simplify's very expression
    (same tree) on every entry the derivation simplifies with it: M, C, A, B, S_W, Mbar, Cbar,
    Vdot and the error dynamics (13) of the paper's robot, fareh_loaded and the test URDFs
    (pioneer: four payloads, 4 s of simplify)."""
    robot_file = _urdf_robot(tmp_path, which) if which in ("burger", "pioneer") else which
    entries = _entries(monkeypatch, robot_file)
    shortcut = {e: out for e, out in entries.items() if linear_trig_simplified(e) is not None}
    assert len(shortcut) >= 8  # the test's premise: the class is met where it matters
    for e, out in shortcut.items():
        assert sp.srepr(out) == sp.srepr(sp.simplify(linear_trig_form(e))), e


def test_linear_trig_shortcut_refuses_what_trigsimp_rewrites():
    """Outside its class the shortcut says None (sp.simplify then runs): trigsimp joins
    a cos + a sin into sqrt(2) a sin(x + pi/4) and sin x cos y + cos x sin y into sin(x + y)."""
    b = sp.Symbol("b")
    assert sp.simplify(a * sp.cos(x) + a * sp.sin(x)) != a * sp.cos(x) + a * sp.sin(x)
    assert linear_trig_simplified(a * sp.cos(x) + a * sp.sin(x)) is None
    assert linear_trig_simplified(3 * a * sp.cos(x) - a * sp.sin(x)) is None
    assert linear_trig_simplified(sp.sin(x) * sp.cos(y) + sp.cos(x) * sp.sin(y)) is None
    assert linear_trig_simplified(sp.sqrt(3) * a * sp.cos(x) + a * sp.sin(x)) is None
    assert linear_trig_simplified(sp.sin(x) ** 2) is None  # not linear
    assert linear_trig_simplified(a / sp.cos(x)) is None  # a trig denominator
    assert linear_trig_simplified(sp.sin(2 * x) * b) is None  # sin 2x = 2 sin x cos x
    # inside: the form simplify gives, the sign pulled out of an all-negative sum
    e = -a * b * sp.sin(x) - a * y * sp.cos(x)
    assert linear_trig_simplified(e) == sp.simplify(e) == -a * (b * sp.sin(x) + y * sp.cos(x))


@pytest.mark.parametrize("which", [None, "fareh_loaded", "burger"])
def test_monomial_form_is_simplify_on_every_model_entry(monkeypatch, tmp_path, which):
    """Where the model's entry comes down to one term (monomial_form), that term is
    sp.simplify's very expression (same tree): M, C, A, B, S_W, Mbar, Cbar, Vdot and the
    error dynamics (13) of the paper's robot, fareh_loaded and the Burger-like URDF."""
    robot_file = _urdf_robot(tmp_path, which) if which == "burger" else which
    entries = _entries(monkeypatch, robot_file)
    terms = {e: monomial_form(e) for e in entries}
    terms = {e: t for e, t in terms.items() if t is not None}
    assert len(terms) >= 10  # the test's premise: most entries are one term
    for e, term in terms.items():
        assert sp.srepr(entries[e]) == sp.srepr(term) == sp.srepr(sp.simplify(e)), e


def test_monomial_form_is_simplify_on_random_terms():
    """Seeded random single terms (rational coefficient, integer powers of positive and of
    plain symbols, at most one sine or cosine), also hidden in sums that cancel to them:
    monomial_form is sp.simplify's expression; a sum, a product of two trig functions, a
    trig denominator or another atom is not its class."""
    rng = np.random.default_rng(11)
    syms = [pos, a, y, sp.Symbol("L", positive=True), sp.Symbol("r", positive=True)]
    for _ in range(12):
        c = sp.Rational(int(rng.integers(-9, 10)) or 1, int(rng.integers(1, 7)))
        term = c * sp.Mul(*(s ** int(rng.integers(-2, 3)) for s in syms))
        trig = int(rng.integers(0, 3))
        term *= (sp.Integer(1), sp.sin(x), sp.cos(x))[trig]
        for e in (term, term + a * sp.sin(x) ** 2 + a * sp.cos(x) ** 2 - a):
            assert sp.srepr(monomial_form(e)) == sp.srepr(sp.simplify(e)), e
    A, B = sp.symbols("A B", commutative=False)
    for e in (a + y, a * sp.sin(x) * sp.cos(x), a / sp.cos(x), sp.sqrt(3) * a, sp.sin(x) ** 2, 0):
        assert monomial_form(e) is None, e
    assert monomial_form(A * B) is None


def _stand_in(e: sp.Expr) -> sp.Expr:
    """``e`` with sin u, cos u of symbols as linear_trig_simplified's stand-ins."""
    from derive.algebra.trigpoly import _COS, _SIN

    return e.xreplace(
        {t: (_SIN if isinstance(t, sp.sin) else _COS)(*t.args) for t in e.atoms(sp.sin, sp.cos)}
    )


@pytest.mark.parametrize("which", [None, "fareh_loaded", "burger"])
def test_polynomial_simplified_is_simplify_on_every_model_entry(monkeypatch, tmp_path, which):
    """Where a model entry, its linear trig form or that form with the stand-ins for sin and
    cos is a polynomial of polynomial_simplified's class, its result is sp.simplify's very
    expression (same tree), and the memo's entry is what the derivation made of it."""
    robot_file = _urdf_robot(tmp_path, which) if which == "burger" else which
    entries = _entries(monkeypatch, robot_file)
    seen = 0
    for e in entries:
        linear = linear_trig_form(e)
        for c in {e, linear, _stand_in(linear)} if linear is not None else {e}:
            quick = polynomial_simplified(c)
            if quick is not None:
                seen += 1
                assert sp.srepr(quick) == sp.srepr(sp.simplify(c)), c
    assert seen >= 6  # the test's premise: the class is met


def test_polynomial_simplified_is_simplify_on_random_polynomials():
    """Seeded random expanded polynomials (integer coefficients; real, positive, integer
    and plain symbols, undefined functions, a common monomial factor or none):
    polynomial_simplified is sp.simplify's expression wherever it answers, also where the
    factored form counts more operations (simplify keeps the sum) and with the sign inside;
    rational coefficients, a common divisor, negative powers, sums inside, sines: None."""
    from derive.algebra.trigpoly import _SIN

    rng = np.random.default_rng(7)
    b, c = sp.symbols("b c", real=True)
    n, q = sp.Symbol("n", integer=True), sp.Symbol("q")
    atoms = [b, c, pos, q, n, _SIN(b), sp.Function("f")(c, q)]
    answered = 0
    for _ in range(40):
        common = sp.Mul(*(atoms[i] for i in rng.integers(0, len(atoms), rng.integers(0, 3))))
        terms = []
        for _ in range(int(rng.integers(2, 5))):
            k = int(rng.choice([1, 1, -1, 2, -2, 3]))
            powers = [atoms[i] ** int(rng.integers(1, 4)) for i in rng.integers(0, 7, 2)]
            terms.append(k * sp.Mul(*powers[: int(rng.integers(0, 3))]))
        e = sp.expand(common * sp.Add(*terms))
        quick = polynomial_simplified(e)
        if quick is not None:
            answered += 1
            assert sp.srepr(quick) == sp.srepr(sp.simplify(e)), e
    assert answered >= 20  # the test's premise
    kept = 2 * c**4 * pos**2 * b**2 - c  # c (2 c^3 ...  - 1) counts one operation more
    assert polynomial_simplified(kept) == kept == sp.simplify(kept)
    inside = -b * c - b * q
    assert sp.srepr(polynomial_simplified(inside)) == sp.srepr(sp.simplify(inside))
    assert polynomial_simplified(inside) == b * (-c - q)
    for e in (b / 2 + c, 2 * b + 4 * c, b + 1 / c, b * (c + 1) + q, sp.sin(b) + c, b, 0):
        assert polynomial_simplified(sp.sympify(e)) is None, e
    assert simplify_once(b * c + b * q) == sp.simplify(b * c + b * q)
    # k m / P: a monomial over a positive polynomial without a common atom
    for _ in range(25):
        k = int(rng.choice([1, -1, 2, -3]))
        num = k * sp.Mul(*(atoms[i] ** int(rng.integers(1, 3)) for i in rng.integers(0, 7, 2)))
        den = sp.Add(*(int(rng.integers(1, 4)) * atoms[i] for i in rng.integers(0, 7, 3)), 1)
        e = num / den
        quick = polynomial_simplified(e)
        if quick is not None:
            answered += 1
            assert sp.srepr(quick) == sp.srepr(sp.simplify(e)), e
    # P / m: a polynomial without a common atom over a monomial (expanded where shorter)
    for _ in range(25):
        top = sp.Add(
            *(
                int(rng.choice([1, -1, 2])) * atoms[i] * atoms[j]
                for i, j in rng.integers(0, 7, (3, 2))
            ),
            1,
        )
        e = top / sp.Mul(*(atoms[i] ** int(rng.integers(1, 3)) for i in rng.integers(0, 7, 2)))
        quick = polynomial_simplified(e)
        if quick is not None:
            answered += 1
            assert sp.srepr(quick) == sp.srepr(sp.simplify(e)), e
    assert answered >= 60
    for e in (b / (-c - q), b / (2 * c + 2 * q), b / (c * q + c), b / ((c + q) * (b + 1))):
        assert polynomial_simplified(e) is None, e


@pytest.mark.parametrize("which", ["fareh_loaded", "burger"])
def test_determinant_is_expanded_sympy_det_on_the_payload_models(tmp_path, which):
    """Vdot's denominator: a d - b c, expanded, is expanded(Mbar.det()) tree for tree on
    Mbar of fareh_loaded (payload and wheel spin) and the Burger-like URDF (payloads)."""
    robot_file = _urdf_robot(tmp_path, which) if which == "burger" else which
    Mbar = dm.model_of(robot(robot_file)).Mbar
    assert all(is_laurent_polynomial(e) for e in Mbar)  # the test's premise
    assert sp.srepr(expanded(dm._determinant(Mbar))) == sp.srepr(expanded(Mbar.det()))
    m3 = sp.Matrix(3, 3, list(sp.symbols("a:i")))
    assert dm._determinant(m3) == m3.det()  # not 2 x 2: SymPy's det
    assert (
        dm._determinant(sp.Matrix([[1 / (x + 1), a], [a, x]]))
        == sp.Matrix([[1 / (x + 1), a], [a, x]]).det()
    )  # a sum in a denominator: SymPy's det
    assert not is_laurent_polynomial(1 / (x + 1)) and is_laurent_polynomial(x / a**2 + 1)


@pytest.mark.parametrize("which", [None, "fareh_loaded"])
def test_polynomial_hessian_is_sympy_hessian_on_the_kinetic_energies(which):
    """The ring Hessian is sp.hessian's very matrix (same trees) on T(q, qdot) of the paper's
    robot and of fareh_loaded (a payload), and on fareh_loaded's T_f with the wheel spins
    (expanded, as full_model passes it, against sp.hessian of T_f as written); a T that is
    not an expanded polynomial is refused."""
    rb = robot() if which is None else robot(which)
    T = dm.kinetic_energy(rb.payloads)
    cases = [(T, list(dm.s.qdot))]
    if rb.spin is not None:
        Tf = T + rb.spin * (dm.s.thetadot_R**2 + dm.s.thetadot_L**2) / 2
        qf = [*dm.s.qdot, dm.s.thetadot_R, dm.s.thetadot_L]
        assert polynomial_hessian(Tf, qf) is None  # a product (I_w times a sum): refused
        cases.append((Tf, qf))
    for t, q in cases:
        ring_hessian = polynomial_hessian(expanded(t), q)
        assert ring_hessian is not None
        assert [sp.srepr(e) for e in ring_hessian] == [sp.srepr(e) for e in sp.hessian(t, q)]
    assert polynomial_hessian(x**2 / y, [x]) is None  # a negative power
    assert polynomial_hessian(sp.exp(x) * y**2, [y]) is None  # another function


def test_expanded_is_sympy_expand_on_the_control_laws(monkeypatch, model):
    """The ring expansion gives sp.expand's very expression on every expansion of the
    paper's control laws and the Lyapunov rate along its loop (products of sums that
    cancel to a few terms)."""
    seen = []

    def recording(e):
        seen.append(e)
        return expanded(e)

    monkeypatch.setattr(dc, "expanded", recording)
    ctrl = control_for(model)
    dc.lyapunov_derivative_combined(ctrl, ctrl.tau_bar_at, model)
    assert len(seen) >= 5 and max(sp.count_ops(e) for e in seen) > 100
    for e in seen:
        assert sp.srepr(expanded(e)) == sp.srepr(sp.expand(e))


def test_expanded_outside_its_class_is_sympy_expand():
    b = sp.Symbol("b")
    for e in (
        (x + 1) ** 2 / (x + y),  # a sum in a denominator: sp.expand expands it too
        sp.sin(x + y) * (x + 1),  # a compound angle
        sp.sqrt(x) * (x + 1) ** 2,
        sp.Float(0.5) * (x + b) ** 2,
        (x - 1 / x) ** 3 * sp.cos(y) ** -2 + b,
    ):
        assert sp.srepr(expanded(e)) == sp.srepr(sp.expand(e)), e


def _two_expansions(rate: sp.Expr, at: sp.Expr) -> sp.Expr:
    """What combined_rates computed before expanded_at: expand, put s.a in, expand."""
    return expanded(expanded(rate).xreplace({s.a: at}))


@pytest.mark.parametrize("seed", range(4))
def test_expanded_at_is_the_two_expansions(seed):
    """derive.model.control.expanded_at (s.a put in, then one expansion) is the expansion,
    s.a put in and the expansion again, expression for expression: on seeded products of
    sums in s.a, sin and cos of s.a and of phi, d and 1/d, for a = 0 and a = d; and where
    s.a is in a denominator (the two expansions themselves)."""
    rng = np.random.default_rng(900 + seed)
    atoms = [s.a, s.d, s.phi, sp.sin(s.a), sp.cos(s.a), sp.sin(s.phi), sp.cos(s.phi), 1 / s.d]
    atoms += [s.v, 1 / sp.cos(s.phi)]
    for _ in range(6):
        factors = []
        for _ in range(int(rng.integers(2, 4))):
            picks = rng.choice(len(atoms), size=int(rng.integers(2, 5)))
            factors.append(sp.Add(*[int(rng.integers(-3, 4)) * atoms[i] ** 2 for i in picks]))
        rate = sp.Mul(*factors) + sp.Mul(*factors[:2])
        for at in (sp.S.Zero, s.d):
            assert sp.srepr(dc.expanded_at(rate, at)) == sp.srepr(_two_expansions(rate, at))
    over_a = rate + s.v / s.a  # s.a in a denominator: not put in before expanding
    assert sp.srepr(dc.expanded_at(over_a, s.d)) == sp.srepr(_two_expansions(over_a, s.d))


def test_combined_rates_are_the_two_expansions(model):
    """The paper's four rates d/dt (W + Vz), by expanded_at, are the two expansions'."""
    ctrl = control_for(model)
    laws = dict(zip(dc.COMPOSITE_LAWS, (ctrl.tau_bar_at, ctrl.tau_bar_comp_at), strict=True))
    rates = dc.combined_rates(ctrl, model)
    for law in dc.COMPOSITE_LAWS:
        for point, at in dc.POINTS:
            rate = dc._combined_rate(ctrl, laws[law].xreplace({s.a: at}), model)
            assert sp.srepr(rates[law, point]) == sp.srepr(_two_expansions(rate, at))
