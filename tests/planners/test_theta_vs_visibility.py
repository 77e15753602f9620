"""Theta* is never shorter than the exact optimum (the visibility graph) of the same map.

Theta*'s paths obey the grid line-of-sight rule, and ``grid_to_polygons`` blocks exactly what
that rule blocks, so the visibility-graph length of a grid map is a lower bound; on a polygon
map Theta* plans on the (conservative) rasterisation, so the same holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Problem, Status
from planners.runner import run


def lengths(problem: Problem) -> tuple[float, float]:
    theta = run("theta_star", problem, seed=0)
    optimum = run("visibility_graph", problem, seed=0)
    assert theta.status is Status.SOLVED and optimum.status is Status.SOLVED
    assert theta.length is not None and optimum.length is not None
    assert problem.env.path_free(theta.path)
    return theta.length, optimum.length


def random_grid_problem(seed: int) -> Problem:
    rng = np.random.default_rng(seed)
    grid = GridEnv(rng.random((24, 30)) < 0.28, 0.5, (2.0, -1.0))
    labels = grid.components(Problem(grid, (0, 0), (0, 0)).motion)
    sizes = np.bincount(labels[labels > 0])
    biggest = int(np.argmax(sizes[1:])) + 1 if len(sizes) > 1 else 0
    free = np.argwhere(labels == biggest)
    a, b = free[rng.choice(len(free), size=2, replace=False)]
    start, goal = grid.cell_centers(np.array([a, b]))
    return Problem(grid, tuple(start), tuple(goal))


@pytest.mark.parametrize("seed", range(8))
def test_theta_star_not_shorter_than_visibility_graph_on_random_grids(seed: int) -> None:
    theta, optimum = lengths(random_grid_problem(seed))
    assert theta >= optimum - 1e-9


@pytest.mark.parametrize(
    ("rows", "start_cell", "goal_cell"),
    [
        (["#..", ".#.", "..."], (1, 0), (0, 1)),  # the straight line crosses a pinch point
        (["......", ".####.", ".#....", ".#.##.", "......"], (2, 2), (0, 0)),
        (["..#...", "..#.#.", "..#.#.", "....#."], (0, 0), (0, 5)),
    ],
)
def test_theta_star_not_shorter_than_visibility_graph_on_hand_made_grids(
    rows: list[str], start_cell: tuple[int, int], goal_cell: tuple[int, int]
) -> None:
    grid = GridEnv.from_rows(rows)
    start, goal = grid.cell_centers(np.array([start_cell, goal_cell]))
    theta, optimum = lengths(Problem(grid, tuple(start), tuple(goal)))
    assert theta >= optimum - 1e-9


def test_theta_star_not_shorter_than_visibility_graph_on_a_polygon_map() -> None:
    env = PolygonEnv.from_spec(
        [
            [[3, 3], [7, 3], [7, 4], [3, 4]],
            [[5, 6], [9, 6], [8, 9], [6, 8]],
            [[1, 7], [3, 7], [2, 9.5]],
        ],
        bounds=[0, 0, 10, 10],
    )
    for start, goal in (
        ((0.5, 0.5), (9.5, 9.5)),
        ((5.0, 1.0), (7.0, 9.5)),
        ((0.2, 9.8), (9.8, 2.0)),
    ):
        theta, optimum = lengths(Problem(env, start, goal, raster_resolution=0.25))
        assert theta >= optimum - 1e-9
