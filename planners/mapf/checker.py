"""The independent conflict checker: every MAPF solution is re-checked here before it is used.

It shares no code with the solvers (no ``Graph``, no vertex numbering): it reads the grid and
each agent's (row, col) cells per time step and checks, in order, that every path starts at its
start, ends at its goal, stays on free cells, and moves by one 4-neighbour step or a wait; then
that no two agents are in one cell at one time (vertex conflict) and no two swap cells between
t and t + 1 (edge conflict). With ``stay`` an agent occupies its goal from the end of its path
on, forever; with ``disappear`` it is gone after its last step, and its path may not visit its
goal before the end (it would have disappeared there).

Strategy: pad every path to the makespan (stay: the goal repeats; disappear: -1), encode each
(time, cell) as one integer and find duplicates by sorting; moves are encoded as (time, lower
cell, higher cell) so a swap is a duplicate key with opposite directions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Conflict:
    kind: str  # "vertex", "edge", "start", "goal", "blocked", "jump"
    agents: tuple[int, ...]
    time: int
    cell: tuple[int, int]
    other: tuple[int, int] | None = None  # the second cell of an edge conflict or a jump

    def describe(self) -> str:
        where = f"cell {self.cell}" + ("" if self.other is None else f" <-> {self.other}")
        return f"{self.kind} conflict of agents {list(self.agents)} at t={self.time}, {where}"


def find_conflicts(
    blocked: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    paths: list[np.ndarray],
    *,
    goal_behavior: str = "stay",
    limit: int = 10,
) -> list[Conflict]:
    """Up to ``limit`` conflicts of ``paths`` (empty: a valid solution)."""
    blocked = np.asarray(blocked, dtype=bool)
    h, w = blocked.shape
    out: list[Conflict] = []
    if len(paths) != len(starts):
        return [Conflict("start", (len(paths),), 0, (-1, -1))]
    for i, raw in enumerate(paths):
        p = np.asarray(raw, dtype=np.int64).reshape(-1, 2)
        if p.shape[0] == 0 or tuple(p[0]) != tuple(starts[i]):
            out.append(Conflict("start", (i,), 0, _cell(p[0]) if len(p) else (-1, -1)))
            continue
        if tuple(p[-1]) != tuple(goals[i]):
            out.append(Conflict("goal", (i,), len(p) - 1, _cell(p[-1])))
        inside = (p[:, 0] >= 0) & (p[:, 0] < h) & (p[:, 1] >= 0) & (p[:, 1] < w)
        bad = ~inside
        bad[inside] = blocked[p[inside, 0], p[inside, 1]]
        if bad.any():
            t = int(np.flatnonzero(bad)[0])
            out.append(Conflict("blocked", (i,), t, _cell(p[t])))
        step = np.abs(np.diff(p, axis=0)).sum(axis=1)
        if (step > 1).any():
            t = int(np.flatnonzero(step > 1)[0])
            out.append(Conflict("jump", (i,), t, _cell(p[t]), _cell(p[t + 1])))
        if goal_behavior == "disappear":
            early = np.flatnonzero((p[:-1] == np.asarray(goals[i])).all(axis=1))
            if early.size:
                out.append(Conflict("goal", (i,), int(early[0]), _cell(p[early[0]])))
    if out:
        return out[:limit]
    return _collisions(paths, w, goal_behavior == "stay", limit)


def _cell(rc: np.ndarray) -> tuple[int, int]:
    return int(rc[0]), int(rc[1])


def _collisions(paths: list[np.ndarray], width: int, stay: bool, limit: int) -> list[Conflict]:
    n = len(paths)
    if n == 0:
        return []
    horizon = max(len(p) for p in paths)
    # (n, horizon + 1) flat cells; the extra column is "forever after" for stay, gone otherwise
    grid = np.full((n, horizon + 1), -1, dtype=np.int64)
    for i, p in enumerate(paths):
        flat = np.asarray(p, dtype=np.int64)[:, 0] * width + np.asarray(p, dtype=np.int64)[:, 1]
        grid[i, : flat.size] = flat
        if stay:
            grid[i, flat.size :] = flat[-1]
    out: list[Conflict] = []
    times = np.broadcast_to(np.arange(horizon + 1), grid.shape)
    agents = np.broadcast_to(np.arange(n)[:, None], grid.shape)
    present = grid >= 0
    cells = int(grid.max()) + 1
    t_present = times[present]
    key = t_present * cells + grid[present]
    who = agents[present]
    order = np.argsort(key, kind="stable")
    key, who, t_sorted = key[order], who[order], t_present[order]
    same = np.flatnonzero(key[1:] == key[:-1])
    for k in same[:limit]:
        a, b = int(who[k]), int(who[k + 1])
        t = int(t_sorted[k])
        out.append(Conflict("vertex", (a, b), t, divmod(int(grid[a, t]), width)))
    if len(out) >= limit:
        return out
    # edges: agent moves between t and t + 1 with both ends present
    src, dst = grid[:, :-1], grid[:, 1:]
    moving = (src >= 0) & (dst >= 0) & (src != dst)
    ai, ti = np.nonzero(moving)
    if ai.size:
        a_src, a_dst = src[ai, ti], dst[ai, ti]
        lo, hi = np.minimum(a_src, a_dst), np.maximum(a_src, a_dst)
        ekey = (ti * cells + lo) * cells + hi
        order = np.argsort(ekey, kind="stable")
        ekey = ekey[order]
        dup = np.flatnonzero(ekey[1:] == ekey[:-1])
        for k in dup:
            x, y = order[k], order[k + 1]
            if a_src[x] != a_src[y]:  # opposite directions: a swap
                a, b = int(ai[x]), int(ai[y])
                t = int(ti[x])
                out.append(
                    Conflict(
                        "edge",
                        (a, b),
                        t,
                        divmod(int(a_src[x]), width),
                        divmod(int(a_dst[x]), width),
                    )
                )
                if len(out) >= limit:
                    break
    return out
