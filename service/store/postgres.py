"""PostgreSQL job store (psycopg 3): the store for several API replicas sharing one database.

Same contract as the SQLite store (``service/store/base.py``): atomic idempotency-key claims
(a UNIQUE column, so two replicas racing with one key make one job), newest-first paging by a
store-assigned sequence, recovery of interrupted runs in one transaction. Schema changes are
numbered migrations applied at ``open()`` under an advisory lock, so replicas starting together
apply each once. Every call is one short transaction on a small async connection pool; the
event loop never blocks on the database.

Group commit (as the SQLite store's): a job's writes – a create without an idempotency key, a
state write, a progress report – queue for one writer; whatever queued while its last batch was
in flight goes out as ONE statement (``_WRITES``: the batch's rows as one JSON array, inserted,
updated and announced by data-modifying CTEs; one round trip, one transaction, one commit), and
every caller hears back only after that commit (a job is still stored before its 202, its result
before it is reported done). A statement writes a row at most once, so a batch ends before the
second write of one job (that one goes in the next round, in order). A single write goes alone,
as its own smaller statement. If a batch fails, nothing of it is stored and each of its writes
runs again alone, so one failing write fails only its caller. JSON goes out as text encoded by
pydantic-core (``_dumps``), not by ``json.dumps``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import psycopg
from psycopg.rows import TupleRow
from psycopg.types.json import Json, Jsonb
from psycopg_pool import AsyncConnectionPool
from pydantic_core import from_json, to_json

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

# Migrations, in order; each runs once per database (``schema_migrations`` remembers).
MIGRATIONS: Sequence[str] = (
    """
    CREATE TABLE jobs (
        seq BIGSERIAL PRIMARY KEY,
        id TEXT NOT NULL UNIQUE,
        algorithm TEXT NOT NULL,
        request JSONB NOT NULL,
        request_hash TEXT NOT NULL,
        idempotency_key TEXT UNIQUE,
        state TEXT NOT NULL,
        created_at DOUBLE PRECISION NOT NULL,
        started_at DOUBLE PRECISION,
        finished_at DOUBLE PRECISION,
        expires_at DOUBLE PRECISION,
        attempts INTEGER NOT NULL DEFAULT 0,
        worker_deaths INTEGER NOT NULL DEFAULT 0,
        cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
        progress JSONB,
        result JSONB,
        error JSONB
    );
    CREATE INDEX jobs_unfinished ON jobs (state) WHERE state IN ('queued', 'running');
    CREATE INDEX jobs_expiry ON jobs (expires_at) WHERE expires_at IS NOT NULL;
    """,
    """
    CREATE TABLE maps (
        seq BIGSERIAL PRIMARY KEY,
        id TEXT NOT NULL UNIQUE,
        kind TEXT NOT NULL,
        summary JSONB NOT NULL,
        body TEXT NOT NULL,
        bytes BIGINT NOT NULL,
        created_at DOUBLE PRECISION NOT NULL
    );
    CREATE INDEX jobs_unfinished_map ON jobs ((request -> 'map' ->> 'id'))
        WHERE state IN ('queued', 'running');
    """,
    # issue 12: a service restart is counted apart from a worker death
    "ALTER TABLE jobs ADD COLUMN restarts INTEGER NOT NULL DEFAULT 0",
    # issue 16: the replica running (or holding queued) a job, under a renewed lease
    """
    ALTER TABLE jobs ADD COLUMN owner TEXT;
    ALTER TABLE jobs ADD COLUMN lease_until DOUBLE PRECISION;
    CREATE INDEX jobs_leases ON jobs (lease_until) WHERE state IN ('queued', 'running');
    """,
    # issue 12: the API key that submitted a job (``owner`` above is the replica)
    "ALTER TABLE jobs ADD COLUMN api_key TEXT",
    # issue 12: maps belong to the API key that registered them ('' is the open service's, so
    # maps registered before are); one id (the content digest) per key
    """
    ALTER TABLE maps ADD COLUMN api_key TEXT NOT NULL DEFAULT '';
    ALTER TABLE maps DROP CONSTRAINT maps_id_key;
    ALTER TABLE maps ADD CONSTRAINT maps_api_key_id_key UNIQUE (api_key, id);
    """,
    # issue 16: a job's row (request and result, a few KiB) stays uncompressed in its page up to
    # the largest target: compressing every result (pglz) was a fifth of the server's CPU. The
    # result, progress and error are stored as the JSON text they arrive as (``json``): JSONB
    # parsed every number of a result (and made it 2-3x larger, hence the compression); no
    # query looks inside them. The request stays JSONB (an index reads its map id).
    """
    ALTER TABLE jobs SET (toast_tuple_target = 8160);
    ALTER TABLE jobs ALTER COLUMN progress TYPE json USING progress::json,
        ALTER COLUMN result TYPE json USING result::json,
        ALTER COLUMN error TYPE json USING error::json;
    """,
)
CHANNEL = "planner_jobs"  # pg_notify channel: {"id", "kind": state|progress|cancel, ...}
log = logging.getLogger("service.store.postgres")
_MAP_COLUMNS = "seq, id, kind, summary, body, bytes, created_at, api_key"
_MAP_LOCK = 0x6D617073  # advisory lock id ("maps"): registration count and delete checks
_MIGRATION_LOCK = 0x706C616E  # advisory lock id ("plan")

_COLUMNS = JOB_COLUMNS
_LIVE = "(expires_at IS NULL OR expires_at > %s)"


def _dumps(value: Any) -> str:
    """Compact JSON by pydantic-core's encoder (~5x faster than ``json.dumps`` on a result);
    NaN/Infinity as null (JSONB has no such numbers; the wire data has none either)."""
    return to_json(value, inf_nan_mode="null").decode()


def _json(value: dict[str, Any] | None) -> Json | None:
    return None if value is None else Json(value, dumps=_dumps)


# A queued write: its row of ``_WRITES`` (``k`` the kind, ``id`` the job) and its caller's future.
_Write = tuple[dict[str, Any], "asyncio.Future[TupleRow | None]"]
_CREATE, _UPDATE, _PROGRESS = "c", "u", "p"
# Every group-committed write is this one statement on a JSON array of rows, one per write (a
# job at most once): creates inserted, state writes fenced by ownership, progress reports only
# on a running job this replica owns; every written state and progress announced (pg_notify of
# the row's ``note``) in the same transaction. Answers: (kind, id, seq or cancel_requested).
_ROW_TYPES = (
    "k text, id text, algorithm text, request jsonb, request_hash text, idempotency_key text, "
    "state text, created_at float8, started_at float8, finished_at float8, expires_at float8, "
    "attempts integer, worker_deaths integer, restarts integer, api_key text, "
    "cancel_requested boolean, progress json, result json, error json, lease_until float8, "
    "note text"
)
_INSERTED = (
    "id, algorithm, request, request_hash, idempotency_key, state, created_at, started_at, "
    "finished_at, expires_at, attempts, worker_deaths, restarts, api_key, cancel_requested, "
    "progress, result, error"
)
_WRITES = (
    "WITH w AS MATERIALIZED (SELECT * FROM "
    f"json_to_recordset(%(rows)s::json) AS w({_ROW_TYPES})), "
    f"created AS (INSERT INTO jobs ({_INSERTED}, owner, lease_until) "
    f"SELECT {_INSERTED}, %(replica)s, lease_until FROM w WHERE k = 'c' RETURNING id, seq), "
    "updated AS (UPDATE jobs AS j SET state = w.state, started_at = w.started_at, "
    "finished_at = w.finished_at, expires_at = w.expires_at, attempts = w.attempts, "
    "worker_deaths = w.worker_deaths, restarts = w.restarts, "
    "cancel_requested = j.cancel_requested OR w.cancel_requested, progress = w.progress, "
    "result = w.result, error = w.error, lease_until = w.lease_until "
    "FROM w WHERE w.k = 'u' AND j.id = w.id AND j.id = ANY(%(ids)s::text[]) "
    "AND (j.owner IS NULL OR j.owner = %(replica)s) "
    "RETURNING j.id, j.cancel_requested, w.note), "
    "progressed AS (UPDATE jobs AS j SET progress = w.progress FROM w "
    "WHERE w.k = 'p' AND j.id = w.id AND j.id = ANY(%(ids)s::text[]) "
    "AND j.owner = %(replica)s AND j.state = 'running' "
    "RETURNING j.id, w.note) "
    "SELECT 'c', id, seq, NULL::boolean, NULL::text FROM created "
    "UNION ALL SELECT 'u', id, NULL, cancel_requested, pg_notify(%(channel)s, note)::text "
    "FROM updated "
    "UNION ALL SELECT 'p', id, NULL, NULL, pg_notify(%(channel)s, note)::text FROM progressed"
)
# A write alone goes as its own statement (the same answer columns: seq, cancel_requested),
# which costs the server less than ``_WRITES`` on one row.
_JSON_COLUMNS = ("request", "progress", "result", "error")
_ALONE = {
    _CREATE: f"INSERT INTO jobs ({_INSERTED}, owner, lease_until) VALUES (%(id)s, "
    "%(algorithm)s, %(request)s::jsonb, %(request_hash)s, %(idempotency_key)s, %(state)s, "
    "%(created_at)s, %(started_at)s, %(finished_at)s, %(expires_at)s, %(attempts)s, "
    "%(worker_deaths)s, %(restarts)s, %(api_key)s, %(cancel_requested)s, %(progress)s::json, "
    "%(result)s::json, %(error)s::json, %(replica)s, %(lease_until)s) "
    "RETURNING seq, NULL::boolean",
    _UPDATE: "WITH written AS (UPDATE jobs SET state = %(state)s, started_at = %(started_at)s, "
    "finished_at = %(finished_at)s, expires_at = %(expires_at)s, attempts = %(attempts)s, "
    "worker_deaths = %(worker_deaths)s, restarts = %(restarts)s, "
    "cancel_requested = cancel_requested OR %(cancel_requested)s, "
    "progress = %(progress)s::json, result = %(result)s::json, error = %(error)s::json, "
    "lease_until = %(lease_until)s "
    "WHERE id = %(id)s AND (owner IS NULL OR owner = %(replica)s) RETURNING cancel_requested) "
    "SELECT NULL::bigint, cancel_requested, pg_notify(%(channel)s, %(note)s) FROM written",
    _PROGRESS: "WITH written AS (UPDATE jobs SET progress = %(progress)s::json "
    "WHERE id = %(id)s AND owner = %(replica)s AND state = 'running' RETURNING id) "
    "SELECT NULL::bigint, NULL::boolean, pg_notify(%(channel)s, %(note)s) FROM written",
}


def _record(row: TupleRow) -> JobRecord:
    return job_from_row(row, lambda value: value)  # JSONB arrives decoded


def _map_record(row: TupleRow) -> MapRecord:
    return MapRecord(
        seq=int(row[0]),
        id=row[1],
        kind=row[2],
        summary=row[3],
        text=row[4],
        bytes=int(row[5]),
        created_at=row[6],
        owner=row[7] or None,
    )


def _key(owner: str | None) -> str:
    """The ``api_key`` column of an owner's maps ('' for the open service)."""
    return "" if owner is None else owner


async def _configure(conn: psycopg.AsyncConnection[TupleRow]) -> None:
    """A pool connection's session. Prepared statements (psycopg prepares a statement on its
    5th run) keep one generic plan: the server would otherwise plan ``_WRITES`` afresh on
    every run (its custom plans look cheaper), which costs more than running it. No
    sequential scans: a generic plan made while ``jobs`` was nearly empty would otherwise scan
    the whole table for every write once it has grown (the plan is only replanned after the
    next ANALYZE); every query of this store has an index to take instead."""
    await conn.execute("SET plan_cache_mode = force_generic_plan; SET enable_seqscan = off")


class PostgresJobStore(JobStore, MapStore):
    """Replicas: every unfinished job has an ``owner`` (the replica that queued or runs it) and
    a ``lease_until`` the owner renews (``renew``); ``recover`` claims the jobs whose lease ran
    out (a dead replica's) with ``FOR UPDATE SKIP LOCKED``, so each is taken by one replica.
    Writes of a job are fenced by ownership (``update`` of a job another replica took over
    answers False), so a job is never completed twice. Every write of a job and every progress
    report is announced with ``pg_notify`` in the same transaction; ``listen`` delivers them."""

    replicated = True

    def __init__(
        self,
        url: str,
        *,
        replica: str = "replica",
        lease_s: float = 15.0,
        min_size: int = 1,
        max_size: int = 4,
    ) -> None:
        self.url = url
        self.replica = replica
        self.lease_s = lease_s
        self._pool: AsyncConnectionPool | None = None
        self._sizes = (min_size, max_size)
        # Writes waiting for the next group commit: (statement, parameters, caller's future);
        # ``_writer`` the task sending them, batch after batch, while there are any.
        self._writes: list[_Write] = []
        self._writer: asyncio.Task[None] | None = None

    @property
    def pool(self) -> AsyncConnectionPool:
        if self._pool is None:
            raise RuntimeError("job store is not open")
        return self._pool

    async def open(self) -> None:
        pool = AsyncConnectionPool(
            self.url,
            min_size=self._sizes[0],
            max_size=self._sizes[1],
            open=False,
            kwargs={"autocommit": True},
            configure=_configure,
        )
        await pool.open(wait=True, timeout=30)
        self._pool = pool
        await self.migrate()

    async def migrate(self) -> int:
        """Apply the migrations this database lacks; returns the schema version."""
        async with self.pool.connection() as conn, conn.transaction():
            await conn.execute("SELECT pg_advisory_xact_lock(%s)", (_MIGRATION_LOCK,))
            await conn.execute(
                "CREATE TABLE IF NOT EXISTS schema_migrations ("
                "version INTEGER PRIMARY KEY, applied_at DOUBLE PRECISION NOT NULL)"
            )
            cur = await conn.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations")
            row = await cur.fetchone()
            version = int(row[0]) if row else 0
            for number, sql in enumerate(MIGRATIONS[version:], start=version + 1):
                await conn.execute(sql)
                await conn.execute(
                    "INSERT INTO schema_migrations (version, applied_at) VALUES (%s, %s)",
                    (number, time.time()),
                )
            return len(MIGRATIONS)

    async def close(self) -> None:
        while self._writer is not None:  # let queued writes finish: their callers are waiting
            await asyncio.gather(self._writer, return_exceptions=True)
        if self._pool is not None:
            pool, self._pool = self._pool, None
            await pool.close()

    # -- group commit ---------------------------------------------------------------------

    async def _write(self, kind: str, values: dict[str, Any]) -> TupleRow | None:
        """Queue one write of a job (``kind``: ``_CREATE``, ``_UPDATE`` or ``_PROGRESS``, its
        ``values`` one row of ``_WRITES``) for the next group commit; its row of ``_WRITES``'
        answer (None: nothing was written), once the statement holding it is committed. The
        batches are sent by one writer task, not by a caller's: a caller that gives up (is
        cancelled) leaves the others' writes alone (its own, once queued, is still sent)."""
        pool = self.pool  # raises if the store is not open
        future: asyncio.Future[TupleRow | None] = asyncio.get_running_loop().create_future()
        values["k"] = kind
        self._writes.append((values, future))
        if self._writer is None:
            self._writer = asyncio.create_task(self._drain(pool), name="pg-group-commit")
        return await future

    async def _drain(self, pool: AsyncConnectionPool) -> None:
        try:
            while self._writes:
                await asyncio.sleep(0)  # one more turn of the loop: what else is ready queues
                await self._round(pool)
        finally:
            self._writer = None
            if self._writes:  # the writer itself was cancelled (event loop shutting down)
                left, self._writes = self._writes, []
                for _, future in left:
                    if not future.done():
                        future.set_exception(RuntimeError("job store closed"))

    def _next_batch(self) -> list[_Write]:
        """The queued writes up to the first second write of one job (one statement cannot
        write a row twice; that write and the ones after it wait for the next round, in order)."""
        ids: set[str] = set()
        for i, (values, _) in enumerate(self._writes):
            if values["id"] in ids:
                batch, self._writes = self._writes[:i], self._writes[i:]
                return batch
            ids.add(values["id"])
        batch, self._writes = self._writes, []
        return batch

    async def _round(self, pool: AsyncConnectionPool) -> None:
        """Send the next batch: one statement."""
        batch = self._next_batch()
        try:
            async with pool.connection() as conn:
                if len(batch) == 1:
                    await self._alone(conn, batch[0])
                else:
                    await self._together(conn, batch)
        except BaseException as exc:  # no connection (or cancelled): tell the callers
            for _, future in batch:
                if not future.done():
                    future.set_exception(exc)
            if not isinstance(exc, Exception):
                raise

    async def _alone(self, conn: Any, write: _Write) -> None:
        values, future = write
        params = {**values, "replica": self.replica, "channel": CHANNEL}
        for column in _JSON_COLUMNS:
            if params.get(column) is not None:
                params[column] = _dumps(params[column])
        try:
            cur = await conn.execute(_ALONE[values["k"]], params)
            row = await cur.fetchone()
        except psycopg.Error as exc:
            if not future.done():  # (a caller that gave up has a cancelled future)
                future.set_exception(exc)
        else:
            if not future.done():
                future.set_result(row)

    async def _together(self, conn: Any, batch: list[_Write]) -> None:
        """The whole batch in one statement (one round trip, one transaction, one commit)."""
        try:
            rows = await self._send(conn, batch)
        except psycopg.Error:  # nothing of the batch is stored: each write again, alone
            for write in batch:
                await self._alone(conn, write)
            return
        for values, future in batch:
            if not future.done():  # (a caller that gave up has a cancelled future)
                future.set_result(rows.get((values["k"], values["id"])))

    async def _send(self, conn: Any, batch: list[_Write]) -> dict[tuple[str, str], TupleRow]:
        """Run ``_WRITES`` on the batch's rows (one JSON array); its answer rows by (kind, id)."""
        rows = _dumps([values for values, _ in batch])
        ids = [values["id"] for values, _ in batch]  # (the index finds the rows written)
        params = {"rows": rows, "ids": ids, "replica": self.replica, "channel": CHANNEL}
        cur = await conn.execute(_WRITES, params)
        return {(str(r[0]), str(r[1])): r[2:] for r in await cur.fetchall()}

    # -- operations -----------------------------------------------------------------------

    async def ping(self) -> bool:
        try:
            async with self.pool.connection(timeout=2) as conn:
                cur = await conn.execute("SELECT 1")
                return await cur.fetchone() == (1,)
        except (psycopg.Error, RuntimeError, TimeoutError):
            return False

    async def create(self, job: JobRecord) -> tuple[JobRecord, bool]:
        now = time.time()
        if job.idempotency_key is None:  # one row of the next group commit
            row = await self._write(_CREATE, {
                "id": job.id, "algorithm": job.algorithm, "request": job.request,
                "request_hash": job.request_hash, "idempotency_key": None,
                "state": job.state.value, "created_at": job.created_at,
                "started_at": job.started_at, "finished_at": job.finished_at,
                "expires_at": job.expires_at, "attempts": job.attempts,
                "worker_deaths": job.worker_deaths, "restarts": job.restarts,
                "api_key": job.owner, "cancel_requested": job.cancel_requested,
                "progress": job.progress, "result": job.result, "error": job.error,
                "lease_until": now + self.lease_s,
            })  # fmt: skip
            if row is None:  # cannot happen without a key (no conflict target to hit)
                raise RuntimeError(f"job {job.id} was not stored")
            job.seq = int(row[0])
            return job, True
        values = (
            job.id,
            job.algorithm,
            Jsonb(job.request, dumps=_dumps),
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
            job.cancel_requested,
            _json(job.progress),
            _json(job.result),
            _json(job.error),
            self.replica,
            now + self.lease_s,
        )
        insert = (
            f"INSERT INTO jobs ({_INSERTED}, owner, lease_until) VALUES "
            "(%s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s) "
            "ON CONFLICT (idempotency_key) DO NOTHING RETURNING seq"
        )  # ON CONFLICT on the key only: an id collision still raises (never drop a job)
        # With a key: an expired holder gives it up first, in the same transaction; pipeline
        # mode sends BEGIN, DELETE and INSERT in one round trip (and COMMIT in a second).
        async with self.pool.connection() as conn, conn.pipeline(), conn.transaction():
            await conn.execute(
                "DELETE FROM jobs WHERE idempotency_key = %s AND expires_at <= %s",
                (job.idempotency_key, now),
            )
            cur = await conn.execute(insert, values)
            row = await cur.fetchone()
            if row is not None:
                job.seq = int(row[0])
                return job, True
            cur = await conn.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE idempotency_key = %s",
                (job.idempotency_key,),
            )
            held = await cur.fetchone()
        if held is None:  # the holder expired and was purged between the two statements
            return await self.create(job)
        return _record(held), False

    async def get(self, job_id: str) -> JobRecord | None:
        return await self._live_one("id", job_id)

    async def by_idempotency_key(self, key: str) -> JobRecord | None:
        return await self._live_one("idempotency_key", key)

    async def _live_one(self, column: str, value: str) -> JobRecord | None:
        """The unexpired job whose ``column`` (a fixed name, never user input) is ``value``."""
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE {column} = %s AND {_LIVE}",
                (value, time.time()),
            )
            row = await cur.fetchone()
        return None if row is None else _record(row)

    async def update(self, job: JobRecord) -> bool:
        """Write the job if this replica still owns it (or nobody does); False if it was
        deleted or taken over. A cancel another replica requested is never written back."""
        note = _dumps({"id": job.id, "kind": "state", "state": job.state.value})
        # One row of the next group commit: the write, fenced by ownership, and its
        # notification, sent only if the row was written.
        row = await self._write(_UPDATE, {
            "id": job.id, "state": job.state.value, "started_at": job.started_at,
            "finished_at": job.finished_at, "expires_at": job.expires_at,
            "attempts": job.attempts, "worker_deaths": job.worker_deaths,
            "restarts": job.restarts, "cancel_requested": job.cancel_requested,
            "progress": job.progress, "result": job.result, "error": job.error,
            "lease_until": time.time() + self.lease_s, "note": note,
        })  # fmt: skip
        if row is None:
            return False
        job.cancel_requested = bool(row[1])
        return True

    async def _notify(self, conn: Any, payload: dict[str, Any]) -> None:
        await conn.execute("SELECT pg_notify(%s, %s)", (CHANNEL, _dumps(payload)))

    # -- replicas -------------------------------------------------------------------------

    async def renew(self) -> list[str]:
        """Extend this replica's leases; the ids of its jobs with a cancel requested (a cancel
        flag is also polled here, since a NOTIFY can be lost)."""
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                "UPDATE jobs SET lease_until = %s WHERE owner = %s "
                "AND state IN ('queued', 'running') RETURNING id, cancel_requested",
                (time.time() + self.lease_s, self.replica),
            )
            rows = await cur.fetchall()
        return [str(r[0]) for r in rows if r[1]]

    async def request_cancel(self, job_id: str) -> JobRecord | None:
        """Flag an unfinished job owned elsewhere as cancelled and tell its owner."""
        async with self.pool.connection() as conn, conn.transaction():
            await conn.execute(
                "UPDATE jobs SET cancel_requested = TRUE "
                "WHERE id = %s AND state IN ('queued', 'running')",
                (job_id,),
            )
            await self._notify(conn, {"id": job_id, "kind": "cancel"})
        return await self.get(job_id)

    async def publish_progress(self, job_id: str, progress: dict[str, Any]) -> None:
        """Store a running job's latest progress and announce it (one transaction)."""
        note = _dumps({"id": job_id, "kind": "progress", "progress": progress})
        # one row of the next group commit: write and notify
        await self._write(_PROGRESS, {"id": job_id, "progress": progress, "note": note})

    async def listen(self, deliver: Callable[[dict[str, Any]], None]) -> None:
        """Deliver every notification on ``CHANNEL`` until cancelled; reconnects after a
        lost connection (the lease loop's polling covers what is missed meanwhile)."""
        while True:
            try:
                conn = await psycopg.AsyncConnection.connect(self.url, autocommit=True)
                async with conn:
                    await conn.execute(f"LISTEN {CHANNEL}")
                    async for note in conn.notifies():
                        with contextlib.suppress(ValueError):
                            deliver(dict(from_json(note.payload)))
            except asyncio.CancelledError:
                raise
            except Exception:  # the database went away: try again shortly
                log.warning("lost the job notification connection; reconnecting")
                await asyncio.sleep(1.0)

    async def delete(self, job_id: str) -> bool:
        async with self.pool.connection() as conn:
            cur = await conn.execute("DELETE FROM jobs WHERE id = %s", (job_id,))
            return cur.rowcount == 1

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
        if owner is not None:  # the API key's jobs (not the replica ``owner`` column)
            clauses.append("api_key = %s")
            args.append(owner)
        if cursor is not None:
            clauses.append("seq < %s")
            args.append(int(cursor))
        if state is not None:
            clauses.append("state = %s")
            args.append(state.value)
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE {' AND '.join(clauses)} "
                "ORDER BY seq DESC LIMIT %s",
                (*args, limit + 1),
            )
            rows = await cur.fetchall()
        items = [_record(r) for r in rows[:limit]]
        more = len(rows) > limit
        return Page(items, str(items[-1].seq) if more and items else None)

    async def recover(self) -> list[JobRecord]:
        """Claim the unfinished jobs that are this replica's from an earlier run, nobody's, or
        a replica's whose lease ran out; running ones go back to queued with one more
        ``restarts``. ``SKIP LOCKED``: replicas recovering at once each take different jobs."""
        return await self._claim("owner IS NULL OR owner = %s OR lease_until < %s")

    async def adopt(self) -> list[JobRecord]:
        """``recover`` for a running replica: only the jobs of replicas whose lease ran out."""
        return await self._claim(
            "owner IS DISTINCT FROM %s AND (owner IS NULL OR lease_until < %s)"
        )

    async def _claim(self, which: str) -> list[JobRecord]:
        """Take the unfinished jobs ``which`` (a fixed clause of this module, with this
        replica's name and the time as its two parameters) and queue them under a fresh lease."""
        now = time.time()
        async with self.pool.connection() as conn, conn.transaction():
            cur = await conn.execute(
                "UPDATE jobs SET owner = %s, lease_until = %s, state = 'queued', "
                "restarts = restarts + (CASE WHEN state = 'running' THEN 1 ELSE 0 END) "
                "WHERE id IN (SELECT id FROM jobs WHERE state IN ('queued', 'running') "
                f"AND ({which}) ORDER BY seq FOR UPDATE SKIP LOCKED) "
                f"RETURNING {_COLUMNS}",
                (self.replica, now + self.lease_s, self.replica, now),
            )
            rows = await cur.fetchall()
        return sorted((_record(r) for r in rows), key=lambda r: r.seq)

    async def purge_expired(self, now: float) -> int:
        finished = [s.value for s in sorted(TERMINAL)]
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                "DELETE FROM jobs WHERE expires_at <= %s AND state = ANY(%s)", (now, finished)
            )
            return cur.rowcount

    # -- maps -----------------------------------------------------------------------------

    async def put_map(
        self, record: MapRecord, *, max_maps: int | None = None
    ) -> tuple[MapRecord, bool]:
        key = _key(record.owner)
        async with self.pool.connection() as conn, conn.transaction():
            await conn.execute("SELECT pg_advisory_xact_lock(%s)", (_MAP_LOCK,))
            cur = await conn.execute(
                f"SELECT {_MAP_COLUMNS} FROM maps WHERE api_key = %s AND id = %s",
                (key, record.id),
            )
            row = await cur.fetchone()
            if row is not None:
                return _map_record(row), False
            if max_maps is not None:
                cur = await conn.execute("SELECT COUNT(*) FROM maps WHERE api_key = %s", (key,))
                counted = await cur.fetchone()
                if counted is not None and int(counted[0]) >= max_maps:
                    raise MapLimitReached(int(counted[0]))
            cur = await conn.execute(
                "INSERT INTO maps (api_key, id, kind, summary, body, bytes, created_at) "
                "VALUES (%s, %s, %s, %s, %s, %s, %s) RETURNING seq",
                (
                    key,
                    record.id,
                    record.kind,
                    Jsonb(record.summary),
                    record.text,
                    record.bytes,
                    record.created_at,
                ),
            )
            inserted = await cur.fetchone()
            record.seq = int(inserted[0]) if inserted else 0
            return record, True

    async def get_map(self, map_id: str, owner: str | None = None) -> MapRecord | None:
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                f"SELECT {_MAP_COLUMNS} FROM maps WHERE api_key = %s AND id = %s",
                (_key(owner), map_id),
            )
            row = await cur.fetchone()
        return None if row is None else _map_record(row)

    async def map_page(
        self, *, limit: int, cursor: str | None = None, owner: str | None = None
    ) -> MapPage:
        where = "WHERE api_key = %s"
        args: list[Any] = [_key(owner)]
        if cursor is not None:
            where += " AND seq < %s"
            args.append(int(cursor))
        async with self.pool.connection() as conn:
            cur = await conn.execute(
                f"SELECT seq, id, kind, summary, '', bytes, created_at, api_key FROM maps {where} "
                "ORDER BY seq DESC LIMIT %s",
                (*args, limit + 1),
            )
            rows = await cur.fetchall()
        items = [_map_record(r) for r in rows[:limit]]
        more = len(rows) > limit
        return MapPage(items, str(items[-1].seq) if more and items else None)

    async def delete_map(self, map_id: str, owner: str | None = None) -> str:
        key = _key(owner)
        async with self.pool.connection() as conn, conn.transaction():
            await conn.execute("SELECT pg_advisory_xact_lock(%s)", (_MAP_LOCK,))
            cur = await conn.execute(
                "SELECT 1 FROM jobs WHERE state IN ('queued', 'running') "
                "AND api_key IS NOT DISTINCT FROM %s AND request -> 'map' ->> 'id' = %s LIMIT 1",
                (owner, map_id),
            )
            if await cur.fetchone() is not None:
                cur = await conn.execute(
                    "SELECT 1 FROM maps WHERE api_key = %s AND id = %s", (key, map_id)
                )
                return "in_use" if await cur.fetchone() is not None else "missing"
            cur = await conn.execute(
                "DELETE FROM maps WHERE api_key = %s AND id = %s", (key, map_id)
            )
            return "deleted" if cur.rowcount == 1 else "missing"
