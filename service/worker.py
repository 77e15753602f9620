"""The only code that runs in the pool's processes: it imports ``planners`` and the stdlib only.

``initialize`` is the pool initializer: it keeps the process-wide progress queue and cancel-flag
array handed in through ``initargs`` and warms numba (``planners.runner.warm_up``) so that no
request pays for compilation. ``execute`` builds the task's ``Budget`` (cooperative deadline, the
stop flag of the task's slot, a progress callback that sends every iteration's report in
batches) and runs the task through ``plan_task``: a plan through ``planners.fleet.route``
(the runner plus via points, goal tolerance and poses), a MAPF problem through its runner, a
cost-matrix block through ``planners.fleet.matrix``.

Registered maps (``POST /v1/maps``): a task on one carries a ``RegisteredProblem`` (the map's
id, not the map). The worker keeps the map's environment and everything derived from it
(inflation per radius, rasterisation, polygons, components, visibility graph, MAKLINK graph) in
its ``MapCache``, bounded by ``PLANNER_MAP_CACHE_BYTES`` (least recently used out first). A
worker that lacks the map raises ``MapMissing``; the backend then sends the task once more with
the normalised map (``source``), so a map crosses to each worker once, not once per plan.

Cancel flags are one shared byte array (``multiprocessing.Array``, no lock): the backend gives
every submitted task a free slot index, a cancel sets that byte to 1, and the budget reads it
once per iteration. Reading one byte of shared memory costs nanoseconds, so planners may poll it
as often as they like.
"""

from __future__ import annotations

import os
import pickle
import select
import socket
import struct
import sys
import threading
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, fields, is_dataclass, replace
from typing import Any

import numpy as np
import shapely

from planners.fleet.matrix import MatrixResult, cost_matrix
from planners.fleet.route import Route, plan_route
from planners.grid import GridEnv
from planners.mapf import runner as mapf_runner
from planners.mapf.instance import MapfProblem, MapfResult
from planners.polygons import PolygonEnv
from planners.problem import (
    Budget,
    InvalidInput,
    Motion,
    PlanResult,
    Prepared,
    Problem,
    Progress,
)
from planners.runner import warm_up

PROGRESS_INTERVAL_S = 0.05  # at most ~20 progress messages (batches) per second per task


class MapMissing(Exception):
    """This worker does not hold registered map ``args[0]``: send the task again with it."""


@dataclass(frozen=True)
class RegisteredProblem:
    """A problem on a registered map: the map's id; the map itself only when asked for."""

    map_id: str
    start: tuple[float, float]
    goal: tuple[float, float]
    robot_radius: float = 0.0
    motion: Motion = Motion()
    raster_resolution: float | None = None
    source: dict[str, Any] | None = None  # the normalised map (service.maps), on a cache miss
    refine: bool = False  # the request-level refine stage (planners.stages)
    cache_bytes: int = 256 * 1024 * 1024  # the worker's MapCache budget

    def without_source(self) -> RegisteredProblem:
        return replace(self, source=None)


@dataclass(frozen=True)
class Task:
    """Everything a worker needs to plan one problem (picklable)."""

    task_id: str  # job id, or a fresh uuid for POST /v1/plan
    algorithm: str
    problem: Problem | RegisteredProblem
    params: dict[str, Any]
    seed: int | None
    time_limit_s: float  # cooperative deadline inside the planner (Budget)
    compare_optimal: bool = False
    max_cells: int | None = None
    slot: int = -1  # cancel-flag slot, assigned by the backend on submission
    progress: bool = True  # send progress reports (False when nobody listens: POST /v1/plan)
    route: Route | None = None  # via points, goal tolerance, yaw and outputs


@dataclass(frozen=True)
class MapfTask:
    """A multi-robot problem (picklable); ``env`` places the cells in the world frame."""

    task_id: str
    algorithm: str
    env: GridEnv
    problem: MapfProblem
    params: dict[str, Any]
    seed: int | None
    time_limit_s: float
    slot: int = -1
    progress: bool = True


@dataclass(frozen=True)
class MatrixTask:
    """Sources x targets on one map (picklable): ``POST /v1/matrix``, or a block of its rows."""

    task_id: str
    problem: Problem | RegisteredProblem  # the map, robot radius and motion (no start/goal)
    sources: Any  # (S, 2) float array
    targets: Any  # (T, 2) float array
    time_limit_s: float
    slot: int = -1
    progress: bool = False


@dataclass(frozen=True)
class BatchChunk:
    """Several plan tasks of one batch, planned one after the other in one worker: one round
    trip (and one scheduling wake-up) for all of them instead of one each."""

    task_id: str
    items: tuple[Task, ...]
    time_limit_s: float  # the batch's time left; each item gets what is left when it starts
    slot: int = -1
    progress: bool = False


@dataclass
class ChunkResult:
    """Per item of a ``BatchChunk``: its result, or the ``InvalidInput`` it raised."""

    outcomes: list[PlanResult | InvalidInput]


AnyTask = Task | MapfTask | MatrixTask | BatchChunk
AnyResult = PlanResult | MapfResult | MatrixResult | ChunkResult


@dataclass
class _Channels:
    progress: Any = None  # multiprocessing.Queue of (task_id, Progress)
    cancel: Any = None  # multiprocessing.Array('b') of cancel flags, by slot
    pids: Any = None  # multiprocessing.Array('i'): pid of the process running each slot's task


_channels = _Channels()  # this worker process's handles (set once, by the initializer)


def nbytes(value: Any, depth: int = 0) -> int:
    """An estimate of the memory a prepared structure holds (arrays, geometry, their fields)."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, GridEnv):
        return int(value.blocked.nbytes) + 256
    if isinstance(value, PolygonEnv):
        geoms = [value.boundary, *value.obstacles]
        return int(shapely.get_num_coordinates(geoms).sum()) * 64 + 512 * len(geoms)
    if depth < 3 and is_dataclass(value) and not isinstance(value, type):
        return 256 + sum(nbytes(getattr(value, f.name), depth + 1) for f in fields(value))
    if depth < 3 and isinstance(value, tuple | list):
        return 64 + sum(nbytes(v, depth + 1) for v in value[:10_000])
    return 256


class MapCache:
    """Prepared structures by (map id, derivation...), least recently used evicted first once
    their estimated size passes ``budget`` bytes; one per worker process."""

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self.used = 0
        self._entries: OrderedDict[tuple[Any, ...], tuple[Any, int]] = OrderedDict()

    def get(self, key: tuple[Any, ...]) -> Any | None:
        entry = self._entries.get(key)
        if entry is None:
            return None
        self._entries.move_to_end(key)
        return entry[0]

    def put(self, key: tuple[Any, ...], value: Any) -> None:
        size = nbytes(value)
        if key in self._entries:
            self.used -= self._entries.pop(key)[1]
        if size > self.budget:
            return  # would evict everything and still not fit
        self._entries[key] = (value, size)
        self.used += size
        while self.used > self.budget:
            _, (_, evicted) = self._entries.popitem(last=False)
            self.used -= evicted

    def keys(self) -> list[tuple[Any, ...]]:
        return list(self._entries)


_maps = MapCache(256 * 1024 * 1024)  # this worker's registered maps (budget set per task)


def env_from_source(source: dict[str, Any]) -> GridEnv | PolygonEnv:
    """The environment of a normalised map (``service.maps.normalise``)."""
    if source["kind"] == "grid":
        return GridEnv.from_rows(source["rows"], source["resolution"], tuple(source["origin"]))
    return PolygonEnv.from_spec(source["obstacles"], bounds=source["bounds"])


def bind(problem: Problem | RegisteredProblem, cache: MapCache | None = None) -> Problem:
    """The planners' problem of a task: a registered map's from ``cache`` (``MapMissing``
    when it is not there and the task did not bring it)."""
    if isinstance(problem, Problem):
        return problem
    cache = _maps if cache is None else cache
    cache.budget = problem.cache_bytes
    env = cache.get((problem.map_id, "env"))
    if env is None:
        if problem.source is None:
            raise MapMissing(problem.map_id)
        env = env_from_source(problem.source)
        cache.put((problem.map_id, "env"), env)
    return Problem(
        env,
        problem.start,
        problem.goal,
        robot_radius=problem.robot_radius,
        motion=problem.motion,
        raster_resolution=problem.raster_resolution,
        prepared=Prepared(cache, (problem.map_id,)),
        refine=problem.refine,
    )


def cached_map_keys() -> list[tuple[Any, ...]]:
    """This worker's map-cache keys (tests check what was prepared)."""
    return _maps.keys()


def initialize(
    progress: Any, cancel: Any, warm: bool, pids: Any = None, service_pid: int | None = None
) -> None:
    """Pool initializer: die with the service, keep the channels, warm numba's planners."""
    if service_pid is not None:
        die_with(service_pid)
    _channels.progress = progress
    _channels.cancel = cancel
    _channels.pids = pids
    if warm:
        warm_up()


def die_with(pid: int) -> None:
    """End this worker as soon as process ``pid`` (the service) is gone, however it ended.

    A worker's parent is the forkserver, not the service, and it holds both ends of the pool's
    call queue, so it would never see EOF: after a SIGKILL of the service it would wait for
    work forever (and keep the resource tracker alive). A daemon thread waits on a pidfd of
    the service (readable when it exits; polled once a second where pidfds are unavailable)
    and then ``os._exit``s. A parent-death signal is not used: it would also fire when only
    the forkserver dies, failing the jobs of healthy workers.
    """

    def watch() -> None:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            os._exit(0)
        except (AttributeError, OSError):  # no pidfds (old kernel, not Linux): poll
            while True:
                time.sleep(1.0)
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    os._exit(0)
                except PermissionError:
                    pass
        while True:
            readable, _, _ = select.select([fd], [], [])
            if readable:
                os._exit(0)

    threading.Thread(target=watch, name="die-with-service", daemon=True).start()


# -- the pool's wire (service.backends.local): length-prefixed pickles over a socket pair ----

FRAME = struct.Struct("<Q")  # payload length, then the payload (a pickle)


def send_frame(sock: socket.socket, message: Any) -> None:
    """Send one message (blocking); a result that does not pickle becomes an error."""
    try:
        payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # an unpicklable result or exception: say what it was
        failure = RuntimeError(f"the worker's answer could not be sent: {exc!r}")
        payload = pickle.dumps(("err", failure, ""), protocol=pickle.HIGHEST_PROTOCOL)
    sock.sendall(FRAME.pack(len(payload)) + payload)


def _recv_exactly(sock: socket.socket, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = sock.recv(min(left, 1 << 20))
        if not chunk:
            return None  # the service closed its end (or died)
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def recv_frame(sock: socket.socket) -> Any | None:
    """The next message (blocking); None once the service has closed its end."""
    head = _recv_exactly(sock, FRAME.size)
    if head is None:
        return None
    (length,) = FRAME.unpack(head)
    payload = _recv_exactly(sock, length) if length else b""
    return None if payload is None else pickle.loads(payload)


class _SocketProgress:
    """The progress channel of a pool worker: a ``("progress", task_id, batch)`` frame on the
    worker's own socket, ahead of the task's answer."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def put_nowait(self, item: tuple[str, list[Progress]]) -> None:
        send_frame(self.sock, ("progress", *item))


def serve(sock: socket.socket, cancel: Any, warm: bool, pids: Any, service_pid: int | None) -> None:
    """A pool worker's main loop: initialise (die with the service, warm numba), say
    ``ready``, then answer one ``(kind, ...)`` message at a time until the service closes the
    socket. ``("task", task)`` answers ``("ok", result)`` or ``("err", exception, traceback)``
    after the task's progress frames; ``("call", fn, args)`` runs a picklable function."""
    initialize(_SocketProgress(sock), cancel, warm, pids, service_pid)
    send_frame(sock, ("ready", os.getpid()))
    while True:
        try:
            message = recv_frame(sock)
        except (OSError, EOFError):
            message = None
        if message is None:
            os._exit(0)
        try:
            if message[0] == "task":
                answer: Any = ("ok", execute(message[1]))
            else:
                answer = ("ok", message[1](*message[2]))
        except BaseException as exc:  # the planner's InvalidInput, MapMissing, bugs
            answer = ("err", exc, traceback.format_exc())
        try:
            send_frame(sock, answer)
        except OSError:
            os._exit(0)


def ping() -> int:
    """A no-op task; its answer proves the worker finished ``initialize``."""
    return os.getpid()


def loaded_top_level_modules() -> list[str]:
    """Top-level packages imported in this worker (tests check that no web stack leaks in)."""
    return sorted({name.partition(".")[0] for name in sys.modules})


def execute(task: AnyTask) -> AnyResult:
    """Plan ``task`` under its budget; exceptions (InvalidInput, bugs) propagate to the caller."""
    flags = _channels.cancel
    slot = task.slot
    stop = None
    if flags is not None and 0 <= slot < len(flags):

        def stop() -> bool:
            return bool(flags[slot])

    pids = _channels.pids
    if pids is not None and 0 <= slot < len(pids):  # which process runs it (crash triage)
        pids[slot] = os.getpid()
    sender = _ProgressSender(task.task_id, _channels.progress if task.progress else None)
    budget = Budget(task.time_limit_s, stop=stop, progress=sender.send if sender.queue else None)
    try:
        return plan_task(task, budget)
    finally:
        sender.flush()


def plan_task(task: AnyTask, budget: Budget) -> AnyResult:
    """What every backend runs for a task, once it has built the task's budget (a registered
    map comes from this worker's cache, or ``MapMissing``)."""
    if isinstance(task, MapfTask):
        return _solve_mapf(task, budget)
    if isinstance(task, MatrixTask):
        problem = bind(task.problem)
        return cost_matrix(
            problem.env, task.sources, task.targets, robot_radius=problem.robot_radius,
            motion=problem.motion, budget=budget, prepared=problem.prepared,
        )  # fmt: skip
    if isinstance(task, BatchChunk):
        outcomes: list[PlanResult | InvalidInput] = []
        for item in task.items:  # each with the chunk's time left and its stop flag
            try:
                outcomes.append(plan_task(item, budget.remainder()))  # type: ignore[arg-type]
            except InvalidInput as exc:
                outcomes.append(exc)
        return ChunkResult(outcomes)
    return plan_route(
        task.algorithm,
        bind(task.problem),
        task.params,
        route=task.route,
        seed=task.seed,
        budget=budget,
        compare_optimal=task.compare_optimal,
        max_cells=task.max_cells,
    )


def _solve_mapf(task: MapfTask, budget: Budget) -> MapfResult:
    """MAPF through its runner; the world points of every path are added here (the env's
    frame), so the API process only renames agents."""
    result = mapf_runner.run(
        task.algorithm, task.problem, task.params, seed=task.seed, budget=budget
    )
    if result.paths is not None:
        result.points = [task.env.cell_centers(p) for p in result.paths]
    return result


class _ProgressSender:
    """Every iteration's ``Progress``, sent in batches: at most one message per interval."""

    def __init__(self, task_id: str, queue: Any) -> None:
        self.task_id = task_id
        self.queue = queue
        self.batch: list[Progress] = []
        self.last = -PROGRESS_INTERVAL_S

    def send(self, progress: Progress) -> None:
        self.batch.append(progress)
        now = time.monotonic()
        if now - self.last >= PROGRESS_INTERVAL_S:
            self.last = now
            self.flush()

    def flush(self) -> None:
        if self.batch and self.queue is not None:
            self.queue.put_nowait((self.task_id, self.batch))
            self.batch = []
