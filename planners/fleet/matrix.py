"""Exact many-to-many path lengths (OSRM's ``/table``, GraphHopper's ``/matrix``).

- Grids: one single-source search per source (``planners.fleet.distance_field``), stopped once
  every target cell is settled; sources in one cell share a search, and when there are fewer
  distinct target cells than source cells the searches run from the targets instead (the
  8-connected lattice, with or without corner cutting, is symmetric). A length is the 8- (or
  4-) connected lattice optimum between the cells plus the exact ends, ``|s − centre(s)| +
  d(cells) + |centre(t) − t|`` – the length of A*'s lattice path (its ``cells``) for that pair;
  two points in one free cell are joined straight, as the runner does.
- Polygon maps: the visibility graph (``planners.visibility``) built once, every source and
  target joined to the corners it sees, and one Dijkstra per source over that graph
  (``scipy.sparse.csgraph``) – the lengths ``visibility_graph`` plans, pair by pair.
Points are checked first (outside the map, in an obstacle after inflation by the robot
radius); the first bad one is the result's status with its index.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners import visibility
from planners.fleet.distance_field import DistanceField
from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Budget, Motion, Prepared, Problem, Status
from planners.problem import prepared as cached
from planners.runner import native_env

JOIN_STYLE = "round"  # robot-radius inflation of polygon maps, as visibility_graph's


@dataclass
class MatrixResult:
    """``lengths`` (S, T) in metres, inf where no path; ``where`` names a bad point."""

    status: Status
    lengths: np.ndarray | None = None
    where: str = ""
    message: str = ""
    searches: int = 0
    settled: int = 0
    planning_time_ms: float = 0.0


def cost_matrix(
    env: GridEnv | PolygonEnv,
    sources: np.ndarray,
    targets: np.ndarray,
    *,
    robot_radius: float = 0.0,
    motion: Motion | None = None,
    budget: Budget | None = None,
    prepared: Prepared | None = None,
) -> MatrixResult:
    """Lengths of the shortest paths from every source to every target (see the docstring).

    With ``prepared`` (a registered map's cache) the inflated map and the visibility graph are
    taken from it and kept in it, under the keys the planners use."""
    t0 = time.perf_counter()
    motion = motion or Motion()
    budget = budget or Budget()
    src = np.asarray(sources, dtype=float).reshape(-1, 2)
    dst = np.asarray(targets, dtype=float).reshape(-1, 2)
    kind = "grid" if isinstance(env, GridEnv) else "polygons"
    problem = Problem(env, (0.0, 0.0), (0.0, 0.0), robot_radius, motion, prepared=prepared)
    key = ("native", kind, robot_radius, JOIN_STYLE)  # as planners.runner keys it
    inflated = cached(problem, key, lambda: native_env(problem, kind, join_style=JOIN_STYLE))
    if isinstance(inflated, GridEnv):
        result = _grid_matrix(inflated, src, dst, motion, budget)
    else:
        scoped = None if prepared is None else prepared.scoped(*key)
        result = _polygon_matrix(inflated, src, dst, budget, scoped)
    result.planning_time_ms = (time.perf_counter() - t0) * 1000.0
    return result


# -- grids ---------------------------------------------------------------------------------
def _grid_cells(env: GridEnv, points: np.ndarray, which: str) -> np.ndarray | MatrixResult:
    """(N, 2) cells (row, col) of the points, or the failure of the first bad one."""
    h, w = env.shape
    xmin, ymin, xmax, ymax = env.extent
    inside = (
        (points[:, 0] >= xmin) & (points[:, 0] <= xmax)
        & (points[:, 1] >= ymin) & (points[:, 1] <= ymax)
    )  # fmt: skip
    uv = env.to_grid_coords(points)
    col = np.clip(np.floor(uv[:, 0]), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor(uv[:, 1]), 0, h - 1).astype(np.int64)
    blocked = env.blocked[row, col] & inside
    return _first_bad(points, inside, blocked, which) or np.column_stack([row, col])


def _first_bad(
    points: np.ndarray, inside: np.ndarray, blocked: np.ndarray, which: str
) -> MatrixResult | None:
    bad = np.flatnonzero(~inside | blocked)
    if bad.size == 0:
        return None
    i = int(bad[0])
    x, y = points[i]
    role = "START" if which == "sources" else "GOAL"
    noun = "Source" if which == "sources" else "Target"
    if not inside[i]:
        return MatrixResult(
            Status[f"{role}_OUTSIDE_MAP"], where=f"{which}.{i}",
            message=f"{noun} {i} [{x:g}, {y:g}] is outside the map.",
        )  # fmt: skip
    return MatrixResult(
        Status[f"{role}_OCCUPIED"], where=f"{which}.{i}",
        message=f"{noun} {i} [{x:g}, {y:g}] is inside an obstacle.",
    )  # fmt: skip


def _grid_matrix(
    env: GridEnv, src: np.ndarray, dst: np.ndarray, motion: Motion, budget: Budget
) -> MatrixResult:
    src_cells = _grid_cells(env, src, "sources")
    if isinstance(src_cells, MatrixResult):
        return src_cells
    dst_cells = _grid_cells(env, dst, "targets")
    if isinstance(dst_cells, MatrixResult):
        return dst_cells
    field_ = DistanceField(env, motion)
    src_flat, dst_flat = field_.flat(src_cells), field_.flat(dst_cells)
    src_unique, src_of = np.unique(src_flat, return_inverse=True)
    dst_unique, dst_of = np.unique(dst_flat, return_inverse=True)
    reverse = len(dst_unique) < len(src_unique)
    origins, ends = (dst_unique, src_unique) if reverse else (src_unique, dst_unique)
    table = np.empty((len(origins), len(ends)))
    for k, origin in enumerate(origins.tolist()):
        stop = budget.exhausted()
        row = stop or field_.distances(origin, ends, budget=budget)
        if isinstance(row, Status):
            return MatrixResult(row, message="budget ran out during the searches", searches=k)
        table[k] = row
    cells = (table.T if reverse else table)[src_of][:, dst_of] * env.resolution
    # Exact ends: from each point to its cell centre, and straight within one cell.
    src_stub = np.hypot(*(src - env.cell_centers(src_cells)).T)
    dst_stub = np.hypot(*(dst - env.cell_centers(dst_cells)).T)
    lengths = src_stub[:, None] + cells + dst_stub[None, :]
    same = src_flat[:, None] == dst_flat[None, :]
    straight = np.hypot(src[:, None, 0] - dst[None, :, 0], src[:, None, 1] - dst[None, :, 1])
    lengths = np.where(same, straight, lengths)
    return MatrixResult(
        Status.SOLVED, lengths=lengths, searches=len(origins), settled=field_.settled
    )


# -- polygon maps --------------------------------------------------------------------------
def _polygon_matrix(
    env: PolygonEnv, src: np.ndarray, dst: np.ndarray, budget: Budget, prep: Prepared | None
) -> MatrixResult:
    def build() -> visibility.VisibilityGraph | Status:
        return visibility.build(env, budget=budget)

    graph = build() if prep is None else prep.get(("visibility_graph",), build)
    if isinstance(graph, Status):
        return MatrixResult(graph, message="budget ran out while building the visibility graph")
    index, work = graph.index, visibility._scratch(graph.index)
    status = {}
    for which, points in (("sources", src), ("targets", dst)):
        flags = np.array(
            [visibility._point_status(float(x), float(y), index, work[1]) for x, y in points],
            dtype=bool,
        ).reshape(-1, 2)
        inside = np.array([env.contains((float(x), float(y))) for x, y in points], dtype=bool)
        bad = _first_bad(points, inside, inside & ~flags[:, 1], which)
        if bad is not None:
            return bad
        status[which] = flags[:, 0]
    n, ns, nt = graph.nodes.shape[0], len(src), len(dst)
    corners = (graph.nodes, graph.before, graph.after, graph.tangent_only)
    rows, cols, weights = [graph_rows(graph)], [graph.indices], [graph.weights]
    for which, points, offset in (("sources", src, n), ("targets", dst, n + ns)):
        for i, (x, y) in enumerate(points.tolist()):
            if budget.exhausted() is not None:
                return MatrixResult(Status.TIMEOUT, message="budget ran out joining the points")
            seen = visibility._visible_from(x, y, status[which][i], *corners, index, work)
            visible = np.flatnonzero(np.isfinite(seen))
            node = np.full(visible.size, offset + i)
            # sources lead to corners, corners lead to targets
            rows.append(node if which == "sources" else visible)
            cols.append(visible if which == "sources" else node)
            weights.append(seen[visible])
    for i, (sx, sy) in enumerate(src.tolist()):
        for j, (tx, ty) in enumerate(dst.tolist()):
            clear = (bool(status["sources"][i]), bool(status["targets"][j]))
            if visibility._segment_free(sx, sy, tx, ty, *clear, index, work):
                rows.append(np.array([n + i]))
                cols.append(np.array([n + ns + j]))
                weights.append(np.array([np.hypot(tx - sx, ty - sy)]))
    size = n + ns + nt
    w = np.concatenate(weights)
    adjacency = csr_matrix(
        (np.maximum(w, 1e-300), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size)
    )  # explicit zeros would read as no edge: a zero-length hop costs 1e-300 instead
    lengths = dijkstra(adjacency, directed=True, indices=np.arange(n, n + ns))[:, n + ns :]
    return MatrixResult(Status.SOLVED, lengths=np.asarray(lengths), searches=ns)


def graph_rows(graph: visibility.VisibilityGraph) -> np.ndarray:
    """Row index of every CSR entry of the corner graph."""
    return np.repeat(np.arange(graph.nodes.shape[0]), np.diff(graph.indptr))


def warm_up() -> None:
    """Compile the matrix kernels on tiny maps (called by ``planners.runner.warm_up``)."""
    grid = GridEnv.from_rows(["....", ".##.", "...."])
    points = np.array([[0.5, 0.5], [3.5, 2.5]])
    cost_matrix(grid, points, points, budget=Budget(30.0))
    polygons = PolygonEnv.from_spec([[[1, 1], [2, 1], [2, 2], [1, 2]]], bounds=[0, 0, 3, 3])
    cost_matrix(polygons, points[:1], np.array([[2.5, 2.5]]), budget=Budget(30.0))
