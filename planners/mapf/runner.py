"""The one way a MAPF problem gets solved: validate, prove reachability, solve, re-check, measure.

Every caller (the service's workers, tests, benchmarks) goes through ``run``. Agents whose goal
lies in another connected component than their start are reported as ``NO_VALID_PATH`` before
any solver runs (proved). Every solution is re-checked by the independent checker
(``planners.mapf.checker``); a conflict there is a solver bug and raises, it is never returned.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planners.mapf.checker import find_conflicts
from planners.mapf.instance import (
    UNREACHABLE,
    GoalBehavior,
    Graph,
    MapfProblem,
    MapfResult,
    distance_table,
)
from planners.mapf.pibt import seed_numba
from planners.mapf.registry import MAPF_REGISTRY, MapfSolverSpec
from planners.params import as_dict, build_params
from planners.problem import Budget, InvalidInput, Status


def spec_for(name: str) -> MapfSolverSpec:
    try:
        return MAPF_REGISTRY[name]
    except KeyError:
        raise InvalidInput(
            f"Unknown MAPF algorithm {name!r}; available: {sorted(MAPF_REGISTRY)}.",
            code="INVALID_PLANNER",
            field="algorithm",
        ) from None


def validate(problem: MapfProblem) -> None:
    """Raise ``InvalidInput`` naming the agent whose start or goal is off the map, blocked, or
    shared with another agent."""
    h, w = problem.blocked.shape
    for which, cells in (("start", problem.starts), ("goal", problem.goals)):
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        outside = (rc[:, 0] < 0) | (rc[:, 0] >= h) | (rc[:, 1] < 0) | (rc[:, 1] >= w)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise InvalidInput(
                f"Agent {i}: {which} cell (row {rc[i, 0]}, col {rc[i, 1]}) is outside the "
                f"{h}x{w} grid.",
                field=f"agents.{i}.{which}",
            )
        blocked = problem.blocked[rc[:, 0], rc[:, 1]]
        if blocked.any():
            i = int(np.flatnonzero(blocked)[0])
            raise InvalidInput(
                f"Agent {i}: {which} cell (row {rc[i, 0]}, col {rc[i, 1]}) is blocked.",
                field=f"agents.{i}.{which}",
            )
        flat = rc[:, 0] * w + rc[:, 1]
        order = np.argsort(flat, kind="stable")
        dup = np.flatnonzero(flat[order][1:] == flat[order][:-1])
        if dup.size:
            a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
            raise InvalidInput(
                f"Agents {a} and {b} have the same {which} cell (row {rc[a, 0]}, col "
                f"{rc[a, 1]}); every agent needs its own.",
                field=f"agents.{b}.{which}",
            )


def run(
    name: str,
    problem: MapfProblem,
    params: dict[str, Any] | None = None,
    *,
    seed: int | None = None,
    budget: Budget | None = None,
) -> MapfResult:
    """Solve ``problem`` with the registered MAPF solver ``name``; see the module docstring."""
    t0 = time.perf_counter()
    spec = spec_for(name)
    built: Any = build_params(spec.params, params)
    budget = budget or Budget()
    if seed is None:
        seed = int(np.random.default_rng().integers(0, 2**63 - 1))
    rng = np.random.Generator(np.random.PCG64(seed))
    validate(problem)

    def finish(result: MapfResult) -> MapfResult:
        result.seed = seed
        result.params = as_dict(built)
        result.planning_time_ms = (time.perf_counter() - t0) * 1000.0
        return result

    graph = Graph.from_blocked(problem.blocked)
    starts = graph.vertices_of(problem.starts).astype(np.int32)
    goals = graph.vertices_of(problem.goals).astype(np.int32)
    dist = distance_table(graph, goals)
    own = dist[np.arange(problem.agents), starts].astype(np.int64)
    cut = np.flatnonzero(own >= UNREACHABLE)
    if cut.size:
        i = int(cut[0])
        message = f"agent {i}'s goal is not connected to its start"
        return finish(MapfResult(Status.NO_VALID_PATH, message=message))
    lower_bound = int(own.sum())
    stop = budget.exhausted()
    if stop is not None:
        return finish(MapfResult(stop, lower_bound=lower_bound))
    seed_numba(int(rng.integers(0, 2**31 - 1)))
    result, vertex_paths = spec.plan(
        problem, graph, dist, starts, goals, built, rng=rng, budget=budget
    )
    result.lower_bound = lower_bound
    if result.status is Status.SOLVED and vertex_paths is not None:
        paths = [graph.cells_of(p) for p in vertex_paths]
        conflicts = find_conflicts(
            problem.blocked,
            problem.starts,
            problem.goals,
            paths,
            goal_behavior=problem.goal_behavior.value,
        )
        if conflicts:  # a solver bug: never hide it, never return it
            raise RuntimeError(f"MAPF solver {name!r} returned {conflicts[0].describe()}")
        costs = np.array([len(p) - 1 for p in paths], dtype=np.int64)
        result.paths = paths
        result.costs = costs
        result.sum_of_costs = int(costs.sum())
        result.makespan = int(costs.max()) if costs.size else 0
        result.suboptimality = result.sum_of_costs / lower_bound if lower_bound else 1.0
    elif result.status is Status.SOLVED:
        raise RuntimeError(f"MAPF solver {name!r} reported SOLVED without paths")
    return finish(result)


def warm_up() -> None:
    """Run every MAPF solver once on a tiny map so numba's compiled code is loaded."""
    blocked = np.zeros((3, 4), dtype=bool)
    blocked[1, 1:3] = True
    starts = np.array([[0, 0], [2, 3]])
    goals = np.array([[2, 3], [0, 0]])
    for behavior in GoalBehavior:
        problem = MapfProblem(blocked, starts, goals, goal_behavior=behavior)
        for name, spec in MAPF_REGISTRY.items():
            run(name, problem, dict(spec.warm_params), seed=0, budget=Budget(30.0))
