"""The job manager: admission, dispatch to the executor backend, progress, cancellation, retries.

Strategy: every state change happens on the event loop, so the scheduler needs no locks.
``_pump`` runs after anything that frees a pool slot or queues work and hands free slots out
first come, first served to waiting ``/v1/plan`` calls (interactive, with a hard cap) and
queued jobs alike; at most ``workers`` tasks are ever in the backend (plus, for ``/v1/plan``,
``workers`` spares waiting in it, see ``slot``). Live jobs (queued or running)
are held in memory with their latest progress and written through to the store on every state
change; the store is the source of truth for everything else and for recovery.

Worker deaths: the backend raises ``WorkerLost`` for every task of a broken pool. The job is
put back at the head of the queue; a job whose own worker died twice fails with
``WORKER_LOST``. Jobs whose processes the pool merely terminated after another worker died
(``WorkerLost.suspect`` False) are resubmitted without counting a death.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import socket
import time
import uuid
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Protocol

from fastapi import FastAPI
from pydantic import ValidationError

from planners.mapf.instance import MapfResult
from planners.problem import InvalidInput, PlanResult, Progress, Status
from schemas.batch import parse_batch
from schemas.requests import parse_request
from service.backends.local import Task, WorkerLost
from service.batch import BatchControl, BatchOutcome, BatchTask, check_batch, run_batch
from service.convert import failure_members, result_to_wire, to_task
from service.errors import (
    INVALID_INPUT_TITLES,
    ProblemError,
    field_error,
    from_invalid_input,
    from_status,
    from_validation_errors,
)
from service.mapf import (
    is_mapf_request,
    mapf_failure,
    mapf_result_to_wire,
    parse_mapf,
    to_mapf_task,
)
from service.maps import MapRegistry, resolve_map
from service.planning import describe_status
from service.settings import Settings
from service.store import JobRecord, JobState, JobStore, MapStore, Page, SqliteJobStore
from service.worker import MapfTask

log = logging.getLogger(__name__)

PUBLISH_INTERVAL_S = 0.2  # replicas: a running job's progress reaches the others this often
MAX_WORKER_DEATHS = 2  # a job whose worker died this many times fails with WORKER_LOST
# a job running while the service was killed this many times fails with INTERRUPTED (a job
# that takes the whole service down must not do so forever); a restart is not a worker death
MAX_RESTARTS = 5


class Backend(Protocol):
    async def run(
        self, task: Any, *, on_progress: Callable[[Progress], None] | None = None
    ) -> PlanResult | MapfResult: ...

    def cancel(self, task_id: str) -> None: ...


class _HardCapExceeded(Exception):
    """The planner did not answer within its time limit plus the grace period."""


class Codec(Protocol):
    """Wire ↔ planner conversions the manager needs (``WireCodec`` below)."""

    async def task(
        self, job_id: str, request: dict[str, Any], parsed: Any = None, owner: str | None = None
    ) -> Any:
        """The backend task of a request (a map ``{"id": ...}`` must be ``owner``'s); raises
        ``ProblemError``/``InvalidInput`` (422), 404 ``MAP_NOT_FOUND``."""

    def outcome(
        self, job_id: str, request: dict[str, Any], result: PlanResult | MapfResult | BatchOutcome
    ) -> tuple[JobState, dict[str, Any] | None, dict[str, Any] | None]:
        """Final state, wire result and problem details of a planner's result."""

    def problem(self, job_id: str, code: str, detail: str) -> dict[str, Any]:
        """Problem details (RFC 9457 members) of a failed or cancelled job."""


@dataclass(frozen=True)
class JobEvent:
    """What subscribers receive: ``state`` (with a snapshot of the job) or ``progress``."""

    kind: str
    job: JobRecord | None = None
    progress: dict[str, Any] | None = None


@dataclass(eq=False)
class _Live:
    record: JobRecord
    task: Any = None  # prepared backend task, built once (at submission or first dispatch)
    subscribers: list[asyncio.Queue[JobEvent]] = field(default_factory=list)
    deleted: bool = False
    finishing: bool = False  # its final record is being stored (nothing else may write it)
    queued_at: float = field(default_factory=time.monotonic)  # when it was submitted (a job
    # put back after a worker died keeps it, and its place at the head of the queue)
    started: bool = False  # stored as running by ``submit`` (on a free slot), not yet run


def request_digest(request: dict[str, Any]) -> str:
    """Digest of a request's canonical JSON (Idempotency-Key replays must match it)."""
    text = json.dumps(request, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


class JobManager:
    def __init__(
        self,
        store: JobStore,
        backend: Backend,
        codec: Codec,
        *,
        workers: int,
        max_queue: int,
        job_ttl_s: float,
        hard_cap_grace_s: float | None = None,
    ) -> None:
        self.store = store
        self.hard_cap_grace_s = hard_cap_grace_s  # None: no hard cap (cooperative limit only)
        self.backend = backend
        self.codec = codec
        self.workers = workers
        self.max_queue = max_queue
        self.job_ttl_s = job_ttl_s
        self._free = workers
        self._spare = workers  # extra slots for synchronous plans (``slot``)
        self._pending: deque[str] = deque()  # queued job ids, FIFO
        # /v1/plan calls waiting for a slot, with when they started waiting (True: a spare)
        self._sync_waiters: deque[tuple[float, asyncio.Future[bool]]] = deque()
        self._admitting = 0  # submissions admitted, being stored
        self._live: dict[str, _Live] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._running: dict[str, asyncio.Task[None]] = {}
        self._sweeper: asyncio.Task[None] | None = None
        self._mean_run_s = 1.0  # running mean of job run times, for Retry-After
        self.max_per_owner: int | None = None  # queued or running jobs one API key may hold
        self.metrics: Any = None  # service.metrics.Metrics, when the app has one
        self._closing = False
        # Replicas (a store shared by several API processes): lease renewal and adoption of
        # dead replicas' jobs, the notification listener, SSE subscribers of other replicas'
        # jobs, and when each running job last published its progress.
        self._replica_tasks: list[asyncio.Task[None]] = []
        self._remote: dict[str, list[asyncio.Queue[JobEvent]]] = {}
        self._published: dict[str, float] = {}
        self._background: set[asyncio.Future[Any]] = set()

    # -- lifecycle ------------------------------------------------------------------------

    async def start(self) -> None:
        """Re-queue what a previous process left queued or running, start the TTL sweeper."""
        for record in await self.store.recover():
            await self._requeue_recovered(record)
        if self._pending:
            log.info("recovered %d unfinished jobs", len(self._pending))
        self._pump()
        self._sweeper = asyncio.create_task(self._sweep(), name="job-ttl-sweeper")
        if self.store.replicated:
            self._replica_tasks = [
                asyncio.create_task(self._leases(), name="job-leases"),
                asyncio.create_task(self.store.listen(self._on_notify), name="job-notify"),
            ]

    async def _requeue_recovered(self, record: JobRecord) -> None:
        """A job an earlier run (or a dead replica) left unfinished: queue it again, unless it
        was cancelled meanwhile or has used up its worker deaths or restarts."""
        live = _Live(record)
        self._live[record.id] = live
        if record.cancel_requested:
            await self._finish(live, JobState.CANCELLED, error=self._cancelled(record.id))
        elif record.worker_deaths >= MAX_WORKER_DEATHS:
            await self._finish(live, JobState.FAILED, error=self._worker_lost(record.id))
        elif record.restarts >= MAX_RESTARTS:
            detail = f"The service stopped {record.restarts} times while this job ran."
            problem = self.codec.problem(record.id, "INTERRUPTED", detail)
            await self._finish(live, JobState.FAILED, error=problem)
        else:
            self._pending.append(record.id)

    async def close(self) -> None:
        """Stop dispatching; jobs still running are stored back as queued (re-run on start)."""
        self._closing = True
        if self._sweeper is not None:
            self._sweeper.cancel()
        for replica_task in self._replica_tasks:
            replica_task.cancel()
        running = list(self._running.items())
        for _, job_task in running:
            job_task.cancel()
        for job_id, _ in running:
            self.backend.cancel(job_id)
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for job_id, _ in running:
            live = self._live.get(job_id)
            # (a job cancelled while its final record was being written is left as that
            # write leaves it: finished, or running and re-run on start – never queued over
            # a stored result, which would run it twice)
            if live is not None and not live.deleted and not live.finishing:
                live.record.state = JobState.QUEUED
                await self.store.update(live.record)
        for _, waiter in self._sync_waiters:
            waiter.cancel()

    # -- admission ------------------------------------------------------------------------

    def waiting(self) -> int:
        """Jobs and ``/v1/plan`` calls waiting for a pool slot (or on a spare one)."""
        spares_held = self.workers - self._spare
        return len(self._pending) + len(self._sync_waiters) + self._admitting + spares_held

    def retry_after_s(self) -> int:
        """Seconds until a slot is likely free: the queue drained at the mean run time."""
        estimate = self._mean_run_s * (self.waiting() + 1) / max(1, self.workers)
        return max(1, min(60, math.ceil(estimate)))

    def _admit(self) -> None:
        if self.waiting() >= self.max_queue:
            retry = self.retry_after_s()
            raise ProblemError(
                503,
                "QUEUE_FULL",
                "Queue full",
                f"{self.waiting()} plans are waiting (limit {self.max_queue}); retry in {retry} s.",
                headers={"Retry-After": str(retry)},
            )

    async def submit(
        self,
        request: dict[str, Any],
        *,
        parsed: Any = None,
        idempotency_key: str | None = None,
        owner: str | None = None,
    ) -> tuple[JobRecord, bool]:
        """Validate, admit and store a job before it may run; returns (job, created).

        With an ``idempotency_key`` already used for the same request, the earlier job is
        returned with ``created=False``; used for a different request → 422. Keys are per
        ``owner`` (the API key's name): one key never sees another's jobs.
        """
        digest = request_digest(request)
        if idempotency_key is not None:
            if owner is not None:
                idempotency_key = f"{owner}\x1f{idempotency_key}"
            earlier = await self._by_key(idempotency_key)
            if earlier is not None:
                return self._check_replay(earlier, digest), False
        self._admit()
        if owner is not None and self.max_per_owner is not None:
            held = sum(1 for live in self._live.values() if live.record.owner == owner)
            if held >= self.max_per_owner:
                raise ProblemError(
                    429,
                    "RATE_LIMITED",
                    "Too many jobs",
                    f"This key has {held} queued or running jobs (limit {self.max_per_owner}, "
                    "PLANNER_MAX_QUEUED_JOBS_PER_KEY); retry when some have finished.",
                    headers={"Retry-After": str(self.retry_after_s())},
                )
        job_id = str(uuid.uuid4())
        record = JobRecord(
            id=job_id,
            algorithm=str(request.get("algorithm", "")),
            request=request,
            request_hash=digest,
            idempotency_key=idempotency_key,
            owner=owner,
        )
        # 422 if invalid or over a limit, 404 if its map id is not this key's
        task = await self.codec.task(job_id, request, parsed, owner)
        # A worker slot free and nobody waiting before this job: it is stored as running on
        # that slot (one write instead of a queued create and a running update).
        direct = (
            self._free > 0
            and not self._closing
            and self._next_job() is None
            and self._next_waiter() is None
        )
        if direct:
            self._free -= 1  # the slot is this job's while the store writes
            record.state = JobState.RUNNING
            record.started_at = time.time()
            record.attempts = 1
        self._admitting += 1  # holds its queue place while the store writes
        try:
            stored, created = await self.store.create(record)
        except BaseException:
            if direct:
                self._release()
            raise
        finally:
            self._admitting -= 1
        if not created:  # a concurrent request claimed the key first
            if direct:
                self._release()
            return self._check_replay(stored, digest), False
        live = _Live(stored, task, started=direct)
        self._live[job_id] = live
        if direct and self._closing:  # stored as running while the service began to stop
            live.record.state, live.record.started_at, live.record.attempts = (
                JobState.QUEUED, None, 0,
            )  # fmt: skip
            await self.store.update(live.record)  # queued: the next start runs it
        elif direct:
            self._dispatch(live)
        else:
            self._pending.append(job_id)
            self._pump()
        return stored, True

    async def _by_key(self, key: str) -> JobRecord | None:
        for live in self._live.values():
            if live.record.idempotency_key == key:
                return live.record
        return await self.store.by_idempotency_key(key)

    @staticmethod
    def _check_replay(earlier: JobRecord, digest: str) -> JobRecord:
        if earlier.request_hash != digest:
            raise ProblemError(
                422,
                "VALIDATION_ERROR",
                "Idempotency key reused",
                "This Idempotency-Key was used for a different request body.",
                errors=[
                    field_error(
                        "Idempotency-Key",
                        f"already used by job {earlier.id} with a different body",
                        "idempotency_key_reused",
                    )
                ],
            )
        return earlier

    # -- /v1/plan shares the pool ---------------------------------------------------------

    @contextlib.asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        """Hold one pool slot for a synchronous plan (first come, first served with queued jobs;
        same limits).

        Besides the ``workers`` slots, synchronous plans may take one of ``workers`` spare
        slots: such a plan waits in the backend (pickled, FIFO) for the next worker that
        answers, which gets it in the same callback, so no worker idles while the event loop
        is busy elsewhere (the bare pool's call queue does the same). Jobs never take spares,
        so a job still shows ``queued`` until a worker slot is its own."""
        spare = False
        if self._free > 0:
            self._free -= 1
        elif self._spare > 0 and not self._sync_waiters:
            self._admit()  # it waits (in the backend): the queue limit holds as for the others
            self._spare -= 1
            spare = True
        else:
            self._admit()
            waiter: asyncio.Future[bool] = asyncio.get_running_loop().create_future()
            entry = (time.monotonic(), waiter)
            self._sync_waiters.append(entry)
            try:
                spare = await waiter
            except asyncio.CancelledError:
                if waiter.done() and not waiter.cancelled():
                    # the slot was handed over just as we gave up
                    self._give_back(spare=waiter.result())
                else:
                    with contextlib.suppress(ValueError):
                        self._sync_waiters.remove(entry)
                raise
        try:
            yield
        finally:
            self._give_back(spare=spare)

    def _give_back(self, *, spare: bool) -> None:
        if spare:
            self._spare += 1
            self._pump()
        else:
            self._release()

    # -- scheduling -----------------------------------------------------------------------

    def _release(self) -> None:
        self._free += 1
        self._pump()

    def _pump(self) -> None:
        """Hand free worker slots to the longest-waiting plans, synchronous or job alike
        (first come, first served: a steady stream of ``/v1/plan`` calls must not starve the
        queued jobs), then spare slots to synchronous plans still waiting."""
        while self._free > 0 and not self._closing:
            waiter = self._next_waiter()
            live = self._next_job()
            if waiter is None and live is None:
                return
            if waiter is not None and (live is None or waiter[0] <= live.queued_at):
                self._sync_waiters.popleft()
                self._free -= 1
                waiter[1].set_result(False)
                continue
            assert live is not None
            self._pending.popleft()
            self._free -= 1
            self._dispatch(live)
        while self._spare > 0 and not self._closing:
            waiter = self._next_waiter()
            if waiter is None:
                return
            self._sync_waiters.popleft()
            self._spare -= 1
            waiter[1].set_result(True)

    def _dispatch(self, live: _Live) -> None:
        """Run a job on the slot just taken for it."""
        job_task = asyncio.create_task(self._run(live), name=f"job-{live.record.id}")
        self._tasks.add(job_task)
        self._running[live.record.id] = job_task
        job_task.add_done_callback(self._tasks.discard)

    def _next_waiter(self) -> tuple[float, asyncio.Future[bool]] | None:
        """The first synchronous plan still waiting (given-up ones dropped)."""
        while self._sync_waiters and self._sync_waiters[0][1].done():
            self._sync_waiters.popleft()
        return self._sync_waiters[0] if self._sync_waiters else None

    def _next_job(self) -> _Live | None:
        """The first queued job still to run (deleted, cancelled or finished ones dropped)."""
        while self._pending:
            live = self._live.get(self._pending[0])
            if live is not None and not live.deleted and live.record.state is JobState.QUEUED:
                return live
            self._pending.popleft()
        return None

    async def _run(self, live: _Live) -> None:
        record = live.record
        requeued = False
        holds_slot = True
        started = time.monotonic()
        try:
            if live.task is None:
                live.task = await self.codec.task(record.id, record.request, owner=record.owner)
            if live.started:  # stored as running by ``submit`` (nobody saw it queued)
                live.started = False
            else:
                record.state = JobState.RUNNING
                record.started_at = time.time()
                record.attempts += 1
                record.progress = None
                await self._save(live)
                self._publish_state(live)
            if record.cancel_requested:  # cancelled while we were writing
                await self._finish(live, JobState.CANCELLED, error=self._cancelled(record.id))
                return
            result = await self._run_capped(live)
        except asyncio.CancelledError:
            raise  # shutting down: the store still says running/queued, recovery re-runs it
        except _HardCapExceeded as exc:
            problem = self.codec.problem(record.id, "TIMEOUT", str(exc))
            await self._finish(live, JobState.FAILED, error=problem)
        except InvalidInput as exc:
            problem = self.codec.problem(record.id, exc.code, str(exc))
            await self._finish(live, JobState.FAILED, error=problem)
        except ProblemError as exc:  # a stored request that no longer converts (recovery)
            await self._finish(live, JobState.FAILED, error=exc.body(f"/v1/jobs/{record.id}"))
        except Exception as exc:
            if not isinstance(exc, WorkerLost):
                log.exception("job %s failed unexpectedly", record.id)
                detail = "The planner failed unexpectedly; see the service log."
                problem = self.codec.problem(record.id, "INTERNAL", detail)
                await self._finish(live, JobState.FAILED, error=problem)
            else:
                requeued = await self._worker_died(live, suspect=exc.suspect)
        else:
            self._mean_run_s = 0.8 * self._mean_run_s + 0.2 * (time.monotonic() - started)
            state, wire, failure = self.codec.outcome(record.id, record.request, result)
            if not self._closing:  # the worker is done: hand its slot on while this is stored
                holds_slot = False  # (a store round trip, ~0.5 ms on PostgreSQL, not idle time)
                self._release()
            await self._finish(live, state, result=wire, error=failure)
        finally:
            self._running.pop(record.id, None)
            if not self._closing and holds_slot:
                if requeued:
                    self._pending.appendleft(record.id)
                self._release()

    async def _run_capped(self, live: _Live) -> PlanResult | MapfResult | BatchOutcome:
        """``backend.run`` under the hard cap (time limit + grace): a planner that ignores its
        budget is reaped by the backend (its process killed) and the job fails with TIMEOUT."""
        on_progress = lambda p: self._on_progress(live, p)  # noqa: E731
        run: Any
        if isinstance(live.task, BatchTask):  # its items are spread over the pool
            run = live.task.run(on_progress)
        else:
            run = self.backend.run(live.task, on_progress=on_progress)
        limit = getattr(live.task, "time_limit_s", None)
        grace = self.hard_cap_grace_s
        if grace is None or not isinstance(limit, int | float):
            done: PlanResult | MapfResult | BatchOutcome = await run
            return done
        cap = float(limit) + grace
        try:
            capped: PlanResult | MapfResult | BatchOutcome = await asyncio.wait_for(run, cap)
            return capped
        except TimeoutError:
            reap = getattr(self.backend, "reap_later", None)
            if reap is not None:
                reap(live.record.id, grace)
            raise _HardCapExceeded(
                f"No answer from the planner within the hard cap of {cap:g} s."
            ) from None

    def _stop(self, live: _Live) -> None:
        """Set the stop flag of a running job's task (every running item of a batch)."""
        if isinstance(live.task, BatchTask):
            live.task.control.stop(self.backend)
        else:
            self.backend.cancel(live.record.id)

    async def _worker_died(self, live: _Live, *, suspect: bool) -> bool:
        """Count the death if the job's own process died (or may have), then retry or fail."""
        record = live.record
        if suspect:
            record.worker_deaths += 1
            log.warning("worker died running job %s (death %d)", record.id, record.worker_deaths)
        else:
            log.info("job %s lost its worker to another job's crash; resubmitting", record.id)
        if record.cancel_requested:
            await self._finish(live, JobState.CANCELLED, error=self._cancelled(record.id))
            return False
        if record.worker_deaths >= MAX_WORKER_DEATHS:
            await self._finish(live, JobState.FAILED, error=self._worker_lost(record.id))
            return False
        record.state = JobState.QUEUED
        record.progress = None
        await self._save(live)
        self._publish_state(live)
        return not live.deleted

    # -- progress and events --------------------------------------------------------------

    def _publish_progress(self, live: _Live) -> None:
        """Other replicas see a running job's progress (at most every PUBLISH_INTERVAL_S)."""
        now = time.monotonic()
        job_id = live.record.id
        # The first report waits an interval too: a job shorter than that writes no progress
        # (its result carries the whole history, which SSE replays), one statement less.
        if now - self._published.setdefault(job_id, now) < PUBLISH_INTERVAL_S:
            return
        self._published[job_id] = now
        progress = dict(live.record.progress or {})
        self._in_background(self.store.publish_progress(job_id, progress))

    def _in_background(self, work: Any) -> None:
        future = asyncio.ensure_future(work)
        self._background.add(future)
        future.add_done_callback(self._background.discard)

    def _on_progress(self, live: _Live, progress: Progress) -> None:
        if live.record.cancel_requested:  # a cancel that raced the submission: say it again
            self._stop(live)
        if live.record.state is not JobState.RUNNING:
            return
        live.record.progress = {
            "iteration": progress.iteration,
            "best_length": _finite(progress.best_length),
            "best_walk_length": _finite(progress.best_walk_length),
            "elapsed_ms": progress.elapsed_ms,
        }
        event = JobEvent("progress", progress=live.record.progress)
        for queue in live.subscribers:
            queue.put_nowait(event)
        if self.store.replicated:
            self._publish_progress(live)

    def _publish_state(self, live: _Live) -> None:
        event = JobEvent("state", job=dataclasses.replace(live.record))
        for queue in live.subscribers:
            queue.put_nowait(event)

    def subscribe(self, job_id: str) -> tuple[JobRecord, asyncio.Queue[JobEvent]] | None:
        """A live job's snapshot and a queue of its next events; None if it is not live.

        Snapshot and subscription are taken in one step on the loop, so no event is missed.
        """
        live = self._live.get(job_id)
        if live is None:
            return None
        queue: asyncio.Queue[JobEvent] = asyncio.Queue()
        live.subscribers.append(queue)
        return dataclasses.replace(live.record), queue

    def unsubscribe(self, job_id: str, queue: asyncio.Queue[JobEvent]) -> None:
        live = self._live.get(job_id)
        if live is not None and queue in live.subscribers:
            live.subscribers.remove(queue)
        remote = self._remote.get(job_id)
        if remote is not None and queue in remote:
            remote.remove(queue)
            if not remote:
                del self._remote[job_id]

    async def subscribe_remote(
        self, job_id: str
    ) -> tuple[JobRecord, asyncio.Queue[JobEvent]] | None:
        """``subscribe`` for an unfinished job another replica runs: its events arrive as
        the store's notifications. None without replicas, or if the job is finished."""
        if not self.store.replicated:
            return None
        queue: asyncio.Queue[JobEvent] = asyncio.Queue()
        self._remote.setdefault(job_id, []).append(queue)  # before the read: miss nothing
        record = await self.store.get(job_id)
        if record is None or record.state.terminal or job_id in self._live:
            self.unsubscribe(job_id, queue)
            return None
        return record, queue

    # -- replicas ---------------------------------------------------------------------------

    def _on_notify(self, note: dict[str, Any]) -> None:
        """Another replica (or this one) changed a job: cancel it here if it runs here, and
        pass the change to this replica's SSE subscribers of that job."""
        job_id = str(note.get("id"))
        kind = note.get("kind")
        live = self._live.get(job_id)
        if kind == "cancel" and live is not None and not live.record.cancel_requested:
            self._in_background(self.cancel(job_id))
        queues = self._remote.get(job_id)
        if not queues or live is not None:
            return
        if kind == "progress" and isinstance(note.get("progress"), dict):
            for queue in queues:
                queue.put_nowait(JobEvent("progress", progress=note["progress"]))
        elif kind == "state":
            self._in_background(self._relay_state(job_id))

    async def _relay_state(self, job_id: str) -> None:
        record = await self.store.get(job_id)
        for queue in self._remote.get(job_id, []):
            queue.put_nowait(JobEvent("state", job=record))

    async def _leases(self) -> None:
        """Renew this replica's leases, honour cancels it may have missed, and adopt the jobs
        of replicas whose leases ran out (their jobs are queued here and run again)."""
        interval = max(0.2, float(getattr(self.store, "lease_s", 15.0)) / 3)
        while True:
            await asyncio.sleep(interval)
            try:
                for job_id in await self.store.renew():
                    live = self._live.get(job_id)
                    if live is not None and not live.record.cancel_requested:
                        await self.cancel(job_id)
                adopted = await self.store.adopt()
            except Exception:  # the database is away: try again next round
                log.exception("renewing job leases failed")
                continue
            for record in adopted:
                if record.id in self._live:
                    continue
                log.warning("adopted job %s from a replica whose lease ran out", record.id)
                await self._requeue_recovered(record)
            if adopted:
                self._pump()

    # -- finishing ------------------------------------------------------------------------

    def _cancelled(self, job_id: str) -> dict[str, Any]:
        return self.codec.problem(job_id, "CANCELLED", "The job was cancelled.")

    def _worker_lost(self, job_id: str) -> dict[str, Any]:
        return self.codec.problem(
            job_id,
            "WORKER_LOST",
            f"The worker process running this job died {MAX_WORKER_DEATHS} times.",
        )

    async def _save(self, live: _Live, record: JobRecord | None = None) -> None:
        """Store ``record`` (default: the live one); a job deleted underneath us is marked."""
        if not live.deleted and not await self.store.update(record or live.record):
            live.deleted = True  # deleted underneath us

    async def _finish(
        self,
        live: _Live,
        state: JobState,
        *,
        result: dict[str, Any] | None = None,
        error: dict[str, Any] | None = None,
    ) -> None:
        now = time.time()
        # The final record is stored before anyone can read it: GET and SSE go on seeing the
        # job unfinished until its result is committed (never "succeeded" before it is stored).
        record = dataclasses.replace(
            live.record,
            state=state,
            finished_at=now,
            expires_at=now + self.job_ttl_s,
            result=result,
            error=error,
        )
        live.finishing = True
        if self.metrics is not None:
            self.metrics.jobs_finished.labels(state.value).inc()
            status = "SOLVED" if state is JobState.SUCCEEDED else str((error or {}).get("code"))
            planning = (result or {}).get("planning_time_ms")
            self.metrics.observe_plan(
                record.algorithm, status, planning if isinstance(planning, float) else None
            )
        await self._save(live, record)
        live.record = record  # stored before it leaves memory: GET never sees a gap
        self._published.pop(record.id, None)  # (it grew by one entry per job before)
        if self._live.get(record.id) is live:
            del self._live[record.id]
        self._publish_state(live)
        live.subscribers.clear()

    # -- queries and commands -------------------------------------------------------------

    def live_counts(self) -> dict[str, int]:
        """Live jobs (queued or running in this process) by state, for metrics."""
        counts = {JobState.QUEUED.value: 0, JobState.RUNNING.value: 0}
        for live in self._live.values():
            name = live.record.state.value
            counts[name] = counts.get(name, 0) + 1
        return counts

    async def get(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        """The job, or None if unknown, expired or (with an ``owner``) another key's."""
        live = self._live.get(job_id)
        record = live.record if live is not None else await self.store.get(job_id)
        if record is not None and owner is not None and record.owner != owner:
            return None
        return record

    async def page(
        self,
        *,
        limit: int,
        cursor: str | None = None,
        state: JobState | None = None,
        owner: str | None = None,
    ) -> Page:
        page = await self.store.page(limit=limit, cursor=cursor, state=state, owner=owner)
        fresh = [self._live[r.id].record if r.id in self._live else r for r in page.items]
        return Page(fresh, page.next_cursor)

    async def cancel(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        """Best-effort, idempotent: queued → cancelled now; running → the stop flag is set.
        A job another replica runs is flagged in the store and that replica told. With an
        ``owner`` (API key), another key's job is None (404)."""
        if owner is not None and await self.get(job_id, owner) is None:
            return None
        live = self._live.get(job_id)
        if live is None:
            return await self.store.request_cancel(job_id)
        record = live.record
        if record.cancel_requested or live.finishing:  # too late: its end is being stored
            return record
        record.cancel_requested = True
        if record.state is JobState.QUEUED:
            with contextlib.suppress(ValueError):
                self._pending.remove(job_id)
            await self._finish(live, JobState.CANCELLED, error=self._cancelled(record.id))
            return live.record  # the stored final record
        self._stop(live)
        await self._save(live)
        return record

    async def delete(self, job_id: str, owner: str | None = None) -> bool:
        """Cancel if live, then forget the job."""
        if owner is not None and await self.get(job_id, owner) is None:
            return False
        live = self._live.pop(job_id, None)
        if live is not None:
            live.deleted = True
            live.record.cancel_requested = True
            if live.record.state is JobState.RUNNING:
                self._stop(live)
            else:
                with contextlib.suppress(ValueError):
                    self._pending.remove(job_id)
            live.record.state = JobState.CANCELLED
            self._publish_state(live)
            live.subscribers.clear()
        elif self.store.replicated:  # another replica may run it: stop its planner first
            await self.store.request_cancel(job_id)
        deleted = await self.store.delete(job_id)
        return deleted or live is not None

    async def _sweep(self) -> None:
        interval = min(60.0, max(0.5, self.job_ttl_s / 4))
        while True:
            await asyncio.sleep(interval)
            try:
                purged = await self.store.purge_expired(time.time())
            except Exception:  # the sweeper must outlive a transient store error
                log.exception("purging expired jobs failed")
                continue
            if purged:
                log.info("purged %d expired jobs", purged)


def is_batch_request(request: dict[str, Any]) -> bool:
    """A job request whose object has ``items`` is a batch (``POST /v1/batch``'s body)."""
    return "items" in request


class WireCodec:
    """The real conversions: ``service.convert`` with the job time cap, ``service.errors``."""

    def __init__(self, settings: Settings, maps: MapRegistry, backend: Any = None) -> None:
        self.settings = settings
        self.maps = maps
        self.backend = backend

    async def task(
        self, job_id: str, request: dict[str, Any], parsed: Any = None, owner: str | None = None
    ) -> Task | MapfTask | BatchTask:
        if is_batch_request(request):
            return await self._batch_task(job_id, request, parsed, owner)
        if is_mapf_request(request):
            mapf = parsed if parsed is not None else parse_mapf(request)
            cap = self.settings.max_job_time_s
            known = await resolve_map(self, mapf.map, owner)  # 404 if unknown or not owner's
            return to_mapf_task(
                mapf, self.settings, time_cap_s=cap, task_id=job_id, registered=known
            )
        if parsed is None:
            try:
                parsed = parse_request(request)
            except ValidationError as exc:
                raise from_validation_errors(exc.errors()) from None
        registered = await resolve_map(self, parsed.map, owner)  # 404: unknown, not owner's
        return to_task(
            parsed,
            self.settings,
            time_cap_s=self.settings.max_job_time_s,
            task_id=job_id,
            registered=registered,
        )

    async def _batch_task(
        self, job_id: str, request: dict[str, Any], parsed: Any, owner: str | None
    ) -> BatchTask:
        if parsed is None:
            try:
                parsed = parse_batch(request)
            except ValidationError as exc:
                raise from_validation_errors(exc.errors()) from None
        cap = self.settings.max_job_time_s
        check_batch(parsed, self.settings, time_cap_s=cap)  # 422 at submission
        await resolve_map(self, parsed.map, owner)  # 404 at submission: unknown, not owner's
        # the job holds one pool slot; its items take none of their own (jobs=None)
        state = SimpleNamespace(
            settings=self.settings, backend=self.backend, maps=self.maps, jobs=None
        )
        batch = parsed

        control = BatchControl()

        def run(on_progress: Callable[[Progress], None] | None) -> Awaitable[BatchOutcome]:
            instance = f"/v1/jobs/{job_id}"
            return run_batch(
                state,
                batch,
                time_cap_s=cap,
                instance=instance,
                on_progress=on_progress,
                control=control,
                owner=owner,
            )

        return BatchTask(job_id, float(batch.time_limit_s or cap), run, control)

    def outcome(
        self,
        job_id: str,
        request: dict[str, Any],
        result: PlanResult | MapfResult | BatchOutcome,
    ) -> tuple[JobState, dict[str, Any] | None, dict[str, Any] | None]:
        if isinstance(result, BatchOutcome):  # the items' failures are their own problems
            if result.cancelled:
                return JobState.CANCELLED, result.wire, self.problem(job_id, "CANCELLED", "")
            return JobState.SUCCEEDED, result.wire, None
        if isinstance(result, MapfResult):
            return self._mapf_outcome(job_id, request, result)
        wire = result_to_wire(result, include_field=bool(request.get("include_field")))
        if result.status is Status.SOLVED and result.path is not None:
            return JobState.SUCCEEDED, wire, None
        if result.status is Status.CANCELLED:  # keeps whatever history it had
            return JobState.CANCELLED, wire, self.problem(job_id, "CANCELLED", result.message)
        detail = result.message
        if not detail:  # name the offending point as POST /v1/plan does
            with contextlib.suppress(ValidationError):
                detail = describe_status(result.status, parse_request(request))
        problem = from_status(result.status, detail, extra=failure_members(wire))
        return JobState.FAILED, None, problem.body(f"/v1/jobs/{job_id}")

    def _mapf_outcome(
        self, job_id: str, request: dict[str, Any], result: MapfResult
    ) -> tuple[JobState, dict[str, Any] | None, dict[str, Any] | None]:
        wire = mapf_result_to_wire(result, request)
        if result.solved:
            return JobState.SUCCEEDED, wire, None
        if result.status is Status.CANCELLED:
            return JobState.CANCELLED, wire, self.problem(job_id, "CANCELLED", result.message)
        return JobState.FAILED, None, mapf_failure(result, wire, request).body(f"/v1/jobs/{job_id}")

    def problem(self, job_id: str, code: str, detail: str) -> dict[str, Any]:
        instance = f"/v1/jobs/{job_id}"
        if code == "CANCELLED":
            return from_status(Status.CANCELLED, detail or "The job was cancelled.").body(instance)
        if code == "TIMEOUT":
            return from_status(Status.TIMEOUT, detail).body(instance)
        if code in INVALID_INPUT_TITLES:
            return from_invalid_input(InvalidInput(detail, code=code)).body(instance)
        status, title = JOB_PROBLEMS.get(code, (500, "Internal server error"))
        return ProblemError(status, code, title, detail).body(instance)


JOB_PROBLEMS: dict[str, tuple[int, str]] = {
    "WORKER_LOST": (500, "Worker lost"),
    "INTERRUPTED": (500, "Interrupted by service restarts"),
    "INTERNAL": (500, "Internal server error"),
}


def open_store(settings: Settings) -> JobStore:
    """The job store the settings choose (``PLANNER_STORE``); not opened yet."""
    if settings.store == "postgres":
        if not settings.postgres_url:
            raise ValueError("PLANNER_STORE=postgres needs PLANNER_POSTGRES_URL")
        from service.store.postgres import PostgresJobStore  # psycopg only when used

        replica = settings.replica_id or f"{socket.gethostname()}:{settings.port}"
        return PostgresJobStore(settings.postgres_url, replica=replica, lease_s=settings.lease_s)
    return SqliteJobStore(settings.db, synchronous=settings.db_sync)


async def start_jobs(app: FastAPI, stack: contextlib.AsyncExitStack) -> JobManager:
    """Lifespan step (after the backend started): open the store, start the manager, recover.

    Everything lands on ``app.state`` (``job_store``, ``jobs``, the map registry ``maps``, which
    shares the store) with a readiness check, and
    closes through ``stack`` before the backend does.
    """
    settings: Settings = app.state.settings
    store = open_store(settings)
    await store.open()
    stack.push_async_callback(store.close)
    if not isinstance(store, MapStore):
        raise TypeError(f"{type(store).__name__} does not implement the MapStore seam")
    maps = MapRegistry(store, settings)
    app.state.maps = maps
    manager = JobManager(
        store,
        app.state.backend,
        WireCodec(settings, maps, app.state.backend),
        workers=settings.workers,
        max_queue=settings.max_queue,
        job_ttl_s=settings.job_ttl_s,
        hard_cap_grace_s=settings.hard_cap_grace_s,
    )
    manager.max_per_owner = settings.max_queued_jobs_per_key
    manager.metrics = getattr(app.state, "metrics", None)
    await manager.start()
    stack.push_async_callback(manager.close)
    app.state.job_store = store
    app.state.jobs = manager
    app.state.ready_checks["store"] = store.ping
    return manager
