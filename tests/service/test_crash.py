"""Issue 12, item 4: crashes leak nothing and charge nobody.

- SIGKILL of ``python -m service`` leaves no process behind (forkserver, workers and resource
  tracker end within seconds: workers watch the service's pid, the forkserver and tracker see
  their pipes close).
- A job running while the service is killed is re-run and counted as a restart, not a worker
  death: two kills during one job do not fail it with WORKER_LOST.
- Killing the forkserver alone fails no job.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sqlite3
import time
from pathlib import Path

import pytest

from service.store import JobRecord, SqliteJobStore
from tests.service.test_jobs import long_request
from tests.service.test_jobs_restart import Service, submit


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has ended (only its parent's wait is missing)


def ppid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def wait_running(service: Service, job_id: str, timeout_s: float = 60) -> dict[str, object]:
    deadline = time.monotonic() + timeout_s
    while True:
        job = service.client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] == "running" and job["progress"]:
            return dict(job)
        assert time.monotonic() < deadline, job
        time.sleep(0.05)


def kill_and_check_nothing_is_left(service: Service) -> None:
    below = service.descendants()
    assert len(below) >= 3  # forkserver and 2 workers (and the resource tracker)
    service.proc.kill()
    service.proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while any(alive(p) for p in below) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [p for p in below if alive(p)]
    service._reap(left)  # clean up before failing
    assert left == [], f"processes left behind after SIGKILL: {left}"


def test_sigkill_of_the_service_leaves_no_process(tmp_path: Path) -> None:
    db = tmp_path / "jobs.sqlite3"
    service = Service(db, tmp_path / "service.log")
    try:
        job_id = submit(service.client, long_request(4.0, seed=1))
        wait_running(service, job_id)
    except BaseException:
        service.stop()
        raise
    kill_and_check_nothing_is_left(service)

    async def recover() -> list[JobRecord]:
        store = SqliteJobStore(db)
        await store.open()
        try:
            return await store.recover()
        finally:
            await store.close()

    # what the next start does: the interrupted run is a restart, not a worker death
    [record] = asyncio.run(recover())
    assert (record.id, record.restarts, record.worker_deaths) == (job_id, 1, 0)


@pytest.mark.slow
def test_two_sigkills_during_one_job_do_not_fail_it(tmp_path: Path) -> None:
    db, log = tmp_path / "jobs.sqlite3", tmp_path / "service.log"
    job_id = ""
    for kill in range(2):
        service = Service(db, log)
        try:
            if kill == 0:
                job_id = submit(service.client, long_request(4.0, seed=1))
            wait_running(service, job_id)
        except BaseException:
            service.stop()
            raise
        kill_and_check_nothing_is_left(service)
    final = Service(db, log)
    try:
        deadline = time.monotonic() + 60
        while (job := final.client.get(f"/v1/jobs/{job_id}").json())["state"] != "succeeded":
            assert job["state"] in ("queued", "running"), job
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert job["attempts"] == 3
    finally:
        final.stop()
    with sqlite3.connect(db) as conn:
        row = conn.execute("SELECT worker_deaths, restarts FROM jobs WHERE id = ?", (job_id,))
        assert row.fetchone() == (0, 2)


@pytest.mark.slow
def test_killing_the_forkserver_fails_no_job(tmp_path: Path) -> None:
    db = tmp_path / "jobs.sqlite3"
    service = Service(db, tmp_path / "service.log")
    try:
        job_id = submit(service.client, long_request(2.0, seed=2))
        wait_running(service, job_id)
        forkservers = [  # the workers are forked from it: same command line, other parent
            p
            for p in service.descendants()
            if b"forkserver" in Path(f"/proc/{p}/cmdline").read_bytes()
            and ppid(p) == service.proc.pid
        ]
        assert len(forkservers) == 1
        os.kill(forkservers[0], signal.SIGKILL)
        deadline = time.monotonic() + 60
        while (job := service.client.get(f"/v1/jobs/{job_id}").json())["state"] != "succeeded":
            assert job["state"] in ("queued", "running"), job
            assert time.monotonic() < deadline
            time.sleep(0.1)
        # the pool broke (the workers' status pipes went with the forkserver), so it may have
        # run again; but no worker died, and none was charged
        assert job["attempts"] in (1, 2)
        with sqlite3.connect(db) as conn:
            deaths = conn.execute("SELECT worker_deaths FROM jobs WHERE id = ?", (job_id,))
            assert deaths.fetchone() == (0,)
        # the pool still plans, and a worker death after it still gets a fresh pool
        r = service.client.post("/v1/plan", json=long_request(0.2, seed=3))
        assert r.status_code in (200, 422), r.text
        assert service.client.get("/readyz").status_code == 200
    finally:
        service.stop()
