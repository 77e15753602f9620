"""CBS: conflict-based search (Sharon, Stern, Felner & Sturtevant 2015, Artificial Intelligence
219), optimal for ``sum_of_costs``.

The high level is a best-first search over a binary constraint tree. A node holds one path per
agent, each shortest under that agent's constraints (space-time A*,
``planners.mapf.spacetime``); its cost is the sum of the paths' costs. The first conflict of
the cheapest node is split into two children: a vertex conflict of agents a and b at (v, t)
forbids (v, t) to a in one child and to b in the other, an edge conflict forbids each agent its
move at t. A node without conflicts is an optimal solution. Ties between equally cheap nodes go
to fewer conflicts, and the low level prefers, among its shortest paths, those with fewer
conflicts with the other agents' current paths (the conflict-avoidance table of the same
paper, §"CAT"). For small teams: the tree grows exponentially with the number of conflicts.

With ``objective: makespan`` nodes are ordered by (makespan, sum of costs): the result is
conflict-free but makespan-optimality is not guaranteed (the low level minimises each agent's
own cost). An instance without solution makes CBS run until its time limit (TIMEOUT); the
unreachable case is proved before any solver runs.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from numba import njit

from planners.mapf.instance import GoalBehavior, Graph, MapfProblem, MapfResult, Objective
from planners.mapf.spacetime import FOREVER, search
from planners.params import param
from planners.problem import Budget, Status

VERTEX, EDGE = 0, 1
PROBE = 4  # conflicts classified per expansion (ICBS prioritisation)


@dataclass(frozen=True)
class CbsParams:
    max_nodes: int = param(
        1_000_000, doc="High-level nodes after which CBS gives up (TIMEOUT).", ge=1, le=100_000_000
    )


@dataclass(frozen=True)
class _Constraint:
    kind: int
    t: int
    v: int
    u: int = -1  # the move's target of an edge constraint (v → u between t and t + 1)


@dataclass(eq=False)
class _Node:
    constraints: tuple[tuple[_Constraint, ...], ...]
    paths: list[np.ndarray]
    cost: int
    makespan: int
    conflicts: int
    first: np.ndarray  # the earliest conflicts, rows (kind, a, b, t, v, u); empty: none


@njit(cache=True)
def _conflicts(padded, lengths, disappear, limit):  # type: ignore[no-untyped-def]
    """Count of conflicting pairs over time and the earliest ``limit`` conflicts as rows
    (kind, a, b, t, v, u), earliest first."""
    n, horizon = padded.shape
    found = np.full((limit, 6), -1, dtype=np.int64)
    count = 0
    for t in range(horizon):
        for a in range(n):
            if disappear and t >= lengths[a]:
                continue
            va = padded[a, t]
            for b in range(a + 1, n):
                if disappear and t >= lengths[b]:
                    continue
                vb = padded[b, t]
                row = (-1, -1, -1, -1, -1, -1)
                if va == vb:
                    row = (VERTEX, a, b, t, va, -1)
                elif t + 1 < horizon and not (
                    disappear and (t + 1 >= lengths[a] or t + 1 >= lengths[b])
                ):
                    if padded[a, t + 1] == vb and padded[b, t + 1] == va:
                        row = (EDGE, a, b, t, va, vb)
                if row[0] >= 0:
                    if count < limit:
                        for k in range(6):
                            found[count, k] = row[k]
                    count += 1
    return count, found[: min(count, limit)]


def _pad(paths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    lengths = np.array([p.shape[0] for p in paths], dtype=np.int64)
    horizon = int(lengths.max())
    padded = np.empty((len(paths), horizon), dtype=np.int32)
    for i, p in enumerate(paths):
        padded[i, : p.shape[0]] = p
        padded[i, p.shape[0] :] = p[-1]
    return padded, lengths


def _low_level(
    i: int,
    constraints: tuple[_Constraint, ...],
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    others: np.ndarray,
    disappear: bool,
    max_expansions: int,
) -> tuple[np.ndarray, int]:
    size = graph.size
    horizon = 1 + max((c.t + 1 for c in constraints), default=0)
    occupied = np.full((horizon + 1, size), -1, dtype=np.int32)
    edges = []
    goal_free_after = -1
    for k, c in enumerate(constraints):
        if c.kind == VERTEX:
            occupied[c.t, c.v] = k
            if c.v == goals[i]:
                goal_free_after = max(goal_free_after, c.t)
        else:
            edges.append((c.t * size + c.v) * size + c.u)
    edge_keys = np.array(sorted(edges), dtype=np.int64)
    return search(  # type: ignore[no-any-return]
        graph.neighbours, graph.degree, dist[i], int(starts[i]), int(goals[i]), occupied,
        np.full(size, FOREVER, dtype=np.int32), edge_keys, goal_free_after, others, horizon,
        disappear, max_expansions,
    )  # fmt: skip


def _avoidance(paths: list[np.ndarray], skip: int, size: int, disappear: bool) -> np.ndarray:
    """(T, V) count of the other agents' plans at each (t, v)."""
    horizon = max(p.shape[0] for p in paths) + 1
    table = np.zeros((horizon, size), dtype=np.int32)
    for j, p in enumerate(paths):
        if j == skip:
            continue
        table[np.arange(p.shape[0]), p] += 1
        if not disappear:
            table[p.shape[0] :, p[-1]] += 1
    return table


def plan(
    problem: MapfProblem,
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    params: CbsParams,
    *,
    rng: np.random.Generator,
    budget: Budget,
    max_expansions: int = 10_000_000,
) -> tuple[MapfResult, list[np.ndarray] | None]:
    """CBS; the result and the per-agent vertex paths when solved."""
    n = starts.shape[0]
    disappear = problem.goal_behavior is GoalBehavior.DISAPPEAR
    makespan_first = problem.objective is Objective.MAKESPAN
    expanded = 0
    paths: list[np.ndarray] = []
    for i in range(n):
        empty_cat = np.zeros((0, 0), dtype=np.int32)
        path, used = _low_level(i, (), graph, dist, starts, goals, empty_cat, disappear,
                                max_expansions)  # fmt: skip
        expanded += abs(used)
        paths.append(path)

    def make(constraints: tuple[tuple[_Constraint, ...], ...], paths: list[np.ndarray]) -> _Node:
        padded, lengths = _pad(paths)
        count, first = _conflicts(padded, lengths, disappear, PROBE)
        cost = int((lengths - 1).sum())
        return _Node(constraints, paths, cost, int(lengths.max()) - 1, count, first)

    root = make(tuple(() for _ in range(n)), paths)
    counter = 0

    def key(node: _Node) -> tuple[int, ...]:
        nonlocal counter
        counter += 1
        if makespan_first:
            return (node.makespan, node.cost, node.conflicts, counter)
        return (node.cost, node.conflicts, counter)

    open_: list[tuple[tuple[int, ...], _Node]] = [(key(root), root)]
    nodes = 1
    while open_:
        _, node = heapq.heappop(open_)
        if node.first.shape[0] == 0:
            result = MapfResult(Status.SOLVED, expanded=expanded, iterations=nodes)
            return result, node.paths
        stop = budget.exhausted(nodes if nodes >= params.max_nodes else 0)
        if nodes >= params.max_nodes:
            stop = Status.TIMEOUT
        if stop is not None:
            return MapfResult(stop, expanded=expanded, iterations=nodes), None
        if nodes % 64 == 0:
            budget.report(nodes, float(node.cost))
        # ICBS's conflict prioritisation: among the earliest PROBE conflicts, split the
        # first cardinal one (both children cost more), else a semi-cardinal one, else the first
        best: list[tuple[int, _Constraint, np.ndarray | None]] | None = None
        best_rank = -1
        for row in node.first:
            kind, a, b, t, v, u = (int(x) for x in row)
            if kind == VERTEX:
                splits = ((a, _Constraint(VERTEX, t, v)), (b, _Constraint(VERTEX, t, v)))
            else:
                splits = ((a, _Constraint(EDGE, t, v, u)), (b, _Constraint(EDGE, t, u, v)))
            children: list[tuple[int, _Constraint, np.ndarray | None]] = []
            rank = 0
            for agent, constraint in splits:
                mine = (*node.constraints[agent], constraint)
                cat = _avoidance(node.paths, agent, graph.size, disappear)
                path, used = _low_level(agent, mine, graph, dist, starts, goals, cat, disappear,
                                        max_expansions)  # fmt: skip
                expanded += abs(used)
                found = path if path.shape[0] else None
                if found is None or found.shape[0] > node.paths[agent].shape[0]:
                    rank += 1
                children.append((agent, constraint, found))
            if rank > best_rank:
                best, best_rank = children, rank
            if rank == 2:
                break
        assert best is not None
        for agent, constraint, replanned in best:
            if replanned is None:
                continue  # no path under these constraints: prune the child
            mine = (*node.constraints[agent], constraint)
            child_paths = list(node.paths)
            child_paths[agent] = replanned
            constraints = (*node.constraints[:agent], mine, *node.constraints[agent + 1 :])
            child = make(constraints, child_paths)
            nodes += 1
            heapq.heappush(open_, (key(child), child))
    message = "CBS closed every constraint node without a solution"
    return MapfResult(
        Status.NO_VALID_PATH, expanded=expanded, iterations=nodes, message=message
    ), None
