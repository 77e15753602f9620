"""The only code that runs in the pool's processes: it imports ``planners`` and the stdlib only.

``initialize`` is the pool initializer: it keeps the process-wide progress queue and cancel-flag
array handed in through ``initargs`` and warms numba (``planners.runner.warm_up``) so that no
request pays for compilation. ``execute`` builds the task's ``Budget`` (cooperative deadline, the
stop flag of the task's slot, a progress callback that sends every iteration's report in
batches) and calls ``planners.runner.run``.

Cancel flags are one shared byte array (``multiprocessing.Array``, no lock): the backend gives
every submitted task a free slot index, a cancel sets that byte to 1, and the budget reads it
once per iteration. Reading one byte of shared memory costs nanoseconds, so planners may poll it
as often as they like.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Any

from planners.fleet.route import Route, plan_route
from planners.grid import GridEnv
from planners.mapf import runner as mapf_runner
from planners.mapf.instance import MapfProblem, MapfResult
from planners.problem import Budget, PlanResult, Problem, Progress
from planners.runner import warm_up

PROGRESS_INTERVAL_S = 0.05  # at most ~20 progress messages (batches) per second per task


@dataclass(frozen=True)
class Task:
    """Everything a worker needs to plan one problem (picklable)."""

    task_id: str  # job id, or a fresh uuid for POST /v1/plan
    algorithm: str
    problem: Problem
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


AnyTask = Task | MapfTask
AnyResult = PlanResult | MapfResult


@dataclass
class _Channels:
    progress: Any = None  # multiprocessing.Queue of (task_id, Progress)
    cancel: Any = None  # multiprocessing.Array('b') of cancel flags, by slot
    pids: Any = None  # multiprocessing.Array('i'): pid of the process running each slot's task


_channels = _Channels()  # this worker process's handles (set once, by the initializer)


def initialize(progress: Any, cancel: Any, warm: bool, pids: Any = None) -> None:
    """Pool initializer: keep the channels, then warm numba's compiled planners."""
    _channels.progress = progress
    _channels.cancel = cancel
    _channels.pids = pids
    if warm:
        warm_up()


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
        if isinstance(task, MapfTask):
            return _solve_mapf(task, budget)
        return plan_task(task, budget)
    finally:
        sender.flush()


def plan_task(task: Task, budget: Budget) -> PlanResult:
    """What every backend runs for a task, once it has built the task's budget."""
    return plan_route(
        task.algorithm,
        task.problem,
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
