"""A*, Dijkstra and Theta* (planners.search) on tiny hand-made maps with exact paths and costs,
plus the shared loop's budget, resumability and tie-breaking."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planners import search
from planners.grid import GridEnv
from planners.params import NoParams, build_params
from planners.problem import Budget, Motion, PlanResult, Problem, Status
from planners.registry import REGISTRY
from planners.runner import run

SQ2 = math.sqrt(2.0)
EXACT = ("astar", "dijkstra")


def cell_problem(
    rows: list[str], start: tuple[int, int], goal: tuple[int, int], **kw: object
) -> Problem:
    env = GridEnv.from_rows(rows)
    a, b = env.cell_centers(np.array([start, goal]))
    return replace(Problem(env, tuple(a), tuple(b)), **kw)  # type: ignore[arg-type]


def plan(name: str, problem: Problem, params: dict[str, object] | None = None) -> PlanResult:
    return run(name, problem, params, seed=0, budget=Budget(30.0))


# -- exact paths and costs ------------------------------------------------------------------

WALL = ["....", ".##.", "....", "...."]


@pytest.mark.parametrize("name", EXACT)
def test_detour_round_a_wall(name: str) -> None:
    # Down the left column, one diagonal, along the bottom: 4 + sqrt 2 (no corner cutting).
    result = plan(name, cell_problem(WALL, (0, 0), (3, 3)))
    assert result.status is Status.SOLVED
    assert result.length == pytest.approx(4 + SQ2, abs=1e-12)
    cells = result.cells.tolist()
    assert cells[0] == [0, 0] and cells[-1] == [3, 3] and len(cells) == 6
    steps = np.abs(np.diff(result.cells, axis=0))
    assert steps.max() == 1 and (steps.sum(axis=1) >= 1).all()
    assert result.expanded is not None and result.expanded >= len(cells)


@pytest.mark.parametrize("name", EXACT)
def test_unique_optima_in_corridors(name: str) -> None:
    # Each map has exactly one shortest path (checked by hand: every other route is longer).
    band = ["..####", "...###", "#...##", "##....", "####.#", "####.."]
    result = plan(name, cell_problem(band, (0, 0), (5, 5)))
    assert result.cells.tolist() == [[0, 0], [1, 1], [2, 2], [3, 3], [3, 4], [4, 4], [5, 4], [5, 5]]
    assert result.length == pytest.approx(3 * SQ2 + 4, abs=1e-12)
    assert result.turns == 3
    corridor = ["#....", "#.##.", "#.#..", "..#.#", ".##.."]  # no diagonal is legal here
    result = plan(name, cell_problem(corridor, (4, 0), (4, 4)))
    assert result.cells.tolist() == [
        [4, 0], [3, 0], [3, 1], [2, 1], [1, 1], [0, 1], [0, 2], [0, 3], [0, 4], [1, 4], [2, 4],
        [2, 3], [3, 3], [4, 3], [4, 4],
    ]  # fmt: skip
    assert result.length == 14.0


@pytest.mark.parametrize("name", EXACT)
def test_no_corner_cutting_by_default(name: str) -> None:
    rows = ["..", "#."]
    strict = plan(name, cell_problem(rows, (0, 0), (1, 1)))
    assert strict.cells.tolist() == [[0, 0], [0, 1], [1, 1]]
    assert strict.length == pytest.approx(2.0)
    cutting = plan(
        name, cell_problem(rows, (0, 0), (1, 1), motion=Motion(allow_corner_cutting=True))
    )
    assert cutting.cells.tolist() == [[0, 0], [1, 1]]
    assert cutting.length == pytest.approx(SQ2)


@pytest.mark.parametrize("name", (*EXACT, "theta_star"))
@pytest.mark.parametrize("motion", [Motion(), Motion(allow_corner_cutting=True)])
def test_never_through_a_diagonal_pinch(name: str, motion: Motion) -> None:
    # Even with corner cutting no step passes between two blocked cells touching at a corner.
    rows = [".#.", "#..", "..."]
    result = plan(name, cell_problem(rows, (0, 0), (1, 1), motion=motion))
    assert result.status is Status.NO_VALID_PATH
    env = GridEnv.from_rows(rows)
    direct = search.grid_search(env, (0, 0), (1, 1), motion=motion, heuristic=search.H_OCTILE)
    assert direct.status is Status.NO_VALID_PATH and direct.path is None
    assert direct.expanded == 1


@pytest.mark.parametrize("name", EXACT)
def test_four_connectivity(name: str) -> None:
    four = Motion(connectivity=4)
    open_result = plan(name, cell_problem(["...", "...", "..."], (2, 0), (0, 2), motion=four))
    assert open_result.length == pytest.approx(4.0)
    steps = np.abs(np.diff(open_result.cells, axis=0)).sum(axis=1)
    assert (steps == 1).all()
    assert plan(name, cell_problem(["...", "...", "..."], (2, 0), (0, 2))).length == 2 * SQ2
    around = ["...", ".#.", "..."]
    assert plan(name, cell_problem(around, (0, 0), (2, 2), motion=four)).length == 4.0
    gap = ["..#", "..#", "##."]  # 8-connected or not, the diagonal pinch is closed
    assert plan(name, cell_problem(gap, (0, 0), (2, 2))).status is Status.NO_VALID_PATH


@pytest.mark.parametrize("name", (*EXACT, "theta_star"))
def test_start_equals_goal(name: str) -> None:
    result = plan(name, cell_problem(WALL, (2, 2), (2, 2)))
    assert result.status is Status.SOLVED
    assert result.cells.tolist() == [[2, 2]]
    assert result.length == 0.0


def test_open_set_empties_honestly_when_called_directly() -> None:
    env = GridEnv.from_rows(["..#..", "..#..", "..#.."])
    for heuristic, theta in ((search.H_OCTILE, False), (search.H_ZERO, False), (3, True)):
        result = search.grid_search(
            env, (0, 0), (2, 4), motion=Motion(), heuristic=heuristic, theta=theta
        )
        assert result.status is Status.NO_VALID_PATH and result.path is None
        assert result.expanded == 6  # every cell of the left component, once


def test_world_frame_resolution_and_origin() -> None:
    env = GridEnv.from_rows(WALL, resolution=0.5, origin=(10.0, -3.0))
    start = tuple(env.cell_centers(np.array([[0, 0]]))[0])
    goal = (11.9, -2.9)  # inside cell (3, 3), not its centre
    result = plan("astar", Problem(env, start, goal))
    assert result.path[0].tolist() == [10.25, -1.25]
    assert result.path[-1].tolist() == [11.9, -2.9]  # the runner stitches the exact goal
    # The goal cell's centre (11.75, -2.75) is dropped: the cell before it sees the goal.
    assert result.path[-2].tolist() == [11.25, -2.75]
    centre_length = 0.5 * (4 + SQ2)
    assert result.length == pytest.approx(centre_length - 0.5 + math.hypot(0.65, 0.15))


# -- Dijkstra and A* agree; Theta* is any-angle ---------------------------------------------


def random_rows(rng: np.random.Generator, h: int, w: int, density: float) -> list[str]:
    blocked = rng.random((h, w)) < density
    blocked[0, 0] = blocked[-1, -1] = False
    return ["".join("@" if b else "." for b in row) for row in blocked]


@pytest.mark.parametrize(
    "motion", [Motion(), Motion(connectivity=4), Motion(allow_corner_cutting=True)]
)
def test_dijkstra_agrees_with_astar_on_random_maps(motion: Motion) -> None:
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(12):
        rows = random_rows(rng, 24, 31, 0.3)
        problem = cell_problem(rows, (0, 0), (23, 30), motion=motion)
        a, d = plan("astar", problem), plan("dijkstra", problem)
        assert a.status is d.status
        if a.status is Status.SOLVED:
            solved += 1
            assert a.length == pytest.approx(d.length, rel=1e-12)
            assert a.expanded <= d.expanded
            theta = plan("theta_star", problem)
            assert theta.status is Status.SOLVED
            assert theta.length <= a.length + 1e-9
            assert problem.env.path_free(theta.path)
    assert solved >= 4


def test_theta_star_any_angle_path() -> None:
    result = plan("theta_star", cell_problem(WALL, (0, 0), (3, 3)))
    # From (0,0) it sees (3,1) past the wall's corner, then runs along the bottom row.
    assert result.cells.tolist() == [[0, 0], [3, 1], [3, 3]]
    assert result.length == pytest.approx(math.sqrt(10) + 2, abs=1e-12)
    assert result.turns == 1
    straight = plan("theta_star", cell_problem(["....."] * 4, (3, 0), (0, 4)))
    assert straight.cells.tolist() == [[3, 0], [0, 4]]
    assert straight.length == pytest.approx(5.0)


def test_theta_star_vertices_are_cell_centres() -> None:
    # Round one blocked cell no diagonal grid move is legal; Theta* straightens the two legs to
    # one corner cell but cannot use the any-angle optimum through the cell's corner point.
    rows = ["...", ".#.", "..."]
    result = plan("theta_star", cell_problem(rows, (0, 0), (2, 2)))
    assert result.length == 4.0 == plan("astar", cell_problem(rows, (0, 0), (2, 2))).length
    assert result.cells.tolist() in ([[0, 0], [0, 2], [2, 2]], [[0, 0], [2, 0], [2, 2]])


# -- weighted A* ----------------------------------------------------------------------------


def test_heuristic_weight_bounds_the_length() -> None:
    rng = np.random.default_rng(3)
    rows = random_rows(rng, 40, 40, 0.15)
    problem = cell_problem(rows, (0, 0), (39, 39))
    exact = plan("astar", problem)
    assert exact.status is Status.SOLVED
    weighted = plan("astar", problem, {"heuristic_weight": 3.0})
    assert exact.length <= weighted.length <= 3.0 * exact.length
    assert weighted.expanded < exact.expanded
    assert weighted.params == {"heuristic_weight": 3.0}


# -- the shared loop: tie-breaking, resumability, heap growth, budget -----------------------


def test_ties_broken_towards_the_goal_expand_only_the_path_on_an_open_map() -> None:
    env = GridEnv.from_rows(["." * 40] * 25)
    result = search.grid_search(env, (0, 0), (24, 39), motion=Motion(), heuristic=1)
    assert len(result.cells) == 40  # 24 diagonal + 15 straight steps, plus the start
    assert result.expanded == 40


def test_chunks_and_heap_growth_do_not_change_the_result() -> None:
    rng = np.random.default_rng(11)
    env = GridEnv.from_rows(random_rows(rng, 30, 30, 0.2))
    for heuristic, theta in ((search.H_OCTILE, False), (search.H_ZERO, False), (3, True)):
        args = {"motion": Motion(), "heuristic": heuristic, "theta": theta}
        reference = search.grid_search(env, (0, 0), (29, 29), **args)
        assert reference.status is Status.SOLVED
        for chunk, capacity in ((1, 1), (7, 9), (100_000, 3)):
            other = search.grid_search(
                env, (0, 0), (29, 29), chunk=chunk, heap_capacity=capacity, **args
            )
            assert other.cells.tolist() == reference.cells.tolist()
            assert other.expanded == reference.expanded


def test_same_problem_same_path() -> None:
    rng = np.random.default_rng(5)
    problem = cell_problem(random_rows(rng, 50, 50, 0.2), (0, 0), (49, 49))
    for name in ("astar", "dijkstra", "theta_star"):
        first, second = plan(name, problem), plan(name, problem)
        assert first.cells.tolist() == second.cells.tolist()


def test_zero_budget_times_out_before_expanding() -> None:
    env = GridEnv.from_rows(WALL)
    result = search.grid_search(env, (0, 0), (3, 3), motion=Motion(), heuristic=1, budget=Budget(0))
    assert result.status is Status.TIMEOUT and result.path is None and result.expanded == 0
    through_runner = run("astar", cell_problem(WALL, (0, 0), (3, 3)), budget=Budget(0.0))
    assert through_runner.status is Status.TIMEOUT


def test_budget_checked_between_chunks() -> None:
    env = GridEnv.from_rows(["." * 60] * 60)
    env.blocked[1:59, 30] = True  # a long wall makes the search expand many cells
    calls: list[int] = []

    def stop() -> bool:
        calls.append(1)
        return len(calls) >= 2  # pass the check before the first chunk, cancel after it

    result = search.grid_search(
        env, (30, 0), (30, 59), motion=Motion(), heuristic=search.H_ZERO,
        budget=Budget(stop=stop), chunk=50,
    )  # fmt: skip
    assert result.status is Status.CANCELLED and result.path is None
    assert result.expanded == 50


# -- registry and params --------------------------------------------------------------------


def test_registry_entries() -> None:
    for name in ("astar", "dijkstra", "theta_star"):
        spec = REGISTRY[name]
        assert spec.kind == "grid" and spec.description and spec.citation
        assert not spec.stochastic
    assert REGISTRY["theta_star"].any_angle and not REGISTRY["astar"].any_angle
    assert "1968" in REGISTRY["astar"].citation and "1959" in REGISTRY["dijkstra"].citation
    assert "2007" in REGISTRY["theta_star"].citation
    assert REGISTRY["dijkstra"].params is NoParams
    assert build_params(search.AStarParams, {}).heuristic_weight == 1.0


def test_astar_params_are_validated() -> None:
    from planners.problem import InvalidInput

    with pytest.raises(InvalidInput) as err:
        build_params(search.AStarParams, {"heuristic_weight": 0.5})
    assert err.value.field == "params.heuristic_weight"
