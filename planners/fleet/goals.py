"""Goal tolerance: the nearest point within a distance that the start can reach (Nav2's
``tolerance``, OSRM's ``radiuses``).

``snap_goal`` answers, for a goal that is occupied or not connected to the start, the point of
the start's free component nearest to the goal, if it lies within ``tolerance``:
- grids: free space is the union of the free cells (closed squares) labelled like the start's
  cell; the nearest point of each cell square is the goal clamped to it, computed for all cells
  of the window of radius ``tolerance`` around the goal at once. The point is kept 1e-9 cells
  inside its square (more where a large origin's rounding needs it) so that it maps back to
  that cell;
- polygons: free space is the union of the free polygons connected to the start; the nearest
  point is shapely's, moved 1e-7 × the map's size into free space (off the obstacle edge), so
  that it stays valid after a conversion to the other map kind.
Both are exact up to those margins and bounded by the map (the window is clipped to the grid).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Point

from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Motion

CELL_MARGIN = 1e-9  # cells: how far inside its square a snapped grid point stays
POLYGON_NUDGE = 1e-7  # × map size: how far off the nearest obstacle edge a snapped point moves


def snap_goal(
    env: GridEnv | PolygonEnv,
    start: tuple[float, float],
    goal: tuple[float, float],
    tolerance: float,
    *,
    motion: Motion,
) -> tuple[tuple[float, float], float] | None:
    """``(point, distance)``: the reachable free point nearest to ``goal``, or None when there
    is none within ``tolerance`` (``start`` must be a free point of ``env``)."""
    if isinstance(env, GridEnv):
        found = _nearest_on_grid(env, start, goal, tolerance, motion)
    else:
        found = _nearest_on_polygons(env, start, goal, tolerance)
    if found is None:
        return None
    point = (float(found[0]), float(found[1]))
    return point, math.dist(point, goal)


def nearest_distance(
    env: GridEnv | PolygonEnv, start: tuple[float, float], goal: tuple[float, float], *,
    motion: Motion,
) -> float | None:  # fmt: skip
    """Distance from ``goal`` to the start's free component (None: the component is empty)."""
    found = snap_goal(env, start, goal, math.inf, motion=motion)
    return None if found is None else found[1]


def _nearest_on_grid(
    env: GridEnv,
    start: tuple[float, float],
    goal: tuple[float, float],
    tolerance: float,
    motion: Motion,
) -> np.ndarray | None:
    cell = env.cell_of(start)
    if cell is None:
        return None
    labels = env.components(motion)
    label = labels[cell]
    if label == 0:
        return None
    h, w = env.shape
    ((gu, gv),) = env.to_grid_coords(np.array([goal]))
    reach = tolerance / env.resolution  # in cells
    c0, c1 = _window(gu, reach, w)
    r0, r1 = _window(gv, reach, h)
    if c0 > c1 or r0 > r1:
        return None
    cols = np.arange(c0, c1 + 1)
    rows = np.arange(r0, r1 + 1)
    # Distance (cells) from the goal to each closed cell square of the window.
    du = np.maximum(np.maximum(cols - gu, gu - (cols + 1)), 0.0)
    dv = np.maximum(np.maximum(rows - gv, gv - (rows + 1)), 0.0)
    dist = np.hypot(dv[:, None], du[None, :])
    dist[labels[r0 : r1 + 1, c0 : c1 + 1] != label] = np.inf
    k = int(np.argmin(dist))  # first of equals in row-major order: deterministic
    i, j = divmod(k, dist.shape[1])
    if not dist[i, j] * env.resolution <= tolerance:
        return None
    return _inside(env, int(rows[i]), int(cols[j]), gu, gv)


def _inside(env: GridEnv, row: int, col: int, gu: float, gv: float) -> np.ndarray:
    """The goal (grid coordinates) clamped into cell ``(row, col)``, as a world point that maps
    back to that cell in the world frame and in the map's own frame (origin 0), which the
    runner plans in: at a large origin the margin grows until rounding keeps it inside."""
    h, _ = env.shape
    ox, oy = env.origin
    res = env.resolution
    margin = CELL_MARGIN
    while True:
        u = min(max(gu, col + margin), col + 1 - margin)
        v = min(max(gv, row + margin), row + 1 - margin)
        point = np.array([ox + u * res, oy + (h - v) * res])
        local = ((point[0] - ox) / res, h - (point[1] - oy) / res)
        inside = math.floor(local[0]) == col and math.floor(local[1]) == row
        if (inside and env.cell_of((point[0], point[1])) == (row, col)) or margin >= 0.25:
            return point
        margin *= 4.0


def _window(centre: float, reach: float, size: int) -> tuple[int, int]:
    """Index range of the cells within ``reach`` of ``centre`` along one axis, clipped."""
    if not math.isfinite(reach):
        return 0, size - 1
    # cell i spans [i, i + 1]: within reach when i + 1 >= centre - reach and i <= centre + reach
    return max(0, math.ceil(centre - reach - 1)), min(size - 1, math.floor(centre + reach))


def _nearest_on_polygons(
    env: PolygonEnv, start: tuple[float, float], goal: tuple[float, float], tolerance: float
) -> np.ndarray | None:
    parts, labels = env.components
    mine = env.component_labels(start)
    if not mine:
        return None
    region = shapely.union_all([p for p, lab in zip(parts, labels, strict=True) if lab in mine])
    target = Point(goal)
    if region.distance(target) > tolerance:
        return None
    nearest = np.asarray(shapely.shortest_line(region, target).coords[0], dtype=float)
    away = nearest - np.asarray(goal, dtype=float)
    norm = float(np.hypot(*away))
    if norm > 0:  # move off the obstacle edge, into the region, when that stays free
        moved: np.ndarray = nearest + away / norm * POLYGON_NUDGE * env.scale
        if region.contains(Point(moved)) and math.dist(moved, goal) <= tolerance:
            return np.asarray(moved, dtype=float)
    return nearest
