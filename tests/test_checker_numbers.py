"""Issue 30, the mutation run's leftovers: checks that stopped or ran into their limit decide
with numbers, each confirmed here by plain numpy at the point the checker names (hand-written
claims of the same kinds as the mutants that stopped: a sqrt of a negative number near 0, a
term that is 0 as spelled, a cross term that wins only far from 0)."""

from __future__ import annotations

import cmath
import math
import time

import numpy as np
import pytest
import sympy as sp

from derive.process.timelimit import TimeLimit, inner_limit, time_limit
from derive.proof.compare import check_positive_definite, check_positive_function

ex, ey = sp.symbols("e_x e_y", real=True)
ephi = sp.Symbol("e_phi", real=True)
k = sp.Symbol("k_y", positive=True)
X = [ex, ey, ephi]


def _w(point: dict[str, float], fn) -> complex:
    return fn(point["e_x"], point["e_y"], point["e_phi"], point.get("k_y", 1.0))


def test_a_w_that_is_not_real_near_0_fails_at_a_named_point():
    """(e_x^2 + e_y^2)/(1 + sqrt(e_x^2 + e_y^2 - 1)) + (1 - cos e_phi)/k_y: W(0) = 0 but W is
    complex wherever e_x^2 + e_y^2 < 1 (the mutant whose check stopped on a TypeError). It
    fails, at a point where cmath's value has an imaginary part."""
    W = (ex**2 + ey**2) / (1 + sp.sqrt(ex**2 + ey**2 - 1)) + (1 - sp.cos(ephi)) / k
    claim = check_positive_function("t", "", W, X, seed=3)
    assert claim.status == "fails" and "not real" in claim.note, claim.note

    def hand(x, y, p, ky):
        return (x * x + y * y) / (1 + cmath.sqrt(x * x + y * y - 1)) + (1 - math.cos(p)) / ky

    assert abs(_w(claim.counterexample, hand).imag) > 1e-6


def test_a_matrix_with_a_complex_entry_fails_and_an_undefined_one_is_undecided():
    """A matrix entry sqrt(-1 - k_y^2) (complex for every k_y) is evidence, not a TypeError;
    an entry that is 0/0 is no 'not symmetric' but undefined."""
    M = sp.Matrix([[1, sp.sqrt(-1 - k**2)], [sp.sqrt(-1 - k**2), 1]])
    claim = check_positive_definite("t", "", {"M": M}, seed=1)
    assert claim.status == "fails" and "not real" in claim.note, claim.note
    assert cmath.sqrt(-1 - claim.counterexample["k_y"] ** 2).imag != 0
    undefined = check_positive_definite("t", "", {"H": sp.Matrix([[sp.nan, 0], [0, 1]])})
    assert undefined.status == "undecided" and "undefined" in undefined.note


def test_a_term_that_is_0_as_spelled_is_no_witness_and_takes_no_time():
    """W = (e_x^2 + e_y^2)/2 + (1 - cos(e_phi/2)^2 - sin(e_phi/2)^2)/k_y is 0 along the e_phi
    axis (spelling.W3 with a term flipped: its check ran past 60 s in a series). It fails
    quickly, at a point x != 0 where numpy's W is 0."""
    W = (ex**2 + ey**2) / 2 + (1 - sp.cos(ephi / 2) ** 2 - sp.sin(ephi / 2) ** 2) / k
    t0 = time.process_time()
    claim = check_positive_function("t", "", W, X, seed=3)
    assert time.process_time() - t0 < 10
    assert claim.status == "fails", claim.note
    p = claim.counterexample

    def hand(x, y, f, ky):
        return (x * x + y * y) / 2 + (1 - math.cos(f / 2) ** 2 - math.sin(f / 2) ** 2) / ky

    assert any(p[n] != 0 for n in ("e_x", "e_y", "e_phi"))
    assert abs(_w(p, hand)) < 1e-9


def test_a_cross_term_that_wins_far_from_0_is_found():
    """sqrt(1 + e_x^2 + e_y^2) - 1 + e_x e_y/10 + (1 - cos e_phi)/k_y has a positive definite
    Hessian at 0 but is negative where e_x = -e_y is beyond about 14: W >= 0 is false, and
    the checker names a point where numpy's W < 0 (it read undecided)."""
    W = sp.sqrt(1 + ex**2 + ey**2) - 1 + ex * ey / 10 + (1 - sp.cos(ephi)) / k
    claim = check_positive_function("t", "", W, X, seed=3)
    assert claim.status == "fails", claim.note

    def hand(x, y, f, ky):
        return math.sqrt(1 + x * x + y * y) - 1 + x * y / 10 + (1 - math.cos(f)) / ky

    assert _w(claim.counterexample, hand).real < 0
    # the independent side: along e_x = -e_y the sign changes between 10 and 20
    t = np.array([10.0, 20.0])
    assert np.sign(np.sqrt(1 + 2 * t**2) - 1 - t**2 / 10).tolist() == [1.0, -1.0]


def _spin(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_an_inner_limit_ends_its_step_and_the_outer_limit_goes_on():
    """A step's own CPU limit (LaSalle at values inside a check) ends the step, not the
    check; the check's limit still holds after it, less the time spent."""
    with pytest.raises(TimeLimit) as outer:
        with time_limit(1.0, cpu=True):
            t0 = time.process_time()
            with pytest.raises(TimeLimit):
                with inner_limit(0.2):
                    _spin(5)
            assert time.process_time() - t0 < 0.9
            _spin(5)  # the outer limit fires in here
    assert outer.value.seconds == 1.0
    assert time.process_time() - t0 < 2.5


def _stability_of(model, path: str, old: str, new: str, claim_id: str):
    """A second source's stability claim with its law edited (``old`` -> ``new`` in its
    [define]), checked alone by the checker."""
    from pathlib import Path

    from derive.checker.checker import Checker
    from derive.model.control import derive_control
    from derive.pipeline.main import SEED
    from derive.proof.claimfile import parse_claims_text

    text = Path(path).read_text()
    assert old in text
    cf = parse_claims_text(text.replace(old, new, 1), path)
    entry = next(c for c in cf.claims if c.id == claim_id)
    return Checker(model, derive_control(), SEED).check(entry, cf, {})


def test_a_law_not_real_near_0_fails_its_stability_claim_with_that_reason(model):
    """Lee et al.'s law with sqrt(-1 + e_x^2 + e_y^2) (the mutation run's '1' flipped: the
    check stopped on a LinAlgError): it fails, naming a Jacobian entry that is not real, and
    cmath finds the law complex at every small error."""
    old = "k_x*e_x/sqrt(1 + e_x**2 + e_y**2)"
    new = "k_x*e_x/sqrt(-1 + e_x**2 + e_y**2)"
    claim = _stability_of(model, "derive/claims/lee2001.toml", old, new, "lee.stability")
    assert claim.status == "fails" and "not real near e = 0" in claim.note, claim.note
    rng = np.random.default_rng(5)
    for ex_, ey_ in rng.uniform(-0.5, 0.5, (20, 2)):
        v = 1.0 * math.cos(0.1) + 2.0 * ex_ / cmath.sqrt(-1 + ex_**2 + ey_**2)
        assert abs(v.imag) > 1e-3


def test_a_law_with_an_unbounded_slope_at_0_fails_its_stability_claim_with_that_reason(model):
    """Samson's law with sin(phi)/e_phi, phi the heading (a parameter here: the mutation
    run's swap; the check stopped on a ValueError): d(e_phi')/d(e_y) has no value at e = 0,
    and numpy's finite-difference slope of k_y v_r e_y sin(phi)/e_phi in e_y grows as
    1/e_phi."""
    old = "k_y*v_r*e_y*sin(e_phi)/e_phi"
    new = "k_y*v_r*e_y*sin(phi)/e_phi"
    claim = _stability_of(model, "derive/claims/samson.toml", old, new, "samson.stability")
    assert claim.status == "fails" and "not differentiable at e = 0" in claim.note, claim.note

    def slope(e_phi: float, h: float = 1e-6) -> float:
        term = lambda e_y: 2.0 * 1.0 * e_y * math.sin(0.7) / e_phi  # noqa: E731
        return (term(h) - term(-h)) / (2 * h)

    assert abs(slope(1e-5) / slope(1e-2)) > 500
