"""The independent conflict checker against planted conflicts (each must be found, by kind)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.mapf.checker import find_conflicts

FREE = np.zeros((3, 4), dtype=bool)
STARTS = np.array([(0, 0), (2, 3)])
GOALS = np.array([(0, 3), (2, 0)])
GOOD = [
    np.array([(0, 0), (0, 1), (0, 2), (0, 3)]),
    np.array([(2, 3), (2, 2), (2, 1), (2, 0)]),
]


def kinds(paths: list[np.ndarray], **kw: object) -> list[str]:
    return [c.kind for c in find_conflicts(FREE, STARTS, GOALS, paths, **kw)]  # type: ignore[arg-type]


def test_a_valid_plan_has_no_conflict() -> None:
    assert kinds(GOOD) == []


def test_vertex_conflict() -> None:
    a = np.array([(0, 0), (1, 0), (1, 1), (1, 2), (0, 2), (0, 3)])
    b = np.array([(2, 3), (2, 2), (1, 2), (1, 1), (2, 1), (2, 0)])  # both in (1, 2)... at t 3/2
    b2 = np.array([(2, 3), (2, 2), (1, 2), (1, 2), (2, 2), (2, 1), (2, 0)])
    out = find_conflicts(FREE, STARTS, GOALS, [a, b2])
    assert [c.kind for c in out][:1] == ["vertex"]
    assert out[0].time == 3 and out[0].cell == (1, 2) and set(out[0].agents) == {0, 1}
    assert "edge" in kinds([a, b])  # (1, 1) <-> (1, 2) swapped between t 2 and 3


def test_edge_conflict_is_a_swap_not_a_follow() -> None:
    starts, goals = np.array([(1, 0), (1, 1)]), np.array([(1, 1), (1, 0)])
    swap = [np.array([(1, 0), (1, 1)]), np.array([(1, 1), (1, 0)])]
    out = find_conflicts(FREE, starts, goals, swap)
    assert [c.kind for c in out] == ["edge"] and out[0].time == 0
    follow = [np.array([(1, 0), (1, 1), (1, 2)]), np.array([(1, 1), (1, 2), (1, 3)])]
    assert find_conflicts(FREE, starts[:1].repeat(1, 0), np.array([(1, 2)]), follow[:1]) == []
    starts2, goals2 = np.array([(1, 0), (1, 1)]), np.array([(1, 2), (1, 3)])
    assert find_conflicts(FREE, starts2, goals2, follow) == []


def test_rotation_of_four_is_allowed() -> None:
    free = np.zeros((2, 2), dtype=bool)
    starts = np.array([(0, 0), (0, 1), (1, 1), (1, 0)])
    goals = np.array([(0, 1), (1, 1), (1, 0), (0, 0)])
    paths = [np.array([s, g]) for s, g in zip(starts, goals, strict=True)]
    assert find_conflicts(free, starts, goals, paths) == []


def test_stay_blocks_the_goal_for_ever_disappear_does_not() -> None:
    starts, goals = np.array([(1, 1), (1, 0)]), np.array([(1, 2), (1, 3)])
    first = np.array([(1, 1), (1, 2)])  # arrives at t = 1 and rests there
    second = np.array([(1, 0), (1, 1), (0, 1), (0, 2), (1, 2), (1, 3)])  # passes (1, 2) at t 4
    out = find_conflicts(FREE, starts, goals, [first, second])
    assert [c.kind for c in out] == ["vertex"] and out[0].time == 4 and out[0].cell == (1, 2)
    gone = find_conflicts(FREE, starts, goals, [first, second], goal_behavior="disappear")
    assert gone == []


@pytest.mark.parametrize(
    ("path", "kind"),
    [
        (np.array([(0, 1), (0, 2), (0, 3)]), "start"),
        (np.array([(0, 0), (0, 1), (0, 2)]), "goal"),
        (np.array([(0, 0), (0, 2), (0, 3)]), "jump"),
        (np.array([(0, 0), (1, 1), (0, 2), (0, 3)]), "jump"),  # a diagonal is not a move
        (np.array([(0, 0), (0, 1), (-1, 1), (0, 1), (0, 2), (0, 3)]), "blocked"),  # off the map
    ],
)
def test_malformed_paths(path: np.ndarray, kind: str) -> None:
    assert kind in kinds([path, GOOD[1]])


def test_blocked_cell() -> None:
    blocked = FREE.copy()
    blocked[0, 2] = True
    assert [c.kind for c in find_conflicts(blocked, STARTS, GOALS, GOOD)] == ["blocked"]


def test_disappear_forbids_visiting_the_goal_early() -> None:
    starts, goals = np.array([(0, 0)]), np.array([(0, 1)])
    path = [np.array([(0, 0), (0, 1), (0, 2), (0, 1)])]
    assert find_conflicts(FREE, starts, goals, path) == []
    assert [
        c.kind for c in find_conflicts(FREE, starts, goals, path, goal_behavior="disappear")
    ] == ["goal"]
