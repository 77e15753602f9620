"""Hostile inputs below the HTTP layer: what the workers run must end within its budget and a
map at the edge of the coordinate range must keep its geometry (the HTTP cases are in
``test_api.BAD_REQUESTS``)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.fuzzy import obstacle_distances, repulsion
from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Budget, Problem, Status
from planners.runner import run

# 6 x 6 unit squares: 78 MAKLINK nodes, 3003 node pairs (three chunks of visibility tests).
SQUARES = [
    [[1 + 2 * i, 1 + 2 * j], [2 + 2 * i, 1 + 2 * j], [2 + 2 * i, 2 + 2 * j], [1 + 2 * i, 2 + 2 * j]]
    for i in range(6)
    for j in range(6)
]


@pytest.mark.parametrize("after", [3, 4])
def test_aco_maklink_polls_its_budget_while_testing_visibility(after: int) -> None:
    """A map of 2000 obstacles has millions of node pairs (minutes of shapely): the budget is
    checked between chunks, so a cancel or deadline there ends the plan at once."""
    env = PolygonEnv.from_spec(SQUARES, bounds=(0, 0, 13, 13))
    calls: list[int] = []

    def stop() -> bool:  # cancel from the ``after``-th check on
        calls.append(1)
        return len(calls) > after

    problem = Problem(env, (0.5, 0.5), (12.5, 12.5))
    budget = Budget(600, stop=stop)
    result = run("aco_maklink", problem, {"ants": 1, "iterations": 1}, seed=1, budget=budget)
    assert result.status is Status.CANCELLED
    assert result.message == "budget ran out while testing visibility"


def test_vertices_one_metre_apart_at_1e9_are_distinct() -> None:
    """The closing vertex is dropped only when it equals the first one exactly (a relative
    tolerance merged [1e9 - 1, ...] and [1e9, ...] and rejected a valid triangle)."""
    triangle = [[1e9 - 1, 1e9 - 1], [1e9, 1e9 - 1], [1e9, 1e9]]
    env = PolygonEnv.from_spec([triangle], bounds=(1e9 - 10, 1e9 - 10, 1e9 + 10, 1e9 + 10))
    assert env.obstacles[0].area == pytest.approx(0.5)


@pytest.mark.parametrize("seed", range(5))
def test_fdt_apf_repulsion_is_summed_without_one_grid_per_obstacle(seed: int) -> None:
    """``repulsion`` (memory of two grids; a random 2000x2000 map asked for 8 TiB) is exactly
    the sum over ``obstacle_distances`` it replaces."""
    blocked = np.random.default_rng(seed).random((30, 40)) < 0.15
    env = GridEnv(blocked, 0.7, (0.0, 0.0))
    with np.errstate(divide="ignore"):
        expected = (2.5 / obstacle_distances(env)).sum(axis=0)
    assert np.array_equal(repulsion(env, 2.5), expected)
