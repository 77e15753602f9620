"""The body budget (issue 12, item 2): large request bodies share a byte budget; over it they
wait in arrival order, then get 503 OVERLOADED + Retry-After, while small requests never wait.
``BodyBudget`` on its own (asyncio, exact), then through the real app and pool (raw sockets
hold the budget with a stalled body). The RSS bound is in ``test_connections.py`` (against
``python -m service``)."""

from __future__ import annotations

import asyncio
import gzip
import json
import socket
import time
from collections.abc import Iterator

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from service.middleware import BodyBudget, Reservation
from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import grid_request

MIB = 1024 * 1024


def test_the_budget_grants_in_arrival_order_and_refuses_after_its_wait() -> None:
    async def scenario() -> None:
        budget = BodyBudget(10, wait_s=0.2)
        assert await budget.reserve(6) == 6
        order: list[str] = []

        async def take(name: str, n: int) -> int | None:
            got = await budget.reserve(n)
            order.append(name)
            return got

        big = asyncio.create_task(take("big", 8))  # waits: 4 free
        await asyncio.sleep(0.01)
        small = asyncio.create_task(take("small", 2))  # fits, but waits behind "big" (FIFO)
        await asyncio.sleep(0.01)
        assert budget.waiting == 2 and order == []
        budget.release(6)
        assert await big == 8 and await small == 2 and order == ["big", "small"]
        assert budget.free == 0
        assert await budget.reserve(1) is None  # nothing frees within 0.2 s
        assert budget.refused == 1 and budget.waiting == 0
        budget.release(10)
        assert await budget.reserve(50) == 10  # one body larger than the budget runs alone
        budget.release(10)
        # a cancelled waiter leaves no trace and holds nothing
        assert await budget.reserve(10) == 10
        waiter = asyncio.create_task(budget.reserve(3))
        await asyncio.sleep(0.01)
        waiter.cancel()
        with pytest.raises(asyncio.CancelledError):
            await waiter
        budget.release(10)
        assert budget.free == 10 and budget.waiting == 0

    asyncio.run(scenario())


def test_a_reservation_grows_by_steps_and_is_released_once() -> None:
    async def scenario() -> None:
        budget = BodyBudget(8 * MIB, wait_s=0.1)
        mine = Reservation(budget)
        assert await mine.grow_to(1000) and mine.held == 0  # small bodies take nothing
        assert await mine.grow_to(MIB + 1) and mine.held == 2 * MIB  # whole steps
        assert await mine.grow_to(3 * MIB, exact=True) and mine.held == 3 * MIB
        assert await mine.grow_to(100 * MIB) and mine.held == 8 * MIB  # capped at the budget
        other = Reservation(budget)
        assert not await other.grow_to(MIB)  # the budget is full: refused after 0.1 s
        mine.release()
        mine.release()
        assert budget.free == 8 * MIB and await other.grow_to(MIB)

    asyncio.run(scenario())


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    settings = make_settings(
        db=str(tmp_path_factory.mktemp("budget") / "jobs.sqlite3"),
        workers=1,
        max_body_bytes=4 * MIB,
        body_budget_bytes=2 * MIB,
        body_wait_s=0.5,
        body_timeout_s=10.0,
        access_log=False,
    )
    server = LiveServer(settings)
    with server:
        yield server


def stalled_body(port: int, declared: int) -> socket.socket:
    """A connection that sent its headers and 100 KiB of a ``declared``-byte body, then
    stalls (it holds its share of the budget until it is closed)."""
    sock = socket.create_connection(("127.0.0.1", port))
    head = (
        f"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        f"Content-Length: {declared}\r\n\r\n"
    )
    sock.sendall(head.encode() + b"[" * 100_000)
    return sock


def metric(client: httpx.Client, name: str) -> float:
    for family in text_string_to_metric_families(client.get("/metrics").text):
        for sample in family.samples:
            if sample.name == name:
                return float(sample.value)
    raise AssertionError(f"no {name}")


def big_body() -> bytes:
    """A 1 MiB plan request (its grid is over the test limits: 422 once it is read)."""
    rows = ["." * 1000] * 1000
    return json.dumps({**grid_request("astar"), "map": {"kind": "grid", "rows": rows}}).encode()


def test_large_bodies_wait_then_get_503_while_small_ones_pass(live: LiveServer) -> None:
    api = live.client
    headers = {"content-type": "application/json"}
    holder = stalled_body(live.port, 2 * MIB)  # the whole budget
    try:
        deadline = time.monotonic() + 10
        while metric(api, "planner_body_budget_held_bytes") < 2 * MIB:
            assert time.monotonic() < deadline, "the stalled body took no budget"
            time.sleep(0.05)
        started = time.monotonic()
        r = api.post("/v1/plan", content=big_body(), headers=headers)
        waited = time.monotonic() - started
        assert r.status_code == 503, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert r.json()["code"] == "OVERLOADED" and r.headers["retry-after"] == "1"
        assert 0.4 < waited < 5.0, waited
        # a small gzip body inflating past 64 KiB takes its share too: it waits and is refused
        inflating = gzip.compress(big_body())
        assert len(inflating) < 64 * 1024
        r = api.post("/v1/maps", content=inflating, headers={**headers, "content-encoding": "gzip"})
        assert r.status_code == 503 and r.json()["code"] == "OVERLOADED", r.text
        assert metric(api, "planner_body_budget_refused_total") >= 2
        # small bodies never wait, gzip ones included (one that waited would get the 503:
        # the budget stays held all along)
        assert api.post("/v1/plan", json=grid_request("astar")).status_code == 200
        small = gzip.compress(json.dumps(grid_request("astar")).encode())
        r = api.post("/v1/plan", content=small, headers={**headers, "content-encoding": "gzip"})
        assert r.status_code == 200, r.text
        assert metric(api, "planner_body_budget_held_bytes") == 2 * MIB  # still held
    finally:
        holder.close()
    # the stalled client went away: its share is free again, large bodies are read
    deadline = time.monotonic() + 10
    while metric(api, "planner_body_budget_held_bytes") > 0:
        assert time.monotonic() < deadline, "the closed connection kept its budget"
        time.sleep(0.05)
    r = api.post("/v1/plan", content=big_body(), headers=headers)
    assert r.status_code == 422 and r.json()["code"] == "LIMIT_EXCEEDED", r.text
    assert metric(api, "planner_body_budget_held_bytes") == 0
