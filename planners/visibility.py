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
  transversally and every piece between its boundary contacts is in free space (its midpoint,
  or the corner it leaves tangentially, decides); edges are bucketed in a uniform grid, so a
  segment only meets the edges along it;
- the search is A* with the straight-line heuristic (consistent, so the result is Dijkstra's).

The work is split into ``build`` (corners and their visibility, reusable for every query on the
same map) and ``VisibilityGraph.shortest_path`` (connect start and goal, search). The build
tests O(n²) corner pairs: fine for hundreds to a few thousand corners. Grid maps are not
converted to polygons for it: ``plan`` hands them to ``planners.visibility_grid``, which finds
the same optimum on the grid's cell corners with a lazy search (a 512×512 Moving AI map has
~80 000 corners, far beyond an O(n²) build).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit

from planners import visibility_grid
from planners.grid import GridEnv
from planners.params import NoParams
from planners.polygons import TOLERANCE, PolygonEnv
from planners.problem import Budget, PlanResult, Problem, Status, prepared

# Pair tests per compiled call between two budget checks of the build.
_PAIRS_PER_CHUNK = 200_000
# Angular buckets per candidate when a corner's candidates are put in angular order: finer
# buckets, closer to a true sort, let the cached blocker catch more (stars map: 1 -> 75 k
# caught, 8 -> 85 k of the 110 k; a true sort: 85 k, but the sort costs more).
_BUCKETS_PER_CANDIDATE = 8


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Corners of the free region and the visible, tangent pairs among them."""

    nodes: np.ndarray  # (n, 2) corner positions
    before: np.ndarray  # (n, 2) ring neighbour before each corner (tangency test)
    after: np.ndarray  # (n, 2) ring neighbour after each corner
    tangent_only: np.ndarray  # (n,) bool: False at pinch points (no tangency filter)
    index: EdgeIndex  # boundary edges of the free region, bucketed
    indptr: np.ndarray  # CSR adjacency among corners (both directions)
    indices: np.ndarray
    weights: np.ndarray

    @property
    def boundary_edges(self) -> np.ndarray:
        """(E, 4) boundary edges of the free region: x0, y0, x1, y1."""
        return self.index[0][:, :4]

    @property
    def edge_count(self) -> int:
        """Undirected corner-corner edges."""
        return int(self.indices.shape[0]) // 2

    def segment_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """The exact closed-free-space test for one segment (no shortcut at its ends)."""
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        return bool(_segment_free(ax, ay, bx, by, False, False, self.index, _scratch(self.index)))

    def shortest_path(
        self, start: tuple[float, float], goal: tuple[float, float]
    ) -> np.ndarray | None:
        """The shortest path from ``start`` to ``goal`` as world points, or None if none exists
        (also when either point is not in free space)."""
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        index, work = self.index, _scratch(self.index)
        s_clear, s_free = _point_status(sx, sy, index, work[1])
        g_clear, g_free = _point_status(gx, gy, index, work[1])
        if not (s_free and g_free):
            return None
        if _segment_free(sx, sy, gx, gy, s_clear, g_clear, index, work):
            return np.array([[sx, sy], [gx, gy]])
        corners = (self.nodes, self.before, self.after, self.tangent_only)
        from_start = _visible_from(sx, sy, s_clear, *corners, index, work)
        to_goal = _visible_from(gx, gy, g_clear, *corners, index, work)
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
    edges, nodes, before, after, tangent_only = _corners(env.free)
    index = edge_index(edges, tol)
    n = nodes.shape[0]
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    rows_per_chunk = max(1, _PAIRS_PER_CHUNK // max(n, 1))
    work = _scratch(index)
    for i0 in range(0, n, rows_per_chunk):
        if budget is not None and (stop := budget.exhausted()) is not None:
            return stop
        i1 = min(n, i0 + rows_per_chunk)
        r, c = _visible_pairs(nodes, before, after, tangent_only, index, work, i0, i1)
        rows.append(r)
        cols.append(c)
    if budget is not None and (stop := budget.exhausted()) is not None:
        return stop
    i = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    j = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    indptr, indices, weights = _csr(nodes, i, j)
    return VisibilityGraph(nodes, before, after, tangent_only, index, indptr, indices, weights)


def plan(
    problem: Problem, params: NoParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    env = problem.env
    if isinstance(env, GridEnv):
        return visibility_grid.plan(problem, budget)  # the same optimum, on the grid itself
    if not isinstance(env, PolygonEnv):
        raise TypeError("visibility_graph plans on polygon and grid maps")
    graph = prepared(problem, ("visibility_graph",), lambda: build(env, budget=budget))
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


def _ring_neighbours(ring_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the previous and next vertex of each vertex within its (closed) ring."""
    first = np.ones(len(ring_of), dtype=bool)
    first[1:] = ring_of[1:] != ring_of[:-1]
    starts = np.flatnonzero(first)
    ends = np.append(starts[1:], len(ring_of)) - 1
    ring_no = np.cumsum(first) - 1
    idx = np.arange(len(ring_of))
    is_last = np.zeros(len(ring_of), dtype=bool)
    is_last[ends] = True
    return np.where(first, ends[ring_no], idx - 1), np.where(is_last, starts[ring_no], idx + 1)


def _turns(pts: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflex (right turn, free space on the left) and straight-through vertices."""
    u, v = pts - pts[prev], pts[nxt] - pts
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    eps = 1e-12 * np.hypot(*u.T) * np.hypot(*v.T)
    return cross < -eps, (np.abs(cross) <= eps) & (dot > 0)


def _as_points(xy: np.ndarray) -> np.ndarray:
    """(N, 2) floats as N complex numbers: ``np.unique`` on them equals ``np.unique(axis=0)``
    on the rows (same values, same order) at a fraction of the cost."""
    return np.ascontiguousarray(xy, dtype=np.float64).view(np.complex128).reshape(-1)


def _corners(
    free: shapely.Geometry,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary edges and graph nodes of the free region.

    Strategy: orient every part (exterior counter-clockwise, holes clockwise) so free space is
    on the left of every ring, take all ring coordinates at once, and find each vertex's ring
    neighbours by shifting within its ring; a right turn is a reflex corner of free space.
    Straight-through vertices are dropped from the edges (fewer, longer edges), except at
    pinch points.
    """
    parts = shapely.get_parts(free)
    parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    parts = shapely.orient_polygons(parts[~shapely.is_empty(parts)])
    coords, ring_of = shapely.get_coordinates(shapely.get_rings(parts), return_index=True)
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
    # Pinch points: positions the free region's rings visit more than once.
    _, inverse, counts = np.unique(_as_points(pts), return_inverse=True, return_counts=True)
    pinch = counts[inverse.reshape(-1)] > 1
    prev, nxt = _ring_neighbours(ring_of)
    _, straight = _turns(pts, prev, nxt)
    keep = ~straight | pinch
    pts, ring_of, pinch = pts[keep], ring_of[keep], pinch[keep]
    prev, nxt = _ring_neighbours(ring_of)
    reflex, _ = _turns(pts, prev, nxt)
    edges = np.hstack([pts, pts[nxt]])

    single = np.flatnonzero(reflex & ~pinch)
    pinch_idx = np.flatnonzero(pinch)
    _, first_of = np.unique(_as_points(pts[pinch_idx]), return_index=True)
    chosen = np.concatenate([single, pinch_idx[first_of]])
    tangent_only = np.arange(len(chosen)) < len(single)
    return (
        np.ascontiguousarray(edges),
        np.ascontiguousarray(pts[chosen]),
        np.ascontiguousarray(pts[prev[chosen]]),
        np.ascontiguousarray(pts[nxt[chosen]]),
        tangent_only,
    )


# -- bucketed edges ------------------------------------------------------------------------

# (edges (E, 5): x0 y0 x1 y1 length, frame [ox, oy, cell size, tol], shape [nx, ny],
#  cell_start, cell_edges)
EdgeIndex = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def edge_index(edges: np.ndarray, tol: float) -> EdgeIndex:
    """Bucket the edges in a uniform grid of about one cell per edge.

    Each edge is entered in every cell its tolerance-widened supercover touches, so a segment
    only meets the edges listed in the cells it passes through.
    """
    edges = np.column_stack([edges, np.hypot(edges[:, 2] - edges[:, 0], edges[:, 3] - edges[:, 1])])
    if len(edges) == 0:
        frame = np.array([0.0, 0.0, 1.0, tol])
        return edges, frame, np.array([1, 1]), np.zeros(2, dtype=np.int64), np.zeros(0, np.int64)
    xs, ys = edges[:, [0, 2]], edges[:, [1, 3]]
    ox, oy = xs.min() - 2 * tol, ys.min() - 2 * tol
    width, height = xs.max() + 2 * tol - ox, ys.max() + 2 * tol - oy
    size = max(np.sqrt(width * height / len(edges)), width / 4096, height / 4096, 4 * tol)
    nx, ny = int(np.ceil(width / size)), int(np.ceil(height / size))
    frame = np.array([ox, oy, size, tol])
    shape = np.array([nx, ny], dtype=np.int64)
    counts = _register(edges, frame, shape, np.zeros(0, dtype=np.int64), np.zeros(0, np.int64))
    cell_start = np.zeros(nx * ny + 1, dtype=np.int64)
    np.cumsum(counts, out=cell_start[1:])
    cell_edges = np.zeros(cell_start[-1], dtype=np.int64)
    _register(edges, frame, shape, cell_start.copy(), cell_edges)
    return edges, frame, shape, cell_start, cell_edges


def _scratch(index: EdgeIndex) -> tuple[np.ndarray, np.ndarray]:
    """Work arrays for the compiled tests: contact parameters and per-edge visit stamps (the
    last slot: the current stamp; the one before: the edge that blocked the last segment)."""
    e = index[0].shape[0]
    stamp = np.zeros(e + 2, dtype=np.int64)
    stamp[-2] = -1
    return np.empty(2 * e + 2), stamp


# -- compiled geometry ---------------------------------------------------------------------


@njit(cache=True)
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _column_rows(
    ax: float, ay: float, bx: float, by: float, c: int, frame: np.ndarray, ny: int
) -> tuple[int, int]:
    """Rows of column ``c`` that the tolerance-widened segment a-b touches."""
    ox, oy, size, tol = frame[0], frame[1], frame[2], frame[3]
    lo_x, hi_x = min(ax, bx), max(ax, bx)
    x0 = min(max(ox + c * size - tol, lo_x), hi_x)
    x1 = min(max(ox + (c + 1) * size + tol, lo_x), hi_x)
    if bx == ax:
        y0, y1 = ay, by
    else:
        slope = (by - ay) / (bx - ax)
        y0, y1 = ay + (x0 - ax) * slope, ay + (x1 - ax) * slope
    r0 = int(np.floor((min(y0, y1) - tol - oy) / size))
    r1 = int(np.floor((max(y0, y1) + tol - oy) / size))
    return max(r0, 0), min(r1, ny - 1)


@njit(cache=True)
def _columns(ax: float, bx: float, frame: np.ndarray, nx: int) -> tuple[int, int, int]:
    """First column, one past the last, and the step, walking from a towards b."""
    ox, size, tol = frame[0], frame[2], frame[3]
    c0 = min(max(int(np.floor((min(ax, bx) - tol - ox) / size)), 0), nx - 1)
    c1 = min(max(int(np.floor((max(ax, bx) + tol - ox) / size)), 0), nx - 1)
    if ax <= bx:
        return c0, c1 + 1, 1
    return c1, c0 - 1, -1


@njit(cache=True)
def _register(
    edges: np.ndarray,
    frame: np.ndarray,
    shape: np.ndarray,
    cursor: np.ndarray,
    cell_edges: np.ndarray,
) -> np.ndarray:
    """Count (empty ``cursor``) or fill the edge lists of the cells each edge touches."""
    nx, ny = shape[0], shape[1]
    counts = np.zeros(nx * ny, dtype=np.int64)
    fill = cursor.shape[0] > 0
    for k in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        c_from, c_to, step = _columns(x0, x1, frame, nx)
        for c in range(c_from, c_to, step):
            r0, r1 = _column_rows(x0, y0, x1, y1, c, frame, ny)
            for r in range(r0, r1 + 1):
                cell = r * nx + c
                if fill:
                    cell_edges[cursor[cell]] = k
                    cursor[cell] += 1
                counts[cell] += 1
    return counts


@njit(cache=True)
def _near_edge(x: float, y: float, edges: np.ndarray, k: int, tol: float) -> bool:
    x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
    if not (min(x0, x1) - tol <= x <= max(x0, x1) + tol):
        return False
    if not (min(y0, y1) - tol <= y <= max(y0, y1) + tol):
        return False
    dx, dy = x1 - x0, y1 - y0
    t = min(1.0, max(0.0, ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)))
    ex, ey = x0 + t * dx - x, y0 + t * dy - y
    return bool(ex * ex + ey * ey <= tol * tol)


@njit(cache=True)
def _point_status(x: float, y: float, index: EdgeIndex, stamp: np.ndarray) -> tuple[bool, bool]:
    """(strictly inside free space, in the closed free space) for one point.

    On an edge: only the point's own cell can hold it. Inside: the crossing number of the
    ray to +x, which meets only edges bucketed in the point's row of cells.
    """
    edges, frame, shape, cell_start, cell_edges = index
    tol = frame[3]
    nx, ny = shape[0], shape[1]
    c = int(np.floor((x - frame[0]) / frame[2]))
    r = int(np.floor((y - frame[1]) / frame[2]))
    if not (0 <= r < ny) or c >= nx:
        return False, False
    c = max(c, 0)
    cell = r * nx + c
    for m in range(cell_start[cell], cell_start[cell + 1]):
        if _near_edge(x, y, edges, cell_edges[m], tol):
            return False, True
    stamp[-1] += 1
    mark = stamp[-1]
    inside = False
    for cc in range(c, nx):
        cell = r * nx + cc
        for m in range(cell_start[cell], cell_start[cell + 1]):
            k = cell_edges[m]
            if stamp[k] == mark:
                continue
            stamp[k] = mark
            x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
            if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
                inside = not inside
    return inside, inside


@njit(cache=True)
def _contact(
    ax: float,
    ay: float,
    dx: float,
    dy: float,
    length: float,
    edges: np.ndarray,
    k: int,
    tol: float,
    ts: np.ndarray,
    nb: int,
) -> int:
    """Record where segment a-(a+d) touches edge k (parameters in (0, 1) appended to ``ts``);
    the new count, or -1 when the segment crosses the edge's interior transversally."""
    x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
    # Signed distances of the edge's ends from the segment's line, and vice versa.
    lim = tol * length
    d0 = dx * (y0 - ay) - dy * (x0 - ax)
    d1 = dx * (y1 - ay) - dy * (x1 - ax)
    if (d0 > lim and d1 > lim) or (d0 < -lim and d1 < -lim):
        return nb
    ex, ey = x1 - x0, y1 - y0
    elim = tol * edges[k, 4]
    da = ex * (ay - y0) - ey * (ax - x0)
    db = ex * (ay + dy - y0) - ey * (ax + dx - x0)
    if (da > elim and db > elim) or (da < -elim and db < -elim):
        return nb
    on0, on1 = abs(d0) <= lim, abs(d1) <= lim
    if not on0 and not on1:
        if abs(da) > elim and abs(db) > elim:
            return -1  # proper crossing of an edge interior
        return nb  # a or b lies on the edge: a contact at an end of the segment
    length2 = length * length
    if on0:
        t = ((x0 - ax) * dx + (y0 - ay) * dy) / length2
        if 0.0 < t < 1.0:
            ts[nb] = t
            nb += 1
    if on1:
        t = ((x1 - ax) * dx + (y1 - ay) * dy) / length2
        if 0.0 < t < 1.0:
            ts[nb] = t
            nb += 1
    return nb


@njit(cache=True)
def _crosses(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    edges: np.ndarray,
    k: int,
    tol: float,
    ts: np.ndarray,
) -> bool:
    """Does segment a-b cross the interior of edge k transversally (so it is not free)?"""
    dx, dy = bx - ax, by - ay
    return _contact(ax, ay, dx, dy, np.sqrt(dx * dx + dy * dy), edges, k, tol, ts, 0) < 0


@njit(cache=True)
def _segment_free(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    a_clear: bool,
    b_clear: bool,
    index: EdgeIndex,
    work: tuple[np.ndarray, np.ndarray],
) -> bool:
    """Is the segment a-b inside the closed free region?

    A transversal crossing of an edge interior leaves free space at once. Otherwise the
    segment is cut at every point where it touches the boundary (edge end points on it,
    collinear overlaps) and each piece is wholly free or wholly blocked: the midpoint decides,
    except for a piece that starts at a "clear" end (an end strictly inside free space, or a
    corner left tangentially), which is free. Only the edges bucketed in the cells along the
    segment are looked at, nearest to a first.
    """
    edges, frame, shape, cell_start, cell_edges = index
    ts, stamp = work
    tol = frame[3]
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    if length2 <= tol * tol:
        return _point_status(ax, ay, index, stamp)[1]
    length = np.sqrt(length2)
    stamp[-1] += 1  # a fresh visit mark for this segment
    mark = stamp[-1]
    nb = 0
    c_from, c_to, step = _columns(ax, bx, frame, shape[0])
    up = ay <= by
    for c in range(c_from, c_to, step):
        r0, r1 = _column_rows(ax, ay, bx, by, c, frame, shape[1])
        for rr in range(r1 - r0 + 1):
            r = r0 + rr if up else r1 - rr  # nearest to a first: blocked segments stop early
            cell = r * shape[0] + c
            for m in range(cell_start[cell], cell_start[cell + 1]):
                k = cell_edges[m]
                if stamp[k] == mark:
                    continue
                stamp[k] = mark
                nb = _contact(ax, ay, dx, dy, length, edges, k, tol, ts, nb)
                if nb < 0:
                    stamp[-2] = k
                    return False
    if nb == 0 and (a_clear or b_clear):
        return True
    for i in range(1, nb):  # insertion sort: there are few contacts
        key = ts[i]
        j = i - 1
        while j >= 0 and ts[j] > key:
            ts[j + 1] = ts[j]
            j -= 1
        ts[j + 1] = key
    lo = 0.0
    for i in range(nb + 1):
        hi = ts[i] if i < nb else 1.0
        clear = (i == 0 and a_clear) or (i == nb and b_clear)
        if not clear and (hi - lo) * length > tol:
            mid = 0.5 * (lo + hi)
            if not _point_status(ax + mid * dx, ay + mid * dy, index, stamp)[1]:
                return False
        lo = hi
    return True


@njit(cache=True, inline="always")
def _tangent(
    px: float,
    py: float,
    qx: float,
    qy: float,
    before: np.ndarray,
    after: np.ndarray,
    k: int,
    tol: float,
) -> bool:
    """Both ring neighbours of corner k (at p) lie on one side of the line p-q (or within
    ``tol`` of it). At a reflex corner this also means the segment leaves p into free space."""
    dx, dy = qx - px, qy - py
    c1 = dx * (before[k, 1] - py) - dy * (before[k, 0] - px)
    c2 = dx * (after[k, 1] - py) - dy * (after[k, 0] - px)
    if c1 * c2 >= 0.0:
        return True
    return bool(min(abs(c1), abs(c2)) <= tol * np.sqrt(dx * dx + dy * dy))


@njit(cache=True, inline="always")
def _pseudo_angle(dx: float, dy: float) -> float:
    """A monotone stand-in for the direction of (dx, dy) != 0, in [0, 4) clockwise from +y:
    sorting by it sorts directions by angle, without trigonometry."""
    a = dy / (abs(dx) + abs(dy))
    return 1.0 - a if dx >= 0.0 else 3.0 + a


@njit(cache=True)
def _visible_candidates(
    px: float,
    py: float,
    p_clear: bool,
    cand: np.ndarray,
    key: np.ndarray,
    m: int,
    nodes: np.ndarray,
    tangent_only: np.ndarray,
    index: EdgeIndex,
    work: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """Which of the corners ``cand[:m]`` (at pseudo-angles ``key[:m]`` around p) p sees: the
    visible ones, in the order of ``cand``.

    They are tested in angular order (a counting sort into ``_BUCKETS_PER_CANDIDATE``
    angular buckets per candidate), so the edge that blocked the last blocked segment is tried
    first: it blocks most of the next directions too (one cheap edge test instead of a walk
    along the segment). Every result is the exact ``_segment_free`` answer.
    """
    edges = index[0]
    tol = index[1][3]
    ts, stamp = work
    buckets = _BUCKETS_PER_CANDIDATE * m
    start = np.zeros(buckets + 1, dtype=np.int64)
    bucket = np.empty(m, dtype=np.int64)
    for t in range(m):
        bucket[t] = min(int(key[t] * (0.25 * buckets)), buckets - 1)
        start[bucket[t] + 1] += 1
    for b in range(buckets):
        start[b + 1] += start[b]
    order = np.empty(m, dtype=np.int64)
    for t in range(m):
        order[start[bucket[t]]] = t
        start[bucket[t]] += 1
    visible = np.zeros(m, dtype=np.bool_)
    blocker = -1
    for slot in order:
        j = cand[slot]
        qx, qy = nodes[j, 0], nodes[j, 1]
        if blocker >= 0 and _crosses(px, py, qx, qy, edges, blocker, tol, ts):
            continue  # the edge that blocked the last segment blocks this one too
        if _segment_free(px, py, qx, qy, p_clear, tangent_only[j], index, work):
            visible[slot] = True
        else:
            blocker = stamp[-2]
    return cand[:m][visible]


@njit(cache=True)
def _visible_pairs(
    nodes: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    tangent_only: np.ndarray,
    index: EdgeIndex,
    work: tuple[np.ndarray, np.ndarray],
    i0: int,
    i1: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``i0 <= i < i1``, ``i < j`` of corners that see each other, tangentially.

    The tangency tests at both ends come first (they reject most pairs for a few
    multiplications), then the survivors go through ``_visible_candidates``.
    """
    n = nodes.shape[0]
    tol = index[1][3]
    cand = np.empty(n, dtype=np.int64)
    key = np.empty(n)
    out_i = []
    out_j = []
    for i in range(i0, i1):
        px, py = nodes[i, 0], nodes[i, 1]
        m = 0
        for j in range(i + 1, n):
            qx, qy = nodes[j, 0], nodes[j, 1]
            if abs(qx - px) <= tol and abs(qy - py) <= tol:
                continue
            if tangent_only[i] and not _tangent(px, py, qx, qy, before, after, i, tol):
                continue
            if tangent_only[j] and not _tangent(qx, qy, px, py, before, after, j, tol):
                continue
            cand[m] = j
            key[m] = _pseudo_angle(qx - px, qy - py)
            m += 1
        seen = _visible_candidates(
            px, py, tangent_only[i], cand, key, m, nodes, tangent_only, index, work
        )
        for j in seen:
            out_i.append(i)
            out_j.append(j)
    return np.array(out_i, dtype=np.int64), np.array(out_j, dtype=np.int64)


@njit(cache=True)
def _csr(
    nodes: np.ndarray, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both directions of the pairs ``i < j`` (sorted by i, then j) as CSR rows with sorted
    columns and Euclidean weights. Row u receives its smaller neighbours (pairs ending at u,
    in order of i) before its larger ones (pairs starting at u), so it is sorted as filled."""
    n = nodes.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    for k in range(i.shape[0]):
        indptr[i[k] + 1] += 1
        indptr[j[k] + 1] += 1
    for u in range(n):
        indptr[u + 1] += indptr[u]
    cursor = indptr[:-1].copy()
    indices = np.empty(2 * i.shape[0], dtype=np.int64)
    weights = np.empty(2 * i.shape[0])
    for k in range(i.shape[0]):
        a, b = i[k], j[k]
        w = np.hypot(nodes[b, 0] - nodes[a, 0], nodes[b, 1] - nodes[a, 1])
        indices[cursor[a]] = b
        weights[cursor[a]] = w
        cursor[a] += 1
        indices[cursor[b]] = a
        weights[cursor[b]] = np.hypot(nodes[a, 0] - nodes[b, 0], nodes[a, 1] - nodes[b, 1])
        cursor[b] += 1
    return indptr, indices, weights


@njit(cache=True)
def _visible_from(
    sx: float,
    sy: float,
    s_clear: bool,
    nodes: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    tangent_only: np.ndarray,
    index: EdgeIndex,
    work: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """Distance from the free point s to every corner it sees tangentially (inf elsewhere)."""
    n = nodes.shape[0]
    tol = index[1][3]
    dist = np.full(n, np.inf)
    cand = np.empty(n, dtype=np.int64)
    key = np.empty(n)
    m = 0
    for j in range(n):
        qx, qy = nodes[j, 0], nodes[j, 1]
        d = np.sqrt((qx - sx) ** 2 + (qy - sy) ** 2)
        if d <= tol:
            dist[j] = d
            continue
        if tangent_only[j] and not _tangent(qx, qy, sx, sy, before, after, j, tol):
            continue
        cand[m] = j
        key[m] = _pseudo_angle(qx - sx, qy - sy)
        m += 1
    for j in _visible_candidates(sx, sy, s_clear, cand, key, m, nodes, tangent_only, index, work):
        dist[j] = np.sqrt((nodes[j, 0] - sx) ** 2 + (nodes[j, 1] - sy) ** 2)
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
