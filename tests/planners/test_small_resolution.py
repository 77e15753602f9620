"""Issue 12, item 5: valid requests that raised (500) instead of answering.

1. Polygon planners on grids converted to polygons at small resolutions: the polygon collision
   tolerance was floored at 1e-9 m, as large as the pinch squares of a 1 mm grid, so the
   visibility graph cut through a blocked cell and the runner's re-check raised.
2. A failing ``compare_optimal`` reference replaced a good answer by an exception; it is now a
   warning on the good result.
"""

from __future__ import annotations

import numpy as np
import pytest

import planners.runner as runner
from planners.grid import GridEnv
from planners.problem import Budget, Problem, Status
from planners.registry import REGISTRY
from planners.runner import run

ISSUE_ROWS = ["......", "...T..", "..#...", "......", "......"]
POLYGON_PLANNERS = sorted(name for name, spec in REGISTRY.items() if spec.kind == "polygons")
ANSWERS = (Status.SOLVED, Status.NO_VALID_PATH)
RESOLUTIONS = [1e-5, 1e-4, 1e-3, 1e-2, 1.0, 250.0]


@pytest.mark.parametrize("resolution", RESOLUTIONS)
@pytest.mark.parametrize("algorithm", POLYGON_PLANNERS)
def test_the_issue_request_at_every_resolution(algorithm: str, resolution: float) -> None:
    env = GridEnv.from_rows(ISSUE_ROWS, resolution, (0.0, 0.0))
    start, goal = (3.15 * resolution, 2.9 * resolution), (0.3 * resolution, 2.7 * resolution)
    result = run(algorithm, Problem(env, start, goal), seed=1, budget=Budget(60.0))
    assert result.status in (*ANSWERS, Status.TIMEOUT)
    if algorithm == "visibility_graph":  # exact: the same optimum at every scale
        assert result.status is Status.SOLVED and result.length is not None
        unit = run(
            "visibility_graph",
            Problem(GridEnv.from_rows(ISSUE_ROWS), (3.15, 2.9), (0.3, 2.7)),
            seed=1,
        ).length
        assert unit is not None
        assert result.length == pytest.approx(unit * resolution, rel=1e-6)


def test_random_small_grids_with_pinches_never_raise() -> None:
    """60 random 7x7 grids (25 % blocked, diagonal pinches included) at 1 mm and 0.01 mm,
    random free start/goal: every polygon planner, and theta_star with compare_optimal (its
    reference is the visibility graph on the converted grid), answers without raising."""
    rng = np.random.default_rng(12)
    checked = 0
    for case in range(60):
        blocked = rng.random((7, 7)) < 0.25
        resolution = 1e-3 if case % 2 else 1e-5
        rows = ["".join("#" if b else "." for b in row) for row in blocked]
        env = GridEnv.from_rows(rows, resolution, (0.0, 0.0))
        free = np.argwhere(~blocked)
        if len(free) < 2:
            continue
        (r0, c0), (r1, c1) = free[rng.choice(len(free), 2, replace=False)]
        offset = rng.uniform(0.2, 0.8, 4)
        start = ((c0 + offset[0]) * resolution, (6 - r0 + offset[1]) * resolution)
        goal = ((c1 + offset[2]) * resolution, (6 - r1 + offset[3]) * resolution)
        problem = Problem(env, start, goal)
        for algorithm in POLYGON_PLANNERS:
            result = run(algorithm, problem, seed=case, budget=Budget(60.0))
            # the colonies may give up ("no ant reached the goal"); the exact planner may not
            allowed = ANSWERS if algorithm == "visibility_graph" else (*ANSWERS, Status.TIMEOUT)
            assert result.status in allowed, (case, algorithm)
        result = run("theta_star", problem, seed=case, compare_optimal=True, budget=Budget(60.0))
        assert result.status in ANSWERS
        if result.status is Status.SOLVED:
            assert result.optimal is not None and result.length is not None
            assert result.length >= result.optimal * (1 - 1e-9)
        checked += 1
    assert checked >= 55


def test_a_failing_reference_is_a_warning_on_the_good_result(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken(*args: object, **kwargs: object) -> float:
        raise RuntimeError("reference exploded")

    monkeypatch.setattr(runner, "optimal_length", broken)
    env = GridEnv.from_rows(["....", ".##.", "...."])
    result = run("astar", Problem(env, (0.5, 0.5), (3.5, 2.5)), compare_optimal=True)
    assert result.status is Status.SOLVED and result.length is not None
    assert result.optimal is None and result.optimality_gap is None
    assert any("reference planner failed" in w and "exploded" in w for w in result.warnings)
