"""Path metrics: length, turns, clearance and line-of-sight smoothing (``smooth``, the printed
triplet deletion, and ``refine``, string pulling on top of it) – the only implementation of
each.

Planners, results and tests all use these, so what is optimised is what is reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import ndimage

TURN_EPS = 1e-6  # radians: a heading change smaller than this is not a turn (at 1e7 m
# coordinates a 1 m segment's heading is only known to ~2e-9 rad)
ZERO_SEGMENT = 1e-9  # of the path's extent: shorter segments are rounding, not moves


def length(path: np.ndarray) -> float:
    """Sum of Euclidean segment lengths (metres)."""
    pts = np.asarray(path, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())


def turns(path: np.ndarray) -> int:
    """Interior vertices where the heading changes by more than ``TURN_EPS`` rad, after
    dropping zero-length segments (so collinear runs count once)."""
    pts = np.asarray(path, dtype=float)
    seg = np.diff(pts, axis=0)
    if len(seg):
        extent = float(np.ptp(pts, axis=0).max())
        seg = seg[np.hypot(seg[:, 0], seg[:, 1]) > ZERO_SEGMENT * extent]
    if len(seg) < 2:
        return 0
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    change = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    return int((change > TURN_EPS).sum())


def clearance(
    path_uv: np.ndarray, blocked: np.ndarray, *, spacing: float = 0.25
) -> tuple[float, float]:
    """``(least, mean)`` distance, in cells, from a polyline to the blocked cells of a grid.

    ``path_uv`` is in grid coordinates (``GridEnv.to_grid_coords``: u right, v down, one unit
    per cell); ``blocked`` the ``(H, W)`` occupancy. The polyline is sampled every ``spacing``
    cells (segment midpoints of that length, plus the vertices); a sample's distance is to the
    square of the blocked cell whose centre is nearest its own cell's centre (scipy's distance
    transform). The mean is weighted by arc length. Multiply by the resolution for metres.
    ``(inf, inf)`` without obstacles."""
    pts = np.asarray(path_uv, dtype=float).reshape(-1, 2)
    if not blocked.any() or len(pts) == 0:
        return math.inf, math.inf
    h, w = blocked.shape
    _, (orow, ocol) = ndimage.distance_transform_edt(~blocked, return_indices=True)

    def distance(uv: np.ndarray) -> np.ndarray:
        row = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, h - 1)
        col = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, w - 1)
        r0, c0 = orow[row, col], ocol[row, col]
        du = np.maximum(np.maximum(c0 - uv[:, 0], uv[:, 0] - (c0 + 1)), 0.0)
        dv = np.maximum(np.maximum(r0 - uv[:, 1], uv[:, 1] - (r0 + 1)), 0.0)
        return np.asarray(np.hypot(du, dv))

    mids, weights = [np.empty((0, 2))], [np.empty(0)]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        span = float(np.hypot(*(b - a)))
        n = max(1, math.ceil(span / spacing))
        t = (np.arange(n)[:, None] + 0.5) / n
        mids.append(a + t * (b - a))
        weights.append(np.full(n, span / n))
    mid, weight = np.concatenate(mids), np.concatenate(weights)
    least = float(distance(np.concatenate([pts, mid])).min())
    if weight.sum() <= 0:
        return least, least
    mean = float((distance(mid) * weight).sum() / weight.sum())
    return least, mean


def smooth(path: np.ndarray, visible: Callable[[np.ndarray, np.ndarray], bool]) -> np.ndarray:
    """Secondary path optimisation (seed 004, as printed): scan the path in triplets and drop
    the middle point whenever the first sees the third; repeat until nothing changes.

    ``visible(a, b)`` is the environment's line-of-sight test for two points.
    """
    pts = [np.asarray(p, dtype=float) for p in np.asarray(path, dtype=float)]
    changed = True
    while changed and len(pts) > 2:
        changed = False
        out = [pts[0]]
        i = 1
        while i < len(pts) - 1:
            if visible(out[-1], pts[i + 1]):
                changed = True  # drop pts[i]
            else:
                out.append(pts[i])
            i += 1
        out.append(pts[-1])
        pts = out
    return np.array(pts)


REFINE_ROUNDS = 64  # sweeps over the vertices; a corner typically settles in two or three
REFINE_TOL = 1e-9  # metres: bisection precision and the least gain that counts as a change
BACK_OFF = 100  # a bisected point steps back this many tol from the blocked side

Point = tuple[float, float]
Visible = Callable[[Any, Any], bool]  # two points, each indexable as [0] = x, [1] = y


def refine(
    path: np.ndarray,
    visible: Visible,
    *,
    snap: Callable[[Point], Point] | None = None,
    rounds: int = REFINE_ROUNDS,
    tol: float = REFINE_TOL,
    stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """String pulling beyond the printed triplet deletion (our extension, not seed 004's):
    ``smooth``, then move every interior vertex towards the shortcut, then ``smooth`` again.

    Triplet deletion only ever keeps points of the input (cell centres), while the shortest
    path bends at obstacle corners between them. For each interior vertex ``P`` between ``A``
    and ``C`` (dropped outright when ``A`` sees ``C``) the *slides* bisect for the point ``Q``
    furthest along ``P→A`` that still sees ``C``, and likewise along ``P→C`` seeing ``A``; the
    shorter wins (``|AQ| + |QC| ≤ |AP| + |PC|``, triangle inequality). When both are stuck
    (``P`` wraps two corners at once) the *cut* bisects for ``A'`` on ``P→A`` and ``C'`` on
    ``P→C`` at the same fraction that see each other and replaces ``P`` by both. ``snap`` (e.g.
    to the grid's lattice points, where grid paths bend) is offered every new point and kept
    when it passes the same checks. Every new segment is checked with ``visible`` in path order
    and every change must gain more than ``tol``, so the path never gets longer nor collides,
    and its endpoints stay. A vertex settles only where no move works – on an obstacle corner
    the path wraps – i.e. at the locally shortest (taut) path of its homotopy class. Sweeps stop
    when nothing changes, after at most ``rounds``, or when ``stop()`` (asked after each sweep,
    e.g. the budget's deadline) says so. ``visible`` gets ``(x, y)`` tuples. Without ``snap``
    bends land within about ``BACK_OFF·tol`` of the corners (length within ~1e-6 of taut).
    """
    pts: list[Point] = [(float(x), float(y)) for x, y in smooth(path, visible)]
    for _ in range(rounds):
        moved = False
        i = 1
        while i < len(pts) - 1:
            a, p, c = pts[i - 1], pts[i], pts[i + 1]
            if visible(a, c):
                del pts[i]  # the printed deletion, now that neighbours have moved
                moved = True
                continue
            new = _move(a, p, c, visible, snap, tol)
            if new is not None:
                pts[i : i + 1] = new
                moved = True
                i += len(new) - 1
            i += 1
        if not moved or (stop is not None and stop()):
            break
    return smooth(np.array(pts), visible)


def _move(
    a: Point,
    p: Point,
    c: Point,
    visible: Visible,
    snap: Callable[[Point], Point] | None,
    tol: float,
) -> list[Point] | None:
    """The best replacement of ``P`` between ``A`` and ``C`` (see ``refine``), or None."""
    slides = [
        _bisect(lambda s: [_along(p, a, s)], lambda q: visible(q[0], c), _span(p, a), tol),
        _bisect(lambda s: [_along(p, c, s)], lambda q: visible(a, q[0]), _span(p, c), tol),
    ]
    best = _shortest(a, p, c, [q for q in slides if q is not None], visible, snap, tol)
    if best is None:  # both slides stuck: P may wrap two corners, which needs two vertices
        cut = _bisect(
            lambda t: [_along(p, a, t), _along(p, c, t)],
            lambda q: visible(q[0], q[1]),
            max(_span(p, a), _span(p, c)),
            tol,
        )
        best = None if cut is None else _shortest(a, p, c, [cut], visible, snap, tol)
    return best


def _shortest(
    a: Point,
    p: Point,
    c: Point,
    candidates: list[list[Point]],
    visible: Visible,
    snap: Callable[[Point], Point] | None,
    tol: float,
) -> list[Point] | None:
    """The candidate replacement of ``P`` whose chain ``A, …, C`` is free (checked in path
    order) and shortest, if it beats ``|AP| + |PC|`` by more than ``tol``; snapped versions of
    the candidates are preferred over unsnapped ones up to ``10·tol`` longer."""
    options = [(new, 0.0) for new in candidates]
    if snap is not None:
        options = [([snap(q) for q in new], 10 * tol) for new in candidates] + options
    budget = _span(a, p) + _span(p, c) - tol
    best, score = None, budget
    for new, preference in options:
        chain = [a, *new, c]
        through = sum(_span(u, w) for u, w in zip(chain, chain[1:], strict=False))
        if (
            through < budget
            and through - preference < score
            and all(visible(u, w) for u, w in zip(chain, chain[1:], strict=False))
        ):
            best, score = new, through - preference
    return best


def _bisect(
    place: Callable[[float], list[Point]],
    free: Callable[[list[Point]], bool],
    span: float,
    tol: float,
) -> list[Point] | None:
    """``place(s)`` for the largest bisected ``s`` in ``(0, 1)`` with ``free(place(s))``, to
    ``tol`` metres along ``span``; None when even ``s = tol / span`` is not free.

    Strategy: ``place(0)`` is the current vertex and ``place(1)`` the shortcut already found
    blocked; bisection keeps ``lo`` free and ``hi`` not. Freedom need not be monotone in ``s``,
    but whatever boundary bisection finds is free, and the caller re-checks every segment."""
    if span <= tol or not free(place(tol / span)):
        return None  # stuck: the vertex wraps an obstacle corner on this side
    lo, hi = tol / span, 1.0
    while (hi - lo) * span > tol:
        mid = 0.5 * (lo + hi)
        if free(place(mid)):
            lo = mid
        else:
            hi = mid
    # Back off BACK_OFF·tol from the boundary, out of the line of sight's rounding band, so
    # later tests from the new point do not depend on which side of a corner rounding put it.
    backed = lo - BACK_OFF * tol / span
    return place(backed) if backed > tol / span and free(place(backed)) else place(lo)


def _along(p: Point, q: Point, s: float) -> Point:
    """``p + s·(q − p)``; a coordinate ``p`` and ``q`` share is kept exactly."""
    return (p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]))


def _span(a: Point, b: Point) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])


def optimality_gap(value: float, optimum: float) -> float | None:
    if optimum <= 0:
        return 0.0 if value <= 1e-12 else None
    return value / optimum - 1.0
