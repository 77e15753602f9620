"""Several API replicas on one PostgreSQL store and one Dask cluster behave as one service: a job
submitted to one is listed, read, streamed and cancelled through another; an Idempotency-Key
holds across them; a replica killed mid-job has its jobs finished by another once its lease runs
out. The cluster is the documented one: ``python -m service.dask_cluster scheduler`` and
``… worker`` as processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import new_database
from tests.service.conftest import LiveServer, free_port, make_settings
from tests.service.test_jobs import grid_request, long_request, submit, wait_for

REPO = Path(__file__).resolve().parents[2]
LEASE_S = 1.5


def replica_settings(url: str, name: str, scheduler: str, **extra: Any) -> Any:
    return make_settings(
        store="postgres",
        postgres_url=url,
        backend="dask",
        dask_scheduler=scheduler,
        replica_id=name,
        lease_s=LEASE_S,
        max_queue=256,
        max_job_time_s=60.0,
        max_ants_x_iterations=1_000_000,
        access_log=False,
        **extra,
    )


@pytest.fixture(scope="module")
def database(postgres_cluster: str) -> str:
    return new_database(postgres_cluster)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A scheduler and one worker process with two single-threaded workers (the README's
    commands); the scheduler's address."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = (tmp_path_factory.mktemp("dask") / "cluster.log").open("ab")
    base = [sys.executable, "-m", "service.dask_cluster"]
    parts = [
        subprocess.Popen([*base, "scheduler", "--port", str(port)], stdout=log,
                         stderr=subprocess.STDOUT, start_new_session=True),
        subprocess.Popen([*base, "worker", address, "--nworkers", "2"], stdout=log,
                         stderr=subprocess.STDOUT, start_new_session=True),
    ]  # fmt: skip
    try:
        yield address
    finally:
        for part in reversed(parts):
            os.killpg(part.pid, signal.SIGTERM)
        for part in reversed(parts):
            try:
                part.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(part.pid, signal.SIGKILL)
        log.close()


@pytest.fixture(scope="module")
def pair(database: str, dask_cluster: str) -> Iterator[tuple[httpx.Client, httpx.Client]]:
    with (
        LiveServer(replica_settings(database, "a", dask_cluster)) as a,
        LiveServer(replica_settings(database, "b", dask_cluster)) as b,
    ):
        yield a, b


def running(api: httpx.Client, job_id: str) -> dict[str, Any]:
    deadline = time.monotonic() + 60
    while True:
        job: dict[str, Any] = api.get(f"/v1/jobs/{job_id}").json()
        if job["state"] == "running" and job["progress"]:
            return job
        assert job["state"] in ("queued", "running") and time.monotonic() < deadline, job
        time.sleep(0.05)


def test_a_job_of_one_replica_is_listed_read_and_cancelled_through_another(
    pair: tuple[httpx.Client, httpx.Client],
) -> None:
    a, b = pair
    job = submit(a, long_request(30.0))
    assert job["id"] in {j["id"] for j in b.get("/v1/jobs", params={"limit": 50}).json()["items"]}
    seen = running(b, job["id"])  # B reads the progress A publishes
    later = running(b, job["id"])
    deadline = time.monotonic() + 10
    while later["progress"]["iteration"] <= seen["progress"]["iteration"]:
        assert time.monotonic() < deadline, later
        time.sleep(0.1)
        later = b.get(f"/v1/jobs/{job['id']}").json()
    t0 = time.monotonic()
    assert b.post(f"/v1/jobs/{job['id']}/cancel").status_code in (200, 202)
    done = wait_for(b, job["id"])
    assert done["state"] == "cancelled", done
    assert time.monotonic() - t0 < 5  # a NOTIFY, not the lease poll
    assert wait_for(a, job["id"])["state"] == "cancelled"


def test_sse_through_another_replica_streams_progress_then_the_result(
    pair: tuple[httpx.Client, httpx.Client],
) -> None:
    a, b = pair
    job = submit(a, long_request(2.0))
    running(a, job["id"])
    events: list[tuple[str, Any]] = []
    with b.stream("GET", f"/v1/jobs/{job['id']}/events", timeout=60) as stream:
        kind = ""
        for line in stream.iter_lines():
            if line.startswith("event:"):
                kind = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                events.append((kind, json.loads(line.split(":", 1)[1])))
    kinds = [k for k, _ in events]
    assert kinds[0] == "state" and "progress" in kinds and kinds[-1] == "result", kinds
    iterations = [d["iteration"] for k, d in events if k == "progress"]
    assert iterations == sorted(set(iterations))
    assert events[-1][1]["length"] == wait_for(a, job["id"])["result"]["length"]


def test_an_idempotency_key_holds_across_replicas(
    pair: tuple[httpx.Client, httpx.Client],
) -> None:
    a, b = pair
    body = grid_request("astar", seed=77)
    key = {"Idempotency-Key": f"k-{time.monotonic_ns()}"}
    answers: list[httpx.Response] = []

    def post(client: httpx.Client) -> None:
        answers.append(client.post("/v1/jobs", json=body, headers=key))

    threads = [threading.Thread(target=post, args=(c,)) for c in (a, b, a, b)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert {r.status_code for r in answers} <= {200, 202}
    assert len({r.json()["id"] for r in answers}) == 1
    assert sum("idempotent-replayed" not in r.headers for r in answers) == 1  # one created it


def test_a_job_deleted_through_another_replica_is_gone_everywhere(
    pair: tuple[httpx.Client, httpx.Client],
) -> None:
    a, b = pair
    job = submit(a, long_request(30.0))
    running(a, job["id"])
    assert b.delete(f"/v1/jobs/{job['id']}").status_code == 204
    deadline = time.monotonic() + 10
    while a.get(f"/v1/jobs/{job['id']}").status_code != 404:
        assert time.monotonic() < deadline
        time.sleep(0.05)


class Replica:
    """``python -m service`` as a replica on the shared store, in its own process group."""

    def __init__(self, url: str, name: str, scheduler: str, log: Path) -> None:
        self.port = free_port()
        env = {
            **os.environ,
            "PLANNER_STORE": "postgres",
            "PLANNER_POSTGRES_URL": url,
            "PLANNER_BACKEND": "dask",
            "PLANNER_DASK_SCHEDULER": scheduler,
            "PLANNER_REPLICA_ID": name,
            "PLANNER_LEASE_S": str(LEASE_S),
            "PLANNER_PORT": str(self.port),
            "PLANNER_WORKERS": "2",
            "PLANNER_MAX_QUEUE": "256",
            "PLANNER_ACCESS_LOG": "false",
            "PLANNER_LOG_LEVEL": "warning",
        }
        self.log = log.open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service"],
            cwd=REPO,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30)
        deadline = time.monotonic() + 120
        while True:
            assert self.proc.poll() is None, log.read_text()[-2000:]
            try:
                if self.client.get("/readyz").status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "replica did not become ready"
            time.sleep(0.1)

    def kill(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)
        self.client.close()
        self.log.close()


def test_sigkill_of_a_replica_mid_job_its_jobs_are_finished_by_another(
    postgres_cluster: str, dask_cluster: str, tmp_path: Path
) -> None:
    """20 jobs in flight on replica A (two plans at a time on the cluster, so most are queued),
    A SIGKILLed: replica B adopts them after A's lease runs out and runs each to completion on
    the same cluster; none is lost, none is completed twice (writes are fenced by ownership)."""
    url = new_database(postgres_cluster)
    a = Replica(url, "a", dask_cluster, tmp_path / "a.log")
    try:
        jobs = [submit(a.client, grid_request("astar", seed=i)) for i in range(18)]
        jobs += [submit(a.client, long_request(1.0)) for _ in range(2)]
        time.sleep(0.3)
    finally:
        a.kill()
    killed_at = time.monotonic()
    with LiveServer(replica_settings(url, "b", dask_cluster)) as b:
        done = [wait_for(b, job["id"]) for job in jobs]
        took = time.monotonic() - killed_at
    assert all(job["state"] == "succeeded" for job in done), [j["state"] for j in done]
    assert all(job["attempts"] <= 2 for job in done), done
    import psycopg

    with psycopg.connect(url) as conn:
        rows = conn.execute("SELECT owner, restarts, state FROM jobs").fetchall()
    assert len(rows) == 20 and {state for _, _, state in rows} == {"succeeded"}
    adopted = [restarts for owner, restarts, _ in rows if owner == "b"]
    assert adopted, rows  # B finished what A had left (A finished the rest before dying)
    assert all(restarts <= 1 for _, restarts, _ in rows), rows
    assert took >= LEASE_S * 0.5  # B waited for A's lease to run out
