"""Conversions between map kinds, so every planner runs on every map (ALGORITHMS.md §0).

- ``rasterise``: a polygon workspace to a grid; a cell is blocked when an obstacle's interior
  (or the outside of the workspace) overlaps the cell with positive area, so every grid-valid
  path is also polygon-valid.
- ``grid_to_polygons``: blocked cells to polygons (the union of cell squares); where two blocked
  cells touch only at a corner a tiny square joins them, keeping the grid rule that a path may
  not pass between them.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

from planners.grid import GridEnv
from planners.polygons import TOLERANCE, PolygonEnv
from planners.problem import InvalidInput

_AREA_EPS = 1e-9


def rasterise(env: PolygonEnv, resolution: float, *, max_cells: int | None = None) -> GridEnv:
    xmin, ymin, xmax, ymax = env.extent
    wf, hf = (xmax - xmin) / resolution, (ymax - ymin) / resolution
    if not (math.isfinite(wf) and math.isfinite(hf)):  # e.g. resolution 5e-324
        raise InvalidInput(
            f"Rasterising at resolution {resolution} gives an unbounded number of cells; the "
            f"limit is {max_cells}.",
            code="LIMIT_EXCEEDED",
            field="raster_resolution",
        )
    w = max(1, math.ceil(wf - 1e-9))
    h = max(1, math.ceil(hf - 1e-9))
    if max_cells is not None and w * h > max_cells:
        cells = f"{h}x{w} = {h * w}" if h * w < 10**15 else f"about {hf:.3g}x{wf:.3g}"
        raise InvalidInput(
            f"Rasterising at resolution {resolution} gives {cells} cells; the limit is "
            f"{max_cells}.",
            code="LIMIT_EXCEEDED",
            field="raster_resolution",
        )
    blocked = np.zeros((h, w), dtype=bool)
    cell_area = resolution * resolution

    def mark(geom: shapely.Geometry) -> None:
        """Block cells overlapped with positive area by ``geom``. Strategy: of the cells in the
        geometry's bounding box, those properly inside the (prepared) geometry are blocked and
        those it does not touch are free, both by vectorised predicates; only the cells on its
        boundary need the overlap area (``_boundary_areas``)."""
        gx0, gy0, gx1, gy1 = geom.bounds
        c0 = max(0, int(math.floor((gx0 - xmin) / resolution)))
        c1 = min(w - 1, int(math.floor((gx1 - xmin) / resolution)))
        r_top = max(0, h - 1 - int(math.floor((gy1 - ymin) / resolution)))
        r_bot = min(h - 1, h - 1 - int(math.floor((gy0 - ymin) / resolution)))
        if c1 < c0 or r_bot < r_top:
            return
        rows, cols = np.mgrid[r_top : r_bot + 1, c0 : c1 + 1]
        x0 = xmin + cols * resolution
        y0 = ymin + (h - rows - 1) * resolution
        boxes = shapely.box(x0, y0, x0 + resolution, y0 + resolution)
        shapely.prepare(geom)
        hit = shapely.contains_properly(geom, boxes)
        edge = shapely.intersects(geom, boxes) & ~hit
        # relative to the smaller of cell and obstacle: an obstacle far smaller than a cell
        # (a 10 m square in a 1e7 m cell) still blocks the cells it is in
        threshold = _AREA_EPS * min(cell_area, geom.area)
        i, j, area = _boundary_areas(geom, edge, x0[0], y0[:, 0], resolution)
        hit[i[area > threshold], j[area > threshold]] = True
        blocked[rows[hit], cols[hit]] = True

    for obstacle in env.obstacles:
        mark(obstacle)
    outside = box(xmin, ymin, xmin + w * resolution, ymin + h * resolution).difference(env.boundary)
    if not outside.is_empty:
        mark(outside)
    return GridEnv(blocked, float(resolution), (xmin, ymin))


def _boundary_areas(
    geom: shapely.Geometry, edge: np.ndarray, x0: np.ndarray, y0: np.ndarray, resolution: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area of ``geom`` in each ``edge`` cell (row i has bottom ``y0[i]``, column j has left
    ``x0[j]``), as ``(i, j, area)``. Strategy: per row with edge cells, ``geom`` is first cut
    to the row's strip, then the edge cells of the row are intersected with that strip, all
    at once; a cell meets far fewer vertices than the whole geometry has. Only robust
    overlay is used (``clip_by_rect`` is faster but returns wrong pieces when a polygon edge
    lies on the rectangle)."""
    xa, xb = x0[0], x0[-1] + resolution
    found_i, found_j, found_area = [], [], []
    for i in np.flatnonzero(edge.any(axis=1)):
        strip = shapely.intersection(geom, box(xa, y0[i], xb, y0[i] + resolution))
        js = np.flatnonzero(edge[i])
        cells = shapely.box(x0[js], y0[i], x0[js] + resolution, y0[i] + resolution)
        found_i.append(np.full(len(js), i))
        found_j.append(js)
        found_area.append(shapely.area(shapely.intersection(cells, strip)))
    if not found_i:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp), np.empty(0)
    return np.concatenate(found_i), np.concatenate(found_j), np.concatenate(found_area)


def grid_to_polygons(grid: GridEnv) -> PolygonEnv:
    h, w = grid.shape
    r = grid.resolution
    ox, oy = grid.origin
    blocked = grid.blocked
    pieces: list[shapely.Geometry] = []
    # Strategy: one box per horizontal run of blocked cells, then one union.
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = blocked
    edges = np.diff(padded, axis=1)
    run_rows, run_starts = np.nonzero(edges == 1)
    _, run_ends = np.nonzero(edges == -1)
    if len(run_rows):
        x0 = ox + run_starts * r
        x1 = ox + run_ends * r
        y0 = oy + (h - run_rows - 1) * r
        pieces.extend(shapely.box(x0, y0, x1, y0 + r))
    # Pinch points: lattice points where exactly two diagonal blocked cells meet.
    quad = np.zeros((h + 1, w + 1, 4), dtype=bool)  # outside the grid is not an obstacle here
    quad[1:, 1:, 0] = blocked  # cell NW of lattice (i, j) is (i-1, j-1)
    quad[1:, :-1, 1] = blocked  # NE
    quad[:-1, 1:, 2] = blocked  # SW
    quad[:-1, :-1, 3] = blocked  # SE
    nw, ne, sw, se = (quad[..., k] for k in range(4))
    pinch = (nw & se & ~ne & ~sw) | (ne & sw & ~nw & ~se)
    # Half-size of the pinch square: well above the collision tolerance (TOLERANCE x map
    # size), or large maps would let segments slip through; small enough that its area in a
    # free cell stays below rasterise's positive-area threshold (round trips stay exact).
    eps = r * min(2e-5, max(1e-6, 20 * TOLERANCE * max(h, w, 1)))
    for i, j in np.argwhere(pinch):
        px, py = ox + j * r, oy + (h - i) * r
        pieces.append(box(px - eps, py - eps, px + eps, py + eps))
    union = shapely.union_all(pieces) if pieces else Polygon()
    polys: list[Polygon]
    if isinstance(union, Polygon):
        polys = [] if union.is_empty else [union]
    elif isinstance(union, MultiPolygon):
        polys = list(union.geoms)
    else:
        polys = [g for g in getattr(union, "geoms", []) if isinstance(g, Polygon)]
    return PolygonEnv(box(ox, oy, ox + w * r, oy + h * r), tuple(polys))
