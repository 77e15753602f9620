"""The MAKLINK graph of a polygon workspace (seed 003, ``003_d2c73177e350b068.txt``, §2).

Seed 003 abstracts every (inflated) obstacle into a convex polygon, draws "connection lines"
(free links) through free space whose ends are obstacle vertices or points of the workspace
boundary, and takes the link midpoints as the nodes an AGV drives through (its Fig. 2 and 3).

Repairs and choices (ALGORITHMS.md §3):
- the seed does not say how links are chosen: a constrained Delaunay triangulation of free space
  (GEOS, ``shapely.constrained_delaunay_triangles``) followed by Hertel–Mehlhorn removal of
  redundant links, longest first, gives maximal convex regions;
- convex hulls that overlap or touch are merged and re-hulled until none do (rule 3 applied to
  the merged obstacle);
- network edges join the midpoints of links bounding the same convex region, and S and T to the
  links of their own region, so every edge lies in a convex free region (collision-free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from planners.polygons import TOLERANCE, PolygonEnv
from planners.problem import InvalidInput

_CONVEX_EPS = 1e-10  # relative cross-product tolerance for a straight angle


# -- workspace preparation (seed 003 rule 3) ------------------------------------------------
def convex_workspace(env: PolygonEnv) -> PolygonEnv:
    """Obstacles replaced by their convex hulls, overlapping or touching hulls merged and
    re-hulled until none touch; hulls wholly outside the workspace are dropped."""
    hulls: list[Polygon] = []
    for i, obstacle in enumerate(env.obstacles):
        field = f"map.obstacles.{i}"
        if not isinstance(obstacle, Polygon) or obstacle.is_empty:
            raise InvalidInput(f"Obstacle {i} is not a polygon.", field=field)
        coords = shapely.get_coordinates(obstacle)
        if not np.isfinite(coords).all():
            raise InvalidInput(f"Obstacle {i} has a non-finite coordinate.", field=field)
        if not obstacle.is_valid:
            raise InvalidInput(f"Obstacle {i} is not a valid polygon.", field=field)
        hull = obstacle.convex_hull
        if not isinstance(hull, Polygon) or hull.area <= 0:
            raise InvalidInput(
                f"Obstacle {i} is degenerate (its convex hull has no area).", field=field
            )
        if hull.intersects(env.boundary):
            hulls.append(hull)
    return PolygonEnv(env.boundary, tuple(_merge_touching(hulls)))


def _merge_touching(hulls: list[Polygon]) -> list[Polygon]:
    """Strategy: find touching pairs with an STRtree, group them (union-find), hull each group;
    repeat, because a merged hull may reach a hull its parts did not touch."""
    while len(hulls) > 1:
        left, right = shapely.STRtree(hulls).query(hulls, predicate="intersects")
        pairs = left < right
        if not pairs.any():
            break
        root = list(range(len(hulls)))
        for a, b in zip(left[pairs].tolist(), right[pairs].tolist(), strict=True):
            root[_find(root, a)] = _find(root, b)
        groups: dict[int, list[Polygon]] = {}
        for i, hull in enumerate(hulls):
            groups.setdefault(_find(root, i), []).append(hull)
        hulls = [g[0] if len(g) == 1 else shapely.union_all(g).convex_hull for g in groups.values()]
    return hulls


def _find(root: list[int], i: int) -> int:
    """Union-find root with path halving."""
    while root[i] != i:
        root[i] = root[root[i]]
        i = root[i]
    return i


# -- the MAKLINK graph ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Maklink:
    """Free links splitting the free space of ``workspace`` into maximal convex regions."""

    workspace: PolygonEnv  # convex, non-touching obstacles
    links: np.ndarray  # (L, 2, 2) end points of the free links
    regions: tuple[np.ndarray, ...]  # counter-clockwise vertices (K, 2) of each convex region
    region_links: tuple[np.ndarray, ...]  # indices of the links bounding each region

    @property
    def midpoints(self) -> np.ndarray:
        """The network nodes of seed 003 rule 3, one per link, ``(L, 2)``."""
        return np.asarray(self.links.mean(axis=1))

    @cached_property
    def region_polygons(self) -> np.ndarray:
        return np.array([Polygon(r) for r in self.regions], dtype=object)

    def regions_of(self, point: tuple[float, float]) -> np.ndarray:
        """Indices of the regions covering ``point`` (two or more when it lies on a link)."""
        tol = TOLERANCE * self.workspace.scale
        return np.flatnonzero(shapely.dwithin(self.region_polygons, Point(point), tol))

    def network(self, start: tuple[float, float], goal: tuple[float, float]) -> Network:
        """Seed 003's Fig. 3: midpoints joined within each region, S and T joined to the
        links of their regions. Node ``L`` is S, ``L + 1`` is T."""
        n_links = len(self.links)
        members = [list(links.tolist()) for links in self.region_links]
        start_regions, goal_regions = self.regions_of(start), self.regions_of(goal)
        for r in start_regions.tolist():
            members[r].append(n_links)
        for r in goal_regions.tolist():
            members[r].append(n_links + 1)
        pairs: set[tuple[int, int]] = set()
        for nodes in members:
            for a in range(len(nodes)):
                for b in range(a + 1, len(nodes)):
                    i, j = nodes[a], nodes[b]
                    pairs.add((min(i, j), max(i, j)))
        edges = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        points = np.vstack([self.midpoints.reshape(-1, 2), [start], [goal]])
        return Network(points, edges, len(start_regions) > 0, len(goal_regions) > 0)

    def drawing(self, network: Network) -> dict[str, Any]:
        """Plain lists for ``PlanResult.graph`` (enough to draw the seed's Fig. 2 and 3)."""
        return {
            "obstacles": [
                np.asarray(p.exterior.coords)[:-1].tolist() for p in self.workspace.obstacles
            ],
            "links": self.links.tolist(),
            "nodes": network.nodes.tolist(),
            "edges": network.edges.tolist(),
            "start_node": len(self.links),
            "goal_node": len(self.links) + 1,
        }


@dataclass(frozen=True, eq=False)
class Network:
    nodes: np.ndarray  # (L + 2, 2): link midpoints, then S, then T
    edges: np.ndarray  # (E, 2) node indices, i < j
    start_located: bool  # S lies in some convex region (not inside a hull)
    goal_located: bool


def build_maklink(env: PolygonEnv) -> Maklink:
    """Prepare the workspace (convex hulls, merged) and split its free space into convex
    regions by free links (triangulate, then drop redundant links longest first)."""
    workspace = convex_workspace(env)
    free = _with_boundary_feet(workspace)
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(free))
    triangles = triangles[shapely.area(triangles) > 0]
    if len(triangles) == 0:
        empty = np.zeros((0, 2, 2))
        return Maklink(workspace, empty, (), ())
    corners = shapely.get_coordinates(shapely.get_exterior_ring(triangles)).reshape(-1, 4, 2)[:, :3]
    points, ids = np.unique(corners.reshape(-1, 2), axis=0, return_inverse=True)
    tri = ids.reshape(-1, 3)
    a, b, c = (points[tri[:, k]] for k in range(3))
    clockwise = _cross(b - a, c - a) < 0
    tri[clockwise] = tri[clockwise][:, ::-1]
    cycles, diagonals = _hertel_mehlhorn(points, tri)
    kept = sorted(diagonals)
    links = points[np.array([[u, v] for u, v in kept], dtype=np.int64).reshape(-1, 2)]
    region_index = {root: k for k, root in enumerate(sorted(cycles))}
    region_links: list[list[int]] = [[] for _ in region_index]
    for k, (u, v) in enumerate(kept):
        for root in diagonals[(u, v)]:
            region_links[region_index[root]].append(k)
    regions = tuple(points[np.array(cycles[root])] for root in sorted(cycles))
    return Maklink(
        workspace,
        links.reshape(-1, 2, 2),
        regions,
        tuple(np.array(r, dtype=np.int64) for r in region_links),
    )


def _with_boundary_feet(workspace: PolygonEnv) -> shapely.Geometry:
    """Free space with the feet of the perpendiculars from every obstacle vertex to every
    workspace edge inserted into its rings (where the perpendicular is free), so that free links
    may end anywhere on the boundary, as in seed 003's Fig. 2, not only at its corners."""
    free = workspace.free
    if not workspace.obstacles or free.is_empty:
        return free
    ring = np.asarray(workspace.boundary.exterior.coords)
    a, b = ring[:-1], ring[1:]  # workspace edges a -> b
    vertices = np.unique(
        np.vstack([np.asarray(p.exterior.coords)[:-1] for p in workspace.obstacles]), axis=0
    )
    span = b - a
    # Strategy: all vertex x edge pairs at once; keep feet strictly inside an edge, away from
    # the vertex, whose perpendicular stays in free space.
    t = np.einsum("vek,ek->ve", vertices[:, None, :] - a[None], span) / np.einsum(
        "ek,ek->e", span, span
    )
    feet = a[None] + t[..., None] * span[None]
    tol = TOLERANCE * workspace.scale
    inside = (t > 0) & (t < 1)
    v_idx, e_idx = np.nonzero(inside)
    foot = feet[v_idx, e_idx]
    far = np.hypot(*(foot - vertices[v_idx]).T) > tol
    v_idx, e_idx, foot = v_idx[far], e_idx[far], foot[far]
    if len(foot) == 0:
        return free
    ok = workspace.segments_free(vertices[v_idx], foot)
    foot = np.unique(foot[ok], axis=0)
    return _rebuild(free, foot, tol)


def _rebuild(free: shapely.Geometry, points: np.ndarray, tol: float) -> shapely.Geometry:
    parts = [_insert_points(part, points, tol) for part in getattr(free, "geoms", [free])]
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)


def _insert_points(polygon: Polygon, points: np.ndarray, tol: float) -> Polygon:
    """``polygon`` with each of ``points`` that lies on an exterior edge inserted as a vertex
    (the points lie on the workspace boundary, so never on a hole)."""

    def ring(coords: np.ndarray) -> np.ndarray:
        a, b = coords[:-1], coords[1:]
        span = b - a
        length2 = np.einsum("ek,ek->e", span, span)
        rel = points[:, None, :] - a[None]
        t = np.einsum("pek,ek->pe", rel, span) / length2
        offset = np.abs(_cross(span[None], rel)) / np.sqrt(length2)
        on = (t > 0) & (t < 1) & (offset <= tol)
        out = []
        for e in range(len(a)):
            out.append(a[e])
            hits = np.flatnonzero(on[:, e])
            if len(hits):
                order = hits[np.argsort(t[hits, e])]
                out.extend(points[order])
        out.append(coords[-1])
        return np.array(out)

    return Polygon(ring(np.asarray(polygon.exterior.coords)), list(polygon.interiors))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def _hertel_mehlhorn(
    points: np.ndarray, tri: np.ndarray
) -> tuple[dict[int, list[int]], dict[tuple[int, int], tuple[int, int]]]:
    """Merge triangles across diagonals, longest first, whenever the union stays convex.

    Returns the convex regions (root triangle → CCW vertex ids) and the kept diagonals
    (vertex-id pair → the roots of the two regions it separates).
    """
    sides: dict[tuple[int, int], list[int]] = {}
    for t, (p, q, r) in enumerate(tri.tolist()):
        for u, v in ((p, q), (q, r), (r, p)):
            sides.setdefault((min(u, v), max(u, v)), []).append(t)
    diagonals = [(e, ts) for e, ts in sides.items() if len(ts) == 2]
    span = np.array([points[u] - points[v] for (u, v), _ in diagonals]).reshape(-1, 2)
    order = np.argsort(-np.hypot(span[:, 0], span[:, 1]), kind="stable")
    root = list(range(len(tri)))
    cycles: dict[int, list[int]] = {t: list(v) for t, v in enumerate(tri.tolist())}
    kept: list[tuple[int, int]] = []
    coords = points.tolist()  # plain floats: the seam test runs once per diagonal
    for k in order.tolist():
        (u, v), (t1, t2) = diagonals[k]
        ra, rb = _find(root, t1), _find(root, t2)
        if ra == rb:
            continue
        merged = _merge(cycles[ra], cycles[rb], u, v)
        if merged is not None and _convex_at_seam(coords, merged, u, v):
            root[rb] = ra
            cycles[ra] = merged
            del cycles[rb]
        else:
            kept.append((u, v))
    separating: dict[tuple[int, int], tuple[int, int]] = {}
    for u, v in kept:
        t1, t2 = sides[(u, v)]
        separating[(u, v)] = (_find(root, t1), _find(root, t2))
    return cycles, separating


def _merge(a: list[int], b: list[int], u: int, v: int) -> list[int] | None:
    """Union of two CCW cycles sharing the edge ``u–v``; None if the union is not simple."""
    i = a.index(u)
    x, y = (u, v) if a[(i + 1) % len(a)] == v else (v, u)  # a runs x → y, b runs y → x
    ia, ib = a.index(y), b.index(x)
    a_rot = a[ia:] + a[:ia]  # y ... x
    b_rot = b[ib:] + b[:ib]  # x ... y
    merged = a_rot + b_rot[1:-1]
    return merged if len(set(merged)) == len(merged) else None


def _convex_at_seam(points: list[list[float]], cycle: list[int], u: int, v: int) -> bool:
    """The merged cycle turns left (or goes straight) at both ends of the removed diagonal."""
    n = len(cycle)
    for w in (u, v):
        i = cycle.index(w)
        (px, py), (qx, qy), (rx, ry) = points[cycle[i - 1]], points[w], points[cycle[(i + 1) % n]]
        e1x, e1y, e2x, e2y = qx - px, qy - py, rx - qx, ry - qy
        cross = e1x * e2y - e1y * e2x
        if cross < -_CONVEX_EPS * math.hypot(e1x, e1y) * math.hypot(e2x, e2y):
            return False
    return True


def boundary_links(maklink: Maklink) -> tuple[np.ndarray, np.ndarray]:
    """For links with exactly one end on the workspace boundary: their lengths, and the
    distance from their other end to the boundary (the shortest possible boundary link)."""
    ring = maklink.workspace.boundary.exterior
    tol = 1e-9 * maklink.workspace.scale
    ends = maklink.links.reshape(-1, 2)
    on = (shapely.distance(ring, shapely.points(ends)) <= tol).reshape(-1, 2)
    one = on.sum(axis=1) == 1
    inner = np.where(on[one, :1], maklink.links[one, 1], maklink.links[one, 0])
    lengths = np.hypot(*(maklink.links[one, 0] - maklink.links[one, 1]).T)
    return lengths, shapely.distance(ring, shapely.points(inner))
