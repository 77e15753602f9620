from __future__ import annotations

import math

import numpy as np

from planners import metrics
from planners.grid import GridEnv


def test_length_sums_euclidean_segments() -> None:
    assert metrics.length(np.array([[0, 0], [3, 4], [3, 5]])) == 6.0
    assert metrics.length(np.array([[1, 1]])) == 0.0


def test_turns_merge_collinear_runs_and_ignore_repeats() -> None:
    straight = np.array([[0, 0], [1, 0], [2, 0], [2, 0], [5, 0]])
    assert metrics.turns(straight) == 0
    zigzag = np.array([[0, 0], [1, 1], [2, 0], [3, 1]])
    assert metrics.turns(zigzag) == 3 - 1
    corner = np.array([[0, 0], [1, 0], [1, 1], [1, 2]])
    assert metrics.turns(corner) == 1


def test_smooth_drops_points_with_line_of_sight_only() -> None:
    env = GridEnv.from_rows(["....", ".#..", "...."])
    # Cell-centre path around the block along the bottom row then up.
    path = env.cell_centers(np.array([[2, 0], [2, 1], [2, 2], [2, 3], [1, 3], [0, 3]]))
    smoothed = metrics.smooth(path, lambda a, b: env.segment_free(tuple(a), tuple(b)))
    assert env.path_free(smoothed)
    assert metrics.length(smoothed) < metrics.length(path)
    assert np.allclose(smoothed[0], path[0]) and np.allclose(smoothed[-1], path[-1])
    # (2,0) -> (0,3) passes the blocked cell (1,1): the corner must stay.
    assert len(smoothed) == 3
    open_env = GridEnv.from_rows(["....", "....", "...."])
    direct = metrics.smooth(path, lambda a, b: open_env.segment_free(tuple(a), tuple(b)))
    assert len(direct) == 2
    assert math.isclose(metrics.length(direct), math.hypot(3, 2))


def test_optimality_gap() -> None:
    assert metrics.optimality_gap(11.0, 10.0) == 0.10000000000000009
    assert metrics.optimality_gap(0.0, 0.0) == 0.0


def test_clearance_is_the_distance_to_the_nearest_blocked_square() -> None:
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[2, 2] = True  # the square u in [2, 3], v in [2, 3]
    # along row v = 0.5 the distance is 1.5 below the square and grows beside it
    least, mean = metrics.clearance(np.array([[0.5, 0.5], [4.5, 0.5]]), blocked)
    assert least == 1.5
    assert 1.5 < mean < math.hypot(1.5, 1.5)
    # towards the square's left face along v = 2.5: 1.5 → 0.5, arc-length mean 1.0
    least, mean = metrics.clearance(np.array([[0.5, 2.5], [1.5, 2.5]]), blocked)
    assert least == 0.5 and math.isclose(mean, 1.0)
    # touching a corner: 0; a single point; no obstacles
    assert metrics.clearance(np.array([[0.5, 0.5], [3.0, 3.0]]), blocked)[0] == 0.0
    assert metrics.clearance(np.array([[0.5, 2.5]]), blocked) == (1.5, 1.5)
    assert metrics.clearance(np.array([[0.5, 0.5], [1.5, 0.5]]), ~blocked & blocked) == (
        math.inf,
        math.inf,
    )


def test_clearance_of_a_grid_path_in_world_units() -> None:
    env = GridEnv.from_rows(["....", ".#..", "...."], resolution=2.0)
    path = env.cell_centers(np.array([[0, 0], [0, 3]]))  # the top row, above the block
    least, _ = metrics.clearance(env.to_grid_coords(path), env.blocked)
    assert least * env.resolution == 1.0  # half a cell of 2 m
