"""The manager's slot scheduling, with a stand-in backend: synchronous plans and queued jobs
share the workers first come, first served, so a steady stream of ``/v1/plan`` calls cannot
starve the jobs (the 30-minute soak once ended with 26,000 ``QUEUE_FULL`` answers because
synchronous plans always went first)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from service.jobs import JobManager
from service.store import JobState, SqliteJobStore


class Gate:
    """A backend whose runs finish when the test says so; records the order they started."""

    def __init__(self) -> None:
        self.started: list[str] = []
        self.release: dict[str, asyncio.Event] = {}

    async def run(self, task: Any, *, on_progress: Any = None) -> Any:
        self.started.append(task)
        event = self.release.setdefault(task, asyncio.Event())
        await event.wait()
        return task

    def cancel(self, task_id: str) -> None:
        pass

    def finish(self, name: str) -> None:
        self.release.setdefault(name, asyncio.Event()).set()


class Codec:
    async def task(
        self, job_id: str, request: dict[str, Any], parsed: Any = None, owner: Any = None
    ) -> Any:
        return str(request["name"])

    def outcome(self, job_id: str, request: dict[str, Any], result: Any) -> Any:
        return JobState.SUCCEEDED, {"name": result}, None

    def problem(self, job_id: str, code: str, detail: str) -> dict[str, Any]:
        return {"code": code, "detail": detail}


async def _scenario(folder: Path) -> list[str]:
    store = SqliteJobStore(folder / "jobs.sqlite3")
    await store.open()
    gate = Gate()
    manager = JobManager(store, gate, Codec(), workers=1, max_queue=16, job_ttl_s=60.0)  # type: ignore[arg-type]
    await manager.start()
    order: list[str] = []

    async def plan(name: str) -> None:
        async with manager.slot():
            order.append(name)
            await gate.run(name)

    try:
        first = asyncio.create_task(plan("plan-1"))  # holds the only worker slot
        await asyncio.sleep(0.01)
        second = asyncio.create_task(plan("plan-2"))  # takes the spare slot
        await asyncio.sleep(0.01)
        job, _ = await manager.submit({"algorithm": "astar", "name": "job"})  # queued
        await asyncio.sleep(0.01)
        third = asyncio.create_task(plan("plan-3"))  # waits, after the job
        await asyncio.sleep(0.01)
        for name in ("plan-1", "plan-2", "job", "plan-3"):
            gate.finish(name)
            await asyncio.sleep(0.01)
        await asyncio.wait_for(asyncio.gather(first, second, third), 5)
        for _ in range(100):
            got = await store.get(job.id)
            if got is not None and got.state is JobState.SUCCEEDED:
                break
            await asyncio.sleep(0.01)
        assert got is not None and got.state is JobState.SUCCEEDED
        return gate.started
    finally:
        await manager.close()
        await store.close()


def test_a_queued_job_runs_before_a_plan_that_came_after_it(tmp_path: Path) -> None:
    started = asyncio.run(_scenario(tmp_path))
    assert started == ["plan-1", "plan-2", "job", "plan-3"], started
