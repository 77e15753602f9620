"""Space-time A*: one agent's shortest path through (vertex, time) states, avoiding what others
hold. The shared low level of prioritized planning (a reservation table) and CBS (constraints).

What an agent may not do is given as arrays, so one compiled search serves both:
``occupied[t, v]`` ≥ 0 is the agent (or constraint marker) holding v at time t
(t < ``occupied.shape[0]``); ``forever_from[v]`` the time from which v is held for ever (an
earlier agent resting at its goal); ``edge_blocked`` forbids moving u → v between t and t + 1
when ``occupied[t, v]`` and ``occupied[t + 1, u]`` name the same agent (a swap), and the sorted
``edge_keys`` list further forbidden moves ((t · V + u) · V + v, CBS's edge constraints).
``goal_free_after`` is the last time anything holds the goal: with "stay" the agent may only end
there later. ``conflicts[t, v]`` counts other agents' plans at (v, t) (CBS's conflict-avoidance
table): among equally short paths the search prefers fewer conflicts.

Strategy: g is always t (unit steps and waits), so a state (v, t) is reached first along a
shortest path; beyond ``horizon`` (the last time anything is held) the map is static and states
collapse to (v, horizon + 1), which bounds the search. With "stay" the agent cannot end before
``goal_free_after + 1``, so f = max(t + h, goal_free_after + 1) (admissible and consistent):
without it a goal held late made the search expand every (v, t) below that time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planners.heap import heap_pop, heap_push

FOREVER = np.iinfo(np.int32).max


@njit(cache=True)
def _edge_forbidden(edge_keys, t, u, v, size):  # type: ignore[no-untyped-def]
    if edge_keys.shape[0] == 0:
        return False
    key = (np.int64(t) * size + u) * size + v
    k = np.searchsorted(edge_keys, key)
    return k < edge_keys.shape[0] and edge_keys[k] == key


@njit(cache=True)
def search(  # type: ignore[no-untyped-def]
    nb, degree, h, start, goal, occupied, forever_from, edge_keys, goal_free_after,
    conflicts, horizon, disappear, max_expansions,
):  # fmt: skip
    """The path (vertices from t = 0) and the number of expansions; an empty path when none
    exists (or ``max_expansions`` ran out: the count is then negative)."""
    size = nb.shape[0]
    layers = horizon + 2
    best = np.full(layers * size, FOREVER, dtype=np.int32)  # fewest conflicts seen per state
    cap = 1024
    node_v = np.empty(cap, np.int32)
    node_t = np.empty(cap, np.int32)
    node_parent = np.empty(cap, np.int32)
    node_c = np.empty(cap, np.int32)
    heap_key = np.empty(cap, np.int64)
    heap_node = np.empty(cap, np.int32)
    t_cap = occupied.shape[0]
    has_conflicts = conflicts.shape[0] > 0
    c_cap = conflicts.shape[0]
    nodes = 1
    node_v[0], node_t[0], node_parent[0], node_c[0] = start, 0, -1, 0
    heap = 0
    # With "stay" the agent cannot end before goal_free_after + 1: f = max(t + h, that), an
    # admissible and consistent bound that keeps the search from expanding every (v, t) below
    # it when the goal is held late (the "holding time" of MAPF-LNS's low level).
    earliest = 0 if disappear else goal_free_after + 1
    heap_key, heap_node = heap_push(
        heap_key, heap_node, heap, np.int64(max(h[start], earliest)) << 42, np.int32(0)
    )
    heap += 1
    best[start] = 0
    expanded = 0
    while heap > 0:
        cur = heap_node[0]
        heap = heap_pop(heap_key, heap_node, heap)
        v, t, c = node_v[cur], node_t[cur], node_c[cur]
        layer = min(t, horizon + 1)
        if best[layer * size + v] < c:
            continue  # a better copy of this state was pushed later
        best[layer * size + v] = -1  # closed
        if v == goal and (disappear or t > goal_free_after):
            length = t + 1
            path = np.empty(length, np.int32)
            at = cur
            while at >= 0:
                path[node_t[at]] = node_v[at]
                at = node_parent[at]
            return path, expanded
        if disappear and v == goal:
            continue
        expanded += 1
        if expanded > max_expansions:
            return np.empty(0, np.int32), -expanded
        nt = t + 1
        nlayer = min(nt, horizon + 1)
        for k in range(degree[v] + 1):
            u = nb[v, k] if k < degree[v] else v
            if nt >= forever_from[u]:
                continue
            if nt < t_cap:
                holder = occupied[nt, u]
                if holder >= 0:
                    continue
                if u != v and t < t_cap:
                    other = occupied[t, u]
                    if other >= 0 and occupied[nt, v] == other:
                        continue  # swap with the agent that holds u now and v next
            if _edge_forbidden(edge_keys, t, v, u, size):
                continue
            nc = c
            if has_conflicts and nt < c_cap:
                nc += conflicts[nt, u]
            idx = nlayer * size + u
            if best[idx] <= nc:
                continue
            best[idx] = nc
            if nodes == cap:
                cap *= 2
                node_v = _grow(node_v, cap)
                node_t = _grow(node_t, cap)
                node_parent = _grow(node_parent, cap)
                node_c = _grow(node_c, cap)
            node_v[nodes], node_t[nodes], node_parent[nodes], node_c[nodes] = u, nt, cur, nc
            f = np.int64(max(nt + h[u], earliest))
            key = (f << 42) + (np.int64(nc) << 21) + np.int64((1 << 21) - 1 - min(nt, 2097151))
            heap_key, heap_node = heap_push(heap_key, heap_node, heap, key, np.int32(nodes))
            heap += 1
            nodes += 1
    return np.empty(0, np.int32), expanded


@njit(cache=True)
def _grow(a, cap):  # type: ignore[no-untyped-def]
    out = np.empty(cap, a.dtype)
    out[: a.shape[0]] = a
    return out
