"""``POST /v1/matrix``: exact many-to-many path lengths, computed in the pool.

The request is checked before any work (map limits, sources x targets against
``PLANNER_MAX_MATRIX_CELLS``, the time limit); on grids the sources are split into one block
of rows per pool worker, each a ``MatrixTask`` run under the shared slots and hard cap
(``service.planning.run_now``), so a matrix uses every worker. A registered map
(``{"id": ...}``) is prepared once per worker and cached there (inflation, visibility graph)
as for plans. A bad point is a 422 with the
planner status's code naming it (``sources.3``: ``START_OCCUPIED``, ``targets.0``:
``GOAL_OUTSIDE_MAP``).
"""

from __future__ import annotations

import asyncio
import math
import uuid
from typing import Any

import numpy as np

from planners.fleet.matrix import MatrixResult
from planners.grid import GridEnv
from planners.problem import Motion, Problem, Status
from schemas.maps import MapRef
from schemas.matrix import MatrixRequest
from service.convert import check_map_limits, limit_exceeded, map_env
from service.errors import STATUS_PROBLEMS, ProblemError, field_error, from_status
from service.maps import RegisteredMap, resolve_map
from service.settings import Settings
from service.worker import MatrixTask, RegisteredProblem

ROWS_PER_BLOCK_MIN = 8  # a grid matrix is split only into blocks of at least this many sources


def to_matrix_tasks(
    request: MatrixRequest, settings: Settings, registered: RegisteredMap | None = None
) -> list[MatrixTask]:
    """Check limits, build the map (or name the ``registered`` one) and split the sources into
    blocks for the pool."""
    s, t = len(request.sources), len(request.targets)
    if s * t > settings.max_matrix_cells:
        raise limit_exceeded(
            "sources",
            f"{s} sources x {t} targets = {s * t}; the limit is {settings.max_matrix_cells} "
            "(PLANNER_MAX_MATRIX_CELLS).",
        )
    cap = settings.sync_time_limit_s
    if request.time_limit_s is not None and request.time_limit_s > cap:
        raise limit_exceeded(
            "time_limit_s",
            f"time_limit_s is {request.time_limit_s:g} s; the limit for this endpoint is "
            f"{cap:g} s.",
        )
    motion = Motion(request.motion.connectivity, request.motion.allow_corner_cutting)
    origin = (0.0, 0.0)  # a matrix problem has no start or goal of its own
    problem: Problem | RegisteredProblem
    if registered is not None:
        grid = registered.kind == "grid"
        problem = RegisteredProblem(
            registered.id, origin, origin, robot_radius=request.robot_radius, motion=motion,
            source=registered.source, cache_bytes=settings.map_cache_bytes,
        )  # fmt: skip
    else:
        if isinstance(request.map, MapRef):
            raise TypeError("a registered map is resolved by service.maps first")
        check_map_limits(request.map, settings)
        env = map_env(request.map, max_grid_cells=settings.max_grid_cells)
        grid = isinstance(env, GridEnv)
        problem = Problem(env, origin, origin, robot_radius=request.robot_radius, motion=motion)
    sources = np.array(request.sources, dtype=float).reshape(-1, 2)
    targets = np.array(request.targets, dtype=float).reshape(-1, 2)
    # polygon maps build one visibility graph: one task
    blocks = max(1, min(settings.workers, s // ROWS_PER_BLOCK_MIN)) if grid else 1
    return [
        MatrixTask(
            task_id=uuid.uuid4().hex,
            problem=problem,
            sources=part,
            targets=targets,
            time_limit_s=request.time_limit_s or cap,
        )
        for part in np.array_split(sources, blocks)
    ]


async def matrix_now(
    app_state: Any, request: MatrixRequest, owner: str | None = None
) -> dict[str, Any]:
    """The matrix of ``request`` (``schemas.matrix.MatrixResult``), else raise its problem.
    ``owner``: the API key's name (a map ``{"id": ...}`` must be that key's)."""
    from service.planning import run_now  # the shared slot + hard-cap logic

    settings: Settings = app_state.settings
    registered = await resolve_map(app_state, request.map, owner)  # {"id": ...}: 404 if unknown
    tasks = await asyncio.to_thread(to_matrix_tasks, request, settings, registered)
    results = await asyncio.gather(*(run_now(app_state, task) for task in tasks))
    offset = 0
    rows = []
    for task, result in zip(tasks, results, strict=True):
        if not isinstance(result, MatrixResult):
            raise TypeError("a matrix task answered another result")
        if result.status is not Status.SOLVED or result.lengths is None:
            raise _failure(result, offset)
        offset += len(task.sources)
        rows.append(result.lengths)
    lengths = np.vstack(rows)
    missing = ~np.isfinite(lengths)
    table: list[list[float | None]] = lengths.tolist()
    for i, j in np.argwhere(missing).tolist():
        table[i][j] = None
    return {
        "lengths": table,
        "unreachable": np.argwhere(missing).tolist(),
        "searches": sum(r.searches for r in results if isinstance(r, MatrixResult)),
        "planning_time_ms": math.fsum(
            r.planning_time_ms for r in results if isinstance(r, MatrixResult)
        ),
    }


def _failure(result: MatrixResult, offset: int) -> ProblemError:
    """The problem of a failed block; a bad source's index is made global."""
    where, message = result.where, result.message
    if where.startswith("sources.") and offset:
        local = int(where.split(".")[1])
        where = f"sources.{local + offset}"
        message = message.replace(f"Source {local} ", f"Source {local + offset} ", 1)
    if not where:
        return from_status(result.status, message)
    _, title = STATUS_PROBLEMS.get(result.status, (422, result.status.value))
    code = result.status.value
    return ProblemError(
        422, code, title, message, errors=[field_error(where, message, code.lower())]
    )
