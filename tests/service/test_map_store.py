"""The MapStore contract, run against every store (SQLite file, throwaway PostgreSQL)."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import pytest

from service.store import JobRecord, JobState, MapLimitReached, MapRecord
from tests.service.test_jobs_store import Location, run, where

__all__ = ["where"]  # the store fixture


def record(map_id: str, text: str = '{"kind":"grid"}') -> MapRecord:
    return MapRecord(map_id, "grid", {"width": 1, "height": 1}, text, len(text))


def test_put_get_is_idempotent_and_survives_reopening(where: Location) -> None:
    stored, created = run(where, lambda s: s.put_map(record("a")))
    assert created and stored.seq > 0
    again, created = run(where, lambda s: s.put_map(record("a", '{"other":1}')))
    assert not created and again.text == '{"kind":"grid"}'  # the first content stays
    got = run(where, lambda s: s.get_map("a"))
    assert got is not None and got.summary == {"width": 1, "height": 1} and got.bytes == 15
    assert run(where, lambda s: s.get_map("b")) is None


def test_pages_are_newest_first_without_the_body(where: Location) -> None:
    for name in "abc":
        run(where, lambda s, n=name: s.put_map(record(n)))
    page = run(where, lambda s: s.map_page(limit=2))
    assert [m.id for m in page.items] == ["c", "b"] and page.items[0].text == ""
    assert page.items[0].bytes == 15
    rest = run(where, lambda s: s.map_page(limit=2, cursor=page.next_cursor))
    assert [m.id for m in rest.items] == ["a"] and rest.next_cursor is None


def test_the_limit_counts_stored_maps(where: Location) -> None:
    run(where, lambda s: s.put_map(record("a"), max_maps=1))
    with pytest.raises(MapLimitReached):
        run(where, lambda s: s.put_map(record("b"), max_maps=1))
    _, created = run(where, lambda s: s.put_map(record("a"), max_maps=1))  # known: no new row
    assert not created


def test_delete_refuses_a_map_a_live_job_uses(where: Location) -> None:
    run(where, lambda s: s.put_map(record("m")))
    live = JobRecord("j", "astar", {"map": {"id": "m"}}, "digest")
    run(where, lambda s: s.create(live))
    assert run(where, lambda s: s.delete_map("m")) == "in_use"
    live.state = JobState.SUCCEEDED
    run(where, lambda s: s.update(live))
    assert run(where, lambda s: s.delete_map("m")) == "deleted"
    assert run(where, lambda s: s.delete_map("m")) == "missing"
    assert run(where, lambda s: s.get_map("m")) is None


def owned(map_id: str, owner: str | None, text: str = '{"kind":"grid"}') -> MapRecord:
    mine = record(map_id, text)
    mine.owner = owner
    return mine


def test_maps_belong_to_their_owner(where: Location) -> None:
    """One id (a content digest) per owner: each key sees, lists, counts and deletes only its
    own entry; None is the open service's namespace."""
    for owner in ("alpha", "beta", None):
        stored, created = run(where, lambda s, o=owner: s.put_map(owned("m", o, f'"{o}"')))
        assert created and stored.owner == owner
    run(where, lambda s: s.put_map(owned("only-alpha", "alpha")))
    got = run(where, lambda s: s.get_map("m", "beta"))
    assert got is not None and got.text == '"beta"' and got.owner == "beta"
    assert run(where, lambda s: s.get_map("only-alpha", "beta")) is None
    assert run(where, lambda s: s.get_map("only-alpha")) is None  # the open namespace too
    listed = {
        owner: [m.id for m in run(where, lambda s, o=owner: s.map_page(limit=10, owner=o)).items]
        for owner in ("alpha", "beta", None, "gamma")
    }
    assert listed == {"alpha": ["only-alpha", "m"], "beta": ["m"], None: ["m"], "gamma": []}
    # the limit counts the owner's maps: alpha holds 2, beta 1
    with pytest.raises(MapLimitReached):
        run(where, lambda s: s.put_map(owned("x", "alpha"), max_maps=2))
    assert run(where, lambda s: s.put_map(owned("x", "beta"), max_maps=2))[1]
    # a live job of beta on "m" blocks beta's delete only
    live = JobRecord("j", "astar", {"map": {"id": "m"}}, "digest", owner="beta")
    run(where, lambda s: s.create(live))
    assert run(where, lambda s: s.delete_map("m", "beta")) == "in_use"
    assert run(where, lambda s: s.delete_map("m", "alpha")) == "deleted"
    assert run(where, lambda s: s.delete_map("only-alpha", "beta")) == "missing"
    assert run(where, lambda s: s.get_map("m", "beta")) is not None
    assert run(where, lambda s: s.get_map("m")) is not None  # the open service's stays
    assert run(where, lambda s: s.delete_map("m")) == "deleted"  # no job of its own uses it


def test_a_sqlite_store_of_shared_maps_is_migrated(tmp_path: Path) -> None:
    """A file written before maps belonged to keys (``id`` unique on its own): its maps become
    the open service's, and a key may register the same content beside them."""
    db = tmp_path / "old.sqlite3"
    with sqlite3.connect(db) as conn:
        conn.execute(
            "CREATE TABLE maps (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, "
            "kind TEXT NOT NULL, summary TEXT NOT NULL, body TEXT NOT NULL, "
            "bytes INTEGER NOT NULL, created_at REAL NOT NULL)"
        )
        conn.execute(
            "INSERT INTO maps (id, kind, summary, body, bytes, created_at) "
            "VALUES ('old', 'grid', '{\"width\": 1}', '{\"kind\":\"grid\"}', 15, 1.0)"
        )
    got = run(db, lambda s: s.get_map("old"))
    assert got is not None and got.owner is None and got.summary == {"width": 1}
    assert run(db, lambda s: s.get_map("old", "alpha")) is None
    stored, created = run(db, lambda s: s.put_map(owned("old", "alpha")))
    assert created and stored.seq > got.seq  # the sequence continues after the old rows
    with sqlite3.connect(db) as conn:
        tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master")}
    assert "maps_keyed" not in tables


def test_a_postgres_store_of_shared_maps_is_migrated(
    postgres_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The numbered migration moves a database's shared maps into the open namespace."""
    from service.store import postgres

    keyed = postgres.MIGRATIONS
    before = next(i for i, sql in enumerate(keyed) if "maps_api_key_id_key" in sql)
    monkeypatch.setattr(postgres, "MIGRATIONS", keyed[:before])  # before maps had keys

    async def old_map(store: Any) -> None:
        async with store.pool.connection() as conn:
            await conn.execute(
                "INSERT INTO maps (id, kind, summary, body, bytes, created_at) "
                "VALUES ('old', 'grid', '{\"width\": 1}', '{\"kind\":\"grid\"}', 15, 1.0)"
            )

    run(postgres_url, old_map)
    monkeypatch.setattr(postgres, "MIGRATIONS", keyed)
    got = run(postgres_url, lambda s: s.get_map("old"))
    assert got is not None and got.owner is None and got.summary == {"width": 1}
    assert run(postgres_url, lambda s: s.get_map("old", "alpha")) is None
    assert run(postgres_url, lambda s: s.put_map(owned("old", "alpha")))[1]
    assert run(postgres_url, lambda s: s.put_map(owned("old", None)))[1] is False
