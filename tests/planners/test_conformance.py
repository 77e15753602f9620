"""One conformance suite run against every registered planner (OMPL's PlannerTest).

For every planner in ``REGISTRY`` and both map kinds: the path is collision-free on the map as
given, starts at the start and ends at the goal, is no shorter than the straight line; the same
seed gives the same result; an exhausted budget stops the planner quickly with TIMEOUT; a start
or goal inside an obstacle or outside the map is reported with the right status; a disconnected
map is proved NO_VALID_PATH without planning.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.params import build_params
from planners.polygons import PolygonEnv
from planners.problem import Budget, Problem, Status
from planners.registry import REGISTRY
from planners.runner import native_env, run

NAMES = sorted(REGISTRY)

# A 12x12 grid with two walls: every complete planner must route around them.
GRID_ROWS = [
    "............",
    "............",
    "..#######...",
    "..#.........",
    "..#.........",
    "..#...####..",
    "......#.....",
    "......#.....",
    "......#.....",
    "............",
    "............",
    "............",
]
GRID = GridEnv.from_rows(GRID_ROWS, resolution=0.5, origin=(1.0, -2.0))
POLYGONS = PolygonEnv.from_spec(
    [
        [[3, 3], [7, 3], [7, 4], [3, 4]],
        [[5, 6], [9, 6], [8, 9], [6, 8]],
        [[1, 7], [3, 7], [2, 9.5]],
    ],
    bounds=[0, 0, 10, 10],
)


def grid_problem(**kw: object) -> Problem:
    start = tuple(GRID.cell_centers(np.array([[11, 0]]))[0])
    goal = tuple(GRID.cell_centers(np.array([[0, 11]]))[0])
    return replace(Problem(GRID, start, goal), **kw)  # type: ignore[arg-type]


def polygon_problem(**kw: object) -> Problem:
    base = Problem(POLYGONS, (0.5, 0.5), (9.5, 9.5), raster_resolution=0.25)
    return replace(base, **kw)  # type: ignore[arg-type]


PROBLEMS = {"grid": grid_problem, "polygons": polygon_problem}


def small_params(name: str) -> dict[str, object]:
    """The warm-up parameters: enough for the budget and endpoint checks."""
    return dict(REGISTRY[name].warm_params)


def check_path(problem: Problem, result_path: np.ndarray) -> None:
    path = np.asarray(result_path)
    assert path.ndim == 2 and path.shape[1] == 2 and len(path) >= 2
    assert np.allclose(path[0], problem.start), "path must start at the start"
    assert problem.env.path_free(path), "path must be collision-free on the map as given"


@pytest.mark.parametrize("kind", ["grid", "polygons"])
@pytest.mark.parametrize("name", NAMES)
def test_path_is_valid(name: str, kind: str) -> None:
    problem = PROBLEMS[kind]()
    result = run(name, problem, seed=3, budget=Budget(60.0))  # default parameters
    spec = REGISTRY[name]
    allowed = {Status.SOLVED, Status.LOCAL_MINIMUM} if spec.reactive else {Status.SOLVED}
    assert result.status in allowed, result.message
    assert result.path is not None
    check_path(problem, result.path)
    if result.status is Status.SOLVED:
        assert np.allclose(result.path[-1], problem.goal), "path must end at the goal"
        straight = math.dist(problem.start, problem.goal)
        assert result.length is not None and result.length >= straight - 1e-9
    assert result.seed == 3
    assert set(result.params) == set(build_params(spec.params).__dataclass_fields__)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_result(name: str) -> None:
    problem = grid_problem()
    a = run(name, problem, seed=11)
    b = run(name, problem, seed=11)
    assert a.status == b.status
    assert a.path is not None and b.path is not None
    assert np.array_equal(a.path, b.path)
    if a.convergence is not None and b.convergence is not None:
        assert np.array_equal(a.convergence.best_length, b.convergence.best_length, equal_nan=True)


@pytest.mark.parametrize("kind", ["grid", "polygons"])
@pytest.mark.parametrize("name", NAMES)
def test_zero_budget_times_out_quickly(name: str, kind: str) -> None:
    problem = PROBLEMS[kind]()
    t0 = time.perf_counter()
    result = run(name, problem, small_params(name), seed=0, budget=Budget(0.0))
    assert result.status is Status.TIMEOUT
    assert result.path is None
    # The planner itself (not only the runner) honours an exhausted budget.
    spec = REGISTRY[name]
    native = replace(problem, env=native_env(problem, spec.kind, join_style=spec.join_style))
    params = build_params(spec.params, small_params(name))
    direct = spec.plan(native, params, rng=np.random.default_rng(0), budget=Budget(0.0))
    assert direct.status is Status.TIMEOUT
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("name", NAMES)
def test_cancel_is_honoured(name: str) -> None:
    """A stop flag raised after the first poll ends the run: CANCELLED, or SOLVED if the planner
    already had its path (a planner may finish between two polls)."""
    polls = {"n": 0}

    def stop() -> bool:
        polls["n"] += 1
        return polls["n"] > 1

    problem = grid_problem()
    result = run(name, problem, small_params(name), seed=0, budget=Budget(60.0, stop=stop))
    assert result.status in {Status.CANCELLED, Status.SOLVED, Status.LOCAL_MINIMUM}
    if result.path is not None:
        check_path(problem, result.path)


@pytest.mark.parametrize("kind", ["grid", "polygons"])
@pytest.mark.parametrize("name", NAMES)
def test_invalid_endpoints(name: str, kind: str) -> None:
    make = PROBLEMS[kind]
    if kind == "grid":
        blocked = tuple(GRID.cell_centers(np.array([[2, 4]]))[0])
        outside = (0.0, 0.0)
    else:
        blocked = (5.0, 3.5)
        outside = (-1.0, 5.0)
    cases = [
        (make(start=blocked), Status.START_OCCUPIED),
        (make(goal=blocked), Status.GOAL_OCCUPIED),
        (make(start=outside), Status.START_OUTSIDE_MAP),
        (make(goal=outside), Status.GOAL_OUTSIDE_MAP),
    ]
    for problem, expected in cases:
        result = run(name, problem, small_params(name), seed=0)
        assert result.status is expected
        assert result.path is None


@pytest.mark.parametrize("name", NAMES)
def test_disconnected_map_is_no_valid_path(name: str) -> None:
    rows = ["....#....", "....#....", "....#...."]
    env = GridEnv.from_rows(rows)
    problem = Problem(env, (0.5, 0.5), (8.5, 2.5))
    result = run(name, problem, small_params(name), seed=0)
    assert result.status is Status.NO_VALID_PATH
    assert result.path is None
