"""Boundaries on a study's maps and the Lyapunov estimate beside them (issue 20, items 2-3):
the boundary finder on grids whose boundary is known, the level-set search on a function
whose largest level is known analytically, and the exported W, dW/dt, d(W + Vz)/dt
against formulas written here from the paper's equations."""

from __future__ import annotations

import numpy as np
import pytest

import wmr_sym
from wmr_sym.run.sim import prepare
from wmr_sym.studies.boundary import (
    NO_BOUNDARY,
    attractor_label,
    bisect_edges,
    describe,
    find_boundaries,
)
from wmr_sym.studies.lyapunov import (
    Box,
    ClosedLoopLyapunov,
    flat_near_origin,
    largest_level,
    pose_from_error,
    rises_near_origin,
)


# --------------------------------------------------------------------------------------
# boundaries
# --------------------------------------------------------------------------------------
def _disc_grid(r: float, n: int = 21):
    xs = np.linspace(-2.0, 2.0, n)
    ys = np.linspace(-1.5, 1.5, n - 4)
    gx, gy = np.meshgrid(xs, ys)
    labels = np.where(np.hypot(gx, gy) < r, "converged", "limit_cycle").astype(object)
    return xs, ys, labels


def test_boundary_of_a_disc_brackets_the_circle():
    """Labels 'converged' inside r = 1, 'limit_cycle' outside: every edge joins a cell inside
    to one outside, and the circle crosses it within one grid spacing of its midpoint."""
    xs, ys, labels = _disc_grid(1.0)
    edges = find_boundaries(xs, ys, labels)
    assert edges
    for e in edges:
        r_lo, r_hi = np.hypot(e.x_lo, e.y_lo), np.hypot(e.x_hi, e.y_hi)
        assert (r_lo < 1.0) != (r_hi < 1.0)
        assert abs(np.hypot(*e.mid) - 1.0) <= e.spacing
        assert e.pair == ("converged", "limit_cycle")
    # every neighbouring pair across the circle is found (count them independently)
    inside = labels == "converged"
    n_pairs = int(np.sum(inside[:, 1:] != inside[:, :-1]) + np.sum(inside[1:] != inside[:-1]))
    assert len(edges) == n_pairs
    text = describe(edges, list(labels.ravel()), "x", "y")
    assert text.startswith("converged ↔ limit_cycle: ") and f"{n_pairs} cell edges" in text


def test_no_boundary_is_said_in_words():
    xs, ys, labels = _disc_grid(10.0)  # every cell inside
    edges = find_boundaries(xs, ys, labels)
    assert edges == []
    words = describe(edges, list(labels.ravel()), "x", "y")
    assert words.startswith(NO_BOUNDARY["converged"]) and "globally attractive on the grid" in words
    assert describe([], ["offset"] * 4, "x").startswith(
        "one attractor takes the whole grid: offset"
    )


def test_periodic_axis_closes_on_itself_and_missing_cells_are_no_class():
    xs = np.linspace(-170.0, 180.0, 36)  # a heading in degrees: -170 .. 180, step 10
    labels = np.full((1, 36), "offset", dtype=object)
    labels[0, 0] = "diverged"  # at -170: neighbours 180 only across the wrap
    plain = find_boundaries(xs, np.array([0.0]), labels)
    wrapped = find_boundaries(xs, np.array([0.0]), labels, periodic_x=360.0)
    assert len(plain) == 1 and len(wrapped) == 2
    assert {e.spacing for e in wrapped} == {10.0}
    assert sorted(e.mid[0] for e in wrapped) == [-175.0, -165.0]  # the wrap's on the axis
    labels[0, 1] = None  # no run there: never a boundary
    assert len(find_boundaries(xs, np.array([0.0]), labels)) == 0


# --------------------------------------------------------------------------------------
# the level-set search
# --------------------------------------------------------------------------------------
def test_largest_level_of_a_known_system():
    """x' = -x + x^3, y' = -y with V = x^2 + y^2: V' = -2x^2 + 2x^4 - 2y^2 >= 0 first at
    (+-1, 0), so the largest level is exactly 1 (on V' = 0, V = x^4 >= 1)."""
    rng = np.random.default_rng(7)
    x = rng.uniform(-2.0, 2.0, (40000, 2))
    V = np.sum(x**2, axis=1)
    Vdot = -2 * x[:, 0] ** 2 + 2 * x[:, 0] ** 4 - 2 * x[:, 1] ** 2
    lv = largest_level(V, Vdot, box_level=4.0, states=x)
    assert lv.limited_by == "rate" and 1.0 <= lv.c < 1.05
    assert abs(abs(lv.witness[0]) - 1.0) < 0.05 and abs(lv.witness[1]) < 0.2
    stable = largest_level(V, -V, box_level=4.0)  # V' < 0 everywhere: the box's level
    assert stable.limited_by == "box" and stable.c == 4.0 and stable.violations == 0
    assert largest_level(V, Vdot, 4.0, origin_rises=True).c == 0.0


def test_rises_near_origin():
    assert rises_near_origin([0.0, 0.1], np.diag([-1.0, -1.0]))  # a linear term
    assert not rises_near_origin([0.0, 0.0], np.diag([-8.0, 0.0]))  # -k_x x^2: LaSalle
    assert rises_near_origin([0.0, 0.0], np.array([[0.0, -0.05], [-0.05, -25.0]]))
    assert flat_near_origin(np.diag([-8.0, 0.0])) and not flat_near_origin(np.diag([-8.0, -1.0]))


# --------------------------------------------------------------------------------------
# the exported functions against the paper's formulas
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    return prepare("paper")


def _states(seed: int, n: int = 60) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, 5)) * np.array([2.0, 2.0, np.pi, 3.0, 5.0])


def test_exported_W_and_rates_match_the_paper_at_the_axle(paper):
    """At the axle (a = d) the error dynamics are the unicycle's, so with V = V_c + z:
    W = e_x^2/2 + e_y^2/2 + (1 - cos e_phi)/k_y (15), and
    dW/dt = -k_x e_x^2 - k_phi v_r sin^2(e_phi)/k_y - e_x z_v - sin(e_phi) z_omega/k_y;
    under the composite law (no limit) d(W + Vz)/dt = that minus the cross terms and
    minus z^T K z."""
    k_x, k_y, k_phi = paper.k
    K_1, K_2 = paper.K
    v_r = paper.reference["v_r"]
    d = paper.p[4]
    L = ClosedLoopLyapunov("composite", paper, d, 0.0)
    x = _states(3)
    got = L(x)
    ex, ey, eph, zv, zw = x.T
    W = ex**2 / 2 + ey**2 / 2 + (1 - np.cos(eph)) / k_y
    kin = -k_x * ex**2 - k_phi * v_r * np.sin(eph) ** 2 / k_y
    np.testing.assert_allclose(got["W"], W, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        got["Wdot"], kin - ex * zv - np.sin(eph) * zw / k_y, rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(got["Wcdot"], kin - K_1 * zv**2 - K_2 * zw**2, rtol=1e-8, atol=1e-8)
    # the printed law: k_phi = 0 in the law and its rate
    P = ClosedLoopLyapunov("printed", paper, d, 0.0)
    np.testing.assert_allclose(
        P(x)["Wdot"], -k_x * ex**2 - ex * zv - np.sin(eph) * zw / k_y, rtol=1e-9, atol=1e-9
    )
    lv = L.levels(Box(2.0, 3.0, 5.0), n=2000, seed=1)
    assert lv["Wc"].limited_by == "box" and lv["Wc"].violations == 0  # dWc/dt <= 0 everywhere
    # neither rate has an e_y term at e = 0: only <= 0 there (LaSalle gives e_y -> 0)
    assert lv["W"].flat and lv["Wc"].flat
    assert P.levels(Box(2.0, 3.0, 5.0), n=2000, seed=1)["Wc"].limited_by == "origin"


def test_pose_from_error_inverts_the_tracking_error(paper):
    """The pose built from e has error e (12) at the tracked point against q_r = 0."""
    err, track = wmr_sym.load_numpy("tracking_error"), wmr_sym.load_numpy("tracked_point")
    for a in (0.0, paper.p[4]):
        for e in _states(5, 10)[:, :3]:
            q = np.asarray(pose_from_error(e, a)).ravel()
            np.testing.assert_allclose(err(track(q, a), np.zeros(3)), e, atol=1e-12)


def test_bisection_narrows_a_boundary_to_its_precision():
    """A disc's boundary on a coarse grid, each edge bisected by a labeller that knows the
    disc: the bracket halves per step and still holds the circle; a third label at a
    midpoint stops that edge."""
    xs, ys, labels = _disc_grid(1.0, n=9)
    edges = find_boundaries(xs, ys, labels)

    def disc(pts):
        return ["converged" if np.hypot(*p) < 1.0 else "limit_cycle" for p in pts]

    got = bisect_edges(edges, disc, steps=4)
    assert len(got) == len(edges)
    for e0, e in zip(edges, got, strict=True):
        assert e.spacing == pytest.approx(e0.spacing / 16)
        lo, hi = e.bracket
        ends = [(lo, e.y_lo), (hi, e.y_lo)] if e.axis == "x" else [(e.x_lo, lo), (e.x_lo, hi)]
        assert (np.hypot(*ends[0]) < 1.0) != (np.hypot(*ends[1]) < 1.0)  # the circle inside
        assert abs(np.hypot(*e.mid) - 1.0) <= e.spacing
    stopped = bisect_edges(edges, lambda pts: ["diverged"] * len(pts), steps=4)
    assert [e.spacing for e in stopped] == [e.spacing for e in edges]


def test_attractor_labels_separate_attractors_not_windows():
    assert attractor_label("undetermined") is None and attractor_label("slow") is None
    assert (
        attractor_label("offset", "e* = (0, 0.0071, -0.00592)")
        == "offset to e* = (0, 0.0071, -0.00592)"
    )
    assert attractor_label("limit_cycle", "cycle: period 2.004 s") == "limit_cycle (period 2.0 s)"
    assert attractor_label("converged", "e* = (0, 0, 0)") == "converged"
    # undetermined cells are never a boundary: a converged/undetermined map has none
    labels = np.array([["converged", None, "converged"]], dtype=object)
    assert find_boundaries(np.arange(3.0), np.zeros(1), labels) == []
