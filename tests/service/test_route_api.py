"""Goal tolerance, waypoints, poses and the nav_path / vda5050 outputs through the real app and
pool (POST /v1/plan and a job)."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from httpx import Client

from tests.service.maps import GRID_GOAL, GRID_START, grid_request, polygon_request

PROBLEM = "application/problem+json"


def plan(api: Client, body: dict[str, Any]) -> Any:
    return api.post("/v1/plan", json=body)


def test_every_result_carries_poses_with_the_goal_yaw_last(api: Client) -> None:
    r = plan(api, grid_request(start=[*GRID_START, 0.25], goal=[*GRID_GOAL, -1.0]))
    assert r.status_code == 200, r.text
    result = r.json()
    poses, path = result["poses"], result["path"]
    assert [p[:2] for p in poses] == path
    assert poses[-1][2] == -1.0
    for (x0, y0, yaw), (x1, y1, _) in zip(poses, poses[1:], strict=False):
        assert yaw == pytest.approx(math.atan2(y1 - y0, x1 - x0))
    assert result["goal_reached"] is True and result["goal_distance"] == 0.0
    assert result["legs"] == [
        {
            "start": GRID_START,
            "goal": GRID_GOAL,
            "length": result["length"],
            "turns": result["turns"],
        }
    ]
    plain = plan(api, grid_request()).json()
    assert plain["poses"][-1][2] == pytest.approx(poses[-2][2])  # last segment's heading


def test_nav_path_and_vda5050_outputs(api: Client) -> None:
    body = grid_request(output=["nav_path", "vda5050"], pose_spacing=0.5, frame_id="hall_1")
    r = plan(api, body)
    assert r.status_code == 200, r.text
    result = r.json()
    nav = result["nav_path"]
    assert nav["header"]["frame_id"] == "hall_1"
    points = [(p["pose"]["position"]["x"], p["pose"]["position"]["y"]) for p in nav["poses"]]
    assert points[0] == tuple(GRID_START) and points[-1] == tuple(GRID_GOAL)
    assert max(math.dist(a, b) for a, b in zip(points, points[1:], strict=False)) <= 0.5 + 1e-9
    for p in nav["poses"]:
        q = p["pose"]["orientation"]
        assert q["x"] == 0 and q["y"] == 0
        assert math.hypot(q["z"], q["w"]) == pytest.approx(1.0)
    order = result["vda5050"]
    assert [n["sequenceId"] for n in order["nodes"]] == list(range(0, 2 * len(result["path"]), 2))
    assert [e["sequenceId"] for e in order["edges"]] == list(
        range(1, 2 * len(result["path"]) - 1, 2)
    )
    assert {n["nodePosition"]["mapId"] for n in order["nodes"]} == {"hall_1"}
    assert sum(e["length"] for e in order["edges"]) == pytest.approx(result["length"])


def test_goal_tolerance_snaps_and_beyond_it_the_old_code(api: Client) -> None:
    goal = [3.5, 0.5]  # in the wall of the test grid
    r = plan(api, grid_request(goal=goal, goal_tolerance=0.6))
    assert r.status_code == 200, r.text
    result = r.json()
    assert result["goal_reached"] is False
    assert result["goal_distance"] == pytest.approx(0.5, abs=1e-8)
    assert result["path"][-1] == pytest.approx([3.0, 0.5], abs=1e-8)
    r = plan(api, grid_request(goal=goal, goal_tolerance=0.4))
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    assert r.json()["code"] == "GOAL_OCCUPIED" and "0.4" in r.json()["detail"]
    r = plan(api, polygon_request(goal=[5.0, 3.5], goal_tolerance=1.0))
    assert r.status_code == 200 and r.json()["goal_distance"] == pytest.approx(0.5, abs=1e-5)


def test_waypoints_make_legs(api: Client) -> None:
    r = plan(api, grid_request(waypoints=[[2.5, 5.5], [5.5, 5.5]]))
    assert r.status_code == 200, r.text
    result = r.json()
    assert [leg["goal"] for leg in result["legs"]] == [[2.5, 5.5], [5.5, 5.5], GRID_GOAL]
    assert sum(leg["length"] for leg in result["legs"]) == pytest.approx(result["length"])
    assert [2.5, 5.5] in result["path"] and [5.5, 5.5] in result["path"]


def test_bad_waypoints_are_problems_naming_the_index(api: Client) -> None:
    r = plan(api, grid_request(waypoints=[[0.5, 5.5], [3.5, 2.5]]))
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    doc = r.json()
    assert doc["code"] == "GOAL_OCCUPIED" and doc["detail"].startswith("Waypoint 1")
    assert doc["extras"]["waypoint"] == 1
    r = plan(api, grid_request(waypoints=[[0.5, 0.5]] * 33))
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED"
    assert "PLANNER_MAX_WAYPOINTS" in r.json()["detail"]
    r = plan(api, grid_request(output=["gpx"]))
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR"
    r = plan(api, grid_request(output=["nav_path"], pose_spacing=1e-6))
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED"
    assert r.json()["errors"][0]["field"] == "pose_spacing"


def test_a_job_with_waypoints_and_tolerance(api: Client) -> None:
    body = grid_request(waypoints=[[2.5, 5.5]], goal=[3.5, 0.5], goal_tolerance=1.0)
    r = api.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    url = r.headers["location"]
    deadline = time.monotonic() + 30
    while (job := api.get(url).json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert job["state"] == "succeeded", job
    result = job["result"]
    assert len(result["legs"]) == 2 and result["goal_reached"] is False
    assert len(result["poses"]) == len(result["path"])
