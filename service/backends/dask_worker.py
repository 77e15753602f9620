"""What runs on a Dask worker: the worker plugin that warms numba, and the task function.

Imported by the workers (tasks refer to ``execute`` by module path), so it imports only
``planners``, ``service.worker`` (stdlib + planners) and ``distributed``.

- Cancel: a ``distributed.Event`` named after the task's key; the budget's stop check asks the
  scheduler at most every ``CANCEL_POLL_S`` (one RPC), so a cancel lands within that time.
- Result: pickled and sent to the client with ``Worker.log_event`` on ``RESULT_TOPIC`` (the
  task then returns None), so the client needs no gather round trip (client → scheduler →
  worker and back) per task; a result larger than ``PUSH_MAX_BYTES`` is returned as usual.
- Progress: batches of ``Progress`` field tuples sent with
  ``Worker.log_event`` on the task's topic's shared channel, at most one per
  ``PROGRESS_INTERVAL_S``; the client subscribes to the topic (``Client.subscribe_topic``).
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import pickle
import time
from typing import Any

from distributed import Event, get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from planners.problem import Budget
from planners.runner import warm_up
from service.backends.dask_streams import shorten
from service.worker import PROGRESS_INTERVAL_S, AnyResult, AnyTask, plan_task

PROGRESS_TOPIC = "planner-progress"
RESULT_TOPIC = "planner-result"
CANCEL_POLL_S = 0.1
# Results up to this size travel on the worker's stream; the scheduler keeps the last
# ``distributed.admin.low-level-log-length`` events of a topic (set low in DASK_CONFIG).
PUSH_MAX_BYTES = 64 * 1024


def cancel_event_name(key: str) -> str:
    return f"planner-cancel-{key}"


class WarmUp(WorkerPlugin):
    """Compile (load from cache) every numba kernel when a worker starts, before any task, and
    shorten the worker's stream interval (``dask_streams``)."""

    name = "planner-warm-up"

    def __init__(self, warm: bool = True) -> None:
        self.warm = warm

    async def setup(self, worker: Any) -> None:
        shorten(worker.batched_stream)  # the worker's stream to the scheduler: 2 ms → 0.5 ms
        if self.warm:  # in a thread: the worker's event loop keeps sending heartbeats
            await asyncio.to_thread(warm_up)


def execute(task: AnyTask, key: str, push: bool = False) -> AnyResult | None:
    """Plan ``task`` under its budget on this worker (the Dask twin of ``service.worker``).
    With ``push``, a result of at most ``PUSH_MAX_BYTES`` pickled is sent on ``RESULT_TOPIC``
    (after the last progress batch, before the task ends) and None is returned."""
    worker = get_worker()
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

    def flush() -> None:
        if batch:
            # A copy: log_event serialises on the worker's event loop, later, from this thread.
            message = {"task": task.task_id, "key": key, "pid": os.getpid(), "batch": batch[:]}
            worker.log_event(PROGRESS_TOPIC, message)
            batch.clear()

    def progress(p: Any) -> None:
        batch.append(list(dataclasses.astuple(p)))  # every field, in order (msgpack-able)
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL_S:
            last[0] = now
            flush()

    budget = Budget(task.time_limit_s, stop=stop, progress=progress if task.progress else None)
    if task.progress:  # who runs it, at once (crash triage and tests find the process)
        worker.log_event(PROGRESS_TOPIC, {"task": task.task_id, "key": key, "pid": os.getpid()})
    try:
        result = plan_task(task, budget)
    finally:
        flush()
    if push:
        data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
        if len(data) <= PUSH_MAX_BYTES:
            worker.log_event(RESULT_TOPIC, {"key": key, "result": data})
            return None
    return result


def dask_setup(worker: Any) -> None:
    """``dask worker --preload service.backends.dask_worker``: warm numba before the worker
    joins (the ``WarmUp`` plugin the API registers would do it on joining, too)."""
    warm_up()
