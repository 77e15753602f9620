"""POST /v1/plan, GET /v1/algorithms, health and docs through the real app and process pool."""

from __future__ import annotations

import json
import math
import threading
from typing import Any

import pytest
from httpx import Client

from planners.params import as_dict
from planners.registry import REGISTRY
from tests.service.conftest import TEST_LIMITS
from tests.service.maps import (
    GRID_GOAL,
    GRID_ROWS,
    GRID_START,
    POLYGON_GOAL,
    POLYGON_START,
    grid_request,
    polygon_request,
)

PROBLEM = "application/problem+json"


def post(api: Client, body: Any) -> Any:
    return api.post("/v1/plan", json=body)


def assert_problem(response: Any, status: int, code: str) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM
    doc = response.json()
    assert doc["status"] == status and doc["code"] == code
    assert doc["type"].startswith("https://") and doc["title"] and doc["detail"]
    assert "Traceback" not in response.text
    return doc


def raw_post(api: Client, text: str) -> Any:
    return api.post("/v1/plan", content=text, headers={"content-type": "application/json"})


# -- happy paths ---------------------------------------------------------------------------
def test_astar_exact_path_on_the_grid(api: Client) -> None:
    r = post(api, grid_request("astar"))
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json"
    result = r.json()
    assert result["status"] == "SOLVED"
    assert result["path"][0] == GRID_START and result["path"][-1] == GRID_GOAL
    assert result["length"] == pytest.approx(9 + 3 * math.sqrt(2), abs=1e-9)
    assert result["cells"][0] == [5, 0] and result["cells"][-1] == [5, 5]
    assert result["seed"] == 1
    assert result["params"] == {"heuristic_weight": 1.0}
    assert result["planning_time_ms"] > 0


@pytest.mark.parametrize("name", list(REGISTRY))
@pytest.mark.parametrize("kind", ["grid", "polygons"])
def test_every_planner_plans_on_both_map_kinds(api: Client, name: str, kind: str) -> None:
    body = grid_request(name) if kind == "grid" else polygon_request(name)
    start, goal = (GRID_START, GRID_GOAL) if kind == "grid" else (POLYGON_START, POLYGON_GOAL)
    r = post(api, body)
    if REGISTRY[name].reactive and r.status_code == 422:
        doc = assert_problem(r, 422, "LOCAL_MINIMUM")  # an honest failure still has its path
        assert doc["path"][0] == start
        return
    assert r.status_code == 200, r.text
    result = r.json()
    path = result["path"]
    assert path[0] == pytest.approx(start) and path[-1] == pytest.approx(goal)
    assert result["length"] >= math.dist(start, goal) - 1e-9
    assert result["params"] == as_dict(REGISTRY[name].params())
    assert result["seed"] == 1
    if result["convergence"] is not None:
        columns = result["convergence"]
        assert len(columns["iteration"]) == result["iterations"] == len(columns["best_length"])


def test_same_seed_same_answer(api: Client) -> None:
    stochastic = [n for n, s in REGISTRY.items() if s.stochastic]
    if not stochastic:
        pytest.skip("no stochastic planner registered yet")
    body = polygon_request(stochastic[0], params={"iterations": 5})
    first, second = post(api, body).json(), post(api, body).json()
    assert first["path"] == second["path"]
    assert first["convergence"]["best_length"] == second["convergence"]["best_length"]


def test_compare_optimal_reports_the_gap(api: Client) -> None:
    result = post(api, grid_request("astar", compare_optimal=True)).json()
    assert result["optimal"] == pytest.approx(result["length"])
    assert result["optimality_gap"] == pytest.approx(0.0, abs=1e-12)


def test_cells_encoding_equals_rows(api: Client) -> None:
    cells = [[1 if ch == "#" else 0 for ch in row] for row in GRID_ROWS]
    body = grid_request("astar")
    body["map"] = {"kind": "grid", "cells": cells}
    assert post(api, body).json()["path"] == post(api, grid_request("astar")).json()["path"]


def test_resolution_and_origin_place_the_grid(api: Client) -> None:
    body = grid_request("astar", start=[10.25, 20.25], goal=[12.75, 20.25])
    body["map"] = {"kind": "grid", "rows": GRID_ROWS, "resolution": 0.5, "origin": [10, 20]}
    result = post(api, body).json()
    assert result["length"] == pytest.approx((9 + 3 * math.sqrt(2)) / 2, abs=1e-9)


# -- bad requests: (description, body or raw JSON text, status, code, field) -----------------
def _grid(**map_fields: Any) -> dict[str, Any]:
    body = grid_request("astar")
    body["map"] = {"kind": "grid", **map_fields}
    return body


def _polygons(obstacles: list[Any], **fields: Any) -> dict[str, Any]:
    body = polygon_request("visibility_graph", **fields)
    body["map"] = {"kind": "polygons", "bounds": [0, 0, 10, 10], "obstacles": obstacles}
    return body


BOWTIE = [[5, 5], [6, 6], [6, 5], [5, 6]]
SQUARE = [[3, 3], [4, 3], [4, 4], [3, 4]]
WALLED = ["..#..", "..#..", "..#.."]  # goal side cut off
BAD_REQUESTS: list[tuple[str, Any, int, str, str | None]] = [
    ("malformed JSON", '{"map": {"kind": "grid",', 422, "VALIDATION_ERROR", None),
    ("not an object", "[1, 2, 3]", 422, "VALIDATION_ERROR", None),
    ("empty body", "", 422, "VALIDATION_ERROR", None),
    (
        "NaN",
        json.dumps(grid_request("astar")).replace("[0.5, 0.5]", "[NaN, 0.5]"),
        422,
        "VALIDATION_ERROR",
        "start.0",
    ),
    (
        "Infinity",
        json.dumps(grid_request("astar", params={"heuristic_weight": 1.5})).replace(
            "1.5", "Infinity"
        ),
        422,
        "VALIDATION_ERROR",
        "params.heuristic_weight",
    ),
    ("wrong type", grid_request("astar", start="here"), 422, "VALIDATION_ERROR", "start"),
    ("wrong type in map", _grid(rows=[1, 2]), 422, "VALIDATION_ERROR", "map.rows.0"),
    ("ragged rows", _grid(rows=["....", "..", "...."]), 422, "VALIDATION_ERROR", "map.rows.1"),
    ("unknown character", _grid(rows=["....", ".x.."]), 422, "VALIDATION_ERROR", "map.rows.1"),
    ("bad cell value", _grid(cells=[[0, 2], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0"),
    ("empty map", _grid(rows=[]), 422, "VALIDATION_ERROR", "map.rows"),
    ("rows and cells", _grid(rows=[".."], cells=[[0, 0]]), 422, "VALIDATION_ERROR", "map"),
    (
        "missing map kind",
        {**grid_request(), "map": {"rows": [".."]}},
        422,
        "VALIDATION_ERROR",
        "map.kind",
    ),
    (
        "unknown map kind",
        {**grid_request(), "map": {"kind": "mesh"}},
        422,
        "VALIDATION_ERROR",
        "map.kind",
    ),
    (
        "self-intersecting polygon",
        _polygons([SQUARE, BOWTIE]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.1",
    ),
    (
        "empty bounds",
        {**_polygons([]), "map": {"kind": "polygons", "bounds": [0, 0, 0, 5]}},
        422,
        "VALIDATION_ERROR",
        "map.bounds",
    ),
    ("start outside", grid_request(start=[-1.0, 0.5]), 422, "START_OUTSIDE_MAP", "start"),
    ("goal outside", grid_request(goal=[0.5, 99.0]), 422, "GOAL_OUTSIDE_MAP", "goal"),
    ("start in obstacle", grid_request(start=[3.5, 0.5]), 422, "START_OCCUPIED", "start"),
    ("goal in obstacle", grid_request(goal=[3.5, 2.5]), 422, "GOAL_OCCUPIED", "goal"),
    (
        "start in polygon",
        _polygons([SQUARE], start=[3.5, 3.5]),
        422,
        "START_OCCUPIED",
        "start",
    ),
    (
        "goal unreachable",
        {**_grid(rows=WALLED), "start": [0.5, 0.5], "goal": [4.5, 0.5]},
        422,
        "NO_VALID_PATH",
        None,
    ),
    ("grid over the cell limit", _grid(rows=["." * 101] * 100), 422, "LIMIT_EXCEEDED", "map.rows"),
    ("too many polygons", _polygons([SQUARE] * 21), 422, "LIMIT_EXCEEDED", "map.obstacles"),
    (
        "too many vertices",
        _polygons([[[5 + math.cos(t / 10), 5 + math.sin(t / 10)] for t in range(63)]]),
        422,
        "LIMIT_EXCEEDED",
        "map.obstacles.0",
    ),
    (
        "raster over the cell limit",
        polygon_request("astar", raster_resolution=0.01),
        422,
        "LIMIT_EXCEEDED",
        "raster_resolution",
    ),
    (
        "time limit over the cap",
        grid_request(time_limit_s=21),
        422,
        "LIMIT_EXCEEDED",
        "time_limit_s",
    ),
    ("unknown algorithm", grid_request("quantum_annealing"), 422, "INVALID_PLANNER", "algorithm"),
    ("algorithm not a string", grid_request(7), 422, "INVALID_PLANNER", "algorithm"),
    (
        "missing algorithm",
        {k: v for k, v in grid_request().items() if k != "algorithm"},
        422,
        "VALIDATION_ERROR",
        "algorithm",
    ),
    (
        "unknown parameter",
        grid_request(params={"heuristic_weight": 1, "turbo": True}),
        422,
        "VALIDATION_ERROR",
        "params.turbo",
    ),
    (
        "parameter out of range",
        grid_request(params={"heuristic_weight": 0.5}),
        422,
        "VALIDATION_ERROR",
        "params.heuristic_weight",
    ),
    (
        "parameter wrong type",
        grid_request(params={"heuristic_weight": "big"}),
        422,
        "VALIDATION_ERROR",
        "params.heuristic_weight",
    ),
    ("unknown top-level field", grid_request(colour="red"), 422, "VALIDATION_ERROR", "colour"),
    (
        "negative robot radius",
        grid_request(robot_radius=-1),
        422,
        "VALIDATION_ERROR",
        "robot_radius",
    ),
    ("bad connectivity", grid_request(connectivity=6), 422, "VALIDATION_ERROR", "connectivity"),
    ("negative seed", grid_request(seed=-3), 422, "VALIDATION_ERROR", "seed"),
    ("zero time limit", grid_request(time_limit_s=0), 422, "VALIDATION_ERROR", "time_limit_s"),
    ("robot too big", _polygons([], robot_radius=6), 422, "VALIDATION_ERROR", "robot_radius"),
    ("no time to plan", grid_request(time_limit_s=1e-9), 422, "TIMEOUT", None),
    # -- hostile clients (each was a 500, a coercion or a wrong code) --------------------
    ("deeply nested JSON", "[" * 100_000 + "]" * 100_000, 422, "VALIDATION_ERROR", None),
    (
        "nested JSON inside the map",
        json.dumps(grid_request()).replace(
            '"rows"', '"x": ' + "[" * 50_000 + "]" * 50_000 + ', "rows"'
        ),
        422,
        "VALIDATION_ERROR",
        None,
    ),
    (
        "integer literal of 400 digits",
        json.dumps(grid_request()).replace("[0.5, 0.5]", "[1" + "0" * 400 + ", 0.5]"),
        422,
        "VALIDATION_ERROR",
        "start.0",
    ),
    ("coordinate 1e308", grid_request(start=[1e308, 0.5]), 422, "VALIDATION_ERROR", "start.0"),
    (
        "coordinate as a string",
        grid_request(start=["0.5", 0.5]),
        422,
        "VALIDATION_ERROR",
        "start.0",
    ),
    (
        "point with 4 coordinates (x, y, yaw at most)",
        grid_request(start=[0.5, 0.5, 0, 0]),
        422,
        "VALIDATION_ERROR",
        "start",
    ),
    (
        "vertex with 3 coordinates",
        _polygons([[[3, 3, 0], [4, 3], [4, 4]]]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0.0",
    ),
    (
        "vertex as strings",
        _polygons([[["3", 3], [4, 3], [4, 4]]]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0.0.0",
    ),
    ("huge cell value", _grid(cells=[[0, 10**30], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0"),
    ("boolean cell", _grid(cells=[[0, True], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0.1"),
    ("fractional cell", _grid(cells=[[0, 0.5], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0.1"),
    ("float cell 1.0", _grid(cells=[[0, 1.0], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0.1"),
    ("string cell", _grid(cells=[[0, "1"], [0, 0]]), 422, "VALIDATION_ERROR", "map.cells.0.1"),
    (
        "resolution as a string",
        _grid(rows=[".."], resolution="1"),
        422,
        "VALIDATION_ERROR",
        "map.resolution",
    ),
    (
        "negative resolution",
        _grid(rows=[".."], resolution=-1),
        422,
        "VALIDATION_ERROR",
        "map.resolution",
    ),
    ("float seed", grid_request(seed=1.0), 422, "VALIDATION_ERROR", "seed"),
    ("boolean seed", grid_request(seed=True), 422, "VALIDATION_ERROR", "seed"),
    ("string seed", grid_request(seed="5"), 422, "VALIDATION_ERROR", "seed"),
    ("seed 2**70", grid_request(seed=2**70), 422, "VALIDATION_ERROR", "seed"),
    (
        "boolean time limit",
        grid_request(time_limit_s=True),
        422,
        "VALIDATION_ERROR",
        "time_limit_s",
    ),
    ("negative time limit", grid_request(time_limit_s=-1), 422, "VALIDATION_ERROR", "time_limit_s"),
    ("float connectivity", grid_request(connectivity=8.0), 422, "VALIDATION_ERROR", "connectivity"),
    (
        "boolean connectivity",
        grid_request(connectivity=True),
        422,
        "VALIDATION_ERROR",
        "connectivity",
    ),
    (
        "string switch",
        grid_request(compare_optimal="yes"),
        422,
        "VALIDATION_ERROR",
        "compare_optimal",
    ),
    ("integer switch", grid_request(compare_optimal=1), 422, "VALIDATION_ERROR", "compare_optimal"),
    (
        "float integer parameter",
        grid_request("aco", params={"ants": 5.0}),
        422,
        "VALIDATION_ERROR",
        "params.ants",
    ),
    (
        "integer boolean parameter",
        grid_request("aco", params={"smooth": 1}),
        422,
        "VALIDATION_ERROR",
        "params.smooth",
    ),
    (
        "string float parameter",
        grid_request("aco", params={"alpha": "1"}),
        422,
        "VALIDATION_ERROR",
        "params.alpha",
    ),
    ("algorithm null", grid_request(None), 422, "INVALID_PLANNER", "algorithm"),
    ("algorithm list", grid_request(["astar"]), 422, "INVALID_PLANNER", "algorithm"),
    ("params null", grid_request(params=None), 422, "VALIDATION_ERROR", "params"),
    ("map null", grid_request(map=None), 422, "VALIDATION_ERROR", "map"),
    ("neither rows nor cells", _grid(), 422, "VALIDATION_ERROR", "map"),
    ("rows of length 0", _grid(rows=["", ""]), 422, "VALIDATION_ERROR", "map.rows"),
    ("NUL in a row", _grid(rows=["..\x00.", "...."]), 422, "VALIDATION_ERROR", "map.rows.0"),
    (
        "emoji in a row",
        _grid(rows=["..\U0001f600.", "...."]),
        422,
        "VALIDATION_ERROR",
        "map.rows.0",
    ),
    (
        "polygon of 2 points",
        _polygons([[[1, 1], [2, 2]]]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0",
    ),
    (
        "polygon of one repeated point",
        _polygons([[[3, 3], [3, 3], [3, 3], [3, 3]]]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0",
    ),
    (
        "collinear polygon",
        _polygons([[[1, 1], [2, 2], [3, 3]]]),
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0",
    ),
    (
        "reversed bounds",
        {**_polygons([]), "map": {"kind": "polygons", "bounds": [10, 10, 0, 0]}},
        422,
        "VALIDATION_ERROR",
        "map.bounds",
    ),
    (
        "obstacle covering the map",
        _polygons([[[-1, -1], [11, -1], [11, 11], [-1, 11]]]),
        422,
        "START_OCCUPIED",
        "start",
    ),
    ("robot bigger than the grid", grid_request(robot_radius=1e6), 422, "START_OCCUPIED", "start"),
    (
        "robot bigger than the grid, any-angle",
        grid_request("theta_star", robot_radius=100),
        422,
        "START_OCCUPIED",
        "start",
    ),
    (
        "robot bigger than the polygon map",
        _polygons([], robot_radius=1e6),
        422,
        "VALIDATION_ERROR",
        "robot_radius",
    ),
    (
        "raster resolution 1e-300",
        polygon_request("astar", raster_resolution=1e-300),
        422,
        "LIMIT_EXCEEDED",
        "raster_resolution",
    ),
    (
        "raster resolution 5e-324 (cells overflow to infinity)",
        polygon_request("astar", raster_resolution=5e-324),
        422,
        "LIMIT_EXCEEDED",
        "raster_resolution",
    ),
    (
        "obstacle thinner than the collision tolerance of a 2e9 m map",
        {
            **_polygons([]),
            "map": {"kind": "polygons", "bounds": [-1e9, -1e9, 1e9, 1e9], "obstacles": [SQUARE]},
        },
        422,
        "VALIDATION_ERROR",
        "map.obstacles.0",
    ),
    (
        "obstacle far smaller than a raster cell (was dropped, then a 500)",
        {
            **polygon_request("astar", raster_resolution=None),
            "map": {
                "kind": "polygons",
                "bounds": [-1e9, -1e9, 1e9, 1e9],
                "obstacles": [[[-10, -10], [10, -10], [10, 10], [-10, 10]]],
            },
            "start": [-2e5, -2e5],
            "goal": [2e5, 2e5],
        },
        422,
        "START_OCCUPIED",
        "start",
    ),
    (
        "ants x iterations over the limit",
        grid_request("aco", params={"ants": 1000, "iterations": 10_000}),
        422,
        "LIMIT_EXCEEDED",
        "params.ants",
    ),
    (
        "unknown algorithm of 100 000 characters",
        grid_request("a" * 100_000),
        422,
        "INVALID_PLANNER",
        "algorithm",
    ),
]


@pytest.mark.parametrize(
    ("body", "status", "code", "field"),
    [case[1:] for case in BAD_REQUESTS],
    ids=[case[0] for case in BAD_REQUESTS],
)
def test_bad_request(api: Client, body: Any, status: int, code: str, field: str | None) -> None:
    r = raw_post(api, body) if isinstance(body, str) else post(api, body)
    doc = assert_problem(r, status, code)
    if field is not None:
        fields = [e["field"] for e in doc["errors"]]
        assert field in fields, doc
        entry = doc["errors"][fields.index(field)]
        assert entry["pointer"] == "#/" + field.replace(".", "/")
        assert entry["message"]


# Rejected before a job exists, with the same problem, by POST /v1/jobs (the same parser); the
# other cases are checked by the planner in its worker and end as failed jobs there.
IN_THE_WORKER = {
    "robot too big",
    "robot bigger than the polygon map",
    "time limit over the cap",  # a job's cap is larger
    "raster over the cell limit",
    "raster resolution 1e-300",
    "raster resolution 5e-324 (cells overflow to infinity)",
}
BEFORE_A_JOB = [
    case
    for case in BAD_REQUESTS
    if case[3] in ("VALIDATION_ERROR", "LIMIT_EXCEEDED", "INVALID_PLANNER")
    and case[0] not in IN_THE_WORKER
]


@pytest.mark.parametrize(
    ("body", "status", "code", "field"),
    [case[1:] for case in BEFORE_A_JOB],
    ids=[case[0] for case in BEFORE_A_JOB],
)
def test_bad_job_request(api: Client, body: Any, status: int, code: str, field: str | None) -> None:
    if isinstance(body, str):
        headers = {"content-type": "application/json"}
        r = api.post("/v1/jobs", content=body, headers=headers)
    else:
        r = api.post("/v1/jobs", json=body)
    doc = assert_problem(r, status, code)
    if field is not None:
        assert field in [e["field"] for e in doc["errors"]], doc


@pytest.mark.parametrize("path", ["/v1/plan", "/v1/jobs"])
@pytest.mark.parametrize("encoding", ["br", "deflate"])
def test_compressed_bodies_other_than_gzip_are_unsupported(
    api: Client, path: str, encoding: str
) -> None:
    body = json.dumps(grid_request()).encode()  # gzip: tests/service/test_gzip.py
    headers = {"content-type": "application/json", "content-encoding": encoding}
    doc = assert_problem(
        api.post(path, content=body, headers=headers), 415, "UNSUPPORTED_MEDIA_TYPE"
    )
    assert encoding in doc["detail"]


def test_a_huge_unknown_algorithm_is_not_echoed_whole(api: Client) -> None:
    r = post(api, grid_request("a" * 100_000))
    assert len(r.content) < 2_000
    assert_problem(r, 422, "INVALID_PLANNER")


def test_self_intersecting_polygon_names_its_index(api: Client) -> None:
    doc = post(api, _polygons([SQUARE, BOWTIE])).json()
    assert "Obstacle 1" in doc["detail"] and "intersection" in doc["detail"].lower()


def test_unknown_algorithm_lists_the_available_ones(api: Client) -> None:
    doc = post(api, grid_request("quantum_annealing")).json()
    assert "quantum_annealing" in doc["detail"]
    assert all(name in doc["detail"] for name in REGISTRY)


def test_failed_plan_carries_the_planner_members(api: Client) -> None:
    doc = post(api, {**_grid(rows=WALLED), "start": [0.5, 0.5], "goal": [4.5, 0.5]}).json()
    assert doc["planner_status"] == "NO_VALID_PATH"
    assert doc["seed"] == 1 and "path" not in doc


@pytest.mark.skipif("fdt" not in REGISTRY, reason="fdt not registered yet")
def test_local_minimum_carries_the_partial_path(api: Client) -> None:
    trap = [  # a U open to the left; the goal lies behind its closed right side
        "..........",
        "..#####...",
        "......#...",
        "......#...",
        "..#####...",
        "..........",
    ]
    body = {
        "map": {"kind": "grid", "rows": trap},
        "start": [0.5, 3.5],
        "goal": [9.5, 3.5],
        "algorithm": "fdt",
        "seed": 1,
        "include_field": True,
    }
    r = post(api, body)
    if r.status_code == 200:
        pytest.skip("fdt escaped this trap")
    doc = assert_problem(r, 422, "LOCAL_MINIMUM")
    assert doc["path"][0] == [0.5, 3.5]
    assert doc["length"] > 0
    field = doc["extras"]["field"]  # include_field: the environment matrix, rows top first
    assert len(field) == len(trap) and len(field[0]) == len(trap[0])


@pytest.mark.parametrize("content_type", ["text/plain", "application/x-www-form-urlencoded"])
def test_body_must_be_sent_as_json(api: Client, content_type: str) -> None:
    headers = {"content-type": content_type}
    r = api.post("/v1/plan", content=json.dumps(grid_request()), headers=headers)
    doc = assert_problem(r, 415, "UNSUPPORTED_MEDIA_TYPE")  # issue 12: was 422
    assert "Content-Type: application/json" in doc["detail"] and content_type in doc["detail"]
    assert r.headers["accept"] == "application/json"


@pytest.mark.parametrize("content_type", [None, "application/json; charset=utf-8"])
def test_json_without_or_with_a_parametrised_content_type(api: Client, content_type: str) -> None:
    headers = {"content-type": content_type} if content_type else {}
    r = api.post("/v1/plan", content=json.dumps(grid_request()), headers=headers)
    assert r.status_code == 200, r.text


def test_big_bodies_are_validated_off_the_event_loop(
    api: Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.planning

    monkeypatch.setattr(service.planning, "OFF_LOOP_BODY_BYTES", 0)  # every body counts as big
    assert post(api, grid_request("astar")).status_code == 200
    assert_problem(post(api, grid_request(params={"turbo": 1})), 422, "VALIDATION_ERROR")


# -- byte limit (raw body, before parsing) -------------------------------------------------
def test_body_over_the_byte_limit(api: Client) -> None:
    padding = " " * (TEST_LIMITS["max_body_bytes"] + 1)  # type: ignore[operator]
    r = raw_post(api, json.dumps(grid_request()) + padding)
    doc = assert_problem(r, 413, "CONTENT_TOO_LARGE")
    assert doc["limit_bytes"] == TEST_LIMITS["max_body_bytes"]


def test_chunked_body_over_the_byte_limit(api: Client) -> None:
    def chunks() -> Any:
        yield b'{"map": {"kind": "grid", "rows": ['
        for _ in range(300):
            yield b'"' + b"." * 1000 + b'",'
        yield b'"."]}}'

    r = api.post("/v1/plan", content=chunks(), headers={"content-type": "application/json"})
    assert "content-length" not in r.request.headers
    assert_problem(r, 413, "CONTENT_TOO_LARGE")


def test_chunked_body_under_the_limit_is_planned(api: Client) -> None:
    body = json.dumps(grid_request()).encode()
    r = api.post(
        "/v1/plan",
        content=iter([body[:10], body[10:]]),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 200, r.text


# -- other routes --------------------------------------------------------------------------
def test_unknown_route_is_a_problem(api: Client) -> None:
    assert_problem(api.get("/v2/teleport"), 404, "NOT_FOUND")
    assert_problem(api.get("/v1/plan"), 405, "METHOD_NOT_ALLOWED")


def test_algorithms_lists_every_planner_and_the_limits(api: Client) -> None:
    r = api.get("/v1/algorithms")
    assert r.status_code == 200
    doc = r.json()
    assert [a["name"] for a in doc["algorithms"]] == list(REGISTRY)
    for info in doc["algorithms"]:
        spec = REGISTRY[info["name"]]
        assert info["native_kind"] == spec.kind
        assert sorted(info["kinds"]) == ["grid", "polygons"] and info["kinds"][0] == spec.kind
        assert info["description"] == spec.description and info["citation"] == spec.citation
        assert (info["any_angle"], info["stochastic"], info["reactive"]) == (
            spec.any_angle,
            spec.stochastic,
            spec.reactive,
        )
        assert info["defaults"] == as_dict(spec.params())
        props = info["params_schema"].get("properties", {})
        assert set(props) == set(info["defaults"])
        assert all(p.get("description") for p in props.values())
    limits = doc["limits"]
    for key in ("max_body_bytes", "max_grid_cells", "max_polygons", "max_vertices"):
        assert limits[key] == TEST_LIMITS[key]
    assert limits["sync_time_limit_s"] == TEST_LIMITS["sync_time_limit_s"]


def test_livez_and_readyz(api: Client) -> None:
    assert api.get("/livez").json() == {"status": "ok"}
    r = api.get("/readyz")
    assert r.status_code == 200 and r.json()["checks"]["pool"] is True


def test_docs_and_openapi_render(api: Client) -> None:
    r = api.get("/docs")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    spec = api.get("/openapi.json").json()
    operation = spec["paths"]["/v1/plan"]["post"]
    body_schema = json.dumps(operation["requestBody"])
    assert "discriminator" in body_schema or len(REGISTRY) == 1
    assert "application/problem+json" in operation["responses"]["422"]["content"]
    assert {"/v1/algorithms", "/livez", "/readyz"} <= set(spec["paths"])
    schemas = spec["components"]["schemas"]
    for name in REGISTRY:
        member = "".join(p.capitalize() for p in name.split("_")) + "Request"
        assert member in schemas


def test_big_maps_are_built_off_the_event_loop(
    api: Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.planning

    monkeypatch.setattr(service.planning, "OFF_LOOP_MAP_SIZE", 0)  # every map counts as big
    assert post(api, grid_request("astar")).status_code == 200
    assert_problem(post(api, grid_request(start=[3.5, 0.5])), 422, "START_OCCUPIED")
    assert_problem(post(api, _grid(rows=["..", "."])), 422, "VALIDATION_ERROR")


def test_planning_never_blocks_the_event_loop(api: Client) -> None:
    """While a 2 s ant colony runs in the pool, the API keeps answering."""
    if "aco" not in REGISTRY:
        pytest.skip("aco not registered yet")
    body = {
        "map": {"kind": "grid", "rows": ["." * 100] * 100},
        "start": [0.5, 0.5],
        "goal": [99.5, 99.5],
        "algorithm": "aco",
        # beta 0: a random walk with backtracking, so 2000 iterations take far longer than 2 s
        # (the learning colony's default walks go straight across an open map: ~1 ms each)
        "params": {"ants": 100, "iterations": 2000, "beta": 0.0},
        "seed": 1,
        "time_limit_s": 2.0,
    }
    answers: list[Any] = []
    planning = threading.Thread(target=lambda: answers.append(post(api, body)))
    planning.start()
    seen_while_planning = 0
    while planning.is_alive():
        assert api.get("/livez").status_code == 200
        seen_while_planning += planning.is_alive()
    planning.join()
    assert seen_while_planning > 1
    result = answers[0].json()
    assert answers[0].status_code == 200 and result["status"] == "SOLVED"
    assert result["warnings"]  # the budget ran out with a path: a success with a warning
