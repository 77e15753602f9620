"""The job store contract, run against every store: SQLite (a real file) and PostgreSQL (a
throwaway cluster started by the suite), each reopened between steps."""

from __future__ import annotations

import asyncio
import sqlite3
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TypeVar

import pytest

from service.store import JobRecord, JobState, JobStore, SqliteJobStore

T = TypeVar("T")
Location = Path | str  # a SQLite file or a PostgreSQL URL


@pytest.fixture(params=["sqlite", "postgres"])
def where(request: pytest.FixtureRequest, tmp_path: Path) -> Location:
    if request.param == "postgres":
        return str(request.getfixturevalue("postgres_url"))
    return tmp_path / "jobs.sqlite3"


def open_store(location: Location) -> JobStore:
    if isinstance(location, Path):
        return SqliteJobStore(location)
    from service.store.postgres import PostgresJobStore

    return PostgresJobStore(location)


def run(db: Location, scenario: Callable[[Any], Awaitable[T]]) -> T:
    async def main() -> T:
        store = open_store(db)
        await store.open()
        try:
            return await scenario(store)
        finally:
            await store.close()

    return asyncio.run(main())


def job(job_id: str, key: str | None = None, **fields: Any) -> JobRecord:
    return JobRecord(job_id, "astar", {"algorithm": "astar"}, "digest", key, **fields)


def test_jobs_are_durable_in_a_wal_file(tmp_path: Path) -> None:
    db = tmp_path / "sub" / "jobs.sqlite3"  # the folder is created
    run(db, lambda s: s.create(job("a", progress={"iteration": 3})))
    got = run(db, lambda s: s.get("a"))
    assert got is not None and got.id == "a" and got.state is JobState.QUEUED
    assert got.request == {"algorithm": "astar"} and got.progress == {"iteration": 3}
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)


def test_idempotency_key_is_claimed_once_even_concurrently(where: Location) -> None:
    async def scenario(store: JobStore) -> list[tuple[str, bool]]:
        made = await asyncio.gather(*(store.create(job(f"j{i}", "k")) for i in range(10)))
        return [(record.id, created) for record, created in made]

    made = run(where, scenario)
    assert sum(created for _, created in made) == 1
    assert len({job_id for job_id, _ in made}) == 1


def test_expired_jobs_are_gone_and_give_their_key_up(where: Location) -> None:
    db = where
    past = time.time() - 1

    async def scenario(store: JobStore) -> None:
        old = job("old", "k", state=JobState.SUCCEEDED, finished_at=past - 1, expires_at=past)
        await store.create(old)
        await store.create(job("live", state=JobState.SUCCEEDED, expires_at=time.time() + 60))
        assert await store.get("old") is None
        assert await store.by_idempotency_key("k") is None
        assert [r.id for r in (await store.page(limit=10)).items] == ["live"]
        fresh, created = await store.create(job("new", "k"))
        assert created and fresh.id == "new"
        assert await store.purge_expired(time.time()) == 0  # "old" went with its key
        await store.update(job("live", state=JobState.SUCCEEDED, expires_at=past))
        assert await store.purge_expired(time.time()) == 1

    run(db, scenario)


def test_pages_are_newest_first_with_a_cursor_and_a_state_filter(where: Location) -> None:
    async def scenario(store: JobStore) -> None:
        for i in range(7):
            await store.create(job(f"j{i}", state=JobState.FAILED if i % 2 else JobState.QUEUED))
        first = await store.page(limit=3)
        second = await store.page(limit=3, cursor=first.next_cursor)
        last = await store.page(limit=3, cursor=second.next_cursor)
        assert [r.id for r in first.items + second.items + last.items] == [
            f"j{i}" for i in range(6, -1, -1)
        ]
        assert last.next_cursor is None
        failed = await store.page(limit=10, state=JobState.FAILED)
        assert [r.id for r in failed.items] == ["j5", "j3", "j1"]

    run(where, scenario)


def test_recover_requeues_running_jobs_counting_the_lost_run(where: Location) -> None:
    db = where

    async def setup(store: JobStore) -> None:
        await store.create(job("queued"))
        await store.create(job("running", state=JobState.RUNNING, attempts=1))
        await store.create(job("done", state=JobState.SUCCEEDED))

    run(db, setup)
    recovered = run(db, lambda s: s.recover())
    # a service restart is counted as such, not as a worker death (issue 12)
    assert [(r.id, r.state, r.restarts, r.worker_deaths) for r in recovered] == [
        ("queued", JobState.QUEUED, 0, 0),
        ("running", JobState.QUEUED, 1, 0),
    ]
    done = run(db, lambda s: s.get("done"))
    assert done is not None and done.state is JobState.SUCCEEDED


def test_update_and_delete_report_missing_jobs(where: Location) -> None:
    async def scenario(store: JobStore) -> None:
        assert not await store.update(job("ghost"))
        await store.create(job("a"))
        assert await store.delete("a") and not await store.delete("a")
        assert await store.ping()

    run(where, scenario)


def test_sqlite_group_commit_isolates_a_failing_call_and_commits_the_rest(
    tmp_path: Path,
) -> None:
    """Concurrent calls share one transaction; a call that raises is undone alone, and every
    answer arrives only after the commit (a fresh connection sees the writes)."""
    db = tmp_path / "jobs.sqlite3"

    batches: list[int] = []

    async def scenario(store: SqliteJobStore) -> list[Any]:
        group_commit = store._group_commit

        def counting(conn: sqlite3.Connection, group: list[Any]) -> Any:
            batches.append(len(group))
            return group_commit(conn, group)

        store._group_commit = counting  # type: ignore[method-assign]
        await store.create(job("dup"))
        calls: list[Awaitable[Any]] = [store.create(job(f"j{i}")) for i in range(20)]
        calls.insert(7, store.create(job("dup")))  # the id collides: IntegrityError
        answers = await asyncio.gather(*calls, return_exceptions=True)
        with sqlite3.connect(db) as conn:  # committed before any answer was delivered
            assert conn.execute("SELECT count(*) FROM jobs").fetchone() == (21,)
        return answers

    answers = run(db, scenario)
    assert isinstance(answers[7], sqlite3.IntegrityError)
    created = [a for i, a in enumerate(answers) if i != 7]
    assert all(fresh for _, fresh in created) and len(created) == 20
    assert run(db, lambda s: s.get("j19")) is not None
    assert sum(batches) == 22 and len(batches) < 22  # grouped: fewer commits than calls


def test_postgres_group_commit_isolates_a_failing_write_and_commits_the_rest(
    postgres_url: str,
) -> None:
    """Concurrent writes go out as batches (one pipelined transaction each); a batch holding a
    write that raises is retried write by write, so only that caller fails, and every answer
    arrives after its commit (another connection sees the rows)."""
    import psycopg

    from service.store.postgres import PostgresJobStore

    batches: list[int] = []

    async def scenario(store: PostgresJobStore) -> list[Any]:
        together = store._together

        async def counting(conn: Any, batch: list[Any]) -> None:
            batches.append(len(batch))
            await together(conn, batch)

        store._together = counting  # type: ignore[method-assign]
        await store.create(job("dup"))
        seen = psycopg.connect(postgres_url, autocommit=True)

        async def create(record: JobRecord) -> Any:
            answer = await store.create(record)
            # committed before its answer arrived: another connection sees the row at once
            assert seen.execute("SELECT 1 FROM jobs WHERE id = %s", (record.id,)).fetchone()
            return answer

        calls: list[Awaitable[Any]] = [create(job(f"j{i}")) for i in range(20)]
        calls.insert(7, store.create(job("dup")))  # the id collides: UniqueViolation
        try:
            answers = await asyncio.gather(*calls, return_exceptions=True)
            assert seen.execute("SELECT count(*) FROM jobs").fetchone() == (21,)
        finally:
            seen.close()
        updated = [job(f"j{i}", state=JobState.RUNNING, attempts=1) for i in range(20)]
        assert all(await asyncio.gather(*(store.update(r) for r in updated)))
        assert not await store.update(job("ghost"))  # a fenced-off or missing write: False
        return answers

    answers = run(postgres_url, scenario)
    assert isinstance(answers[7], psycopg.errors.UniqueViolation)
    created = [a for i, a in enumerate(answers) if i != 7]
    assert all(fresh for _, fresh in created) and len(created) == 20
    got = run(postgres_url, lambda s: s.get("j19"))
    assert got is not None and got.state is JobState.RUNNING and got.attempts == 1
    assert batches and max(batches) > 1  # grouped: some batches held several writes


def test_postgres_write_of_a_caller_that_gave_up_is_still_committed(postgres_url: str) -> None:
    """A cancelled caller (a client that hung up, a job task cancelled at shutdown while its
    result is written) does not cut its write off midway: the batches are sent by the store's
    writer task, so the write commits as it would in the SQLite store's thread, and the
    writes queued beside it are unaffected."""
    import psycopg

    from service.store.postgres import PostgresJobStore

    async def scenario(store: PostgresJobStore) -> list[Any]:
        gate = asyncio.Event()
        alone, together = store._alone, store._together

        async def gated_alone(conn: Any, write: Any) -> None:
            await gate.wait()
            await alone(conn, write)

        async def gated_together(conn: Any, batch: list[Any]) -> None:
            await gate.wait()
            await together(conn, batch)

        store._alone = gated_alone  # type: ignore[method-assign]
        store._together = gated_together  # type: ignore[method-assign]
        first = asyncio.create_task(store.create(job("gave-up")))
        await asyncio.sleep(0.05)  # its write is at the gate
        others = [asyncio.create_task(store.create(job(f"o{i}"))) for i in range(5)]
        await asyncio.sleep(0.05)
        first.cancel()
        gate.set()
        answers = await asyncio.gather(first, *others, return_exceptions=True)
        await asyncio.sleep(0)
        while store._writer is not None:
            await asyncio.sleep(0.01)
        return answers

    answers = run(postgres_url, scenario)
    assert isinstance(answers[0], asyncio.CancelledError)
    assert all(isinstance(a, tuple) and a[1] for a in answers[1:]), answers
    with psycopg.connect(postgres_url) as conn:
        ids = {r[0] for r in conn.execute("SELECT id FROM jobs").fetchall()}
    assert ids == {"gave-up", *(f"o{i}" for i in range(5))}


def test_postgres_batch_writes_a_job_twice_in_order_and_announces_every_write(
    postgres_url: str,
) -> None:
    """A batch is one statement, which writes a row at most once: a job written again while
    its first write is queued goes out in the next round, after it (progress of a job only
    once it is running, its final state last). Every state and progress written is
    announced to the listeners in the statement's transaction."""
    from service.store.postgres import PostgresJobStore

    notes: list[dict[str, Any]] = []
    batches: list[list[str]] = []

    async def scenario(store: PostgresJobStore) -> list[Any]:
        together = store._together

        async def recording(conn: Any, batch: list[Any]) -> None:
            batches.append([values["k"] + values["id"] for values, _ in batch])
            await together(conn, batch)

        store._together = recording  # type: ignore[method-assign]
        listener = asyncio.create_task(store.listen(notes.append))
        await asyncio.sleep(0.5)  # LISTEN is in place
        await asyncio.gather(*(store.create(job(f"b{i}")) for i in range(3)))
        running = [job(f"b{i}", state=JobState.RUNNING, attempts=1) for i in range(3)]
        done = job("b0", state=JobState.SUCCEEDED, attempts=1, result={"length": 1.5})
        answers = await asyncio.gather(
            *(store.update(r) for r in running),
            store.publish_progress("b1", {"iteration": 2}),
            store.update(done),
        )
        deadline = time.monotonic() + 10
        while len(notes) < 5 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        listener.cancel()
        return [answers, await store.get("b0"), await store.get("b1")]

    answers, b0, b1 = run(postgres_url, scenario)
    assert answers == [True, True, True, None, True]
    assert batches[-2:] == [["ub0", "ub1", "ub2"], ["pb1", "ub0"]]
    assert b0 is not None and b0.state is JobState.SUCCEEDED and b0.result == {"length": 1.5}
    assert b1 is not None and b1.state is JobState.RUNNING and b1.progress == {"iteration": 2}
    assert sorted(notes, key=str) == sorted(
        [
            *({"id": f"b{i}", "kind": "state", "state": "running"} for i in range(3)),
            {"id": "b1", "kind": "progress", "progress": {"iteration": 2}},
            {"id": "b0", "kind": "state", "state": "succeeded"},
        ],
        key=str,
    )


def test_postgres_jobs_stored_as_jsonb_are_migrated_to_json_text(
    postgres_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The migration that stores result, progress and error as JSON text keeps the jobs a
    database already holds (written as JSONB), and the store writes and reads them after."""
    import psycopg

    from service.store import postgres

    every = postgres.MIGRATIONS
    before = next(i for i, sql in enumerate(every) if "result TYPE json" in sql)
    monkeypatch.setattr(postgres, "MIGRATIONS", every[:before])
    run(postgres_url, lambda s: s.create(job("old", progress={"iteration": 3})))
    with psycopg.connect(postgres_url, autocommit=True) as conn:
        conn.execute(
            "UPDATE jobs SET state = 'succeeded', result = %s::jsonb WHERE id = 'old'",
            ('{"path": [[0.5, 1.25], [2, 3]], "length": 2.5}',),
        )
        assert conn.execute(
            "SELECT pg_typeof(result)::text FROM jobs WHERE id = 'old'"
        ).fetchone() == ("jsonb",)
    monkeypatch.setattr(postgres, "MIGRATIONS", every)
    got = run(postgres_url, lambda s: s.get("old"))
    assert got is not None and got.state is JobState.SUCCEEDED
    assert got.result == {"path": [[0.5, 1.25], [2, 3]], "length": 2.5}
    assert got.progress == {"iteration": 3} and got.error is None
    got.result = {"length": 0.1 + 0.2, "nan": float("nan")}  # written again, as JSON text
    assert run(postgres_url, lambda s: s.update(got))
    again = run(postgres_url, lambda s: s.get("old"))
    assert again is not None and again.result == {"length": 0.1 + 0.2, "nan": None}
    with psycopg.connect(postgres_url) as conn:
        assert conn.execute(
            "SELECT pg_typeof(result)::text, pg_typeof(request)::text FROM jobs WHERE id = 'old'"
        ).fetchone() == ("json", "jsonb")
