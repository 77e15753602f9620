"""The MapStore contract, run against every store (SQLite file, throwaway PostgreSQL)."""

from __future__ import annotations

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
