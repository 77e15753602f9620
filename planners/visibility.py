"""Exact Euclidean shortest paths among polygons: the visibility graph.

Lozano-Pérez, T. and Wesley, M. A. (1979), "An algorithm for planning collision-free paths among
polyhedral obstacles", Communications of the ACM 22(10), 560-570: a shortest path in a polygonal
domain is a polyline whose interior vertices are obstacle vertices, so Dijkstra over the graph of
mutually visible vertices finds it. ALGORITHMS.md §1 makes it the optimum every polygon planner
is measured against. Choices the paper leaves open:
- free space is closed (``boundary − union(obstacle interiors)``, ``PolygonEnv``): paths may run
  along edges, pass through a vertex where two obstacles touch, and end on a boundary;
- nodes are only the corners where the free region is reflex (the obstacle is convex there) plus
  pinch points (a vertex the free region touches more than once), the only vertices a shortest
  path can bend at; holes and a non-convex boundary are handled alike (rings of the free region);
- an edge between two corners is kept only when it is tangent at both ends (both ring
  neighbours on one side), the reduced visibility graph: every shortest-path edge is tangent;
- visibility is exact up to ``TOLERANCE``: a segment is free when it crosses no boundary edge
  transversally and the midpoint of every piece between its boundary contacts is in free space;
- the search is A* with the straight-line heuristic (consistent, so the result is Dijkstra's).

The work is split into ``build`` (corners and their visibility, reusable for every query on the
same map) and ``VisibilityGraph.shortest_path`` (connect start and goal, search).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit

from planners.params import NoParams
from planners.polygons import TOLERANCE, PolygonEnv
from planners.problem import Budget, PlanResult, Problem, Status

# Pair tests per compiled call between two budget checks of the build.
_PAIRS_PER_CHUNK = 200_000


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Corners of the free region and the visible, tangent pairs among them."""

    nodes: np.ndarray  # (n, 2) corner positions
    before: np.ndarray  # (n, 2) ring neighbour before each corner (tangency test)
    after: np.ndarray  # (n, 2) ring neighbour after each corner
    tangent_only: np.ndarray  # (n,) bool: False at pinch points (no tangency filter)
    edges: np.ndarray  # (E, 4) boundary edges of the free region: x0, y0, x1, y1
    tol: float
    indptr: np.ndarray  # CSR adjacency among corners (both directions)
    indices: np.ndarray
    weights: np.ndarray

    @property
    def edge_count(self) -> int:
        """Undirected corner-corner edges."""
        return int(self.indices.shape[0]) // 2

    def segment_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        scratch = np.empty(2 * self.edges.shape[0] + 2)
        return bool(_segment_free(a[0], a[1], b[0], b[1], self.edges, self.tol, scratch))

    def shortest_path(
        self, start: tuple[float, float], goal: tuple[float, float]
    ) -> np.ndarray | None:
        """The shortest path from ``start`` to ``goal`` as world points, or None if none exists.

        Both points must lie in free space (the runner validates them).
        """
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        if self.segment_free((sx, sy), (gx, gy)):
            return np.array([[sx, sy], [gx, gy]])
        args = (self.nodes, self.before, self.after, self.tangent_only, self.edges, self.tol)
        from_start = _visible_from(sx, sy, *args)
        to_goal = _visible_from(gx, gy, *args)
        order = _astar(
            self.indptr, self.indices, self.weights, self.nodes, from_start, to_goal, gx, gy
        )
        if order.shape[0] == 0:
            return None
        path = np.vstack([[sx, sy], self.nodes[order], [gx, gy]])
        keep = np.ones(len(path), dtype=bool)
        keep[1:] = np.any(path[1:] != path[:-1], axis=1)
        keep[-1] = True
        return path[keep]


def build(env: PolygonEnv, *, budget: Budget | None = None) -> VisibilityGraph | Status:
    """The reusable part: corners of the free region and their mutual visibility.

    Returns the budget's status (TIMEOUT/CANCELLED) instead of a graph when it runs out.
    """
    tol = TOLERANCE * env.scale
    edges, nodes, before, after, tangent_only = _corners(env.free, tol)
    n = nodes.shape[0]
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    rows_per_chunk = max(1, _PAIRS_PER_CHUNK // max(n, 1))
    for i0 in range(0, n, rows_per_chunk):
        if budget is not None and (stop := budget.exhausted()) is not None:
            return stop
        i1 = min(n, i0 + rows_per_chunk)
        visible = _visible_pairs(nodes, before, after, tangent_only, edges, tol, i0, i1)
        r, c = np.nonzero(visible)
        rows.append(r + i0)
        cols.append(c)
    if budget is not None and (stop := budget.exhausted()) is not None:
        return stop
    i = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    j = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    src = np.concatenate([i, j])
    dst = np.concatenate([j, i])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    weights = np.hypot(*(nodes[dst] - nodes[src]).T) if len(src) else np.zeros(0)
    return VisibilityGraph(
        nodes, before, after, tangent_only, edges, tol, indptr, dst.astype(np.int64), weights
    )


def plan(
    problem: Problem, params: NoParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    env = problem.env
    if not isinstance(env, PolygonEnv):
        raise TypeError("visibility_graph plans on polygon maps (the runner converts grids)")
    graph = build(env, budget=budget)
    if isinstance(graph, Status):
        return PlanResult(graph, message="budget ran out while building the visibility graph")
    if (stop := budget.exhausted()) is not None:
        return PlanResult(stop, message="budget ran out after building the visibility graph")
    path = graph.shortest_path(problem.start, problem.goal)
    extras = {"graph_nodes": int(graph.nodes.shape[0]), "graph_edges": graph.edge_count}
    if path is None:
        return PlanResult(
            Status.NO_VALID_PATH, extras=extras, message="no visible chain of corners"
        )
    return PlanResult(Status.SOLVED, path=path, extras=extras)


# -- corners of the free region -----------------------------------------------------------


def _corners(
    free: shapely.Geometry, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary edges and graph nodes of the free region.

    Strategy: orient every part (exterior counter-clockwise, holes clockwise) so free space is
    on the left of every ring, take all ring coordinates at once, and find each vertex's ring
    neighbours by shifting within its ring; a right turn is a reflex corner of free space.
    """
    parts = shapely.get_parts(free)
    parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    parts = shapely.orient_polygons(parts[~shapely.is_empty(parts)])
    rings = shapely.get_rings(parts)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    # Drop each ring's closing point and repeated consecutive points.
    last = np.ones(len(coords), dtype=bool)
    last[:-1] = ring_of[1:] != ring_of[:-1]
    repeat = np.zeros(len(coords), dtype=bool)
    repeat[1:] = (ring_of[1:] == ring_of[:-1]) & np.all(coords[1:] == coords[:-1], axis=1)
    keep = ~last & ~repeat
    pts, ring_of = coords[keep], ring_of[keep]
    if len(pts) == 0:
        empty2 = np.zeros((0, 2))
        return np.zeros((0, 4)), empty2, empty2, empty2, np.zeros(0, dtype=bool)
    first = np.ones(len(pts), dtype=bool)
    first[1:] = ring_of[1:] != ring_of[:-1]
    starts = np.flatnonzero(first)
    ends = np.append(starts[1:], len(pts)) - 1  # last index of each ring
    ring_no = np.cumsum(first) - 1
    idx = np.arange(len(pts))
    prev_idx = np.where(first, ends[ring_no], idx - 1)
    is_last = np.zeros(len(pts), dtype=bool)
    is_last[ends] = True
    next_idx = np.where(is_last, starts[ring_no], idx + 1)
    before, after = pts[prev_idx], pts[next_idx]
    edges = np.hstack([pts, after])

    u, v = pts - before, after - pts
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    norm = np.hypot(*u.T) * np.hypot(*v.T)
    reflex = cross < -1e-12 * norm
    # Pinch points: positions the free region's rings visit more than once.
    _, inverse, counts = np.unique(pts, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    pinch = counts[inverse] > 1
    single = reflex & ~pinch
    pinch_idx = np.flatnonzero(pinch)
    _, first_of = np.unique(inverse[pinch_idx], return_index=True)
    pinch_pick = pinch_idx[first_of]
    chosen = np.concatenate([np.flatnonzero(single), pinch_pick])
    tangent_only = np.concatenate(
        [np.ones(int(single.sum()), dtype=bool), np.zeros(len(pinch_pick), dtype=bool)]
    )
    return (
        np.ascontiguousarray(edges),
        np.ascontiguousarray(pts[chosen]),
        np.ascontiguousarray(before[chosen]),
        np.ascontiguousarray(after[chosen]),
        tangent_only,
    )


# -- compiled geometry ---------------------------------------------------------------------


@njit(cache=True)
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _point_free(x: float, y: float, edges: np.ndarray, tol: float) -> bool:
    """In the closed free region: on a boundary edge, or inside by the crossing-number rule."""
    inside = False
    tol2 = tol * tol
    for k in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        if (
            min(x0, x1) - tol <= x <= max(x0, x1) + tol
            and min(y0, y1) - tol <= y <= max(y0, y1) + tol
        ):
            dx, dy = x1 - x0, y1 - y0
            t = ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)
            t = min(1.0, max(0.0, t))
            ex, ey = x0 + t * dx - x, y0 + t * dy - y
            if ex * ex + ey * ey <= tol2:
                return True
        if (y0 > y) != (y1 > y):
            if x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
                inside = not inside
    return inside


@njit(cache=True)
def _segment_free(
    ax: float, ay: float, bx: float, by: float, edges: np.ndarray, tol: float, scratch: np.ndarray
) -> bool:
    """Is the segment a-b inside the closed free region bounded by ``edges``?

    A transversal crossing of an edge interior leaves free space at once. Otherwise the
    segment is cut at every point where it touches the boundary (edge end points on it,
    collinear overlaps), and the midpoint of every piece is tested.
    """
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    length = np.sqrt(length2)
    if length <= tol:
        return _point_free(ax, ay, edges, tol)
    xmin, xmax = min(ax, bx) - tol, max(ax, bx) + tol
    ymin, ymax = min(ay, by) - tol, max(ay, by) + tol
    nb = 0
    for k in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        if max(x0, x1) < xmin or min(x0, x1) > xmax or max(y0, y1) < ymin or min(y0, y1) > ymax:
            continue
        d0 = _orient(ax, ay, bx, by, x0, y0) / length
        d1 = _orient(ax, ay, bx, by, x1, y1) / length
        if (d0 > tol and d1 > tol) or (d0 < -tol and d1 < -tol):
            continue
        elen = np.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
        da = _orient(x0, y0, x1, y1, ax, ay) / elen
        db = _orient(x0, y0, x1, y1, bx, by) / elen
        if (da > tol and db > tol) or (da < -tol and db < -tol):
            continue
        on0 = abs(d0) <= tol
        on1 = abs(d1) <= tol
        if not on0 and not on1:
            if abs(da) > tol and abs(db) > tol:
                return False  # proper crossing of an edge interior
            continue  # a or b lies on the edge: contact at an end of the segment
        if on0:
            t = ((x0 - ax) * dx + (y0 - ay) * dy) / length2
            if 0.0 < t < 1.0:
                scratch[nb] = t
                nb += 1
        if on1:
            t = ((x1 - ax) * dx + (y1 - ay) * dy) / length2
            if 0.0 < t < 1.0:
                scratch[nb] = t
                nb += 1
    # Insertion sort: there are few contacts.
    for i in range(1, nb):
        key = scratch[i]
        j = i - 1
        while j >= 0 and scratch[j] > key:
            scratch[j + 1] = scratch[j]
            j -= 1
        scratch[j + 1] = key
    lo = 0.0
    for i in range(nb + 1):
        hi = scratch[i] if i < nb else 1.0
        if (hi - lo) * length > tol:
            m = 0.5 * (lo + hi)
            if not _point_free(ax + m * dx, ay + m * dy, edges, tol):
                return False
        lo = hi
    return True


@njit(cache=True)
def _tangent(
    px: float, py: float, qx: float, qy: float, before: np.ndarray, after: np.ndarray, tol: float
) -> bool:
    """Both ring neighbours of corner p lie on one side of the line p-q (or on it)."""
    length = np.sqrt((qx - px) ** 2 + (qy - py) ** 2)
    s1 = _orient(px, py, qx, qy, before[0], before[1]) / length
    s2 = _orient(px, py, qx, qy, after[0], after[1]) / length
    return not ((s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol))


@njit(cache=True)
def _visible_pairs(
    nodes: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    tangent_only: np.ndarray,
    edges: np.ndarray,
    tol: float,
    i0: int,
    i1: int,
) -> np.ndarray:
    """``out[i - i0, j]`` for ``i0 <= i < i1 < j``: corners i and j see each other, tangentially."""
    n = nodes.shape[0]
    out = np.zeros((i1 - i0, n), dtype=np.bool_)
    scratch = np.empty(2 * edges.shape[0] + 2)
    for i in range(i0, i1):
        px, py = nodes[i, 0], nodes[i, 1]
        for j in range(i + 1, n):
            qx, qy = nodes[j, 0], nodes[j, 1]
            if abs(qx - px) <= tol and abs(qy - py) <= tol:
                continue
            if tangent_only[i] and not _tangent(px, py, qx, qy, before[i], after[i], tol):
                continue
            if tangent_only[j] and not _tangent(qx, qy, px, py, before[j], after[j], tol):
                continue
            out[i - i0, j] = _segment_free(px, py, qx, qy, edges, tol, scratch)
    return out


@njit(cache=True)
def _visible_from(
    sx: float,
    sy: float,
    nodes: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    tangent_only: np.ndarray,
    edges: np.ndarray,
    tol: float,
) -> np.ndarray:
    """Distance from the point s to every corner it sees tangentially (inf elsewhere)."""
    n = nodes.shape[0]
    dist = np.full(n, np.inf)
    scratch = np.empty(2 * edges.shape[0] + 2)
    for j in range(n):
        qx, qy = nodes[j, 0], nodes[j, 1]
        d = np.sqrt((qx - sx) ** 2 + (qy - sy) ** 2)
        if d <= tol:
            dist[j] = d
            continue
        if tangent_only[j] and not _tangent(qx, qy, sx, sy, before[j], after[j], tol):
            continue
        if _segment_free(sx, sy, qx, qy, edges, tol, scratch):
            dist[j] = d
    return dist


@njit(cache=True)
def _astar(
    indptr: np.ndarray,
    indices: np.ndarray,
    weights: np.ndarray,
    nodes: np.ndarray,
    from_start: np.ndarray,
    to_goal: np.ndarray,
    gx: float,
    gy: float,
) -> np.ndarray:
    """Corner sequence of the shortest start→goal chain (start = n, goal = n + 1); empty if none."""
    n = nodes.shape[0]
    start, goal = n, n + 1
    h = np.sqrt((nodes[:, 0] - gx) ** 2 + (nodes[:, 1] - gy) ** 2)
    g = np.full(n + 2, np.inf)
    parent = np.full(n + 2, -1, dtype=np.int64)
    closed = np.zeros(n + 2, dtype=np.bool_)
    g[start] = 0.0
    heap = [(0.0, start)]
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == goal:
            break
        if u == start:
            for v in range(n):
                cand = from_start[v]
                if cand < g[v]:
                    g[v] = cand
                    parent[v] = start
                    heapq.heappush(heap, (cand + h[v], v))
            continue
        gu = g[u]
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            cand = gu + weights[k]
            if cand < g[v]:
                g[v] = cand
                parent[v] = u
                heapq.heappush(heap, (cand + h[v], v))
        cand = gu + to_goal[u]
        if cand < g[goal]:
            g[goal] = cand
            parent[goal] = u
            heapq.heappush(heap, (cand, goal))
    if not closed[goal]:
        return np.zeros(0, dtype=np.int64)
    count = 0
    v = parent[goal]
    while v != start:
        count += 1
        v = parent[v]
    order = np.empty(count, dtype=np.int64)
    v = parent[goal]
    for k in range(count - 1, -1, -1):
        order[k] = v
        v = parent[v]
    return order
