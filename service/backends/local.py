"""``LocalBackend``: planning in worker processes on this machine (the default).

The pool is our own, not ``concurrent.futures``: each worker is a process with one socket pair
to the service, and the event loop reads every worker's socket itself (``add_reader``). A task
goes out as one length-prefixed pickle written from the loop, its progress and its answer come
back on the same socket and are handled in the loop's reader callback: no executor manager
thread, no queue feeder thread, no progress reader thread, so a plan costs two socket writes
and two wake-ups of the loop instead of four thread hand-offs under the GIL
(docs/performance.md has the profiles).

- Context: forkserver (spawn where unavailable); the forkserver preloads ``service.worker`` (which
  imports only ``planners``), so a new worker starts with numpy/numba imported.
- Each worker runs ``service.worker.serve``: ``initialize`` (die with the service, warm numba),
  a ``ready`` frame, then one message at a time. ``start`` waits for every ``ready``.
- Dispatch: a task goes to an idle worker; when none is idle it waits here (FIFO), and a task
  whose caller gives up while waiting never runs.
- Progress: the worker sends ``(task_id, [Progress, ...])`` batches (every iteration, at most
  one message per 50 ms per task) on its socket ahead of the answer; the reader passes them to
  the task's ``on_progress`` callback, one call per iteration, on the event loop.
- Cancel flags: a shared byte array (``service.worker``), one slot per dispatched task; a slot
  is freed when the worker has answered, never earlier. A caller that gives up sets the flag;
  its worker stays busy until the planner notices and answers (the answer is dropped).
- A dead worker (EOF on its socket) fails its own task with ``WorkerLost`` and is replaced at
  once; the other workers and their tasks are untouched. ``WorkerLost.suspect`` is False only
  when the worker had not started the task yet (it was dead or dying when the task was sent:
  the worker writes its pid into the task's slot when it starts it). ``rebuilds`` counts
  replaced workers.
- Workers end when the service does: EOF on their socket when idle, ``service.worker.die_with``
  when busy, so a SIGKILL of the service leaves no process behind.
- A planner that ignores its stop flag past its hard cap (a conversion or graph build that
  never polls the budget) is reaped: ``reap_later`` sets the flag, waits a grace period, then
  kills the task's process, which is replaced like any dead worker.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from planners.problem import Progress
from service import worker
from service.backends import with_map_on_miss
from service.worker import FRAME, AnyResult, AnyTask, Task

__all__ = ["LocalBackend", "Task", "WorkerLost"]

log = logging.getLogger("service.backends.local")

CANCEL_SLOTS = 4096  # tasks dispatched at once (at most one per worker, plus leftovers)
CLOSE_TIMEOUT_S = 15.0  # how long close() waits for running planners to stop
READ_CHUNK = 1 << 18  # bytes read from a worker's socket per readiness event


class WorkerLost(Exception):
    """The process running the task died.

    ``suspect`` is False when the task is innocent: its worker died before it started it, or
    (Dask) it was cancelled on the cluster; True when it may have killed its own process.
    """

    def __init__(self, message: str, *, suspect: bool = True) -> None:
        super().__init__(message)
        self.suspect = suspect


class RemoteTraceback(Exception):
    """The worker-side traceback of an exception a task raised (its ``__cause__``)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(eq=False)
class _Call:
    """One message in flight to a worker: its task id, slot, listener and the awaiting future."""

    task_id: str | None
    slot: int
    future: asyncio.Future[Any]
    on_progress: Callable[[Progress], None] | None = None
    frame: bytes = b""  # the pickled message, until it is sent


class _Worker:
    """One worker process and the service's end of its socket (non-blocking, read by the loop)."""

    def __init__(self, backend: LocalBackend, number: int) -> None:
        self.backend = backend
        self.number = number
        ours, theirs = socket.socketpair()
        self.sock = ours
        self.process: Any = backend._ctx.Process(
            target=worker.serve,
            args=(theirs, backend._cancel, backend.warm, backend._pids, os.getpid()),
            name=f"planner-worker-{number}",
            daemon=True,
        )
        self.process.start()
        theirs.close()
        self.pid: int = int(self.process.pid)
        ours.setblocking(False)
        self.ready: asyncio.Future[None] = backend._loop_or_raise().create_future()
        self.call: _Call | None = None  # the message it is working on
        self.dead = False
        self._inbox = bytearray()
        self._outbox = bytearray()
        self._want = -1  # length of the frame being read, -1 while its header is incomplete
        loop = backend._loop_or_raise()
        loop.add_reader(ours.fileno(), self._readable)

    # -- writing --------------------------------------------------------------------------
    def send(self, frame: bytes) -> None:
        """Write one frame (``FRAME`` header and pickle); what the socket does not take now is
        written when it becomes writable."""
        if self._outbox:  # still writing an earlier frame: queue behind it
            self._outbox += frame
            return
        try:
            sent = self.sock.send(frame)
        except BlockingIOError:
            sent = 0
        except OSError:
            self._lost()
            return
        if sent < len(frame):
            self._outbox += memoryview(frame)[sent:]
            self.backend._loop_or_raise().add_writer(self.sock.fileno(), self._writable)

    def _writable(self) -> None:
        try:
            sent = self.sock.send(self._outbox)
        except BlockingIOError:
            return
        except OSError:
            self._lost()
            return
        del self._outbox[:sent]
        if not self._outbox:
            self.backend._loop_or_raise().remove_writer(self.sock.fileno())

    # -- reading --------------------------------------------------------------------------
    def _readable(self) -> None:
        try:
            data = self.sock.recv(max(READ_CHUNK, self._want - len(self._inbox)))
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._lost()
            return
        self._inbox += data
        while True:
            if self._want < 0:
                if len(self._inbox) < FRAME.size:
                    return
                (self._want,) = FRAME.unpack_from(self._inbox)
                del self._inbox[: FRAME.size]
            if len(self._inbox) < self._want:
                return
            payload = bytes(self._inbox[: self._want])
            del self._inbox[: self._want]
            self._want = -1
            try:
                message = pickle.loads(payload)
            except Exception:
                log.exception("worker %d sent an unreadable message", self.pid)
                self.kill()
                self._lost()
                return
            self.backend._received(self, message)

    # -- the end ----------------------------------------------------------------------------
    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError, OSError):
            os.kill(self.pid, signal.SIGKILL)

    def detach(self) -> None:
        """Stop watching the socket and close it (the worker sees EOF and exits)."""
        loop = self.backend._loop
        if loop is not None and not loop.is_closed():
            loop.remove_reader(self.sock.fileno())
            loop.remove_writer(self.sock.fileno())
        self.sock.close()

    def _lost(self) -> None:
        if self.dead:
            return
        self.dead = True
        self.detach()
        self.backend._worker_died(self)

    def reap(self) -> None:
        """Collect the finished process (its exit status and handles), without waiting."""
        with contextlib.suppress(Exception):
            self.process.join(timeout=0)
            if self.process.exitcode is not None:
                self.process.close()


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
        # pid of the worker running each slot's task (written by the worker at task start)
        self._pids: Any = self._ctx.Array("i", CANCEL_SLOTS, lock=False)
        self._free_slots = list(range(CANCEL_SLOTS - 1, -1, -1))
        self._slots: dict[str, int] = {}  # task_id → slot of its newest dispatch
        self._running: dict[str, _Worker] = {}  # task_id → the worker it was sent to
        self._pool: list[_Worker] = []
        self._idle: deque[_Worker] = deque()
        self._waiting: deque[_Call] = deque()  # messages waiting for a free worker, FIFO
        self._count = 0
        self._deaths = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._reapers: set[asyncio.Task[bool]] = set()

    def _loop_or_raise(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            raise RuntimeError("the planning pool is not running")
        return self._loop

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Start the workers and wait until every one has warmed up."""
        self._loop = asyncio.get_running_loop()
        self._closed = False
        for _ in range(self.workers):
            self._spawn()
        for _ in range(3):  # a worker that dies while warming up is replaced: wait for that one
            outcomes = await asyncio.gather(*(w.ready for w in self._pool), return_exceptions=True)
            if not any(isinstance(o, BaseException) for o in outcomes):
                return
        await self.close()
        raise RuntimeError("planning workers keep dying while they start")

    async def close(self) -> None:
        """Stop running planners at their next budget check, wait for their answers, then end
        the workers (killed if they do not stop within ``CLOSE_TIMEOUT_S``)."""
        self._closed = True
        for reaper in list(self._reapers):
            reaper.cancel()
        for call in self._waiting:
            self._finished(None, call)
            if not call.future.done():
                call.future.set_exception(RuntimeError("the planning pool was closed"))
        self._waiting.clear()
        for slot in self._slots.values():
            self._cancel[slot] = 1
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        while any(w.call is not None and not w.dead for w in self._pool):  # answers to come
            if time.monotonic() > deadline:
                log.warning("planning pool did not stop within %g s; killing it", CLOSE_TIMEOUT_S)
                break
            await asyncio.sleep(0.01)
        pool, self._pool = self._pool, []
        self._idle.clear()
        for w in pool:
            if not w.dead:
                w.dead = True
                w.detach()
                if w.call is not None:  # still running past the timeout
                    w.kill()
                    self._fail(w, RuntimeError("the planning pool was closed"))
        deadline = time.monotonic() + 2.0
        for w in pool:  # the idle ones exit on EOF at once
            while w.process.is_alive() and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            if w.process.is_alive():
                w.kill()
            w.reap()

    def healthy(self) -> bool:
        """The pool is running with all its workers alive (a dead one is replaced at once)."""
        live = sum(1 for w in self._pool if not w.dead)
        return self._loop is not None and not self._closed and live == self.workers

    @property
    def rebuilds(self) -> int:
        """Workers replaced after one died (or was reaped)."""
        return self._deaths

    @property
    def pids(self) -> list[int]:
        return sorted(w.pid for w in self._pool if not w.dead)

    # -- planning -------------------------------------------------------------------------
    async def run(
        self, task: AnyTask, *, on_progress: Callable[[Progress], None] | None = None
    ) -> AnyResult:
        """Plan ``task`` in a worker. Raises the planner's ``InvalidInput`` unchanged and
        ``WorkerLost`` if its worker died (the worker is replaced).

        A task on a registered map goes without the map first; a worker that lacks it answers
        ``MapMissing`` and the task goes once more with it (``service.worker``)."""
        return await with_map_on_miss(lambda t: self._run_once(t, on_progress), task)

    async def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a picklable function in the next free worker (``ping``; tests)."""
        call = _Call(None, -1, self._loop_or_raise().create_future())
        return await self._submit(call, ("call", fn, args))

    async def _run_once(
        self, task: AnyTask, on_progress: Callable[[Progress], None] | None
    ) -> AnyResult:
        for attempt in range(3):
            slot = self._take_slot(task.task_id)
            future: asyncio.Future[AnyResult] = self._loop_or_raise().create_future()
            submitted = replace(task, slot=slot, progress=on_progress is not None)
            call = _Call(task.task_id, slot, future, on_progress)
            try:
                result: AnyResult = await self._submit(call, ("task", submitted))
                return result
            except WorkerLost as exc:  # its worker died before starting it: to another one
                if exc.suspect or attempt == 2:
                    raise
        raise AssertionError("unreachable")

    async def _submit(self, call: _Call, message: Any) -> Any:
        """Send ``message`` to an idle worker now, or queue it (already pickled) for the next
        worker that answers: that worker gets it in the same callback that reads its answer,
        with no hop through the event loop's queue in between."""
        if self._closed or self._loop is None:
            self._finished(None, call)
            raise RuntimeError("the planning pool is not running")
        try:
            payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # a task that does not pickle: no worker ever sees it
            self._finished(None, call)
            raise
        call.frame = FRAME.pack(len(payload)) + payload
        while self._idle:
            w = self._idle.popleft()
            if not w.dead:
                self._dispatch(w, call)
                break
        else:
            self._waiting.append(call)
        try:
            return await call.future
        except asyncio.CancelledError:
            if call in self._waiting:  # never sent: it never runs
                self._waiting.remove(call)
                self._finished(None, call)
            elif call.task_id is not None:
                self.cancel(call.task_id)  # the caller gave up: stop the planner now
            raise

    def _dispatch(self, w: _Worker, call: _Call) -> None:
        w.call = call
        if call.task_id is not None:
            self._running[call.task_id] = w
        frame, call.frame = call.frame, b""
        w.send(frame)

    def dispatched(self, task_id: str) -> bool:
        """Has ``task_id`` been sent to a worker (False while it waits for a free one)?"""
        return task_id in self._running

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
        notice, then kill its worker process (replaced at once). True if it was killed."""
        self.cancel(task_id)
        deadline = time.monotonic() + grace_s
        while task_id in self._running and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        w = self._running.get(task_id)
        if w is None or w.dead:
            return False  # ended (or never started: its stop flag ends it when it does)
        log.warning(
            "task %s ignored its stop flag for %g s; killing worker %d", task_id, grace_s, w.pid
        )
        w.kill()
        end = time.monotonic() + 10.0
        while not w.dead and time.monotonic() < end:  # EOF on its socket follows the kill
            await asyncio.sleep(0.01)
        return True

    def pid_of(self, task_id: str) -> int | None:
        """The worker process running ``task_id``, once it was dispatched."""
        w = self._running.get(task_id)
        return w.pid if w is not None and not w.dead else None

    # -- internals ------------------------------------------------------------------------
    def _spawn(self) -> _Worker:
        self._count += 1
        w = _Worker(self, self._count)
        self._pool.append(w)
        w.call = _Call(None, -1, w.ready)  # its first frame is "ready"
        return w

    def _put_idle(self, w: _Worker) -> None:
        """``w`` is free: give it the next queued message, else keep it idle."""
        if w.dead or self._closed:
            return
        while self._waiting:
            call = self._waiting.popleft()
            if not call.future.done():
                self._dispatch(w, call)
                return
            self._finished(None, call)
        self._idle.append(w)

    def _received(self, w: _Worker, message: Any) -> None:
        """A frame from ``w``: progress of its task, or the answer that frees it."""
        call = w.call
        kind = message[0]
        if kind == "progress":
            if call is not None and call.on_progress is not None and call.task_id == message[1]:
                try:
                    for progress in message[2]:
                        call.on_progress(progress)
                except Exception:
                    log.exception("progress listener of task %s failed", call.task_id)
            return
        if call is None:
            log.error("worker %d answered without a task: %r", w.pid, kind)
            return
        w.call = None
        self._finished(w, call)
        if not call.future.done():
            if kind == "ok" or kind == "ready":
                call.future.set_result(message[1] if kind == "ok" else None)
            else:
                exc: BaseException = message[1]
                if message[2]:
                    exc.__cause__ = RemoteTraceback(message[2])
                call.future.set_exception(exc)
        self._put_idle(w)

    def _finished(self, w: _Worker | None, call: _Call) -> None:
        """Free the call's slot (its worker is done with it, or it was never sent)."""
        if w is not None and call.task_id is not None and self._running.get(call.task_id) is w:
            del self._running[call.task_id]
        slot = call.slot
        if slot >= 0:
            self._free_slots.append(slot)
            if call.task_id is not None and self._slots.get(call.task_id) == slot:
                del self._slots[call.task_id]

    def _fail(self, w: _Worker, exc: BaseException) -> None:
        call, w.call = w.call, None
        if call is None:
            return
        self._finished(w, call)
        if not call.future.done():
            call.future.set_exception(exc)

    def _worker_died(self, w: _Worker) -> None:
        """EOF from ``w``: fail its task, replace it (unless the pool is closing)."""
        with contextlib.suppress(ValueError):
            self._pool.remove(w)
        with contextlib.suppress(ValueError):
            self._idle.remove(w)
        w.reap()
        if self._closed:
            self._fail(w, RuntimeError("the planning pool was closed"))
            return
        self._deaths += 1
        log.warning("planning worker %d (pid %d) died; replacing it", w.number, w.pid)
        call = w.call
        starting = call is not None and call.future is w.ready
        if call is not None and call.slot >= 0 and self._pids[call.slot] == 0:
            # it died before it started this task (it was dead or dying when the task was
            # sent): the task is innocent, callers run it again without charging it
            self._fail(w, WorkerLost("the worker died before it started", suspect=False))
        else:
            self._fail(w, WorkerLost("the worker process running this task died"))
        try:
            self._spawn()  # idle once it has said ready
        except Exception:
            log.exception("could not start a replacement worker")
            return
        if starting:  # it died while warming up: nobody awaits its ready
            with contextlib.suppress(BaseException):
                w.ready.exception()

    def _take_slot(self, task_id: str) -> int:
        slot = self._free_slots.pop() if self._free_slots else -1
        if slot >= 0:
            self._cancel[slot] = 0
            self._pids[slot] = 0
            self._slots[task_id] = slot
        return slot
