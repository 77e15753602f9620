"""``DaskBackend``: planning on a Dask cluster (``PLANNER_BACKEND=dask``).

Same contract as ``LocalBackend`` (the job manager and ``POST /v1/plan`` cannot tell them apart):

- Cluster: with no scheduler address an in-process ``distributed.LocalCluster`` (one process per
  worker, one thread each, nannies restart dead workers); with ``PLANNER_DASK_SCHEDULER`` the
  client connects to that scheduler and its workers (started with ``python -m
  service.dask_cluster worker``, see the README). The API must reach the workers' addresses.
- Calls: a plan is one request to the ``RUN_HANDLER`` of a worker this backend picks (the
  least busy one the scheduler lists), on the client's connection pool, answered on the same
  connection – the way ``distributed``'s actors call their worker. A task through the
  scheduler costs four more hand-overs between processes and threads (client → scheduler →
  worker → scheduler → client): a tiny plan one at a time took 5–7 ms that way against ~2 ms
  this way, ~1 ms more than the local pool (``benchmarks/load.py``'s ``dask_overhead``).
- Each API replica balances its own calls: replicas sharing one cluster can send two plans to
  one worker at once, and the second waits in that worker's thread. The scheduler keeps the
  cluster: membership, restarts, plugins, the progress events and the cancel flags.
- Warm-up: the ``WarmUp`` worker plugin installs the handler and compiles every numba kernel
  on every worker, including workers that join or restart later.
- Progress: workers ``log_event`` numbered batches on one topic; the client's topic handler
  runs on the event loop and calls each task's listener once per iteration. The answer says how
  many batches were sent and the call waits (at most ``PROGRESS_WAIT_S``) until all of them
  have arrived, so every progress event comes before the result.
- Cancel: a ``distributed.Event`` per call (polled by the worker's budget).
- Hard cap: ``reap`` sets the event, waits the grace period, then restarts the worker running
  the call (``Client.restart_workers``); the call fails as lost.
- Streams: ``distributed`` batches each stream's messages with a hard-coded interval (10 ms
  client → scheduler, 5 ms scheduler → worker); ``dask_streams`` shortens them to 0.5 ms on the
  client, the scheduler (a scheduler plugin) and the workers (the warm-up plugin).
- Crash triage: a worker that dies during a call closes its connection, and the call fails at
  once with ``WorkerLost(suspect=True)``; calls on other workers are untouched. The job manager
  retries it (a fresh key) and fails it with ``WORKER_LOST`` after the second death, as with the
  local pool. A worker that cannot be reached before the call was sent is skipped (the plan
  never started) and the call goes to another worker; one the scheduler drops while a call
  runs there (frozen, cut off) fails that call with ``WorkerLost``. A pooled connection to a
  worker that died while idle fails like a death during the call (the job is retried once).
- A call whose caller gave up (the job manager's hard cap, a client that went away) stays in
  flight until the worker answers: its worker counts as busy and ``reap`` can restart it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import replace
from typing import Any, cast

import dask
from distributed import Client, Event, LocalCluster
from distributed.core import send_recv
from distributed.protocol.serialize import to_serialize

from planners.problem import PlanResult, Progress
from service.backends import with_map_on_miss
from service.backends.dask_streams import StreamIntervals, shorten
from service.backends.dask_worker import (
    PROGRESS_TOPIC,
    RUN_HANDLER,
    WarmUp,
    cancel_event_name,
)
from service.backends.local import WorkerLost
from service.worker import Task

log = logging.getLogger("service.backends.dask")

DASK_CONFIG = {
    "distributed.scheduler.allowed-failures": 0,  # a task that kills its worker fails at once
    "distributed.worker.daemon": False,  # workers' own processes (none here) may fork
    "distributed.admin.tick.limit": "30s",  # a long numba call does not warn every 3 s
    # the scheduler keeps this many events per topic (and streams as many recent batches)
    "distributed.admin.low-level-log-length": 64,
}
CONNECT_TIMEOUT_S = 3.0  # a worker that does not accept a connection this long is skipped
PROGRESS_WAIT_S = 1.0  # the longest a finished call waits for its last progress batches
NO_WORKER_POLL_S = 0.05  # how often a call with no worker to go to looks again
NO_HANDLER_TRIES = 20  # answers without a handler (50 ms apart) before a worker is skipped
GONE_S = 30.0  # the longest a dead worker's address is skipped while the scheduler lists it


class DaskBackend:
    def __init__(self, workers: int, *, scheduler: str | None = None, warm: bool = True):
        self.workers = workers
        self.scheduler = scheduler
        self.warm = warm
        self._cluster: Any = None  # LocalCluster (distributed's API is mostly unannotated)
        self._client: Any = None  # Client
        self._keys: dict[str, str] = {}  # task_id → key of its newest call
        self._listeners: dict[str, Callable[[Progress], None]] = {}
        self._where: dict[str, str] = {}  # key → address of the worker running the call
        self._busy: dict[str, int] = {}  # worker address → calls in flight there
        self._arrived: dict[str, int] = {}  # key → progress batches received
        self._waiting: dict[str, tuple[int, asyncio.Future[None]]] = {}  # key → (wanted, done)
        self._pids: dict[str, int] = {}  # task_id → worker process running it (reported)
        self._workers: dict[str, int] = {}  # worker address → pid (refreshed every second)
        self._gone: dict[str, float] = {}  # address of a dead worker → until when it is skipped
        self._reaped: set[str] = set()  # keys of calls whose worker ``reap`` restarted
        self._comms: dict[str, Any] = {}  # key → comm of a call in flight (at ``_where[key]``)
        self._calls = 0  # round robin among idle workers
        self._freed = asyncio.Event()  # set whenever a call ends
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
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(PROGRESS_TOPIC)
            await client.close()
        cluster, self._cluster = self._cluster, None
        if cluster is not None:
            await cluster.close()

    def healthy(self) -> bool:
        client = self._client
        if client is None or self._closed or client.status != "running":
            return False
        return any(a not in self._gone for a in self._workers)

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
        key = f"plan-{task.task_id}-{uuid.uuid4().hex[:12]}"
        self._keys[task.task_id] = key
        if on_progress is not None:
            self._listeners[task.task_id] = on_progress
        submitted = replace(task, progress=on_progress is not None)
        self._arrived[key] = 0
        # The call runs on while its caller may give up: its worker stays busy, and ``reap``
        # can find it, until the worker answers (or dies, or is restarted).
        call = asyncio.ensure_future(self._answer(key, submitted))
        call.add_done_callback(lambda _: self._forget(task.task_id, key))
        try:
            return await asyncio.shield(call)
        except asyncio.CancelledError:  # the caller gave up: stop the planner
            if not call.done():
                if self._keys.get(task.task_id) == key:
                    self._listeners.pop(task.task_id, None)
                call.add_done_callback(_retrieved)
                asyncio.ensure_future(self._abandon(key))
            raise

    async def _answer(self, key: str, task: Task) -> PlanResult:
        answer = await self._call(key, task)
        if answer.get("batches", 0) > self._arrived.get(key, 0):
            await self._progress_arrived(key, int(answer["batches"]))
        if answer["status"] != "OK":
            raise answer["exception"]  # the planner's own error, unchanged
        return cast(PlanResult, answer["result"])

    def _forget(self, task_id: str, key: str) -> None:
        """A call is over (answered, failed or lost): drop what was kept for it."""
        self._where.pop(key, None)
        self._reaped.discard(key)
        self._arrived.pop(key, None)
        self._waiting.pop(key, None)
        self._comms.pop(key, None)
        if self._keys.get(task_id) == key:
            del self._keys[task_id]
            self._listeners.pop(task_id, None)
            self._pids.pop(task_id, None)

    async def _call(self, key: str, task: Task) -> dict[str, Any]:
        """One plan on one worker: the handler's answer. A worker that cannot be reached is
        left out and the next one tried; one that dies during the call (or that the scheduler
        drops meanwhile) raises ``WorkerLost``."""
        pool = self.client.rpc
        unready = 0
        while True:
            address = await self._pick()
            self._where[key] = address
            self._busy[address] = self._busy.get(address, 0) + 1
            try:
                try:
                    comm = await pool.connect(address, timeout=CONNECT_TIMEOUT_S)
                except OSError:
                    log.warning("Dask worker %s cannot be reached; trying another", address)
                    self._lost(address)
                    continue
                self._comms[key] = comm
                try:
                    answer = await send_recv(comm, op=RUN_HANDLER, task=to_serialize(task), key=key)
                except OSError as exc:
                    self._lost(address)
                    raise WorkerLost("the Dask worker running this task died") from exc
                finally:
                    self._comms.pop(key, None)
                    pool.reuse(address, comm)
            finally:
                self._busy[address] -= 1
                self._freed.set()
            if key in self._reaped:  # its worker was restarted while it ran: its answer is moot
                raise WorkerLost("the Dask worker running this task was restarted")
            if isinstance(answer, dict) and "status" in answer:
                return answer
            # no handler (a worker still setting up its plugins): the plan did not start there
            unready += 1
            if unready >= NO_HANDLER_TRIES:
                log.warning("Dask worker %s has no planning handler (is this package installed "
                            "there, at the API's version?); skipping it", address)  # fmt: skip
                self._lost(address)
                unready = 0
            await asyncio.sleep(NO_WORKER_POLL_S)

    async def _pick(self) -> str:
        """The address of an idle live worker (round robin among them); waits, first come
        first served, while every worker is busy or there is none – like the local pool, a
        plan goes to the first worker that is free, never into a busy worker's queue."""
        while True:
            idle = sorted(a for a in self._workers if a not in self._gone and not self._busy.get(a))
            if idle:
                self._calls += 1
                return idle[self._calls % len(idle)]
            if self._closed:
                raise RuntimeError("the Dask backend is not running")
            self._freed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._freed.wait(), NO_WORKER_POLL_S)

    def _lost(self, address: str) -> None:
        """Route no more calls to ``address``: until the scheduler lists it no more, or for
        ``GONE_S`` (a worker restarted on a fixed port comes back under the same address)."""
        self._gone[address] = time.monotonic() + GONE_S

    async def _progress_arrived(self, key: str, wanted: int) -> None:
        """Wait (at most ``PROGRESS_WAIT_S``) until ``wanted`` progress batches of ``key`` have
        been delivered: they travel through the scheduler, the answer does not."""
        done = asyncio.get_running_loop().create_future()
        self._waiting[key] = (wanted, done)
        try:
            await asyncio.wait_for(done, PROGRESS_WAIT_S)
        except TimeoutError:
            log.warning("the last progress of %s did not arrive within %g s", key,
                        PROGRESS_WAIT_S)  # fmt: skip

    @property
    def pids(self) -> list[int]:
        """Worker processes of the cluster, as the scheduler knows them."""
        return [] if self._closed else sorted(self._workers.values())

    def pid_of(self, task_id: str) -> int | None:
        """The worker process running ``task_id``, once its task has reported in."""
        return self._pids.get(task_id)

    async def _abandon(self, key: str) -> None:
        with contextlib.suppress(Exception):
            await Event(cancel_event_name(key), client=self.client).set()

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
        the worker still running it. True if a worker was restarted."""
        key = self._keys.get(task_id)
        if key is None:
            return False
        self.cancel(task_id)
        deadline = time.monotonic() + grace_s
        while self._keys.get(task_id) == key and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        address = self._where.get(key)
        if self._keys.get(task_id) != key or self._closed or address is None:
            return False
        log.warning(
            "task %s ignored its stop flag for %g s; restarting worker %s",
            task_id,
            grace_s,
            address,
        )
        self._lost(address)
        self._reaped.update(k for k, a in self._where.items() if a == address)
        await self.client.restart_workers([address], raise_for_error=False)
        return True

    # -- internals ------------------------------------------------------------------------
    async def _refresh_workers(self) -> None:
        """The scheduler's worker list (an asynchronous client caches no per-worker info)."""
        shorten(self.client.scheduler_comm)  # a reconnected client has a new stream
        identity = await self.client.scheduler.identity(n_workers=-1)
        addresses = set(identity.get("workers", {}))
        now = time.monotonic()
        self._gone = {a: t for a, t in self._gone.items() if a in addresses and t > now}
        known = {a: pid for a, pid in self._workers.items() if a in addresses}
        new = sorted(addresses - set(known) - set(self._gone))
        if new:  # a worker joined (or restarted): ask it for its pid, once
            pids = await asyncio.wait_for(self.client.run(os.getpid, workers=new), 10)
            known.update({a: int(pid) for a, pid in pids.items()})
        self._workers = known
        self._busy = {a: n for a, n in self._busy.items() if n or a in known}
        for key, comm in list(self._comms.items()):
            address = self._where.get(key)
            if address is not None and address not in addresses:  # dropped: dead, frozen, cut off
                self._lost(address)
                comm.abort()  # its call fails with WorkerLost instead of waiting for ever

    async def _watch_workers(self) -> None:
        while not self._closed:
            await asyncio.sleep(1.0)
            try:
                await self._refresh_workers()
            except Exception:  # the scheduler is away: not healthy until it answers again
                self._workers = {}

    def _on_event(self, event: tuple[float, dict[str, Any]]) -> None:
        _, message = event
        task_id, key = str(message.get("task")), message.get("key")
        if self._keys.get(task_id) != key:
            return  # finished, or an older call of a retried task
        key = str(key)
        self._arrived[key] = arrived = self._arrived.get(key, 0) + 1
        if message.get("pid"):
            self._pids[task_id] = int(message["pid"])
        listener = self._listeners.get(task_id)
        if listener is not None:
            try:
                for fields in message.get("batch", ()):
                    listener(Progress(*fields))
            except Exception:
                log.exception("progress listener of task %s failed", task_id)
        wanted, done = self._waiting.get(key, (0, None))
        if done is not None and arrived >= wanted and not done.done():
            done.set_result(None)


def _retrieved(call: asyncio.Future[Any]) -> None:
    """Done callback of a call whose caller gave up: nobody awaits its outcome."""
    if not call.cancelled():
        call.exception()
