"""POST /v1/jobs through its plain Starlette route answers as FastAPI's route does.

The job manager is a stub (no pool, no store), so these tests pin the HTTP layer only: the
202 body and headers of a new and of a replayed job, the 422 of an Idempotency-Key outside its
bounds (handed to FastAPI's route), the 422 of an invalid body, and that GET /v1/jobs still
reaches FastAPI's list route.
"""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from service.app import create_app
from service.store import JobRecord, Page
from tests.service.conftest import make_settings

BODY = b'{"map": {"kind": "grid", "rows": ["..", ".."]}, "start": [0.5, 0.5], ' + (
    b'"goal": [1.5, 1.5], "algorithm": "astar"}'
)


class StubManager:
    def __init__(self, *, created: bool = True) -> None:
        self.created = created
        self.calls: list[tuple[str, str | None]] = []

    async def submit(
        self, request: dict[str, Any], *, parsed: Any, idempotency_key: str | None,
        owner: str | None,
    ) -> tuple[JobRecord, bool]:  # fmt: skip
        self.calls.append((request["algorithm"], idempotency_key))
        record = JobRecord(id="j1", algorithm="astar", request=request, request_hash="h",
                           created_at=1.0, idempotency_key=idempotency_key)  # fmt: skip
        return record, self.created

    async def page(self, **kwargs: Any) -> Page:
        return Page(items=[], next_cursor=None)


def _app(manager: StubManager, *, raw: bool) -> FastAPI:
    app = create_app(make_settings())
    names = [getattr(r, "name", None) for r in app.router.routes]
    assert names[:3] == ["plan_raw", "job_events_raw", "submit_job_raw"]
    if not raw:  # FastAPI's route (registered for OpenAPI) answers
        del app.router.routes[2]
    app.state.jobs = manager
    return app


def _call(app: FastAPI, method: str, path: str, **headers: str) -> httpx.Response:
    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.request(
                method, path, content=BODY if method == "POST" else b"",
                headers={"content-type": "application/json", **headers},
            )  # fmt: skip

    return asyncio.run(call())


@pytest.mark.parametrize("created", [True, False])
@pytest.mark.parametrize("key", [None, "k", "x" * 255])
def test_a_job_is_answered_as_by_fastapis_route(created: bool, key: str | None) -> None:
    headers = {} if key is None else {"Idempotency-Key": key}
    ours_m, theirs_m = StubManager(created=created), StubManager(created=created)
    ours = _call(_app(ours_m, raw=True), "POST", "/v1/jobs", **headers)
    theirs = _call(_app(theirs_m, raw=False), "POST", "/v1/jobs", **headers)
    assert ours.status_code == theirs.status_code == 202
    assert ours.content == theirs.content
    for name in ("content-type", "location", "idempotent-replayed"):
        assert ours.headers.get(name) == theirs.headers.get(name), name
    assert ours.headers["location"] == "/v1/jobs/j1"
    assert ours_m.calls == theirs_m.calls == [("astar", key)]


@pytest.mark.parametrize(("key", "code"), [("", "VALIDATION_ERROR"), ("x" * 256, "LIMIT_EXCEEDED")])
def test_a_key_out_of_bounds_is_fastapis_422(key: str, code: str) -> None:
    manager = StubManager()
    ours = _call(_app(manager, raw=True), "POST", "/v1/jobs", **{"Idempotency-Key": key})
    theirs = _call(_app(StubManager(), raw=False), "POST", "/v1/jobs", **{"Idempotency-Key": key})
    assert ours.status_code == theirs.status_code == 422
    assert ours.json() == theirs.json()
    assert ours.json()["code"] == code
    assert manager.calls == []


def test_an_invalid_body_and_the_list_route() -> None:
    app = _app(StubManager(), raw=True)

    async def call() -> tuple[httpx.Response, httpx.Response]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            bad = await client.post("/v1/jobs", content=b"{}",
                                    headers={"content-type": "application/json"})  # fmt: skip
            listed = await client.get("/v1/jobs")
            return bad, listed

    bad, listed = asyncio.run(call())
    assert bad.status_code == 422 and bad.json()["code"] == "VALIDATION_ERROR"
    assert listed.status_code == 200 and listed.json() == {"items": [], "next_cursor": None}
