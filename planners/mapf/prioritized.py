"""Prioritized planning: agents one after another, each by space-time A* around the reservations
of those before it (Silver 2005, "Cooperative pathfinding", AIIDE; Erdmann & Lozano-Pérez 1987).

The classic baseline fleet managers use: a reservation table of (cell, time) → agent, plus the
goal cell of every planned agent held for ever from its arrival on ("stay"). An agent may end
at its goal only after the last reservation of that cell. The order is longest distance first
(or the request's order); when an agent finds no path the whole plan restarts in a random order
(Bennewitz, Burgard & Thrun 2002), up to ``restarts`` times within the time limit. Prioritized
planning is incomplete: when every order failed the status is ``LOCAL_MINIMUM``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.mapf.instance import GoalBehavior, Graph, MapfProblem, MapfResult
from planners.mapf.spacetime import FOREVER, search
from planners.params import param
from planners.problem import Budget, Status


@dataclass(frozen=True)
class PrioritizedParams:
    order: str = param(
        "longest_first",
        doc="Priority order: longest start-goal distance first, or the request's order.",
        choices=("longest_first", "given"),
    )
    restarts: int = param(
        100, doc="Random orders tried after the first one fails.", ge=0, le=100_000
    )
    max_expansions: int = param(
        1_000_000, doc="Space-time A* expansions per agent.", ge=1, le=100_000_000
    )


def plan(
    problem: MapfProblem,
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    params: PrioritizedParams,
    *,
    rng: np.random.Generator,
    budget: Budget,
) -> tuple[MapfResult, list[np.ndarray] | None]:
    """Prioritized planning; the result and the per-agent vertex paths when solved."""
    n = starts.shape[0]
    if params.order == "longest_first":
        order = np.argsort(-dist[np.arange(n), starts], kind="stable")
    else:
        order = np.arange(n)
    expanded = 0
    failed_agent = -1
    for attempt in range(params.restarts + 1):
        if attempt > 0:
            order = rng.permutation(n)
        paths, used, failed_agent = _attempt(problem, graph, dist, starts, goals, order, params,
                                             budget)  # fmt: skip
        expanded += used
        budget.report(attempt + 1, None)
        if paths is not None:
            return MapfResult(Status.SOLVED, expanded=expanded, iterations=attempt + 1), paths
        stop = budget.exhausted()
        if stop is not None:
            return MapfResult(stop, expanded=expanded, iterations=attempt + 1), None
    message = (
        f"prioritized planning found no path for agent {failed_agent} in any of "
        f"{params.restarts + 1} orders (it is incomplete; try lacam)"
    )
    result = MapfResult(
        Status.LOCAL_MINIMUM, expanded=expanded, iterations=params.restarts + 1, message=message
    )
    return result, None


def _attempt(
    problem: MapfProblem,
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    order: np.ndarray,
    params: PrioritizedParams,
    budget: Budget,
) -> tuple[list[np.ndarray] | None, int, int]:
    n = starts.shape[0]
    size = graph.size
    disappear = problem.goal_behavior is GoalBehavior.DISAPPEAR
    occupied = np.full((64, size), -1, dtype=np.int32)
    forever_from = np.full(size, FOREVER, dtype=np.int32)
    last_held = np.full(size, -1, dtype=np.int32)
    no_edges = np.empty(0, dtype=np.int64)
    no_conflicts = np.empty((0, 0), dtype=np.int32)
    horizon = 0
    paths: list[np.ndarray] = [np.empty(0, np.int32)] * n
    expanded = 0
    for rank, i in enumerate(order):
        if rank % 32 == 0 and budget.exhausted() is not None:
            return None, expanded, int(i)
        path, used = search(
            graph.neighbours, graph.degree, dist[i], int(starts[i]), int(goals[i]), occupied,
            forever_from, no_edges, int(last_held[goals[i]]), no_conflicts, horizon, disappear,
            params.max_expansions,
        )  # fmt: skip
        expanded += abs(used)
        if path.shape[0] == 0:
            return None, expanded, int(i)
        end = path.shape[0]
        if end + 1 > occupied.shape[0]:
            grown = np.full((max(2 * occupied.shape[0], end + 1), size), -1, dtype=np.int32)
            grown[: occupied.shape[0]] = occupied
            occupied = grown
        occupied[np.arange(end), path] = i
        last_held[path] = np.maximum(last_held[path], np.arange(end, dtype=np.int32))
        if not disappear:
            forever_from[path[-1]] = end - 1
        horizon = max(horizon, end)
        paths[i] = path
    return paths, expanded, -1
