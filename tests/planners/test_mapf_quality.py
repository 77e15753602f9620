"""Regression and statistical checks of the MAPF solvers' quality extensions (issue 15): iterated
PIBT, prioritized planning over several orders, LaCAM*'s refinement while time remains (with its
stopping rules), and the space-time A* bound for a goal held late. Fixed seeds, Moving AI maps
from ``tests/data/movingai``; timing only as a loose stop check (30 s of a 60 s budget)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planners.mapf.checker import find_conflicts
from planners.mapf.instance import MapfProblem
from planners.mapf.runner import run
from planners.mapf.spacetime import FOREVER, search
from planners.problem import Budget, Progress

DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"
SEEDS = range(6)


def movingai(name: str, k: int, scen: str = "random-1") -> MapfProblem:
    lines = (DATA / f"{name}.map").read_text().splitlines()
    h = int(lines[1].removeprefix("height "))
    blocked = np.array([[c not in ".G" for c in row] for row in lines[4 : 4 + h]])
    rows = (DATA / f"{name}-{scen}.scen").read_text().splitlines()[1:]
    fields = [r.split("\t") for r in rows if r.count("\t") == 8][:k]
    starts = np.array([(int(f[5]), int(f[4])) for f in fields])
    goals = np.array([(int(f[7]), int(f[6])) for f in fields])
    return MapfProblem(blocked, starts, goals)


def soc(name: str, p: MapfProblem, seed: int, **params: object) -> int:
    result = run(name, p, dict(params), seed=seed, budget=Budget(30))
    assert result.solved and result.paths is not None, result.message
    assert find_conflicts(p.blocked, p.starts, p.goals, result.paths) == []
    assert result.sum_of_costs is not None
    return result.sum_of_costs


@pytest.mark.parametrize("map_name", ["random-32-32-10", "room-32-32-4"])
def test_iterated_pibt_is_never_worse_and_usually_better(map_name: str) -> None:
    """Run 1 of iterated PIBT is plain PIBT with the same seed, so the best of 8 runs is never
    dearer; over six seeds it is cheaper on most."""
    p = movingai(map_name, 60)
    plain = [soc("pibt", p, s, runs=1) for s in SEEDS]
    iterated = [soc("pibt", p, s, runs=8) for s in SEEDS]
    assert all(b <= a for a, b in zip(plain, iterated, strict=True))
    assert sum(b < a for a, b in zip(plain, iterated, strict=True)) >= 4


def test_pibt_quality_on_random_32_32_10() -> None:
    """Distance-then-free-cell tie-breaking: plain PIBT (one run) with 50 agents averaged a
    suboptimality of 1.11 over ten seeds (1.21 with random ties only, before the change); the
    bound leaves room for other seeds, not for losing the tie-breaker."""
    p = movingai("random-32-32-10", 50)
    results = [run("pibt", p, {"runs": 1}, seed=s, budget=Budget(30)) for s in range(10)]
    assert all(r.solved for r in results)
    mean = float(np.mean([r.suboptimality for r in results]))
    assert mean < 1.16, mean


def test_prioritized_more_orders_are_never_worse() -> None:
    """The first order is deterministic (longest first), so trying 8 more orders and keeping
    the cheapest never loses; on 100 agents it gains a lot (2990 -> 2370, lower bound 2324, in
    the run that set this bound)."""
    p = movingai("random-32-32-10", 100)
    first = soc("prioritized", p, 0, improve_orders=0)
    best = [soc("prioritized", p, s) for s in range(3)]
    assert all(b <= first for b in best)
    lower = run("prioritized", p, seed=0, budget=Budget(30)).lower_bound
    assert lower is not None and min(best) <= 1.05 * lower < first


def test_prioritized_restarts_after_a_failed_order() -> None:
    """room-32-32-4 with 60 agents: the longest-first order fails (an agent finds no path
    around the earlier ones); a restart (the failing agent first) still finds a plan."""
    p = movingai("room-32-32-4", 60)
    result = run("prioritized", p, {"improve_orders": 0}, seed=0, budget=Budget(60))
    assert result.solved, result.message
    assert result.iterations is not None and result.iterations >= 2


def test_lacam_refines_while_time_remains_and_reports_each_plan() -> None:
    """Default lacam: the plan after refinement is at most LaCAM's first plan, every progress
    report's cost is cheaper than the one before, and the last one is the returned cost."""
    p = movingai("random-32-32-10", 80)
    first = run("lacam", p, {"refine_s": 0.0}, seed=0, budget=Budget(30))
    reports: list[Progress] = []
    result = run(
        "lacam", p, {"patience_s": 0.5}, seed=0, budget=Budget(30, progress=reports.append)
    )
    assert first.solved and result.solved
    assert first.sum_of_costs is not None and result.sum_of_costs is not None
    assert result.sum_of_costs < first.sum_of_costs
    costs = [r.best_length for r in reports if r.best_length is not None]
    assert costs[0] == first.sum_of_costs  # the first plan is reported at its true cost
    assert all(b <= a for a, b in zip(costs, costs[1:], strict=False))  # never dearer
    assert costs[-1] == result.sum_of_costs


def test_lacam_stops_refining_at_the_lower_bound() -> None:
    """Two robots whose shortest paths never meet: the first plan is optimal (cost = lower
    bound), so refinement ends at once even with no patience limit and a 60 s budget."""
    p = MapfProblem(np.zeros((6, 6), dtype=bool), np.array([(0, 0), (5, 0)]),
                    np.array([(0, 5), (5, 5)]))  # fmt: skip
    result = run("lacam", p, {"patience_s": 86_400.0}, seed=0, budget=Budget(60))
    assert result.solved and result.sum_of_costs == result.lower_bound == 10
    assert result.planning_time_ms < 30_000  # would be the whole 60 s without the bound check


def test_lacam_stops_refining_when_it_stalls() -> None:
    """The passing-bay corridor cannot reach its lower bound (8; optimum 11): with a 60 s budget
    the refinement ends after patience_s without a cheaper plan, at the optimum."""
    blocked = np.array([[c == "#" for c in row] for row in ["##.##", "....."]])
    p = MapfProblem(blocked, np.array([(1, 0), (1, 4)]), np.array([(1, 4), (1, 0)]))
    result = run("lacam", p, {"patience_s": 0.3}, seed=0, budget=Budget(60))
    assert result.solved and result.sum_of_costs == 11
    assert result.planning_time_ms < 30_000


def test_spacetime_bound_for_a_goal_held_late() -> None:
    """An open 12x12 grid whose goal is held until t = 80: the agent cannot end before t = 81,
    and with that bound in f the search goes straight there instead of expanding every cell at
    every time below it (12 * 12 * 80 = 11,520 states)."""
    size = 144
    rows = cols = 12
    nb = np.full((size, 4), -1, dtype=np.int32)
    degree = np.zeros(size, dtype=np.int32)
    for r in range(rows):
        for c in range(cols):
            v = r * cols + c
            for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                if 0 <= r + dr < rows and 0 <= c + dc < cols:
                    nb[v, degree[v]] = (r + dr) * cols + c + dc
                    degree[v] += 1
    goal = size - 1
    h = np.array([(rows - 1 - v // cols) + (cols - 1 - v % cols) for v in range(size)], np.int32)
    occupied = np.full((82, size), -1, dtype=np.int32)
    occupied[30:81, goal] = 7  # another agent sits on the goal from t = 30 to t = 80
    path, expanded = search(
        nb, degree, h, 0, goal, occupied, np.full(size, FOREVER, dtype=np.int32),
        np.empty(0, dtype=np.int64), 80, np.empty((0, 0), dtype=np.int32), 81, False, 10**6,
    )  # fmt: skip
    assert path.shape[0] == 82 and path[-1] == goal and path[0] == 0
    assert 0 < expanded < 2_000, expanded


def test_lacam_drops_free_first_ties_on_a_very_dense_instance() -> None:
    """room-32-32-4 with all 341 agents of its random-1 file (seed 0): with free-cell-first
    ties for the whole search LaCAM needed 29,380 high-level iterations (19 s); switched off
    after 1000 + 4 x the longest distance without a solution, it needs 1,918."""
    p = movingai("room-32-32-4", 341)
    result = run("lacam", p, {"refine_s": 0.0}, seed=0, budget=Budget(60))
    assert result.solved, result.message
    assert result.iterations is not None and result.iterations < 5_000
    kept = run("lacam", p, {"refine_s": 0.0, "free_first": False}, seed=0, budget=Budget(60))
    assert kept.solved and kept.iterations is not None and kept.iterations < 5_000
