"""LaCAM: lazy constraints addition search for MAPF (Okumura 2023, AAAI), with LaCAM*'s
anytime refinement (Okumura 2023, IJCAI; "Engineering LaCAM*", AAMAS 2024).

The high level is a depth-first search over *configurations* (every agent's vertex at one time
step). A configuration is not expanded into all its successors – there are up to 5^N – but
lazily: each high-level node keeps a queue of low-level *constraint* nodes ("agent i goes to v"
for the first k agents in the node's priority order, a breadth-first tree), and every visit
pops one constraint set and asks PIBT (``planners.mapf.pibt.configure``) for one successor that
satisfies it. Because the constraint tree eventually enumerates every successor, the search is
complete: when its open stack runs dry without reaching the goal configuration, the instance
has no solution (``NO_VALID_PATH``, proved).

LaCAM* keeps searching after the first solution (within the time limit): nodes whose
f = g + h cannot beat the best goal are pruned, a successor that is already known is connected
to its predecessor and the cheaper g values are propagated through the known graph (Dijkstra on
the explored configurations), and with a small probability the search restarts from the initial
configuration. Edge costs: ``sum_of_costs`` counts the agents not resting at their goal across
the step, ``makespan`` counts 1 per step; h is the sum (or max) of the agents' distances. That
cost model is not the true cost (a robot that leaves its goal and comes back), so each cheaper
goal is re-costed from its paths and kept only when truly cheaper; that true cost is what the
progress reports.

The refinement runs while time remains: it ends at the time limit, after ``refine_s``, when the
plan's cost equals the lower bound (optimal), or after ``patience_s`` without a cheaper plan –
so a call whose plan has converged returns early instead of always taking its whole limit (the
sync endpoint's default limit is 30 s, a job's up to 600 s). With ``lns`` (default) LaCAM* gets
at most half of that time and stops after half of ``patience_s`` without a cheaper plan, and
MAPF-LNS (``planners.mapf.lns``, Li et al. 2021) refines the best plan for the rest: in Python
our LaCAM* runs thousands of iterations a second, not the paper's millions, and replanning
small groups of agents improves the sum of costs far more in that time on open maps.

Repairs: none of the papers' rules are changed; "disappear" agents are forced out of the map on
arrival (one low-level choice, -1), which the papers do not cover.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from planners.mapf import lns
from planners.mapf.instance import (
    GoalBehavior,
    Graph,
    MapfProblem,
    MapfResult,
    Objective,
    paths_from_configs,
    plan_cost,
)
from planners.mapf.pibt import Workspace, configure, initial_priority, update_priorities
from planners.params import param
from planners.problem import Budget, Status

# With MAPF-LNS after it, LaCAM* gets at most this share of the refinement time and of
# patience_s (it stalls early on open maps, LNS does not; on crowded maps it is the better one)
STAR_SHARE = 0.5
RESTART_RATE = 0.001  # LaCAM*: chance of re-inserting the initial node instead of a known one
CHECK_EVERY = 16  # high-level iterations between budget checks
# Explored configurations x agents kept at most (each entry ~16 bytes: vertex, priority, order):
# about 200 MB, whatever the team size; past it lacam stops (refinement) or gives up (TIMEOUT).
MEMORY_ENTRIES = 12_000_000


@dataclass(frozen=True)
class LacamParams:
    refine_s: float = param(
        86_400.0,
        doc="Longest anytime refinement after the first solution (s); it also ends at "
        "time_limit_s, when the plan's cost equals the lower bound (proved optimal) or after "
        "patience_s without a cheaper plan. Default: while time remains. 0 returns the first "
        "solution.",
        ge=0.0,
        le=86_400.0,
    )
    patience_s: float = param(
        2.0,
        doc="The refinement stops after this many seconds without a cheaper plan (so a call "
        "whose plan has converged returns before its time limit); 86400 refines until the "
        "time limit.",
        gt=0.0,
        le=86_400.0,
    )
    swap: bool = param(True, doc="LaCAM2's swap operation in the PIBT configuration generator.")
    free_first: bool = param(
        True,
        doc="pibt's free-cell-first tie-breaking in the configuration generator (cheaper first "
        "plans); switched off for the rest of the search when no solution is found within "
        "1000 + 4 x the longest agent distance iterations (very dense instances need pushes).",
    )
    lns: bool = param(
        True,
        doc="After LaCAM*'s refinement (at most half of the refinement time, or until it "
        "stalls for patience_s), spend the rest on MAPF-LNS (replanning groups of 8 agents by "
        "space-time A*) instead of LaCAM* alone.",
    )


@dataclass(eq=False)
class _Node:
    config: np.ndarray
    parent: _Node | None
    g: int
    h: int
    priority: np.ndarray
    order: np.ndarray
    neighbours: dict[_Node, int] = field(default_factory=dict)  # → edge cost
    tree: deque[tuple[np.ndarray, np.ndarray]] = field(default_factory=deque)

    @property
    def f(self) -> int:
        return self.g + self.h


class _Costs:
    """Edge cost and heuristic of the objective."""

    def __init__(self, dist: np.ndarray, goals: np.ndarray, problem: MapfProblem) -> None:
        self.dist = dist
        self.goals = goals
        self.rows = np.arange(goals.shape[0])
        self.makespan = problem.objective is Objective.MAKESPAN
        self.disappear = problem.goal_behavior is GoalBehavior.DISAPPEAR

    def edge(self, a: np.ndarray, b: np.ndarray) -> int:
        if self.disappear:
            moving = (a >= 0) & (a != self.goals)
        else:
            moving = (a != self.goals) | (b != self.goals)
        if self.makespan:
            return int(moving.any())
        return int(np.count_nonzero(moving))

    def h(self, config: np.ndarray) -> int:
        d = self.dist[self.rows, np.maximum(config, 0)]
        d = np.where(config >= 0, d, 0)
        return int(d.max()) if self.makespan else int(d.sum())

    def is_goal(self, config: np.ndarray) -> bool:
        return bool(((config == self.goals) | (config < 0)).all())


def plan(
    problem: MapfProblem,
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    params: LacamParams,
    *,
    rng: np.random.Generator,
    budget: Budget,
) -> tuple[MapfResult, list[np.ndarray] | None]:
    """LaCAM (and LaCAM* refinement); the result and the per-agent vertex paths."""
    n = starts.shape[0]
    costs = _Costs(dist, goals, problem)
    disappear = costs.disappear
    work = Workspace(graph, n)
    nb, degree = graph.neighbours, graph.degree
    empty = np.empty(0, dtype=np.int32)
    nb_lists = [row[row >= 0].tolist() for row in nb]

    def new_node(config: np.ndarray, parent: _Node | None, g: int) -> _Node:
        if parent is None:
            priority = initial_priority(dist, np.maximum(config, 0), graph.size)
        else:
            priority = parent.priority.copy()
            update_priorities(priority, config, goals)
        order = np.argsort(-priority, kind="stable").astype(np.int32)
        node = _Node(config, parent, g, costs.h(config), priority, order)
        node.tree.append((empty, empty))
        if parent is not None:
            parent.neighbours[node] = g - parent.g
        return node

    root = new_node(starts.astype(np.int32), None, 0)
    explored: dict[bytes, _Node] = {root.config.tobytes(): root}
    open_: deque[_Node] = deque([root])
    goal: _Node | None = None
    found_at = 0.0
    nxt = np.empty(n, dtype=np.int32)
    iterations = 0
    stop: Status | None = None
    star_deadline = float("inf")
    improved_at = 0.0
    best_g = 0
    star_bound = costs.h(root.config)
    best: tuple[tuple[int, int], list[np.ndarray]] | None = None  # true cost, paths
    star_patience = params.patience_s * (STAR_SHARE if params.lns else 1.0)
    out_of_memory = False
    free_first = params.free_first
    free_first_until = 1000 + 4 * int(dist[np.arange(n), starts].max(initial=0))
    while open_:
        iterations += 1
        if free_first and goal is None and iterations > free_first_until:
            free_first = False  # dense: PIBT needs its pushes (see LacamParams.free_first)
        if iterations % CHECK_EVERY == 0:
            stop = budget.exhausted()
            if stop is not None:
                break
            if goal is not None:
                now_s = budget.elapsed_ms() / 1000.0
                if now_s >= star_deadline or now_s - improved_at >= star_patience:
                    break
                if goal.g <= star_bound:
                    break  # LaCAM*'s cost model cannot go lower
            if len(explored) * max(n, 1) > MEMORY_ENTRIES:
                out_of_memory = True
                break
            if iterations % (CHECK_EVERY * 8) == 0:
                budget.report(iterations, None if best is None else float(best[0][0]))
        node = open_[0]
        if not node.tree:
            open_.popleft()
            continue
        if goal is not None and node.f >= goal.f:
            open_.popleft()
            continue
        if goal is None and costs.is_goal(node.config):
            goal = node
            found_at = budget.elapsed_ms()
            improved_at = found_at / 1000.0
            window = min(params.refine_s, budget.remaining_s())
            star_deadline = improved_at + window * (STAR_SHARE if params.lns else 1.0)
            best_g = goal.g
            plan_now = _extract(goal, goals, disappear)
            best = (plan_cost(plan_now, costs.makespan), plan_now)
            budget.report(iterations, float(best[0][0]))
            if params.refine_s <= 0:
                break
            continue
        if goal is not None and goal.g < best_g:  # LaCAM* found a cheaper way to the goal
            best_g = goal.g
            plan_now = _extract(goal, goals, disappear)
            cost = plan_cost(plan_now, costs.makespan)
            if best is None or cost < best[0]:  # its cost model is not the true cost: check
                best = (cost, plan_now)
                improved_at = budget.elapsed_ms() / 1000.0
                budget.report(iterations, float(cost[0]))
        who, where = node.tree.popleft()
        depth = who.shape[0]
        if depth < n:  # grow the constraint tree by the next agent in priority order
            i = int(node.order[depth])
            v = int(node.config[i])
            if v < 0 or (disappear and v == goals[i]):
                choices = [-1]
            else:
                choices = [*nb_lists[v], v]
                rng.shuffle(choices)
            who_child = np.empty(depth + 1, dtype=np.int32)
            who_child[:depth] = who
            who_child[depth] = i
            for c in choices:
                where_child = np.empty(depth + 1, dtype=np.int32)
                where_child[:depth] = where
                where_child[depth] = c
                node.tree.append((who_child, where_child))
        ok = configure(
            nb, degree, dist, goals, node.config, nxt, work.occ_now, work.occ_next, node.order,
            who, where, work.cand, params.swap, free_first, disappear, work.stack,
        )  # fmt: skip
        if not ok:
            continue
        config = nxt.copy()
        key = config.tobytes()
        known = explored.get(key)
        if known is not None:
            _rewrite(node, known, goal, open_, costs)
            again = known if rng.random() >= RESTART_RATE else root
            if goal is None or again.f < goal.f:
                open_.appendleft(again)
        else:
            child = new_node(config, node, node.g + costs.edge(node.config, config))
            explored[key] = child
            if goal is None or child.f < goal.f:
                open_.appendleft(child)
    result = MapfResult(Status.SOLVED, iterations=iterations, expanded=len(explored))
    if goal is None:
        if stop is not None:
            result.status = stop
        elif out_of_memory:
            result.status = Status.TIMEOUT
            result.message = f"LaCAM stopped at its memory budget ({len(explored)} configurations)"
        elif not open_:
            result.status = Status.NO_VALID_PATH
            result.message = "LaCAM explored every reachable configuration: no solution exists"
        else:
            result.status = Status.TIMEOUT
        return result, None
    result.first_solution_ms = found_at
    if stop is not None:
        result.warnings.append(f"refinement stopped early ({stop.value})")
    if out_of_memory:
        result.warnings.append(
            f"refinement stopped at the memory budget ({len(explored)} configurations)"
        )
    assert best is not None
    paths = best[1]
    left = found_at / 1000.0 + params.refine_s - budget.elapsed_ms() / 1000.0
    if params.lns and stop is None and left > 0:
        explored.clear()  # LNS needs only the plan: free LaCAM*'s search graph
        open_.clear()
        seconds = min(left, budget.remaining_s())
        paths, steps = lns.improve(
            paths, graph, dist, starts, goals, stay=not disappear, seconds=seconds, rng=rng,
            budget=budget, patience_s=params.patience_s, makespan=costs.makespan,
            report=lambda k, cost: budget.report(iterations + k, cost),
        )  # fmt: skip
        result.iterations = iterations + steps
    return result, paths


def _extract(goal: _Node, goals: np.ndarray, disappear: bool) -> list[np.ndarray]:
    """The per-agent vertex paths of the configurations from the root to ``goal``."""
    configs = []
    at: _Node | None = goal
    while at is not None:
        configs.append(at.config)
        at = at.parent
    return paths_from_configs(np.array(configs[::-1], dtype=np.int32), goals, disappear)


def _rewrite(
    start: _Node, known: _Node, goal: _Node | None, open_: deque[_Node], costs: _Costs
) -> None:
    """LaCAM*: connect ``start`` → ``known`` and propagate cheaper g values (Dijkstra)."""
    if known not in start.neighbours:
        start.neighbours[known] = costs.edge(start.config, known.config)
    queue = deque([start])
    while queue:
        a = queue.popleft()
        for b, cost in a.neighbours.items():
            g = a.g + cost
            if g < b.g:
                b.g = g
                b.parent = a
                queue.append(b)
                if goal is not None and b.f < goal.f:
                    open_.appendleft(b)
