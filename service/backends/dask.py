"""``DaskBackend``: planning on a Dask cluster (``PLANNER_BACKEND=dask``).

Same contract as ``LocalBackend`` (the job manager and ``POST /v1/plan`` cannot tell them apart):

- Cluster: with no scheduler address an in-process ``distributed.LocalCluster`` (one process per
  worker, one thread each, nannies restart dead workers); with ``PLANNER_DASK_SCHEDULER`` the
  client connects to that scheduler and its workers (started with ``python -m
  service.dask_worker``, see the README).
- Warm-up: the ``WarmUp`` worker plugin compiles every numba kernel on every worker, including
  workers that join or restart later.
- Progress: workers ``log_event`` batches on one topic; the client's topic handler runs on the
  event loop and calls each task's listener once per iteration.
- Results: a worker pushes a result of up to 64 KiB (pickled) on a second topic and the task
  returns None, so a task costs no gather round trip (client → scheduler → worker and back);
  a larger result is gathered as usual. The client waits for whichever comes first: the
  pushed result, or the future's end (a failure, or a result too large to push).
- Cancel: a ``distributed.Event`` per submission (polled by the worker's budget).
- Hard cap: ``reap`` sets the event, waits the grace period, then restarts the worker still
  processing the task (``Client.restart_workers``); the task fails as lost.
- Streams: ``distributed`` batches each stream's messages with a hard-coded interval (10 ms
  client → scheduler, 5 ms scheduler → worker); ``dask_streams`` shortens them to 0.5 ms on the
  client, the scheduler (a scheduler plugin) and the workers (the warm-up plugin).
- Crash triage: the scheduler runs with ``allowed-failures = 0``, so a task whose worker dies
  fails at once with ``KilledWorker`` → ``WorkerLost(suspect=True)``; tasks on other workers are
  untouched. The job manager retries it (a fresh key) and fails it with ``WORKER_LOST`` after
  the second death, as with the local pool.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import pickle
import time
import uuid
from collections.abc import Callable
from dataclasses import replace
from typing import Any, cast

import dask
from distributed import Client, Event, LocalCluster
from distributed.client import FutureCancelledError
from distributed.client import _wait as settled  # what distributed.wait awaits, our client's
from distributed.scheduler import KilledWorker

from planners.problem import PlanResult, Progress
from service.backends import with_map_on_miss
from service.backends.dask_streams import StreamIntervals, shorten
from service.backends.dask_worker import (
    PROGRESS_TOPIC,
    RESULT_TOPIC,
    WarmUp,
    cancel_event_name,
    execute,
)
from service.backends.local import WorkerLost
from service.worker import Task

log = logging.getLogger("service.backends.dask")

DASK_CONFIG = {
    "distributed.scheduler.allowed-failures": 0,  # a task that kills its worker fails at once
    "distributed.worker.daemon": False,  # workers' own processes (none here) may fork
    "distributed.admin.tick.limit": "30s",  # a long numba call does not warn every 3 s
    # the scheduler keeps this many events per topic (and streams as many recent batches):
    # pushed results are up to 64 KiB each (dask_worker.PUSH_MAX_BYTES)
    "distributed.admin.low-level-log-length": 64,
}


class DaskBackend:
    def __init__(self, workers: int, *, scheduler: str | None = None, warm: bool = True):
        self.workers = workers
        self.scheduler = scheduler
        self.warm = warm
        self._cluster: Any = None  # LocalCluster (distributed's API is mostly unannotated)
        self._client: Any = None  # Client
        self._keys: dict[str, str] = {}  # task_id → key of its newest submission
        self._listeners: dict[str, Callable[[Progress], None]] = {}
        self._pushed: dict[str, asyncio.Future[bytes]] = {}  # key → its pushed result
        self._pids: dict[str, int] = {}  # task_id → worker process running it (reported)
        self._workers: dict[str, int] = {}  # worker address → pid (refreshed every second)
        self._watch: asyncio.Task[None] | None = None
        self._reapers: set[asyncio.Task[bool]] = set()
        self._closed = False

    @property
    def client(self) -> Any:
        if self._client is None or self._closed:
            raise RuntimeError("the Dask backend is not running")
        return self._client

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Start (or connect to) the cluster and wait for warmed-up workers."""
        self._closed = False
        dask.config.set(DASK_CONFIG)
        if self.scheduler is None:
            self._cluster = await LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                asynchronous=True,
                dashboard_address=None,
                # no dashboard, and the scheduler's health/metrics HTTP server on a free port
                # (it defaults to 8787, so a second cluster on the machine failed to start)
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                host="127.0.0.1",
                silence_logs=logging.WARNING,
            )
            self._client = await Client(self._cluster, asynchronous=True)
        else:
            self._client = await Client(self.scheduler, asynchronous=True)
        shorten(self._client.scheduler_comm)  # see dask_streams: 10 ms → 0.5 ms
        try:  # a remote scheduler unpickles the plugin: it needs this package installed
            await self._client.register_plugin(StreamIntervals())
        except Exception:
            log.warning("the Dask scheduler refused the stream-interval plugin; its streams "
                        "keep distributed's batching intervals", exc_info=True)  # fmt: skip
        await self._client.register_plugin(WarmUp(self.warm))
        await self._client.wait_for_workers(1 if self.scheduler else self.workers)
        self._client.subscribe_topic(PROGRESS_TOPIC, self._on_event)
        self._client.subscribe_topic(RESULT_TOPIC, self._on_result)
        await self._refresh_workers()
        self._watch = asyncio.get_running_loop().create_task(self._watch_workers())

    async def close(self) -> None:
        self._closed = True
        for reaper in list(self._reapers):
            reaper.cancel()
        if self._watch is not None:
            self._watch.cancel()
            self._watch = None
        client, self._client = self._client, None
        if client is not None:
            for key in list(self._keys.values()):
                with contextlib.suppress(Exception):
                    await Event(cancel_event_name(key), client=client).set()
            for topic in (PROGRESS_TOPIC, RESULT_TOPIC):
                with contextlib.suppress(Exception):
                    client.unsubscribe_topic(topic)
            await client.close()
        cluster, self._cluster = self._cluster, None
        if cluster is not None:
            await cluster.close()

    def healthy(self) -> bool:
        client = self._client
        if client is None or self._closed or client.status != "running":
            return False
        return bool(self._workers)

    # -- planning -------------------------------------------------------------------------
    async def run(
        self, task: Task, *, on_progress: Callable[[Progress], None] | None = None
    ) -> PlanResult:
        """Plan ``task`` on the cluster. Raises the planner's ``InvalidInput`` unchanged and
        ``WorkerLost`` if the worker running it died. A registered map is sent only to a worker
        that lacks it (``with_map_on_miss``)."""
        # with_map_on_miss hands back the Task it was given (with or without the map)
        return await with_map_on_miss(lambda t: self._run_once(cast(Task, t), on_progress), task)

    async def _run_once(
        self, task: Task, on_progress: Callable[[Progress], None] | None
    ) -> PlanResult:
        client = self.client
        key = f"plan-{task.task_id}-{uuid.uuid4().hex[:12]}"
        self._keys[task.task_id] = key
        if on_progress is not None:
            self._listeners[task.task_id] = on_progress
        submitted = replace(task, progress=on_progress is not None)
        pushed: asyncio.Future[bytes] = asyncio.get_running_loop().create_future()
        self._pushed[key] = pushed
        future = client.submit(execute, submitted, key, True, key=key, pure=False, retries=0)
        done = asyncio.ensure_future(settled(future))
        try:
            # The pushed result (on the worker's stream, ahead of the task's end) or, for a
            # failure or a result too large to push, the future's end.
            await asyncio.wait({pushed, done}, return_when=asyncio.FIRST_COMPLETED)
            if pushed.done():
                return cast(PlanResult, pickle.loads(pushed.result()))
            result: PlanResult | None = await future  # raises the task's exception
            if result is None:  # pushed, but the event did not arrive (cannot happen)
                raise WorkerLost("the task's result was lost on the cluster", suspect=False)
            return result
        except KilledWorker as exc:
            raise WorkerLost("the Dask worker running this task died") from exc
        except FutureCancelledError as exc:
            raise WorkerLost("the task was cancelled on the cluster", suspect=False) from exc
        except asyncio.CancelledError:  # the caller gave up: stop the planner, drop the task
            asyncio.ensure_future(self._abandon(client, key, future))
            raise
        finally:
            done.cancel()
            if done.done() and not done.cancelled():
                done.exception()  # retrieved (a cancelled future raises FuturesCancelledError)
            self._pushed.pop(key, None)
            if self._keys.get(task.task_id) == key:
                del self._keys[task.task_id]
                self._listeners.pop(task.task_id, None)
                self._pids.pop(task.task_id, None)
            future.release()

    @property
    def pids(self) -> list[int]:
        """Worker processes of the cluster, as the scheduler knows them."""
        return [] if self._closed else sorted(self._workers.values())

    def pid_of(self, task_id: str) -> int | None:
        """The worker process running ``task_id``, once its task has reported in."""
        return self._pids.get(task_id)

    @staticmethod
    async def _abandon(client: Any, key: str, future: Any) -> None:
        with contextlib.suppress(Exception):
            await Event(cancel_event_name(key), client=client).set()
            await future.cancel()

    def cancel(self, task_id: str) -> None:
        """Set the task's cancel event (no-op for unknown or finished tasks)."""
        key = self._keys.get(task_id)
        if key is None or self._client is None or self._closed:
            return
        event = Event(cancel_event_name(key), client=self._client)
        asyncio.ensure_future(event.set())

    def reap_later(self, task_id: str, grace_s: float) -> None:
        if self._client is None or self._closed:
            return
        reaper = asyncio.get_running_loop().create_task(self.reap(task_id, grace_s))
        self._reapers.add(reaper)
        reaper.add_done_callback(self._reapers.discard)

    async def reap(self, task_id: str, grace_s: float) -> bool:
        """Stop a task past its hard cap: set its cancel event, wait ``grace_s``, then restart
        the worker still processing it. True if a worker was restarted."""
        key = self._keys.get(task_id)
        if key is None:
            return False
        self.cancel(task_id)
        deadline = time.monotonic() + grace_s
        while self._keys.get(task_id) == key and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self._keys.get(task_id) != key or self._closed:
            return False
        processing: dict[str, Any] = await self.client.processing()
        holders = [address for address, keys in processing.items() if key in keys]
        if not holders:
            return False
        log.warning(
            "task %s ignored its stop flag for %g s; restarting worker %s",
            task_id,
            grace_s,
            holders,
        )
        await self.client.restart_workers(holders, raise_for_error=False)
        return True

    # -- internals ------------------------------------------------------------------------
    async def _refresh_workers(self) -> None:
        """The scheduler's worker list (an asynchronous client caches no per-worker info)."""
        shorten(self.client.scheduler_comm)  # a reconnected client has a new stream
        identity = await self.client.scheduler.identity(n_workers=-1)
        addresses = set(identity.get("workers", {}))
        known = {a: pid for a, pid in self._workers.items() if a in addresses}
        new = sorted(addresses - set(known))
        if new:  # a worker joined (or restarted): ask it for its pid, once
            pids = await asyncio.wait_for(self.client.run(os.getpid, workers=new), 10)
            known.update({a: int(pid) for a, pid in pids.items()})
        self._workers = known

    async def _watch_workers(self) -> None:
        while not self._closed:
            await asyncio.sleep(1.0)
            try:
                await self._refresh_workers()
            except Exception:  # the scheduler is away: not healthy until it answers again
                self._workers = {}

    def _on_result(self, event: tuple[float, dict[str, Any]]) -> None:
        _, message = event
        waiter = self._pushed.get(str(message.get("key")))
        if waiter is not None and not waiter.done():
            waiter.set_result(message["result"])

    def _on_event(self, event: tuple[float, dict[str, Any]]) -> None:
        _, message = event
        task_id = str(message.get("task"))
        if self._keys.get(task_id) != message.get("key"):
            return  # finished, or an older submission of a retried task
        if message.get("pid"):
            self._pids[task_id] = int(message["pid"])
        listener = self._listeners.get(task_id)
        if listener is None:
            return
        try:
            for fields in message.get("batch", ()):
                listener(Progress(*fields))
        except Exception:
            log.exception("progress listener of task %s failed", task_id)
