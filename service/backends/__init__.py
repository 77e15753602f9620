"""Executor backends: where planning runs (``local`` = a process pool on this machine, ``dask`` =
a Dask cluster). Both run a task on a registered map through ``with_map_on_miss``."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import replace
from typing import TypeVar

from service.worker import AnyTask, MapMissing, MatrixTask, RegisteredProblem, Task

T = TypeVar("T")


async def with_map_on_miss(run_once: Callable[[AnyTask], Awaitable[T]], task: AnyTask) -> T:
    """Run ``task``; one on a registered map goes without the map first, and once more with it
    when the worker that took it answers ``MapMissing`` (``service.worker``): a map crosses to
    each worker once, not once per plan."""
    if not isinstance(task, Task | MatrixTask):
        return await run_once(task)
    problem = task.problem
    if not isinstance(problem, RegisteredProblem) or problem.source is None:
        return await run_once(task)
    try:
        return await run_once(replace(task, problem=problem.without_source()))
    except MapMissing:
        return await run_once(task)
