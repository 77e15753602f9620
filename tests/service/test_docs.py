"""The API's documentation: stable operation ids, examples that are true, docs pages offline.

Examples are validated against the published OpenAPI schema with ``jsonschema`` and sent to the
real app (``conftest.api``): every request example must be solved, and the documented answers
must be the app's real answers.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from httpx import Client

from planners.registry import REGISTRY
from schemas.examples import (
    JOB_EXAMPLE,
    MAP_EXAMPLES,
    MAPF_REQUEST_EXAMPLES,
    PLAN_REQUEST_EXAMPLES,
    PLAN_RESULT_EXAMPLE,
    PROBLEM_EXAMPLE,
    REGISTERED_MAP_PLAN_EXAMPLE,
    TINY_MAP_ID,
)

STATIC = Path(__file__).resolve().parents[2] / "service" / "static"
CORE_OPERATIONS = {
    ("post", "/v1/plan"): "plan",
    ("post", "/v1/mapf"): "planMapf",
    ("get", "/v1/algorithms"): "listAlgorithms",
    ("post", "/v1/jobs"): "createJob",
    ("get", "/v1/jobs"): "listJobs",
    ("get", "/v1/jobs/{job_id}"): "getJob",
    ("post", "/v1/jobs/{job_id}/cancel"): "cancelJob",
    ("delete", "/v1/jobs/{job_id}"): "deleteJob",
    ("get", "/v1/jobs/{job_id}/events"): "jobEvents",
    ("get", "/livez"): "livez",
    ("get", "/readyz"): "readyz",
}
METHODS = {"get", "post", "put", "patch", "delete", "head", "options"}


@pytest.fixture(scope="module")
def spec(api: Client) -> dict[str, Any]:
    response = api.get("/openapi.json")
    assert response.status_code == 200
    result: dict[str, Any] = response.json()
    return result


def operations(spec: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {
        (method, path): operation
        for path, item in spec["paths"].items()
        for method, operation in item.items()
        if method in METHODS
    }


def validator(spec: dict[str, Any], schema: dict[str, Any]) -> jsonschema.Draft202012Validator:
    """A validator of ``schema`` whose ``#/components/...`` references resolve in ``spec``."""
    root = {**schema, "components": spec["components"]}
    jsonschema.Draft202012Validator.check_schema(root)
    return jsonschema.Draft202012Validator(root)


def test_every_operation_has_a_stable_id_and_a_summary(spec: dict[str, Any]) -> None:
    ops = operations(spec)
    for key, expected in CORE_OPERATIONS.items():
        assert ops[key]["operationId"] == expected, key
    ids = [op["operationId"] for op in ops.values()]
    assert len(ids) == len(set(ids)), ids
    for key, op in ops.items():
        assert re.fullmatch(r"[a-z][A-Za-z0-9]*", op["operationId"]), key
        assert op.get("summary", "").strip(), f"{key} has no summary"
        assert "_v1_" not in op["operationId"]  # no FastAPI default ids left


def test_request_examples_cover_every_map_kind_and_planner_family(spec: dict[str, Any]) -> None:
    values = [example["value"] for example in PLAN_REQUEST_EXAMPLES.values()]
    encodings = {(v["map"]["kind"], "cells" if "cells" in v["map"] else "rows") for v in values}
    assert {("grid", "rows"), ("grid", "cells"), ("polygons", "rows")} <= encodings

    def family(name: str) -> str:  # the planner's package: planners.aco, planners.search, ...
        return ".".join(REGISTRY[name].plan.__module__.split(".")[:2])

    covered = {family(v["algorithm"]) for v in values}
    assert {family(name) for name in REGISTRY} <= covered
    by_id = {"registered_map_astar": REGISTERED_MAP_PLAN_EXAMPLE}
    expected = {
        "plan": {**PLAN_REQUEST_EXAMPLES, **by_id},
        "planMapf": MAPF_REQUEST_EXAMPLES,
        "createJob": {**PLAN_REQUEST_EXAMPLES, **by_id, **MAPF_REQUEST_EXAMPLES},
        "registerMap": MAP_EXAMPLES,
    }
    for op, wanted in expected.items():
        (operation,) = [o for o in operations(spec).values() if o["operationId"] == op]
        published = operation["requestBody"]["content"]["application/json"]["examples"]
        assert {k: e["value"] for k, e in published.items()} == {
            k: e["value"] for k, e in wanted.items()
        }, op
        assert all(e["summary"] for e in published.values())


def test_examples_validate_against_the_schema(spec: dict[str, Any]) -> None:
    ops = {op["operationId"]: op for op in operations(spec).values()}
    # one map example per map kind the API accepts
    members = ops["registerMap"]["requestBody"]["content"]["application/json"]["schema"]
    names = [m["$ref"].rsplit("/", 1)[1] for m in members.get("oneOf", members.get("anyOf", []))]
    kind_schemas = [spec["components"]["schemas"][n]["properties"]["kind"] for n in names]
    kinds = {k.get("const", k.get("default")) for k in kind_schemas}
    assert kinds and kinds == {e["value"]["kind"] for e in MAP_EXAMPLES.values()}
    for op in ("plan", "planMapf", "createJob", "registerMap"):
        body = ops[op]["requestBody"]["content"]["application/json"]
        check = validator(spec, body["schema"])
        for name, example in body["examples"].items():
            errors = [e.message for e in check.iter_errors(example["value"])]
            assert not errors, (op, name, errors)
        if op == "registerMap":
            assert not check.is_valid({"kind": "grid", "resolution": -1, "rows": ["."]})
            assert not check.is_valid({"kind": "hexagons"})
            continue
        mapf = dict(MAPF_REQUEST_EXAMPLES["mapf_lacam"]["value"])
        assert not check.is_valid({**mapf, "agents": []}), op  # at least one robot
    for op in ("plan", "createJob"):
        operation = ops[op]
        check = validator(spec, operation["requestBody"]["content"]["application/json"]["schema"])
        # the check can fail: an unknown algorithm, an extra field, a string for a number
        bad = dict(PLAN_REQUEST_EXAMPLES["grid_rows_astar"]["value"])
        for broken in ({**bad, "algorithm": "nope"}, {**bad, "speed": 1}, {**bad, "start": "0"}):
            assert not check.is_valid(broken), broken
        problem = operation["responses"]["422"]["content"]["application/problem+json"]
        for example in problem["examples"].values():
            validator(spec, problem["schema"]).validate(example["value"])
    answers = {
        "plan": ("200", PLAN_RESULT_EXAMPLE, {"length": "long"}),
        "createJob": ("202", JOB_EXAMPLE, {"state": "lost"}),
    }
    for op, (status, value, breaking) in answers.items():
        content = ops[op]["responses"][status]["content"]["application/json"]
        assert content["example"] == value
        validator(spec, content["schema"]).validate(value)
        assert not validator(spec, content["schema"]).is_valid({**value, **breaking})


def test_request_examples_are_solved_and_answers_are_real(api: Client) -> None:
    for name, example in PLAN_REQUEST_EXAMPLES.items():
        response = api.post("/v1/plan", json=example["value"])
        assert response.status_code == 200, (name, response.text)
        assert response.json()["status"] == "SOLVED", name
    for name, example in MAPF_REQUEST_EXAMPLES.items():
        response = api.post("/v1/mapf", json=example["value"])
        assert response.status_code == 200, (name, response.text)
        assert response.json()["status"] == "SOLVED", name
    ids = set()
    for name, example in MAP_EXAMPLES.items():
        response = api.post("/v1/maps", json=example["value"])
        assert response.status_code in (200, 201), (name, response.text)
        if example["value"]["kind"] != "polygons":
            ids.add(response.json()["id"])
    assert ids == {TINY_MAP_ID}  # every grid encoding is the same map
    by_id = api.post("/v1/plan", json=REGISTERED_MAP_PLAN_EXAMPLE["value"])
    assert by_id.status_code == 200, by_id.text
    assert by_id.json()["length"] == PLAN_RESULT_EXAMPLE["length"]
    request = PLAN_REQUEST_EXAMPLES["grid_rows_astar"]["value"]
    real = api.post("/v1/plan", json=request).json()
    varying = {"planning_time_ms", "seed"}
    assert {k: real[k] for k in PLAN_RESULT_EXAMPLE if k not in varying} == {
        k: v for k, v in PLAN_RESULT_EXAMPLE.items() if k not in varying
    }
    problem = api.post("/v1/plan", json={**request, "start": [1.5, 1.5]}).json()
    assert {k: problem[k] for k in PROBLEM_EXAMPLE} == PROBLEM_EXAMPLE
    job = api.post("/v1/jobs", json=request)
    assert job.status_code == 202
    assert set(JOB_EXAMPLE) <= set(job.json())
    assert {k: job.json()[k] for k in ("state", "algorithm", "attempts")} == {
        k: JOB_EXAMPLE[k] for k in ("state", "algorithm", "attempts")
    }


ASSET = re.compile(r"""(?:src|href)=["']([^"']+)["']""")


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_load_only_local_assets(api: Client, page: str) -> None:
    response = api.get(page)
    assert response.status_code == 200 and "text/html" in response.headers["content-type"]
    html = response.text
    assert "http://" not in html and "https://" not in html  # no CDN, no fonts, no validator
    assets = ASSET.findall(html)
    assert assets and all(a.startswith("/static/vendor/") for a in assets), assets
    for asset in assets:
        served = api.get(asset)
        assert served.status_code == 200, asset
        assert served.content == (STATIC / asset.removeprefix("/static/")).read_bytes()
    assert "/openapi.json" in html


def test_vendored_files_carry_their_licence() -> None:
    vendor = STATIC / "vendor"
    readme = (vendor / "README.md").read_text()
    for folder in ("swagger-ui", "redoc"):
        assert (vendor / folder / "LICENSE").stat().st_size > 500
        assert f"`{folder}/`" in readme
    assert "5.36.0" in readme and "2.5.4" in readme
    assert "cdn.redoc.ly" not in (vendor / "redoc" / "redoc.standalone.js").read_text()
    assert (
        'PACKAGE_VERSION:"5.36.0"' in (vendor / "swagger-ui" / "swagger-ui-bundle.js").read_text()
    )
    assert '"2.5.4"' in (vendor / "redoc" / "redoc.standalone.js").read_text()
