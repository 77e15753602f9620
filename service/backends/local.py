"""``LocalBackend``: planning in a ``ProcessPoolExecutor`` on this machine (the default).

- Context: forkserver (spawn where unavailable); the forkserver preloads ``service.worker`` (which
  imports only ``planners``), so a rebuilt pool's workers start with numpy/numba imported.
- Initializer: ``service.worker.initialize`` warms numba; ``start`` waits until every worker
  has answered a ping, i.e. finished warming up.
- Progress: one ``multiprocessing.Queue`` per pool generation (a worker killed while writing
  could leave a queue locked, so a rebuilt pool gets a fresh one); a reader thread dispatches
  ``(task_id, [Progress, ...])`` batches (every iteration, at most one message per 50 ms per
  task) to the ``on_progress`` callback, one call per iteration, on the event loop.
- Cancel flags: a shared byte array (``service.worker``), one slot per submitted task; a slot is
  freed when the worker is done with its task, never earlier. The array outlives pool rebuilds.
- A dead worker (``BrokenProcessPool``) fails every in-flight task with ``WorkerLost``; the pool
  is rebuilt once per breakage, so the next ``run`` works. A worker writes its pid into its
  task's slot of a shared int array when the task starts; ``WorkerLost.suspect`` is False for
  a task whose process was only terminated by the pool (SIGTERM) after another one died, so
  callers can spare the innocent; so are the tasks of a pool broken by the forkserver's death
  (its workers' status pipes close, the workers live on).
- Workers end when the service does (``service.worker.die_with``): a SIGKILL of the service
  leaves no process behind.
- A planner that ignores its stop flag past its hard cap (a conversion or graph build that
  never polls the budget) is reaped: ``reap_later`` sets the flag, waits a grace period, then
  kills the task's process; the pool is rebuilt and the other in-flight tasks fail as innocent.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from typing import Any

from planners.problem import Progress
from service import worker
from service.backends import with_map_on_miss
from service.worker import AnyResult, AnyTask, Task

__all__ = ["LocalBackend", "Task", "WorkerLost"]

log = logging.getLogger("service.backends.local")

CANCEL_SLOTS = 4096  # tasks in flight at once (queued in the pool or running)
CLOSE_TIMEOUT_S = 15.0  # how long close() waits for running planners to stop


class WorkerLost(Exception):
    """The process running the task died (BrokenProcessPool).

    ``suspect`` is False when the task's own process was only terminated by the pool after
    another worker died (the task is innocent), True when its process died first or when that
    cannot be told (its start was not reported yet).
    """

    def __init__(self, message: str, *, suspect: bool = True) -> None:
        super().__init__(message)
        self.suspect = suspect


def forkserver_died() -> bool:
    """Has multiprocessing's forkserver process ended? Its workers' status pipes close with
    it, so the pool reads exit code 255 for workers that are still alive and breaks."""
    from multiprocessing import forkserver

    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if not pid:
        return False
    try:  # not os.waitpid: multiprocessing reaps it itself when it starts a new one
        with open(f"/proc/{pid}/stat") as stat:
            state = stat.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")


class _Generation:
    """One pool with its own progress queue and reader thread."""

    def __init__(
        self, ctx: Any, workers: int, cancel: Any, pids: Any, warm: bool, number: int
    ) -> None:
        self.number = number
        self.progress: Any = ctx.Queue()
        self.pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=worker.initialize,
            initargs=(self.progress, cancel, warm, pids, os.getpid()),
        )
        self.stopping = threading.Event()
        self.exit_codes: dict[int, int | None] | None = None  # taken when the pool broke
        self.reader: threading.Thread | None = None

    def start_reader(self, dispatch: Callable[[str, list[Progress]], None]) -> None:
        def read() -> None:
            while not self.stopping.is_set():
                try:
                    task_id, batch = self.progress.get(timeout=0.2)
                except queue.Empty:
                    continue
                except (EOFError, OSError, ValueError):  # queue closed or torn by a dead worker
                    return
                dispatch(task_id, batch)

        self.reader = threading.Thread(target=read, name=f"progress-{self.number}", daemon=True)
        self.reader.start()

    def suspect(self, pid: int | None) -> bool:
        """Did process ``pid`` die on its own when this pool broke (not terminated by it)?"""
        if self.exit_codes is None:  # first look, before the rebuild shuts the pool down
            processes: dict[int, Any] = dict(getattr(self.pool, "_processes", None) or {})
            self.exit_codes = {p: proc.exitcode for p, proc in processes.items()}
        if pid is None or pid not in self.exit_codes:
            return True
        code = self.exit_codes[pid]
        if code == 255:  # what the pool reads when the forkserver's status pipe closed
            for _ in range(50):  # its fds close a moment before it turns into a zombie
                if forkserver_died():
                    return False  # the worker lived on: innocent
                time.sleep(0.01)
        return code is not None and code != -signal.SIGTERM

    def broken(self) -> bool:
        return bool(getattr(self.pool, "_broken", False))

    def kill(self) -> None:
        processes: dict[int, Any] = getattr(self.pool, "_processes", None) or {}
        for process in list(processes.values()):
            with contextlib.suppress(Exception):
                process.kill()

    def close(self, *, wait: bool) -> None:
        self.stopping.set()
        self.pool.shutdown(wait=wait, cancel_futures=True)
        if self.reader is not None and wait:
            self.reader.join(timeout=1.0)
        self.progress.cancel_join_thread()
        self.progress.close()


class LocalBackend:
    def __init__(self, workers: int, *, start_method: str = "forkserver", warm: bool = True):
        if start_method not in multiprocessing.get_all_start_methods():
            start_method = "spawn"
        self.workers = workers
        self.warm = warm
        self._ctx: Any = multiprocessing.get_context(start_method)
        if start_method == "forkserver":
            self._ctx.set_forkserver_preload(["service.worker"])
        self._cancel: Any = self._ctx.Array("b", CANCEL_SLOTS, lock=False)
        self._free_slots = list(range(CANCEL_SLOTS - 1, -1, -1))
        self._slots: dict[str, int] = {}  # task_id → slot of its newest submission
        self._listeners: dict[str, Callable[[Progress], None]] = {}
        # pid of the worker running each slot's task (written by the worker at task start)
        self._pids: Any = self._ctx.Array("i", CANCEL_SLOTS, lock=False)
        self._generation: _Generation | None = None
        self._count = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._rebuild_lock = asyncio.Lock()
        self._closed = False
        self._reapers: set[asyncio.Task[bool]] = set()

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Create the pool and wait until every worker has warmed up."""
        self._loop = asyncio.get_running_loop()
        self._closed = False
        generation = self._new_generation()
        pings = [generation.pool.submit(worker.ping) for _ in range(self.workers)]
        await asyncio.gather(*(asyncio.wrap_future(p) for p in pings))

    async def close(self) -> None:
        """Stop running planners at their next budget check, then shut the pool down."""
        self._closed = True
        for reaper in list(self._reapers):
            reaper.cancel()
        generation, self._generation = self._generation, None
        for slot in self._slots.values():
            self._cancel[slot] = 1
        if generation is None:
            return
        try:
            await asyncio.wait_for(asyncio.to_thread(generation.close, wait=True), CLOSE_TIMEOUT_S)
        except TimeoutError:  # a planner that ignores its stop flag: end its process
            log.warning("planning pool did not stop within %g s; killing it", CLOSE_TIMEOUT_S)
            generation.kill()

    def healthy(self) -> bool:
        """The pool exists, is not shutting down and has not lost a worker."""
        generation = self._generation
        return generation is not None and not self._closed and not generation.broken()

    @property
    def rebuilds(self) -> int:
        """Times the pool was replaced after a worker died (or was reaped)."""
        return max(0, self._count - 1)

    @property
    def pids(self) -> list[int]:
        generation = self._generation
        if generation is None:
            return []
        processes: dict[int, Any] = getattr(generation.pool, "_processes", None) or {}
        return sorted(processes)

    # -- planning -------------------------------------------------------------------------
    async def run(
        self, task: AnyTask, *, on_progress: Callable[[Progress], None] | None = None
    ) -> AnyResult:
        """Plan ``task`` in the pool. Raises the planner's ``InvalidInput`` unchanged and
        ``WorkerLost`` if the worker died (after rebuilding the pool).

        A task on a registered map goes without the map first; a worker that lacks it answers
        ``MapMissing`` and the task goes once more with it (``service.worker``)."""
        return await with_map_on_miss(lambda t: self._run_once(t, on_progress), task)

    async def _run_once(
        self, task: AnyTask, on_progress: Callable[[Progress], None] | None
    ) -> AnyResult:
        if self._closed or self._generation is None:
            raise RuntimeError("the planning pool is not running")
        generation = self._generation
        if generation.broken():
            generation = await self._rebuild(generation)
        slot = self._take_slot(task.task_id)
        if on_progress is not None:
            self._listeners[task.task_id] = on_progress
        try:
            submitted = replace(task, slot=slot, progress=on_progress is not None)
            future = generation.pool.submit(worker.execute, submitted)
        except (BrokenProcessPool, RuntimeError) as exc:
            self._release(task.task_id, slot)
            await self._rebuild(generation)
            raise WorkerLost(f"the planning pool was broken: {exc}", suspect=False) from exc
        # One hop back to the loop per task: the done callback frees the slot and settles
        # ``waiter`` in a single call (asyncio.wrap_future would add a second wake-up).
        waiter: asyncio.Future[AnyResult] = asyncio.get_running_loop().create_future()
        future.add_done_callback(lambda _f: self._ended(future, task.task_id, slot, waiter))
        try:
            return await waiter
        except asyncio.CancelledError:
            future.cancel()  # still queued in the pool: it never runs (as with wrap_future)
            self._cancel[slot] = 1  # the caller gave up: stop the planner at its next check
            raise
        except BrokenProcessPool as exc:
            suspect = generation.suspect(getattr(future, "worker_pid", 0) or None)
            await self._rebuild(generation)
            if suspect:
                raise WorkerLost("the worker process running this task died") from exc
            raise WorkerLost("another worker process died", suspect=False) from exc

    def cancel(self, task_id: str) -> None:
        """Set the stop flag the task's budget polls (no-op for unknown or finished tasks)."""
        slot = self._slots.get(task_id)
        if slot is not None:
            self._cancel[slot] = 1

    def reap_later(self, task_id: str, grace_s: float) -> None:
        """In the background: ``reap`` the task (the caller has given up on it already)."""
        if self._loop is None or self._closed:
            return
        reaper = self._loop.create_task(self.reap(task_id, grace_s), name=f"reap-{task_id}")
        self._reapers.add(reaper)
        reaper.add_done_callback(self._reapers.discard)

    async def reap(self, task_id: str, grace_s: float) -> bool:
        """Stop a task past its hard cap: set its stop flag, give the planner ``grace_s`` to
        notice, then kill its worker process and rebuild the pool. True if it was killed."""
        self.cancel(task_id)
        deadline = time.monotonic() + grace_s
        while task_id in self._slots and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        pid = self.pid_of(task_id)
        generation = self._generation
        if pid is None or generation is None or pid not in self.pids:
            return False  # ended (or never started: its stop flag ends it when it does)
        log.warning(
            "task %s ignored its stop flag for %g s; killing worker %d", task_id, grace_s, pid
        )
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        for _ in range(100):  # the pool marks itself broken once it notices (~ms)
            if generation.broken():
                break
            await asyncio.sleep(0.05)
        if generation.broken() and not self._closed:
            await self._rebuild(generation)
        return True

    # -- internals ------------------------------------------------------------------------
    def _new_generation(self) -> _Generation:
        self._count += 1
        generation = _Generation(
            self._ctx, self.workers, self._cancel, self._pids, self.warm, self._count
        )
        generation.start_reader(self._dispatch_threadsafe)
        self._generation = generation
        return generation

    async def _rebuild(self, broken: _Generation) -> _Generation:
        """Replace ``broken`` by a fresh pool, once, however many tasks noticed it."""
        async with self._rebuild_lock:
            current = self._generation
            if current is not broken and current is not None:
                return current
            log.warning("planning pool generation %d broke; rebuilding", broken.number)
            with contextlib.suppress(Exception):
                await asyncio.to_thread(broken.close, wait=False)
            if self._closed:
                raise RuntimeError("the planning pool is closed")
            generation = self._new_generation()
            for _ in range(self.workers):  # start and warm the new workers now, not on demand
                generation.pool.submit(worker.ping)
            return generation

    def _take_slot(self, task_id: str) -> int:
        slot = self._free_slots.pop() if self._free_slots else -1
        if slot >= 0:
            self._cancel[slot] = 0
            self._pids[slot] = 0
            self._slots[task_id] = slot
        return slot

    def _release(self, task_id: str, slot: int) -> None:
        if slot >= 0:
            self._free_slots.append(slot)
            if self._slots.get(task_id) == slot:
                del self._slots[task_id]
                self._listeners.pop(task_id, None)

    def _ended(
        self, future: Any, task_id: str, slot: int, waiter: asyncio.Future[AnyResult]
    ) -> None:
        """Done callback (pool thread): note the task's worker pid, then hand over to the loop
        (free the slot, settle ``waiter``)."""
        future.worker_pid = int(self._pids[slot]) if slot >= 0 else 0
        loop = waiter.get_loop()
        if not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop closed meanwhile
                loop.call_soon_threadsafe(self._settle, future, task_id, slot, waiter)

    def _settle(
        self, future: Any, task_id: str, slot: int, waiter: asyncio.Future[AnyResult]
    ) -> None:
        """On the loop: free the task's slot, then pass its outcome to the awaiting ``run``."""
        self._release(task_id, slot)
        if waiter.done():  # the caller gave up (cancelled)
            return
        if future.cancelled():
            waiter.cancel()
        elif (exc := future.exception()) is not None:
            waiter.set_exception(exc)
        else:
            waiter.set_result(future.result())

    def pid_of(self, task_id: str) -> int | None:
        """The worker process running ``task_id``, once its task has started."""
        slot = self._slots.get(task_id)
        return (int(self._pids[slot]) or None) if slot is not None else None

    def _dispatch(self, task_id: str, batch: list[Progress]) -> None:
        listener = self._listeners.get(task_id)
        if listener is not None:
            try:
                for progress in batch:
                    listener(progress)
            except Exception:
                log.exception("progress listener of task %s failed", task_id)

    def _dispatch_threadsafe(self, task_id: str, batch: list[Progress]) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._dispatch, task_id, batch)
