"""Result stages: the named steps a path goes through (``search``/``walk``/``trajectory``, the
planner's ``smooth``, the request-level ``refine``) and the grid's string pulling.

``refine`` (``metrics.refine``, string pulling onto obstacle corners) is a stage any planner's
path can go through: ``Problem.refine`` asks for it, the ant colonies run it inside their loop
(so their history measures it), ``planners.runner`` runs it for every other planner. On grids
the bends are snapped to lattice points (shortest grid paths bend at cell corners) and the
line of sight is the grid's one rule (``planners.grid.segment_free_uv``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from planners import metrics
from planners.grid import GridEnv, segment_free_uv

NUDGE = 1e-6  # cells: how far a vertex on a cell boundary is pushed to find its free cell
SNAP = 1e-4  # cells: a refined coordinate this close to a grid line is offered the line


def line_of_sight(env: GridEnv) -> Callable[[np.ndarray, np.ndarray], bool]:
    """``env.segment_free`` for two world points, without the per-call array conversions
    (the same kernel, ``segment_free_uv``)."""
    h = env.shape[0]
    ox, oy = env.origin
    res = env.resolution
    blocked = env.blocked

    def visible(a: np.ndarray, b: np.ndarray) -> bool:
        return bool(
            segment_free_uv(
                blocked,
                (a[0] - ox) / res,
                h - (a[1] - oy) / res,
                (b[0] - ox) / res,
                h - (b[1] - oy) / res,
            )
        )

    return visible


def smooth_grid(env: GridEnv, path: np.ndarray) -> np.ndarray:
    """``metrics.smooth(path, line_of_sight(env))``, compiled: the same triplet rule on the same
    line-of-sight kernel, point for point (``tests/planners/test_refine.py`` checks they agree);
    the colonies smooth up to ``candidates`` walks per iteration, where the Python loop of
    ``metrics.smooth`` cost ~70 % of a run."""
    pts = np.asarray(path, dtype=float)
    if len(pts) <= 2:
        return pts
    uv = env.to_grid_coords(pts)
    return np.asarray(pts[_smooth_uv(env.blocked, uv[:, 0].copy(), uv[:, 1].copy())])


@njit(cache=True)
def _smooth_uv(blocked: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Indices of the points ``metrics.smooth`` keeps (grid coordinates ``u``, ``v``)."""
    idx = np.arange(u.shape[0])
    m = idx.shape[0]
    changed = True
    while changed and m > 2:
        changed = False
        out = np.empty(m, dtype=np.int64)
        out[0] = idx[0]
        k = 1
        for i in range(1, m - 1):
            a, b = out[k - 1], idx[i + 1]
            if segment_free_uv(blocked, u[a], v[a], u[b], v[b]):
                changed = True  # drop idx[i]
            else:
                out[k] = idx[i]
                k += 1
        out[k] = idx[m - 1]
        idx = out[: k + 1]
        m = k + 1
    return idx


def refine_grid_path(
    env: GridEnv, path: np.ndarray, *, stop: Callable[[], bool] | None = None
) -> np.ndarray:
    """``path`` string-pulled by ``metrics.refine`` under the grid's line of sight, bends
    snapped to lattice points; never longer, endpoints kept. ``stop`` (the budget's deadline)
    ends the sweeps early, with a path that is still never longer."""
    tol = metrics.REFINE_TOL * env.resolution  # in cells, like the line of sight's rounding
    return metrics.refine(path, line_of_sight(env), snap=lattice_snap(env), tol=tol, stop=stop)


def lattice_snap(
    env: GridEnv, within: float = SNAP
) -> Callable[[tuple[float, float]], tuple[float, float]]:
    """Round each coordinate of a world point lying ``within`` cells of a grid line onto it
    (shortest grid paths bend at cell corners; the exact corner keeps the length exact)."""
    ox, oy = env.origin
    res = env.resolution

    def onto_line(value: float, origin: float) -> float:
        cells = (value - origin) / res
        line = round(cells)
        return origin + line * res if abs(cells - line) < within else value

    def snap(point: tuple[float, float]) -> tuple[float, float]:
        return onto_line(point[0], ox), onto_line(point[1], oy)

    return snap


def vertex_cells(env: GridEnv, path: np.ndarray) -> np.ndarray:
    """``(N, 2)`` row, col of a free cell whose closure holds each vertex (a bend on a corner
    touches blocked cells too).

    Strategy: try the containing cell of the vertex nudged by ``±NUDGE`` cells along each axis,
    all vertices at once, and keep the first nudge that lands in a free cell."""
    h, w = env.shape
    uv = env.to_grid_coords(path)
    cells = np.full((len(uv), 2), -1, dtype=np.int64)
    for du, dv in ((0.0, 0.0), (-1, -1), (1, -1), (-1, 1), (1, 1)):
        guess = uv + NUDGE * np.array([du, dv])
        row = np.clip(np.floor(guess[:, 1]), 0, h - 1).astype(np.int64)
        col = np.clip(np.floor(guess[:, 0]), 0, w - 1).astype(np.int64)
        take = (cells[:, 0] < 0) & ~env.blocked[row, col]
        cells[take] = np.column_stack([row, col])[take]
    return cells
