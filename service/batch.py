"""Batches: many start/goal items on one map (``POST /v1/batch``, and batch jobs).

The map is resolved (``{"id": ...}``) or normalised once (an inline map gets its content digest,
as if registered, but is not stored); every item is then a task on that map by id, so each
worker receives and prepares the map once (``service.worker``'s cache) and every further item
pays only its own search. Items go to the pool in chunks (``BatchChunk``: a few items planned
one after the other in one worker, about four chunks per worker) pulled by ``workers``
coroutines, so a batch pays a few round trips instead of one per item. An item's failure (no
path, occupied goal, timeout, a limit) is that item's problem, never the batch's.
``time_limit_s`` is the whole batch's deadline: an item gets the time left when it starts, and
items the deadline overtakes are ``TIMEOUT`` without running.
"""

from __future__ import annotations

import asyncio
import math
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Any

from planners.problem import InvalidInput, PlanResult, Progress, Status
from schemas.batch import BatchRequestBase, plan_request
from service.convert import failure_members, limit_exceeded, map_size, result_to_wire, to_task
from service.errors import ProblemError, from_invalid_input, from_status
from service.maps import RegisteredMap, record_of, resolve_map
from service.planning import OFF_LOOP_MAP_SIZE, describe_status, run_now
from service.settings import Settings
from service.worker import BatchChunk, ChunkResult, Task

ProgressSink = Callable[[Progress], None]
MAX_CHUNK = 16  # items per pool task


@dataclass
class BatchOutcome:
    """A finished batch: its wire result and whether a cancel stopped it."""

    wire: dict[str, Any]
    cancelled: bool = False


@dataclass
class BatchControl:
    """A running batch's cancel switch: items not started yet are not started, running ones
    get their stop flag set."""

    stopped: bool = False
    running: set[str] = field(default_factory=set)  # task ids of the items in the pool

    def stop(self, backend: Any) -> None:
        self.stopped = True
        for task_id in list(self.running):
            backend.cancel(task_id)


@dataclass(frozen=True)
class BatchTask:
    """What the job manager runs for a batch job (instead of one backend task)."""

    task_id: str
    time_limit_s: float  # the batch's deadline (the manager's hard cap adds its grace)
    run: Callable[[ProgressSink | None], Awaitable[BatchOutcome]]
    control: BatchControl


async def batch_map(
    app_state: Any, batch: BatchRequestBase, owner: str | None = None
) -> RegisteredMap:
    """The batch's map, by id (``owner``'s) or normalised once (CPU-bound: big maps in a
    thread)."""
    registered = await resolve_map(app_state, batch.map, owner)
    if registered is not None:
        return registered
    settings: Settings = app_state.settings
    probe = plan_request(batch, batch.items[0])
    try:
        if map_size(probe) > OFF_LOOP_MAP_SIZE:
            record, doc = await asyncio.to_thread(record_of, batch.map, settings)
        else:
            record, doc = record_of(batch.map, settings)
    except InvalidInput as exc:  # the map is under "map." in a batch, as in a plan request
        field = f"map.{exc.field}" if exc.field else "map"
        raise InvalidInput(str(exc), code=exc.code, field=field) from None
    except ProblemError as exc:
        for error in exc.errors or []:
            error["field"] = f"map.{error['field']}".rstrip(".")
        raise
    return RegisteredMap(record.id, record.kind, doc, record)


async def run_batch(
    app_state: Any,
    batch: BatchRequestBase,
    *,
    time_cap_s: float,
    instance: str,
    on_progress: ProgressSink | None = None,
    control: BatchControl | None = None,
    owner: str | None = None,
) -> BatchOutcome:
    """Plan every item; ``app_state`` needs ``settings``, ``backend``, ``maps`` and ``jobs``
    (None: no pool slots per item, as inside a batch job that holds one already); ``owner``:
    the API key's name (a map ``{"id": ...}`` must be that key's)."""
    settings: Settings = app_state.settings
    control = control or BatchControl()
    started = time.monotonic()
    check_batch(batch, settings, time_cap_s=time_cap_s)
    registered = await batch_map(app_state, batch, owner)
    deadline = started + (batch.time_limit_s or time_cap_s)
    results: list[dict[str, Any] | None] = [None] * len(batch.items)
    workers = max(1, min(int(settings.workers), len(batch.items)))
    size = chunk_size(len(batch.items), workers)
    chunks = iter([(i, batch.items[i : i + size]) for i in range(0, len(batch.items), size)])
    done = 0

    async def work() -> None:
        nonlocal done
        for first, items in chunks:  # one shared iterator: each coroutine takes the next chunk
            if control.stopped:
                outcomes = [_failure(item.id, _cancelled(), instance) for item in items]
            else:
                outcomes = await _run_chunk(
                    app_state, batch, items, registered, deadline, time_cap_s, instance, control
                )
            results[first : first + len(items)] = outcomes
            done += len(items)
            if on_progress is not None:
                on_progress(Progress(done, None, (time.monotonic() - started) * 1000.0))

    await asyncio.gather(*(work() for _ in range(workers)))
    items = [r for r in results if r is not None]
    solved = sum(1 for r in items if r["status"] == Status.SOLVED.value)
    wire = {
        "results": items,
        "solved": solved,
        "failed": len(items) - solved,
        "wall_ms": (time.monotonic() - started) * 1000.0,
    }
    return BatchOutcome(wire, cancelled=control.stopped)


def check_batch(batch: BatchRequestBase, settings: Settings, *, time_cap_s: float) -> None:
    if len(batch.items) > settings.max_batch_items:
        raise limit_exceeded(
            "items",
            f"The batch has {len(batch.items)} items; the limit is {settings.max_batch_items} "
            "(PLANNER_MAX_BATCH_ITEMS).",
        )
    if batch.time_limit_s is not None and batch.time_limit_s > time_cap_s:
        raise limit_exceeded(
            "time_limit_s",
            f"time_limit_s is {batch.time_limit_s:g} s; the limit for this endpoint is "
            f"{time_cap_s:g} s.",
        )


def chunk_size(items: int, workers: int) -> int:
    """Items per pool task: about four tasks per worker (few round trips, and still enough
    tasks that the workers finish together), at most ``MAX_CHUNK``."""
    return max(1, min(MAX_CHUNK, math.ceil(items / (4 * workers))))


async def _run_chunk(
    app_state: Any,
    batch: BatchRequestBase,
    items: list[Any],
    registered: RegisteredMap,
    deadline: float,
    time_cap_s: float,
    instance: str,
    control: BatchControl,
) -> list[dict[str, Any]]:
    """Plan ``items`` as one pool task; every item ends as its own result or problem."""
    outcomes: list[dict[str, Any] | None] = [None] * len(items)
    remaining = deadline - time.monotonic()
    if remaining <= 0.001:
        detail = "The batch's time limit ran out before this item started."
        return [_failure(item.id, from_status(Status.TIMEOUT, detail), instance) for item in items]
    requests = [plan_request(batch, item) for item in items]
    tasks: list[tuple[int, Task]] = []
    for k, (item, request) in enumerate(zip(items, requests, strict=True)):
        try:
            task = to_task(
                request, app_state.settings, time_cap_s=time_cap_s, registered=registered
            )
        except ProblemError as exc:  # a limit of this item (its waypoints, ...)
            outcomes[k] = _failure(item.id, exc, instance)
            continue
        except InvalidInput as exc:
            outcomes[k] = _failure(item.id, from_invalid_input(exc), instance)
            continue
        tasks.append((k, replace(task, time_limit_s=min(task.time_limit_s, remaining))))
    if tasks:
        chunk = BatchChunk(uuid.uuid4().hex, tuple(t for _, t in tasks), remaining)
        control.running.add(chunk.task_id)
        try:
            answer: Any = await run_now(app_state, chunk)
        except ProblemError as exc:  # the hard cap, or the worker died: every item's problem
            answer = exc
        finally:
            control.running.discard(chunk.task_id)
        for (k, _), got in zip(tasks, _outcomes(answer, len(tasks)), strict=True):
            outcomes[k] = _item_outcome(items[k].id, requests[k], got, instance)
    return [o for o in outcomes if o is not None]


def _outcomes(answer: Any, n: int) -> list[Any]:
    if isinstance(answer, ChunkResult):
        return list(answer.outcomes)
    return [answer] * n


def _item_outcome(item_id: str, request: Any, got: Any, instance: str) -> dict[str, Any]:
    if isinstance(got, ProblemError):
        return _failure(item_id, got, instance)
    if isinstance(got, InvalidInput):
        return _failure(item_id, from_invalid_input(got), instance)
    if not isinstance(got, PlanResult):
        raise TypeError(f"a batch item answered {type(got).__name__}")
    wire = result_to_wire(got, include_field=request.include_field)
    if got.status is Status.SOLVED and got.path is not None:
        return {"id": item_id, **wire}
    detail = got.message or describe_status(got.status, request)
    problem = from_status(got.status, detail, extra=failure_members(wire))
    return _failure(item_id, problem, instance, status=got.status.value)


def _cancelled() -> ProblemError:
    return from_status(Status.CANCELLED, "The batch was cancelled before this item started.")


def _failure(
    item_id: str, problem: ProblemError, instance: str, *, status: str | None = None
) -> dict[str, Any]:
    return {"id": item_id, "status": status or problem.code, "problem": problem.body(instance)}
