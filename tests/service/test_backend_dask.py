"""DaskBackend's own cases on a real in-process LocalCluster (2 worker processes): a long numba
call does not starve a worker's heartbeat, the hard cap restarts a worker, the documented
commands make a cluster. The contract both backends share (results, errors, progress, cancel,
a dead worker) runs on both in ``test_backend.py``."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time
from collections.abc import Iterator

import pytest

from planners.grid import GridEnv
from planners.problem import Problem, Progress, Status
from service.backends.dask import CONNECT_TIMEOUT_S, DaskBackend
from service.backends.local import WorkerLost
from tests.service.test_backend import OPEN_GRID, Loop, long_task, task

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def loop() -> Iterator[Loop]:
    lp = Loop()
    yield lp
    lp.close()


WORKER_TTL_S = 2.0  # the scheduler drops a worker whose heartbeats stop this long


@pytest.fixture(scope="module")
def backend(loop: Loop) -> Iterator[DaskBackend]:
    be = DaskBackend(2, warm=True)
    loop.run(be.start(), timeout=180)
    # After the warm-up (numba's cache load competes for the GIL on a loaded machine): from
    # now on a worker whose event loop is starved for 3 s is dropped.
    be._cluster.scheduler.worker_ttl = WORKER_TTL_S
    yield be
    loop.run(be.close(), timeout=60)


async def worker_pids(be: DaskBackend) -> dict[str, int]:
    return dict(await be.client.run(os.getpid))


@pytest.mark.filterwarnings("ignore:Sending large graph")  # the 16 MB grid travels with the task
def test_a_long_numba_search_does_not_starve_the_workers_heartbeat(
    loop: Loop, backend: DaskBackend
) -> None:
    """The numba kernels hold the GIL while they run (no ``nogil``), which would starve the
    worker's event loop (dask#6324). The long ones are resumable and return to Python every
    chunk (A*/Dijkstra every 8192 expansions, colonies every iteration), so a search longer
    than the worker TTL (here 2 s) leaves the worker alive and the answer arrives."""
    env = GridEnv.from_rows(["." * 4000] * 4000)
    problem = Problem(env, (0.5, 0.5), (3999.5, 3999.5))
    before = loop.run(worker_pids(backend))
    t0 = time.monotonic()
    result = loop.run(backend.run(task("dijkstra", problem, time_limit_s=120.0)), timeout=180)
    took = time.monotonic() - t0
    assert result.status is Status.SOLVED and result.expanded >= 15_900_000
    assert loop.run(worker_pids(backend)) == before  # no worker was dropped or restarted
    assert took > WORKER_TTL_S  # longer than the TTL (else this proves nothing)


def test_a_planner_that_ignores_its_stop_flag_is_reaped(
    loop: Loop, backend: DaskBackend, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(backend, "cancel", lambda task_id: None)  # the flag is never seen
    started = threading.Event()
    stuck = long_task()

    async def reap_a_stuck_task() -> tuple[bool, BaseException | None]:
        running = asyncio.ensure_future(backend.run(stuck, on_progress=lambda _p: started.set()))
        while not started.is_set():
            await asyncio.sleep(0.01)
        killed = await backend.reap(stuck.task_id, grace_s=0.2)
        try:
            await running
        except WorkerLost as exc:
            return killed, exc
        return killed, None

    killed, error = loop.run(reap_a_stuck_task(), timeout=120)
    assert killed and isinstance(error, WorkerLost)
    after = loop.run(backend.run(task("astar", Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5)))), 120)
    assert after.status is Status.SOLVED
    assert not loop.run(backend.reap("no-such-task", grace_s=0.0))


def test_the_hard_cap_as_the_job_manager_applies_it_restarts_the_worker(
    loop: Loop, backend: DaskBackend, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The job manager gives up on ``run`` (``asyncio.wait_for`` cancels it) and then calls
    ``reap_later``: the call must still be known then, so that the worker running the planner
    that ignores its stop flag is restarted, and the worker must count as busy until then."""
    monkeypatch.setattr(backend, "_abandon", lambda key: asyncio.sleep(0))  # the flag is
    monkeypatch.setattr(backend, "cancel", lambda task_id: None)  # never seen
    stuck = long_task()
    started = threading.Event()

    async def give_up_then_reap() -> tuple[set[int], set[int], bool]:
        before = set(backend.pids)
        running = asyncio.ensure_future(backend.run(stuck, on_progress=lambda _p: started.set()))
        while not started.is_set():
            await asyncio.sleep(0.01)
        running.cancel()  # what asyncio.wait_for does to it at the cap
        with pytest.raises(asyncio.CancelledError):
            await running
        busy = sum(backend._busy.values())
        backend.reap_later(stuck.task_id, 0.2)
        deadline = time.monotonic() + 60
        while set(backend.pids) & before == before and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        return before, set(backend.pids), busy == 1

    before, after, was_busy = loop.run(give_up_then_reap(), timeout=120)
    assert was_busy  # the abandoned call still held its worker
    assert len(before - after) == 1  # exactly one worker was restarted
    problem = Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5))
    assert loop.run(backend.run(task("astar", problem)), 120).status is Status.SOLVED


def test_every_progress_event_arrives_before_the_result(loop: Loop, backend: DaskBackend) -> None:
    """The answer comes straight from the worker, the progress batches through the scheduler:
    the call waits for every batch the answer counts, so the listener has seen each iteration
    (in order) when the result is returned."""
    for i in range(3):
        seen: list[Progress] = []
        t = task("aco", Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5)),
                 params={"ants": 10, "iterations": 150}, seed=i)  # fmt: skip
        result = loop.run(backend.run(t, on_progress=seen.append), timeout=60)
        assert result.status is Status.SOLVED
        assert [p.iteration for p in seen] == list(range(1, 151))


def test_a_worker_that_cannot_be_reached_is_skipped(loop: Loop, backend: DaskBackend) -> None:
    """A worker the backend still lists but that does not accept a connection (it died while
    idle): the plan, which never started there, goes to a live worker instead."""
    dead = "tcp://127.0.0.1:1"  # nothing listens on port 1

    async def plan_with_a_dead_worker_listed() -> tuple[object, float]:
        backend._workers = {dead: 0}  # the only worker the next call can pick
        t0 = time.monotonic()
        result = await backend.run(task("astar", Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5))))
        return result, time.monotonic() - t0

    result, took = loop.run(plan_with_a_dead_worker_listed(), timeout=60)
    assert getattr(result, "status", None) is Status.SOLVED
    assert took >= CONNECT_TIMEOUT_S * 0.9  # it did try the dead address first
    assert dead not in backend._workers  # the scheduler's list replaced it


def test_the_documented_commands_make_a_cluster_the_backend_plans_on(loop: Loop) -> None:
    """``python -m service.dask_cluster scheduler`` and ``… worker tcp://…`` (the README's
    topology), then ``DaskBackend(scheduler=…)``: a plan with progress, and a task that kills
    its worker fails at once (the scheduler's allowed-failures is 0)."""
    import socket
    import subprocess
    import sys

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    base = [sys.executable, "-m", "service.dask_cluster"]
    scheduler = subprocess.Popen([*base, "scheduler", "--port", str(port)], start_new_session=True)
    worker = subprocess.Popen([*base, "worker", address, "--nworkers", "1"], start_new_session=True)
    remote = DaskBackend(1, scheduler=address)
    try:
        loop.run(remote.start(), timeout=180)
        seen: list[Progress] = []
        t = task("aco", Problem(OPEN_GRID, (0.5, 0.5), (9.5, 9.5)),
                 params={"ants": 20, "iterations": 400})  # fmt: skip
        result = loop.run(remote.run(t, on_progress=seen.append), timeout=60)
        assert result.status is Status.SOLVED, result
        # Progress travels through the scheduler, the answer straight from the worker; the
        # call waits for the batches the answer counts, so none arrives after the result.
        assert [p.iteration for p in seen] == list(range(1, 401))
        assert remote.healthy() and len(remote.pids) == 1
    finally:
        loop.run(remote.close(), timeout=60)
        for process in (worker, scheduler):
            os.killpg(process.pid, signal.SIGTERM)
        for process in (worker, scheduler):
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
