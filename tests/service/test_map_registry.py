"""The map registry through the real app and pool: ids, ETags, paging, plans and jobs by id,
delete while in use, restart."""

from __future__ import annotations

import base64
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from httpx import Client

from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import GRID_GOAL, GRID_ROWS, GRID_START, POLYGON_MAP, grid_request
from tests.service.test_map_kinds import movingai, occupancy_grid, ros_map

ROWS_MAP = {"kind": "grid", "rows": GRID_ROWS}
CELLS_MAP = {"kind": "grid", "cells": [[int(c == "#") for c in row] for row in GRID_ROWS]}
LONG_ROWS = [("." * 2 + "#" * 26 + "." * 2) if r % 6 == 3 else "." * 30 for r in range(30)]


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("maps") / "jobs.sqlite3"


@pytest.fixture(scope="module")
def api(db: Path) -> Iterator[Client]:
    with LiveServer(make_settings(db=str(db), access_log=False)) as client:
        yield client


def register(api: Client, m: dict[str, Any]) -> Any:
    r = api.post("/v1/maps", json=m)
    assert r.status_code in (200, 201), r.text
    return r


def test_register_answers_201_then_200_with_location_and_etag(api: Client) -> None:
    m = {"kind": "grid", "rows": ["..#", "...", "#.."], "resolution": 0.5, "origin": [1, 2]}
    first = register(api, m)
    assert first.status_code == 201
    body = first.json()
    assert set(body) == {
        "id",
        "kind",
        "width",
        "height",
        "resolution",
        "origin",
        "bytes",
        "created_at",
    }
    assert (body["kind"], body["width"], body["height"]) == ("grid", 3, 3)
    assert body["resolution"] == 0.5 and body["origin"] == [1.0, 2.0]
    assert first.headers["location"] == f"/v1/maps/{body['id']}"
    assert first.headers["etag"] == f'"{body["id"]}"'
    again = register(api, m)
    assert again.status_code == 200 and again.json() == body


def test_the_same_cells_in_any_form_get_the_same_id(api: Client) -> None:
    forms = [ROWS_MAP, CELLS_MAP, movingai(), occupancy_grid(), ros_map(), ros_map(negate=1)]
    ids = {register(api, m).json()["id"] for m in forms}
    assert len(ids) == 1
    other = register(api, {"kind": "grid", "rows": GRID_ROWS, "resolution": 0.5}).json()["id"]
    assert other not in ids  # the same cells at another scale are another map


def test_the_same_polygons_in_any_order_get_the_same_id(api: Client) -> None:
    square = [[3, 3], [7, 3], [7, 7], [3, 7]]
    triangle = [[1, 1], [2, 1], [1.5, 2]]
    a = {"kind": "polygons", "bounds": [0, 0, 10, 10], "obstacles": [square, triangle]}
    shifted = square[2:] + square[:2]
    b = {
        "kind": "polygons",
        "bounds": [0.0, 0.0, 10.0, 10.0],
        "obstacles": [triangle[::-1] + [triangle[-1]], shifted[::-1]],  # closed, clockwise
    }
    first, second = register(api, a).json(), register(api, b).json()
    assert first["id"] == second["id"]
    assert first["bounds"] == [0, 0, 10, 10] and first["obstacles"] == 2


def test_get_answers_the_normalised_map_which_re_registers_to_itself(api: Client) -> None:
    body = register(api, occupancy_grid()).json()
    r = api.get(f"/v1/maps/{body['id']}")
    assert r.status_code == 200 and r.headers["etag"] == f'"{body["id"]}"'
    doc = r.json()
    assert doc == {
        "kind": "grid",
        "resolution": 1.0,
        "origin": [0.0, 0.0],
        "rows": [row.replace("#", "@") for row in GRID_ROWS],
    }
    assert register(api, doc).json()["id"] == body["id"]
    polygons = register(api, POLYGON_MAP).json()
    assert register(api, api.get(f"/v1/maps/{polygons['id']}").json()).json() == polygons


def test_if_none_match_is_304(api: Client) -> None:
    map_id = register(api, ROWS_MAP).json()["id"]
    tag = f'"{map_id}"'
    r = api.get(f"/v1/maps/{map_id}", headers={"If-None-Match": tag})
    assert r.status_code == 304 and r.content == b"" and r.headers["etag"] == tag
    r = api.get(f"/v1/maps/{map_id}", headers={"If-None-Match": '"other", ' + tag})
    assert r.status_code == 304
    assert api.get(f"/v1/maps/{map_id}", headers={"If-None-Match": '"other"'}).status_code == 200


def test_list_is_paged_newest_first(api: Client) -> None:
    ids = [register(api, {"kind": "grid", "rows": ["." * (k + 7)]}).json()["id"] for k in range(3)]
    page = api.get("/v1/maps", params={"limit": 2}).json()
    assert [m["id"] for m in page["items"]] == ids[::-1][:2]
    assert "rows" not in page["items"][0] and page["items"][0]["bytes"] > 0
    rest = api.get("/v1/maps", params={"limit": 2, "cursor": page["next_cursor"]}).json()
    assert rest["items"][0]["id"] == ids[0]


def test_plans_and_jobs_on_a_registered_map_equal_the_inline_ones(api: Client) -> None:
    map_id = register(api, ROWS_MAP).json()["id"]
    inline = api.post("/v1/plan", json=grid_request()).json()
    for _ in range(3):  # the first plans fill each worker's cache, the next ones use it
        by_id = api.post("/v1/plan", json={**grid_request(), "map": {"id": map_id}})
        assert by_id.status_code == 200, by_id.text
        assert by_id.json()["path"] == inline["path"]
    radius = api.post("/v1/plan", json={**grid_request(robot_radius=0.3), "map": {"id": map_id}})
    assert radius.json()["path"][0] == GRID_START and radius.json()["path"][-1] == GRID_GOAL
    theta = api.post(
        "/v1/plan", json={**grid_request("visibility_graph"), "map": {"id": map_id}}
    ).json()
    assert theta["length"] <= inline["length"]
    job = api.post("/v1/jobs", json={**grid_request(), "map": {"id": map_id}})
    assert job.status_code == 202, job.text
    assert job.json()["algorithm"] == "astar"
    for _ in range(200):
        state = api.get(job.headers["location"]).json()
        if state["state"] == "succeeded":
            break
        time.sleep(0.05)
    assert state["result"]["path"] == inline["path"]


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("POST", "/v1/plan", {**grid_request(), "map": {"id": "f" * 32}}),
        ("POST", "/v1/jobs", {**grid_request(), "map": {"id": "nope"}}),
        ("GET", "/v1/maps/" + "0" * 32, None),
        ("DELETE", "/v1/maps/" + "0" * 32, None),
        ("GET", "/v1/maps/" + "x" * 300, None),
    ],
)
def test_an_unknown_id_is_404_map_not_found(
    api: Client, method: str, path: str, body: dict[str, Any] | None
) -> None:
    r = api.request(method, path, json=body)
    assert r.status_code == 404 and r.json()["code"] == "MAP_NOT_FOUND", r.text


def test_a_map_in_use_by_a_live_job_cannot_be_deleted(api: Client) -> None:
    map_id = register(api, {"kind": "grid", "rows": LONG_ROWS}).json()["id"]
    job = api.post(
        "/v1/jobs",
        json={
            "map": {"id": map_id},
            "start": [0.5, 29.5],
            "goal": [29.5, 0.5],
            "algorithm": "aco",
            "params": {"ants": 20, "iterations": 10000},
            "time_limit_s": 20,
        },
    )
    assert job.status_code == 202, job.text
    r = api.delete(f"/v1/maps/{map_id}")
    assert r.status_code == 409 and r.json()["code"] == "MAP_IN_USE"
    assert api.post(job.headers["location"] + "/cancel").status_code == 200
    for _ in range(200):
        if api.get(job.headers["location"]).json()["state"] == "cancelled":
            break
        time.sleep(0.05)
    assert api.delete(f"/v1/maps/{map_id}").status_code == 204
    assert api.get(f"/v1/maps/{map_id}").json()["code"] == "MAP_NOT_FOUND"
    r = api.post("/v1/plan", json={**grid_request(), "map": {"id": map_id}})
    assert r.status_code == 404


def test_invalid_maps_are_not_registered(api: Client) -> None:
    r = api.post("/v1/maps", json={"kind": "grid", "rows": ["..", "..."]})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "rows.1"
    r = api.post("/v1/maps", json={"id": "abc"})  # a reference is not a map's content
    assert r.status_code == 422
    big = {"kind": "grid", "rows": ["." * 200] * 200}  # limit: 10 000 cells
    r = api.post("/v1/maps", json=big)
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED"
    pixels = np.zeros((2, 2), dtype=np.uint8)
    pgm = base64.b64encode(b"P5\n2 2\n255\n" + pixels.tobytes()).decode()
    rotated = {"kind": "ros_map", "yaml": "resolution: 1\norigin: [0, 0, 0.1]", "image": pgm}
    assert api.post("/v1/maps", json=rotated).status_code == 422


def test_maps_survive_a_restart(tmp_path: Path) -> None:
    settings = make_settings(db=str(tmp_path / "jobs.sqlite3"), access_log=False)
    with LiveServer(settings) as client:
        map_id = register(client, ROWS_MAP).json()["id"]
    with LiveServer(settings) as client:
        assert client.get(f"/v1/maps/{map_id}").status_code == 200
        r = client.post("/v1/plan", json={**grid_request(), "map": {"id": map_id}})
        assert r.status_code == 200 and r.json()["path"][-1] == GRID_GOAL
        assert register(client, CELLS_MAP).status_code == 200
