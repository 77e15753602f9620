"""Wire ↔ planners: a request becomes a ``Task`` (with a ``Problem``), a ``PlanResult`` becomes
the wire result. Used by ``POST /v1/plan`` and by jobs alike.

``jsonable`` is the one generic numpy → JSON conversion: planners put numpy arrays and scalars
in ``graph`` and ``extras``; NaN and ±Infinity become null.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Mapping
from dataclasses import fields, is_dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.fleet.route import Route
from planners.grid import GridEnv
from planners.maps import parse_movingai, parse_occupancy_grid, parse_ros_map, quaternion_yaw
from planners.polygons import PolygonEnv
from planners.problem import Motion, PlanResult, Problem
from schemas.maps import (
    GridMap,
    MapRef,
    MapSource,
    MovingAiMap,
    OccupancyGridMap,
    PolygonMap,
)
from schemas.requests import RequestBase
from service.errors import ProblemError, field_error
from service.settings import Settings
from service.worker import RegisteredProblem, Task

if TYPE_CHECKING:
    from service.maps import RegisteredMap

# extras keys holding a whole-map field (fuzzy planners); returned only with include_field.
FIELD_EXTRAS = ("field", "environment_matrix", "potential_field")

CONVERGENCE_COLUMNS = (
    "best_length",
    "best_walk_length",
    "iteration_best",
    "mean_length",
    "arrived_fraction",
)


def limit_exceeded(field: str, detail: str) -> ProblemError:
    return ProblemError(
        422,
        "LIMIT_EXCEEDED",
        "Request exceeds a service limit",
        detail,
        errors=[field_error(field, detail, "limit_exceeded")],
    )


def check_map_limits(m: object, settings: Settings, *, where: str = "map.") -> None:
    """Raise LIMIT_EXCEEDED for a map over the service's size limits (grid cells, polygons,
    vertices); the other kinds' sizes are checked by their parsers before decoding."""
    if isinstance(m, GridMap | OccupancyGridMap):
        h, w = m.shape if isinstance(m, GridMap) else (m.info.height, m.info.width)
        if h * w > settings.max_grid_cells:
            member = "info" if isinstance(m, OccupancyGridMap) else "rows"
            member = "cells" if isinstance(m, GridMap) and m.rows is None else member
            raise limit_exceeded(
                f"{where}{member}",
                f"The grid has {h}x{w} = {h * w} cells; the limit is {settings.max_grid_cells} "
                "(PLANNER_MAX_GRID_CELLS).",
            )
    elif isinstance(m, PolygonMap):
        if len(m.obstacles) > settings.max_polygons:
            raise limit_exceeded(
                f"{where}obstacles",
                f"The map has {len(m.obstacles)} obstacle polygons; the limit is "
                f"{settings.max_polygons} (PLANNER_MAX_POLYGONS).",
            )
        for i, polygon in enumerate(m.obstacles):
            if len(polygon) > settings.max_vertices:
                raise limit_exceeded(
                    f"{where}obstacles.{i}",
                    f"Obstacle {i} has {len(polygon)} vertices; the limit is "
                    f"{settings.max_vertices} (PLANNER_MAX_VERTICES).",
                )


def check_limits(request: RequestBase, settings: Settings, *, time_cap_s: float) -> None:
    """Raise LIMIT_EXCEEDED for a request over one of the service's semantic limits."""
    check_map_limits(request.map, settings)
    ants = getattr(request.params, "ants", None)
    iterations = getattr(request.params, "iterations", None)
    if isinstance(ants, int) and isinstance(iterations, int):
        if ants * iterations > settings.max_ants_x_iterations:
            raise limit_exceeded(
                "params.ants",
                f"ants x iterations = {ants} x {iterations} = {ants * iterations}; the limit is "
                f"{settings.max_ants_x_iterations} (PLANNER_MAX_ANTS_X_ITERATIONS).",
            )
    if len(request.waypoints) > settings.max_waypoints:
        raise limit_exceeded(
            "waypoints",
            f"The request has {len(request.waypoints)} waypoints; the limit is "
            f"{settings.max_waypoints} (PLANNER_MAX_WAYPOINTS).",
        )
    if request.time_limit_s is not None and request.time_limit_s > time_cap_s:
        raise limit_exceeded(
            "time_limit_s",
            f"time_limit_s is {request.time_limit_s:g} s; the limit for this endpoint is "
            f"{time_cap_s:g} s.",
        )


def map_size(request: RequestBase) -> int:
    """Grid cells, polygon vertices or encoded characters of the request's map (how costly it
    is to build); 0 for a registered map (the worker has it built)."""
    m = request.map
    if isinstance(m, GridMap):
        h, w = m.shape
        return h * w
    if isinstance(m, PolygonMap):
        return sum(len(polygon) for polygon in m.obstacles)
    if isinstance(m, OccupancyGridMap):
        return len(m.data)
    if isinstance(m, MovingAiMap):
        return len(m.text)
    if isinstance(m, MapRef):
        return 0
    return len(m.image)


def map_env(m: MapSource, *, max_grid_cells: int | None = None) -> GridEnv | PolygonEnv:
    """The planners' environment of a map's content; raises ``InvalidInput`` naming the bad
    row, polygon, value or header (and ``LIMIT_EXCEEDED`` past ``max_grid_cells``)."""
    if isinstance(m, GridMap):
        if m.rows is not None:
            return GridEnv.from_rows(m.rows, m.resolution, m.origin)
        return GridEnv.from_cells(m.cells or [], m.resolution, m.origin)
    if isinstance(m, PolygonMap):
        return PolygonEnv.from_spec(m.obstacles, bounds=m.bounds)
    if isinstance(m, OccupancyGridMap):
        pose = m.info.origin
        q = pose.orientation
        yaw = quaternion_yaw(q.x, q.y, q.z, q.w, field="map.info.origin.orientation")
        return parse_occupancy_grid(
            m.data,
            width=m.info.width,
            height=m.info.height,
            resolution=m.info.resolution,
            origin=(pose.position.x, pose.position.y),
            yaw=yaw,
            occupied_threshold=m.occupied_threshold,
            unknown=m.unknown,
            max_cells=max_grid_cells,
        )
    if isinstance(m, MovingAiMap):
        return parse_movingai(
            m.text, resolution=m.resolution, origin=m.origin, max_cells=max_grid_cells
        )
    return parse_ros_map(
        m.yaml,
        m.image,
        occupied_threshold=m.occupied_threshold,
        unknown=m.unknown,
        max_cells=max_grid_cells,
    )


def to_problem(request: RequestBase, *, max_grid_cells: int | None = None) -> Problem:
    """Build the planners' problem; raises ``InvalidInput`` naming the bad row or polygon."""
    if isinstance(request.map, MapRef):
        raise TypeError("a registered map is resolved by service.maps, not built here")
    return Problem(
        map_env(request.map, max_grid_cells=max_grid_cells),
        (request.start[0], request.start[1]),
        (request.goal[0], request.goal[1]),
        robot_radius=request.robot_radius,
        motion=Motion(request.connectivity, request.allow_corner_cutting),
        raster_resolution=request.raster_resolution,
        refine=request.refine,
    )


def to_task(
    request: RequestBase,
    settings: Settings,
    *,
    time_cap_s: float,
    task_id: str | None = None,
    registered: RegisteredMap | None = None,
) -> Task:
    """Check limits, build the problem (or name the ``registered`` map the request's
    ``{"id": ...}`` resolved to) and package everything a worker needs."""
    check_limits(request, settings, time_cap_s=time_cap_s)
    problem: Problem | RegisteredProblem
    if registered is not None:
        problem = RegisteredProblem(
            registered.id,
            (request.start[0], request.start[1]),
            (request.goal[0], request.goal[1]),
            robot_radius=request.robot_radius,
            motion=Motion(request.connectivity, request.allow_corner_cutting),
            raster_resolution=request.raster_resolution,
            source=registered.source,
            cache_bytes=settings.map_cache_bytes,
            refine=request.refine,
        )
    else:
        problem = to_problem(request, max_grid_cells=settings.max_grid_cells)
    return Task(
        task_id=task_id or uuid.uuid4().hex,
        algorithm=request.algorithm,
        problem=problem,
        params=_params(request),
        seed=request.seed,
        time_limit_s=request.time_limit_s or time_cap_s,
        compare_optimal=request.compare_optimal,
        max_cells=settings.max_raster_cells,
        route=to_route(request, settings),
    )


def to_route(request: RequestBase, settings: Settings) -> Route:
    """The request's via points, goal tolerance, goal yaw and outputs."""
    return Route(
        waypoints=tuple(request.waypoints),
        goal_tolerance=request.goal_tolerance,
        goal_yaw=request.goal[2] if len(request.goal) > 2 else None,
        outputs=tuple(dict.fromkeys(request.output)),
        pose_spacing=request.pose_spacing,
        frame_id=request.frame_id,
        max_output_poses=settings.max_output_poses,
    )


def _params(request: RequestBase) -> dict[str, Any]:
    params = request.params.model_dump()
    if request.include_field and "include_field" in params:  # the top-level switch, for fdt*
        params["include_field"] = True
    return params


# -- results -------------------------------------------------------------------------------
def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def jsonable(value: Any) -> Any:
    """Plain JSON data from numpy arrays/scalars, dataclasses, enums, mappings and sequences."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return _finite_or_none(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            if np.isfinite(value).all():
                return value.tolist()
            return jsonable(value.tolist())  # floats one by one: NaN/inf → null
        if value.dtype.kind in "biu":
            return value.tolist()
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, Enum):
        return jsonable(value.value)
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in fields(value)}
    return str(value)


def result_to_wire(result: PlanResult, *, include_field: bool = False) -> dict[str, Any]:
    """The wire form of a ``PlanResult`` (matches ``schemas.results.PlanResultModel``)."""
    convergence = None
    if result.convergence is not None:
        c = result.convergence
        convergence = {
            "iteration": list(range(1, c.iterations + 1)),
            **{name: jsonable(np.asarray(getattr(c, name))) for name in CONVERGENCE_COLUMNS},
            "elapsed_ms": jsonable(np.asarray(c.elapsed_ms)),
        }
    raw = None
    if result.raw is not None:
        raw = {
            "path": jsonable(np.asarray(result.raw.path, dtype=float)),
            "length": jsonable(result.raw.length),
            "turns": int(result.raw.turns),
        }
    extras = result.extras or {}
    if not (include_field or result.params.get("include_field")):
        extras = {k: v for k, v in extras.items() if k not in FIELD_EXTRAS}
    return {
        "status": result.status.value,
        "path": None if result.path is None else jsonable(np.asarray(result.path, dtype=float)),
        "length": jsonable(result.length),
        "turns": jsonable(result.turns),
        "cells": None if result.cells is None else jsonable(np.asarray(result.cells)),
        "raw": raw,
        "stages": [
            {"name": s.name, "length": jsonable(s.length), "turns": int(s.turns)}
            for s in result.stages
        ],
        "convergence": convergence,
        "best_iteration": jsonable(result.best_iteration),
        "iterations": jsonable(result.iterations),
        "expanded": jsonable(result.expanded),
        "planning_time_ms": jsonable(result.planning_time_ms),
        "seed": jsonable(result.seed),
        "params": jsonable(result.params),
        "optimal": jsonable(result.optimal),
        "optimality_gap": jsonable(result.optimality_gap),
        "graph": jsonable(result.graph),
        "extras": jsonable(extras),
        "warnings": [str(w) for w in result.warnings],
        "message": result.message,
        "poses": None if result.poses is None else jsonable(result.poses),
        "legs": jsonable(result.legs),
        "goal_reached": result.goal_reached,
        "goal_distance": jsonable(result.goal_distance),
        "nav_path": result.nav_path,
        "vda5050": result.vda5050,
    }


# Members of a failed result carried by its problem+json (e.g. where the agent got stuck).
PROBLEM_MEMBERS = (
    "path",
    "length",
    "turns",
    "cells",
    "convergence",
    "iterations",
    "planning_time_ms",
    "seed",
    "params",
    "extras",
    "poses",
)


def failure_members(wire: dict[str, Any]) -> dict[str, Any]:
    """The non-empty result members a failure's problem document carries."""
    out = {"planner_status": wire["status"]}
    out.update({k: wire[k] for k in PROBLEM_MEMBERS if wire.get(k) not in (None, {}, [])})
    return out
