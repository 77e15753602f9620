"""Polygon workspaces: validation, robot-radius inflation and collision tests (shapely 2).

Free space is closed: ``boundary − union(obstacle interiors)``. A path may touch obstacle
boundaries and run along edges, never enter an interior (ALGORITHMS.md §0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.validation import explain_validity

from planners.problem import InvalidInput

# Collision tests tolerate this much (relative to the workspace size) for floating error.
TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class PolygonEnv:
    """A workspace polygon (usually the ``bounds`` rectangle) and obstacle polygons."""

    boundary: Polygon
    obstacles: tuple[Polygon, ...]

    @staticmethod
    def from_spec(
        obstacles: Sequence[Sequence[Sequence[float]]],
        *,
        bounds: Sequence[float] | None = None,
        boundary: Sequence[Sequence[float]] | None = None,
    ) -> PolygonEnv:
        """Build and validate; invalid input names the offending polygon by index."""
        if boundary is not None:
            outer = _polygon(boundary, "map.boundary", "The boundary")
        elif bounds is not None:
            try:
                xmin, ymin, xmax, ymax = (float(v) for v in bounds)
            except (TypeError, ValueError):
                raise InvalidInput(
                    f"Bounds {bounds!r} must be four numbers [xmin, ymin, xmax, ymax].",
                    field="map.bounds",
                ) from None
            if not all(map(np.isfinite, (xmin, ymin, xmax, ymax))):
                raise InvalidInput(f"Bounds {list(bounds)} are not finite.", field="map.bounds")
            if not (xmax > xmin and ymax > ymin):
                raise InvalidInput(
                    f"Bounds {list(bounds)} are empty; expected [xmin, ymin, xmax, ymax] with "
                    "xmax > xmin and ymax > ymin.",
                    field="map.bounds",
                )
            outer = box(xmin, ymin, xmax, ymax)
        else:
            raise InvalidInput("A polygon map needs bounds.", field="map.bounds")
        holes = _obstacles(obstacles)
        env = PolygonEnv(outer, holes)
        _check_not_thinner_than_the_tolerance(env)
        return env

    # -- derived geometry ---------------------------------------------------------------
    @cached_property
    def obstacle_union(self) -> shapely.Geometry:
        if len(self.obstacles) <= 1:
            return self.obstacles[0] if self.obstacles else Polygon()
        # Disjoint obstacles (the usual map) are their own union: an STRtree query costs a
        # fraction of the overlay (200 polygons: ~1 ms against ~10 ms).
        parts = np.array(self.obstacles, dtype=object)
        left, right = shapely.STRtree(parts).query(parts, predicate="intersects")
        if np.array_equal(left, right):
            return MultiPolygon(list(self.obstacles))
        return shapely.union_all(parts)

    @cached_property
    def free(self) -> shapely.Geometry:
        union = self.obstacle_union
        if isinstance(union, MultiPolygon) and not self.boundary.interiors:
            # Disjoint obstacles without holes, strictly inside a boundary without holes, are
            # the boundary's holes: no overlay needed (0.3 ms instead of 1.6 for 200 polygons).
            parts = shapely.get_parts(union)
            if (shapely.get_num_interior_rings(parts) == 0).all() and shapely.contains_properly(
                self.boundary, parts
            ).all():
                holes = shapely.get_exterior_ring(parts)
                return shapely.polygons(self.boundary.exterior, holes=holes)
        return self.boundary.difference(union)

    @cached_property
    def scale(self) -> float:
        """The map's size in metres: collision tolerances are relative to it, so a map much
        smaller than a metre (a grid at 1 mm cells) keeps tolerances well below its cells.
        Floored at 1e-6 of the coordinates' magnitude, where doubles still resolve it."""
        xmin, ymin, xmax, ymax = self.boundary.bounds
        magnitude = max(abs(xmin), abs(ymin), abs(xmax), abs(ymax))
        return float(max(xmax - xmin, ymax - ymin, 1e-6 * magnitude, 1e-300))

    @cached_property
    def _free_tolerant(self) -> shapely.Geometry:
        geom = self.free.buffer(TOLERANCE * self.scale, join_style="mitre")
        shapely.prepare(geom)
        return geom

    @cached_property
    def _interiors(self) -> shapely.Geometry:
        """Obstacle interiors shrunk by the tolerance, prepared (intrusion test)."""
        geom = self.obstacle_union.buffer(-TOLERANCE * self.scale, join_style="mitre")
        shapely.prepare(geom)
        return geom

    @cached_property
    def components(self) -> tuple[list[shapely.Geometry], np.ndarray]:
        """The free region's polygons and a connected-component label per polygon: parts that
        touch (e.g. at a vertex shared by two obstacles) are connected."""
        parts = list(getattr(self.free, "geoms", [self.free]))
        root = list(range(len(parts)))

        def find(i: int) -> int:
            while root[i] != i:
                root[i] = root[root[i]]
                i = root[i]
            return i

        if len(parts) > 1:
            tree = shapely.STRtree(parts)
            tol = TOLERANCE * self.scale
            left, right = tree.query(parts, predicate="dwithin", distance=tol)
            for i, j in zip(left.tolist(), right.tolist(), strict=True):
                root[find(i)] = find(j)
        return parts, np.array([find(i) for i in range(len(parts))], dtype=np.int64)

    def component_labels(self, point: tuple[float, float]) -> set[int]:
        """Labels of the components whose closure holds ``point`` (empty if none)."""
        parts, labels = self.components
        dist = shapely.distance(parts, Point(point))
        return {int(v) for v in labels[dist <= TOLERANCE * self.scale]}

    @property
    def extent(self) -> tuple[float, float, float, float]:
        xmin, ymin, xmax, ymax = self.boundary.bounds
        return float(xmin), float(ymin), float(xmax), float(ymax)

    # -- queries ------------------------------------------------------------------------
    def contains(self, point: tuple[float, float]) -> bool:
        """Inside the workspace (closed)."""
        return bool(self.boundary.buffer(TOLERANCE * self.scale).covers(Point(point)))

    def occupied(self, point: tuple[float, float]) -> bool:
        """Strictly inside an obstacle (boundaries are free)."""
        return bool(self._interiors.contains(Point(point)))

    def segment_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        if a == b:
            return bool(self._free_tolerant.covers(Point(a)))
        return bool(self._free_tolerant.covers(LineString([a, b])))

    def segments_free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Vectorised ``segment_free`` over ``(N, 2)`` start and end arrays."""
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        return np.asarray(shapely.covers(self._free_tolerant, lines), dtype=bool)

    def path_free(self, path: np.ndarray) -> bool:
        pts = np.asarray(path, dtype=float)
        if len(pts) == 1:
            return self.segment_free(tuple(pts[0]), tuple(pts[0]))
        return bool(self._free_tolerant.covers(LineString(pts)))

    # -- robot radius -------------------------------------------------------------------
    def inflated(self, robot_radius: float, *, join_style: str = "round") -> PolygonEnv:
        """Obstacles grown and the workspace shrunk by ``robot_radius``."""
        if robot_radius <= 0:
            return self
        boundary = self.boundary.buffer(-robot_radius, join_style=join_style)
        if boundary.is_empty or not isinstance(boundary, Polygon):
            raise InvalidInput(
                f"Robot radius {robot_radius} leaves no single connected workspace.",
                field="robot_radius",
            )
        grown = tuple(p.buffer(robot_radius, join_style=join_style) for p in self.obstacles)
        return PolygonEnv(boundary, grown)


def _check_not_thinner_than_the_tolerance(env: PolygonEnv) -> None:
    """Collision checks tolerate ``TOLERANCE x scale``: an obstacle thinner than twice that
    would be invisible to them (a 4 m square on a 2e9 m map), so it is refused, by index."""
    if not env.obstacles:
        return
    tolerance = TOLERANCE * env.scale
    xmin, ymin, _, _ = env.boundary.bounds  # shifted to the map's corner: no 1e9-scale rounding
    local = shapely.transform(np.array(env.obstacles, dtype=object), lambda c: c - (xmin, ymin))
    thin = _vanish_when_shrunk(local, 2 * tolerance)
    if len(thin):
        i = int(thin[0])
        raise InvalidInput(
            f"Obstacle {i} is thinner than {4 * tolerance:g} m, the collision tolerance of a "
            f"map {env.scale:g} m across (1e-9 of its size); make the map smaller or the "
            "obstacle bigger.",
            field=f"map.obstacles.{i}",
        )


def _vanish_when_shrunk(polygons: np.ndarray, distance: float) -> np.ndarray:
    """Indices of the polygons that a mitred inward buffer by ``distance`` leaves empty.

    Only doubtful ones are buffered (the buffer was half of a 200-polygon map's validation):
    the mitred offset curve stays within the mitre limit (5) × ``distance`` of the boundary,
    so a polygon with a point farther than ``reach`` = 6 × ``distance`` from its boundary keeps
    it, and that is certain when its area exceeds the area of all points within ``reach`` of
    its edges (at most a capsule per edge: 2·reach·length + π·reach² per vertex).
    """
    reach = 6.0 * distance
    covered = 2.0 * reach * shapely.length(polygons) + (
        np.pi * reach**2 * shapely.get_num_coordinates(polygons)
    )
    doubtful = np.flatnonzero(~(shapely.area(polygons) > covered))
    shrunk = shapely.buffer(polygons[doubtful], -distance, quad_segs=1, join_style="mitre")
    return np.asarray(doubtful[np.asarray(shapely.is_empty(shrunk), dtype=bool)])


def _obstacles(obstacles: Sequence[Sequence[Sequence[float]]]) -> tuple[Polygon, ...]:
    """Every obstacle polygon, built in one vectorised shapely call (``Polygon()`` one by one
    is ~60 % of a 200-polygon map's validation); any doubt falls back to ``_polygon``, which
    names the offending obstacle."""
    rings: list[np.ndarray] = []
    for pts in obstacles:
        try:
            arr = np.asarray(pts, dtype=float)
        except (TypeError, ValueError):
            break
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3:
            break
        if np.array_equal(arr[0], arr[-1]):
            arr = arr[:-1]
        rings.append(arr)
    if len(rings) == len(obstacles) and rings:
        sizes = [len(r) for r in rings]
        coords = np.concatenate(rings)
        if min(sizes) >= 3 and np.isfinite(coords).all():
            index = np.repeat(np.arange(len(rings)), sizes)
            polys = shapely.polygons(shapely.linearrings(coords, indices=index))
            if shapely.is_valid(polys).all() and (shapely.area(polys) > 0).all():
                return tuple(polys.tolist())
    return tuple(
        _polygon(pts, f"map.obstacles.{i}", f"Obstacle {i}") for i, pts in enumerate(obstacles)
    )


def _polygon(points: Sequence[Sequence[float]], field: str, name: str) -> Polygon:
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):  # ragged or non-numeric vertex lists
        pts = np.zeros((0,))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InvalidInput(f"{name} must be a list of [x, y] vertices.", field=field)
    if not np.isfinite(pts).all():
        raise InvalidInput(f"{name} has a non-finite coordinate.", field=field)
    if len(pts) >= 2 and np.array_equal(pts[0], pts[-1]):  # exact: allclose merges 1e9-scale
        pts = pts[:-1]
    if len(pts) < 3:
        raise InvalidInput(
            f"{name} has {len(pts)} distinct vertices; needs at least 3.", field=field
        )
    poly = Polygon(pts)
    if not poly.is_valid:
        raise InvalidInput(f"{name} is not a valid polygon: {explain_validity(poly)}.", field=field)
    if poly.area <= 0:
        raise InvalidInput(f"{name} has zero area.", field=field)
    return poly
