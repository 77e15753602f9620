"""Path metrics: length, turns and line-of-sight smoothing – the only implementation of each.

Planners, results and tests all use these, so what is optimised is what is reported.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TURN_EPS = 1e-9  # radians: a heading change smaller than this is not a turn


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
    seg = seg[np.hypot(seg[:, 0], seg[:, 1]) > 1e-12] if len(seg) else seg
    if len(seg) < 2:
        return 0
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    change = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    return int((change > TURN_EPS).sum())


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


def optimality_gap(value: float, optimum: float) -> float | None:
    if optimum <= 0:
        return 0.0 if value <= 1e-12 else None
    return value / optimum - 1.0
