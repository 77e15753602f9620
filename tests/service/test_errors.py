"""problem+json rendering: the last-resort 500, the byte limit and the pydantic error mapping."""

from __future__ import annotations

import asyncio

import httpx

from service.app import create_app
from service.errors import ProblemError, from_validation_errors
from tests.service.conftest import make_settings


def _request(path: str, *, content: bytes = b"") -> httpx.Response:
    """One request through the ASGI app without starting the lifespan (no pool needed)."""
    app = create_app(make_settings(max_body_bytes=1024))

    async def boom() -> None:
        raise RuntimeError("secret internal detail")

    app.add_api_route("/boom", boom)

    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            if content:
                return await client.post(path, content=content)
            return await client.get(path)

    return asyncio.run(call())


def test_unexpected_exception_is_a_500_without_traceback() -> None:
    r = _request("/boom")
    assert r.status_code == 500
    assert r.headers["content-type"] == "application/problem+json"
    doc = r.json()
    assert doc["code"] == "INTERNAL" and doc["status"] == 500
    assert "secret" not in r.text and "Traceback" not in r.text


def test_declared_length_over_the_limit_is_refused_before_parsing() -> None:
    r = _request("/v1/plan", content=b"x" * 2048)  # not even JSON: never parsed
    assert r.status_code == 413 and r.json()["code"] == "CONTENT_TOO_LARGE"


def test_size_bounds_of_the_schema_are_limits() -> None:
    problem = from_validation_errors(
        [{"type": "too_long", "loc": ("body", "astar", "map", "grid", "rows"), "msg": "too long"}]
    )
    assert problem.code == "LIMIT_EXCEEDED"
    assert problem.errors is not None and problem.errors[0]["field"] == "map.rows"


def test_union_tags_are_dropped_from_field_paths() -> None:
    problem = from_validation_errors(
        [
            {
                "type": "greater_than",
                "loc": ("body", "astar", "map", "polygons", "obstacles", 2, 0, 1),
                "msg": "Input should be greater than 0",
                "input": -1,
            }
        ]
    )
    assert problem.code == "VALIDATION_ERROR"
    assert problem.errors is not None
    assert problem.errors[0]["field"] == "map.obstacles.2.0.1"
    assert problem.errors[0]["pointer"] == "#/map/obstacles/2/0/1"
    assert "(got -1)" in problem.errors[0]["message"]


def test_problem_body_has_the_rfc9457_members_and_extensions() -> None:
    error = ProblemError(
        422, "LOCAL_MINIMUM", "Stuck", "stuck at step 9", extra={"path": [[0, 0]], "status": 1}
    )
    body = error.body("/v1/plan")
    assert body["type"].endswith("/local-minimum") and body["instance"] == "/v1/plan"
    assert body["status"] == 422  # an extension never overrides a standard member
    assert body["path"] == [[0, 0]]


def test_a_map_kind_named_like_the_discriminator_is_not_a_planner_error() -> None:
    problem = from_validation_errors(
        [
            {
                "type": "union_tag_invalid",
                "loc": ("body", "astar", "map"),
                "msg": "Input tag 'algorithm' found using 'kind' does not match",
                "ctx": {"discriminator": "'kind'", "tag": "algorithm"},
            }
        ]
    )
    assert problem.code == "VALIDATION_ERROR"
    assert problem.errors is not None and problem.errors[0]["field"] == "map.kind"
