"""Boundaries on a study's maps: where the outcome class changes between neighbouring grid
cells (issue 20, item 2).

Generic over the outcome labels (any strings: converged, offset, limit_cycle, slow,
diverged, ...): a boundary edge joins two neighbouring cells of a 2-D grid (a 1-D sweep
is a grid with one row) whose labels differ; the class changes somewhere between the two
cell centres, so the edge's uncertainty is the grid spacing along it. An axis may be
periodic (the heading error on (-180, 180]: its first and last values are neighbours).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

#: what a panel with one class and no boundary is, in words
NO_BOUNDARY = {
    "converged": "globally attractive on the grid",
    "diverged": "diverges everywhere on the grid",
}
#: the bisection of a boundary edge: halvings of the bracket (precision spacing / 2^k)
BISECT_STEPS = 5


def attractor_label(outcome: str, attractor: str = "") -> str | None:
    """The attractor a run goes to, as a boundary label (issue 29): e = 0 (converged), a
    named e* (offset), a named cycle (limit_cycle: its period to 0.1 s), divergence; None
    for a run whose attractor is not determined (``undetermined``, ``slow``: never part
    of a boundary, a boundary is drawn only between different attractors)."""
    if outcome in ("undetermined", "slow", "", None):
        return None
    if outcome == "offset" and attractor:
        return f"offset to {attractor}"
    if outcome == "limit_cycle" and attractor.startswith("cycle: period "):
        period = float(attractor.split()[2])
        return f"limit_cycle (period {period:.1f} s)"
    return str(outcome)


def bisect_edges(
    edges: list[Edge], label_at: Callable[[np.ndarray], list], steps: int = BISECT_STEPS
) -> list[Edge]:
    """Each edge's bracket narrowed by ``steps`` bisections along its axis: ``label_at``
    (M, 2) map points -> their labels (one call per step for every edge at once); a
    midpoint labelled as the lo side moves lo there, as the hi side moves hi, anything
    else (a third attractor, or undetermined) stops that edge's bisection. The result's
    ``spacing`` is the final bracket's width: the boundary lies within it. Edges across a
    periodic wrap are left as they are."""
    work = [e for e in edges if e.period is None]
    keep = [e for e in edges if e.period is not None]
    br = [(e.x_lo, e.x_hi) if e.axis == "x" else (e.y_lo, e.y_hi) for e in work]
    live = list(range(len(work)))
    for _ in range(steps):
        if not live:
            break
        pts = []
        for i in live:
            e, mid = work[i], (br[i][0] + br[i][1]) / 2
            pts.append((mid, e.y_lo) if e.axis == "x" else (e.x_lo, mid))
        got = label_at(np.array(pts, float))
        nxt = []
        for i, lab in zip(live, got, strict=True):
            mid = (br[i][0] + br[i][1]) / 2
            if lab == work[i].a:
                br[i] = (mid, br[i][1])
                nxt.append(i)
            elif lab == work[i].b:
                br[i] = (br[i][0], mid)
                nxt.append(i)
        live = nxt
    work = [replace(e, bracket=b, spacing=abs(b[1] - b[0])) for e, b in zip(work, br, strict=True)]
    return work + keep


@dataclass(frozen=True)
class Edge:
    """One boundary edge: the cells (x_lo, y_lo) and (x_hi, y_hi) are neighbours along
    ``axis`` ("x" or "y") with classes ``a`` (at lo) and ``b`` (at hi); the class changes
    between them, at ``mid`` +- ``spacing``/2 along that axis."""

    a: str
    b: str
    axis: str
    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float
    spacing: float
    period: float | None = None  # set on an edge across a periodic x axis' wrap
    #: the bisected bracket (lo, hi) along ``axis`` (None: the two cells); ``spacing`` is
    #: then its width
    bracket: tuple[float, float] | None = None

    @property
    def pair(self) -> tuple[str, str]:
        """The two classes, sorted (the boundary between them has no direction)."""
        return (min(self.a, self.b), max(self.a, self.b))

    @property
    def mid(self) -> tuple[float, float]:
        """The midpoint between the two cells (across a wrap: on (-period/2, period/2])."""
        y = (self.y_lo + self.y_hi) / 2
        if self.bracket is not None:
            b = (self.bracket[0] + self.bracket[1]) / 2
            return (b, y) if self.axis == "x" else (self.x_lo, b)
        if self.period is None:
            return ((self.x_lo + self.x_hi) / 2, y)
        x = self.x_lo + self.spacing / 2
        return (x - self.period if x > self.period / 2 else x, y)


def _spacing(v: np.ndarray) -> np.ndarray:
    """Spacing between neighbours of the sorted axis values (len - 1)."""
    return np.diff(v)


def find_boundaries(
    xs: np.ndarray, ys: np.ndarray, labels: np.ndarray, periodic_x: float | None = None
) -> list[Edge]:
    """Every boundary edge of the grid ``labels`` (shape (len(ys), len(xs)), object or str;
    None or "" = no run there, never part of a boundary) with sorted axis values ``xs``,
    ``ys``. ``periodic_x``: the period of x (e.g. 360 for a heading in degrees) when its
    first and last values are neighbours (their gap, period - range, is then a spacing)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    g = np.asarray(labels, dtype=object)
    if g.shape != (ys.size, xs.size):
        raise ValueError(f"labels have shape {g.shape}, expected {(ys.size, xs.size)}")
    edges: list[Edge] = []

    def add(i0: int, j0: int, i1: int, j1: int, axis: str, spacing: float, period=None) -> None:
        a, b = g[i0, j0], g[i1, j1]
        if a in (None, "") or b in (None, "") or a == b:
            return
        e = Edge(str(a), str(b), axis, xs[j0], xs[j1], ys[i0], ys[i1], float(spacing), period)
        edges.append(e)

    dx, dy = _spacing(xs), _spacing(ys)
    for i in range(ys.size):
        for j in range(xs.size - 1):
            add(i, j, i, j + 1, "x", dx[j])
        if periodic_x is not None and xs.size > 1:
            wrap = periodic_x - (xs[-1] - xs[0])
            if 0 < wrap <= 1.5 * float(np.max(dx)):  # the axis closes on itself
                add(i, xs.size - 1, i, 0, "x", wrap, periodic_x)
    for i in range(ys.size - 1):
        for j in range(xs.size):
            add(i, j, i + 1, j, "y", dy[i])
    return edges


def describe(
    edges: list[Edge],
    classes: list[str],
    x_name: str,
    y_name: str | None = None,
    none_words: dict[str, str] | None = None,
) -> str:
    """The boundary of one panel in words: per pair of classes, the number of cell edges and
    (a map) the range of their midpoints on each axis, +- half the largest spacing across
    it, or (a line, ``y_name`` None) each midpoint +- half its spacing; or, with no boundary, what the one class means (``none_words``, default
    :data:`NO_BOUNDARY`)."""
    present = [c for c in dict.fromkeys(classes) if c not in (None, "")]
    if not edges:
        if len(present) == 1:
            one = str(present[0])
            words = NO_BOUNDARY if none_words is None else none_words
            return (words.get(one, f"one attractor takes the whole grid: {one}")
                    + " (no boundary)")  # fmt: skip
        return "no boundary"
    parts = []
    pairs = sorted({e.pair for e in edges})
    for pair in pairs:
        mine = [e for e in edges if e.pair == pair]
        mx = np.array([e.mid[0] for e in mine])
        my = np.array([e.mid[1] for e in mine])
        sx = max([e.spacing for e in mine if e.axis == "x"], default=0.0)
        sy = max([e.spacing for e in mine if e.axis == "y"], default=0.0)
        if y_name is None:  # a line: each change where it is
            where = f"{x_name} " + ", ".join(
                f"{e.mid[0]:.3g} (± {e.spacing / 2:.3g})" for e in sorted(mine, key=lambda e: e.mid)
            )
        else:  # a map: the span of the boundary on each axis
            where = f"{x_name} {_span(mx, sx)}, {y_name} {_span(my, sy)}"
        parts.append(f"{pair[0]} ↔ {pair[1]}: {len(mine)} cell edges at {where}")
    return "; ".join(parts)


def _span(v: np.ndarray, spacing: float) -> str:
    lo, hi = float(np.min(v)), float(np.max(v))
    rng = f"{lo:.3g}" if np.isclose(lo, hi) else f"{lo:.3g} … {hi:.3g}"
    return rng + (f" (± {spacing / 2:.3g})" if spacing > 0 else "")


def edge_rows(edges: list[Edge]) -> list[list[float | str]]:
    """CSV rows of edges: class at lo, class at hi, axis, the two cells' coordinates, the
    midpoint and the uncertainty (the spacing along the axis, or the bisected bracket's
    width)."""
    return [[e.a, e.b, e.axis, e.x_lo, e.x_hi, e.y_lo, e.y_hi, *e.mid, e.spacing] for e in edges]


EDGE_COLUMNS = ["class_lo", "class_hi", "axis", "x_lo", "x_hi", "y_lo", "y_hi",
                "x_mid", "y_mid", "spacing"]  # fmt: skip

__all__ = ["BISECT_STEPS", "EDGE_COLUMNS", "NO_BOUNDARY", "Edge", "attractor_label",
           "bisect_edges", "describe", "edge_rows", "find_boundaries"]  # fmt: skip
