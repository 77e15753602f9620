"""``plan_now``: plan one request in the pool and answer its wire result (``POST /v1/plan``).

The planner runs in a worker process, never on the event loop, under two clocks: the
cooperative ``time_limit_s`` inside the planner's budget, and a hard cap (``time_limit_s`` +
``PLANNER_HARD_CAP_GRACE_S``) after which the request is answered ``TIMEOUT`` and the task's
stop flag is set; a request that never got a pool slot within that cap is ``503 OVERLOADED``
(the service's fault, not the client's). A non-SOLVED status is raised as its problem (422
``NO_VALID_PATH``, ...). ``until_disconnect`` cancels a plan whose client hung up, which stops
its planner and frees its slot at once.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable
from typing import Any, TypeVar

from pydantic import TypeAdapter, ValidationError
from pydantic_core import from_json
from starlette.requests import Request
from starlette.types import Message, Receive

from planners.problem import PlanResult, Status
from schemas.batch import BatchRequestBase, batch_request_adapter
from schemas.mapf import MapfRequestBase, mapf_request_adapter
from schemas.requests import RequestBase, plan_request_adapter
from service.backends.local import LocalBackend, WorkerLost
from service.convert import failure_members, limit_exceeded, map_size, result_to_wire, to_task
from service.errors import ProblemError, field_error, from_status, from_validation_errors
from service.maps import resolve_map
from service.precheck import PRECHECK_BYTES, oversize
from service.settings import Settings
from service.worker import AnyResult, AnyTask

T = TypeVar("T")

OFF_LOOP_MAP_SIZE = 50_000  # grid cells or polygon vertices; bigger maps are built in a thread
# bigger bodies are pre-counted, then parsed and validated in a thread (one threshold)
OFF_LOOP_BODY_BYTES = PRECHECK_BYTES


def _not_json(detail: str) -> ProblemError:
    return ProblemError(
        422,
        "VALIDATION_ERROR",
        "Invalid request",
        detail,
        errors=[field_error("", detail, "json_required")],
    )


async def read_plan_request(request: Request) -> RequestBase:
    """The body of ``POST /v1/plan`` (see ``read_request``)."""
    body: RequestBase = await read_request(request, plan_request_adapter)
    return body


async def read_mapf_request(request: Request) -> MapfRequestBase:
    """The body of ``POST /v1/mapf`` (see ``read_request``)."""
    body: MapfRequestBase = await read_request(request, mapf_request_adapter)
    return body


async def read_job_request(request: Request) -> RequestBase | MapfRequestBase | BatchRequestBase:
    """The body of ``POST /v1/jobs``: a MAPF request when its object has ``agents``, a batch
    when it has ``items``, else a plan request (see ``read_request``)."""
    body: RequestBase | MapfRequestBase | BatchRequestBase = await read_request(request, None)
    return body


def _checked_parse(adapter: TypeAdapter[Any], body: bytes, app_state: Any) -> Any:
    """A large body: its arrays pre-counted in bounded memory (``service.precheck``), then
    parsed. Over a limit is LIMIT_EXCEEDED before a single object is built."""
    settings: Settings = app_state.settings
    breach = oversize(
        body,
        max_vertices=settings.max_vertices,
        max_polygons=settings.max_polygons,
        max_cells=settings.max_grid_cells,
    )
    if breach is not None:
        raise limit_exceeded(*breach)
    return adapter.validate_json(body)


async def read_request(request: Request, adapter: TypeAdapter[Any] | None) -> Any:
    """The request body validated by ``adapter`` in one pass (pydantic's JSON parser); None
    chooses by the body (jobs).

    Strict JSON: NaN/Infinity, trailing garbage and non-JSON content types are rejected, and so
    is a body compressed other than by gzip (415; gzip is inflated by
    ``service.compression``); large bodies are validated in a thread so the event loop keeps
    serving other requests. Every POST parses its body with it.
    """
    content_type = request.headers.get("content-type", "application/json")
    media = content_type.split(";", 1)[0].strip().lower()
    if not (media == "application/json" or media.endswith("+json")):
        raise ProblemError(
            415,
            "UNSUPPORTED_MEDIA_TYPE",
            "Unsupported media type",
            "The request body must be JSON sent with Content-Type: application/json "
            f"(got {media!r}).",
            headers={"Accept": "application/json"},
        )
    encoding = request.headers.get("content-encoding", "identity").strip().lower()
    if encoding not in ("", "identity"):
        raise ProblemError(
            415,
            "UNSUPPORTED_MEDIA_TYPE",
            "Unsupported media type",
            f"Content-Encoding {encoding!r} is not supported; send the JSON body uncompressed "
            "or with Content-Encoding: gzip.",
            headers={"Accept-Encoding": "gzip, identity"},
        )
    body = await request.body()
    if not body.strip():
        raise _not_json("A JSON request body is required.")
    if adapter is None:
        adapter = _job_adapter(body)
    try:
        if len(body) > OFF_LOOP_BODY_BYTES:
            return await asyncio.to_thread(_checked_parse, adapter, body, request.app.state)
        return adapter.validate_json(body)
    except ValidationError as exc:
        raise from_validation_errors(exc.errors(include_url=False)) from None


def _job_adapter(body: bytes) -> TypeAdapter[Any]:
    """Jobs take three bodies, told apart by a top-level member: ``agents`` (MAPF), ``items``
    (a batch), else a plan request."""
    keys: tuple[bytes, ...] = tuple(k for k in (b'"agents"', b'"items"') if k in body)
    if keys:
        try:
            data = from_json(body)
        except ValueError:
            data = None  # not JSON: the plan adapter reports it
        if isinstance(data, dict):
            if "agents" in data:
                return mapf_request_adapter
            if "items" in data:
                return batch_request_adapter
    return plan_request_adapter


async def plan_now(
    app_state: Any, request: RequestBase, owner: str | None = None
) -> dict[str, Any]:
    """Plan ``request`` now; the wire result on success, else raise its ``ProblemError``.
    ``owner``: the API key's name (a map ``{"id": ...}`` must be that key's)."""
    settings: Settings = app_state.settings
    registered = await resolve_map(app_state, request.map, owner)  # {"id": ...}: 404 if unknown
    cap = settings.sync_time_limit_s
    if map_size(request) > OFF_LOOP_MAP_SIZE:  # parsing a big map must not stall the loop
        task = await asyncio.to_thread(to_task, request, settings, time_cap_s=cap)
    else:
        task = to_task(request, settings, time_cap_s=cap, registered=registered)
    metrics = getattr(app_state, "metrics", None)
    try:
        result = await run_now(app_state, task)
    except ProblemError as exc:  # TIMEOUT past the hard cap, OVERLOADED, WORKER_LOST
        if metrics is not None:
            metrics.observe_plan(task.algorithm, exc.code, None)
        raise
    if not isinstance(result, PlanResult):
        raise TypeError("a plan task answered a MAPF result")
    if metrics is not None:
        metrics.observe_plan(task.algorithm, result.status.value, result.planning_time_ms)
    wire = result_to_wire(result, include_field=request.include_field)
    if result.status is not Status.SOLVED or result.path is None:
        detail = result.message or describe_status(result.status, request)
        raise from_status(result.status, detail, extra=failure_members(wire))
    return wire


async def run_now(app_state: Any, task: AnyTask) -> AnyResult:
    """Run ``task`` in the pool under the hard cap (``POST /v1/plan``, ``POST /v1/mapf``):
    TIMEOUT past it, WORKER_LOST (503) if its worker died."""
    settings: Settings = app_state.settings
    backend: LocalBackend = app_state.backend
    hard_cap = task.time_limit_s + settings.hard_cap_grace_s
    jobs = getattr(app_state, "jobs", None)  # shares the pool's slots and queue limit with jobs

    started = False  # did the task get a pool slot before the hard cap?

    async def run_in_slot() -> AnyResult:
        nonlocal started
        async with jobs.slot() if jobs is not None else contextlib.nullcontext():
            started = True
            try:
                return await backend.run(task)
            except WorkerLost as exc:
                if exc.suspect:
                    raise
            # innocent: another task's worker died (or was reaped) and took this one's along;
            # the pool is rebuilt, so run it again once, within the same hard cap
            return await backend.run(task)

    try:
        async with asyncio.timeout(hard_cap):  # unlike wait_for, no extra task per request
            return await run_in_slot()
    except TimeoutError:
        dispatched = getattr(backend, "dispatched", None)  # a spare slot waits in the backend
        if not started or (dispatched is not None and not dispatched(task.task_id)):
            # overload, not the client's fault: it never reached a worker
            retry = jobs.retry_after_s() if jobs is not None else 1
            raise ProblemError(
                503,
                "OVERLOADED",
                "Service overloaded",
                f"No worker became free within the hard cap of {hard_cap:g} s; retry in {retry} s.",
                headers={"Retry-After": str(retry)},
            ) from None
        backend.cancel(task.task_id)
        reap = getattr(backend, "reap_later", None)  # killed if it ignores its stop flag
        if reap is not None:
            reap(task.task_id, settings.hard_cap_grace_s)
        raise ProblemError(
            422,
            "TIMEOUT",
            "Planning timed out",
            f"No answer from the planner within the hard cap of {hard_cap:g} s.",
        ) from None
    except WorkerLost as exc:
        raise ProblemError(
            503,
            "WORKER_LOST",
            "Worker lost",
            f"{exc}; the pool was restarted, retry the request.",
            headers={"Retry-After": "1"},
        ) from None


def describe_status(status: Status, request: RequestBase) -> str:
    """A one-line explanation of a failed status that names the offending point."""
    point = request.start if status.value.startswith("START") else request.goal
    which = "Start" if status.value.startswith("START") else "Goal"
    xy = f"[{point[0]:g}, {point[1]:g}]"
    if status in (Status.START_OUTSIDE_MAP, Status.GOAL_OUTSIDE_MAP):
        return f"{which} {xy} is outside the map."
    if status in (Status.START_OCCUPIED, Status.GOAL_OCCUPIED):
        radius = f" (robot radius {request.robot_radius:g} m)" if request.robot_radius else ""
        return f"{which} {xy} is inside an obstacle{radius}."
    if status is Status.TIMEOUT:
        return "The planner ran out of time before it found a path."
    return status.value


async def _disconnect(receive: Receive) -> Message:
    """The client's ``http.disconnect`` (a GET's empty ``http.request`` is skipped)."""
    while True:
        message = await receive()
        if message.get("type") == "http.disconnect":
            return message


async def until_disconnect(work: Awaitable[T], receive: Receive) -> T | None:
    """Await ``work`` while watching the connection (the body is read, or skipped): when the
    client disconnects first, ``work`` is cancelled (its planner stopped, its pool slot or
    queue place freed) and None is returned; the caller then sends nothing."""
    task = asyncio.current_task()
    assert task is not None
    gone = False

    def on_message(watch: asyncio.Task[Message]) -> None:
        nonlocal gone
        if not watch.cancelled() and watch.exception() is None:
            if watch.result().get("type") == "http.disconnect":
                gone = True
                task.cancel()

    watch = asyncio.ensure_future(_disconnect(receive))
    watch.add_done_callback(on_message)
    try:
        return await work
    except asyncio.CancelledError:
        if gone:
            task.uncancel()
            return None
        raise
    finally:
        watch.remove_done_callback(on_message)
        watch.cancel()
