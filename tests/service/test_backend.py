"""The backend contract on both backends – LocalBackend (the real process pool) and DaskBackend
(a real in-process LocalCluster, 2 worker processes): results, errors, progress, cancel, a dead
worker. Then the local pool's own cases: imports, the hard cap, close, reaping, retries (Dask's
own cases: ``test_backend_dask.py``)."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time
from collections.abc import Coroutine, Iterator
from typing import Any, TypeVar

import pytest

from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import InvalidInput, Problem, Progress, Status
from planners.registry import REGISTRY
from service import worker
from service.backends.local import LocalBackend, Task, WorkerLost
from service.errors import ProblemError
from service.planning import plan_now
from tests.service.conftest import make_settings

T = TypeVar("T")
WEB_STACK = {"fastapi", "starlette", "pydantic", "pydantic_settings", "uvicorn", "httpx", "schemas"}
OPEN_GRID = GridEnv.from_rows(["." * 40] * 40)


class Loop:
    """An event loop in a thread, so sync tests can share one started backend."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro: Coroutine[Any, Any, T], timeout: float = 60) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=10)
        self.loop.close()


@pytest.fixture(scope="module")
def loop() -> Iterator[Loop]:
    lp = Loop()
    yield lp
    lp.close()


@pytest.fixture(scope="module")
def backend(loop: Loop) -> Iterator[LocalBackend]:
    be = LocalBackend(2, warm=True)
    loop.run(be.start(), timeout=120)
    yield be
    loop.run(be.close())


@pytest.fixture(scope="module", params=["local", "dask"])
def any_backend(request: pytest.FixtureRequest, loop: Loop) -> Iterator[Any]:
    """Each backend in turn, started once for the module, with 2 worker processes."""
    if request.param == "local":
        yield request.getfixturevalue("backend")
        return
    pytest.importorskip("distributed")
    from service.backends.dask import DaskBackend

    be = DaskBackend(2, warm=True)
    loop.run(be.start(), timeout=180)
    yield be
    loop.run(be.close(), timeout=60)


def task(algorithm: str, problem: Problem, **fields: Any) -> Task:
    defaults: dict[str, Any] = {"params": {}, "seed": 3, "time_limit_s": 30.0}
    defaults.update(fields)
    task_id = f"t-{time.monotonic_ns()}"
    return Task(task_id=task_id, algorithm=algorithm, problem=problem, **defaults)


def long_task() -> Task:
    """An ant colony that would run for many seconds (stopped by the tests)."""
    name = "aco" if "aco" in REGISTRY else next(n for n, s in REGISTRY.items() if s.stochastic)
    problem = Problem(OPEN_GRID, (0.5, 0.5), (39.5, 39.5))
    return task(name, problem, params={"ants": 100, "iterations": 10000})


def test_workers_import_only_planners_and_the_stdlib(loop: Loop, backend: LocalBackend) -> None:
    async def both() -> list[list[str]]:  # two at once: one in each worker
        calls = [backend.call(worker.loaded_top_level_modules) for _ in range(2)]
        return list(await asyncio.gather(*calls))

    for found in loop.run(both(), timeout=30):
        modules = set(found)
        assert "planners" in modules
        assert not modules & WEB_STACK, modules & WEB_STACK


def test_run_returns_the_planners_result(loop: Loop, any_backend: Any) -> None:
    problem = Problem(GridEnv.from_rows(["...", ".#.", "..."]), (0.5, 0.5), (2.5, 2.5))
    result = loop.run(any_backend.run(task("astar", problem)))
    assert result.status is Status.SOLVED
    assert result.length == pytest.approx(4.0)  # around the block, no corner cutting
    assert any_backend.healthy() and len(any_backend.pids) == 2


def test_invalid_input_comes_back_unchanged(loop: Loop, any_backend: Any) -> None:
    env = PolygonEnv.from_spec([], bounds=[0, 0, 10, 10])
    problem = Problem(env, (1.0, 1.0), (9.0, 9.0), raster_resolution=0.001)
    with pytest.raises(InvalidInput) as info:
        loop.run(any_backend.run(task("astar", problem, max_cells=1000)))
    assert info.value.code == "LIMIT_EXCEEDED" and info.value.field == "raster_resolution"


def test_progress_then_cancel(loop: Loop, any_backend: Any) -> None:
    backend = any_backend
    seen: list[Progress] = []
    first = threading.Event()

    def on_progress(progress: Progress) -> None:
        seen.append(progress)
        first.set()

    t = long_task()

    async def run_and_cancel() -> Any:
        running = asyncio.ensure_future(backend.run(t, on_progress=on_progress))
        while not first.is_set():
            await asyncio.sleep(0.01)
        backend.cancel(t.task_id)
        return await running

    result = loop.run(run_and_cancel(), timeout=60)
    assert result.status is Status.CANCELLED
    assert seen and seen[0].iteration >= 1
    assert [p.iteration for p in seen] == sorted(p.iteration for p in seen)


def test_dead_worker_gives_worker_lost_and_the_backend_recovers(
    loop: Loop, any_backend: Any
) -> None:
    """SIGKILL of the process running a task: that task fails ``WorkerLost`` as the suspect;
    then the backend plans again (the local pool replaces the process, Dask restarts the worker)."""
    backend = any_backend
    t = long_task()
    started = threading.Event()
    killed: list[int] = []

    async def run_and_kill() -> Any:
        running = asyncio.ensure_future(backend.run(t, on_progress=lambda _p: started.set()))
        while not started.is_set() or backend.pid_of(t.task_id) is None:
            await asyncio.sleep(0.01)
        killed.append(backend.pid_of(t.task_id))
        os.kill(killed[0], signal.SIGKILL)
        return await running

    with pytest.raises(WorkerLost) as info:
        loop.run(run_and_kill(), timeout=60)
    assert info.value.suspect
    problem = Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5))
    result = loop.run(backend.run(task("astar", problem)), timeout=120)
    assert result.status is Status.SOLVED
    assert backend.healthy()
    if isinstance(backend, LocalBackend):  # the dead process was replaced
        assert killed[0] not in backend.pids and len(backend.pids) == 2


class _StuckBackend:
    """A backend whose worker never answers: exercises the hard cap, not a planner."""

    def __init__(self) -> None:
        self.cancelled: list[str] = []

    async def run(self, task: Task, **_: Any) -> Any:
        await asyncio.sleep(3600)

    def cancel(self, task_id: str) -> None:
        self.cancelled.append(task_id)


def test_hard_cap_answers_timeout_and_cancels() -> None:
    from schemas.requests import parse_request

    state = type("State", (), {})()
    state.settings = make_settings(hard_cap_grace_s=0.0)
    state.backend = _StuckBackend()
    request = parse_request(
        {
            "map": {"kind": "grid", "rows": ["..", ".."]},
            "start": [0.5, 0.5],
            "goal": [1.5, 1.5],
            "algorithm": "astar",
            "time_limit_s": 0.05,
        }
    )
    with pytest.raises(ProblemError) as info:
        asyncio.run(plan_now(state, request))
    assert info.value.code == "TIMEOUT" and info.value.status == 422
    assert len(state.backend.cancelled) == 1


def test_close_stops_running_planners(loop: Loop) -> None:
    own = LocalBackend(1, warm=False)
    loop.run(own.start(), timeout=120)
    started = threading.Event()

    async def run_then_close() -> Any:
        running = asyncio.ensure_future(own.run(long_task(), on_progress=lambda _p: started.set()))
        while not started.is_set():
            await asyncio.sleep(0.01)
        await own.close()  # sets every running task's stop flag, then shuts down
        return await running

    result = loop.run(run_then_close(), timeout=60)
    assert result.status is Status.CANCELLED
    assert not own.healthy()


def test_a_planner_that_ignores_its_stop_flag_is_reaped(
    loop: Loop, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past its hard cap a task's process is killed (a conversion or graph build that never
    polls the budget would otherwise hold a worker for minutes); the pool is rebuilt."""
    own = LocalBackend(1, warm=False)
    loop.run(own.start(), timeout=120)
    monkeypatch.setattr(own, "cancel", lambda task_id: None)  # the planner never sees the flag
    started = threading.Event()
    stuck = long_task()

    async def reap_a_stuck_task() -> tuple[bool, BaseException | None]:
        running = asyncio.ensure_future(own.run(stuck, on_progress=lambda _p: started.set()))
        while not started.is_set():
            await asyncio.sleep(0.01)
        killed = await own.reap(stuck.task_id, grace_s=0.2)
        try:
            await running
        except WorkerLost as exc:
            return killed, exc
        return killed, None

    try:
        killed, error = loop.run(reap_a_stuck_task(), timeout=60)
        assert killed and isinstance(error, WorkerLost)
        assert own.healthy()  # rebuilt at once
        after = loop.run(own.run(task("astar", Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5)))))
        assert after.status is Status.SOLVED
        assert not loop.run(own.reap("no-such-task", grace_s=0.0))  # nothing to kill
    finally:
        loop.run(own.close())


class _CrashyBackend:
    """Fails each task with WorkerLost (innocent or not) once, then plans it for real."""

    def __init__(self, *, suspect: bool) -> None:
        self.suspect = suspect
        self.calls = 0

    async def run(self, task: Task, **_: Any) -> Any:
        self.calls += 1
        if self.calls == 1:
            raise WorkerLost("another worker process died", suspect=self.suspect)
        return worker.execute(task)

    def cancel(self, task_id: str) -> None:
        pass


@pytest.mark.parametrize("suspect", [False, True])
def test_a_plan_that_lost_its_worker_to_another_task_is_run_again(suspect: bool) -> None:
    """One task reaped past its hard cap breaks the pool under every in-flight task: the
    innocent POST /v1/plan requests are run again at once instead of answering 503."""
    from schemas.requests import parse_request

    state = type("State", (), {})()
    state.settings = make_settings()
    state.backend = _CrashyBackend(suspect=suspect)
    body = {"map": {"kind": "grid", "rows": [".."]}, "start": [0.5, 0.5], "goal": [1.5, 0.5]}
    request = parse_request({**body, "algorithm": "astar"})
    if suspect:
        with pytest.raises(ProblemError) as info:
            asyncio.run(plan_now(state, request))
        assert info.value.code == "WORKER_LOST" and info.value.status == 503
    else:
        assert asyncio.run(plan_now(state, request))["status"] == "SOLVED"
    assert state.backend.calls == (1 if suspect else 2)
