"""Exact Euclidean shortest paths on an occupancy grid: a lazy visibility graph of cell corners.

The same optimum as ``planners.visibility`` (Lozano-Pérez and Wesley 1979: a shortest path bends
only at obstacle corners, so A* over mutually visible corners finds it), computed on the grid
itself instead of on the grid's polygons, under the one line-of-sight rule of ALGORITHMS.md §0
(``planners.grid.segment_free_uv``). Choices:
- nodes are the lattice points where exactly one of the four cells around is blocked (a convex
  obstacle corner; outside the map counts as blocked). A pinch point (two blocked cells touching
  only at a corner) is no node: the line of sight never passes through it, and a path that
  touched it would bend inside a 90° free wedge, which a chord inside the wedge shortens;
- an edge is kept only when it is tangent at both ends (the line does not run on into the
  blocked cell behind the corner), the reduced visibility graph;
- the graph is never built: A* (straight-line heuristic, consistent, so the result is
  Dijkstra's) finds the neighbours of a node only when it expands it, with an interval scan
  (the rays from the node through the free runs of each row, row by row up and down, as in
  Anya's and ENLSVG's line-of-sight scans) that lists a superset of the visible corners in time
  proportional to the visible region; each listed corner is then confirmed with the shared
  line-of-sight test. The goal's visible corners come from one scan from the goal.

The lengths are those of the polygon route (``grid_to_polygons`` + ``planners.visibility``),
which the tests check on random and Moving AI grids; a start or goal exactly on a pinch point,
which the polygons' tiny joining square covers, is planned here (the grid rule lets a path end
there). A 512x512 Moving AI map has ~85 000 corners (the polygon build would test 3.6e9 pairs);
a query expands only the corners A* pops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from planners.grid import GridEnv, _is_blocked, _near_int, segment_free_uv
from planners.heap import heap_pop, heap_push
from planners.problem import Budget, PlanResult, Problem, Status, prepared

_EPS = 1e-7  # widening of the scan's intervals (grid units): a superset, confirmed exactly
# Work (cells scanned, lattice points listed, cells walked by line-of-sight tests) per compiled
# call between two budget checks: a few milliseconds on any map.
_WORK_PER_CHUNK = 1_000_000

# Node kinds of a lattice point: 0 none; 1-4 a corner with the blocked cell NW, NE, SW, SE
# (north = smaller row), whose direction (du, dv) from the point is (-1, -1), (1, -1), (-1, 1),
# (1, 1) (_QU, _QV); _SIGN = du * dv.
_QU = np.array([0, -1, 1, -1, 1], dtype=np.int64)
_QV = np.array([0, -1, -1, 1, 1], dtype=np.int64)
_SIGN = _QU * _QV
# What a scan covers: rows above (smaller v), below, and the point's own grid line to either side.
_UP, _DOWN, _LEFT, _RIGHT = 1, 2, 4, 8
_ALL = 15


@dataclass(frozen=True, eq=False)
class GridCorners:
    """What every query on one grid reuses: node kinds, node ids and the free runs per row."""

    blocked: np.ndarray  # (H, W) bool
    kinds: np.ndarray  # (H + 1, W + 1) int8, see _SIGN
    node_of: np.ndarray  # (H + 1, W + 1) int64: the point's node id, -1 if none
    node_u: np.ndarray  # (n,) lattice column of each node
    node_v: np.ndarray  # (n,) lattice row
    run_l: np.ndarray  # (H, W) int32: first column of the free run holding each free cell
    run_r: np.ndarray  # (H, W) int32: one past its last column

    @property
    def node_count(self) -> int:
        return int(self.node_u.shape[0])


def corners(blocked: np.ndarray) -> GridCorners:
    """Corner nodes of a grid (numpy, no per-cell Python loop)."""
    blocked = np.ascontiguousarray(blocked, dtype=np.bool_)
    padded = np.pad(blocked, 1, constant_values=True)
    nw, ne = padded[:-1, :-1], padded[:-1, 1:]
    sw, se = padded[1:, :-1], padded[1:, 1:]
    count = nw.astype(np.int8) + ne + sw + se
    kinds = np.zeros(count.shape, dtype=np.int8)
    one = count == 1
    kinds[one & nw] = 1
    kinds[one & ne] = 2
    kinds[one & sw] = 3
    kinds[one & se] = 4
    is_node = kinds.reshape(-1) > 0
    node_of = np.where(is_node, np.cumsum(is_node) - 1, -1).reshape(kinds.shape)
    node_v, node_u = np.divmod(np.flatnonzero(is_node), kinds.shape[1])
    run_l, run_r = _runs(blocked)
    return GridCorners(blocked, kinds, node_of, node_u, node_v, run_l, run_r)


@njit(cache=True)
def _runs(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every free cell the column span [run_l, run_r) of the horizontal free run it is in
    (blocked cells: 0, 0)."""
    h, w = blocked.shape
    run_l = np.zeros((h, w), dtype=np.int32)
    run_r = np.zeros((h, w), dtype=np.int32)
    for r in range(h):
        c = 0
        while c < w:
            if blocked[r, c]:
                c += 1
                continue
            end = c
            while end < w and not blocked[r, end]:
                end += 1
            for k in range(c, end):
                run_l[r, k] = c
                run_r[r, k] = end
            c = end
    return run_l, run_r


@dataclass
class Search:
    """The state of one query's A* between two compiled chunks."""

    g: np.ndarray
    parent: np.ndarray
    closed: np.ndarray
    heap_key: np.ndarray
    heap_node: np.ndarray
    counters: np.ndarray  # heap size, expansions, status (0 running, 1 found, 2 exhausted)
    to_goal: np.ndarray
    stamp: np.ndarray
    found: np.ndarray
    work: np.ndarray


def shortest_path(
    graph: GridCorners,
    start: tuple[float, float],
    goal: tuple[float, float],
    *,
    budget: Budget | None = None,
) -> tuple[np.ndarray | None, int] | Status:
    """The shortest start→goal polyline in grid coordinates ``(u, v)`` and the expansions, or
    (None, expansions) when none exists; the budget's status when it ran out."""
    blocked = graph.blocked
    su, sv = float(start[0]), float(start[1])
    gu, gv = float(goal[0]), float(goal[1])
    if not (segment_free_uv(blocked, su, sv, su, sv) and segment_free_uv(blocked, gu, gv, gu, gv)):
        return None, 0
    if segment_free_uv(blocked, su, sv, gu, gv):
        return np.array([[su, sv], [gu, gv]]), 0
    n = graph.node_count
    lattice = graph.kinds.size
    state = Search(
        g=np.full(n + 2, np.inf),
        parent=np.full(n + 2, -1, dtype=np.int64),
        closed=np.zeros(n + 2, dtype=np.bool_),
        heap_key=np.empty(1024),
        heap_node=np.empty(1024, dtype=np.int64),
        counters=np.zeros(3, dtype=np.int64),
        to_goal=np.full(n, np.inf),
        stamp=np.zeros(lattice + 1, dtype=np.int64),
        found=np.empty(lattice, dtype=np.int64),
        work=np.zeros(1, dtype=np.int64),
    )
    args = (graph.kinds, graph.node_of, graph.node_u, graph.node_v, graph.run_l, graph.run_r)
    _goal_visibility(blocked, *args, gu, gv, state.to_goal, state.stamp, state.found, state.work)
    state.g[n] = 0.0
    state.heap_key[0] = np.hypot(gu - su, gv - sv)
    state.heap_node[0] = n
    state.counters[0] = 1
    while True:
        if budget is not None and (stop := budget.exhausted()) is not None:
            return stop
        state.heap_key, state.heap_node = _astar_chunk(
            blocked, *args, su, sv, gu, gv, state.g, state.parent, state.closed,
            state.heap_key, state.heap_node, state.counters, state.to_goal, state.stamp,
            state.found, state.work, _WORK_PER_CHUNK,
        )  # fmt: skip
        if state.counters[2] != 0:
            break
    expansions = int(state.counters[1])
    if state.counters[2] != 1:
        return None, expansions
    order = []
    v = int(state.parent[n + 1])
    while v != n:
        order.append(v)
        v = int(state.parent[v])
    order.reverse()
    idx = np.array(order, dtype=np.int64)
    mid = np.column_stack([graph.node_u[idx], graph.node_v[idx]]).astype(np.float64)
    return np.vstack([[su, sv], mid, [gu, gv]]), expansions


def to_world(grid: GridEnv, uv: np.ndarray) -> np.ndarray:
    """Grid coordinates back to the world frame (inverse of ``GridEnv.to_grid_coords``)."""
    h, _ = grid.shape
    x = grid.origin[0] + uv[:, 0] * grid.resolution
    y = grid.origin[1] + (h - uv[:, 1]) * grid.resolution
    return np.column_stack([x, y])


# -- compiled parts ----------------------------------------------------------------------------


@njit(cache=True)
def _add(
    line: int, a: float, b: float, kinds: np.ndarray, stamp: np.ndarray, found: np.ndarray, nf: int
) -> int:
    """List the node lattice points of ``line`` in [a, b] (each once per scan)."""
    w1 = kinds.shape[1]
    mark = stamp[-1]
    lo = max(int(np.ceil(a - _EPS)), 0)
    hi = min(int(np.floor(b + _EPS)), w1 - 1)
    for j in range(lo, hi + 1):
        if kinds[line, j] != 0:
            k = line * w1 + j
            if stamp[k] != mark:
                stamp[k] = mark
                found[nf] = k
                nf += 1
    return nf


@njit(cache=True)
def _scan(
    blocked: np.ndarray,
    kinds: np.ndarray,
    run_l: np.ndarray,
    run_r: np.ndarray,
    pu: float,
    pv: float,
    flags: int,
    kmin: float,
    kmax: float,
    stamp: np.ndarray,
    found: np.ndarray,
    work: np.ndarray,
) -> int:
    """Lattice points of nodes that may be visible from (pu, pv): a superset of the visible ones
    among the directions ``flags`` (rows above / below, the point's own line left / right) and,
    in the rows, the wedge ``kmin <= du / |dv| <= kmax``.

    Along the point's own grid line: walk while the line has a free cell on one side. Up and
    down: closed intervals of a grid line whose points the point sees (rays through one free run
    per row); from line ``y`` to the next, the rays through ``[a, b]`` that enter and leave the
    row inside one free run ``[L, R]`` reach ``proj([a, b] ∩ [L, R]) ∩ [L, R]``, clipped to the
    wedge.
    """
    h, w = blocked.shape
    stamp[-1] += 1
    nf = 0
    steps = 0
    yi = int(np.round(pv))
    on_line = _near_int(pv)
    if on_line:
        ui = int(np.round(pu))
        on_point = _near_int(pu)
        if flags & _RIGHT:
            j = ui + 1 if on_point else int(np.floor(pu)) + 1
            while j <= w:
                if _is_blocked(blocked, yi - 1, j - 1) and _is_blocked(blocked, yi, j - 1):
                    break
                nf = _add(yi, j, j, kinds, stamp, found, nf)
                j += 1
                steps += 1
        if flags & _LEFT:
            j = ui - 1 if on_point else int(np.floor(pu))
            while j >= 0:
                if _is_blocked(blocked, yi - 1, j) and _is_blocked(blocked, yi, j):
                    break
                nf = _add(yi, j, j, kinds, stamp, found, nf)
                j -= 1
                steps += 1
    cap = 2 * w + 8
    cur = np.empty((cap, 2))
    nxt = np.empty((cap, 2))
    for s in (-1, 1):
        if not flags & (_UP if s < 0 else _DOWN):
            continue
        if on_line:
            row = yi - 1 if s < 0 else yi
            line = yi + s
        else:
            row = int(np.floor(pv))
            line = row if s < 0 else row + 1
        if row < 0 or row >= h:
            continue
        t = abs(line - pv)
        lo_w, hi_w = pu + kmin * t - _EPS, pu + kmax * t + _EPS
        ncur = 0
        last_l = -1
        for c in (int(np.floor(pu - _EPS)), int(np.floor(pu + _EPS))):
            c = min(max(c, 0), w - 1)
            if not blocked[row, c] and run_l[row, c] != last_l:
                last_l = run_l[row, c]
                na, nb = max(float(run_l[row, c]), lo_w), min(float(run_r[row, c]), hi_w)
                if na <= nb:
                    cur[ncur, 0] = na
                    cur[ncur, 1] = nb
                    nf = _add(line, na, nb, kinds, stamp, found, nf)
                    ncur += 1
        while ncur > 0 and (line > 0 if s < 0 else line < h):
            band = line - 1 if s < 0 else line
            nxt_line = line + s
            ratio = (pv - nxt_line) / (pv - line)
            t = abs(nxt_line - pv)
            lo_w, hi_w = pu + kmin * t - _EPS, pu + kmax * t + _EPS
            nn = 0
            for k in range(ncur):
                a, b = cur[k, 0], cur[k, 1]
                c = min(max(int(np.floor(a - _EPS)), 0), w - 1)
                while c < w and c <= b + _EPS:
                    steps += 1
                    if blocked[band, c]:
                        c += 1
                        continue
                    lo_run, hi_run = float(run_l[band, c]), float(run_r[band, c])
                    xa, xb = max(a, lo_run), min(b, hi_run)
                    if xa <= xb + _EPS:
                        na = max(pu + (xa - pu) * ratio - _EPS, lo_run, lo_w)
                        nb = min(pu + (xb - pu) * ratio + _EPS, hi_run, hi_w)
                        if na <= nb:
                            if nn == nxt.shape[0]:
                                grown = np.empty((2 * nn, 2))
                                grown[:nn] = nxt[:nn]
                                nxt = grown
                            nxt[nn, 0] = na
                            nxt[nn, 1] = nb
                            nf = _add(nxt_line, na, nb, kinds, stamp, found, nf)
                            steps += int(nb - na) + 1
                            nn += 1
                    c = int(hi_run)
            cur, nxt = nxt, cur
            ncur = nn
            line = nxt_line
    work[0] += steps + nf
    return nf


@njit(cache=True)
def _wedge(kind: int, du: float, dv: float) -> tuple[int, float, float]:
    """The directions a shortest path may leave a corner of ``kind`` in after arriving in
    direction (du, dv): it wraps round the blocked cell, so it turns towards it, at most up to
    the cell's edge (a taut path; any other turn could be cut short beside the corner). As scan
    arguments (flags, kmin, kmax); everything when the arrival is ambiguous (nearly on an axis).

    The tangent directions are two closed quadrants: A (du * su <= 0, dv * sv >= 0), bounded by
    the cell's edge along (0, sv), and B (du * su >= 0, dv * sv <= 0), bounded by (su, 0), where
    (su, sv) points into the blocked cell. The wedge runs from the arrival to that edge."""
    su, sv = _QU[kind], _QV[kind]
    tol = 1e-9 * (abs(du) + abs(dv))
    if (0.0 < abs(du) <= tol) or (0.0 < abs(dv) <= tol) or (du == 0.0 and dv == 0.0):
        return _ALL, -np.inf, np.inf
    in_a = du * su <= 0.0 and dv * sv >= 0.0
    in_b = du * su >= 0.0 and dv * sv <= 0.0
    if in_a and not in_b:
        flags = _UP if sv < 0 else _DOWN
        if dv == 0.0:
            flags |= _RIGHT if su < 0 else _LEFT
            k_in = np.inf if su < 0 else -np.inf
        else:
            k_in = du / abs(dv)
        return flags, min(0.0, k_in), max(0.0, k_in)
    if in_b and not in_a:
        flags = _RIGHT if su > 0 else _LEFT
        k_in = 0.0
        if dv != 0.0:
            flags |= _DOWN if dv > 0 else _UP
            k_in = du / abs(dv)
        return (flags, k_in, np.inf) if su > 0 else (flags, -np.inf, k_in)
    return _ALL, -np.inf, np.inf


@njit(cache=True)
def _tangent(kind: int, du: float, dv: float) -> bool:
    """A segment leaving a corner of ``kind`` in direction (du, dv) is tangent there: its line
    enters neither the blocked cell nor (behind the corner) the cell opposite it, i.e. the
    direction is not strictly inside the blocked quadrant or the opposite one."""
    return bool(du * dv * _SIGN[kind] <= 1e-12 * (du * du + dv * dv))


@njit(cache=True)
def _goal_visibility(
    blocked: np.ndarray,
    kinds: np.ndarray,
    node_of: np.ndarray,
    node_u: np.ndarray,
    node_v: np.ndarray,
    run_l: np.ndarray,
    run_r: np.ndarray,
    gu: float,
    gv: float,
    to_goal: np.ndarray,
    stamp: np.ndarray,
    found: np.ndarray,
    work: np.ndarray,
) -> None:
    """Distance to the goal from every node that sees it (and is tangent), inf elsewhere."""
    w1 = kinds.shape[1]
    nf = _scan(blocked, kinds, run_l, run_r, gu, gv, _ALL, -np.inf, np.inf, stamp, found, work)
    for m in range(nf):
        qv = found[m] // w1
        qu = found[m] - qv * w1
        if not _tangent(kinds[qv, qu], gu - qu, gv - qv):
            continue
        if segment_free_uv(blocked, gu, gv, float(qu), float(qv)):
            to_goal[node_of[qv, qu]] = np.hypot(gu - qu, gv - qv)


@njit(cache=True)
def _astar_chunk(
    blocked: np.ndarray,
    kinds: np.ndarray,
    node_of: np.ndarray,
    node_u: np.ndarray,
    node_v: np.ndarray,
    run_l: np.ndarray,
    run_r: np.ndarray,
    su: float,
    sv: float,
    gu: float,
    gv: float,
    g: np.ndarray,
    parent: np.ndarray,
    closed: np.ndarray,
    heap_key: np.ndarray,
    heap_node: np.ndarray,
    counters: np.ndarray,
    to_goal: np.ndarray,
    stamp: np.ndarray,
    found: np.ndarray,
    work: np.ndarray,
    max_work: int,
) -> tuple[np.ndarray, np.ndarray]:
    """A* expansions (start = n, goal = n + 1) until ``max_work`` more work is done; sets
    counters[2] to 1 when the goal is closed, 2 when the open set ran empty. A corner is
    expanded only into the wedge its arrival allows (``_wedge``)."""
    n = node_u.shape[0]
    start, goal = n, n + 1
    w1 = kinds.shape[1]
    size = counters[0]
    done = 0
    stop_at = work[0] + max_work
    while work[0] < stop_at:
        if size == 0:
            counters[2] = 2
            break
        u = heap_node[0]
        size = heap_pop(heap_key, heap_node, size)
        if closed[u]:
            continue
        closed[u] = True
        if u == goal:
            counters[2] = 1
            break
        done += 1
        flags, kmin, kmax = _ALL, -np.inf, np.inf
        if u == start:
            pu, pv, kind = su, sv, 0
        else:
            pu, pv = float(node_u[u]), float(node_v[u])
            kind = kinds[node_v[u], node_u[u]]
            p = parent[u]
            from_u, from_v = (su, sv) if p == start else (float(node_u[p]), float(node_v[p]))
            flags, kmin, kmax = _wedge(kind, pu - from_u, pv - from_v)
        gu_ = g[u]
        nf = _scan(blocked, kinds, run_l, run_r, pu, pv, flags, kmin, kmax, stamp, found, work)
        for m in range(nf):
            qv = found[m] // w1
            qu = found[m] - qv * w1
            du, dv = qu - pu, qv - pv
            if kind != 0 and not _tangent(kind, du, dv):
                continue  # not tangent at u
            if not _tangent(kinds[qv, qu], -du, -dv):
                continue
            v = node_of[qv, qu]
            if closed[v]:
                continue
            cand = gu_ + np.hypot(du, dv)
            if cand >= g[v]:
                continue
            work[0] += int(abs(du) + abs(dv)) + 1
            if not segment_free_uv(blocked, pu, pv, float(qu), float(qv)):
                continue
            g[v] = cand
            parent[v] = u
            heap_key, heap_node = heap_push(
                heap_key, heap_node, size, cand + np.hypot(gu - qu, gv - qv), v
            )
            size += 1
        if u != start and to_goal[u] < np.inf:
            cand = gu_ + to_goal[u]
            if cand < g[goal]:
                g[goal] = cand
                parent[goal] = u
                heap_key, heap_node = heap_push(heap_key, heap_node, size, cand, goal)
                size += 1
    counters[0] = size
    counters[1] += done
    return heap_key, heap_node


def plan(problem: Problem, budget: Budget) -> PlanResult:
    """``visibility_graph`` on a grid map (``planners.visibility.plan`` hands grids here)."""
    env = problem.env
    assert isinstance(env, GridEnv)
    graph = prepared(problem, ("visibility_grid",), lambda: corners(env.blocked))
    (su, sv), (gu, gv) = env.to_grid_coords(np.array([problem.start[:2], problem.goal[:2]]))
    found = shortest_path(graph, (su, sv), (gu, gv), budget=budget)
    if isinstance(found, Status):
        return PlanResult(found, message="budget ran out while searching the visibility graph")
    uv, expansions = found
    extras = {"graph_nodes": graph.node_count, "expanded_corners": expansions}
    if uv is None:
        return PlanResult(
            Status.NO_VALID_PATH, extras=extras, message="no visible chain of corners"
        )
    path = to_world(env, uv)
    path[0] = problem.start[:2]
    path[-1] = problem.goal[:2]
    return PlanResult(Status.SOLVED, path=path, expanded=expansions, extras=extras)
