"""MAPF-LNS: anytime improvement of a solution by large neighbourhood search (Li, Chen, Harabor,
Stuckey & Koenig 2021, "Anytime multi-agent path finding via large neighborhood search", IJCAI).

Repeatedly take a small group of agents out of the solution, replan them one after another (in
random order) by space-time A* around the reservations of everyone else
(``planners.mapf.spacetime``, the prioritized solver's low level), and keep the new paths when
their sum of costs is lower (with ``makespan``: and the makespan does not grow). Groups cycle
through random agents, a delayed agent (cost − distance, sampled by delay) with agents whose
paths cross its cells (the paper's "agent-based" neighbourhood), and (our extension) a delayed
agent with the agents that hold its goal after it could have arrived – the ones it waits for.
Each accepted step keeps the plan conflict-free, so it can stop at any time; lacam runs it after
LaCAM*'s part of the refinement, until the time limit, the lower bound or its patience.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from planners.mapf.instance import Graph
from planners.mapf.spacetime import FOREVER, search
from planners.problem import Budget

GROUP = 8  # agents replanned together
MAX_EXPANSIONS = 200_000  # per replanned agent (a group that needs more is dropped)
PATIENCE_STEPS = 24  # patience also needs this many steps without a cheaper plan (big teams)


class _Table:
    """The reservation table of the current plan: (time, vertex) → agent, goals for ever."""

    def __init__(self, paths: list[np.ndarray], size: int, stay: bool) -> None:
        self.size = size
        self.stay = stay
        rows = max(p.shape[0] for p in paths) + 2
        self.occupied = np.full((rows, size), -1, dtype=np.int32)
        self.forever_from = np.full(size, FOREVER, dtype=np.int32)
        for i, p in enumerate(paths):
            self.add(i, p)

    def add(self, agent: int, path: np.ndarray) -> None:
        end = path.shape[0]
        if end + 2 > self.occupied.shape[0]:
            grown = np.full((2 * (end + 2), self.size), -1, dtype=np.int32)
            grown[: self.occupied.shape[0]] = self.occupied
            self.occupied = grown
        self.occupied[np.arange(end), path] = agent
        if self.stay:
            self.forever_from[path[-1]] = end - 1

    def remove(self, path: np.ndarray) -> None:
        self.occupied[np.arange(path.shape[0]), path] = -1
        if self.stay:
            self.forever_from[path[-1]] = FOREVER


def improve(
    paths: list[np.ndarray],
    graph: Graph,
    dist: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    stay: bool,
    seconds: float,
    rng: np.random.Generator,
    budget: Budget,
    patience_s: float = float("inf"),
    makespan: bool = False,
    report: Callable[[int, float], None] | None = None,
) -> tuple[list[np.ndarray], int]:
    """A plan of lower (or equal) sum of costs within ``seconds``; and the iterations run.

    Stops early when the sum of costs reaches the lower bound (every agent on a shortest path:
    proved optimal) or after ``patience_s`` and ``PATIENCE_STEPS`` steps without a cheaper
    plan. With ``makespan`` a step is only accepted when it does not lengthen the plan's
    makespan. ``report(iteration, cost)`` is told every accepted step (the new sum of costs, or
    the makespan with ``makespan``)."""
    n = len(paths)
    if n < 2 or seconds <= 0:
        return paths, 0
    paths = list(paths)
    table = _Table(paths, graph.size, stay)
    lengths = np.array([p.shape[0] for p in paths], dtype=np.int64)
    own = dist[np.arange(n), starts].astype(np.int64)
    bound = int(own.sum()) + n  # sum of path lengths (cost + 1 each) when nobody waits
    span_bound = int(own.max()) + 1
    no_edges = np.empty(0, dtype=np.int64)
    no_conflicts = np.empty((0, 0), dtype=np.int32)
    started = time.monotonic()
    deadline = started + seconds
    improved_at = started
    improved_it = 0
    iterations = 0
    while time.monotonic() < deadline and budget.exhausted() is None:
        total = int(lengths.sum())
        span = int(lengths.max())
        if total <= bound or (makespan and span <= span_bound):
            break  # optimal for the objective: nothing left to gain
        if (
            time.monotonic() - improved_at >= patience_s
            and iterations - improved_it >= PATIENCE_STEPS
        ):
            break
        iterations += 1
        group = _neighbourhood(iterations, lengths, own, paths, table, goals, rng, n)
        old = [paths[i] for i in group]
        for p in old:
            table.remove(p)
        new: list[np.ndarray] = []
        for i in rng.permutation(group):
            column = table.occupied[:, goals[i]]
            held = np.flatnonzero(column >= 0)
            horizon = int(lengths.max()) + 1
            path, _ = search(
                graph.neighbours, graph.degree, dist[i], int(starts[i]), int(goals[i]),
                table.occupied, table.forever_from, no_edges,
                int(held[-1]) if held.size else -1, no_conflicts, horizon, not stay,
                MAX_EXPANSIONS,
            )  # fmt: skip
            if path.shape[0] == 0:
                break
            table.add(int(i), path)
            new.append(path)
            paths[i] = path
            lengths[i] = path.shape[0]
        done = len(new) == len(group)
        cheaper = done and sum(p.shape[0] for p in new) < sum(p.shape[0] for p in old)
        if cheaper and (not makespan or int(lengths.max()) <= span):
            improved_at = time.monotonic()
            improved_it = iterations
            if report is not None:
                cost = int(lengths.max()) - 1 if makespan else int(lengths.sum()) - n
                report(iterations, float(cost))
            continue  # accepted (paths, lengths and table already hold the new plan)
        # rejected: put the old paths back
        for p in new:
            table.remove(p)
        for i, p in zip(group, old, strict=True):
            paths[i] = p
            lengths[i] = p.shape[0]
            table.add(int(i), p)
    return paths, iterations


def _neighbourhood(
    iteration: int,
    lengths: np.ndarray,
    own: np.ndarray,
    paths: list[np.ndarray],
    table: _Table,
    goals: np.ndarray,
    rng: np.random.Generator,
    n: int,
) -> list[int]:
    """Random agents (every third iteration), or a delayed agent (sampled by delay) with the
    agents that cross its path (the paper's agent-based neighbourhood) or, every third
    iteration, first those that hold its goal after it could have arrived (our extension:
    they are why it waits); filled up with random agents."""
    size = min(GROUP, n)
    delay = lengths - 1 - own
    if iteration % 3 == 0 or not delay.any():
        return [int(i) for i in rng.choice(n, size, replace=False)]
    weights = delay / delay.sum()
    seed = int(rng.choice(n, p=weights))
    group = [seed]
    if iteration % 3 == 2:
        late = table.occupied[int(own[seed]) :, goals[seed]]
        blockers = np.unique(late[(late >= 0) & (late != seed)])
        if blockers.size > size - 1:
            blockers = rng.choice(blockers, size - 1, replace=False)
        group += [int(i) for i in blockers]
    if len(group) < size:
        crossing = table.occupied[:, paths[seed]]  # who ever holds a cell of its path
        others = np.setdiff1d(np.unique(crossing[crossing >= 0]), group)
        if others.size > size - len(group):
            others = rng.choice(others, size - len(group), replace=False)
        group += [int(i) for i in others]
    if len(group) < size:  # fill up with random agents
        rest = np.setdiff1d(np.arange(n), group)
        group += [int(i) for i in rng.choice(rest, size - len(group), replace=False)]
    return group
