"""GET /v1/jobs/{id}/events through its plain Starlette route streams what FastAPI's route does.

The job manager is a stub (no pool, no store, no lifespan), so these tests pin the HTTP layer
only: the same bytes and headers as FastAPI's SSE route for a finished job and for a live one,
events that are ready together in one write, the keep-alive ping while nothing happens, the
404 problem of an unknown job, and that the client's hang-up ends the stream and unsubscribes.
The events' meaning (order, one progress per iteration, ...) is pinned by test_jobs.py through
the real service.
"""

from __future__ import annotations

import asyncio
import dataclasses
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from service.app import create_app
from service.jobs import JobEvent
from service.routes import jobs as jobs_route
from service.store import JobRecord, JobState
from tests.service.conftest import make_settings

RESULT = {"status": "SOLVED", "path": [[0.5, 0.5], [1.5, 1.5]], "length": 1.41}


def finished(job_id: str = "j1") -> JobRecord:
    return JobRecord(
        id=job_id, algorithm="astar", request={}, request_hash="h", state=JobState.SUCCEEDED,
        created_at=1.0, started_at=2.0, finished_at=3.0, expires_at=4.0, attempts=1,
        result=RESULT,
    )  # fmt: skip


class StubManager:
    """``subscribe``/``get`` of a job manager: one job, finished or live (its queue)."""

    def __init__(self, record: JobRecord, *, live: bool = False) -> None:
        self.record = record
        self.live = live
        self.queues: list[asyncio.Queue[JobEvent]] = []

    def subscribe(self, job_id: str) -> tuple[JobRecord, asyncio.Queue[JobEvent]] | None:
        if not self.live or job_id != self.record.id:
            return None
        queue: asyncio.Queue[JobEvent] = asyncio.Queue()
        self.queues.append(queue)
        return dataclasses.replace(self.record), queue

    async def subscribe_remote(self, job_id: str) -> None:
        return None

    def unsubscribe(self, job_id: str, queue: asyncio.Queue[JobEvent]) -> None:
        self.queues.remove(queue)

    async def get(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        return self.record if job_id == self.record.id else None


def _app(manager: StubManager, *, raw: bool) -> FastAPI:
    app = create_app(make_settings())
    names = [getattr(r, "name", None) for r in app.router.routes]
    assert names[:2] == ["plan_raw", "job_events_raw"]
    if not raw:  # FastAPI's route (registered for OpenAPI) answers
        del app.router.routes[1]
    app.state.jobs = manager
    return app


async def _get(app: FastAPI, path: str) -> httpx.Response:
    transport = httpx.ASGITransport(app=app)
    async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
        return await client.get(path)


def test_a_finished_job_streams_the_same_bytes_as_fastapis_route() -> None:
    ours = asyncio.run(_get(_app(StubManager(finished()), raw=True), "/v1/jobs/j1/events"))
    theirs = asyncio.run(_get(_app(StubManager(finished()), raw=False), "/v1/jobs/j1/events"))
    assert ours.status_code == theirs.status_code == 200
    assert ours.content == theirs.content
    assert ours.content.startswith(b"event: state\ndata: {")
    assert b"event: result\ndata: " in ours.content
    for header in ("content-type", "cache-control", "x-accel-buffering"):
        assert ours.headers[header] == theirs.headers[header], header
    assert ours.headers["content-type"] == "text/event-stream; charset=utf-8"


def test_an_unknown_job_is_the_same_404_problem() -> None:
    ours = asyncio.run(_get(_app(StubManager(finished()), raw=True), "/v1/jobs/nope/events"))
    theirs = asyncio.run(_get(_app(StubManager(finished()), raw=False), "/v1/jobs/nope/events"))
    assert ours.status_code == theirs.status_code == 404
    assert ours.json() == theirs.json()
    assert ours.json()["code"] == "NOT_FOUND"


def _events_scope() -> dict[str, Any]:
    """An ASGI scope of ``GET /v1/jobs/j1/events`` (a fresh one per call: apps write to it)."""
    return {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET",
        "scheme": "http", "path": "/v1/jobs/j1/events", "raw_path": b"/v1/jobs/j1/events",
        "query_string": b"", "root_path": "", "headers": [(b"host", b"test")],
        "client": ("127.0.0.1", 1), "server": ("test", 80), "state": {},
    }  # fmt: skip


def _live_stream(raw: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[bytes, list[bytes]]:
    """A running job: nothing for a while (pings), then two progress reports and the final
    state queued at once. Returns the body and the body chunks the app sent."""
    monkeypatch.setattr(jobs_route, "PING_S", 0.05)
    running = dataclasses.replace(finished(), state=JobState.RUNNING, result=None)
    manager = StubManager(running, live=True)
    app = _app(manager, raw=raw)
    chunks: list[bytes] = []

    async def run() -> bytes:
        async def feed() -> None:
            while not manager.queues:
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.12)  # two pings
            queue = manager.queues[0]
            for i in (1, 2):
                progress = {"iteration": i, "best_length": 2.0, "best_walk_length": 2.0,
                            "elapsed_ms": 1.0}  # fmt: skip
                queue.put_nowait(JobEvent("progress", progress=progress))
            queue.put_nowait(JobEvent("state", job=finished()))

        async def tap(message: Any) -> None:
            if message["type"] == "http.response.body" and message.get("body"):
                chunks.append(message["body"])

        body = bytearray()

        requested = False

        async def receive() -> dict[str, Any]:
            nonlocal requested
            if not requested:  # a GET's empty body; the client never hangs up
                requested = True
                return {"type": "http.request", "body": b"", "more_body": False}
            await asyncio.sleep(3600)
            return {"type": "http.disconnect"}

        async def send(message: Any) -> None:
            await tap(message)
            if message["type"] == "http.response.body":
                body.extend(message.get("body", b""))

        scope = _events_scope()
        feeder = asyncio.ensure_future(feed())
        await asyncio.wait_for(app(scope, receive, send), 10)
        await feeder
        assert not manager.queues  # unsubscribed
        return bytes(body)

    return asyncio.run(run()), chunks


def test_a_live_job_streams_pings_then_ready_events_in_one_write(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    body, chunks = _live_stream(True, monkeypatch)
    fastapi_body, _ = _live_stream(False, monkeypatch)
    assert body.count(b": ping\n\n") >= 1
    events = [line for line in body.split(b"\n") if line.startswith(b"event: ")]
    assert events == [b"event: state"] + [b"event: progress"] * 2 + [
        b"event: state",
        b"event: result",
    ]
    strip = lambda b: b.replace(b": ping\n\n", b"")  # noqa: E731 (their timing differs)
    assert strip(body) == strip(fastapi_body)
    assert chunks[-1].count(b"event: ") == 4  # progress x2, state, result: one write


def test_a_client_that_hangs_up_ends_the_stream_and_unsubscribes() -> None:
    running = dataclasses.replace(finished(), state=JobState.RUNNING, result=None)
    manager = StubManager(running, live=True)
    app = _app(manager, raw=True)
    sent: list[Any] = []

    async def run() -> None:
        requested = False

        async def receive() -> dict[str, Any]:
            nonlocal requested
            if not requested:  # a GET's empty body first, then the hang-up
                requested = True
                return {"type": "http.request", "body": b"", "more_body": False}
            await asyncio.sleep(0.1)
            return {"type": "http.disconnect"}

        async def send(message: Any) -> None:
            sent.append(message)

        scope = _events_scope()
        await asyncio.wait_for(app(scope, receive, send), 5)  # not waiting for a ping (15 s)

    asyncio.run(run())
    assert not manager.queues
    assert sent[0]["type"] == "http.response.start"
    assert all(m.get("more_body", True) for m in sent[1:])  # never completed: the client left
