"""POST /v1/matrix through the real app and pool: equal to per-pair plans, nulls, limits and
problems naming the bad point."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from httpx import Client

from schemas.examples import MATRIX_REQUEST_EXAMPLES
from tests.service.maps import GRID_ROWS, POLYGON_MAP

PROBLEM = "application/problem+json"
GRID = {"kind": "grid", "rows": GRID_ROWS}


def matrix(api: Client, body: dict[str, Any]) -> Any:
    return api.post("/v1/matrix", json=body)


def lattice_length(plan: dict[str, Any], start: list[float], goal: list[float]) -> float:
    """A*'s lattice path (its cells, centres) with the exact ends."""
    cells = plan["cells"]
    if len(cells) == 1:
        return math.dist(start, goal)
    rows = len(GRID_ROWS)
    centres = [[c + 0.5, rows - r - 0.5] for r, c in cells]
    pts = [start, *centres, goal]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))


def test_grid_matrix_equals_astar_per_pair(api: Client) -> None:
    rng = np.random.default_rng(3)
    free = [(r, c) for r, row in enumerate(GRID_ROWS) for c, ch in enumerate(row) if ch == "."]
    picks = [free[i] for i in rng.choice(len(free), 20)]
    points = [[c + float(rng.uniform(0.1, 0.9)), 6 - r - float(rng.uniform(0.1, 0.9))]
              for r, c in picks]  # fmt: skip
    sources, targets = points[:17], points[17:]  # 17 sources: split over both workers
    r = matrix(api, {"map": GRID, "sources": sources, "targets": targets})
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["unreachable"] == [] and doc["searches"] >= 3
    assert len(doc["lengths"]) == 17 and all(len(row) == 3 for row in doc["lengths"])
    for i, s in enumerate(sources):
        for j, t in enumerate(targets):
            plan = api.post("/v1/plan", json={
                "map": GRID, "start": s, "goal": t, "algorithm": "astar", "seed": 0,
            }).json()  # fmt: skip
            assert doc["lengths"][i][j] == pytest.approx(lattice_length(plan, s, t), abs=1e-9)
            assert plan["length"] <= doc["lengths"][i][j] + 1e-9


def test_unreachable_pairs_are_null(api: Client) -> None:
    walled = {"kind": "grid", "rows": ["..#..", "..#..", "..#.."]}
    r = matrix(api, {"map": walled, "sources": [[0.5, 0.5]], "targets": [[1.5, 2.5], [4.5, 0.5]]})
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["lengths"][0][0] == pytest.approx(1 + math.sqrt(2))
    assert doc["lengths"][0][1] is None and doc["unreachable"] == [[0, 1]]


def test_polygon_matrix_equals_the_visibility_graph(api: Client) -> None:
    sources, targets = [[1.0, 1.0], [9.0, 1.0]], [[9.0, 9.0], [5.0, 8.0]]
    r = matrix(api, {"map": POLYGON_MAP, "sources": sources, "targets": targets})
    assert r.status_code == 200, r.text
    lengths = r.json()["lengths"]
    for i, s in enumerate(sources):
        for j, t in enumerate(targets):
            plan = api.post("/v1/plan", json={
                "map": POLYGON_MAP, "start": s, "goal": t, "algorithm": "visibility_graph",
            }).json()  # fmt: skip
            assert lengths[i][j] == pytest.approx(plan["length"], abs=1e-9)


def test_bad_points_and_limits_are_problems(api: Client) -> None:
    sources = [[0.5, 0.5]] * 16 + [[3.5, 2.5]]  # the last (in the wall) is in the second block
    r = matrix(api, {"map": GRID, "sources": sources, "targets": [[5.5, 0.5]]})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    doc = r.json()
    assert doc["code"] == "START_OCCUPIED" and doc["errors"][0]["field"] == "sources.16"
    assert doc["detail"].startswith("Source 16 [3.5, 2.5]")
    r = matrix(api, {"map": GRID, "sources": [[0.5, 0.5]], "targets": [[7.0, 0.5]]})
    assert r.status_code == 422 and r.json()["code"] == "GOAL_OUTSIDE_MAP"
    assert r.json()["errors"][0]["field"] == "targets.0"
    many = [[0.5, 0.5]] * 101
    r = matrix(api, {"map": GRID, "sources": many, "targets": many})
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED"
    assert "PLANNER_MAX_MATRIX_CELLS" in r.json()["detail"]
    r = matrix(api, {"map": GRID, "sources": [], "targets": [[0.5, 0.5]]})
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR"
    r = matrix(api, {"map": GRID, "sources": [[0.5, 0.5]], "targets": [[0.5, 0.5]], "x": 1})
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR"
    r = matrix(api, {"map": {"id": "abc"}, "sources": [[0.5, 0.5]], "targets": [[0.5, 0.5]]})
    assert r.status_code == 404 and r.headers["content-type"] == PROBLEM
    assert r.json()["code"] == "MAP_NOT_FOUND"
    r = api.post("/v1/matrix", content="{", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    huge = {"map": POLYGON_MAP, "sources": [[1, 1]], "targets": [[9, 9]], "robot_radius": 6.0}
    r = matrix(api, huge)  # raised in the worker (InvalidInput): still a problem, never a 500
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR", r.text
    assert r.json()["errors"][0]["field"] == "robot_radius"


def test_motion_and_robot_radius(api: Client) -> None:
    body = {"map": GRID, "sources": [[0.5, 0.5]], "targets": [[2.5, 2.5]]}
    eight = matrix(api, body).json()["lengths"][0][0]
    four = matrix(api, {**body, "motion": {"connectivity": 4}}).json()["lengths"][0][0]
    assert eight == pytest.approx(2 * math.sqrt(2)) and four == pytest.approx(4.0)
    r = matrix(api, {**body, "robot_radius": 0.6})
    assert r.status_code == 200 and r.json()["lengths"][0][0] >= eight


@pytest.mark.parametrize("kind", ["grid", "polygons"])
def test_a_registered_map_gives_the_inline_answer(api: Client, kind: str) -> None:
    the_map = GRID if kind == "grid" else POLYGON_MAP
    points = [[0.5, 0.5], [5.5, 0.5], [2.5, 5.5]] if kind == "grid" else [[1, 1], [9, 9], [5, 8]]
    created = api.post("/v1/maps", json=the_map)
    assert created.status_code in (200, 201), created.text
    body = {"sources": points, "targets": points, "robot_radius": 0.2}
    inline = matrix(api, {"map": the_map, **body})
    registered = matrix(api, {"map": {"id": created.json()["id"]}, **body})
    assert inline.status_code == 200 and registered.status_code == 200, registered.text
    assert registered.json()["lengths"] == inline.json()["lengths"]


def test_the_documented_examples_validate_and_are_answered(api: Client) -> None:
    import jsonschema

    spec = api.get("/openapi.json").json()
    (op,) = [o for p in spec["paths"].values() for o in p.values()
             if isinstance(o, dict) and o.get("operationId") == "costMatrix"]  # fmt: skip
    body = op["requestBody"]["content"]["application/json"]
    check = jsonschema.Draft202012Validator({**body["schema"], "components": spec["components"]})
    assert {k: e["value"] for k, e in body["examples"].items()} == {
        k: e["value"] for k, e in MATRIX_REQUEST_EXAMPLES.items()
    }
    for name, example in MATRIX_REQUEST_EXAMPLES.items():
        assert not list(check.iter_errors(example["value"])), name
        r = matrix(api, example["value"])
        assert r.status_code == 200, (name, r.text)
        assert all(v is not None for row in r.json()["lengths"] for v in row), name
    assert not check.is_valid({**MATRIX_REQUEST_EXAMPLES["matrix_grid"]["value"], "sources": []})
