"""Durability: SIGKILL ``python -m service`` with jobs queued and running, start it again on the
same ``PLANNER_DB``: every job reaches a terminal state and none is lost."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from tests.service.conftest import free_port
from tests.service.test_jobs import TERMINAL, grid_request, long_request

REPO = Path(__file__).resolve().parents[2]


class Service:
    """``python -m service`` in a subprocess, on its own port and the given job store."""

    def __init__(self, db: Path, log: Path) -> None:
        self.port = free_port()
        env = {
            **os.environ,
            "PLANNER_DB": str(db),
            "PLANNER_PORT": str(self.port),
            "PLANNER_WORKERS": "2",
            "PLANNER_MAX_JOB_TIME_S": "60",
            "PLANNER_MAX_ANTS_X_ITERATIONS": "1000000",
            "PLANNER_ACCESS_LOG": "false",
            "PLANNER_LOG_LEVEL": "warning",
        }
        self.log = log.open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service"], cwd=REPO, env=env, stdout=self.log, stderr=self.log
        )
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30)
        deadline = time.monotonic() + 120
        while True:
            assert self.proc.poll() is None, log.read_text()[-2000:]
            try:
                if self.client.get("/readyz").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "service did not become ready"
            time.sleep(0.1)

    def descendants(self) -> list[int]:
        """Every process below the service (forkserver, pool workers, resource tracker)."""
        children: dict[int, list[int]] = {}
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    stat = (entry / "stat").read_text()
                except OSError:
                    continue
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry.name))
        found, todo = [], [self.proc.pid]
        while todo:
            for child in children.get(todo.pop(), []):
                found.append(child)
                todo.append(child)
        return found

    def kill(self) -> None:
        """SIGKILL the service, then the processes it left behind (by pid)."""
        below = self.descendants()
        self.proc.kill()
        self.proc.wait(timeout=10)
        self._reap(below)

    def stop(self) -> None:
        below = self.descendants()
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._reap(below)

    def _reap(self, below: list[int]) -> None:
        """SIGKILL the processes the service left behind, then close the client and log."""
        for pid in below:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.client.close()
        self.log.close()


def submit(client: httpx.Client, body: dict[str, Any]) -> str:
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    job_id: str = r.json()["id"]
    return job_id


def test_jobs_survive_a_sigkill_of_the_service(tmp_path: Path) -> None:
    db, log = tmp_path / "jobs.sqlite3", tmp_path / "service.log"
    first = Service(db, log)
    try:
        ids = [submit(first.client, long_request(1.0, seed=i)) for i in range(6)]
        ids += [submit(first.client, grid_request("astar", seed=i)) for i in range(4)]
        deadline = time.monotonic() + 60
        while True:  # two running (with progress), the rest queued behind them
            jobs = [first.client.get(f"/v1/jobs/{i}").json() for i in ids]
            running = [j for j in jobs if j["state"] == "running" and j["progress"]]
            if len(running) == 2:
                break
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        first.kill()

    with sqlite3.connect(db) as conn:
        states = Counter(s for (s,) in conn.execute("SELECT state FROM jobs"))
    assert states["running"] == 2 and states["queued"] >= 6, states

    second = Service(db, log)
    try:
        deadline = time.monotonic() + 120
        while True:
            jobs = [second.client.get(f"/v1/jobs/{i}") for i in ids]
            assert all(r.status_code == 200 for r in jobs)
            if all(r.json()["state"] in TERMINAL for r in jobs):
                break
            assert time.monotonic() < deadline, [r.json()["state"] for r in jobs]
            time.sleep(0.1)
        done = {j["id"]: j for j in (r.json() for r in jobs)}
        assert {j["state"] for j in done.values()} == {"succeeded"}
        interrupted = [i for i in ids if done[i]["attempts"] == 2]
        assert len(interrupted) == 2  # the two that were running ran again, from the start
        listed = second.client.get("/v1/jobs", params={"limit": 100}).json()["items"]
        assert sorted(j["id"] for j in listed) == sorted(ids)  # none lost, none duplicated
        # A graceful stop (SIGTERM) stores running jobs back as queued, without a death.
        late = [submit(second.client, long_request(20.0, seed=50 + i)) for i in range(2)]
        while not all(second.client.get(f"/v1/jobs/{i}").json()["progress"] for i in late):
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        second.stop()
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            f"SELECT state, attempts, worker_deaths FROM jobs WHERE id IN ({','.join('?' * 2)})",
            late,
        ).fetchall()
    assert rows == [("queued", 1, 0), ("queued", 1, 0)]
