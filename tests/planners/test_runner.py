"""The runner's shared steps, checked with tiny fake planners registered for the test."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.params import NoParams
from planners.polygons import PolygonEnv
from planners.problem import Budget, InvalidInput, Motion, PlanResult, Problem, Status
from planners.registry import REGISTRY, PlannerSpec
from planners.runner import reachable, run


@dataclass
class Recorder:
    path: np.ndarray | None
    status: Status = Status.SOLVED
    calls: int = 0

    def __call__(self, problem: Problem, params: Any, *, rng: Any, budget: Budget) -> PlanResult:
        self.calls += 1
        return PlanResult(self.status, path=self.path)


def register(
    monkeypatch: pytest.MonkeyPatch, plan: Recorder, kind: str = "grid", complete: bool = False
) -> None:
    spec = PlannerSpec(plan, NoParams, kind, "test planner", "none", complete=complete)
    monkeypatch.setitem(REGISTRY, "fake", spec)


GRID = GridEnv.from_rows(["...", ".#.", "..."])


def test_grid_path_is_stitched_to_exact_endpoints(monkeypatch: pytest.MonkeyPatch) -> None:
    centres = GRID.cell_centers(np.array([[2, 0], [2, 1], [2, 2], [1, 2], [0, 2]]))
    register(monkeypatch, Recorder(centres))
    result = run("fake", Problem(GRID, (0.2, 0.3), (2.9, 2.9)), seed=1)
    assert result.status is Status.SOLVED
    assert result.path is not None
    # Exact ends; the first and last centres are dropped because the start sees (1.5, 0.5)
    # and (2.5, 1.5) sees the goal: no step back to a centre the next vertex is visible past.
    assert result.path.tolist() == [[0.2, 0.3], [1.5, 0.5], [2.5, 0.5], [2.5, 1.5], [2.9, 2.9]]
    assert result.length == pytest.approx(np.hypot(1.3, 0.2) + 2 + np.hypot(0.4, 1.4))
    assert result.turns == 3
    assert result.seed == 1


def test_colliding_path_is_a_bug_not_a_result(monkeypatch: pytest.MonkeyPatch) -> None:
    register(monkeypatch, Recorder(GRID.cell_centers(np.array([[2, 0], [0, 2]]))))
    with pytest.raises(RuntimeError, match="colliding path"):
        run("fake", Problem(GRID, (0.5, 0.5), (2.5, 2.5)))


def test_unreachable_is_proved_before_planning(monkeypatch: pytest.MonkeyPatch) -> None:
    plan = Recorder(None)
    register(monkeypatch, plan)
    env = GridEnv.from_rows([".#.", "#..", "..."])
    result = run("fake", Problem(env, (0.5, 2.5), (2.5, 0.5)))
    assert result.status is Status.NO_VALID_PATH and plan.calls == 0


def test_a_complete_search_is_its_own_reachability_proof(monkeypatch: pytest.MonkeyPatch) -> None:
    """No labelling before a complete search; one after it only when it was cut short."""
    env = GridEnv.from_rows([".#.", "#..", "..."])
    problem = Problem(env, (0.5, 2.5), (2.5, 0.5))
    proofs: list[object] = []

    def counting_reachable(*args: Any) -> bool:
        proofs.append(args)
        return reachable(*args)

    monkeypatch.setattr("planners.runner.reachable", counting_reachable)
    register(monkeypatch, Recorder(None, Status.NO_VALID_PATH), complete=True)
    assert run("fake", problem).status is Status.NO_VALID_PATH and not proofs
    register(monkeypatch, Recorder(None, Status.TIMEOUT), complete=True)
    result = run("fake", problem)
    assert result.status is Status.NO_VALID_PATH and len(proofs) == 1
    connected = Problem(env, (2.5, 0.5), (0.5, 0.5))
    assert run("fake", connected).status is Status.TIMEOUT and len(proofs) == 2


def test_a_diagonal_pinch_never_connects() -> None:
    """Corner cutting may pass one blocked side, never between two blocked cells that touch
    only at a corner (the shared line-of-sight rule)."""
    env = GridEnv.from_rows([".#", "#."])
    for motion in (Motion(8, False), Motion(8, True), Motion(4, False)):
        assert not reachable(env, Problem(env, (0.5, 1.5), (1.5, 0.5), motion=motion))


def test_robot_radius_inflates_before_endpoint_checks(monkeypatch: pytest.MonkeyPatch) -> None:
    register(monkeypatch, Recorder(None))
    env = GridEnv.from_rows([".....", ".....", "..#..", ".....", "....."])
    near = tuple(env.cell_centers(np.array([[2, 1]]))[0])
    assert run("fake", Problem(env, near, (4.5, 4.5), robot_radius=1.0)).status is (
        Status.START_OCCUPIED
    )
    assert run("fake", Problem(env, near, (4.5, 4.5), robot_radius=0.9)).status is Status.SOLVED


def test_polygon_parts_touching_at_a_vertex_are_connected() -> None:
    # Two squares touching at (5, 5) split nothing: free space stays connected around them.
    env = PolygonEnv.from_spec(
        [[[0, 0], [5, 0], [5, 5], [0, 5]], [[5, 5], [10, 5], [10, 10], [5, 10]]],
        bounds=[0, 0, 10, 10],
    )
    assert reachable(env, Problem(env, (7, 2), (2, 7)))
    wall = PolygonEnv.from_spec([[[4, 0], [6, 0], [6, 10], [4, 10]]], bounds=[0, 0, 10, 10])
    assert not reachable(wall, Problem(wall, (1, 1), (9, 9)))


def test_unknown_algorithm_is_invalid_planner() -> None:
    with pytest.raises(InvalidInput) as info:
        run("no_such_planner", Problem(GRID, (0.5, 0.5), (2.5, 2.5)))
    assert info.value.code == "INVALID_PLANNER"


def test_compare_optimal_reports_the_gap(monkeypatch: pytest.MonkeyPatch) -> None:
    centres = GRID.cell_centers(np.array([[2, 0], [2, 1], [2, 2], [1, 2], [0, 2]]))
    register(monkeypatch, Recorder(centres))
    result = run("fake", Problem(GRID, (0.5, 0.5), (2.5, 2.5)), compare_optimal=True)
    assert result.optimal == pytest.approx(4.0)  # A* on the 3x3 ring: four orthogonal steps
    assert result.optimality_gap == pytest.approx(0.0)
    polls = iter([False])  # cancelled right after the planner ran: no time for the optimum
    late = Budget(60.0, stop=lambda: next(polls, True))
    cut = run("fake", Problem(GRID, (0.5, 0.5), (2.5, 2.5)), compare_optimal=True, budget=late)
    assert cut.status is Status.SOLVED and cut.optimal is None
    assert "optimum not computed within the time limit" in cut.warnings
