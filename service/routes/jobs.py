"""Planning jobs: submit, inspect, list, cancel, forget, and follow them as Server-Sent Events."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Path, Query, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic.json_schema import SkipJsonSchema
from pydantic_core import to_json
from starlette.responses import Response
from starlette.routing import Route
from starlette.types import Receive, Scope, Send

from schemas.jobs import Job, JobPage, JobStateName
from schemas.problems import ProblemDetails
from service.edge import owner_of
from service.errors import PROBLEM_JSON, ProblemError
from service.jobs import JobManager
from service.planning import read_job_request, until_disconnect
from service.routes.batch import BATCH_BODY_SCHEMA
from service.routes.mapf import MAPF_BODY_SCHEMA
from service.routes.plan import REQUEST_BODY_SCHEMA
from service.store import JobRecord, JobState

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

MAX_JOB_ID = 64  # longer ids are never issued: 404 without asking the store
CURSOR_MAX = 2**63 - 1  # cursors are SQLite integer sequence numbers
JobId = Annotated[str, Path(description="Job id from POST /v1/jobs.")]
MAX_IDEMPOTENCY_KEY = 255
IdempotencyKey = Annotated[
    str | SkipJsonSchema[None],
    Header(
        min_length=1,
        max_length=MAX_IDEMPOTENCY_KEY,
        description="Client-chosen key: a replay with the same body returns the same job; "
        "the same key with a different body is 422.",
    ),
]
_PROBLEM = {"model": ProblemDetails, "content": {PROBLEM_JSON: {}}}


def _either(*schemas: dict[str, Any]) -> dict[str, Any]:
    """One body schema of several (their ``$defs`` merged): a plan, MAPF or batch request."""
    defs: dict[str, Any] = {}
    members = []
    for schema in schemas:
        schema = dict(schema)
        defs.update(schema.pop("$defs", {}))
        members.append(schema)
    return {"anyOf": members, "$defs": defs}


JOB_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": _either(REQUEST_BODY_SCHEMA, MAPF_BODY_SCHEMA, BATCH_BODY_SCHEMA)
            }
        },
    }
}


async def jobs_manager(request: Request) -> JobManager:  # async: no threadpool hop per request
    manager: JobManager = request.app.state.jobs
    return manager


Manager = Annotated[JobManager, Depends(jobs_manager)]


def not_found(job_id: str) -> ProblemError:
    shown = job_id if len(job_id) <= MAX_JOB_ID else f"{job_id[:MAX_JOB_ID]}..."
    return ProblemError(
        404, "NOT_FOUND", "Job not found", f"No job {shown!r}: unknown, deleted or expired."
    )


async def existing_job(job_id: JobId, manager: Manager, request: Request) -> JobRecord:
    owner = owner_of(request.scope)  # another key's job is 404, like an unknown one
    record = None if len(job_id) > MAX_JOB_ID else await manager.get(job_id, owner)
    if record is None:
        raise not_found(job_id)
    return record


# -- wire rendering (stored JSON goes out as is: no re-validation of large results) ----------


def _time(value: float | None) -> str | None:
    return None if value is None else datetime.fromtimestamp(value, UTC).isoformat()


def summary(record: JobRecord) -> dict[str, Any]:
    return {
        "id": record.id,
        "state": record.state.value,
        "algorithm": record.algorithm,
        "created_at": _time(record.created_at),
        "started_at": _time(record.started_at),
        "finished_at": _time(record.finished_at),
        "expires_at": _time(record.expires_at),
        "attempts": record.attempts,
        "cancel_requested": record.cancel_requested,
        "progress": record.progress,
        "error": record.error,
    }


def job_body(record: JobRecord) -> dict[str, Any]:
    return {**summary(record), "result": record.result}


def _json(value: Any) -> str:
    """Compact JSON by pydantic-core's encoder (~5x faster than ``json.dumps`` on a result);
    the stored members are wire data already (NaN/Infinity were made null before)."""
    return to_json(value, inf_nan_mode="null").decode()


def job_response(record: JobRecord, status: int = 200, **headers: str) -> Response:
    return Response(
        _json(job_body(record)), status_code=status, headers=headers, media_type="application/json"
    )


# -- routes -----------------------------------------------------------------------------------


@router.post(
    "",
    status_code=202,
    response_model=Job,
    summary="Submit a planning job",
    operation_id="createJob",
    openapi_extra=JOB_BODY,
    responses={
        202: {
            "description": "Accepted; the job is stored, queued or (on a free worker) already "
            "running.",
            "model": Job,
        },
        422: _PROBLEM,
        503: {**_PROBLEM, "description": "QUEUE_FULL: retry after the Retry-After seconds."},
    },
)
async def submit_job(
    request: Request, manager: Manager, idempotency_key: IdempotencyKey = None
) -> Response:
    """Store a plan (or MAPF) request as a job and queue it (or start it, on a free worker); 202
    with the job and its Location."""
    body = await read_job_request(request)  # the same strict parsers as /v1/plan and /v1/mapf
    record, created = await manager.submit(
        body.model_dump(mode="json"),
        parsed=body,
        idempotency_key=idempotency_key,
        owner=owner_of(request.scope),
    )
    headers = {"Location": f"/v1/jobs/{record.id}"}
    if not created:
        headers["Idempotent-Replayed"] = "true"
    return job_response(record, 202, **headers)


async def submit_raw(request: Request) -> Response:
    """``POST /v1/jobs`` without FastAPI's dependency solving: the route's own endpoint. An
    ``Idempotency-Key`` outside its declared bounds is handed to FastAPI's route, whose 422 it
    is (one validation of the header, not a copy)."""
    key = request.headers.get("idempotency-key")
    if key is not None and not 1 <= len(key) <= MAX_IDEMPOTENCY_KEY:
        return _ByFastAPI()
    manager: JobManager = request.app.state.jobs
    return await submit_job(request, manager, key)


class _ByFastAPI(Response):
    """Answer by FastAPI's own ``POST /v1/jobs`` route (the body is still unread)."""

    def __init__(self) -> None:
        self.background = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        for route in router.routes:  # this module's router, as included by ``service.app``
            if getattr(route, "endpoint", None) is submit_job:
                await route.handle(scope, receive, send)
                return
        raise RuntimeError("FastAPI's POST /v1/jobs route is not registered")


def submit_raw_route() -> Route:
    """``POST /v1/jobs`` as a plain Starlette route, put ahead of FastAPI's by ``service.app``
    (as ``POST /v1/plan``); FastAPI's route documents it in OpenAPI and answers a bad key."""
    return Route("/v1/jobs", submit_raw, methods=["POST"], include_in_schema=False,
                 name="submit_job_raw")  # fmt: skip


@router.get(
    "",
    response_model=JobPage,
    summary="List jobs, newest first",
    operation_id="listJobs",
    responses={422: _PROBLEM},
)
async def list_jobs(
    manager: Manager,
    request: Request,
    limit: Annotated[int, Query(ge=1, le=500, description="Jobs per page.")] = 50,
    cursor: Annotated[
        int | SkipJsonSchema[None],
        Query(
            ge=0,
            le=CURSOR_MAX,
            description="next_cursor of the last page.",
            json_schema_extra={"minimum": 0, "maximum": CURSOR_MAX},
        ),
    ] = None,
    state: Annotated[
        JobStateName | SkipJsonSchema[None], Query(description="Only jobs in this state.")
    ] = None,
) -> Response:
    """One page of jobs (without results), newest first; follow ``next_cursor`` for more."""
    page = await manager.page(
        limit=limit,
        cursor=None if cursor is None else str(cursor),
        state=None if state is None else JobState(state),
        owner=owner_of(request.scope),
    )
    body = {"items": [summary(r) for r in page.items], "next_cursor": page.next_cursor}
    return Response(_json(body), media_type="application/json")


@router.get(
    "/{job_id}",
    response_model=Job,
    summary="Get a job",
    operation_id="getJob",
    responses={404: _PROBLEM},
)
async def get_job(record: Annotated[JobRecord, Depends(existing_job)]) -> Response:
    """The job's state, latest progress, and its result or error; 404 once expired."""
    return job_response(record)


@router.post(
    "/{job_id}/cancel",
    response_model=Job,
    summary="Cancel a job (idempotent)",
    operation_id="cancelJob",
    responses={404: _PROBLEM},
)
async def cancel_job(job_id: JobId, manager: Manager, request: Request) -> Response:
    """Best-effort cancel: a queued job ends now, a running one at its planner's next check."""
    owner = owner_of(request.scope)
    record = None if len(job_id) > MAX_JOB_ID else await manager.cancel(job_id, owner)
    if record is None:
        raise not_found(job_id)
    return job_response(record)


@router.delete(
    "/{job_id}",
    status_code=204,
    summary="Forget a job",
    operation_id="deleteJob",
    responses={404: _PROBLEM},
)
async def delete_job(job_id: JobId, manager: Manager, request: Request) -> Response:
    """Cancel the job if it is still live, then forget it (404 from then on)."""
    owner = owner_of(request.scope)
    if len(job_id) > MAX_JOB_ID or not await manager.delete(job_id, owner):
        raise not_found(job_id)
    return Response(status_code=204)


@router.get(
    "/{job_id}/events",
    response_class=EventSourceResponse,
    summary="Follow a job as Server-Sent Events",
    operation_id="jobEvents",
    responses={
        200: {
            "description": "text/event-stream: `state` (JobSummary JSON), `progress` "
            "(JobProgress JSON), then `result` (PlanResultModel JSON) and/or `error` "
            "(ProblemDetails JSON); the stream then closes. A `: ping` comment every 15 s "
            "while nothing happens."
        },
        404: _PROBLEM,
    },
)
async def job_events(
    job_id: JobId, manager: Manager, known: Annotated[JobRecord, Depends(existing_job)]
) -> AsyncIterator[ServerSentEvent]:
    """Events: ``state`` (the job, on every change; the current one first), ``progress``
    (iteration, best length so far, elapsed ms; one per iteration), then ``result`` and/or
    ``error``; then the stream closes.

    Served by ``events_raw_route`` (the same ``event_batches``, framed without FastAPI's
    per-stream tasks); this route documents it in OpenAPI."""
    async for batch in event_batches(job_id, manager, known):
        for kind, data in batch:
            if kind is None:
                yield ServerSentEvent(comment="ping")
            else:
                yield ServerSentEvent(event=kind, raw_data=data)


Event = tuple[str | None, str | None]  # (kind, JSON data); (None, None) is a keep-alive ping
PING_S = 15.0  # a ping comment after this long without an event (proxies keep the stream)
PING: Event = (None, None)


async def event_batches(
    job_id: str, manager: JobManager, known: JobRecord
) -> AsyncIterator[list[Event]]:
    """The events of ``GET /v1/jobs/{id}/events`` (``known``: the job as ``existing_job`` read
    it), in batches: all that are ready at once go out together (one write: the final state
    with its result; progress reports that queued up while the client was slow)."""
    # A job already finished when ``existing_job`` read it stays finished: no subscription,
    # and no second (or, with replicas, third) read of the stored record.
    subscription = None
    if not known.state.terminal:
        subscription = manager.subscribe(job_id) or await manager.subscribe_remote(job_id)
    if subscription is not None and subscription[0].state.terminal:
        # finished, its final write still in flight (the record in memory is complete): as
        # for a finished job, and no second ``state`` when that write is announced
        manager.unsubscribe(job_id, subscription[1])
        subscription = None
    if subscription is None:  # already finished (or gone): tell the end and close
        record = known if known.state.terminal else await manager.get(job_id)
        if record is not None:
            # a client that subscribes after a fast job ended still gets one progress event
            # per iteration, from the stored history (as a live client missing some would)
            yield [
                _state(record),
                *(_event("progress", p) for p in _unreported(record, 0)),
                *_final(record),
            ]
        return
    snapshot, queue = subscription
    try:
        first = [_state(snapshot)]
        last = 0
        if snapshot.state is JobState.RUNNING and snapshot.progress is not None:
            last = int(snapshot.progress["iteration"])
            first.append(_event("progress", snapshot.progress))
        yield first
        while True:
            changes = []
            if queue.empty():
                try:
                    async with asyncio.timeout(PING_S):
                        changes.append(await queue.get())
                except TimeoutError:
                    yield [PING]
                    continue
            while not queue.empty():  # what else is ready goes out in the same write
                changes.append(queue.get_nowait())
            batch: list[Event] = []
            for change in changes:
                if change.kind == "progress" and change.progress is not None:
                    iteration = int(change.progress["iteration"])
                    if iteration > last:
                        last = iteration
                        batch.append(_event("progress", change.progress))
                    continue
                record = change.job
                if record is None:
                    continue
                if record.state.terminal:
                    batch += [_event("progress", p) for p in _unreported(record, last)]
                    batch.append(_state(record))
                    batch += _final(record)
                    yield batch
                    return
                if record.state is JobState.QUEUED:  # retried after a worker died: starts over
                    last = 0
                batch.append(_state(record))
            if batch:
                yield batch
    finally:
        manager.unsubscribe(job_id, queue)


def _frame(batch: list[Event]) -> bytes:
    """SSE wire format; the data is compact JSON (``_json``: never a raw newline)."""
    return "".join(
        ": ping\n\n" if kind is None else f"event: {kind}\ndata: {data}\n\n" for kind, data in batch
    ).encode()


EVENT_HEADERS = [
    (b"content-type", b"text/event-stream; charset=utf-8"),
    (b"cache-control", b"no-cache"),
    (b"x-accel-buffering", b"no"),  # nginx: do not buffer the stream
]


class EventStream(Response):
    """A ``text/event-stream`` of ``event_batches``: one body write per batch, the client's
    disconnect watched by one future (``until_disconnect``), no extra tasks."""

    def __init__(self, batches: AsyncIterator[list[Event]]) -> None:
        self.batches = batches
        self.status_code = 200
        self.background = None
        self.raw_headers = list(EVENT_HEADERS)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def stream() -> None:
            await send({"type": "http.response.start", "status": 200, "headers": self.raw_headers})
            async for batch in self.batches:
                await send({"type": "http.response.body", "body": _frame(batch), "more_body": True})
            await send({"type": "http.response.body", "body": b"", "more_body": False})

        await until_disconnect(stream(), receive)  # a client that hung up: the stream ends


async def events_raw(request: Request) -> Response:
    manager: JobManager = request.app.state.jobs
    job_id = request.path_params["job_id"]
    known = await existing_job(job_id, manager, request)  # 404 before the stream starts
    return EventStream(event_batches(job_id, manager, known))


def events_raw_route() -> Route:
    """``GET /v1/jobs/{job_id}/events`` as a plain Starlette route, put ahead of FastAPI's by
    ``service.app`` (as ``POST /v1/plan``): FastAPI's SSE streams spend two task groups, two
    memory streams and a timeout per event on every stream (about a third of a small job's
    API CPU in ``benchmarks/profile_api.py``); errors go through the app's handlers."""
    return Route(
        "/v1/jobs/{job_id}/events",
        events_raw,
        methods=["GET"],
        include_in_schema=False,
        name="job_events_raw",
    )


def _event(kind: str, data: Any) -> Event:
    return (kind, _json(data))


def _state(record: JobRecord) -> Event:
    return _event("state", summary(record))


def _final(record: JobRecord) -> list[Event]:
    events = []
    if record.result is not None:
        events.append(_event("result", record.result))
    if record.error is not None:
        events.append(_event("error", record.error))
    return events


def _unreported(record: JobRecord, last: int) -> list[dict[str, Any]]:
    """Progress of iterations the live stream did not carry, from the stored convergence.

    Workers batch progress messages and the result may overtake the last of them, so the
    stream is completed from the result's authoritative history (one row per iteration).
    """
    history = (record.result or {}).get("convergence") or {}
    iterations = history.get("iteration") or []
    best = history.get("best_length") or []
    walk = history.get("best_walk_length") or []
    elapsed = history.get("elapsed_ms") or []
    rows = []
    for i, iteration in enumerate(iterations):
        if iteration > last and i < len(best) and i < len(elapsed):
            length = best[i]
            walked = walk[i] if i < len(walk) else None
            rows.append(
                {
                    "iteration": iteration,
                    "best_length": length if length is None or math.isfinite(length) else None,
                    "best_walk_length": walked if walked is None or math.isfinite(walked) else None,
                    "elapsed_ms": elapsed[i] or 0.0,
                }
            )
    return rows
