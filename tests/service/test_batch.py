"""POST /v1/batch and batch jobs through the real app and pool."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from httpx import Client

from tests.service.conftest import LiveServer, make_settings

# 6 x 3, a full wall in column 3: its two sides are not connected
WALLED = {"kind": "grid", "rows": ["...#..", "...#..", "...#.."]}
ITEMS: list[dict[str, Any]] = [
    {"id": "ok", "start": [0.5, 0.5], "goal": [2.5, 2.5]},
    {"id": "occupied", "start": [0.5, 0.5], "goal": [3.5, 1.5]},
    {"id": "outside", "start": [0.5, 0.5], "goal": [10.0, 10.0]},
    {"id": "unreachable", "start": [0.5, 0.5], "goal": [5.5, 0.5]},
    {"id": "via", "start": [0.5, 0.5], "goal": [2.5, 0.5], "waypoints": [[1.5, 2.5]]},
    {"id": "tolerant", "start": [0.5, 0.5], "goal": [3.5, 0.5], "goal_tolerance": 1.0},
    {"id": "right", "start": [4.5, 0.5], "goal": [5.5, 2.5]},
]
EXPECTED = {
    "ok": "SOLVED",
    "occupied": "GOAL_OCCUPIED",
    "outside": "GOAL_OUTSIDE_MAP",
    "unreachable": "NO_VALID_PATH",
    "via": "SOLVED",
    "tolerant": "SOLVED",
    "right": "SOLVED",
}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Client]:
    db: Path = tmp_path_factory.mktemp("batch") / "jobs.sqlite3"
    settings = make_settings(db=str(db), access_log=False, max_batch_items=50)
    with LiveServer(settings) as client:
        yield client


def batch(m: Any = WALLED, items: list[dict[str, Any]] = ITEMS, **fields: Any) -> dict[str, Any]:
    return {"map": m, "algorithm": "astar", "items": items, **fields}


def check_results(api: Client, body: dict[str, Any]) -> None:
    results = body["results"]
    assert [r["id"] for r in results] == [item["id"] for item in ITEMS]
    assert {r["id"]: r["status"] for r in results} == EXPECTED
    assert body["solved"] == 4 and body["failed"] == 3
    for item, result in zip(ITEMS, results, strict=True):
        alone = api.post(
            "/v1/plan",
            json={
                "map": WALLED,
                "algorithm": "astar",
                **{k: v for k, v in item.items() if k != "id"},
            },
        )
        if result["status"] == "SOLVED":
            assert alone.status_code == 200
            assert result["path"] == alone.json()["path"]  # the same as planned alone
            assert result["length"] == alone.json()["length"]
        else:
            assert result["problem"]["code"] == alone.json()["code"] == result["status"]
            assert result["problem"]["status"] == 422 and "detail" in result["problem"]
    tolerant = next(r for r in results if r["id"] == "tolerant")
    assert tolerant["goal_reached"] is False  # snapped to the wall's face, x = 3
    assert tolerant["path"][-1] == pytest.approx([3.0, 0.5], abs=1e-6)
    via = next(r for r in results if r["id"] == "via")
    assert len(via["legs"]) == 2 and [1.5, 2.5] in via["path"]


def test_a_batch_answers_every_item_with_its_own_result_or_problem(api: Client) -> None:
    r = api.post("/v1/batch", json=batch())
    assert r.status_code == 200, r.text
    check_results(api, r.json())


def test_a_batch_on_a_registered_map(api: Client) -> None:
    map_id = api.post("/v1/maps", json=WALLED).json()["id"]
    r = api.post("/v1/batch", json=batch({"id": map_id}))
    assert r.status_code == 200, r.text
    check_results(api, r.json())
    r = api.post("/v1/batch", json=batch({"id": "0" * 32}))
    assert r.status_code == 404 and r.json()["code"] == "MAP_NOT_FOUND"


def test_an_inline_batch_map_is_not_registered(api: Client) -> None:
    rows = {"kind": "grid", "rows": ["......", "..#..."]}
    api.post("/v1/batch", json=batch(rows, ITEMS[:1]))
    map_id = api.post("/v1/maps", json=rows)
    assert map_id.status_code == 201  # new: the batch did not store it


def test_batch_limits_and_bad_bodies(api: Client) -> None:
    many = [{"id": str(i), "start": [0.5, 0.5], "goal": [2.5, 2.5]} for i in range(51)]
    r = api.post("/v1/batch", json=batch(items=many))
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED"
    assert "PLANNER_MAX_BATCH_ITEMS" in r.json()["detail"]
    r = api.post("/v1/batch", json=batch(items=[]))
    assert r.status_code == 422
    r = api.post("/v1/batch", json={**batch(), "start": [0.5, 0.5]})  # items carry the points
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "start"
    r = api.post("/v1/batch", json=batch({"kind": "grid", "rows": ["..", "..."]}))
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "map.rows.1"


def test_the_batch_deadline_times_out_items_it_overtakes(api: Client) -> None:
    items = [{"id": str(i), "start": [0.5, 0.5], "goal": [2.5, 2.5]} for i in range(40)]
    body = api.post("/v1/batch", json=batch(items=items, time_limit_s=0.001)).json()
    statuses = {r["status"] for r in body["results"]}
    assert statuses <= {"SOLVED", "TIMEOUT"} and "TIMEOUT" in statuses
    assert len(body["results"]) == 40


def test_a_batch_job_reports_per_item_progress_and_the_results(api: Client) -> None:
    r = api.post("/v1/jobs", json=batch())
    assert r.status_code == 202, r.text
    location = r.headers["location"]
    for _ in range(400):
        job = api.get(location).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.05)
    assert job["state"] == "succeeded", job
    check_results(api, job["result"])
    with api.stream("GET", location + "/events") as events:  # finished: state then result
        text = "".join(events.iter_text())
    assert "event: result" in text
    progress = []
    r = api.post("/v1/jobs", json=batch(items=ITEMS * 5))  # ids may repeat
    location = r.headers["location"]
    with api.stream("GET", location + "/events") as events:
        for line in events.iter_lines():
            if line.startswith("data:") and '"iteration"' in line and '"state"' not in line:
                progress.append(line)
    assert progress, "no per-item progress events"
    assert api.get(location).json()["result"]["solved"] == 20


def test_cancelling_a_batch_job_stops_running_items_and_skips_the_rest(api: Client) -> None:
    rows = {"kind": "grid", "rows": ["." * 30] * 30}
    items = [{"id": str(i), "start": [0.5, 0.5], "goal": [29.5, 29.5]} for i in range(6)]
    body = batch(rows, items, algorithm="aco", params={"ants": 20, "iterations": 10000})
    r = api.post("/v1/jobs", json={**body, "time_limit_s": 30})
    assert r.status_code == 202, r.text
    location = r.headers["location"]
    for _ in range(200):
        if api.get(location).json()["state"] == "running":
            break
        time.sleep(0.02)
    time.sleep(0.3)  # the first items are in the pool
    started = time.monotonic()
    assert api.post(location + "/cancel").status_code == 200
    for _ in range(400):
        job = api.get(location).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.05)
    assert job["state"] == "cancelled" and time.monotonic() - started < 10
    statuses = [r["status"] for r in job["result"]["results"]]
    assert len(statuses) == 6 and "CANCELLED" in statuses
