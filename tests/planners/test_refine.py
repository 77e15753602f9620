"""``metrics.refine``: string pulling onto obstacle corners after the printed triplet deletion.

Hand-made maps with optima computable by hand (one block corner, a block wrapped over two
corners, a vertex that must become two), and randomised maps (local generator, fixed seeds):
never longer than the input or its triplet deletion, collision-free under the shared line of
sight, endpoints untouched, never shorter than the visibility-graph optimum.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners import metrics, runner
from planners.grid import GridEnv
from planners.problem import Problem, Status
from planners.stages import lattice_snap, line_of_sight, smooth_grid
from tests.planners.generated import random_grid

# Cell (1, 1) blocked: world square x, y in [1, 2] of a 3×3 map.
ONE_BLOCK = GridEnv.from_rows(["...", ".#.", "..."])
# Cells (2, 1) and (2, 2) blocked: world rectangle x in [1, 3], y in [1, 2] of a 4×4 map.
BAR = GridEnv.from_rows(["....", "....", ".##.", "...."])


def visible_of(env: GridEnv) -> metrics.Visible:
    return lambda a, b: env.segment_free(tuple(a), tuple(b))


def refined(env: GridEnv, path: list[list[float]], *, snap: bool = True) -> np.ndarray:
    snapper = lattice_snap(env) if snap else None
    return metrics.refine(np.array(path, dtype=float), visible_of(env), snap=snapper)


@pytest.mark.parametrize("snap", [True, False])
def test_around_one_block_corner_the_path_passes_through_the_corner(snap: bool) -> None:
    # Cell centres along the bottom row then up the right column; triplet deletion leaves the
    # L (0.5, 0.5) → (2.5, 0.5) → (2.5, 2.5) of length 4, the optimum bends at the corner (2, 1):
    # 2·|(1.5, 0.5)| = √10.
    walk = [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [2.5, 1.5], [2.5, 2.5]]
    assert metrics.length(metrics.smooth(np.array(walk), visible_of(ONE_BLOCK))) == 4.0
    path = refined(ONE_BLOCK, walk, snap=snap)
    assert len(path) == 3
    assert path[0].tolist() == [0.5, 0.5] and path[-1].tolist() == [2.5, 2.5]
    if snap:
        assert path[1].tolist() == [2.0, 1.0]
        assert metrics.length(path) == pytest.approx(math.sqrt(10.0), abs=1e-12)
    else:
        assert path[1] == pytest.approx([2.0, 1.0], abs=1e-6)
        assert metrics.length(path) == pytest.approx(math.sqrt(10.0), abs=1e-6)
    assert ONE_BLOCK.path_free(path)


@pytest.mark.parametrize("snap", [True, False])
def test_over_a_bar_the_path_wraps_both_corners(snap: bool) -> None:
    # From (0.5, 1.5) to (3.5, 1.5) over the bar: optimum (1, 2) → (3, 2), length 2 + √2.
    walk = [[0.5, 1.5], [0.5, 2.5], [1.5, 2.5], [2.5, 2.5], [3.5, 2.5], [3.5, 1.5]]
    smoothed = metrics.smooth(np.array(walk), visible_of(BAR))
    assert metrics.length(smoothed) == pytest.approx(3.0 + math.sqrt(2.0))
    path = refined(BAR, walk, snap=snap)
    assert BAR.path_free(path)
    if snap:
        assert path.tolist() == [[0.5, 1.5], [1.0, 2.0], [3.0, 2.0], [3.5, 1.5]]
        assert metrics.length(path) == pytest.approx(2.0 + math.sqrt(2.0), abs=1e-12)
    else:  # bends within the bisection's back-off of the corners (a vertex may stay doubled)
        assert metrics.length(path) == pytest.approx(2.0 + math.sqrt(2.0), abs=1e-6)
        assert path[0].tolist() == [0.5, 1.5] and path[-1].tolist() == [3.5, 1.5]


def test_a_vertex_wrapping_two_corners_is_cut_into_two() -> None:
    # (0.5, 1.5) → (2, 3) → (3.5, 1.5) grazes both corners of the bar, so neither slide of the
    # apex helps; the cut parallel to the chord stops at height 2, i.e. exactly at (1, 2), (3, 2).
    path = refined(BAR, [[0.5, 1.5], [2.0, 3.0], [3.5, 1.5]])
    assert path.tolist() == [[0.5, 1.5], [1.0, 2.0], [3.0, 2.0], [3.5, 1.5]]
    assert metrics.length(path) == pytest.approx(2.0 + math.sqrt(2.0), abs=1e-12)


def test_straight_and_already_taut_paths_are_kept() -> None:
    taut = np.array([[0.5, 1.5], [1.0, 2.0], [3.0, 2.0], [3.5, 1.5]])
    assert refined(BAR, taut.tolist()).tolist() == taut.tolist()
    line = np.array([[0.5, 3.5], [1.5, 3.5], [3.5, 3.5]])
    assert refined(BAR, line.tolist()).tolist() == [[0.5, 3.5], [3.5, 3.5]]
    point = metrics.refine(np.array([[0.5, 0.5]]), visible_of(BAR))
    assert point.tolist() == [[0.5, 0.5]]


def test_refine_honours_the_squeeze_rule() -> None:
    # Two blocked cells touching at the lattice point (2, 2): no path through that point.
    env = GridEnv.from_rows(["....", "..#.", ".#..", "...."])
    walk = [[0.5, 3.5], [0.5, 0.5], [3.5, 0.5]]  # down the left column, along the bottom row
    path = refined(env, walk)
    assert env.path_free(path)
    assert metrics.length(path) < 6.0
    on_squeeze = np.all(np.isclose(path, [2.0, 2.0]), axis=1)
    assert not on_squeeze.any()
    # Around the lower block's bottom-left corner (1, 1) is the shortest: 2·|(0.5, 2.5)|.
    assert metrics.length(path) == pytest.approx(2 * math.hypot(0.5, 2.5), abs=1e-12)


def random_problem(seed: int, size: int = 16, density: float = 0.22) -> Problem:
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size)) < density
    blocked[-1, 0] = blocked[0, -1] = False
    env = GridEnv(blocked, resolution=0.5, origin=(-1.0, 2.0))
    start = tuple(env.cell_centers(np.array([[size - 1, 0]]))[0])
    goal = tuple(env.cell_centers(np.array([[0, size - 1]]))[0])
    return Problem(env, start, goal)


@pytest.mark.parametrize("seed", [0, 1, 3, 4, 5, 6])  # seed 2's map is disconnected
def test_random_maps_never_longer_collision_free_and_not_below_the_optimum(seed: int) -> None:
    problem = random_problem(seed)
    env = problem.env
    assert isinstance(env, GridEnv)
    optimum = runner.run("visibility_graph", problem, seed=0)
    assert optimum.status is Status.SOLVED and optimum.length is not None
    visible = line_of_sight(env)
    wander = runner.run("aco", problem, {"ants": 10, "iterations": 5}, seed=seed).raw
    assert wander is not None
    grid_path = runner.run("astar", problem, seed=0).path
    assert grid_path is not None
    walks = [grid_path, wander.path]
    for walk in walks:
        for snap in (lattice_snap(env), None):
            path = metrics.refine(walk, visible, snap=snap)
            assert env.path_free(path)
            assert path[0].tolist() == walk[0].tolist() and path[-1].tolist() == walk[-1].tolist()
            smoothed = metrics.length(metrics.smooth(walk, visible))
            assert metrics.length(path) <= smoothed + 1e-12 <= metrics.length(walk) + 1e-12
            assert metrics.length(path) >= optimum.length - 1e-6
    # From the A* walk with lattice snapping: taut, i.e. every bend on a cell corner, and a
    # fixed point of refine itself.
    taut = metrics.refine(walks[0], visible, snap=lattice_snap(env))
    bends = env.to_grid_coords(taut[1:-1])
    assert np.array_equal(bends, np.round(bends))
    again = metrics.refine(taut, visible, snap=lattice_snap(env))
    assert again.tolist() == taut.tolist()


def test_stop_ends_the_sweeps_early_with_a_valid_path() -> None:
    walk = np.array([[0.5, 1.5], [0.5, 2.5], [1.5, 2.5], [2.5, 2.5], [3.5, 2.5], [3.5, 1.5]])
    calls: list[int] = []

    def stop() -> bool:
        calls.append(1)
        return True

    early = metrics.refine(walk, visible_of(BAR), snap=lattice_snap(BAR), stop=stop)
    full = refined(BAR, walk.tolist())
    assert calls == [1]  # asked once, after the first sweep
    assert BAR.path_free(early)
    smoothed = metrics.length(metrics.smooth(walk, visible_of(BAR)))
    assert metrics.length(full) <= metrics.length(early) < smoothed


def test_compiled_grid_smoothing_equals_metrics_smooth_on_random_walks() -> None:
    """``stages.smooth_grid`` is ``metrics.smooth`` under the grid's line of sight, point for
    point: the colony walks of 12 generated maps (three per density), raw and smoothed."""
    compared = 0
    for density in (0.10, 0.15, 0.20, 0.25):
        for s in range(3):
            problem = random_grid(40, density, s)
            params = {"ants": 4, "iterations": 3, "smooth": False, "alpha": 0.0}
            walk = runner.run("aco_hybrid", problem, params, seed=s).path
            visible = line_of_sight(problem.env)
            expected = metrics.smooth(walk, visible)
            np.testing.assert_array_equal(smooth_grid(problem.env, walk), expected)
            compared += len(walk) > len(expected)
    assert compared >= 10  # the smoothing did remove points on most of the walks
