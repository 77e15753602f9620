"""Multi-robot plans (MAPF): a request becomes a ``MapfTask``, a ``MapfResult`` its wire form;
``mapf_now`` serves ``POST /v1/mapf`` and the job codec uses the same conversions.

Start and goal points are snapped to the cells containing them; each must be on the map, free
and not shared with another robot, else 422 naming the robot's index (``agents.3.goal``). The
number of robots, and robots x free cells (the distance tables), are bounded before any work.
"""

from __future__ import annotations

import asyncio
import functools
import uuid
from typing import Any

import numpy as np
from pydantic import ValidationError

from planners.grid import GridEnv
from planners.mapf.instance import GoalBehavior, MapfProblem, MapfResult, Objective, reservations
from planners.problem import Status
from schemas.mapf import MapfRequestBase, mapf_request_adapter
from schemas.maps import GridMap, MapRef
from service.convert import jsonable, limit_exceeded, map_env
from service.errors import ProblemError, field_error, from_status, from_validation_errors
from service.maps import RegisteredMap, resolve_map
from service.settings import Settings
from service.worker import MapfTask, env_from_source

OFF_LOOP_AGENTS = 200  # bigger requests are converted in a thread


def is_mapf_request(data: Any) -> bool:
    """A job body with ``agents`` is a MAPF request (single-robot plans have start/goal)."""
    return isinstance(data, dict) and "agents" in data


def parse_mapf(data: dict[str, Any]) -> MapfRequestBase:
    try:
        return mapf_request_adapter.validate_python(data)
    except ValidationError as exc:
        raise from_validation_errors(exc.errors(include_url=False)) from None


def _agent_error(code: str, field: str, detail: str) -> ProblemError:
    titles = {
        "START_OUTSIDE_MAP": "Start outside the map",
        "GOAL_OUTSIDE_MAP": "Goal outside the map",
        "START_OCCUPIED": "Start occupied",
        "GOAL_OCCUPIED": "Goal occupied",
        "VALIDATION_ERROR": "Invalid request",
    }
    return ProblemError(
        422, code, titles[code], detail, errors=[field_error(field, detail, code.lower())]
    )


def _grid(
    request: MapfRequestBase, settings: Settings, registered: RegisteredMap | None
) -> GridEnv:
    m = request.map
    if isinstance(m, MapRef):
        if registered is None:
            raise TypeError("a registered map is resolved by service.maps first")
        env = env_from_source(registered.source)
        if not isinstance(env, GridEnv):
            raise _not_a_grid("map.id")
        return env
    if isinstance(m, GridMap):
        h, w = m.shape
        if h * w > settings.max_grid_cells:
            raise limit_exceeded(
                "map",
                f"The grid has {h}x{w} = {h * w} cells; the limit is {settings.max_grid_cells} "
                "(PLANNER_MAX_GRID_CELLS).",
            )
    env = map_env(m, max_grid_cells=settings.max_grid_cells)
    if not isinstance(env, GridEnv):
        raise _not_a_grid("map.kind")
    return env


def _not_a_grid(field: str) -> ProblemError:
    detail = "MAPF plans on grids: send a grid map (grid, occupancy_grid, ros_map, movingai)."
    return ProblemError(
        422,
        "VALIDATION_ERROR",
        "Invalid request",
        detail,
        errors=[field_error(field, detail, "value_error")],
    )


def _snap(env: GridEnv, request: MapfRequestBase) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) start and goal cells (row, col); raises the agent's 422."""
    cells = {}
    for which in ("start", "goal"):
        points = np.array([getattr(a, which) for a in request.agents], dtype=float)
        xmin, ymin, xmax, ymax = env.extent
        inside = (
            (points[:, 0] >= xmin) & (points[:, 0] <= xmax)
            & (points[:, 1] >= ymin) & (points[:, 1] <= ymax)
        )  # fmt: skip
        if not inside.all():
            i = int(np.flatnonzero(~inside)[0])
            x, y = points[i]
            raise _agent_error(
                f"{which.upper()}_OUTSIDE_MAP",
                f"agents.{i}.{which}",
                f"Agent {i} ({request.agents[i].id!r}): {which} [{x:g}, {y:g}] is outside the "
                f"map [{xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}].",
            )
        h, w = env.shape
        uv = env.to_grid_coords(points)
        col = np.minimum(np.floor(uv[:, 0]).astype(np.int64), w - 1)
        row = np.minimum(np.floor(uv[:, 1]).astype(np.int64), h - 1)
        rc = np.column_stack([row, col])
        blocked = env.blocked[row, col]
        if blocked.any():
            i = int(np.flatnonzero(blocked)[0])
            x, y = points[i]
            raise _agent_error(
                f"{which.upper()}_OCCUPIED",
                f"agents.{i}.{which}",
                f"Agent {i} ({request.agents[i].id!r}): {which} [{x:g}, {y:g}] is in a blocked "
                f"cell [{col[i]}, {row[i]}] (col, row).",
            )
        flat = row * w + col
        order = np.argsort(flat, kind="stable")
        dup = np.flatnonzero(flat[order][1:] == flat[order][:-1])
        if dup.size:
            a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
            raise _agent_error(
                "VALIDATION_ERROR",
                f"agents.{b}.{which}",
                f"Agents {a} ({request.agents[a].id!r}) and {b} ({request.agents[b].id!r}) have "
                f"their {which} in the same cell [{col[a]}, {row[a]}] (col, row); every robot "
                "needs its own.",
            )
        cells[which] = rc
    return cells["start"], cells["goal"]


def to_mapf_task(
    request: MapfRequestBase,
    settings: Settings,
    *,
    time_cap_s: float,
    task_id: str | None = None,
    registered: RegisteredMap | None = None,
) -> MapfTask:
    """Check limits and the robots, build the problem (on the ``registered`` map the request's
    ``{"id": ...}`` resolved to, if any) and package it for a worker."""
    n = len(request.agents)
    if n > settings.max_mapf_agents:
        raise limit_exceeded(
            "agents",
            f"The request has {n} agents; the limit is {settings.max_mapf_agents} "
            "(PLANNER_MAX_MAPF_AGENTS).",
        )
    if request.time_limit_s is not None and request.time_limit_s > time_cap_s:
        raise limit_exceeded(
            "time_limit_s",
            f"time_limit_s is {request.time_limit_s:g} s; the limit for this endpoint is "
            f"{time_cap_s:g} s.",
        )
    seen: dict[str, int] = {}
    for i, agent in enumerate(request.agents):
        if agent.id in seen:
            raise _agent_error(
                "VALIDATION_ERROR",
                f"agents.{i}.id",
                f"Agents {seen[agent.id]} and {i} have the same id {agent.id!r}; ids must be "
                "unique.",
            )
        seen[agent.id] = i
    env = _grid(request, settings, registered)
    free = int(env.blocked.size - np.count_nonzero(env.blocked))
    if n * free > settings.max_mapf_agent_cells:
        raise limit_exceeded(
            "agents",
            f"{n} agents x {free} free cells = {n * free}; the limit is "
            f"{settings.max_mapf_agent_cells} (PLANNER_MAX_MAPF_AGENT_CELLS).",
        )
    starts, goals = _snap(env, request)
    problem = MapfProblem(
        env.blocked,
        starts,
        goals,
        goal_behavior=GoalBehavior(request.goal_behavior),
        objective=Objective(request.objective),
    )
    return MapfTask(
        task_id=task_id or uuid.uuid4().hex,
        algorithm=request.algorithm,
        env=env,
        problem=problem,
        params=request.params.model_dump(),
        seed=request.seed,
        time_limit_s=request.time_limit_s or time_cap_s,
    )


def mapf_result_to_wire(result: MapfResult, request: dict[str, Any]) -> dict[str, Any]:
    """The wire form of a ``MapfResult`` (``schemas.mapf.MapfResultModel``); ``request`` is
    the request as JSON data (for the robots' ids and the echoed choices)."""
    ids = [str(a["id"]) for a in request["agents"]]
    stay = request.get("goal_behavior", "stay") == "stay"
    paths = table = None
    if result.paths is not None and result.points is not None:
        paths = [
            {
                "id": ids[i],
                "cells": np.asarray(p)[:, ::-1].tolist(),
                "path": jsonable(np.asarray(pts, dtype=float)),
                "cost": len(p) - 1,
            }
            for i, (p, pts) in enumerate(zip(result.paths, result.points, strict=True))
        ]
        slots = reservations(result.paths, stay=stay)
        table = [
            {
                "cell": [col, row],
                "slots": [[a, None if b < 0 else b, ids[agent]] for a, b, agent in cell_slots],
            }
            for (row, col), cell_slots in sorted(slots.items())
        ]
    return {
        "status": result.status.value,
        "algorithm": request.get("algorithm", "lacam"),
        "objective": request.get("objective", "sum_of_costs"),
        "goal_behavior": request.get("goal_behavior", "stay"),
        "paths": paths,
        "sum_of_costs": result.sum_of_costs,
        "makespan": result.makespan,
        "lower_bound": result.lower_bound,
        "suboptimality": jsonable(result.suboptimality),
        "planning_time_ms": jsonable(result.planning_time_ms),
        "first_solution_ms": jsonable(result.first_solution_ms),
        "expanded": result.expanded,
        "iterations": result.iterations,
        "seed": result.seed,
        "params": jsonable(result.params),
        "reservations": table,
        "warnings": [str(w) for w in result.warnings],
        "message": result.message,
    }


FAILURE_MEMBERS = ("lower_bound", "expanded", "iterations", "planning_time_ms", "seed", "params")


def mapf_failure(result: MapfResult, wire: dict[str, Any], request: dict[str, Any]) -> ProblemError:
    """The problem of a MAPF result that is not a solution."""
    detail = result.message or {
        Status.TIMEOUT: "The solver ran out of time before it found a plan for every robot.",
        Status.CANCELLED: "The job was cancelled.",
    }.get(result.status, result.status.value)
    extra = {"planner_status": wire["status"]}
    extra.update({k: wire[k] for k in FAILURE_MEMBERS if wire.get(k) not in (None, {}, [])})
    return from_status(result.status, detail, extra=extra)


async def mapf_now(
    app_state: Any, request: MapfRequestBase, owner: str | None = None
) -> dict[str, Any]:
    """Solve ``request`` now (``POST /v1/mapf``); the wire result, else raise its problem.
    ``owner``: the API key's name (a map ``{"id": ...}`` must be that key's)."""
    from service.planning import run_now  # the shared slot + hard-cap logic

    settings: Settings = app_state.settings
    cap = settings.sync_time_limit_s
    registered = await resolve_map(app_state, request.map, owner)  # {"id": ...}: 404 if unknown
    build = functools.partial(to_mapf_task, request, settings, time_cap_s=cap,
                              registered=registered)  # fmt: skip
    if len(request.agents) > OFF_LOOP_AGENTS or registered is not None:
        task = await asyncio.to_thread(build)
    else:
        task = build()
    result = await run_now(app_state, task)
    if not isinstance(result, MapfResult):
        raise TypeError("a MAPF task answered a single-robot result")
    data = request.model_dump(mode="json", include={"agents", "algorithm", "objective",
                                                    "goal_behavior"})  # fmt: skip
    wire = mapf_result_to_wire(result, data)
    if not result.solved:
        raise mapf_failure(result, wire, data)
    return wire
