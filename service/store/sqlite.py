"""SQLite job store (standard library): one file, WAL journal, jobs survive a restart.

Strategy: one connection owned by one dedicated thread, so the event loop never waits on the
disk and writes are serialised. Calls are group-committed: whatever the loop queued while the
thread was busy runs as one transaction (a savepoint per call) with one commit and one wake-up
of the loop, and every caller hears back only after that commit (a job is still stored before
its 202, its result before it is reported done). ``synchronous=NORMAL`` in WAL mode makes a
commit durable against a crash or SIGKILL of the service (the WAL is written before the commit
returns); only an OS crash or power cut can lose the last transactions. ``PLANNER_DB_SYNC=full``
(the ``synchronous`` argument) fsyncs the WAL on every commit: an accepted job (202) then
survives a power cut too, at the cost of one fsync per write (docs/operations.md has the
figures; a group commit shares that fsync among the calls it holds).
The file, its WAL and shared-memory files are created 0600, a new folder 0700.
"""

from __future__ import annotations

import asyncio
import json
import os
import sqlite3
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

from pydantic_core import to_json

from service.store.base import (
    JOB_COLUMNS,
    TERMINAL,
    JobRecord,
    JobState,
    JobStore,
    MapLimitReached,
    MapPage,
    MapRecord,
    MapStore,
    Page,
    job_from_row,
)

T = TypeVar("T")
SYNCHRONOUS = ("OFF", "NORMAL", "FULL", "EXTRA")


def private_dir(path: Path) -> None:
    """Create ``path`` (and parents) owner-only (0700); an existing folder is left as it is."""
    if not path.exists():
        path.mkdir(mode=0o700, parents=True, exist_ok=True)


def private_file(path: Path) -> None:
    """Create ``path`` empty and owner-only (0600) if missing; tighten an existing one."""
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT, 0o600))
        os.chmod(path, 0o600)
    except PermissionError:  # not ours to change (a read-only mount): leave it
        pass


_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    algorithm TEXT NOT NULL,
    request TEXT NOT NULL,
    request_hash TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    state TEXT NOT NULL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    expires_at REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    worker_deaths INTEGER NOT NULL DEFAULT 0,
    restarts INTEGER NOT NULL DEFAULT 0,
    api_key TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    progress TEXT,
    result TEXT,
    error TEXT
);
CREATE INDEX IF NOT EXISTS jobs_unfinished ON jobs (state) WHERE state IN ('queued', 'running');
CREATE INDEX IF NOT EXISTS jobs_expiry ON jobs (expires_at) WHERE expires_at IS NOT NULL;
"""
# Maps belong to the API key that registered them ('' is the open service's namespace): one
# id (the content digest) per key. Created here or by ``_own_maps`` from an older file.
_MAPS_TABLE = """
CREATE TABLE {name} (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    api_key TEXT NOT NULL DEFAULT '',
    id TEXT NOT NULL,
    kind TEXT NOT NULL,
    summary TEXT NOT NULL,
    body TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    created_at REAL NOT NULL,
    UNIQUE (api_key, id)
)
"""
_MAP_COLUMNS = "seq, id, kind, summary, body, bytes, created_at, api_key"
# a queued or running job of the map's key whose request names it (jobs store {"id": ...})
_MAP_IN_USE = (
    "SELECT 1 FROM jobs WHERE state IN ('queued', 'running') AND api_key IS ? "
    "AND json_extract(request, '$.map.id') = ? LIMIT 1"
)


def _key(owner: str | None) -> str:
    """The ``api_key`` column of an owner's maps ('' for the open service)."""
    return "" if owner is None else owner


def _own_maps(db: sqlite3.Connection) -> None:
    """Create the maps table, or move a store's maps written before maps belonged to API keys
    (``id`` unique on its own) into the keyed table: they become the open service's."""
    tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if "maps" not in tables:
        db.execute(_MAPS_TABLE.format(name="maps"))
        return
    if "api_key" in {row[1] for row in db.execute("PRAGMA table_info(maps)")}:
        return
    with db:  # one transaction: the old table is gone only once its rows are copied
        db.execute("BEGIN IMMEDIATE")
        db.execute(_MAPS_TABLE.format(name="maps_keyed"))
        db.execute(
            "INSERT INTO maps_keyed (seq, api_key, id, kind, summary, body, bytes, created_at) "
            "SELECT seq, '', id, kind, summary, body, bytes, created_at FROM maps"
        )
        db.execute("DROP TABLE maps")
        db.execute("ALTER TABLE maps_keyed RENAME TO maps")


_COLUMNS = JOB_COLUMNS
_LIVE = "(expires_at IS NULL OR expires_at > ?)"


def _json(value: Any) -> str:
    """Compact JSON by pydantic-core's encoder (~5x faster than ``json.dumps`` on a result);
    NaN/Infinity as the literals ``json.loads`` reads back, as ``json.dumps`` wrote them."""
    return to_json(value, inf_nan_mode="constants").decode()


def _dumps(value: dict[str, Any] | None) -> str | None:
    return None if value is None else _json(value)


def _loads(text: str | None) -> dict[str, Any] | None:
    return None if text is None else dict(json.loads(text))


def _deliver(answers: list[tuple[asyncio.Future[Any], Any, BaseException | None]]) -> None:
    """On the loop: resolve the futures of one drained batch (skipping abandoned ones)."""
    for future, value, exc in answers:
        if future.done():
            continue
        if exc is not None:
            future.set_exception(exc)
        else:
            future.set_result(value)


def _decode_json(text: str) -> Any:
    return json.loads(text)


def _record(row: tuple[Any, ...]) -> JobRecord:
    return job_from_row(row, _decode_json)


def _map_record(row: tuple[Any, ...]) -> MapRecord:
    return MapRecord(
        seq=row[0],
        id=row[1],
        kind=row[2],
        summary=json.loads(row[3]),
        text=row[4],
        bytes=row[5],
        created_at=row[6],
        owner=row[7] or None,
    )


class SqliteJobStore(JobStore, MapStore):
    def __init__(self, path: str | Path, *, synchronous: str = "NORMAL") -> None:
        if synchronous.upper() not in SYNCHRONOUS:
            raise ValueError(f"synchronous must be one of {SYNCHRONOUS}, not {synchronous!r}")
        self.path = Path(path)
        self.synchronous = synchronous.upper()
        self._thread: ThreadPoolExecutor | None = None
        self._db: sqlite3.Connection | None = None
        # Calls waiting for the next group commit, and whether a drain is scheduled on the
        # thread (both touched by the loop and by the thread, under the lock).
        self._pending: list[tuple[Callable[[sqlite3.Connection], Any], Any, bool]] = []
        self._draining = False
        self._lock = threading.Lock()

    # -- plumbing -------------------------------------------------------------------------

    async def _call(self, fn: Callable[[sqlite3.Connection], T], *, alone: bool = False) -> T:
        """Run ``fn`` on the store's thread inside the next group commit (``alone``: in no
        transaction of ours, for a function that opens its own); its answer (or exception)
        arrives only after that commit, so nothing is reported stored before it is."""
        if self._thread is None or self._db is None:
            raise RuntimeError("job store is not open")
        loop = asyncio.get_running_loop()
        future: asyncio.Future[T] = loop.create_future()
        with self._lock:
            self._pending.append((fn, future, alone))
            schedule = not self._draining
            self._draining = True
        if schedule:
            self._thread.submit(self._drain, self._db, loop)
        return await future

    def _drain(self, db: sqlite3.Connection, loop: asyncio.AbstractEventLoop) -> None:
        """On the store's thread: run everything queued so far as one transaction (a savepoint
        per call, so one failing call does not undo the others), commit once, then hand all the
        answers back to the loop in one wake-up. Repeats until nothing is queued."""
        while True:
            with self._lock:
                batch, self._pending = self._pending, []
                if not batch:
                    self._draining = False
                    return
            answers: list[tuple[asyncio.Future[Any], Any, BaseException | None]] = []
            group: list[tuple[Callable[[sqlite3.Connection], Any], Any]] = []
            for fn, fut, alone in batch:  # in submission order
                if not alone:
                    group.append((fn, fut))
                    continue
                if group:
                    answers += self._group_commit(db, group)
                    group = []
                try:
                    answers.append((fut, fn(db), None))
                except Exception as exc:
                    answers.append((fut, None, exc))
            if group:
                answers += self._group_commit(db, group)
            loop.call_soon_threadsafe(_deliver, answers)

    @staticmethod
    def _group_commit(
        db: sqlite3.Connection, group: list[tuple[Callable[[sqlite3.Connection], Any], Any]]
    ) -> list[tuple[asyncio.Future[Any], Any, BaseException | None]]:
        answers: list[tuple[asyncio.Future[Any], Any, BaseException | None]] = []
        try:
            db.execute("BEGIN IMMEDIATE")
            for fn, fut in group:
                db.execute("SAVEPOINT call")
                try:
                    answers.append((fut, fn(db), None))
                except Exception as exc:
                    db.execute("ROLLBACK TO call")
                    answers.append((fut, None, exc))
                db.execute("RELEASE call")
            db.execute("COMMIT")
        except sqlite3.Error as exc:  # the transaction itself failed: nothing of it is stored
            if db.in_transaction:
                db.execute("ROLLBACK")
            return [(fut, None, exc) for _, fut in group]
        return answers

    def _connect(self) -> sqlite3.Connection:
        private_dir(self.path.parent)
        for suffix in ("", "-wal", "-shm"):  # owner-only before SQLite creates them
            private_file(self.path.with_name(self.path.name + suffix))
        db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute(f"PRAGMA synchronous={self.synchronous}")
        db.execute("PRAGMA busy_timeout=5000")
        db.executescript(_SCHEMA)
        columns = {row[1] for row in db.execute("PRAGMA table_info(jobs)")}
        if "restarts" not in columns:  # a store written before service restarts were counted
            db.execute("ALTER TABLE jobs ADD COLUMN restarts INTEGER NOT NULL DEFAULT 0")
        if "api_key" not in columns:  # a store written before jobs belonged to API keys
            db.execute("ALTER TABLE jobs ADD COLUMN api_key TEXT")
        _own_maps(db)
        return db

    async def open(self) -> None:
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jobstore")
        loop = asyncio.get_running_loop()
        self._db = await loop.run_in_executor(self._thread, self._connect)

    async def close(self) -> None:
        if self._db is not None and self._thread is not None:
            db, self._db = self._db, None
            await asyncio.get_running_loop().run_in_executor(self._thread, db.close)
        if self._thread is not None:
            self._thread.shutdown(wait=True)
            self._thread = None

    # -- operations -----------------------------------------------------------------------

    async def ping(self) -> bool:
        try:
            return await self._call(lambda db: db.execute("SELECT 1").fetchone() == (1,))
        except (sqlite3.Error, RuntimeError):
            return False

    async def create(self, job: JobRecord) -> tuple[JobRecord, bool]:
        now = time.time()

        def insert(db: sqlite3.Connection) -> tuple[JobRecord, bool]:
            if job.idempotency_key is not None:  # an expired holder gives its key up
                db.execute(
                    "DELETE FROM jobs WHERE idempotency_key = ? AND expires_at <= ?",
                    (job.idempotency_key, now),
                )
            try:
                cur = db.execute(
                    f"INSERT INTO jobs ({_COLUMNS.removeprefix('seq, ')}) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        job.id,
                        job.algorithm,
                        _json(job.request),
                        job.request_hash,
                        job.idempotency_key,
                        job.state.value,
                        job.created_at,
                        job.started_at,
                        job.finished_at,
                        job.expires_at,
                        job.attempts,
                        job.worker_deaths,
                        job.restarts,
                        job.owner,
                        int(job.cancel_requested),
                        _dumps(job.progress),
                        _dumps(job.result),
                        _dumps(job.error),
                    ),
                )
            except sqlite3.IntegrityError:
                row = db.execute(
                    f"SELECT {_COLUMNS} FROM jobs WHERE idempotency_key = ?",
                    (job.idempotency_key,),
                ).fetchone()
                if row is None:  # the id collided, not the key: never silently drop a job
                    raise
                return _record(row), False
            job.seq = int(cur.lastrowid or 0)
            return job, True

        return await self._call(insert)

    async def get(self, job_id: str) -> JobRecord | None:
        return await self._live_one("id", job_id)

    async def by_idempotency_key(self, key: str) -> JobRecord | None:
        return await self._live_one("idempotency_key", key)

    async def _live_one(self, column: str, value: str) -> JobRecord | None:
        """The unexpired job whose ``column`` (a fixed name, never user input) is ``value``."""
        now = time.time()

        def select(db: sqlite3.Connection) -> JobRecord | None:
            row = db.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE {column} = ? AND {_LIVE}", (value, now)
            ).fetchone()
            return None if row is None else _record(row)

        return await self._call(select)

    async def update(self, job: JobRecord) -> bool:
        values = (
            job.state.value,
            job.started_at,
            job.finished_at,
            job.expires_at,
            job.attempts,
            job.worker_deaths,
            job.restarts,
            int(job.cancel_requested),
            _dumps(job.progress),
            _dumps(job.result),
            _dumps(job.error),
            job.id,
        )

        def write(db: sqlite3.Connection) -> bool:
            cur = db.execute(
                "UPDATE jobs SET state = ?, started_at = ?, finished_at = ?, expires_at = ?, "
                "attempts = ?, worker_deaths = ?, restarts = ?, cancel_requested = ?, "
                "progress = ?, result = ?, error = ? WHERE id = ?",
                values,
            )
            return cur.rowcount == 1

        return await self._call(write)

    async def delete(self, job_id: str) -> bool:
        return await self._call(
            lambda db: db.execute("DELETE FROM jobs WHERE id = ?", (job_id,)).rowcount == 1
        )

    async def page(
        self,
        *,
        limit: int,
        cursor: str | None = None,
        state: JobState | None = None,
        owner: str | None = None,
    ) -> Page:
        clauses: list[str] = [_LIVE]
        args: list[Any] = [time.time()]
        if owner is not None:
            clauses.append("api_key = ?")
            args.append(owner)
        if cursor is not None:
            clauses.append("seq < ?")
            args.append(int(cursor))
        if state is not None:
            clauses.append("state = ?")
            args.append(state.value)

        def select(db: sqlite3.Connection) -> Page:
            rows = db.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE {' AND '.join(clauses)} "
                "ORDER BY seq DESC LIMIT ?",
                (*args, limit + 1),
            ).fetchall()
            items = [_record(r) for r in rows[:limit]]
            more = len(rows) > limit
            return Page(items, str(items[-1].seq) if more and items else None)

        return await self._call(select)

    async def recover(self) -> list[JobRecord]:
        def requeue(db: sqlite3.Connection) -> list[JobRecord]:
            with db:  # one transaction: every interrupted run is counted exactly once
                db.execute("BEGIN IMMEDIATE")
                db.execute(
                    "UPDATE jobs SET state = 'queued', restarts = restarts + 1 "
                    "WHERE state = 'running'"
                )
                rows = db.execute(
                    f"SELECT {_COLUMNS} FROM jobs WHERE state = 'queued' ORDER BY seq"
                ).fetchall()
            return [_record(r) for r in rows]

        return await self._call(requeue, alone=True)

    async def purge_expired(self, now: float) -> int:
        finished = ", ".join(f"'{s.value}'" for s in sorted(TERMINAL))

        def purge(db: sqlite3.Connection) -> int:
            cur = db.execute(
                f"DELETE FROM jobs WHERE expires_at <= ? AND state IN ({finished})", (now,)
            )
            return cur.rowcount

        return await self._call(purge)

    # -- maps -----------------------------------------------------------------------------

    async def put_map(
        self, record: MapRecord, *, max_maps: int | None = None
    ) -> tuple[MapRecord, bool]:
        key = _key(record.owner)

        def insert(db: sqlite3.Connection) -> tuple[MapRecord, bool]:
            with db:
                db.execute("BEGIN IMMEDIATE")
                row = db.execute(
                    f"SELECT {_MAP_COLUMNS} FROM maps WHERE api_key = ? AND id = ?",
                    (key, record.id),
                ).fetchone()
                if row is not None:
                    return _map_record(row), False
                if max_maps is not None:
                    (count,) = db.execute(
                        "SELECT COUNT(*) FROM maps WHERE api_key = ?", (key,)
                    ).fetchone()
                    if count >= max_maps:
                        raise MapLimitReached(count)
                cur = db.execute(
                    "INSERT INTO maps (api_key, id, kind, summary, body, bytes, created_at) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (
                        key,
                        record.id,
                        record.kind,
                        _json(record.summary),
                        record.text,
                        record.bytes,
                        record.created_at,
                    ),
                )
                record.seq = int(cur.lastrowid or 0)
            return record, True

        return await self._call(insert, alone=True)  # its own transaction

    async def get_map(self, map_id: str, owner: str | None = None) -> MapRecord | None:
        def select(db: sqlite3.Connection) -> MapRecord | None:
            row = db.execute(
                f"SELECT {_MAP_COLUMNS} FROM maps WHERE api_key = ? AND id = ?",
                (_key(owner), map_id),
            ).fetchone()
            return None if row is None else _map_record(row)

        return await self._call(select)

    async def map_page(
        self, *, limit: int, cursor: str | None = None, owner: str | None = None
    ) -> MapPage:
        where = "WHERE api_key = ?"
        args: list[Any] = [_key(owner)]
        if cursor is not None:
            where += " AND seq < ?"
            args.append(int(cursor))

        def select(db: sqlite3.Connection) -> MapPage:
            rows = db.execute(
                f"SELECT seq, id, kind, summary, '', bytes, created_at, api_key FROM maps {where} "
                "ORDER BY seq DESC LIMIT ?",
                (*args, limit + 1),
            ).fetchall()
            items = [_map_record(row) for row in rows[:limit]]
            more = len(rows) > limit
            return MapPage(items, str(items[-1].seq) if more and items else None)

        return await self._call(select)

    async def delete_map(self, map_id: str, owner: str | None = None) -> str:
        key = _key(owner)

        def delete(db: sqlite3.Connection) -> str:
            with db:
                db.execute("BEGIN IMMEDIATE")
                if db.execute(_MAP_IN_USE, (owner, map_id)).fetchone() is not None:
                    exists = db.execute(
                        "SELECT 1 FROM maps WHERE api_key = ? AND id = ?", (key, map_id)
                    ).fetchone()
                    return "in_use" if exists else "missing"
                cur = db.execute("DELETE FROM maps WHERE api_key = ? AND id = ?", (key, map_id))
                return "deleted" if cur.rowcount == 1 else "missing"

        return await self._call(delete, alone=True)  # its own transaction
