"""Issue 12, items 3 and 5 through the real app and pool: overload is 503 (not the client's
TIMEOUT), a /v1/plan whose client hangs up is cancelled and frees its slot at once, and the
valid requests that used to 500 answer."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator

import pytest

from service.jobs import JobManager
from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import grid_request
from tests.service.test_jobs import long_request

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    db = tmp_path_factory.mktemp("overload") / "jobs.sqlite3"
    settings = make_settings(
        db=str(db), max_ants_x_iterations=1_000_000, hard_cap_grace_s=0.5, access_log=False
    )
    server = LiveServer(settings)
    with server:
        yield server


def jobs_of(live: LiveServer) -> JobManager:
    manager: JobManager = live.app.state.jobs
    return manager


def raw_post(port: int, path: str, body: dict[str, object]) -> socket.socket:
    """Send a POST on a raw socket and leave it open (the caller hangs up by closing it)."""
    data = json.dumps(body).encode()
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    head = (
        f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(data)}\r\n\r\n"
    ).encode()
    sock.sendall(head + data)
    return sock


def wait_until(predicate: object, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.02)
    return False


def test_the_issue_requests_that_used_to_500_answer(live: LiveServer) -> None:
    body = {
        "map": {
            "kind": "grid",
            "rows": ["......", "...T..", "..#...", "......", "......"],
            "resolution": 0.001,
        },
        "start": [0.00315, 0.0029],
        "goal": [0.0003, 0.0027],
        "algorithm": "visibility_graph",
    }
    r = live.client.post("/v1/plan", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["path"][0] == body["start"] and r.json()["path"][-1] == body["goal"]
    theta = {**body, "algorithm": "theta_star", "compare_optimal": True}
    r = live.client.post("/v1/plan", json=theta)
    assert r.status_code == 200, r.text
    assert r.json()["optimal"] is not None


def test_a_plan_that_never_got_a_worker_is_503_overloaded(live: LiveServer) -> None:
    api = live.client
    running = [api.post("/v1/jobs", json=long_request(20.0)).json() for _ in range(2)]
    try:
        backend = live.app.state.backend
        # both workers busy (a synchronous plan may take a spare slot and wait in the backend)
        assert wait_until(lambda: all(backend.dispatched(j["id"]) for j in running), 10)
        started = time.monotonic()
        r = api.post("/v1/plan", json=grid_request("astar", time_limit_s=0.5))
        elapsed = time.monotonic() - started
        assert r.status_code == 503, r.text
        assert r.headers["content-type"] == PROBLEM and r.json()["code"] == "OVERLOADED"
        assert 1 <= int(r.headers["retry-after"]) <= 60
        assert elapsed < 3.0  # the hard cap (0.5 s + 0.5 s grace), not the jobs' 20 s
    finally:
        for job in running:
            api.post(f"/v1/jobs/{job['id']}/cancel")


def test_a_plan_whose_client_hangs_up_is_cancelled_and_frees_its_slot(live: LiveServer) -> None:
    api = live.client
    jobs = jobs_of(live)
    assert wait_until(lambda: jobs._free == 2 and jobs.waiting() == 0, 10)
    # two plans take both workers, two wait in the backend on spare slots, two more wait for
    # a slot; then every client hangs up
    socks = [raw_post(live.port, "/v1/plan", long_request(20.0)) for _ in range(6)]
    assert wait_until(lambda: jobs._free == jobs._spare == 0 and jobs.waiting() == 4, 10)
    hung_up = time.monotonic()
    for sock in socks:
        sock.close()
    assert wait_until(lambda: jobs._free == jobs._spare == 2 and jobs.waiting() == 0, 3.0)
    freed = time.monotonic() - hung_up
    r = api.post("/v1/plan", json=grid_request("astar"))
    assert r.status_code == 200, r.text
    assert freed < 3.0
    # and the planners stopped: the backend holds no task any more
    assert wait_until(lambda: not live.app.state.backend._slots, 3.0)
