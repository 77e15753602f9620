"""The MAPF nouns: problem, result, and the graph every solver searches.

Solvers work on *vertices*: the free cells of the grid numbered in row-major order. ``Graph``
keeps the mapping both ways and a neighbour table (up to four 4-neighbours per vertex, ``-1``
padded); ``distance_table`` runs one breadth-first search per goal (the exact single-agent
distances: the heuristic of every solver and the lower bound of the result).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numba import njit

from planners.problem import Status

UNREACHABLE = np.iinfo(np.int32).max // 4  # distance to a goal in another component


class GoalBehavior(StrEnum):
    STAY = "stay"
    DISAPPEAR = "disappear"


class Objective(StrEnum):
    SUM_OF_COSTS = "sum_of_costs"
    MAKESPAN = "makespan"


@dataclass(frozen=True, eq=False)
class MapfProblem:
    """A grid (``True`` = blocked, rows top first) and one (row, col) start and goal per agent."""

    blocked: np.ndarray
    starts: np.ndarray  # (N, 2) int (row, col)
    goals: np.ndarray  # (N, 2) int (row, col)
    goal_behavior: GoalBehavior = GoalBehavior.STAY
    objective: Objective = Objective.SUM_OF_COSTS

    def __post_init__(self) -> None:  # accept the wire strings
        object.__setattr__(self, "goal_behavior", GoalBehavior(self.goal_behavior))
        object.__setattr__(self, "objective", Objective(self.objective))

    @property
    def agents(self) -> int:
        return int(self.starts.shape[0])


@dataclass
class MapfResult:
    """What every MAPF solver returns. ``paths[i]`` is agent i's ``(T_i + 1, 2)`` array of
    (row, col) cells, one per time step from t = 0 to its last arrival at its goal T_i."""

    status: Status
    paths: list[np.ndarray] | None = None
    points: list[np.ndarray] | None = None  # world points of ``paths`` (filled by the caller)
    costs: np.ndarray | None = None
    sum_of_costs: int | None = None
    makespan: int | None = None
    lower_bound: int | None = None
    suboptimality: float | None = None
    expanded: int | None = None
    iterations: int | None = None
    first_solution_ms: float | None = None
    planning_time_ms: float = 0.0
    seed: int | None = None
    params: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    message: str = ""

    @property
    def solved(self) -> bool:
        return self.status is Status.SOLVED and self.paths is not None


@dataclass(frozen=True, eq=False)
class Graph:
    """Free cells as vertices 0..V-1 (row-major), their 4-neighbours and the cell mapping."""

    width: int
    cell: np.ndarray  # (V,) flat cell index (row * width + col) of each vertex
    vertex: np.ndarray  # (H * W,) vertex of each cell, -1 for blocked cells
    neighbours: np.ndarray  # (V, 4) int32, -1 padded
    degree: np.ndarray  # (V,) int32

    @property
    def size(self) -> int:
        return int(self.cell.shape[0])

    @staticmethod
    def from_blocked(blocked: np.ndarray) -> Graph:
        h, w = blocked.shape
        free = ~np.asarray(blocked, dtype=bool)
        cell = np.flatnonzero(free.ravel()).astype(np.int64)
        vertex = np.full(h * w, -1, dtype=np.int32)
        vertex[cell] = np.arange(cell.size, dtype=np.int32)
        rows, cols = np.divmod(cell, w)
        neighbours = np.full((cell.size, 4), -1, dtype=np.int32)
        for k, (dr, dc) in enumerate(((-1, 0), (0, 1), (1, 0), (0, -1))):
            r, c = rows + dr, cols + dc
            inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            target = np.full(cell.size, -1, dtype=np.int32)
            target[inside] = vertex[r[inside] * w + c[inside]]
            neighbours[:, k] = target
        # Strategy: sort each row so real neighbours come first and -1 padding last.
        order = np.argsort(neighbours < 0, axis=1, kind="stable")
        neighbours = np.take_along_axis(neighbours, order, axis=1)
        degree = (neighbours >= 0).sum(axis=1).astype(np.int32)
        return Graph(w, cell, vertex, np.ascontiguousarray(neighbours), degree)

    def vertices_of(self, cells: np.ndarray) -> np.ndarray:
        """(N, 2) (row, col) cells to vertices (-1 for blocked cells)."""
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        out: np.ndarray = self.vertex[rc[:, 0] * self.width + rc[:, 1]]
        return out

    def cells_of(self, vertices: np.ndarray) -> np.ndarray:
        """Vertices to (N, 2) (row, col) cells."""
        flat = self.cell[np.asarray(vertices, dtype=np.int64)]
        return np.column_stack(np.divmod(flat, self.width))


@njit(cache=True)
def _bfs_into(neighbours: np.ndarray, source: int, out: np.ndarray, queue: np.ndarray) -> None:
    out[:] = UNREACHABLE
    out[source] = 0
    queue[0] = source
    head, tail = 0, 1
    while head < tail:
        v = queue[head]
        head += 1
        d = out[v] + 1
        for k in range(neighbours.shape[1]):
            u = neighbours[v, k]
            if u < 0:
                break
            if out[u] > d:
                out[u] = d
                queue[tail] = u
                tail += 1


@njit(cache=True)
def _distance_table(neighbours: np.ndarray, goals: np.ndarray) -> np.ndarray:
    n = goals.shape[0]
    size = neighbours.shape[0]
    table = np.empty((n, size), dtype=np.int32)
    queue = np.empty(size, dtype=np.int32)
    for i in range(n):
        _bfs_into(neighbours, goals[i], table[i], queue)
    return table


def distance_table(graph: Graph, goals: np.ndarray) -> np.ndarray:
    """(N, V) int32: 4-connected distance from every vertex to agent i's goal vertex."""
    return _distance_table(graph.neighbours, np.asarray(goals, dtype=np.int32))


def plan_cost(paths: list[np.ndarray], makespan: bool) -> tuple[int, int]:
    """(objective, the other one) of a plan, from its paths: compared lexicographically."""
    costs = [p.shape[0] - 1 for p in paths]
    soc, span = sum(costs), max(costs, default=0)
    return (span, soc) if makespan else (soc, span)


def paths_from_configs(configs: np.ndarray, goals: np.ndarray, disappear: bool) -> list[np.ndarray]:
    """Per-agent vertex paths from a (T + 1, N) array of configurations (-1 = gone), each cut
    after its last arrival at its goal."""
    out = []
    for i in range(configs.shape[1]):
        column = configs[:, i]
        if disappear:
            end = int(np.flatnonzero(column >= 0)[-1])
        else:
            away = np.flatnonzero(column != goals[i])
            end = int(away[-1]) + 1 if away.size else 0
        out.append(np.ascontiguousarray(column[: end + 1]))
    return out


def reservations(paths: list[np.ndarray], *, stay: bool) -> dict[tuple[int, int], list[list[int]]]:
    """Cell → time slots ``[t_from, t_to, agent]`` (inclusive; ``t_to`` -1 = for ever, an agent
    resting at its goal), in time order: what a fleet manager reserves."""
    table: dict[tuple[int, int], list[list[int]]] = {}
    for agent, cells in enumerate(paths):
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        change = np.flatnonzero((np.diff(rc, axis=0) != 0).any(axis=1)) + 1
        begins = np.concatenate([[0], change])
        ends = np.concatenate([change - 1, [rc.shape[0] - 1]])
        for k, (b, e) in enumerate(zip(begins.tolist(), ends.tolist(), strict=True)):
            last = k == begins.size - 1
            cell = (int(rc[b, 0]), int(rc[b, 1]))
            table.setdefault(cell, []).append([b, -1 if (last and stay) else e, agent])
    for slots in table.values():
        slots.sort()
    return table
