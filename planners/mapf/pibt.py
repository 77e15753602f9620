"""PIBT: priority inheritance with backtracking (Okumura, Machida, Défago & Tamura 2022).

One step of PIBT turns the configuration at time t into one at t + 1: agents in decreasing
priority pick the free neighbour (or their own cell) nearest to their goal; an agent that wants
a cell held by an undecided lower-priority agent lends it its priority, and the lower agent must
move out first (backtracking when it cannot). Priorities grow by one per step an agent is away
from its goal and drop to their fractional part when it arrives, so every agent in turn gets to
be the highest.

``configure`` is the step, shared with LaCAM (``planners.mapf.lacam``): it first applies LaCAM's
constraints (agent → next vertex) and fails when they conflict or when an agent cannot be
placed. It includes the swap operation of LaCAM2 (Okumura 2023, "Improving LaCAM for scalable
eventually optimal multi-agent pathfinding", IJCAI), which lets two agents pass each other in
corridors where plain PIBT would livelock. Candidates are sorted by distance to the goal, then
(our extension) a cell nobody occupies now before one another agent must be pushed out of, then
a random tie-breaker: fewer pushes, fewer detours (mean suboptimality 1.11 instead of 1.21 over
ten seeds, 50 agents on random-32-32-10; ``tests/planners/test_mapf_quality.py``).

``plan`` runs PIBT alone: steps until every agent is at its goal, or ``max_steps``; iterated
(our extension): up to ``runs`` runs, each with new random tie-breakers and the agents' initial
priorities reshuffled among equal distances, the cheapest plan kept; it stops early at the
lower bound or when time runs out after a first plan. PIBT is incomplete; when every run gave
up the status is ``LOCAL_MINIMUM`` (lacam is the complete solver).

Vertices: ``planners.mapf.instance.Graph``; ``-1`` in a configuration is an agent that has
disappeared (goal_behavior "disappear"), ``UNDECIDED`` a next vertex not chosen yet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from planners.mapf.instance import (
    GoalBehavior,
    Graph,
    MapfProblem,
    MapfResult,
    Objective,
    paths_from_configs,
    plan_cost,
)
from planners.params import param
from planners.problem import Budget, Status

UNDECIDED = -2
CHUNK_STEPS = 64  # PIBT steps per compiled call between budget checks


@dataclass(frozen=True)
class PibtParams:
    max_steps: int = param(
        10_000, doc="Steps after which PIBT gives up (LOCAL_MINIMUM).", ge=1, le=1_000_000
    )
    swap: bool = param(True, doc="LaCAM2's swap operation (agents pass in corridors).")
    free_first: bool = param(
        True,
        doc="Among equally near cells prefer one nobody occupies now to one whose agent must "
        "be pushed (our extension: fewer detours).",
    )
    runs: int = param(
        8,
        doc="Iterated PIBT (our extension): after the first solution, PIBT runs again with new "
        "random tie-breakers and shuffled initial priorities, up to this many runs in all "
        "(fewer when the time limit comes first or a run reaches the lower bound); the "
        "cheapest plan for the objective is returned. 1 is plain PIBT.",
        ge=1,
        le=10_000,
    )


@njit(cache=True)
def seed_numba(seed: int) -> None:
    """Seed numba's own generator (the tie-breakers) in this process: the runner seeds it from
    the request's PCG64 before every solve, so the same seed gives the same plan."""
    np.random.seed(seed)  # noqa: NPY002 - numba's per-process generator, not numpy's


@njit(cache=True)
def _pull_count(nb, degree, occ_now, goals, v_pusher, v_puller):  # type: ignore[no-untyped-def]
    """Cells the puller could be pulled to (LaCAM2), and the last such one."""
    n = degree[v_puller]
    last = -1
    for k in range(degree[v_puller]):
        u = nb[v_puller, k]
        a = occ_now[u]
        if u == v_pusher or (degree[u] == 1 and a >= 0 and goals[a] == u):
            n -= 1
        else:
            last = u
    return n, last


@njit(cache=True)
def _swap_required(nb, degree, dist, occ_now, goals, pusher, puller, v_pusher, v_puller):  # type: ignore[no-untyped-def]
    while dist[pusher, v_puller] < dist[pusher, v_pusher]:
        n, last = _pull_count(nb, degree, occ_now, goals, v_pusher, v_puller)
        if n >= 2:
            return False
        if n <= 0:
            break
        v_pusher = v_puller
        v_puller = last
    return dist[puller, v_pusher] < dist[puller, v_puller] and (
        dist[pusher, v_pusher] == 0 or dist[pusher, v_puller] < dist[pusher, v_pusher]
    )


@njit(cache=True)
def _swap_possible(nb, degree, occ_now, goals, v_pusher_origin, v_puller_origin):  # type: ignore[no-untyped-def]
    v_pusher = v_pusher_origin
    v_puller = v_puller_origin
    while v_puller != v_pusher_origin:
        n, last = _pull_count(nb, degree, occ_now, goals, v_pusher, v_puller)
        if n >= 2:
            return True
        if n <= 0:
            return False
        v_pusher = v_puller
        v_puller = last
    return False


@njit(cache=True)
def _swap_partner(i, nb, degree, dist, goals, now, nxt, occ_now, cand):  # type: ignore[no-untyped-def]
    v = now[i]
    best = cand[i, 0]
    if best == v:
        return -1
    j = occ_now[best]
    if (
        j >= 0
        and nxt[j] == UNDECIDED
        and _swap_required(nb, degree, dist, occ_now, goals, i, j, v, now[j])
        and _swap_possible(nb, degree, occ_now, goals, now[j], v)
    ):
        return j
    for k in range(degree[v]):
        u = nb[v, k]
        a = occ_now[u]
        if a < 0 or best == now[a]:
            continue
        if _swap_required(nb, degree, dist, occ_now, goals, a, i, v, best) and _swap_possible(
            nb, degree, occ_now, goals, best, v
        ):
            return a
    return -1


@njit(cache=True)
def _prepare(i, nb, degree, dist, goals, now, nxt, occ_now, cand, swap, free_first):  # type: ignore[no-untyped-def]
    """Sort agent i's candidates (neighbours and its own cell) by distance to its goal with a
    random tie-breaker; reversed when a swap partner is found. Returns (count, partner)."""
    v = now[i]
    k_count = degree[v] + 1
    keys = np.empty(5)
    for k in range(degree[v]):
        cand[i, k] = nb[v, k]
    cand[i, degree[v]] = v
    for k in range(k_count):
        c = cand[i, k]
        # distance first; among equals an unoccupied cell before one that would push an agent
        # (our extension), then the random tie-breaker
        pushes = 0.5 if free_first and c != v and occ_now[c] >= 0 else 0.0
        keys[k] = dist[i, c] + pushes + 0.5 * np.random.random()  # noqa: NPY002 - seeded above
    for k in range(1, k_count):  # insertion sort
        key, c = keys[k], cand[i, k]
        m = k - 1
        while m >= 0 and keys[m] > key:
            keys[m + 1] = keys[m]
            cand[i, m + 1] = cand[i, m]
            m -= 1
        keys[m + 1] = key
        cand[i, m + 1] = c
    partner = -1
    if swap:
        partner = _swap_partner(i, nb, degree, dist, goals, now, nxt, occ_now, cand)
        if partner >= 0:
            for k in range(k_count // 2):
                c = cand[i, k]
                cand[i, k] = cand[i, k_count - 1 - k]
                cand[i, k_count - 1 - k] = c
    return k_count, partner


@njit(cache=True)
def _pibt(  # type: ignore[no-untyped-def]
    root, nb, degree, dist, goals, now, nxt, occ_now, occ_next, cand, swap, free_first, stack
):
    """PIBT's recursive funcPIBT(root) with an explicit stack (numba cannot cache recursion).
    ``stack`` is (N, 4) scratch: agent, next candidate, candidate count, swap partner."""
    depth = 0
    stack[0, 0] = root
    stack[0, 1] = 0
    stack[0, 2], stack[0, 3] = _prepare(
        root, nb, degree, dist, goals, now, nxt, occ_now, cand, swap, free_first
    )
    depth = 1
    returned = 0  # 0: nothing returned, 1: the child succeeded, 2: the child failed
    while depth > 0:
        f = depth - 1
        i = stack[f, 0]
        v = now[i]
        partner = stack[f, 3]
        succeeded = False
        if returned == 1:
            succeeded = True
        else:
            if returned == 2:
                stack[f, 1] += 1
            returned = 0
            descended = False
            while stack[f, 1] < stack[f, 2]:
                u = cand[i, stack[f, 1]]
                if occ_next[u] >= 0:
                    stack[f, 1] += 1
                    continue
                j = occ_now[u]
                if j >= 0 and nxt[j] == v:  # j moves into i's cell: a swap
                    stack[f, 1] += 1
                    continue
                occ_next[u] = i
                nxt[i] = u
                if j >= 0 and j != i and nxt[j] == UNDECIDED:  # priority inheritance
                    stack[depth, 0] = j
                    stack[depth, 1] = 0
                    stack[depth, 2], stack[depth, 3] = _prepare(
                        j, nb, degree, dist, goals, now, nxt, occ_now, cand, swap, free_first
                    )
                    depth += 1
                    descended = True
                    break
                succeeded = True
                break
            if descended:
                continue
        if succeeded:
            if stack[f, 1] == 0 and partner >= 0 and nxt[partner] == UNDECIDED and occ_next[v] < 0:
                nxt[partner] = v
                occ_next[v] = partner
            returned = 1
        else:
            occ_next[v] = i
            nxt[i] = v
            returned = 2
        depth -= 1
    return returned == 1


@njit(cache=True)
def configure(  # type: ignore[no-untyped-def]
    nb,
    degree,
    dist,
    goals,
    now,
    nxt,
    occ_now,
    occ_next,
    order,
    who,
    where,
    cand,
    swap,
    free_first,
    disappear,
    stack,
):
    """The next configuration ``nxt`` from ``now`` under the constraints ``who[k] → where[k]``
    (LaCAM); False when they conflict or an agent cannot be placed. ``occ_now``/``occ_next``
    must be all -1 on entry and are -1 again on return."""
    n = now.shape[0]
    for i in range(n):
        nxt[i] = UNDECIDED
        if now[i] >= 0:
            occ_now[now[i]] = i
    ok = True
    if disappear:
        for i in range(n):
            if now[i] < 0 or now[i] == goals[i]:
                nxt[i] = -1
    for k in range(who.shape[0]):
        i = who[k]
        w = where[k]
        if w < 0 or nxt[i] == -1:
            continue
        if occ_next[w] >= 0:
            ok = False
            break
        pre = now[i]
        if occ_next[pre] >= 0 and occ_now[w] >= 0 and occ_next[pre] == occ_now[w]:
            ok = False
            break
        nxt[i] = w
        occ_next[w] = i
    if ok:
        for k in range(n):
            i = order[k]
            if nxt[i] == UNDECIDED:
                if not _pibt(
                    i,
                    nb,
                    degree,
                    dist,
                    goals,
                    now,
                    nxt,
                    occ_now,
                    occ_next,
                    cand,
                    swap,
                    free_first,
                    stack,
                ):
                    ok = False
                    break
    for i in range(n):
        if now[i] >= 0:
            occ_now[now[i]] = -1
        if nxt[i] >= 0:
            occ_next[nxt[i]] = -1
    return ok


@njit(cache=True)
def update_priorities(priority, now, goals):  # type: ignore[no-untyped-def]
    for i in range(now.shape[0]):
        if now[i] >= 0 and now[i] != goals[i]:
            priority[i] += 1.0
        else:
            priority[i] -= np.floor(priority[i])


@njit(cache=True)
def _run_steps(  # type: ignore[no-untyped-def]
    nb,
    degree,
    dist,
    goals,
    configs,
    t0,
    steps,
    priority,
    occ_now,
    occ_next,
    cand,
    swap,
    free_first,
    disappear,
):
    """PIBT from ``configs[t0]`` for up to ``steps`` steps; the last filled row index."""
    n = goals.shape[0]
    empty = np.empty(0, dtype=np.int32)
    nxt = np.empty(n, dtype=np.int32)
    stack = np.empty((n, 4), dtype=np.int32)
    t = t0
    while t < t0 + steps:
        now = configs[t]
        done = True
        for i in range(n):
            if now[i] >= 0 and (disappear or now[i] != goals[i]):
                done = False
                break
        if done:
            return t
        order = np.argsort(-priority)
        configure(
            nb, degree, dist, goals, now, nxt, occ_now, occ_next, order, empty, empty, cand,
            swap, free_first, disappear, stack,
        )  # fmt: skip
        configs[t + 1, :] = nxt
        update_priorities(priority, configs[t + 1], goals)
        t += 1
    return t


def initial_priority(dist: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """LaCAM's initial priorities: the start distance scaled into [0, 1)."""
    n = starts.shape[0]
    priority: np.ndarray = dist[np.arange(n), starts].astype(np.float64) / max(size, 1)
    return priority


class Workspace:
    """Scratch arrays of one solve (occupancy by vertex, candidates per agent)."""

    def __init__(self, graph: Graph, agents: int) -> None:
        self.occ_now = np.full(graph.size, -1, dtype=np.int32)
        self.occ_next = np.full(graph.size, -1, dtype=np.int32)
        self.cand = np.empty((agents, 5), dtype=np.int32)
        self.stack = np.empty((agents, 4), dtype=np.int32)


def plan(
    problem: MapfProblem,
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    params: PibtParams,
    *,
    rng: np.random.Generator,
    budget: Budget,
) -> tuple[MapfResult, list[np.ndarray] | None]:
    """PIBT alone (iterated: up to ``runs`` runs, the cheapest kept); the result and the
    per-agent vertex paths when solved."""
    disappear = problem.goal_behavior is GoalBehavior.DISAPPEAR
    makespan = problem.objective is Objective.MAKESPAN
    n = starts.shape[0]
    work = Workspace(graph, n)
    own = dist[np.arange(n), starts].astype(np.int64)
    bound = int(own.max()) if makespan and n else int(own.sum())
    best: list[np.ndarray] | None = None
    best_key: tuple[int, int] | None = None
    steps = 0
    failure = MapfResult(Status.LOCAL_MINIMUM)
    for attempt in range(params.runs):
        priority = initial_priority(dist, starts, graph.size)
        if attempt > 0:  # another run: the same distance order, ties between agents reshuffled
            priority = np.floor(priority * graph.size) / graph.size + rng.random(n) / graph.size
        paths, outcome = _one_run(graph, dist, starts, goals, params, disappear, work, priority,
                                  budget, steps)  # fmt: skip
        steps += outcome.iterations or 0
        if paths is not None:
            key = plan_cost(paths, makespan)
            if best_key is None or key < best_key:
                best, best_key = paths, key
                budget.report(steps, float(key[0]))
            if key[0] <= bound:
                break  # proved optimal: nothing to gain
        elif best is None:
            failure = outcome  # another run may still succeed (new tie-breakers)
        if budget.exhausted() is not None:
            break
    if best is None:
        failure.iterations = steps
        return failure, None
    return MapfResult(Status.SOLVED, iterations=steps, expanded=attempt + 1), best


def _one_run(
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    params: PibtParams,
    disappear: bool,
    work: Workspace,
    priority: np.ndarray,
    budget: Budget,
    steps_before: int,
) -> tuple[list[np.ndarray] | None, MapfResult]:
    """One PIBT run from the starts: the paths, or None and the failure (its ``iterations``
    are the steps run)."""
    n = starts.shape[0]
    configs = np.empty((min(params.max_steps, 256) + 1, n), dtype=np.int32)
    configs[0] = starts
    t = 0
    while True:
        steps = min(CHUNK_STEPS, params.max_steps - t)
        if t + steps + 1 > configs.shape[0]:
            grown = np.empty((min(2 * configs.shape[0], params.max_steps + 1), n), np.int32)
            grown[: t + 1] = configs[: t + 1]
            configs = grown
        end = _run_steps(
            graph.neighbours, graph.degree, dist, goals, configs, t, steps, priority,
            work.occ_now, work.occ_next, work.cand, params.swap, params.free_first, disappear,
        )  # fmt: skip
        solved = end < t + steps or _all_done(configs[end], goals, disappear)
        t = end
        budget.report(steps_before + t, None)
        if solved:
            paths = paths_from_configs(configs[: t + 1], goals, disappear)
            return paths, MapfResult(Status.SOLVED, iterations=t)
        if t >= params.max_steps:
            message = f"PIBT did not bring every agent to its goal in {params.max_steps} steps"
            return None, MapfResult(Status.LOCAL_MINIMUM, iterations=t, message=message)
        stop = budget.exhausted()
        if stop is not None:
            return None, MapfResult(stop, iterations=t)


def _all_done(config: np.ndarray, goals: np.ndarray, disappear: bool) -> bool:
    if disappear:
        return bool((config < 0).all())
    return bool((config == goals).all())
