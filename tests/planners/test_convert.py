"""planners.convert: rasterising polygon maps and turning blocked cells into polygons."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planners.convert import grid_to_polygons, rasterise
from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import InvalidInput, Problem, Status
from planners.runner import reachable, run


def cells(text: list[str]) -> np.ndarray:
    return np.array([[c == "#" for c in row] for row in text])


# -- rasterise ------------------------------------------------------------------------------


def test_rasterise_aligned_rectangle_blocks_exactly_its_cells() -> None:
    env = PolygonEnv.from_spec([[[1, 1], [3, 1], [3, 2], [1, 2]]], bounds=[0, 0, 4, 4])
    grid = rasterise(env, 1.0)
    assert grid.origin == (0.0, 0.0) and grid.resolution == 1.0
    # Cells that only share an edge with the rectangle stay free (positive-area rule).
    np.testing.assert_array_equal(grid.blocked, cells(["....", "....", ".##.", "...."]))


def test_rasterise_blocks_every_cell_the_obstacle_overlaps() -> None:
    env = PolygonEnv.from_spec([[[0.5, 0.5], [1.5, 0.5], [1.0, 1.5]]], bounds=[0, 0, 3, 2])
    np.testing.assert_array_equal(rasterise(env, 1.0).blocked, cells(["##.", "##."]))
    np.testing.assert_array_equal(
        rasterise(env, 0.5).blocked, cells(["......", ".##...", ".##...", "......"])
    )


def test_rasterise_blocks_cells_outside_a_non_convex_boundary() -> None:
    u = [[0, 0], [4, 0], [4, 4], [3, 4], [3, 1], [1, 1], [1, 4], [0, 4]]
    grid = rasterise(PolygonEnv.from_spec([], boundary=u), 1.0)
    np.testing.assert_array_equal(grid.blocked, cells([".##.", ".##.", ".##.", "...."]))


def test_rasterise_blocks_the_partial_last_column() -> None:
    grid = rasterise(PolygonEnv.from_spec([], bounds=[0, 0, 3.5, 2]), 1.0)
    np.testing.assert_array_equal(grid.blocked, cells(["...#", "...#"]))


def test_rasterise_cell_limit() -> None:
    env = PolygonEnv.from_spec([], bounds=[0, 0, 10, 10])
    assert rasterise(env, 1.0, max_cells=100).shape == (10, 10)
    with pytest.raises(InvalidInput) as err:
        rasterise(env, 0.5, max_cells=100)
    assert err.value.code == "LIMIT_EXCEEDED" and err.value.field == "raster_resolution"


@pytest.mark.parametrize("seed", range(3))
def test_rasterise_is_conservative(seed: int) -> None:
    """Free cells lie in free space; blocked cells overlap an obstacle or the outside."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(5):
        cx, cy = rng.uniform(1, 9, size=2)
        angles = np.sort(rng.uniform(0, 2 * np.pi, size=4))
        r = rng.uniform(0.5, 2.5)
        obstacles.append(np.column_stack([cx + r * np.cos(angles), cy + r * np.sin(angles)]))
    env = PolygonEnv.from_spec([o.tolist() for o in obstacles], bounds=[0, 0, 10, 10])
    grid = rasterise(env, 0.5)
    rows, cols = np.indices(grid.shape)
    x0 = cols * 0.5
    y0 = (grid.shape[0] - rows - 1) * 0.5
    squares = shapely.box(x0, y0, x0 + 0.5, y0 + 0.5)
    blocked_area = shapely.area(shapely.intersection(squares, env.obstacle_union))
    assert np.all(blocked_area[~grid.blocked] < 1e-9)
    assert np.all(blocked_area[grid.blocked] > 0)


def _rasterise_reference(env: PolygonEnv, resolution: float) -> np.ndarray:
    """The original rasterise: the overlap area of every cell in each obstacle's bounding box,
    by one shapely intersection per cell. Slow but obviously right: the oracle."""
    xmin, ymin, xmax, ymax = env.extent
    w = max(1, math.ceil((xmax - xmin) / resolution - 1e-9))
    h = max(1, math.ceil((ymax - ymin) / resolution - 1e-9))
    blocked = np.zeros((h, w), dtype=bool)

    def mark(geom: shapely.Geometry) -> None:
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
        area = shapely.area(shapely.intersection(boxes, geom))
        hit = area > 1e-9 * min(resolution * resolution, geom.area)
        blocked[rows[hit], cols[hit]] = True

    for obstacle in env.obstacles:
        mark(obstacle)
    outside = box(xmin, ymin, xmin + w * resolution, ymin + h * resolution).difference(env.boundary)
    if not outside.is_empty:
        mark(outside)
    return blocked


def _random_map(rng: np.random.Generator) -> PolygonEnv:
    """Star-shaped (non-convex) obstacles of 3-30 vertices, some crossing the boundary, some
    with vertices on cell lines, inside a non-convex, off-grid boundary."""
    obstacles = []
    for _ in range(int(rng.integers(1, 7))):
        n = int(rng.integers(3, 31))
        centre = rng.uniform(-1, 11, size=2)
        angles = np.sort(rng.uniform(0, 2 * np.pi, size=n))
        radii = rng.uniform(0.05, 3.0, size=n)
        pts = centre + np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
        if rng.random() < 0.5:
            pts = np.round(pts * 2) / 2  # vertices on the 0.5 m lattice
        poly = shapely.Polygon(pts)
        if poly.is_valid and poly.area > 1e-3:
            obstacles.append(pts.tolist())
    boundary: list[list[float]] = [
        [0, 0],
        [10.3, 0],
        [10.3, 9.7],
        [6, 9.7],
        [6, 5.2],
        [3.1, 5.2],
        [3.1, 9.7],
        [0, 9.7],
    ]
    try:
        return PolygonEnv.from_spec(obstacles, boundary=boundary)
    except InvalidInput:  # e.g. an obstacle outside the boundary
        return PolygonEnv.from_spec([], boundary=boundary)


@pytest.mark.parametrize("seed", range(12))
def test_rasterise_matches_the_reference_implementation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    env = _random_map(rng)
    for resolution in (1.0, 0.5, 0.3, 0.1):
        np.testing.assert_array_equal(
            rasterise(env, resolution).blocked, _rasterise_reference(env, resolution)
        )


def test_rasterise_matches_the_reference_on_a_many_vertex_star() -> None:
    """Thin spikes make almost every cell of the ring a boundary cell."""
    n = 400
    a = np.arange(n) * 2 * np.pi / n
    r = np.where(np.arange(n) % 2 == 0, 9.0, 4.0)
    star = np.column_stack([10 + r * np.cos(a), 10 + r * np.sin(a)])
    env = PolygonEnv.from_spec([star.tolist()], bounds=[0, 0, 20, 20])
    grid = rasterise(env, 0.5)
    assert 0 < grid.blocked.sum() < grid.blocked.size
    np.testing.assert_array_equal(grid.blocked, _rasterise_reference(env, 0.5))


def test_rasterise_tiny_obstacle_inside_one_huge_cell_blocks_it() -> None:
    env = PolygonEnv.from_spec([[[1, 1], [1.01, 1], [1.01, 1.01]]], bounds=[0, 0, 2e3, 1e3])
    np.testing.assert_array_equal(rasterise(env, 1e3).blocked, [[True, False]])


# -- grid_to_polygons -------------------------------------------------------------------------


def test_one_blocked_cell_is_its_square_in_the_world_frame() -> None:
    grid = GridEnv.from_rows(["...", "..#"], resolution=0.5, origin=(1.0, 2.0))
    env = grid_to_polygons(grid)
    assert env.boundary.equals(box(1.0, 2.0, 2.5, 3.0))
    assert len(env.obstacles) == 1 and env.obstacles[0].equals(box(2.0, 2.0, 2.5, 2.5))


def test_blocked_runs_merge_into_one_polygon() -> None:
    grid = GridEnv.from_rows(["###.", "#...", "#..."])
    env = grid_to_polygons(grid)
    assert len(env.obstacles) == 1 and env.obstacles[0].area == pytest.approx(5.0)
    assert env.free.area == pytest.approx(7.0)


@pytest.mark.parametrize("seed", range(4))
def test_round_trip_grid_polygons_grid(seed: int) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((9, 13)) < 0.35
    grid = GridEnv(blocked, 0.25, (-1.0, 3.0))
    env = grid_to_polygons(grid)
    back = rasterise(env, 0.25)
    assert back.origin == pytest.approx(grid.origin) and back.shape == grid.shape
    np.testing.assert_array_equal(back.blocked, blocked)
    # Only the pinch squares (a few 1e-12 m²) separate the union from the blocked area.
    assert env.obstacle_union.area == pytest.approx(blocked.sum() * 0.25**2, abs=1e-9)


def test_round_trip_polygons_grid_polygons_for_aligned_obstacles() -> None:
    env = PolygonEnv.from_spec(
        [[[1, 1], [3, 1], [3, 2], [1, 2]], [[4, 0], [5, 0], [5, 3], [4, 3]]], bounds=[0, 0, 6, 4]
    )
    back = grid_to_polygons(rasterise(env, 1.0))
    assert back.boundary.equals(env.boundary)
    assert back.obstacle_union.symmetric_difference(env.obstacle_union).area < 1e-9


# -- the pinch-point rule ----------------------------------------------------------------------


def test_pinch_point_blocks_the_diagonal_gap() -> None:
    grid = GridEnv.from_rows(["#.", ".#"])
    env = grid_to_polygons(grid)
    assert len(env.obstacles) == 1  # the two cells are joined at their shared corner
    a, b = (1.5, 1.5), (0.5, 0.5)  # centres of the two free cells; the segment passes (1, 1)
    assert not grid.segment_free(a, b)
    assert not env.segment_free(a, b)
    # Without the pinch square the closed free space would let the segment through.
    squares = PolygonEnv.from_spec(
        [[[0, 1], [1, 1], [1, 2], [0, 2]], [[1, 0], [2, 0], [2, 1], [1, 1]]], bounds=[0, 0, 2, 2]
    )
    assert squares.segment_free(a, b)
    # And the two free cells are not connected, on the grid or on its polygons.
    problem = Problem(env, a, b)
    assert not reachable(env, problem)
    labels = grid.components(problem.motion)
    assert labels[0, 1] != labels[1, 0]


def test_pinch_point_between_a_cell_and_the_grid_edge_is_not_added() -> None:
    # Outside the grid is not an obstacle: the corner (1, 1) of a lone cell is no pinch.
    env = grid_to_polygons(GridEnv.from_rows(["#.", ".."]))
    assert len(env.obstacles) == 1 and env.obstacles[0].equals(box(0, 1, 1, 2))


@pytest.mark.parametrize("seed", range(3))
def test_polygon_segments_agree_with_grid_line_of_sight(seed: int) -> None:
    """Between cell centres, the polygons of a grid block exactly the segments the grid's
    line-of-sight rule blocks (blocked interiors and diagonal pinch points)."""
    rng = np.random.default_rng(100 + seed)
    grid = GridEnv(rng.random((10, 10)) < 0.3, 1.0, (0.0, 0.0))
    env = grid_to_polygons(grid)
    free_cells = np.argwhere(~grid.blocked)
    pairs = rng.integers(0, len(free_cells), size=(400, 2))
    a = grid.cell_centers(free_cells[pairs[:, 0]])
    b = grid.cell_centers(free_cells[pairs[:, 1]])
    expected = np.array([grid.segment_free(tuple(p), tuple(q)) for p, q in zip(a, b, strict=True)])
    assert expected.any() and not expected.all()
    np.testing.assert_array_equal(env.segments_free(a, b), expected)


def test_visibility_graph_on_a_grid_respects_the_pinch_rule() -> None:
    grid = GridEnv.from_rows(["#..", ".#.", "..."])
    # Free cells (1, 0) and (0, 1) touch only across the pinch at (1, 2): the path goes round.
    result = run("visibility_graph", Problem(grid, (0.5, 1.5), (1.5, 2.5)), seed=0)
    assert result.status is Status.SOLVED and result.length is not None
    assert result.length == pytest.approx(2 + 2**0.5, abs=1e-9)  # via (1, 1), (2, 1), (2, 2)
    assert result.path is not None and grid.path_free(result.path)


@pytest.mark.parametrize("width", [10, 1200, 3000])
def test_pinch_point_holds_on_large_maps(width: int) -> None:
    """The pinch square stays wider than the collision tolerance, which grows with map size."""
    grid = GridEnv.from_rows(["#." + "." * (width - 2), ".#" + "#." * ((width - 2) // 2)])
    env = grid_to_polygons(grid)
    a, b = (0.5, 0.5), (1.5, 1.5)  # the corner cell and its diagonal neighbour across (1, 1)
    assert not env.segment_free(a, b)
    assert run("visibility_graph", Problem(grid, a, b), seed=0).status is Status.NO_VALID_PATH
    np.testing.assert_array_equal(rasterise(env, 1.0).blocked, grid.blocked)
