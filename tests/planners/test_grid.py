"""planners.grid on tiny hand-made maps: parsing, the world frame, inflation, components and the
one line-of-sight rule (ALGORITHMS.md §0), each with exact expected values."""

from __future__ import annotations

import numpy as np
import pytest

from planners.grid import GridEnv, cells_visible, motion_offsets, segment_free_uv
from planners.problem import InvalidInput, Motion

# -- parsing -------------------------------------------------------------------------------


def test_from_rows_reads_moving_ai_characters() -> None:
    env = GridEnv.from_rows([".G@", "OTW", "#.."])
    expected = [[False, False, True], [True, True, True], [True, False, False]]
    assert env.blocked.tolist() == expected
    assert env.shape == (3, 3)
    assert env.resolution == 1.0 and env.origin == (0.0, 0.0)


@pytest.mark.parametrize(
    ("rows", "field", "text"),
    [
        ([], "map.rows", "empty"),
        ([""], "map.rows", "empty"),
        (["...", ".."], "map.rows.1", "Row 1 has 2 characters; row 0 has 3"),
        (["...", ".x."], "map.rows.1", "Row 1 column 1 has character 'x'"),
    ],
)
def test_from_rows_rejects_bad_maps(rows: list[str], field: str, text: str) -> None:
    with pytest.raises(InvalidInput) as err:
        GridEnv.from_rows(rows)
    assert err.value.field == field
    assert err.value.code == "VALIDATION_ERROR"
    assert text in str(err.value)


def test_from_cells_reads_zero_one_rows() -> None:
    env = GridEnv.from_cells([[0, 1], [1, 0], [0, 0]], resolution=2, origin=(1, -1))
    assert env.blocked.tolist() == [[False, True], [True, False], [False, False]]
    assert env.blocked.dtype == bool
    assert env.resolution == 2.0 and env.origin == (1.0, -1.0)


@pytest.mark.parametrize(
    ("cells", "field", "text"),
    [
        ([], "map.cells", "empty"),
        ([[0, 1], [0]], "map.cells.1", "Row 1 has 1 cells; row 0 has 2"),
        ([[0, 1], [2, 0]], "map.cells.1", "Cell (1, 0) has value 2"),
        (np.zeros(3, dtype=int), "map.cells", "2-D"),
    ],
)
def test_from_cells_rejects_bad_maps(cells: object, field: str, text: str) -> None:
    with pytest.raises(InvalidInput) as err:
        GridEnv.from_cells(cells)  # type: ignore[arg-type]
    assert err.value.field == field
    assert text in str(err.value)


# -- the world frame -----------------------------------------------------------------------


def test_cell_centres_follow_the_spec_formula() -> None:
    # Centre of (row, col) = (ox + (col + 0.5) r, oy + (H - row - 0.5) r); H = 2, r = 0.5.
    env = GridEnv.from_rows(["...", "..."], resolution=0.5, origin=(1.0, -2.0))
    centres = env.cell_centers(np.array([[0, 0], [1, 2], [0, 2]]))
    assert centres.tolist() == [[1.25, -1.25], [2.25, -1.75], [2.25, -1.25]]
    assert env.extent == (1.0, -2.0, 2.5, -1.0)


def test_seed_004_numbering_matches_the_frame() -> None:
    # Seed 004: X = mod(S-1, G) + 0.5, Y = G + 0.5 - ceil(S/G) for 1-based row-major S.
    g = 4
    env = GridEnv.from_rows(["." * g] * g)
    s = np.arange(1, g * g + 1)
    cells = np.column_stack([(s - 1) // g, (s - 1) % g])
    expected = np.column_stack([(s - 1) % g + 0.5, g + 0.5 - np.ceil(s / g)])
    assert np.array_equal(env.cell_centers(cells), expected)


def test_cell_of_and_grid_coordinates() -> None:
    env = GridEnv.from_rows(["...", "..."], resolution=0.5, origin=(1.0, -2.0))
    assert env.cell_of((1.25, -1.25)) == (0, 0)
    assert env.cell_of((1.0, -2.0)) == (1, 0)  # bottom-left corner
    assert env.cell_of((2.5, -1.0)) == (0, 2)  # far edges belong to the last row/column
    assert env.cell_of((2.5001, -1.5)) is None
    assert env.cell_of((1.5, -0.99)) is None
    uv = env.to_grid_coords(np.array([[1.0, -1.0], [2.5, -2.0], [1.25, -1.75]]))
    assert uv.tolist() == [[0.0, 0.0], [3.0, 2.0], [0.5, 1.5]]


# -- robot radius ---------------------------------------------------------------------------


def test_inflation_uses_exact_centre_distances() -> None:
    env = GridEnv.from_rows([".....", ".....", "..#..", ".....", "....."])
    assert env.inflated(0.0) is env
    ring1 = env.inflated(1.0).blocked  # orthogonal neighbours at distance 1, diagonals at 1.41
    assert np.argwhere(ring1).tolist() == [[1, 2], [2, 1], [2, 2], [2, 3], [3, 2]]
    ring2 = env.inflated(1.5).blocked
    assert ring2.sum() == 9 and ring2[1:4, 1:4].all()
    assert env.inflated(1.99).blocked.sum() == 9
    assert env.inflated(2.0).blocked.sum() == 13  # (0,2), (2,0), (2,4), (4,2) join


def test_inflation_scales_with_resolution() -> None:
    env = GridEnv.from_rows(["...", ".#.", "..."], resolution=0.5, origin=(3.0, 4.0))
    inflated = env.inflated(0.5)
    assert inflated.blocked.tolist() == [
        [False, True, False],
        [True, True, True],
        [False, True, False],
    ]
    assert inflated.resolution == 0.5 and inflated.origin == (3.0, 4.0)
    assert env.inflated(0.49).blocked.sum() == 1


# -- reachability ---------------------------------------------------------------------------


PINCH = ["..#.", "..#.", "##..", "...."]


@pytest.mark.parametrize(
    "motion", [Motion(), Motion(connectivity=4), Motion(allow_corner_cutting=True)]
)
def test_components_do_not_leak_through_a_diagonal_pinch(motion: Motion) -> None:
    # (1,1) and (2,2) touch only at a corner between the blocked (1,2) and (2,1): no motion
    # may pass there, so the top-left block is its own component.
    labels = GridEnv.from_rows(PINCH).components(motion)
    top_left = {int(v) for v in labels[0:2, 0:2].ravel()}
    assert len(top_left) == 1 and 0 not in top_left
    rest = {int(labels[r, c]) for r in range(4) for c in range(4) if PINCH[r][c] == "."}
    assert len(rest) == 2  # the top-left block and everything else
    assert (labels == 0).sum() == 4
    assert labels[0, 3] == labels[3, 0] != labels[0, 0]


def test_components_separate_walled_regions() -> None:
    labels = GridEnv.from_rows(["..#..", "..#..", "..#.."]).components(Motion())
    assert labels[0, 0] == labels[2, 1] != labels[0, 4]
    assert labels[0, 3] == labels[2, 4]
    assert (labels[:, 2] == 0).all()


def test_motion_offsets() -> None:
    assert motion_offsets(Motion(connectivity=4)).tolist() == [[-1, 0], [0, 1], [1, 0], [0, -1]]
    eight = motion_offsets(Motion()).tolist()
    assert eight[:4] == [[-1, 0], [0, 1], [1, 0], [0, -1]]
    assert sorted(eight[4:]) == [[-1, -1], [-1, 1], [1, -1], [1, 1]]


# -- line of sight --------------------------------------------------------------------------

CROSS = ["...", ".#.", "..."]  # one blocked cell in the middle


@pytest.mark.parametrize(
    ("a", "b", "free"),
    [
        ((0.5, 0.5), (2.5, 2.5), False),  # through the blocked cell's interior
        ((0.5, 2.5), (2.5, 2.5), True),  # along the top row
        ((0.0, 2.0), (3.0, 2.0), True),  # along the blocked cell's top edge (free above)
        ((1.0, 0.0), (1.0, 3.0), True),  # along its left edge (free on the left)
        ((0.5, 2.5), (2.5, 2.0), True),  # ends on the grid line above a free cell
        ((0.5, 1.5), (1.5, 2.5), True),  # through the blocked cell's top-left corner point only
        ((0.5, 1.5), (1.5, 0.5), True),  # through its bottom-left corner point only
        ((0.5, 2.5), (1.5, 0.5), False),  # clips the blocked cell
        ((1.5, 1.5), (1.5, 1.5), False),  # a point inside the blocked cell
        ((1.0, 1.5), (1.0, 1.5), True),  # a point on its boundary
        ((-0.1, 0.5), (0.5, 0.5), False),  # leaves the map
        ((0.0, 0.0), (0.0, 3.0), True),  # along the map's border, free inside
    ],
)
def test_segment_free_on_one_blocked_cell(
    a: tuple[float, float], b: tuple[float, float], free: bool
) -> None:
    env = GridEnv.from_rows(CROSS)
    assert env.segment_free(a, b) is free
    assert env.segment_free(b, a) is free


def test_no_passing_between_blocked_cells_touching_at_a_corner() -> None:
    pinch = GridEnv.from_rows([".#", "#."])
    assert not pinch.segment_free((0.5, 1.5), (1.5, 0.5))
    assert not cells_visible(pinch.blocked, 0, 0, 1, 1)
    one = GridEnv.from_rows([".#", ".."])
    assert one.segment_free((0.5, 1.5), (1.5, 0.5))
    assert cells_visible(one.blocked, 0, 0, 1, 1)


def test_no_running_along_a_line_between_two_blocked_cells() -> None:
    env = GridEnv.from_rows(["...", "##.", "..."])
    blocked = env.blocked
    assert not segment_free_uv(blocked, 1.0, 0.0, 1.0, 3.0)  # between (1,0) and (1,1)
    assert segment_free_uv(blocked, 2.0, 0.0, 2.0, 3.0)  # between (1,1) and free (1,2)
    assert not segment_free_uv(blocked, 0.0, 1.5, 0.0, 1.5 + 1e-6)  # outside | blocked (1,0)
    assert segment_free_uv(blocked, 0.0, 0.2, 0.0, 0.8)  # outside | free (0,0)


def test_cells_visible_and_path_free() -> None:
    env = GridEnv.from_rows(["....", ".##.", "...."])
    blocked = env.blocked
    assert cells_visible(blocked, 0, 0, 0, 3)
    assert not cells_visible(blocked, 0, 0, 2, 3)
    assert cells_visible(blocked, 2, 0, 0, 0)
    assert cells_visible(blocked, 1, 0, 1, 0)
    around = env.cell_centers(np.array([[2, 0], [0, 0], [0, 3], [2, 3]]))
    assert env.path_free(around)
    assert not env.path_free(env.cell_centers(np.array([[2, 0], [0, 3]])))
    assert env.path_free(env.cell_centers(np.array([[0, 0]])))
    assert not env.path_free(env.cell_centers(np.array([[1, 1]])))
