"""Prioritized planning: agents one after another, each by space-time A* around the reservations
of those before it (Silver 2005, "Cooperative pathfinding", AIIDE; Erdmann & Lozano-Pérez 1987).

The classic baseline fleet managers use: a reservation table of (cell, time) → agent, plus the
goal cell of every planned agent held for ever from its arrival on ("stay"). An agent may end
at its goal only after the last reservation of that cell. The first order is longest distance
first (or the request's order); when an agent finds no path the whole plan restarts, up to
``restarts`` times within the time limit, alternately with the failing agent moved to the
front and in a random order (Bennewitz, Burgard & Thrun 2002, search over priority schemes).

Our extension: after the first solution, up to ``improve_orders`` further orders (the request's
order or longest first, whichever was not first, shortest first, then random ones) are planned
and the cheapest plan for the objective is kept; an order is abandoned as soon as its partial
cost reaches the best plan's (the agents' costs only add up), and the search ends early when the
plan's cost equals the lower bound. Prioritized planning is incomplete: when every order failed
the status is ``LOCAL_MINIMUM``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.mapf.instance import (
    GoalBehavior,
    Graph,
    MapfProblem,
    MapfResult,
    Objective,
    plan_cost,
)
from planners.mapf.spacetime import FOREVER, search
from planners.params import param
from planners.problem import Budget, Status


@dataclass(frozen=True)
class PrioritizedParams:
    order: str = param(
        "longest_first",
        doc="First priority order: longest start-goal distance first, or the request's order.",
        choices=("longest_first", "given"),
    )
    restarts: int = param(
        100,
        doc="Orders tried after the first one fails: the failing agent moved to the front "
        "(alternating with a random order).",
        ge=0,
        le=100_000,
    )
    improve_orders: int = param(
        8,
        doc="After the first solution, up to this many further orders (the request's order or "
        "longest first, shortest first, then random ones) are planned and the cheapest plan "
        "kept (our extension); an order is abandoned as soon as its partial cost reaches the "
        "best. 0 returns the first solution.",
        ge=0,
        le=100_000,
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
    own = dist[np.arange(n), starts]
    longest = np.argsort(-own, kind="stable")
    given = np.arange(n)
    order = longest if params.order == "longest_first" else given
    makespan = problem.objective is Objective.MAKESPAN
    bound = int(own.max()) if makespan and n else int(own.sum())
    expanded = 0
    failed_agent = -1
    attempts = 0
    failures = 0
    best: list[np.ndarray] | None = None
    best_cost: tuple[int, int] | None = None
    improving = [given if params.order == "longest_first" else longest,
                 np.argsort(own, kind="stable")]  # fmt: skip
    while True:
        attempts += 1
        paths, used, failed_agent = _attempt(problem, graph, dist, starts, goals, order, params,
                                             budget, best_cost, makespan)  # fmt: skip
        expanded += used
        if paths is not None:
            cost = plan_cost(paths, makespan)
            if best_cost is None or cost < best_cost:
                best, best_cost = paths, cost
            budget.report(attempts, float(best_cost[0]))
        elif best is None:
            failures += 1
            budget.report(attempts, None)
        if budget.exhausted() is not None:
            break
        if best is None:
            if failures > params.restarts:
                break
            if failures % 2 == 1 and failed_agent >= 0:  # the agent that failed goes first
                order = np.concatenate(([failed_agent], order[order != failed_agent]))
            else:
                order = rng.permutation(n)
        else:
            assert best_cost is not None
            improved = attempts - failures - 1  # orders tried since the first solution
            if improved >= params.improve_orders or best_cost[0] <= bound:
                break
            order = improving[improved] if improved < len(improving) else rng.permutation(n)
    if best is not None:
        return MapfResult(Status.SOLVED, expanded=expanded, iterations=attempts), best
    stop = budget.exhausted()
    if stop is not None:
        return MapfResult(stop, expanded=expanded, iterations=attempts), None
    message = (
        f"prioritized planning found no path for agent {failed_agent} in any of "
        f"{attempts} orders (it is incomplete; try lacam)"
    )
    result = MapfResult(Status.LOCAL_MINIMUM, expanded=expanded, iterations=attempts,
                        message=message)  # fmt: skip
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
    cutoff: tuple[int, int] | None,
    makespan: bool,
) -> tuple[list[np.ndarray] | None, int, int]:
    """Plan the agents in ``order``: the paths, the expansions, the agent that failed (-1).
    Gives up (None, ..., -1) once the partial objective reaches ``cutoff``'s."""
    n = starts.shape[0]
    soc = span = 0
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
        soc += end - 1
        span = max(span, end - 1)
        if cutoff is not None and (span if makespan else soc) >= cutoff[0]:
            return None, expanded, -1  # cannot be strictly cheaper than the best plan
    return paths, expanded, -1
