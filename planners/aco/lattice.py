"""Grid maps as colony graphs, and colony runs back to grid results (shared by the variants).

Nodes are the free cells in row-major order; neighbour slots follow ``motion_offsets``
(orthogonal first, then diagonal) and honour the motion model of ALGORITHMS.md §0 (no corner
cutting unless allowed, and never a squeeze between two blocked cells). Post-processing
(secondary optimisation) is ``metrics.smooth`` with the grid's own line of sight.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners import metrics
from planners.aco.core import ColonyGraph, ColonyRun
from planners.grid import GridEnv, motion_offsets, segment_free_uv
from planners.problem import Convergence, Motion, PlanResult, Problem, RawPath, Status

ELITE = 8  # distinct shortest walks smoothed when secondary optimisation is on


@dataclass(frozen=True)
class Lattice:
    """A grid's free cells as a ``ColonyGraph`` plus what maps nodes back to the grid."""

    env: GridEnv
    graph: ColonyGraph
    cells: np.ndarray  # (n, 2) row, col of each node
    offsets: np.ndarray  # (K, 2) drow, dcol of each slot

    def goal_distance(self) -> np.ndarray:
        """Euclidean distance (metres) of every node's centre to the goal cell's centre."""
        d = self.cells - self.cells[self.graph.goal]
        return np.asarray(np.hypot(d[:, 0], d[:, 1]) * self.env.resolution)

    def targets(self) -> np.ndarray:
        """``(n, K)`` node reached through each slot, clipped to 0 where there is none (use
        with ``graph.neighbours >= 0``)."""
        return np.asarray(np.maximum(self.graph.neighbours, 0))


def lattice(problem: Problem) -> Lattice:
    """The colony graph of ``problem``'s (native, inflated) grid and its start/goal cells."""
    env = problem.env
    assert isinstance(env, GridEnv)
    return grid_lattice(env, problem.motion, _cell(env, problem.start), _cell(env, problem.goal))


def grid_lattice(
    env: GridEnv, motion: Motion, start: tuple[int, int], goal: tuple[int, int]
) -> Lattice:
    free = ~env.blocked
    h, w = free.shape
    index = np.full((h, w), -1, dtype=np.int64)
    cells = np.argwhere(free)
    index[free] = np.arange(len(cells))
    offsets = motion_offsets(motion)
    # Strategy: one (n, K) array of target rows/cols; pad the grid by one blocked ring so every
    # lookup is in range and the border needs no special case.
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    tr = cells[:, :1] + offsets[:, 0]
    tc = cells[:, 1:] + offsets[:, 1]
    ok = padded[tr + 1, tc + 1]
    # A diagonal needs both side cells free; with corner cutting one (never between two blocked
    # cells touching at a corner: the line-of-sight rule forbids it).
    diagonal = (offsets[:, 0] != 0) & (offsets[:, 1] != 0)
    side_a = padded[tr + 1, cells[:, 1:] + 1]
    side_b = padded[cells[:, :1] + 1, tc + 1]
    sides = (side_a | side_b) if motion.allow_corner_cutting else (side_a & side_b)
    ok &= ~diagonal | sides
    neighbours = np.where(ok, index[np.clip(tr, 0, h - 1), np.clip(tc, 0, w - 1)], -1)
    step = np.hypot(offsets[:, 0], offsets[:, 1]) * env.resolution
    edge_length = np.broadcast_to(step, neighbours.shape).copy()
    graph = ColonyGraph(neighbours, edge_length, int(index[start]), int(index[goal]))
    return Lattice(env, graph, cells, offsets)


def _cell(env: GridEnv, point: tuple[float, float]) -> tuple[int, int]:
    cell = env.cell_of(point)
    assert cell is not None  # the runner validated start and goal
    return cell


def grid_result(lat: Lattice, run: ColonyRun, *, smooth: bool, iterations: int) -> PlanResult:
    """The ``PlanResult`` of a colony run: ``raw`` is the colony's best walk (its length is the
    final best-so-far); with ``smooth`` the path is the shortest secondary optimisation of the
    run's elite walks (the best walk first, so never longer than ``raw``)."""
    warnings: list[str] = []
    if run.best_nodes is None:
        status = run.stopped or Status.TIMEOUT
        message = f"no ant reached the goal in {run.convergence.iterations} iteration(s)"
        return PlanResult(status, convergence=run.convergence, message=message)
    if run.stopped is Status.TIMEOUT:
        warnings.append(
            f"budget ran out after {run.convergence.iterations} of {iterations} iterations; "
            "returning the best path so far"
        )
    status = Status.CANCELLED if run.stopped is Status.CANCELLED else Status.SOLVED
    raw = lat.env.cell_centers(lat.cells[run.best_nodes])
    path = raw
    if smooth:
        visible = line_of_sight(lat.env)
        best = np.inf
        for walk in run.elite or [run.best_nodes]:
            centres = lat.env.cell_centers(lat.cells[walk])
            pulled = metrics.smooth(centres, visible)
            if metrics.length(pulled) < best - 1e-9:
                best, path = metrics.length(pulled), pulled
    uv = lat.env.to_grid_coords(path)
    cells = np.column_stack([np.floor(uv[:, 1]), np.floor(uv[:, 0])]).astype(np.int64)
    return PlanResult(
        status,
        path=path,
        cells=cells,
        raw=RawPath(raw, metrics.length(raw), metrics.turns(raw)),
        convergence=run.convergence,
        warnings=warnings,
    )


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


def trivial_result(lat: Lattice) -> PlanResult:
    """Start and goal share a cell: the one-cell path, no iterations."""
    cells = lat.cells[[lat.graph.start]]
    raw = lat.env.cell_centers(cells)
    return PlanResult(
        Status.SOLVED,
        path=raw,
        cells=cells,
        raw=RawPath(raw, 0.0, 0),
        convergence=Convergence.empty(0),
    )
