"""visibility_graph on grid maps (``planners.visibility_grid``): the lazy corner search.

The yardstick is the polygon route that grid maps took before: ``grid_to_polygons`` and the
polygon visibility graph (``planners.visibility.build``), itself checked against an independent
oracle in ``test_visibility.py``. Every path is checked collision-free on the grid by the runner
(and again here) and must start and end at the request's points.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners import metrics
from planners.convert import grid_to_polygons
from planners.grid import GridEnv
from planners.params import NoParams
from planners.polygons import PolygonEnv
from planners.problem import Budget, PlanResult, Problem, Status
from planners.runner import run
from planners.visibility import VisibilityGraph, build, plan
from planners.visibility_grid import corners
from tests.planners.generated import MOVINGAI, movingai_problem


def plan_grid(env: GridEnv, start: tuple[float, float], goal: tuple[float, float]) -> PlanResult:
    result = run("visibility_graph", Problem(env, start, goal), seed=0)
    if result.path is not None:
        assert tuple(result.path[0]) == start and tuple(result.path[-1]) == goal
        assert env.path_free(result.path)
    return result


def polygon_graph(env: GridEnv) -> tuple[PolygonEnv, VisibilityGraph]:
    polygons = grid_to_polygons(env)
    graph = build(polygons)
    assert isinstance(graph, VisibilityGraph)
    return polygons, graph


def polygon_length(graph: VisibilityGraph, start: tuple[float, float], goal: tuple[float, float]):
    path = graph.shortest_path(start, goal)
    return None if path is None else metrics.length(path)


def random_points(env: GridEnv, rng: np.random.Generator, count: int) -> list[tuple[float, float]]:
    """Points in free cells and lattice points (on corners and edges: the hard cases)."""
    h, w = env.shape
    free = np.argwhere(~env.blocked)
    out: list[tuple[float, float]] = []
    for _ in range(count):
        if rng.random() < 0.3:
            out.append((float(rng.integers(0, w + 1)), float(rng.integers(0, h + 1))))
        else:
            r, c = free[rng.integers(len(free))]
            out.append((float(c + rng.random()), float(h - r - rng.random())))
    return out


@pytest.mark.parametrize("seed", range(10))
def test_random_grids_match_the_polygon_route(seed: int) -> None:
    rng = np.random.default_rng(500 + seed)
    h, w = (int(v) for v in rng.integers(5, 19, size=2))
    env = GridEnv(rng.random((h, w)) < rng.uniform(0.1, 0.4))
    if env.blocked.all():
        env.blocked[0, 0] = False
    polygons, graph = polygon_graph(env)
    points = random_points(env, rng, 24)
    compared = 0
    for start, goal in zip(points[::2], points[1::2], strict=True):
        result = plan_grid(env, start, goal)
        if result.status.value.endswith(("OCCUPIED", "OUTSIDE_MAP")):
            continue  # a lattice point inside blocked cells
        if polygons.occupied(start) or polygons.occupied(goal):
            continue  # on a pinch point: inside the polygons' joining square (see below)
        expected = polygon_length(graph, start, goal)
        if expected is None:
            assert result.status is Status.NO_VALID_PATH
        else:
            assert result.status is Status.SOLVED
            assert result.length == pytest.approx(expected, abs=1e-9)
        compared += 1
    assert compared >= 4


@pytest.mark.parametrize(
    "name", ["den312d", "lak303d", "maze-128-128-2", "random-64-64-10", "warehouse-10-20-10-2-1"]
)
def test_moving_ai_maps_match_the_polygon_route(name: str) -> None:
    """Ten scenario queries of each map (Moving AI data in tests/data/movingai)."""
    scen = MOVINGAI / f"{name}-random-1.scen"
    if not scen.exists():
        scen = MOVINGAI / f"{name}.map.scen"
    lines = len(scen.read_text().splitlines()) - 1
    graph = None
    for line in range(1, lines + 1, max(1, lines // 10)):
        problem, published = movingai_problem(scen.name, line)
        assert isinstance(problem.env, GridEnv)
        if graph is None:
            graph = polygon_graph(problem.env)[1]
        result = plan_grid(problem.env, problem.start, problem.goal)
        assert result.status is Status.SOLVED and result.length is not None
        expected = polygon_length(graph, problem.start, problem.goal)
        assert result.length == pytest.approx(expected, abs=1e-9)
        assert result.length <= published + 1e-6  # any-angle is never longer than octile


def test_the_path_never_passes_between_two_diagonal_cells() -> None:
    """The straight line from (1.5, 1.5) to (2.5, 2.5) passes the pinch point (2, 2)."""
    env = GridEnv.from_rows(["....", ".#..", "..#.", "...."])
    result = plan_grid(env, (1.5, 1.5), (2.5, 2.5))
    assert result.status is Status.SOLVED and result.length is not None
    assert result.length > math.sqrt(2) + 0.1
    assert not np.any(np.all(np.isclose(result.path, [2.0, 2.0]), axis=1))
    expected = polygon_length(polygon_graph(env)[1], (1.5, 1.5), (2.5, 2.5))
    assert result.length == pytest.approx(expected, abs=1e-9)


def test_a_path_may_end_on_a_pinch_point() -> None:
    """The grid rule leaves the pinch point (2, 2) itself free (its cell, the one to the lower
    right, is free), though the polygons' joining square covers it."""
    env = GridEnv.from_rows(["....", "..#.", ".#..", "...."])
    assert grid_to_polygons(env).occupied((2.0, 2.0))
    result = plan_grid(env, (0.5, 3.5), (2.0, 2.0))
    assert result.status is Status.SOLVED
    assert result.length == pytest.approx(math.hypot(1.5, 1.5))
    result = plan_grid(env, (2.0, 2.0), (3.5, 3.5))  # round the blocked cell above it
    assert result.status is Status.SOLVED and result.length is not None
    assert result.length > math.hypot(1.5, 1.5) + 0.1


def test_corner_nodes() -> None:
    """Convex obstacle corners only; outside the map counts as blocked, pinch points are none."""
    env = GridEnv.from_rows(["....", ".#..", "..#.", "...."])
    graph = corners(env.blocked)
    # lattice (u, v): the corners of the two cells, less the shared pinch point (2, 2)
    found = set(zip(graph.node_u.tolist(), graph.node_v.tolist(), strict=True))
    assert found == {(1, 1), (2, 1), (1, 2), (3, 2), (2, 3), (3, 3)}
    assert graph.node_of[2, 2] == -1


def test_exhausted_budget_stops_the_search() -> None:
    env = GridEnv.from_rows(["......", ".####.", "......"])
    problem = Problem(env, (0.5, 1.5), (5.5, 1.5))
    assert plan(problem, NoParams(), rng=None, budget=Budget(0.0)).status is Status.TIMEOUT
    assert plan(problem, NoParams(), rng=None, budget=Budget(stop=lambda: True)).status is (
        Status.CANCELLED
    )
    assert plan(problem, NoParams(), rng=None, budget=Budget()).status is Status.SOLVED


def test_resolution_and_origin_are_the_world_frame() -> None:
    rows = ["....", ".##.", "....", "...."]
    unit = plan_grid(GridEnv.from_rows(rows), (0.5, 0.5), (3.5, 3.5))
    scaled_env = GridEnv.from_rows(rows, resolution=0.25, origin=(100.0, -7.0))
    scaled = plan_grid(scaled_env, (100.125, -6.875), (100.875, -6.125))
    assert unit.length is not None and scaled.length is not None
    assert scaled.length == pytest.approx(0.25 * unit.length, abs=1e-12)


def test_a_512_moving_ai_map_is_planned() -> None:
    """random512-10-0 (its last scenario): the polygon route timed out here; the any-angle
    optimum lies between the straight line and Theta*'s any-angle path."""
    problem, published = movingai_problem("random512-10-0.map.scen", 1000)
    result = run("visibility_graph", problem, seed=0, budget=Budget(30.0))
    assert result.status is Status.SOLVED and result.length is not None
    theta = run("theta_star", problem, seed=0)
    assert theta.length is not None
    straight = math.dist(problem.start, problem.goal)
    assert straight - 1e-9 <= result.length <= theta.length + 1e-9
    assert result.length <= published
