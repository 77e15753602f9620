"""Conversions between map kinds, so every planner runs on every map (ALGORITHMS.md §0).

- ``rasterise``: a polygon workspace to a grid; a cell is blocked when an obstacle's interior
  (or the outside of the workspace) overlaps the cell with positive area, so every grid-valid
  path is also polygon-valid.
  The overlap areas come from Green's theorem over the edges cut at the grid lines (numba),
  not from one polygon overlay per cell.
- ``grid_to_polygons``: blocked cells to polygons (the union of cell squares); where two blocked
  cells touch only at a corner a tiny square joins them, keeping the grid rule that a path may
  not pass between them.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numba import njit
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
        """Block cells overlapped with positive area by ``geom``. Strategy: the overlap area of
        every cell in the geometry's bounding box at once (``_overlap_areas``); only cells
        barely above the threshold are confirmed with a (prepared) intersects predicate."""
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
        # relative to the smaller of cell and obstacle: an obstacle far smaller than a cell
        # (a 10 m square in a 1e7 m cell) still blocks the cells it is in
        threshold = _AREA_EPS * min(cell_area, geom.area)
        area = _overlap_areas(
            geom, float(x0[0, 0]), float(y0[-1, 0]), resolution, h=rows.shape[0], w=rows.shape[1]
        )
        hit = area > threshold
        # A cell the geometry does not even touch has overlap 0; rounding can leave a trace
        # (far below the threshold, but checked): near-threshold cells must intersect it.
        doubt = hit & (area < 1e3 * threshold)
        if doubt.any():
            shapely.prepare(geom)
            x, y = x0[doubt], y0[doubt]
            hit[doubt] = shapely.intersects(geom, shapely.box(x, y, x + resolution, y + resolution))
        blocked[rows[hit], cols[hit]] = True

    for obstacle in env.obstacles:
        mark(obstacle)
    outside = box(xmin, ymin, xmin + w * resolution, ymin + h * resolution).difference(env.boundary)
    if not outside.is_empty:
        mark(outside)
    return GridEnv(blocked, float(resolution), (xmin, ymin))


def _overlap_areas(
    geom: shapely.Geometry, x_left: float, y_bottom: float, resolution: float, *, h: int, w: int
) -> np.ndarray:
    """Area of polygonal ``geom`` in each cell of the ``h`` x ``w`` block whose bottom-left
    corner is ``(x_left, y_bottom)`` (rows run downwards). Strategy: Green's theorem over the
    oriented rings in block-local coordinates (``_ring_coverage``), linear in the number of
    edge/grid-line crossings instead of one polygon overlay per cell."""
    parts = shapely.get_parts(shapely.orient_polygons(geom))  # shells CCW, holes CW
    parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    rings = [shapely.get_coordinates(r) for r in shapely.get_rings(parts)]
    if not rings:
        return np.zeros((h, w))
    offsets = np.cumsum([0] + [len(r) for r in rings])
    coords = np.concatenate(rings) - np.array([x_left, y_bottom])
    return _ring_coverage(coords, offsets, float(resolution), h, w)


@njit(cache=True)
def _ring_coverage(
    coords: np.ndarray, offsets: np.ndarray, resolution: float, h: int, w: int
) -> np.ndarray:
    """Signed area enclosed by the closed rings ``coords[offsets[k]:offsets[k + 1]]`` in each
    cell of an ``h`` x ``w`` grid with its bottom-left corner at the origin (row 0 = top).
    Each edge is cut at the grid lines; a piece in cell (r, c) adds the integral of
    ``x - x_c`` over its ``dy`` to the cell and ``resolution * dy`` to every cell left of it
    (a suffix sum per row), so a cell gets the integral of the winding number over it."""
    area = np.zeros((h, w))
    cover = np.zeros((h, w))
    cuts = np.empty(h + w + 8)
    for k in range(len(offsets) - 1):
        for p in range(offsets[k], offsets[k + 1] - 1):
            ax, ay = coords[p, 0], coords[p, 1]
            bx, by = coords[p + 1, 0], coords[p + 1, 1]
            if ay == by:
                continue  # a horizontal edge encloses nothing
            cuts[0], cuts[1] = 0.0, 1.0
            n = 2
            # only the grid lines of the block (and its sides) cut: at most h + w + 2 cuts
            for line in range(
                max(math.floor(min(ay, by) / resolution) + 1, 0),
                min(math.floor(max(ay, by) / resolution), h) + 1,
            ):
                t = (line * resolution - ay) / (by - ay)
                if 0.0 < t < 1.0:
                    cuts[n] = t
                    n += 1
            if ax != bx:
                for line in range(
                    max(math.floor(min(ax, bx) / resolution) + 1, 0),
                    min(math.floor(max(ax, bx) / resolution), w) + 1,
                ):
                    t = (line * resolution - ax) / (bx - ax)
                    if 0.0 < t < 1.0:
                        cuts[n] = t
                        n += 1
            ts = np.sort(cuts[:n])
            for q in range(n - 1):
                t0, t1 = ts[q], ts[q + 1]
                if t1 <= t0:
                    continue
                px, py = ax + t0 * (bx - ax), ay + t0 * (by - ay)
                qx, qy = (bx, by) if t1 == 1.0 else (ax + t1 * (bx - ax), ay + t1 * (by - ay))
                dy = qy - py
                mx, my = 0.5 * (px + qx), 0.5 * (py + qy)
                if my < 0.0 or my > h * resolution:
                    continue  # above or below the block: no cell's business
                c = min(max(math.floor(mx / resolution), 0), w - 1)
                r = h - 1 - min(max(math.floor(my / resolution), 0), h - 1)
                area[r, c] += min(max(mx - c * resolution, 0.0), resolution) * dy
                cover[r, c] += resolution * dy
    for r in range(h):
        acc = 0.0
        for c in range(w - 1, -1, -1):
            area[r, c] += acc
            acc += cover[r, c]
    return area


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
        y1 = oy + (h - run_rows) * r  # not y0 + r: rows must share their edges bit for bit
        pieces.extend(shapely.box(x0, y0, x1, y1))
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
