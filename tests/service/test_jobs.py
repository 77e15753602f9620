"""Jobs through the real app, its real backend (2 workers) and a real store: every test runs on
the local pool with a SQLite file, on the local pool with a throwaway PostgreSQL database, and
on a Dask LocalCluster (2 worker processes) with a SQLite file.

One server for the module; tests that need another limit (queue length, TTL) change the live
manager's attribute for their duration and restore it.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from planners.registry import REGISTRY
from service.backends.local import LocalBackend
from service.jobs import JobManager
from tests.conftest import new_database
from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import GRID_GOAL, GRID_START, grid_request, polygon_request

PROBLEM = "application/problem+json"
TERMINAL = {"succeeded", "failed", "cancelled"}
# The SSE test wants aco_hybrid (issue 6); any iterative planner works until it is registered.
ITERATIVE = next(n for n in ("aco_hybrid", "aco", "aco_maklink") if n in REGISTRY)

# 30 x 30 grid with four staggered walls: big enough that one colony iteration takes ~1 ms.
LONG_ROWS = [("." * 2 + "#" * 26 + "." * 2) if r % 6 == 3 else "." * 30 for r in range(30)]


def long_request(time_limit_s: float, **fields: Any) -> dict[str, Any]:
    """An iterative job that runs until its time limit (or a cancel)."""
    body: dict[str, Any] = {
        "map": {"kind": "grid", "rows": LONG_ROWS},
        "start": [0.5, 29.5],
        "goal": [29.5, 0.5],
        "algorithm": ITERATIVE,
        # Pure random walks (no pheromone, no heuristic): the learning colony would finish its
        # 10000 iterations in ~2 s; these take ~20 s, so the job runs until its limit.
        "params": {"ants": 50, "iterations": 10000, "alpha": 0.0, "beta": 0.0},
        "seed": 3,
        "time_limit_s": time_limit_s,
    }
    body.update(fields)
    return body


@pytest.fixture(scope="module", params=["sqlite", "postgres", "dask"])
def server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[LiveServer]:
    db = tmp_path_factory.mktemp("jobs") / "jobs.sqlite3"
    store: dict[str, Any] = {"db": str(db)}
    if request.param == "postgres":
        cluster = request.getfixturevalue("postgres_cluster")
        store = {"store": "postgres", "postgres_url": new_database(cluster)}
    if request.param == "dask":
        store["backend"] = "dask"
    settings = make_settings(
        **store,
        max_queue=256,
        max_job_time_s=60.0,
        max_ants_x_iterations=1_000_000,
        access_log=False,
        # A retried job's run includes the rebuilt pool's warm-up: on a loaded machine that
        # alone took longer than the default 5 s grace (the retry failed with TIMEOUT).
        hard_cap_grace_s=30.0,
    )
    live = LiveServer(settings)
    with live:
        yield live


@pytest.fixture(scope="module")
def api(server: LiveServer) -> httpx.Client:
    return server.client


def manager(server: LiveServer) -> JobManager:
    jobs: JobManager = server.app.state.jobs
    return jobs


def submit(api: httpx.Client, body: dict[str, Any], **headers: str) -> dict[str, Any]:
    r = api.post("/v1/jobs", json=body, headers=headers)
    assert r.status_code == 202, r.text
    job: dict[str, Any] = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    return job


def wait_for(
    api: httpx.Client, job_id: str, states: set[str] = TERMINAL, timeout: float = 60.0
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        r = api.get(f"/v1/jobs/{job_id}")
        assert r.status_code == 200, r.text
        job: dict[str, Any] = r.json()
        if job["state"] in states:
            return job
        assert time.monotonic() < deadline, f"job stuck in {job['state']}"
        time.sleep(0.02)


def wait_running_with_progress(api: httpx.Client, job_id: str) -> dict[str, Any]:
    deadline = time.monotonic() + 60
    while True:
        job: dict[str, Any] = api.get(f"/v1/jobs/{job_id}").json()
        if job["state"] == "running" and job["progress"] is not None:
            return job
        assert job["state"] in ("queued", "running"), job
        assert time.monotonic() < deadline
        time.sleep(0.02)


def assert_problem(r: httpx.Response, status: int, code: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM
    doc: dict[str, Any] = r.json()
    assert doc["status"] == status and doc["code"] == code and doc["detail"]
    return doc


def sse_events(api: httpx.Client, job_id: str) -> list[tuple[str, Any]]:
    """Every event of the stream until the server closes it."""
    events: list[tuple[str, Any]] = []
    kind = ""
    with api.stream("GET", f"/v1/jobs/{job_id}/events", timeout=60) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                kind = line.removeprefix("event: ")
            elif line.startswith("data: "):
                events.append((kind, json.loads(line.removeprefix("data: "))))
    return events


# -- submit, poll, result ----------------------------------------------------------------------


def test_submit_then_poll_gives_the_full_result(api: httpx.Client) -> None:
    job = submit(api, grid_request("astar"))
    assert job["state"] in ("queued", "running", "succeeded")
    assert job["algorithm"] == "astar" and job["created_at"].endswith("+00:00")
    done = wait_for(api, job["id"])
    assert done["state"] == "succeeded" and done["error"] is None and done["attempts"] == 1
    result = done["result"]
    # The same exact result /v1/plan gives: one request, two ways of asking.
    direct = api.post("/v1/plan", json=grid_request("astar")).json()
    assert result["path"][0] == GRID_START and result["path"][-1] == GRID_GOAL
    for key in ("status", "path", "length", "turns", "cells", "params", "seed"):
        assert result[key] == direct[key]
    assert done["finished_at"] >= done["started_at"] >= done["created_at"]


def test_iterative_job_keeps_its_full_convergence_history(api: httpx.Client) -> None:
    body = grid_request(ITERATIVE, params={"ants": 10, "iterations": 40})
    done = wait_for(api, submit(api, body)["id"])
    assert done["state"] == "succeeded", done
    history = done["result"]["convergence"]
    assert history["iteration"] == list(range(1, 41))
    assert len(history["best_length"]) == 40 and done["result"]["iterations"] == 40
    assert done["progress"] is None or done["progress"]["iteration"] <= 40


def test_a_failed_plan_is_a_failed_job_with_its_problem(api: httpx.Client) -> None:
    walled = {"kind": "grid", "rows": ["..#..", "..#..", "..#.."]}
    body = {"map": walled, "start": [0.5, 0.5], "goal": [4.5, 0.5], "algorithm": "astar"}
    done = wait_for(api, submit(api, body)["id"])
    assert done["state"] == "failed" and done["result"] is None
    assert done["error"]["code"] == "NO_VALID_PATH"
    assert done["error"]["instance"] == f"/v1/jobs/{done['id']}"


def test_invalid_requests_are_rejected_before_a_job_exists(api: httpx.Client) -> None:
    before = len(api.get("/v1/jobs", params={"limit": 500}).json()["items"])
    assert_problem(api.post("/v1/jobs", json={"algorithm": "astar"}), 422, "VALIDATION_ERROR")
    assert_problem(api.post("/v1/jobs", json=grid_request("nope")), 422, "INVALID_PLANNER")
    too_long = grid_request("astar", time_limit_s=61.0)  # over PLANNER_MAX_JOB_TIME_S
    assert_problem(api.post("/v1/jobs", json=too_long), 422, "LIMIT_EXCEEDED")
    after = len(api.get("/v1/jobs", params={"limit": 500}).json()["items"])
    assert after == before


# -- Server-Sent Events ------------------------------------------------------------------------


def test_sse_stream_has_one_progress_event_per_iteration_then_the_result(
    api: httpx.Client,
) -> None:
    iterations = 60
    body = grid_request(ITERATIVE, params={"ants": 20, "iterations": iterations})
    job = submit(api, body)
    events = sse_events(api, job["id"])
    kinds = [k for k, _ in events]
    assert kinds[0] == "state" and kinds[-1] == "result"
    # the last state before the result is terminal: right before it for a client that watched
    # the job run; first, before the stored history, for one that subscribed after it ended
    last_state = max(i for i, k in enumerate(kinds) if k == "state")
    assert events[last_state][1]["state"] == "succeeded"
    assert all(k == "progress" for k in kinds[last_state + 1 : -1])
    assert last_state == len(kinds) - 2 or last_state == 0
    progress = [data for k, data in events if k == "progress"]
    assert [p["iteration"] for p in progress] == list(range(1, iterations + 1))
    assert all(p["elapsed_ms"] >= 0 for p in progress)
    lengths = [p["best_length"] for p in progress if p["best_length"] is not None]
    assert lengths and all(a >= b - 1e-9 for a, b in zip(lengths, lengths[1:], strict=False))
    # best_length is the final stage (what `length` measures), best_walk_length the raw walk
    assert all(
        p["best_length"] <= p["best_walk_length"] + 1e-9
        for p in progress
        if p["best_length"] is not None
    )
    result = events[-1][1]
    assert result["status"] == "SOLVED"
    assert result["length"] == pytest.approx(lengths[-1], abs=1e-9)
    assert result["convergence"]["iteration"] == list(range(1, iterations + 1))


def test_sse_late_client_gets_the_current_state_then_the_result(api: httpx.Client) -> None:
    job = submit(api, grid_request("astar"))
    wait_for(api, job["id"])
    events = sse_events(api, job["id"])
    assert [k for k, _ in events] == ["state", "result"]
    assert events[0][1]["state"] == "succeeded" and events[0][1]["id"] == job["id"]
    assert events[1][1]["status"] == "SOLVED"


def test_sse_late_client_of_an_iterative_job_gets_every_progress_event(
    api: httpx.Client,
) -> None:
    body = grid_request(ITERATIVE, params={"ants": 5, "iterations": 12})
    job = submit(api, body)
    done = wait_for(api, job["id"])
    events = sse_events(api, job["id"])
    kinds = [k for k, _ in events]
    assert kinds == ["state"] + ["progress"] * 12 + ["result"]
    progress = [data for k, data in events if k == "progress"]
    assert [p["iteration"] for p in progress] == list(range(1, 13))
    history = done["result"]["convergence"]
    assert [p["best_length"] for p in progress] == history["best_length"]
    assert [p["best_walk_length"] for p in progress] == history["best_walk_length"]


def test_sse_of_a_running_job_starts_with_its_state_and_ends_with_cancel(
    api: httpx.Client,
) -> None:
    job = submit(api, long_request(30.0))
    wait_running_with_progress(api, job["id"])
    with api.stream("GET", f"/v1/jobs/{job['id']}/events", timeout=60) as r:
        lines = r.iter_lines()
        assert next(lines) == "event: state"
        first = json.loads(next(lines).removeprefix("data: "))
        assert first["state"] == "running"
        api.post(f"/v1/jobs/{job['id']}/cancel")
        rest = "\n".join(lines)
    assert '"state":"cancelled"' in rest
    assert rest.rstrip().split("\n")[-2:][0] == "event: error"
    assert '"code":"CANCELLED"' in rest


# -- cancel and delete -------------------------------------------------------------------------


def test_cancel_a_long_job_within_one_second_and_twice_is_harmless(api: httpx.Client) -> None:
    job = submit(api, long_request(30.0))
    wait_running_with_progress(api, job["id"])
    t0 = time.monotonic()
    first = api.post(f"/v1/jobs/{job['id']}/cancel")
    assert first.status_code == 200 and first.json()["cancel_requested"] is True
    done = wait_for(api, job["id"], timeout=5)
    elapsed = time.monotonic() - t0
    assert done["state"] == "cancelled" and elapsed < 1.0, elapsed
    assert done["error"]["code"] == "CANCELLED"
    history = done["result"]["convergence"]  # the history it had when it stopped
    assert history["iteration"] == list(range(1, len(history["iteration"]) + 1))
    assert len(history["iteration"]) >= done["progress"]["iteration"] >= 1
    again = api.post(f"/v1/jobs/{job['id']}/cancel")
    assert again.status_code == 200 and again.json()["state"] == "cancelled"
    assert again.json()["finished_at"] == done["finished_at"]


def test_cancel_a_queued_job_and_delete_a_running_one(api: httpx.Client) -> None:
    running = [submit(api, long_request(30.0)) for _ in range(2)]  # both workers busy
    queued = submit(api, grid_request("astar"))
    for job in running:
        wait_running_with_progress(api, job["id"])
    assert api.get(f"/v1/jobs/{queued['id']}").json()["state"] == "queued"
    r = api.post(f"/v1/jobs/{queued['id']}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    assert r.json()["result"] is None and r.json()["attempts"] == 0
    for job in running:
        assert api.delete(f"/v1/jobs/{job['id']}").status_code == 204
        assert_problem(api.get(f"/v1/jobs/{job['id']}"), 404, "NOT_FOUND")
        assert_problem(api.delete(f"/v1/jobs/{job['id']}"), 404, "NOT_FOUND")
    # The deleted jobs' workers stopped: a new job gets a slot and runs.
    assert wait_for(api, submit(api, grid_request("astar"))["id"], timeout=10)["state"] == (
        "succeeded"
    )


# -- limits ------------------------------------------------------------------------------------


def test_queue_full_answers_503_with_retry_after(server: LiveServer, api: httpx.Client) -> None:
    jobs = manager(server)
    saved = jobs.max_queue
    running = [submit(api, long_request(30.0)) for _ in range(2)]
    for job in running:
        wait_running_with_progress(api, job["id"])
    jobs.max_queue = 1
    try:
        waiting = submit(api, grid_request("astar"))
        r = api.post("/v1/jobs", json=grid_request("astar", seed=2))
        doc = assert_problem(r, 503, "QUEUE_FULL")
        assert 1 <= int(r.headers["retry-after"]) <= 60 and "limit 1" in doc["detail"]
        # /v1/plan shares the pool and its limits.
        assert_problem(api.post("/v1/plan", json=grid_request("astar")), 503, "QUEUE_FULL")
    finally:
        jobs.max_queue = saved
        for job in running:
            api.post(f"/v1/jobs/{job['id']}/cancel")
    assert wait_for(api, waiting["id"])["state"] == "succeeded"


def test_job_time_limit_is_enforced_through_the_budget(api: httpx.Client) -> None:
    t0 = time.monotonic()
    done = wait_for(api, submit(api, long_request(0.5))["id"])
    assert done["state"] == "succeeded"  # a path was found before the deadline: SOLVED + warning
    assert done["result"]["warnings"] and done["result"]["iterations"] < 10000
    assert time.monotonic() - t0 < 30


def test_200_concurrent_submissions_make_200_jobs_all_succeeded(api: httpx.Client) -> None:
    base = str(api.base_url)

    async def burst() -> list[httpx.Response]:
        limits = httpx.Limits(max_connections=200)
        async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as client:
            posts = [
                client.post("/v1/jobs", json=grid_request("astar", seed=i)) for i in range(200)
            ]
            return await asyncio.gather(*posts)

    responses = asyncio.run(burst())
    assert [r.status_code for r in responses] == [202] * 200
    ids = [r.json()["id"] for r in responses]
    assert len(set(ids)) == 200
    deadline = time.monotonic() + 120
    while True:
        listed = api.get("/v1/jobs", params={"limit": 500}).json()["items"]
        mine = [j for j in listed if j["id"] in set(ids)]
        if all(j["state"] in TERMINAL for j in mine) and len(mine) == 200:
            break
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert sorted(j["id"] for j in mine) == sorted(ids)  # none lost, none duplicated
    assert {j["state"] for j in mine} == {"succeeded"}
    seeds = {api.get(f"/v1/jobs/{i}").json()["result"]["seed"] for i in ids[:20]}
    assert seeds == set(range(20))


def test_list_is_newest_first_and_paged(api: httpx.Client) -> None:
    made = [submit(api, grid_request("astar", seed=1000 + i))["id"] for i in range(5)]
    page1 = api.get("/v1/jobs", params={"limit": 3}).json()
    page2 = api.get("/v1/jobs", params={"limit": 3, "cursor": page1["next_cursor"]}).json()
    assert [j["id"] for j in page1["items"]] == made[::-1][:3]
    assert [j["id"] for j in page2["items"]][:2] == made[::-1][3:]
    assert "result" not in page1["items"][0]
    assert_problem(api.get("/v1/jobs", params={"cursor": "x"}), 422, "VALIDATION_ERROR")
    over = api.get("/v1/jobs", params={"cursor": "9" * 19})  # over SQLite's int64 (was a 500)
    assert assert_problem(over, 422, "VALIDATION_ERROR")["errors"][0]["field"] == "query.cursor"
    succeeded = api.get("/v1/jobs", params={"state": "succeeded", "limit": 10}).json()["items"]
    assert succeeded and {j["state"] for j in succeeded} == {"succeeded"}


# -- idempotency, unknown and expired jobs -----------------------------------------------------


def test_idempotency_key_replays_return_the_same_job(api: httpx.Client) -> None:
    body = grid_request("astar", seed=77)
    first = submit(api, body, **{"Idempotency-Key": "order-77"})
    replay = api.post("/v1/jobs", json=body, headers={"Idempotency-Key": "order-77"})
    assert replay.status_code == 202 and replay.json()["id"] == first["id"]
    assert replay.headers["idempotent-replayed"] == "true"
    # The same body reformatted is the same request.
    text = json.dumps(body, indent=2)
    again = api.post(
        "/v1/jobs",
        content=text,
        headers={"Idempotency-Key": "order-77", "content-type": "application/json"},
    )
    assert again.json()["id"] == first["id"]
    other = api.post(
        "/v1/jobs", json=grid_request("astar", seed=78), headers={"Idempotency-Key": "order-77"}
    )
    doc = assert_problem(other, 422, "VALIDATION_ERROR")
    assert doc["errors"][0]["field"] == "Idempotency-Key"
    assert submit(api, body)["id"] != first["id"]  # without the key: a new job


def test_concurrent_replays_of_one_key_make_one_job(api: httpx.Client) -> None:
    base = str(api.base_url)
    body = grid_request("astar", seed=99)

    async def burst() -> list[httpx.Response]:
        async with httpx.AsyncClient(base_url=base, timeout=60) as client:
            headers = {"Idempotency-Key": "burst-99"}
            return await asyncio.gather(
                *[client.post("/v1/jobs", json=body, headers=headers) for _ in range(20)]
            )

    responses = asyncio.run(burst())
    assert {r.status_code for r in responses} == {202}
    assert len({r.json()["id"] for r in responses}) == 1


def test_unknown_job_is_404_problem_json(api: httpx.Client) -> None:
    for method, path in (
        ("GET", "/v1/jobs/no-such-job"),
        ("POST", "/v1/jobs/no-such-job/cancel"),
        ("DELETE", "/v1/jobs/no-such-job"),
        ("GET", "/v1/jobs/no-such-job/events"),
    ):
        doc = assert_problem(api.request(method, path), 404, "NOT_FOUND")
        assert "no-such-job" in doc["detail"]


@pytest.mark.parametrize("length", [65, 10_000])
def test_an_overlong_job_id_is_404_not_a_validation_error(api: httpx.Client, length: int) -> None:
    job_id = "x" * length
    for method, path in (
        ("GET", f"/v1/jobs/{job_id}"),
        ("POST", f"/v1/jobs/{job_id}/cancel"),
        ("DELETE", f"/v1/jobs/{job_id}"),
        ("GET", f"/v1/jobs/{job_id}/events"),
    ):
        doc = assert_problem(api.request(method, path), 404, "NOT_FOUND")
        assert len(doc["detail"]) < 200  # the id is not echoed whole


@pytest.mark.parametrize(
    ("fields", "code"),
    [
        ({"raster_resolution": 5e-324}, "LIMIT_EXCEEDED"),  # cells overflow to infinity: was a 500
        ({"raster_resolution": 1e-300}, "LIMIT_EXCEEDED"),
        ({"robot_radius": 1e6}, "VALIDATION_ERROR"),
    ],
)
def test_hostile_inputs_checked_in_the_worker_fail_the_job(
    api: httpx.Client, fields: dict[str, Any], code: str
) -> None:
    done = wait_for(api, submit(api, polygon_request("astar", **fields))["id"])
    assert done["state"] == "failed" and done["error"]["code"] == code, done


def test_a_job_past_its_hard_cap_fails_with_timeout_and_its_worker_is_reaped(
    server: LiveServer, api: httpx.Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A planner that never polls its budget (simulated: the stop flag is not delivered and the
    cap is shorter than the planner's own deadline) fails the job with TIMEOUT; its process is
    killed and the pool rebuilt, so the next job runs."""
    jobs = manager(server)
    backend = server.app.state.backend
    if not isinstance(backend, LocalBackend):
        pytest.skip("the local pool's worker replacement; Dask's reaping: test_backend_dask.py")
    monkeypatch.setattr(jobs, "hard_cap_grace_s", -1.5)  # cap = 2 s - 1.5 s
    monkeypatch.setattr(backend, "cancel", lambda task_id: None)
    replaced = backend.rebuilds
    job = wait_for(api, submit(api, long_request(2.0))["id"])
    assert job["state"] == "failed" and job["error"]["code"] == "TIMEOUT", job
    assert "hard cap" in job["error"]["detail"]
    deadline = time.monotonic() + 30
    while backend.rebuilds == replaced and time.monotonic() < deadline:
        time.sleep(0.05)
    assert backend.rebuilds == replaced + 1  # the stuck worker was killed and replaced
    monkeypatch.undo()
    after = wait_for(api, submit(api, grid_request("astar"))["id"])
    assert after["state"] == "succeeded"


def test_finished_jobs_expire_after_the_ttl(server: LiveServer, api: httpx.Client) -> None:
    jobs = manager(server)
    saved = jobs.job_ttl_s
    jobs.job_ttl_s = 0.3
    try:
        job = submit(api, grid_request("astar", seed=5))
        done = wait_for(api, job["id"])
    finally:
        jobs.job_ttl_s = saved
    assert done["state"] == "succeeded" and done["expires_at"] is not None
    time.sleep(0.5)
    assert_problem(api.get(f"/v1/jobs/{job['id']}"), 404, "NOT_FOUND")
    assert job["id"] not in {
        j["id"] for j in api.get("/v1/jobs", params={"limit": 500}).json()["items"]
    }


# -- worker crashes ------------------------------------------------------------------------------


def wait_attempt(api: httpx.Client, job_id: str, attempt: int) -> dict[str, Any]:
    """Wait until the job's ``attempt``-th run is under way (running, with progress)."""
    deadline = time.monotonic() + 60
    while True:
        job: dict[str, Any] = api.get(f"/v1/jobs/{job_id}").json()
        if job["state"] == "running" and job["progress"] and job["attempts"] == attempt:
            return job
        assert job["state"] in ("queued", "running"), job
        assert time.monotonic() < deadline, job
        time.sleep(0.02)


def kill_worker_of(server: LiveServer, job_id: str) -> int:
    """SIGKILL the pool process running ``job_id``."""
    backend = server.app.state.backend
    deadline = time.monotonic() + 30
    while (pid := backend.pid_of(job_id)) is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    # a pool process, never anything else; Dask learns a replacement worker's pid from the
    # scheduler a moment after that worker has already taken the task
    while pid not in backend.pids:
        assert time.monotonic() < deadline, (pid, backend.pids)
        time.sleep(0.02)
    os.kill(pid, signal.SIGKILL)
    return int(pid)


def test_killed_worker_job_is_retried_and_others_are_unaffected(
    server: LiveServer, api: httpx.Client
) -> None:
    victim = submit(api, long_request(1.5))
    wait_attempt(api, victim["id"], 1)
    bystanders = [submit(api, grid_request("astar", seed=200 + i)) for i in range(6)]
    killed = kill_worker_of(server, victim["id"])
    assert api.get("/livez").status_code == 200  # the service answers throughout
    assert api.get(f"/v1/jobs/{victim['id']}").status_code == 200
    done = wait_for(api, victim["id"])
    assert done["state"] == "succeeded" and done["attempts"] == 2, (done["error"], done)
    for job in bystanders:
        assert wait_for(api, job["id"])["state"] == "succeeded"
    assert api.get("/readyz").status_code == 200
    assert killed not in server.app.state.backend.pids


def test_a_job_whose_worker_dies_twice_fails_with_worker_lost(
    server: LiveServer, api: httpx.Client
) -> None:
    victim = submit(api, long_request(30.0))
    bystander = submit(api, long_request(30.0))  # on the other worker, both times
    for attempt in (1, 2):
        wait_attempt(api, victim["id"], attempt)
        wait_attempt(api, bystander["id"], 1)
        kill_worker_of(server, victim["id"])
        assert api.get("/livez").status_code == 200
    done = wait_for(api, victim["id"])
    assert done["state"] == "failed" and done["error"]["code"] == "WORKER_LOST"
    assert done["attempts"] == 2 and done["result"] is None
    # A worker dies alone (the local pool's and Dask's): the bystander never noticed.
    assert api.get(f"/v1/jobs/{bystander['id']}").json()["attempts"] == 1
    api.post(f"/v1/jobs/{bystander['id']}/cancel")
    assert wait_for(api, bystander["id"])["state"] == "cancelled"
    # The pool works again afterwards.
    assert wait_for(api, submit(api, grid_request("astar"))["id"])["state"] == "succeeded"
    assert api.post("/v1/plan", json=grid_request("astar")).status_code == 200
