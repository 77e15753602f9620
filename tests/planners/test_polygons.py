"""planners.polygons: validation names the bad polygon, closed free space, inflation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely

from planners.polygons import PolygonEnv, _vanish_when_shrunk
from planners.problem import InvalidInput

UNIT = [[0, 0], [1, 0], [1, 1], [0, 1]]
SQUARE = [[2, 2], [4, 2], [4, 4], [2, 4]]


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        pytest.param([[0, 0], [2, 2], [2, 0], [0, 2]], "Self-intersection", id="self-intersecting"),
        pytest.param([[0, 0], [1, 1]], "2 distinct vertices", id="two vertices"),
        pytest.param([[0, 0], [1, 0], [0, 0]], "2 distinct vertices", id="closed two vertices"),
        pytest.param([[0, 0], [1, 1], [2, 2]], "not a valid polygon", id="collinear"),
        pytest.param([[0, 0], [1, math.nan], [2, 0]], "non-finite", id="NaN"),
        pytest.param([[0, 0], [1, math.inf], [2, 0]], "non-finite", id="infinity"),
        pytest.param([1, 2, 3], "list of [x, y] vertices", id="flat list"),
        pytest.param([[0, 0, 0], [1, 0, 0], [1, 1, 0]], "list of [x, y] vertices", id="3-D"),
        pytest.param([[0, 0], [1], [1, 1]], "list of [x, y] vertices", id="ragged"),
        pytest.param([[0, 0], ["a", 0], [1, 1]], "list of [x, y] vertices", id="not a number"),
    ],
)
@pytest.mark.parametrize("index", [0, 2])
def test_invalid_obstacle_is_named_by_index(bad: Any, message: str, index: int) -> None:
    obstacles: list[Any] = [UNIT, [[3, 3], [4, 3], [4, 4]], SQUARE]
    obstacles[index] = bad
    with pytest.raises(InvalidInput) as err:
        PolygonEnv.from_spec(obstacles, bounds=[0, 0, 10, 10])
    assert err.value.field == f"map.obstacles.{index}"
    assert err.value.code == "VALIDATION_ERROR"
    assert f"Obstacle {index}" in str(err.value) and message in str(err.value)


def test_invalid_boundary_and_bounds() -> None:
    with pytest.raises(InvalidInput) as err:
        PolygonEnv.from_spec([], boundary=[[0, 0], [2, 2], [2, 0], [0, 2]])
    assert err.value.field == "map.boundary" and "Self-intersection" in str(err.value)
    for bounds in ([0, 0, 0, 5], [0, 5, 5, 0], [0, 0, 5], [0, 0, math.inf, 5], ["a", 0, 1, 1]):
        with pytest.raises(InvalidInput) as err:
            PolygonEnv.from_spec([], bounds=bounds)
        assert err.value.field == "map.bounds"
    with pytest.raises(InvalidInput) as err:
        PolygonEnv.from_spec([])
    assert err.value.field == "map.bounds"


def test_closing_vertex_may_be_repeated() -> None:
    env = PolygonEnv.from_spec([[*UNIT, UNIT[0]]], bounds=[0, 0, 2, 2])
    assert len(env.obstacles[0].exterior.coords) == 5 and env.obstacles[0].area == 1.0


def test_free_space_is_closed() -> None:
    env = PolygonEnv.from_spec([SQUARE], bounds=[0, 0, 6, 6])
    assert env.free.area == pytest.approx(32.0)
    assert env.contains((0, 0)) and env.contains((6, 3)) and not env.contains((6.1, 3))
    assert not env.occupied((2, 2)) and not env.occupied((3, 2)) and env.occupied((3, 3))
    assert env.segment_free((2, 2), (4, 2))  # along an edge
    assert env.segment_free((1, 1), (2, 2))  # ending on a vertex
    assert not env.segment_free((2, 2), (4, 4))  # the diagonal crosses the interior
    assert not env.segment_free((1, 3), (5, 3))
    assert env.segment_free((1, 1), (1, 1)) and not env.segment_free((3, 3), (3, 3))
    assert env.path_free(np.array([[1, 3], [2, 4], [4, 4], [5, 3]]))
    assert not env.path_free(np.array([[1, 3], [3, 3.5], [5, 3]]))
    got = env.segments_free(np.array([[2, 2], [2, 2], [1, 3]]), np.array([[4, 2], [4, 4], [5, 3]]))
    np.testing.assert_array_equal(got, [True, False, False])


def test_touching_obstacles_do_not_block_their_shared_corner() -> None:
    env = PolygonEnv.from_spec(
        [[[1, 1], [2, 1], [2, 2], [1, 2]], [[2, 2], [3, 2], [3, 3], [2, 3]]], bounds=[0, 0, 4, 4]
    )
    assert env.segment_free((1.5, 2.5), (2.5, 1.5))  # through the shared corner (2, 2)
    assert not env.segment_free((1.5, 1.5), (2.5, 2.5))  # through both interiors


def test_non_convex_boundary() -> None:
    u = [[0, 0], [10, 0], [10, 10], [7, 10], [7, 3], [3, 3], [3, 10], [0, 10]]
    env = PolygonEnv.from_spec([], boundary=u)
    assert env.contains((1, 9)) and not env.contains((5, 9)) and env.contains((5, 3))
    assert not env.segment_free((1, 9), (9, 9))
    assert env.segment_free((3, 3), (7, 3))


def test_inflation_grows_obstacles_and_shrinks_the_workspace() -> None:
    env = PolygonEnv.from_spec([SQUARE], bounds=[0, 0, 10, 10])
    assert env.inflated(0.0) is env
    round_ = env.inflated(0.5)
    mitre = env.inflated(0.5, join_style="mitre")
    # Round joins: a 2x2 square grown by r has area 4 + 4·2·r + π r² (buffer polygonises arcs).
    assert round_.obstacles[0].area == pytest.approx(4 + 4 + math.pi / 4, rel=1e-2)
    assert mitre.obstacles[0].area == pytest.approx(9.0)
    assert round_.boundary.area == pytest.approx(81.0) and mitre.boundary.area == pytest.approx(
        81.0
    )
    assert not round_.contains((0.2, 5)) and round_.contains((0.6, 5))
    assert round_.occupied((1.7, 3)) and not env.occupied((1.7, 3))
    assert mitre.occupied((1.6, 1.6)) and not round_.occupied((1.6, 1.6))  # corner


def test_inflation_that_leaves_no_workspace_is_invalid() -> None:
    env = PolygonEnv.from_spec([], bounds=[0, 0, 4, 4])
    with pytest.raises(InvalidInput) as err:
        env.inflated(2.5)
    assert err.value.field == "robot_radius"


@pytest.mark.parametrize("offset", [5.0, 2.0, 1.0, 8.0])  # apart, overlapping, touching; at
# 8.0 the second obstacle touches the boundary (not strictly inside: the overlay path)
def test_obstacle_union_is_the_overlay_union(offset: float) -> None:
    squares = [[[0, 0], [2, 0], [2, 2], [0, 2]], [[offset, 0], [offset + 2, 0], [offset + 2, 2]]]
    env = PolygonEnv.from_spec(squares, bounds=[-1, -1, 10, 10])
    expected = shapely.union_all(list(env.obstacles))
    assert env.obstacle_union.symmetric_difference(expected).area == 0.0
    assert env.obstacle_union.is_valid
    assert env.free.area == pytest.approx(11 * 11 - expected.area)
    overlay = env.boundary.difference(expected)
    assert env.free.is_valid and env.free.symmetric_difference(overlay).area == 0.0


def test_thin_obstacle_check_buffers_only_doubtful_polygons() -> None:
    """``_vanish_when_shrunk`` skips the buffer for polygons its area bound proves thick: it
    must refuse exactly what buffering every polygon refuses (random rectangles, slivers,
    triangles and stars from far thinner to far thicker than the distance)."""
    rng = np.random.default_rng(5)
    distance = 1e-3
    polys = []
    for _ in range(400):
        cx, cy = rng.uniform(-50, 50, size=2)
        size = distance * 10 ** rng.uniform(-1, 4)
        kind = rng.integers(3)
        if kind == 0:  # rectangle, possibly a sliver
            w, h = size, size * 10 ** rng.uniform(0, 3)
            polys.append(shapely.box(cx, cy, cx + w, cy + h))
        elif kind == 1:  # triangle
            pts = rng.uniform(-size, size, size=(3, 2)) + (cx, cy)
            polys.append(shapely.Polygon(pts))
        else:  # star
            angles = 2 * np.pi * np.arange(10) / 10
            radii = size * np.where(np.arange(10) % 2 == 0, 1.0, rng.uniform(0.05, 0.9))
            polys.append(
                shapely.Polygon(
                    np.column_stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)])
                )
            )
    arr = np.array([p for p in polys if p.is_valid and p.area > 0], dtype=object)
    full = np.flatnonzero(
        shapely.is_empty(shapely.buffer(arr, -distance, quad_segs=1, join_style="mitre"))
    )
    got = _vanish_when_shrunk(arr, distance)
    np.testing.assert_array_equal(got, full)
    assert 0 < len(full) < len(arr)  # both outcomes occur, so the comparison can fail
    reach = 6 * distance
    skipped = shapely.area(arr) > 2 * reach * shapely.length(arr) + (
        np.pi * reach**2 * shapely.get_num_coordinates(arr)
    )
    assert skipped.any() and not skipped.all()
