"""Issue 9 through the real app and pool: ``stages`` in every result, the request-level
``refine`` stage, convergence columns that say which path they measure, quality warnings."""

from __future__ import annotations

import math
from typing import Any

import pytest
from httpx import Client

from tests.service.maps import GRID_GOAL, GRID_START, grid_request, polygon_request

# A cup open at the bottom, the start inside, the goal above its bar: the reactive agent with
# visit penalties gets out only by filling the cup (~50x the straight line).
CUP_ROWS = (
    ["...................."] * 3
    + ["....############...."]
    + ["....#..........#...."] * 5
    + ["...................."] * 11
)


def post(api: Client, body: Any) -> Any:
    r = api.post("/v1/plan", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def test_a_search_has_one_stage_equal_to_its_result(api: Client) -> None:
    result = post(api, grid_request("astar"))
    assert result["stages"] == [
        {"name": "search", "length": result["length"], "turns": result["turns"]}
    ]


def test_a_colony_lists_walk_then_smooth_and_its_history_measures_the_answer(api: Client) -> None:
    result = post(api, grid_request("aco_hybrid", params={"ants": 10, "iterations": 20}))
    stages = result["stages"]
    assert [s["name"] for s in stages] == ["walk", "smooth"]
    assert stages[0]["length"] == pytest.approx(result["raw"]["length"])
    assert stages[-1]["length"] == pytest.approx(result["length"])
    assert stages[-1]["length"] <= stages[0]["length"] + 1e-9
    history = result["convergence"]
    best, walk = history["best_length"], history["best_walk_length"]
    assert best[-1] == pytest.approx(result["length"], abs=1e-12)
    assert all(b <= w + 1e-9 for b, w in zip(best, walk, strict=True) if b is not None)
    first = best.index(min(b for b in best if b is not None)) + 1
    assert result["best_iteration"] == first


def test_refine_is_a_request_level_stage_for_any_grid_planner(api: Client) -> None:
    plain = post(api, grid_request("astar", compare_optimal=True))
    pulled = post(api, grid_request("astar", refine=True, compare_optimal=True))
    assert [s["name"] for s in pulled["stages"]] == ["search", "refine"]
    assert pulled["stages"][0]["length"] == pytest.approx(plain["length"])
    assert pulled["length"] < plain["length"] - 0.1
    assert pulled["path"][0] == GRID_START and pulled["path"][-1] == GRID_GOAL
    # With refine the yardstick is the any-angle optimum (visibility graph), which A* + refine
    # reaches on this map: one bend on each corner of the wall's top end.
    assert pulled["optimal"] < plain["optimal"]
    assert pulled["optimality_gap"] == pytest.approx(0.0, abs=1e-6)
    colony = post(api, grid_request("aco", refine=True, params={"ants": 5, "iterations": 5}))
    assert [s["name"] for s in colony["stages"]] == ["walk", "refine"]
    assert colony["convergence"]["best_length"][-1] == pytest.approx(colony["length"])


def test_refine_is_off_by_default_and_for_a_polygon_planner_keeps_the_path_valid(
    api: Client,
) -> None:
    assert "refine" not in [s["name"] for s in post(api, grid_request("aco"))["stages"]]
    body = polygon_request("visibility_graph", refine=True)
    result = post(api, body)
    assert [s["name"] for s in result["stages"]] == ["search", "refine"]
    assert result["stages"][1]["length"] == pytest.approx(result["stages"][0]["length"])


def test_a_long_path_with_compare_optimal_carries_a_warning(api: Client) -> None:
    # One ant, no heuristic and no pheromone: a random walk with backtracking.
    params = {"ants": 1, "iterations": 1, "alpha": 0.0, "beta": 0.0}
    body = {
        "map": {"kind": "grid", "rows": ["." * 12] * 12},
        "start": [0.5, 0.5],
        "goal": [11.5, 11.5],
        "algorithm": "aco",
        "params": params,
        "seed": 3,
        "compare_optimal": True,
    }
    result = post(api, body)
    assert result["optimality_gap"] > 0.5
    assert any("longer than the optimum" in w for w in result["warnings"])
    quiet = post(api, grid_request("astar", compare_optimal=True))
    assert quiet["warnings"] == []


def test_a_reactive_planner_that_wanders_carries_a_warning(api: Client) -> None:
    body = {
        "map": {"kind": "grid", "rows": CUP_ROWS},
        "start": [10.5, 10.5],
        "goal": [10.5, 18.5],
        "algorithm": "fdt_apf",
        "seed": 0,
    }
    result = post(api, body)
    assert result["length"] > 5 * math.dist(body["start"], body["goal"])
    assert any("straight-line distance" in w for w in result["warnings"])


def test_refine_applies_on_a_registered_map_too(api: Client) -> None:
    created = api.post("/v1/maps", json={"kind": "grid", "rows": grid_request()["map"]["rows"]})
    assert created.status_code in (200, 201), created.text
    body = grid_request("astar", refine=True)
    body["map"] = {"id": created.json()["id"]}
    by_id = post(api, body)
    inline = post(api, grid_request("astar", refine=True))
    assert [s["name"] for s in by_id["stages"]] == ["search", "refine"]
    assert by_id["length"] == pytest.approx(inline["length"], abs=1e-12)
