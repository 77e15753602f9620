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
