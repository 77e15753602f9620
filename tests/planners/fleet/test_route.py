"""Goal tolerance and via points through ``plan_route`` on tiny exact maps, plus the snapped
point against a brute-force nearest cell on random maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import metrics
from planners.fleet import goals
from planners.fleet.route import Route, plan_route
from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Motion, Problem, Status
from planners.runner import run

# A wall in column 3 with a gap in the top row (6 x 6, 1 m cells).
WALL = GridEnv.from_rows(["......", "...#..", "...#..", "...#..", "...#..", "...#.."])
# A closed pocket (cell (1, 4)) right of a full wall.
POCKET = GridEnv.from_rows(["...###", "...###", "...#.#", "...###"])
SQUARE = PolygonEnv.from_spec([[[3, 3], [7, 3], [7, 7], [3, 7]]], bounds=[0, 0, 10, 10])


def test_without_tolerance_an_occupied_goal_is_goal_occupied() -> None:
    result = plan_route("astar", Problem(WALL, (0.5, 0.5), (3.5, 0.5)), seed=0)
    assert result.status is Status.GOAL_OCCUPIED and result.path is None


def test_an_occupied_goal_is_snapped_to_the_nearest_reachable_free_point() -> None:
    problem = Problem(WALL, (0.5, 0.5), (3.5, 0.5))
    result = plan_route("astar", problem, seed=0, route=Route(goal_tolerance=0.5))
    assert result.status is Status.SOLVED and result.goal_reached is False
    # the wall's left face, 1e-9 cells inside the free cell (2 and 4 tie; row-major first)
    assert result.path[-1] == pytest.approx([3.0, 0.5], abs=1e-8)
    assert result.path[-1][0] < 3.0
    assert result.goal_distance == pytest.approx(0.5, abs=1e-8)
    assert result.length == pytest.approx(2.5, abs=1e-8)
    assert result.legs is not None and len(result.legs) == 1
    assert any("replaced" in w for w in result.warnings)


def test_beyond_the_tolerance_the_old_code_stands_with_the_nearest_distance() -> None:
    problem = Problem(WALL, (0.5, 0.5), (3.5, 0.5))
    result = plan_route("astar", problem, seed=0, route=Route(goal_tolerance=0.49))
    assert result.status is Status.GOAL_OCCUPIED
    assert "0.49" in result.message and "0.5 m away" in result.message


def test_an_unreachable_free_goal_is_snapped_to_the_start_component() -> None:
    problem = Problem(POCKET, (0.5, 0.5), (4.5, 1.5))  # inside the pocket
    assert run("astar", problem, seed=0).status is Status.NO_VALID_PATH
    result = plan_route("astar", problem, seed=0, route=Route(goal_tolerance=1.5))
    assert result.status is Status.SOLVED and result.goal_reached is False
    assert result.path[-1] == pytest.approx([3.0, 1.5], abs=1e-8)  # left of the wall
    assert result.goal_distance == pytest.approx(1.5, abs=1e-8)
    far = plan_route("astar", problem, seed=0, route=Route(goal_tolerance=1.4))
    assert far.status is Status.NO_VALID_PATH and "1.5 m away" in far.message


def test_a_free_reachable_goal_is_kept() -> None:
    problem = Problem(WALL, (0.5, 0.5), (5.5, 0.5))
    result = plan_route("astar", problem, seed=0, route=Route(goal_tolerance=3.0))
    assert result.goal_reached is True and result.goal_distance == 0.0
    assert result.path[-1].tolist() == [5.5, 0.5]


@pytest.mark.parametrize("name", ["visibility_graph", "theta_star", "astar"])
def test_polygon_goal_inside_an_obstacle_snaps_to_its_face(name: str) -> None:
    problem = Problem(SQUARE, (1.0, 1.0), (5.0, 3.8), raster_resolution=0.1)
    result = plan_route(name, problem, seed=0, route=Route(goal_tolerance=1.0))
    assert result.status is Status.SOLVED and result.goal_reached is False
    assert result.path[-1][1] <= 3.0 + 1e-9  # on or just below the bottom face
    assert result.goal_distance == pytest.approx(0.8, abs=1e-5)
    short = plan_route(name, problem, seed=0, route=Route(goal_tolerance=0.7))
    assert short.status is Status.GOAL_OCCUPIED


def test_snapped_point_is_the_brute_force_nearest_reachable_cell_on_random_maps() -> None:
    rng = np.random.default_rng(7)
    for _ in range(30):
        blocked = rng.random((30, 40)) < 0.35
        blocked[0, 0] = False
        env = GridEnv(blocked, 0.5, (2.0, -1.0))
        labels = env.components(Motion())
        goal = (2.0 + rng.random() * 20.0, -1.0 + rng.random() * 15.0)
        found = goals.snap_goal(env, env.cell_centers(np.array([[0, 0]]))[0], goal, 4.0,
                                motion=Motion())  # fmt: skip
        # brute force: distance from the goal to every cell square of the start's component
        best = math.inf
        for r, c in np.argwhere(labels == labels[0, 0]):
            x0, y0 = env.origin[0] + c * 0.5, env.origin[1] + (30 - r - 1) * 0.5
            dx = max(x0 - goal[0], 0.0, goal[0] - x0 - 0.5)
            dy = max(y0 - goal[1], 0.0, goal[1] - y0 - 0.5)
            best = min(best, math.hypot(dx, dy))
        if best > 4.0:
            assert found is None
            continue
        assert found is not None
        point, dist = found
        assert dist == pytest.approx(best, abs=1e-8)
        cell = env.cell_of(point)
        assert cell is not None and labels[cell] == labels[0, 0]


def test_waypoints_are_passed_in_order_and_legs_add_up() -> None:
    problem = Problem(WALL, (0.5, 0.5), (5.5, 0.5))
    via = ((2.5, 5.5), (5.5, 5.5))
    result = plan_route("astar", problem, seed=0, route=Route(waypoints=via))
    assert result.status is Status.SOLVED
    path = result.path.tolist()
    assert path.index([2.5, 5.5]) < path.index([5.5, 5.5])
    assert [leg["start"] for leg in result.legs] == [[0.5, 0.5], [2.5, 5.5], [5.5, 5.5]]
    expected = [
        run("astar", Problem(WALL, a, b), seed=0).length
        for a, b in [((0.5, 0.5), via[0]), (via[0], via[1]), (via[1], (5.5, 0.5))]
    ]
    assert [leg["length"] for leg in result.legs] == pytest.approx(expected)
    assert result.length == pytest.approx(sum(expected))
    assert result.turns == metrics.turns(result.path)
    assert len(result.poses) == len(result.path)
    assert WALL.path_free(result.path)


def test_every_leg_uses_the_same_planner_and_is_reproducible() -> None:
    problem = Problem(WALL, (0.5, 0.5), (5.5, 0.5))
    route = Route(waypoints=((2.5, 5.5),))
    params = {"ants": 10, "iterations": 10}
    a = plan_route("aco_hybrid", problem, params, seed=3, route=route)
    b = plan_route("aco_hybrid", problem, params, seed=3, route=route)
    assert a.status is Status.SOLVED and a.path.tolist() == b.path.tolist()
    assert a.seed == 3 and len(a.legs) == 2


def test_a_bad_waypoint_is_named_by_its_index_before_planning() -> None:
    problem = Problem(WALL, (0.5, 0.5), (5.5, 0.5))
    result = plan_route("astar", problem, seed=0, route=Route(waypoints=((0.5, 5.5), (3.5, 2.5))))
    assert result.status is Status.GOAL_OCCUPIED
    assert result.message.startswith("Waypoint 1 [3.5, 2.5]") and result.extras["waypoint"] == 1
    outside = plan_route("astar", problem, seed=0, route=Route(waypoints=((9.0, 1.0),)))
    assert outside.status is Status.GOAL_OUTSIDE_MAP and outside.extras["waypoint"] == 0


def test_an_unreachable_waypoint_fails_its_leg() -> None:
    problem = Problem(POCKET, (0.5, 0.5), (0.5, 3.5))
    result = plan_route("astar", problem, seed=0, route=Route(waypoints=((4.5, 1.5),)))
    assert result.status is Status.NO_VALID_PATH
    assert result.message.startswith("Leg 0 (start -> waypoint 0)")
    assert result.extras == {"leg": 0, "waypoint": 0}


def test_compare_optimal_sums_the_leg_optima() -> None:
    problem = Problem(WALL, (0.5, 0.5), (5.5, 0.5))
    result = plan_route(
        "theta_star", problem, seed=0, compare_optimal=True, route=Route(waypoints=((2.5, 5.5),))
    )
    first = run("visibility_graph", Problem(WALL, (0.5, 0.5), (2.5, 5.5))).length
    second = run("visibility_graph", Problem(WALL, (2.5, 5.5), (5.5, 0.5))).length
    assert result.optimal == pytest.approx(first + second)


def test_outputs_default_to_the_map_resolution() -> None:
    from planners.fleet.route import default_pose_spacing

    grid = GridEnv.from_rows(["....", "...."], resolution=0.25)
    problem = Problem(grid, (0.1, 0.1), (0.9, 0.4))
    assert default_pose_spacing(problem) == 0.25
    result = plan_route("astar", problem, seed=0, route=Route(outputs=("nav_path",)))
    points = [(p["pose"]["position"]["x"], p["pose"]["position"]["y"])
              for p in result.nav_path["poses"]]  # fmt: skip
    assert max(math.dist(a, b) for a, b in zip(points, points[1:], strict=False)) <= 0.25
    assert result.vda5050 is None
    assert default_pose_spacing(Problem(SQUARE, (1, 1), (9, 9))) == 10 / 200
    assert default_pose_spacing(Problem(SQUARE, (1, 1), (9, 9), raster_resolution=0.3)) == 0.3


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(0.0, 10.0), st.floats(0.1, 4.0))
def test_polygon_snap_is_free_reachable_and_nearest(gx: float, gy: float, tol: float) -> None:
    import shapely

    env = PolygonEnv.from_spec(
        [[[3, 3], [7, 3], [7, 7], [3, 7]], [[0, 8], [10, 8], [10, 8.5], [0, 8.5]]],
        bounds=[0, 0, 10, 10],
    )  # the strip at y 8..8.5 cuts off the top: points above it are not reachable
    found = goals.snap_goal(env, (1.0, 1.0), (gx, gy), tol, motion=Motion())
    region = env.components[0][0] if env.components[0][0].distance(
        shapely.Point(1, 1)) == 0 else env.components[0][1]  # fmt: skip
    nearest = region.distance(shapely.Point(gx, gy))
    if nearest > tol:
        assert found is None
        return
    assert found is not None
    point, dist = found
    assert not env.occupied(point)
    assert region.distance(shapely.Point(point)) <= 1e-9
    assert dist == pytest.approx(nearest, abs=1e-5)  # the nudge off the edge is 1e-6 here
