"""Executor backends: where planning runs (``local`` = a process pool on this machine, ``dask`` =
a Dask cluster). Both run a task on a registered map through ``with_map_on_miss``."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import replace
from typing import TypeVar

from planners.problem import Problem
from service.worker import AnyTask, BatchChunk, MapMissing, MatrixTask, RegisteredProblem, Task

T = TypeVar("T")


async def with_map_on_miss(run_once: Callable[[AnyTask], Awaitable[T]], task: AnyTask) -> T:
    """Run ``task``; one on a registered map goes without the map first, and once more with it
    when the worker that took it answers ``MapMissing`` (``service.worker``): a map crosses to
    each worker once, not once per plan."""
    if isinstance(task, BatchChunk):
        if not any(_carries_map(item) for item in task.items):
            return await run_once(task)
        items = tuple(replace(i, problem=_light(i.problem)) for i in task.items)
        light: AnyTask = replace(task, items=items)
    elif isinstance(task, Task | MatrixTask) and _carries_map(task):
        light = replace(task, problem=_light(task.problem))
    else:
        return await run_once(task)
    try:
        return await run_once(light)
    except MapMissing:
        return await run_once(task)


def _carries_map(task: Task | MatrixTask) -> bool:
    return isinstance(task.problem, RegisteredProblem) and task.problem.source is not None


def _light(problem: Problem | RegisteredProblem) -> Problem | RegisteredProblem:
    return problem.without_source() if isinstance(problem, RegisteredProblem) else problem
