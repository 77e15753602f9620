"""POST /v1/plan through its plain Starlette route answers as FastAPI's route does.

``plan_now`` is replaced by a stub (no pool, no lifespan), so these tests pin the HTTP layer
only: the success body and headers, the problem+json of a handled error, the last-resort 500,
and that every other method or path still goes through FastAPI's routing.
"""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from planners.problem import InvalidInput
from service.app import create_app
from service.errors import ProblemError
from service.routes import plan as plan_route
from tests.service.conftest import make_settings

BODY = b'{"map": {"kind": "grid", "rows": ["..", ".."]}, "start": [0.5, 0.5], ' + (
    b'"goal": [1.5, 1.5], "algorithm": "astar"}'
)
WIRE: dict[str, Any] = {"status": "SOLVED", "path": [[0.5, 0.5], [1.5, 1.5]], "length": 1.25}


def _app(*, fast: bool) -> FastAPI:
    app = create_app(make_settings())
    if not fast:  # without the plain route, FastAPI's route (registered for OpenAPI) answers
        kept = [r for r in app.router.routes if getattr(r, "name", None) != "plan_raw"]
        assert len(kept) == len(app.router.routes) - 1
        app.router.routes[:] = kept
    else:
        assert app.router.routes[0].name == "plan_raw"  # type: ignore[attr-defined]
    return app


def _call(app: FastAPI, method: str, path: str, content: bytes = b"") -> httpx.Response:
    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.request(
                method, path, content=content, headers={"content-type": "application/json"}
            )

    return asyncio.run(call())


def _stub(monkeypatch: pytest.MonkeyPatch, outcome: Any) -> list[str]:
    calls: list[str] = []

    async def plan_now(app_state: Any, request: Any, owner: str | None = None) -> dict[str, Any]:
        calls.append(request.algorithm)
        if isinstance(outcome, BaseException):
            raise outcome
        return dict(outcome)

    monkeypatch.setattr(plan_route, "plan_now", plan_now)
    return calls


def test_fast_path_answers_byte_for_byte_as_the_route(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _stub(monkeypatch, WIRE)
    fast = _call(_app(fast=True), "POST", "/v1/plan", BODY)
    routed = _call(_app(fast=False), "POST", "/v1/plan", BODY)
    assert calls == ["astar", "astar"]
    assert fast.status_code == routed.status_code == 200
    assert fast.content == routed.content
    assert fast.json() == WIRE
    assert fast.headers["content-type"] == routed.headers["content-type"] == "application/json"
    assert fast.headers["content-length"] == routed.headers["content-length"]


@pytest.mark.parametrize(
    ("error", "status", "code"),
    [
        (ProblemError(422, "NO_VALID_PATH", "No valid path", "walled in"), 422, "NO_VALID_PATH"),
        (InvalidInput("Row 1 is short.", field="map.rows.1"), 422, "VALIDATION_ERROR"),
    ],
)
def test_handled_errors_are_the_apps_problem_documents(
    monkeypatch: pytest.MonkeyPatch, error: Exception, status: int, code: str
) -> None:
    _stub(monkeypatch, error)
    fast = _call(_app(fast=True), "POST", "/v1/plan", BODY)
    routed = _call(_app(fast=False), "POST", "/v1/plan", BODY)
    assert fast.status_code == routed.status_code == status
    assert fast.headers["content-type"] == "application/problem+json"
    assert fast.json() == routed.json()
    assert fast.json()["code"] == code and fast.json()["instance"] == "/v1/plan"


def test_an_invalid_body_is_rejected_before_planning(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _stub(monkeypatch, WIRE)
    r = _call(_app(fast=True), "POST", "/v1/plan", b'{"algorithm": "astar"}')
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR"
    assert calls == []


def test_an_unhandled_error_is_the_last_resort_500(monkeypatch: pytest.MonkeyPatch) -> None:
    _stub(monkeypatch, RuntimeError("secret internal detail"))
    r = _call(_app(fast=True), "POST", "/v1/plan", BODY)
    assert r.status_code == 500 and r.json()["code"] == "INTERNAL"
    assert "secret" not in r.text


def test_other_methods_and_paths_go_through_routing(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _stub(monkeypatch, WIRE)
    app = _app(fast=True)
    assert _call(app, "GET", "/v1/plan").status_code == 405
    assert _call(app, "PUT", "/v1/plan", BODY).status_code == 405
    assert _call(app, "POST", "/v1/plans", BODY).status_code == 404
    assert calls == []
