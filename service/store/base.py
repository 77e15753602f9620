"""The job store seam: one record per job, the source of truth for every job's state.

The job manager keeps the records of live jobs in memory (with their per-iteration progress)
and writes them through on every state change; finished jobs are read back from the store.
Implementations: ``sqlite`` (embedded default); a Redis store for several replicas is a later
issue and must keep the same semantics (atomic idempotency-key claim, newest-first paging).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def terminal(self) -> bool:
        return self in TERMINAL


TERMINAL = frozenset({JobState.SUCCEEDED, JobState.FAILED, JobState.CANCELLED})


@dataclass
class JobRecord:
    """A job as stored. Times are Unix seconds; JSON members are already wire dicts."""

    id: str
    algorithm: str
    request: dict[str, Any]  # the validated request, JSON-ready (re-run on recovery)
    request_hash: str  # canonical-JSON digest, compared on Idempotency-Key replays
    idempotency_key: str | None = None
    state: JobState = JobState.QUEUED
    created_at: float = field(default_factory=time.time)
    started_at: float | None = None
    finished_at: float | None = None
    expires_at: float | None = None
    attempts: int = 0  # times the job was handed to a worker
    worker_deaths: int = 0  # times the process running it died (WORKER_LOST at 2)
    restarts: int = 0  # times the service stopped while it ran (killed or crashed)
    owner: str | None = None  # name of the API key that submitted it (None: open service)
    cancel_requested: bool = False
    progress: dict[str, Any] | None = None  # {iteration, best_length, elapsed_ms}
    result: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    seq: int = 0  # store-assigned insertion order (newest-first paging)

    def expired(self, now: float) -> bool:
        return self.expires_at is not None and self.expires_at <= now


@dataclass(frozen=True)
class Page:
    items: list[JobRecord]
    next_cursor: str | None


@dataclass
class MapRecord:
    """A registered map as stored: the normalised map's JSON text and its summary."""

    id: str  # content digest of the normalised map
    kind: str  # the normalised kind: "grid" or "polygons"
    summary: dict[str, Any]  # width/height/resolution/origin, or bounds/obstacles
    text: str  # canonical JSON of the normalised map ("" in page items)
    bytes: int  # its size in bytes (UTF-8)
    created_at: float = field(default_factory=time.time)
    seq: int = 0
    owner: str | None = None  # name of the API key that registered it (None: open service)


@dataclass(frozen=True)
class MapPage:
    items: list[MapRecord]
    next_cursor: str | None


class MapStore(ABC):
    """The map registry's half of a store (maps survive restarts, as jobs do).

    Maps belong to an owner (the API key that registered them; None is the open service's
    namespace): every method sees only ``owner``'s maps. The same content registered by two
    keys is two rows with one id (the content digest), each deleted on its own.
    """

    @abstractmethod
    async def put_map(
        self, record: MapRecord, *, max_maps: int | None = None
    ) -> tuple[MapRecord, bool]:
        """Insert ``record`` unless ``record.owner`` holds its id: (the stored record,
        created). Raises ``MapLimitReached`` when that owner holds ``max_maps`` maps."""

    @abstractmethod
    async def get_map(self, map_id: str, owner: str | None = None) -> MapRecord | None: ...

    @abstractmethod
    async def map_page(
        self, *, limit: int, cursor: str | None = None, owner: str | None = None
    ) -> MapPage:
        """``owner``'s maps newest first, without ``text``; ``cursor`` is the previous
        ``next_cursor``."""

    @abstractmethod
    async def delete_map(self, map_id: str, owner: str | None = None) -> str:
        """``"deleted"``, ``"missing"``, or ``"in_use"`` when a queued or running job of
        ``owner`` names it (checked and deleted in one transaction)."""


class MapLimitReached(Exception):
    """The store holds its maximum number of maps."""


# The job columns every SQL store selects, in the order ``job_from_row`` reads them.
JOB_COLUMNS = (
    "seq, id, algorithm, request, request_hash, idempotency_key, state, created_at, started_at, "
    "finished_at, expires_at, attempts, worker_deaths, restarts, api_key, cancel_requested, "
    "progress, result, error"
)


def job_from_row(row: Sequence[Any], decode: Callable[[Any], Any]) -> JobRecord:
    """A ``JOB_COLUMNS`` row as a record; ``decode`` turns a stored JSON column (never None)
    into its dict (SQLite stores text, PostgreSQL's JSONB arrives decoded)."""

    def json_column(value: Any) -> Any:
        return None if value is None else decode(value)

    return JobRecord(
        seq=int(row[0]),
        id=row[1],
        algorithm=row[2],
        request=decode(row[3]),
        request_hash=row[4],
        idempotency_key=row[5],
        state=JobState(row[6]),
        created_at=row[7],
        started_at=row[8],
        finished_at=row[9],
        expires_at=row[10],
        attempts=row[11],
        worker_deaths=row[12],
        restarts=row[13],
        owner=row[14],
        cancel_requested=bool(row[15]),
        progress=json_column(row[16]),
        result=json_column(row[17]),
        error=json_column(row[18]),
    )


class JobStore(ABC):
    """Async interface; implementations must not block the event loop for long.

    A store shared by several API replicas sets ``replicated`` and implements the replica
    methods at the end (leases, adoption of a dead replica's jobs, cross-replica cancel and
    notifications); the defaults are those of a store only one process uses.
    """

    replicated: bool = False

    @abstractmethod
    async def open(self) -> None: ...

    @abstractmethod
    async def close(self) -> None: ...

    @abstractmethod
    async def ping(self) -> bool:
        """True when the store answers (for ``/readyz``)."""

    @abstractmethod
    async def create(self, job: JobRecord) -> tuple[JobRecord, bool]:
        """Insert ``job``; if its idempotency key is held by an unexpired job, return that
        job and False (atomically: two concurrent creates with one key make one job)."""

    @abstractmethod
    async def get(self, job_id: str) -> JobRecord | None:
        """The job, or None if unknown or expired."""

    @abstractmethod
    async def by_idempotency_key(self, key: str) -> JobRecord | None:
        """The unexpired job created with this Idempotency-Key, if any."""

    @abstractmethod
    async def update(self, job: JobRecord) -> bool:
        """Write every mutable field of ``job``; False if it no longer exists (deleted)."""

    @abstractmethod
    async def delete(self, job_id: str) -> bool: ...

    @abstractmethod
    async def page(
        self,
        *,
        limit: int,
        cursor: str | None = None,
        state: JobState | None = None,
        owner: str | None = None,
    ) -> Page:
        """Jobs newest first; ``cursor`` is the previous page's ``next_cursor``; with an
        ``owner``, only that key's jobs."""

    @abstractmethod
    async def recover(self) -> list[JobRecord]:
        """Jobs left queued or running by a previous process, oldest first.

        Running ones are set back to queued with one more ``restarts`` (the service that ran
        them stopped; no worker died), in one transaction.
        """

    @abstractmethod
    async def purge_expired(self, now: float) -> int:
        """Delete finished jobs whose ``expires_at`` has passed; returns how many."""

    # -- replicas (a store shared by several API processes) -------------------------------

    async def renew(self) -> list[str]:
        """Extend this replica's leases; ids of its jobs another replica asked to cancel."""
        return []

    async def adopt(self) -> list[JobRecord]:
        """Claim the unfinished jobs of replicas whose lease ran out (queued again)."""
        return []

    async def request_cancel(self, job_id: str) -> JobRecord | None:
        """Ask the replica that owns an unfinished job to cancel it."""
        return await self.get(job_id)

    async def publish_progress(self, job_id: str, progress: dict[str, Any]) -> None:
        """Make a running job's progress visible to the other replicas."""
        return None

    async def listen(self, deliver: Callable[[dict[str, Any]], None]) -> None:
        """Deliver the other replicas' notifications (``{"id", "kind", ...}``) until
        cancelled; a store without replicas has none."""
        return None
