"""POST /v1/mapf and MAPF jobs through the real app and process pool."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from httpx import Client

from planners.mapf.checker import find_conflicts
from planners.mapf.registry import MAPF_REGISTRY

PROBLEM = "application/problem+json"
DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"
BAY = ["##.##", "....."]  # rows top first: the bay is above the corridor's middle


def centre(col: int, row: int, height: int) -> list[float]:
    return [col + 0.5, height - row - 0.5]


def body(rows: list[str], agents: list[tuple[tuple[int, int], tuple[int, int]]], **kw: Any) -> Any:
    """Agents as ((col, row) start, (col, row) goal), sent as cell-centre world points."""
    h = len(rows)
    return {
        "map": {"kind": "grid", "rows": rows},
        "agents": [
            {"id": f"r{i}", "start": centre(*s, h), "goal": centre(*g, h)}
            for i, (s, g) in enumerate(agents)
        ],
        "seed": 1,
        **kw,
    }


def assert_problem(r: Any, status: int, code: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM
    doc: dict[str, Any] = r.json()
    assert doc["code"] == code and doc["detail"], doc
    assert "Traceback" not in r.text
    return doc


def recheck(rows_blocked: np.ndarray, request: Any, result: Any) -> None:
    """The wire result, re-checked by the independent checker ([col, row] → (row, col))."""
    paths = [np.array(p["cells"])[:, ::-1] for p in result["paths"]]
    starts = np.array([p[0] for p in paths])
    goals = np.array([p[-1] for p in paths])
    behavior = request.get("goal_behavior", "stay")
    assert find_conflicts(rows_blocked, starts, goals, paths, goal_behavior=behavior) == []


def test_corridor_swap_with_cbs(api: Client) -> None:
    request = body(BAY, [((0, 1), (4, 1)), ((4, 1), (0, 1))], algorithm="cbs")
    r = api.post("/v1/mapf", json=request)
    assert r.status_code == 200, r.text
    result = r.json()
    assert result["status"] == "SOLVED" and result["algorithm"] == "cbs"
    assert result["sum_of_costs"] == 11 and result["makespan"] == 6
    assert result["lower_bound"] == 8 and result["suboptimality"] == pytest.approx(11 / 8)
    ids = [p["id"] for p in result["paths"]]
    assert ids == ["r0", "r1"]
    for p, agent in zip(result["paths"], request["agents"], strict=True):
        assert p["path"][0] == agent["start"] and p["path"][-1] == agent["goal"]
        assert p["cost"] == len(p["cells"]) - 1
        assert [centre(c, r_, 2) for c, r_ in p["cells"]] == p["path"]
    assert any([2, 0] in p["cells"] for p in result["paths"])  # the bay, [col, row]
    recheck(np.array([[c == "#" for c in row] for row in BAY]), request, result)
    # reservations: every (cell, t) of every path is in the table, goals held for ever
    table = {tuple(e["cell"]): e["slots"] for e in result["reservations"]}
    for p in result["paths"]:
        for t, cell in enumerate(p["cells"]):
            slots = table[tuple(cell)]
            assert any(a <= t and (b is None or t <= b) and who == p["id"] for a, b, who in slots)
        last = table[tuple(p["cells"][-1])][-1]
        assert last[1] is None and last[2] == p["id"]


def test_default_solver_is_lacam_and_listed_apart(api: Client) -> None:
    r = api.post("/v1/mapf", json=body(BAY, [((0, 1), (4, 1)), ((4, 1), (0, 1))]))
    assert r.status_code == 200, r.text
    assert r.json()["algorithm"] == "lacam"
    # refines while time remains, but stops once the plan stalls for patience_s
    assert r.json()["params"]["refine_s"] == 86_400.0 and r.json()["params"]["patience_s"] == 2.0
    catalogue = api.get("/v1/algorithms").json()
    mapf = {a["name"]: a for a in catalogue["mapf_algorithms"]}
    assert list(mapf) == list(MAPF_REGISTRY)
    assert mapf["lacam"]["default"] and mapf["cbs"]["optimal"] and mapf["lacam"]["complete"]
    assert "Sharon" in mapf["cbs"]["citation"] and "Okumura" in mapf["pibt"]["citation"]
    assert not set(mapf) & {a["name"] for a in catalogue["algorithms"]}
    assert catalogue["limits"]["max_mapf_agents"] >= 1000


def movingai_body(name: str, k: int, algorithm: str, **kw: Any) -> tuple[Any, np.ndarray]:
    lines = (DATA / f"{name}.map").read_text().splitlines()
    h = int(lines[1].removeprefix("height "))
    rows = lines[4 : 4 + h]
    scen = (DATA / f"{name}-random-1.scen").read_text().splitlines()[1 : 1 + k]
    agents = []
    for line in scen:
        f = line.split("\t")
        agents.append(((int(f[4]), int(f[5])), (int(f[6]), int(f[7]))))  # Moving AI (x, y)
    blocked = np.array([[c not in ".G" for c in row] for row in rows])
    return body(rows, agents, algorithm=algorithm, **kw), blocked


@pytest.mark.parametrize("algorithm", list(MAPF_REGISTRY))
def test_every_solver_on_a_movingai_map(api: Client, algorithm: str) -> None:
    k = {"cbs": 8, "prioritized": 30}.get(algorithm, 60)
    params = {"params": {"refine_s": 0.1}} if algorithm == "lacam" else {}
    request, blocked = movingai_body("random-32-32-10", k, algorithm, **params)
    r = api.post("/v1/mapf", json=request)
    assert r.status_code == 200, r.text
    result = r.json()
    assert len(result["paths"]) == k
    recheck(blocked, request, result)
    assert result["sum_of_costs"] >= result["lower_bound"]


@pytest.mark.parametrize(
    ("agents", "code", "field"),
    [
        ([((0, 1), (4, 1)), ((0, 0), (1, 1))], "START_OCCUPIED", "agents.1.start"),
        ([((0, 1), (4, 1)), ((1, 1), (9, 1))], "GOAL_OUTSIDE_MAP", "agents.1.goal"),
        ([((0, 1), (4, 1)), ((0, 1), (1, 1))], "VALIDATION_ERROR", "agents.1.start"),
        ([((0, 1), (4, 1)), ((1, 1), (4, 1))], "VALIDATION_ERROR", "agents.1.goal"),
    ],
)
def test_bad_robots_are_422_naming_the_agent(
    api: Client, agents: list[Any], code: str, field: str
) -> None:
    doc = assert_problem(api.post("/v1/mapf", json=body(BAY, agents)), 422, code)
    assert doc["errors"][0]["field"] == field and "Agent" in doc["detail"]


def test_bad_requests(api: Client) -> None:
    request = body(BAY, [((0, 1), (4, 1)), ((4, 1), (0, 1))])
    request["agents"][1]["id"] = "r0"
    doc = assert_problem(api.post("/v1/mapf", json=request), 422, "VALIDATION_ERROR")
    assert doc["errors"][0]["field"] == "agents.1.id"
    unknown = {**body(BAY, [((0, 1), (4, 1))]), "algorithm": "nope"}
    doc = assert_problem(api.post("/v1/mapf", json=unknown), 422, "INVALID_PLANNER")
    assert doc["errors"][0]["field"] == "algorithm" and "lacam" in doc["detail"]
    polygons = {**body(BAY, [((0, 1), (4, 1))]), "map": {"kind": "polygons",
                "bounds": [0, 0, 5, 2], "obstacles": []}}  # fmt: skip
    assert_problem(api.post("/v1/mapf", json=polygons), 422, "VALIDATION_ERROR")
    bad_param = {**body(BAY, [((0, 1), (4, 1))]), "algorithm": "cbs", "params": {"x": 1}}
    assert_problem(api.post("/v1/mapf", json=bad_param), 422, "VALIDATION_ERROR")


def test_agent_count_is_bounded_before_any_work(api: Client) -> None:
    rows = ["." * 40] * 30
    agents = [((i % 40, i // 40), (i % 40, i // 40)) for i in range(1001)]
    doc = assert_problem(api.post("/v1/mapf", json=body(rows, agents)), 422, "LIMIT_EXCEEDED")
    assert doc["errors"][0]["field"] == "agents" and "PLANNER_MAX_MAPF_AGENTS" in doc["detail"]


def test_unsolvable_and_timeout(api: Client) -> None:
    line = ["....."]
    swap = [((0, 0), (4, 0)), ((4, 0), (0, 0))]
    doc = assert_problem(api.post("/v1/mapf", json=body(line, swap)), 422, "NO_VALID_PATH")
    assert doc["planner_status"] == "NO_VALID_PATH"
    cut = body(["..#..", "..#.."], [((0, 0), (4, 0))])
    assert_problem(api.post("/v1/mapf", json=cut), 422, "NO_VALID_PATH")
    # CBS never proves the swap impossible: it runs until its time limit
    slow = body(line, swap, algorithm="cbs", time_limit_s=0.3)
    assert_problem(api.post("/v1/mapf", json=slow), 422, "TIMEOUT")


def test_mapf_job_with_progress(api: Client) -> None:
    request, blocked = movingai_body("random-32-32-10", 100, "lacam", params={"refine_s": 1.0})
    r = api.post("/v1/jobs", json=request)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    assert r.json()["algorithm"] == "lacam"
    progress = None
    costs = []  # the refinement's best cost as the job reports it
    deadline = time.monotonic() + 60
    while True:
        job = api.get(f"/v1/jobs/{job_id}").json()
        progress = job["progress"] or progress
        if progress is not None and progress["best_length"] is not None:
            costs.append(progress["best_length"])
        if job["state"] in ("succeeded", "failed", "cancelled"):
            break
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert job["state"] == "succeeded", job
    assert progress is not None and progress["iteration"] > 0
    assert costs and costs == sorted(costs, reverse=True)  # only ever cheaper
    recheck(blocked, request, job["result"])
    bad = api.post("/v1/jobs", json=body(BAY, [((0, 1), (4, 1)), ((0, 0), (1, 1))]))
    assert_problem(bad, 422, "START_OCCUPIED")


def test_registered_map_by_id(api: Client) -> None:
    r = api.post("/v1/maps", json={"kind": "grid", "rows": BAY})
    assert r.status_code in (200, 201), r.text
    map_id = r.json()["id"]
    request = body(BAY, [((0, 1), (4, 1)), ((4, 1), (0, 1))], algorithm="cbs")
    request["map"] = {"id": map_id}
    r = api.post("/v1/mapf", json=request)
    assert r.status_code == 200, r.text
    assert r.json()["sum_of_costs"] == 11
    job = api.post("/v1/jobs", json=request)
    assert job.status_code == 202, job.text
    missing = {**request, "map": {"id": "0" * 64}}
    assert_problem(api.post("/v1/mapf", json=missing), 404, "MAP_NOT_FOUND")


@pytest.mark.parametrize(
    "text",
    [
        "{",
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": []}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "a", "start": [NaN, 0],'
        ' "goal": [2.5, 0.5]}]}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "' + "x" * 65 + '",'
        ' "start": [0.5, 0.5], "goal": [2.5, 0.5]}]}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "a", "start": [0.5],'
        ' "goal": [2.5, 0.5]}]}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "a", "start": [0.5, 0.5],'
        ' "goal": [2.5, 0.5]}], "objective": "fastest"}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "a", "start": [0.5, 0.5],'
        ' "goal": [2.5, 0.5]}], "algorithm": "lacam", "params": {"refine_s": -1}}',
        '{"map": {"kind": "grid", "rows": ["..."]}, "agents": [{"id": "a", "start": [0.5, 0.5],'
        ' "goal": [2.5, 0.5]}], "time_limit_s": 100000}',
        "[1, 2]",
    ],
)
def test_malformed_bodies_are_clear_422s(api: Client, text: str) -> None:
    r = api.post("/v1/mapf", content=text, headers={"content-type": "application/json"})
    doc = assert_problem(r, 422, r.json().get("code", "?"))
    assert doc["code"] in ("VALIDATION_ERROR", "LIMIT_EXCEEDED"), doc
