"""Derived conditions checked on both sides, issue 8's rules on them, and the centre manifold.

* every reported condition agrees with the claim's truth (the minimum over states of a sign
  claim; e = 0 an equilibrium with Hurwitz J(0) for a stability claim) at 200 seeded points
  on each side, and a wrong condition does not;
* a condition that only excludes a null set (k_x*omega_r**2 > 0) is degenerate, never stated;
* the centre-manifold step on systems whose answer is known analytically, and on Kanayama's
  law at v_r = 0 (phi~ constant: not asymptotic).
"""

from __future__ import annotations

import pytest
import sympy as sp

from derive.algebra import symbols as s
from derive.checker.checker import Checker, special_relations
from derive.checker.stability_claims import _field, hurwitz_checked
from derive.model.control import derive_control
from derive.pipeline.main import SEED
from derive.proof.centre import centre_manifold
from derive.proof.claimfile import paper_claims, parse_claims_text
from derive.proof.compare import CONDITION_POINTS, sample_points
from derive.proof.definite import checked_condition, two_sided

x, y, w = sp.symbols("x y w", real=True)


@pytest.mark.parametrize(
    ("f", "status"),
    [
        ([-(x**3), -y], "asymptotic"),  # x' = -x^3 on the centre direction
        ([x**3, -y], "unstable"),
        ([0 * x, -y], "not asymptotic"),  # x' = 0: a line of equilibria
        ([x**2, -y], "unstable"),  # even order: one side grows
        ([x * y, -y - x**2], "asymptotic"),  # h(x) = -x^2: reduced x' = -x^3
        ([x * y, -y + x**2], "unstable"),  # h(x) = x^2: reduced x' = +x^3
        ([-y - x * (x**2 + y**2), x - y * (x**2 + y**2), -w], "asymptotic"),  # r' = -r^3
        ([-y + x * (x**2 + y**2), x + y * (x**2 + y**2), -w], "unstable"),  # r' = +r^3
        ([-y, x, -w], "not asymptotic"),  # a linear centre
    ],
)
def test_centre_manifold_known_answers(f, status):
    state = [x, y] if len(f) == 2 else [x, y, w]
    assert centre_manifold(sp.Matrix(f), state).status == status


@pytest.fixture(scope="module")
def checker(model):
    return Checker(model, derive_control(), SEED)


def _loop(checker, text: str):
    cf = parse_claims_text(text, "test.toml")
    entry = cf.claims[0]
    return entry, cf, checker.loop(entry, checker._defs(cf))


KANAYAMA_AXLE = '[[claim]]\nid = "k"\nkind = "stability"\nlaw = "kanayama"\npoint = "axle"\n'


def test_centre_manifold_on_kanayama_at_rest(checker):
    """At v_r = 0 Kanayama's law leaves phi~ alone (phi~' = 0): not asymptotic."""
    _, _, loop = _loop(checker, KANAYAMA_AXLE)
    f, state, _, _ = _field(loop)
    at = {s.v_r: 0, s.omega_r: sp.Rational(1, 2), s.k_x: 1, s.k_y: 2, s.k_phi: 1}
    assert centre_manifold(f.subs(at), list(state)).status == "not asymptotic"
    at[s.v_r] = 1  # moving: exponentially stable, the step has nothing to reduce
    assert centre_manifold(f.subs(at), list(state)).status == "asymptotic"


def test_degenerate_condition_is_reduced(checker):
    """Law (14) without a W: Routh-Hurwitz gives k_x*omega_r**2 > 0, which only excludes
    omega_r = 0; the centre manifold decides there (asymptotic), and no condition is stated."""
    text = (
        '[[claim]]\nid = "p"\nkind = "stability"\npoint = "axle"\n'
        'law = ["k_x*e_x + v_r*cos(e_phi)", "omega_r + k_1*v_r*e_y"]\n'
    )
    entry, cf, _ = _loop(checker, text)
    claim = checker.check(entry, cf, {})
    assert (claim.status, claim.condition) == ("holds", ""), claim.note
    assert "excludes only omega_r = 0" in claim.note
    assert "first Lyapunov coefficient" in claim.note
    # the condition itself is degenerate: no admissible point where it fails
    f, state, _, _ = _field(_loop(checker, text)[2])
    agreement = hurwitz_checked(f, state, [s.k_x * s.omega_r**2], SEED, "t", per_side=20)
    assert agreement.degenerate and not agreement.ok(0.99)


@pytest.fixture(scope="module")
def composite(checker):
    """-(d/dt)(W + 1/2 z^T Mbar z) under the composite law tracking C_c (>= 0 is the claim)."""
    cf = paper_claims()
    entry = next(c for c in cf.claims if c.id == "composite.com")
    q = checker.derived(entry, checker.loop(entry, checker._defs(cf)), None)[0, 0]
    return -q


def test_sign_condition_two_sided(composite):
    """d = 0 and v_r >= 0 is the condition (100 %, 200 points a side); v_r >= 0 alone, or
    d = 0 alone, is not (the other half of its off side, or its on side, disagrees)."""
    expr = composite
    syms = {t.name: t for t in expr.free_symbols}
    right = special_relations("d = 0 and v_r >= 0", expr)
    got = checked_condition(expr, right, sample_points, SEED, "t", CONDITION_POINTS)
    assert (got.on, got.off, got.fraction) == (200, 200, 1.0)
    for wrong in ([sp.Ge(syms["v_r"], 0)], [sp.Eq(syms["d"], 0, evaluate=False)]):
        got = checked_condition(expr, wrong, sample_points, SEED, "t", CONDITION_POINTS)
        assert got.points == 400 and got.fraction < 0.9, wrong


def test_stability_condition_two_sided(checker):
    """Kanayama's law tracking C_c: d = 0 agrees with the eigenvalues; a wrong condition
    (k_phi > 1, which has nothing to do with it) agrees at about half the points."""
    _, _, loop = _loop(checker, KANAYAMA_AXLE.replace('"axle"', '"com"'))
    f, state, _, _ = _field(loop)
    right = hurwitz_checked(f, state, [sp.Eq(s.d, 0, evaluate=False)], SEED, "t")
    assert (right.on, right.off, right.fraction) == (200, 200, 1.0)
    wrong = hurwitz_checked(f, state, [s.k_phi - 1], SEED, "t")
    assert wrong.points == 400 and wrong.fraction < 0.8


def test_two_sided_skips_ambiguous_points():
    """Points where the truth is numerically ambiguous (None) are not counted; a condition
    with too few points on a side is degenerate."""
    a = sp.Symbol("a", positive=True)

    def draw(batch, n):
        return sample_points([a], SEED, f"t{batch}", n)

    got = two_sided([a - 1], draw, lambda p: None if abs(p[a] - 1) < 0.1 else p[a] > 1, 50)
    assert (got.on, got.off, got.fraction) == (50, 50, 1.0)
    thin = two_sided([a - 1.99], draw, lambda p: p[a] > 1.99, 50)
    assert thin.degenerate  # a > 1.99 holds on < 1 % of [0.2, 2]


def test_no_degenerate_condition_under_a_mutant(checker):
    """A wrong W (a term of (15) flipped) leaves LaSalle nothing at omega_r = 0; before, prop2
    then read 'd = 0 and k_x*omega_r**2 > 0'. Now the degenerate part is decided by the
    centre manifold at omega_r = 0 and only d = 0 is stated."""
    from derive.checker.mutation import apply, mutants_of, owners

    cf = paper_claims()
    eq15 = next(c for c in cf.claims if c.id == "eq15")
    flip = next(m for m in mutants_of(eq15, cf, owners(cf)) if m.operator == "flip")
    mcf, _ = apply(cf, flip)
    prop2 = next(c for c in mcf.claims if c.id == "prop2")
    claim = checker.check(prop2, mcf, {})
    assert claim.condition == "d = 0 (local, v_r > 0)", claim.note
    assert "omega_r**2" not in claim.condition
    assert "excludes only omega_r = 0, where the centre manifold" in claim.detail


def test_quadratic_condition_refuses_degenerate_minors():
    """A minor that is >= 0 only where it vanishes (-k_x*omega_r**2 >= 0 forces omega_r = 0)
    is no condition: the claim fails with its counterexample; a real gain condition stays."""
    from derive.proof.definite import quadratic_condition

    assert quadratic_condition(-s.k_x * s.omega_r**2 * s.ex**2) is None
    cond = quadratic_condition(s.k_x * s.ex**2 - s.ex * s.z_v + s.K_1 * s.z_v**2)
    assert [str(c) for c in cond] == ["4*K_1*k_x >= 1"]


def test_named_values_on_the_imaginary_axis_use_the_centre_manifold(checker):
    """Law (14) on a straight line (omega_r = 0) without a W: J(0) has +-i*sqrt(2) and no
    curve of equilibria; the first Lyapunov coefficient (< 0) says asymptotic: holds."""
    text = (
        '[[claim]]\nid = "p"\nkind = "stability"\npoint = "axle"\n'
        'law = ["k_x*e_x + v_r*cos(e_phi)", "omega_r + k_1*v_r*e_y"]\n'
        "values = {v_r = 1, omega_r = 0, k_x = 1, k_1 = 2}\n"
    )
    entry, cf, _ = _loop(checker, text)
    claim = checker.check(entry, cf, {})
    assert claim.status == "holds", claim.note
    assert "asymptotically, not exponentially, stable" in claim.note
    assert "first Lyapunov coefficient l_1 = -0.995" in claim.note


@pytest.mark.parametrize("change", ["swap 'e_x' -> 'e_y'", "swap 'v_r' -> 'omega_r'"])
def test_prop2_line_under_eq14_mutants_never_stops(checker, change):
    """Found by the full mutation run: an unstable branch with no sampled unstable point, and
    a gain map k_1 = k_y*v_r/omega_r at omega_r = 0, stopped prop2.line on an exception."""
    from derive.checker.mutation import apply, mutants_of, owners

    cf = paper_claims()
    eq14 = next(c for c in cf.claims if c.id == "eq14")
    m = next(m for m in mutants_of(eq14, cf, owners(cf)) if m.change == change)
    mcf, me = apply(cf, m)
    done = {"eq14": checker.check(me, mcf, {})}
    line = next(c for c in mcf.claims if c.id == "prop2.line")
    claim = checker.check(line, mcf, done)
    assert not claim.note.startswith("the check stopped"), claim.note
    assert claim.status in ("fails", "undecided")
