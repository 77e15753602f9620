"""What runs on a Dask worker: the worker plugin that warms numba and installs the planning
handler, and the handler itself.

Imported by the workers (the plugin refers to it by module path), so it imports only
``planners``, ``service.worker`` (stdlib + planners) and ``distributed``.

- Calls: the API calls ``RUN_HANDLER`` on the worker it chose, directly (one request, one
  answer on a pooled connection; ``DaskBackend``), as ``distributed``'s actors do – not through
  the scheduler, which would add four hand-overs between processes and threads per plan. The
  handler runs the plan on the worker's executor thread (one per worker) and answers
  ``{"status": "OK", "result": …, "batches": n}`` or ``{"status": "error", "exception": …}``.
- Cancel: a ``distributed.Event`` named after the call's key; the budget's stop check asks the
  scheduler at most every ``CANCEL_POLL_S`` (one RPC), so a cancel lands within that time.
- Progress: batches of ``Progress`` field tuples sent with ``Worker.log_event`` on
  ``PROGRESS_TOPIC``, at most one per ``PROGRESS_INTERVAL_S``, numbered (``seq``); the answer
  says how many were sent, so the client delivers every batch before the result.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import time
from typing import Any

from distributed import Event
from distributed.diagnostics.plugin import WorkerPlugin
from distributed.protocol.serialize import to_serialize

from planners.problem import Budget
from planners.runner import warm_up
from service.backends.dask_streams import shorten
from service.worker import PROGRESS_INTERVAL_S, AnyResult, AnyTask, plan_task

PROGRESS_TOPIC = "planner-progress"
RUN_HANDLER = "planner_run"
CANCEL_POLL_S = 0.1


def cancel_event_name(key: str) -> str:
    return f"planner-cancel-{key}"


def install(worker: Any) -> None:
    """Give ``worker`` the planning handler (idempotent)."""

    async def handler(task: AnyTask, key: str) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        sent = [0]
        try:
            result = await loop.run_in_executor(worker.executor, execute, worker, task, key, sent)
        except Exception as exc:  # the planner's own errors (InvalidInput, MapMissing, …)
            return {"status": "error", "exception": to_serialize(exc), "batches": sent[0]}
        return {"status": "OK", "result": to_serialize(result), "batches": sent[0]}

    worker.handlers[RUN_HANDLER] = handler


class WarmUp(WorkerPlugin):
    """On every worker, including ones that join or restart later: install the planning
    handler, shorten the worker's stream interval (``dask_streams``) and compile (load from
    cache) every numba kernel."""

    name = "planner-warm-up"

    def __init__(self, warm: bool = True) -> None:
        self.warm = warm

    async def setup(self, worker: Any) -> None:
        install(worker)
        shorten(worker.batched_stream)  # the worker's stream to the scheduler: 2 ms → 0.5 ms
        if self.warm:  # in a thread: the worker's event loop keeps sending heartbeats
            await asyncio.to_thread(warm_up)


def execute(worker: Any, task: AnyTask, key: str, sent: list[int]) -> AnyResult:
    """Plan ``task`` under its budget on ``worker`` (the Dask twin of ``service.worker``);
    ``sent[0]`` counts the progress batches sent (the last one before this returns)."""
    event = Event(cancel_event_name(key), client=worker.client)
    checked = [time.monotonic(), False]  # last poll time, last answer (first poll after 100 ms:
    # a short task never pays a scheduler round trip for its cancel flag)

    def stop() -> bool:
        now = time.monotonic()
        if not checked[1] and now - checked[0] >= CANCEL_POLL_S:
            checked[0] = now
            checked[1] = bool(event.is_set())
        return bool(checked[1])

    batch: list[list[Any]] = []
    last = [-PROGRESS_INTERVAL_S]

    def send(message: dict[str, Any]) -> None:
        sent[0] += 1
        worker.log_event(PROGRESS_TOPIC, {"task": task.task_id, "key": key, "seq": sent[0],
                                          "pid": os.getpid(), **message})  # fmt: skip

    def flush() -> None:
        if batch:
            # A copy: log_event serialises on the worker's event loop, later, from this thread.
            send({"batch": batch[:]})
            batch.clear()

    def progress(p: Any) -> None:
        batch.append(list(dataclasses.astuple(p)))  # every field, in order (msgpack-able)
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL_S:
            last[0] = now
            flush()

    budget = Budget(task.time_limit_s, stop=stop, progress=progress if task.progress else None)
    if task.progress:  # who runs it, at once (crash triage and tests find the process)
        send({})
    try:
        return plan_task(task, budget)
    finally:
        flush()


def dask_setup(worker: Any) -> None:
    """``dask worker --preload service.backends.dask_worker``: install the handler and warm
    numba before the worker joins (the ``WarmUp`` plugin the API registers would do both on
    joining, too)."""
    install(worker)
    warm_up()
