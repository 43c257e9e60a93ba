"""Certified level sets (issue 29): the interval evaluator encloses the loop's functions,
a level set holding a second equilibrium is not certified, and a certificate is
re-verified by a second interval library and by sampling and simulation."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from wmr_sym.run.sim import prepare
from wmr_sym.studies.certify import LoopProblem, certify, equilibria, recheck
from wmr_sym.studies.interval import IntervalFunction
from wmr_sym.studies.lyapunov import Box, ClosedLoopLyapunov


@pytest.fixture(scope="module")
def paper():
    return prepare("paper")


@pytest.fixture(scope="module")
def axle(paper):
    """Kanayama's law at the axle, no limit: the kinematic loop's W and its certificate."""
    L = ClosedLoopLyapunov("kanayama", paper, paper.p[4], 0.0)
    box = Box(12.0, 3.0, 8.0)
    sampled = L.levels(box, 4000, 0, which=("W",))["W"]
    return L, box, sampled, certify(L, "W", sampled.c, box.half_widths)


def test_interval_evaluation_encloses_the_saturated_loop(paper):
    """Under 20 N m and 27 rad/s (fmin, fmax, fabs, sign in the graph), the enclosure of
    (W + Vz, its rate, the field) over random boxes holds the values at random points of
    each box, in numpy's intervals and in mpmath's."""
    L = ClosedLoopLyapunov("composite", paper, 0.0, 20.0, 27.0)
    S = L.sym
    f = ca.Function("f", [S["x"]], [ca.vertcat(S["Wc"], S["Wcdot"], S["F"])])
    I = IntervalFunction(f)
    rng = np.random.default_rng(4)
    mid = rng.uniform(-1, 1, (200, 5)) * np.array([2.0, 2.0, 3.0, 2.0, 10.0])
    half = rng.uniform(0, 1, (200, 5)) * np.array([0.3, 0.3, 0.5, 0.5, 3.0])
    lo, hi = mid - half, mid + half
    ((elo, ehi),) = I(lo, hi)
    assert np.all(np.isfinite(elo)) and np.any(ehi - elo > 0)
    pts = lo[:, None] + rng.uniform(0, 1, (200, 50, 5)) * (hi - lo)[:, None]
    vals = np.asarray(f.map(200 * 50)(pts.reshape(-1, 5).T)).T.reshape(200, 50, -1)
    assert np.all(vals >= elo[:, None]) and np.all(vals <= ehi[:, None])
    for i in (0, 1, 2):
        (m,) = I.mpmath(lo[i], hi[i])
        m = np.array(m)
        assert np.all(vals[i] >= m[:, 0]) and np.all(vals[i] <= m[:, 1])
    assert I.kinked.any()  # some box holds a saturation kink


def test_equilibria_include_driving_backwards(axle):
    """The kinematic loop has e = 0 (stable) and e = (0, 0, pi) (unstable, W = 2 / k_y)."""
    L, box, _, cert = axle
    eqs = equilibria(LoopProblem(L, "W"), box.half_widths[:3])
    xs = np.array([q.x for q in eqs])
    assert np.allclose(xs[0], 0, atol=1e-9) and eqs[0].stable
    back = [q for q in eqs if abs(abs(q.x[2]) - np.pi) < 1e-6]
    assert back and not back[0].stable and back[0].value == pytest.approx(2 / L.k_y)
    assert cert.cap == pytest.approx(2 / L.k_y)


def test_certified_level_excludes_the_second_equilibrium(axle):
    """The sampled level set holds e = (0, 0, pi) (sampling cannot see its zero rate); the
    certified c is below W there, and the set is proven."""
    L, _, sampled, cert = axle
    w_back = 2 / L.k_y
    assert sampled.c > w_back  # the sampled estimate's set contains the second equilibrium
    assert cert.status == "certified" and 0 < cert.c < w_back
    assert cert.attractor is not None and np.allclose(cert.attractor, 0, atol=1e-9)


def test_a_certificate_rechecks_independently(axle):
    """Every leaf re-proven in mpmath.iv, the leaves tile the start box; a certificate
    claiming more (c x 10) fails the re-check; dense samples of the set have the rate < 0
    or lie in the ellipsoid, and runs from the set's edge reach e = 0."""
    L, _, _, cert = axle
    got = recheck(L, cert, None)
    assert got["tiles"] and got["covers"] and got["failed"] == 0
    assert got["checked"] == cert.leaves[0].shape[0]
    bigger = recheck(L, dataclasses.replace(cert, c=10 * cert.c), None)
    assert not bigger["covers"]
    shrunk = dataclasses.replace(cert, ellipsoid=(cert.ellipsoid[0], cert.ellipsoid[1] / 10,
                                                   cert.ellipsoid[2]))  # fmt: skip
    assert recheck(L, shrunk, None)["failed"] > 0  # the inner leaves no longer hold
    P = LoopProblem(L, "W")
    rng = np.random.default_rng(1)
    lo, hi = cert.start
    x = lo + rng.uniform(0, 1, (20000, 3)) * (hi - lo)
    f, rate = (np.asarray(v).ravel() for v in P.fun.map(x.shape[0])(x.T))
    Pm, cP, xs = cert.ellipsoid
    vp = np.einsum("ni,ij,nj->n", x - xs, Pm, x - xs)
    in_set = f <= cert.c
    assert in_set.sum() > 100 and np.all(((vp <= cP) | (rate < 0))[in_set])
    field = ca.Function("F", [P.x], [P.F])
    edge = x[(f <= cert.c) & (f > 0.9 * cert.c)][:5]
    for x0 in edge:
        sol = solve_ivp(lambda t, y: np.asarray(field(y)).ravel(), (0, 30), x0, rtol=1e-9,
                        atol=1e-12)  # fmt: skip
        assert np.max(np.abs(sol.y[:, -1])) < 1e-3


@pytest.fixture(scope="module")
def saturated(paper):
    """Kanayama's law at the axle under 20 N m: the real loop's W + 1/2 z'Mbar z proof
    (a small budget) and the fitted function V_P's certificate from it."""
    from wmr_sym.studies.certify import fitted_certificate

    L = ClosedLoopLyapunov("kanayama", paper, paper.p[4], 20.0)
    cert = certify(L, "Wc", 1.0, Box(12.0, 3.0, 8.0).half_widths, 500, 1)
    return L, cert, fitted_certificate(cert)


@pytest.mark.slow
def test_the_fitted_function_is_certified_under_a_torque_limit(saturated):
    """Under 20 N m, where W + 1/2 z'Mbar z is proven nowhere, V_P (the linearization's
    Lyapunov function under the limit) is certified at c_P: below V_P at the second
    equilibrium (driving backwards), re-verified in mpmath.iv (every piece of its core's
    Rohn test), and a core claimed 16 x larger fails that re-check. Independently:
    seeded samples of {V_P <= c_P} have dV_P/dt < 0 (numpy on the field), and runs from
    its edge (scipy LSODA) stay inside it and reach x*."""
    from wmr_sym.studies.certify import fitted_values, recheck_ellipsoid

    L, cert, fit = saturated
    assert cert.c == 0 and fit is not None and fit.function == "VP"
    assert fit.c > 0 and fit.c == pytest.approx(cert.core) and fit.c < fit.cap
    others = [q for q in fit.equilibria if q.x != fit.attractor]
    assert others and all(q.value > fit.c for q in others)
    got = recheck_ellipsoid(L, fit, None)
    assert got["failed"] == 0 and got["checked"] == 3**5
    wider = recheck_ellipsoid(L, dataclasses.replace(fit, core=16 * fit.core), None)
    assert wider["failed"] > 0
    Pm, cP, xs = fit.ellipsoid
    P = LoopProblem(L, "Wc")
    rng = np.random.default_rng(2)
    u = rng.normal(size=(4000, 5))
    u /= np.sqrt(np.einsum("ni,ij,nj->n", u, Pm, u))[:, None]  # on V_P = 1
    x = xs + u * np.sqrt(cP * rng.uniform(0.01, 1.0, (4000, 1)))
    assert np.all(fitted_values(fit, x) <= cP * (1 + 1e-9))
    field = ca.Function("F", [P.x], [P.F])
    F = np.asarray(field.map(x.shape[0])(x.T)).T
    rate = 2 * np.einsum("ni,ij,nj->n", x - xs, Pm, F)
    assert np.all(rate < 0)
    for x0 in x[:3]:
        edge = xs + (x0 - xs) * np.sqrt(cP / fitted_values(fit, x0[None])[0])
        sol = solve_ivp(lambda t, y: np.asarray(field(y)).ravel(), (0, 20), edge,
                        method="LSODA", rtol=1e-10, atol=1e-14)  # fmt: skip
        assert np.all(fitted_values(fit, sol.y.T) <= cP * (1 + 1e-6))
        assert fitted_values(fit, sol.y[:, -1:].T)[0] < 1e-6 * cP
