"""``fdt`` and ``fdt_apf`` (seed 001): the environment matrix by hand, the agent on open maps
and in a U-shaped trap, statuses, extras and the motion model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners import metrics
from planners.fuzzy import (
    FdtApfParams,
    FdtParams,
    auto_k_a,
    auto_k_r,
    environment_matrix,
    obstacle_distances,
)
from planners.grid import GridEnv
from planners.params import build_params
from planners.problem import InvalidInput, Motion, PlanResult, Problem, Status
from planners.runner import run

ONE_BLOCK = GridEnv.from_rows([".....", ".....", "..#..", ".....", "....."])
TWO_OBSTACLES = GridEnv.from_rows([".....", ".##..", ".....", "....#", "....."])


def centre(env: GridEnv, row: int, col: int) -> tuple[float, float]:
    x, y = env.cell_centers(np.array([[row, col]]))[0]
    return float(x), float(y)


# -- environment matrix, by hand -------------------------------------------------------------


def test_fdt_matrix_by_hand() -> None:
    goal = centre(ONE_BLOCK, 0, 4)  # (4.5, 4.5)
    a = environment_matrix(ONE_BLOCK, goal, k_a=10.0, k_r=None, cap=300.0)
    assert a[0, 4] == 0.0
    assert a[0, 0] == pytest.approx(40.0)
    assert a[4, 0] == pytest.approx(56.5685425)  # 10·√32
    assert a[2, 3] == pytest.approx(22.3606798)  # 10·√5
    assert a[2, 2] == 300.0  # blocked
    assert a.shape == (5, 5)


def test_fdt_apf_matrix_by_hand() -> None:
    goal = centre(ONE_BLOCK, 0, 4)
    a = environment_matrix(ONE_BLOCK, goal, k_a=10.0, k_r=1.0, cap=300.0)
    # Beside the block: R_O = 0.5 (half a cell); diagonal: the corner at √0.5.
    assert a[2, 1] == pytest.approx(36.0555128 + 2.0)
    assert a[1, 1] == pytest.approx(31.6227766 + 1.4142136)
    assert a[0, 1] == pytest.approx(30.0 + 1 / math.sqrt(2.5))  # nearest point (0.5, 1.5) away
    assert a[0, 4] == pytest.approx(1 / math.sqrt(4.5))  # corner (1.5, 1.5) away
    assert a[2, 2] == 300.0


def test_fdt_apf_matrix_sums_obstacles_and_caps() -> None:
    goal = centre(TWO_OBSTACLES, 0, 0)  # (0.5, 4.5)
    a = environment_matrix(TWO_OBSTACLES, goal, k_a=10.0, k_r=1.0, cap=300.0)
    # (2, 2): R_G = √8; under the bar (0.5) and (1.5, 0.5) from the single cell.
    assert a[2, 2] == pytest.approx(28.2842712 + 2.0 + 1 / math.sqrt(2.5))
    # (4, 0): R_G = 4; (2.5, 0.5) from the bar, (3.5, 0.5) from the single cell.
    assert a[4, 0] == pytest.approx(40.0 + 1 / math.sqrt(6.5) + 1 / math.sqrt(12.5))
    capped = environment_matrix(TWO_OBSTACLES, goal, k_a=10.0, k_r=200.0, cap=300.0)
    assert capped[2, 2] == 300.0
    assert capped[4, 0] == pytest.approx(40.0 + 200 / math.sqrt(6.5) + 200 / math.sqrt(12.5))


def test_matrix_in_metres_with_resolution_and_origin() -> None:
    env = GridEnv(ONE_BLOCK.blocked, resolution=0.5, origin=(1.0, -2.0))
    goal = centre(env, 0, 4)  # (3.25, 0.25)
    a = environment_matrix(env, goal, k_a=10.0, k_r=1.0, cap=300.0)
    assert a[2, 1] == pytest.approx(10 * 0.5 * math.hypot(3, 2) + 1 / 0.25)


def test_obstacles_are_8_connected_components() -> None:
    diagonal = GridEnv.from_rows([".....", ".#...", "..#..", ".....", "....."])
    dist = obstacle_distances(diagonal)
    assert dist.shape == (1, 5, 5)  # cells touching at a corner are one obstacle
    assert dist[0, 1, 2] == pytest.approx(0.5)
    assert dist[0, 1, 1] == 0.0
    assert dist[0, 4, 4] == pytest.approx(math.sqrt(1.5**2 + 1.5**2))
    assert obstacle_distances(TWO_OBSTACLES).shape == (2, 5, 5)
    assert obstacle_distances(GridEnv(np.zeros((3, 4), bool))).shape == (0, 3, 4)


def test_auto_constants_span_the_input_range() -> None:
    assert auto_k_a(ONE_BLOCK, 300.0) == pytest.approx(300 / math.sqrt(50))
    assert auto_k_r(ONE_BLOCK, 300.0) == 150.0  # K_R / R_O = 300 half a cell away
    goal = centre(ONE_BLOCK, 0, 4)
    result = run("fdt", Problem(ONE_BLOCK, centre(ONE_BLOCK, 4, 0), goal), {"include_field": True})
    field = np.array(result.extras["field"])
    assert field[4, 0] == pytest.approx(240.0)  # 300·√32/√50: the far corner is 0.8·cap
    apf = run("fdt_apf", Problem(ONE_BLOCK, centre(ONE_BLOCK, 4, 0), goal), {"include_field": True})
    field = np.array(apf.extras["field"])
    assert field[2, 1] == 300.0  # beside the block the repulsion alone is the cap
    assert field[0, 4] == pytest.approx(150 / math.sqrt(4.5))


# -- the agent --------------------------------------------------------------------------------


def check_trajectory(problem: Problem, result: PlanResult) -> None:
    """Starts at the start, collision-free, and its extras describe it."""
    assert result.path is not None and result.cells is not None
    env = problem.env
    assert isinstance(env, GridEnv)
    assert np.allclose(result.path[0], problem.start)
    assert env.path_free(result.path)
    steps = result.extras["steps"]
    assert len(result.cells) == steps + 1
    moves = np.abs(np.diff(result.cells, axis=0))
    assert (moves.max(axis=1) == 1).all()  # one neighbour per move
    history = np.array(result.extras["distance_to_goal"])
    assert history.shape == (steps + 1,)
    centres = env.cell_centers(result.cells)
    assert history == pytest.approx(np.hypot(*(centres - np.array(problem.goal)).T))
    assert result.length == pytest.approx(metrics.length(result.path))


@pytest.mark.parametrize("name", ["fdt", "fdt_apf"])
def test_open_map_reaches_the_goal_optimally(name: str) -> None:
    env = GridEnv(np.zeros((20, 20), bool), resolution=0.5)
    rng = np.random.default_rng(8)
    for _ in range(15):
        a, b = rng.integers(0, 20, (2, 2))
        if (a == b).all():
            continue
        problem = Problem(env, centre(env, *a), centre(env, *b))
        result = run(name, problem, seed=0)
        assert result.status is Status.SOLVED
        check_trajectory(problem, result)
        assert np.allclose(result.path[-1], problem.goal)
        # Greedy descent of the distance field on an open 8-connected grid is octile-optimal.
        optimum = run("astar", problem, seed=0).length
        assert result.length == pytest.approx(optimum, abs=1e-9)


def u_trap() -> GridEnv:
    """A cup open towards the bottom (the start side); the goal is above its bar."""
    blocked = np.zeros((30, 30), bool)
    blocked[8:10, 8:22] = True  # bar
    blocked[8:20, 8:10] = True  # left arm
    blocked[8:20, 20:22] = True  # right arm
    return GridEnv(blocked, resolution=1.0)


@pytest.mark.parametrize("start_cell", [(27, 15), (16, 15)])  # below the mouth; inside the cup
def test_u_trap_stops_fdt_and_not_fdt_apf(start_cell: tuple[int, int]) -> None:
    env = u_trap()
    problem = Problem(env, centre(env, *start_cell), centre(env, 2, 15))
    fdt = run("fdt", problem, seed=0)
    assert fdt.status is Status.LOCAL_MINIMUM
    check_trajectory(problem, fdt)
    end = fdt.cells[-1]
    assert 10 <= end[0] <= 19 and 10 <= end[1] <= 19  # stuck inside the cup
    assert not np.allclose(fdt.path[-1], problem.goal)  # no goal stitched onto a failure
    assert np.allclose(fdt.path[-1], env.cell_centers(fdt.cells[-1:])[0])
    assert "local minimum" in fdt.message

    apf = run("fdt_apf", problem, seed=0)
    assert apf.status is Status.SOLVED
    check_trajectory(problem, apf)
    assert np.allclose(apf.path[-1], problem.goal)
    assert apf.length is not None and apf.length >= run("astar", problem, seed=0).length


def test_fdt_apf_without_penalty_or_steps_reports_local_minimum() -> None:
    env = u_trap()
    problem = Problem(env, centre(env, 16, 15), centre(env, 2, 15))
    result = run("fdt_apf", problem, {"visit_penalty": 0.0, "max_steps": 400}, seed=0)
    assert result.status is Status.LOCAL_MINIMUM
    assert result.extras["steps"] == 400
    assert "max_steps" in result.message
    check_trajectory(problem, result)


def test_patience_stops_fdt() -> None:
    env = u_trap()
    problem = Problem(env, centre(env, 27, 15), centre(env, 2, 15))
    result = run("fdt", problem, {"patience": 1}, seed=0)
    assert result.status is Status.LOCAL_MINIMUM
    assert "patience" in result.message
    history = result.extras["distance_to_goal"]
    assert history[-1] >= min(history[:-1])  # the last move did not get closer


@pytest.mark.parametrize("name", ["fdt", "fdt_apf"])
def test_four_connected_moves_are_orthogonal(name: str) -> None:
    env = GridEnv(np.zeros((12, 12), bool))
    problem = Problem(env, centre(env, 11, 0), centre(env, 0, 11), motion=Motion(connectivity=4))
    result = run(name, problem, seed=0)
    assert result.status is Status.SOLVED
    assert (np.abs(np.diff(result.cells, axis=0)).sum(axis=1) == 1).all()
    assert result.length == pytest.approx(22.0)  # Manhattan-optimal on an open grid


@pytest.mark.parametrize("name", ["fdt", "fdt_apf"])
def test_no_corner_cutting(name: str) -> None:
    # The goal is diagonally across a corner: the agent must go round, not squeeze through.
    env = GridEnv.from_rows(["....", ".#..", "..#.", "...."])
    problem = Problem(env, centre(env, 2, 1), centre(env, 1, 2))
    result = run(name, problem, seed=0)
    assert result.path is not None
    assert env.path_free(result.path)
    for (r0, c0), (r1, c1) in zip(result.cells[:-1], result.cells[1:], strict=True):
        if r0 != r1 and c0 != c1:
            assert not env.blocked[r0, c1] and not env.blocked[r1, c0]


def test_include_field_returns_the_matrix() -> None:
    env = TWO_OBSTACLES
    problem = Problem(env, centre(env, 4, 0), centre(env, 0, 4))
    params = {"include_field": True, "k_a": 10.0, "k_r": 1.0}
    result = run("fdt_apf", problem, params, seed=0)
    expected = environment_matrix(env, problem.goal, k_a=10.0, k_r=1.0, cap=300.0)
    assert np.array(result.extras["field"]) == pytest.approx(expected)
    assert "field" not in run("fdt_apf", problem, seed=0).extras


def test_params_are_declared_and_cross_checked() -> None:
    assert build_params(FdtParams).patience == 50
    assert build_params(FdtApfParams).visit_penalty == 30.0
    problem = Problem(ONE_BLOCK, centre(ONE_BLOCK, 4, 0), centre(ONE_BLOCK, 0, 4))
    with pytest.raises(InvalidInput) as err:
        run("fdt", problem, {"medium_big": 100.0}, seed=0)
    assert err.value.field == "params.medium_big"
    with pytest.raises(InvalidInput) as err:
        run("fdt_apf", problem, {"output_zero": 0.95}, seed=0)
    assert err.value.field == "params.output_shoulder"
    with pytest.raises(InvalidInput):
        run("fdt_apf", problem, {"patience": 3}, seed=0)  # fdt only


@pytest.mark.parametrize("name", ["fdt", "fdt_apf"])
def test_start_in_goal_cell(name: str) -> None:
    env = ONE_BLOCK
    problem = Problem(env, (4.2, 4.2), (4.8, 4.7))
    result = run(name, problem, seed=0)
    assert result.status is Status.SOLVED
    assert result.path is not None
    assert result.path.tolist() == [list(problem.start), list(problem.goal)]
