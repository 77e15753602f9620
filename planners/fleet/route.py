"""A route: start, via points, a goal that may be given with a tolerance, and the poses and
wire outputs of the path. ``plan_route`` wraps ``planners.runner.run``; with no via points and
no tolerance it is exactly one ``run`` plus the poses.

- Via points: one leg per consecutive pair, every leg planned with the same planner, params and
  budget (leg ``k`` with seed ``seed + k``); the path is the legs joined at the via points.
  Every via point is checked before any planning; a failure names the via point's index.
- Goal tolerance: an occupied goal, or one the last leg's start cannot reach, is replaced by
  the nearest reachable free point within ``goal_tolerance`` (``planners.fleet.goals``),
  searched on the map the planner works on; beyond it the plain result (GOAL_OCCUPIED,
  NO_VALID_PATH) stands, with the nearest distance in its message.
- Poses (``planners.fleet.poses``) on every result with a path; ``nav_path`` and ``vda5050``
  when asked for, at ``pose_spacing`` (default: the map's resolution; on polygon maps the
  ``raster_resolution``, else the rasterisation default of the longer side / 200).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from planners import metrics
from planners.fleet import goals, poses
from planners.grid import GridEnv
from planners.problem import Budget, PlanResult, Problem, Status, prepared
from planners.runner import (
    DEFAULT_RASTER_CELLS,
    endpoint_status,
    native_env,
    planning_kind,
    reachable,
    run,
    spec_for,
)

OUTPUTS = ("nav_path", "vda5050")
SEED_MODULUS = 2**63


@dataclass(frozen=True)
class Route:
    """What a request adds to its problem: via points, goal tolerance, yaws and outputs."""

    waypoints: tuple[tuple[float, float], ...] = ()
    goal_tolerance: float = 0.0
    goal_yaw: float | None = None
    outputs: tuple[str, ...] = ()
    pose_spacing: float | None = None
    frame_id: str = "map"
    max_output_poses: int = 100_000


def plan_route(
    name: str,
    problem: Problem,
    params: dict[str, Any] | None = None,
    *,
    route: Route | None = None,
    seed: int | None = None,
    budget: Budget | None = None,
    compare_optimal: bool = False,
    max_cells: int | None = None,
) -> PlanResult:
    """Plan ``problem`` along ``route`` with the planner ``name`` (see the module docstring)."""
    t0 = time.perf_counter()
    route = route or Route()
    budget = budget or Budget()
    if seed is None:
        seed = int(np.random.default_rng().integers(0, SEED_MODULUS - 1))
    options: dict[str, Any] = {"seed": seed, "budget": budget, "max_cells": max_cells}
    options["compare_optimal"] = compare_optimal
    if not route.waypoints and route.goal_tolerance <= 0:
        result = run(name, problem, params, **options)
        if result.solved:
            result = _joined([result], seed)
            result.goal_reached, result.goal_distance = True, 0.0
    else:
        result = _plan_legs(name, problem, params, route, options)
        result.planning_time_ms = (time.perf_counter() - t0) * 1000.0
    if result.path is not None:
        result.poses = poses.poses(result.path, route.goal_yaw)
        if result.solved:
            _add_outputs(result, problem, route)
    return result


def _plan_legs(
    name: str,
    problem: Problem,
    params: dict[str, Any] | None,
    route: Route,
    options: dict[str, Any],
) -> PlanResult:
    spec = spec_for(name)
    given_kind = "grid" if isinstance(problem.env, GridEnv) else "polygons"
    # Inflate once for every leg; with robot_radius 0 the runner inflates nothing again.
    key = ("native", given_kind, problem.robot_radius, spec.join_style)  # as the runner's
    given = prepared(
        problem, key, lambda: native_env(problem, given_kind, join_style=spec.join_style)
    )
    scoped = None if problem.prepared is None else problem.prepared.scoped(*key)
    base = replace(problem, env=given, robot_radius=0.0, prepared=scoped)
    points = [problem.start, *route.waypoints, problem.goal]
    for k, point in enumerate(route.waypoints):
        status = endpoint_status(given, replace(base, goal=point))
        if status is not None and status.value.startswith("GOAL"):
            where = "outside the map" if status is Status.GOAL_OUTSIDE_MAP else "in an obstacle"
            message = f"Waypoint {k} [{point[0]:g}, {point[1]:g}] is {where}."
            return PlanResult(status, message=message, extras={"waypoint": k})
    goal_distance = 0.0
    if route.goal_tolerance > 0:
        kind = planning_kind(spec, given_kind)
        snapped = _snap(kind, given_kind, base, points[-2], route, options["max_cells"])
        if isinstance(snapped, PlanResult):
            return snapped
        if snapped is not None:
            points[-1], goal_distance = snapped
    legs: list[PlanResult] = []
    seed = options["seed"]
    for k in range(len(points) - 1):
        leg_problem = replace(base, start=points[k], goal=points[k + 1])
        leg_options = {**options, "seed": (seed + k) % SEED_MODULUS}
        leg = run(name, leg_problem, params, **leg_options)
        if not leg.solved:
            return _failed_leg(leg, legs, k, len(route.waypoints), seed)
        legs.append(leg)
    result = _joined(legs, seed)
    result.goal_reached = goal_distance == 0.0
    result.goal_distance = goal_distance
    if goal_distance > 0:
        goal = problem.goal
        result.warnings.append(
            f"goal [{goal[0]:g}, {goal[1]:g}] replaced by the nearest reachable free point, "
            f"{goal_distance:.6g} m away (goal_tolerance {route.goal_tolerance:g} m)"
        )
    return result


def _snap(
    kind: str,
    given_kind: str,
    base: Problem,
    last_start: tuple[float, float],
    route: Route,
    max_cells: int | None,
) -> tuple[tuple[float, float], float] | PlanResult | None:
    """The replacement goal and its distance; None when the goal stands as it is; a failed
    result when the goal is hopeless (outside the map, nothing within the tolerance)."""
    env = base.env if kind == given_kind else native_env(base, kind, max_cells=max_cells)
    # a converted env is not the one base's prepared structures were derived for
    leg = replace(
        base, env=env, start=last_start, prepared=base.prepared if env is base.env else None
    )
    status = endpoint_status(env, leg)
    if status is not None and status is not Status.GOAL_OCCUPIED:
        return None  # start problems and a goal outside the map: the runner answers them
    if status is None and reachable(env, leg):
        return None
    found = goals.snap_goal(env, last_start, base.goal, route.goal_tolerance, motion=base.motion)
    if found is not None:
        return found
    nearest = goals.nearest_distance(env, last_start, base.goal, motion=base.motion)
    code = status or Status.NO_VALID_PATH
    what = "is inside an obstacle" if code is Status.GOAL_OCCUPIED else "cannot be reached"
    near = "none" if nearest is None else f"the nearest is {nearest:.6g} m away"
    message = (
        f"The goal {what} and no reachable free point lies within goal_tolerance "
        f"{route.goal_tolerance:g} m ({near})."
    )
    return PlanResult(code, message=message)


def _failed_leg(
    leg: PlanResult, done: list[PlanResult], k: int, waypoints: int, seed: int
) -> PlanResult:
    """Leg ``k``'s failure, its message naming the leg's ends; a partial path is prefixed by
    the legs before it."""
    origin = "start" if k == 0 else f"waypoint {k - 1}"
    end = "goal" if k == waypoints else f"waypoint {k}"
    leg.message = f"Leg {k} ({origin} -> {end}): {leg.message or leg.status.value}"
    leg.extras = {**leg.extras, "leg": k}
    if k < waypoints:
        leg.extras["waypoint"] = k
    if leg.path is not None and done:
        before = _joined(done, seed).path
        assert before is not None
        leg.path = np.vstack([before, np.asarray(leg.path, dtype=float)[1:]])
        leg.length, leg.turns = metrics.length(leg.path), metrics.turns(leg.path)
    leg.seed = seed
    return leg


def _joined(legs: list[PlanResult], seed: int) -> PlanResult:
    """One result from consecutive solved legs (see the module docstring)."""
    first = legs[0]
    if len(legs) == 1:
        result = first
    else:
        path = _concat([leg.path for leg in legs])
        result = PlanResult(Status.SOLVED, path=path, params=first.params)
        result.length, result.turns = metrics.length(path), metrics.turns(path)
        if all(leg.cells is not None for leg in legs):
            result.cells = _concat([leg.cells for leg in legs], drop_equal=True)
        result.expanded = _total([leg.expanded for leg in legs])
        result.iterations = _total([leg.iterations for leg in legs])
        optima = [leg.optimal for leg in legs]
        if all(o is not None for o in optima):
            result.optimal = float(sum(o for o in optima if o is not None))
            result.optimality_gap = metrics.optimality_gap(result.length, result.optimal)
        for k, leg in enumerate(legs):
            result.warnings.extend(f"leg {k}: {w}" for w in leg.warnings)
    result.seed = seed
    result.legs = [
        {
            "start": [float(v) for v in np.asarray(leg.path)[0]],
            "goal": [float(v) for v in np.asarray(leg.path)[-1]],
            "length": leg.length,
            "turns": leg.turns,
        }
        for leg in legs
    ]
    return result


def _concat(parts: list[Any], *, drop_equal: bool = False) -> np.ndarray:
    """Join consecutive polylines at their shared junction point (kept once); with
    ``drop_equal`` only where the next part starts where the last one ended."""
    arrays = [np.asarray(p) for p in parts]
    out = [arrays[0]]
    for a in arrays[1:]:
        shared = not drop_equal or np.array_equal(out[-1][-1], a[0])
        out.append(a[1:] if shared else a)
    return np.vstack(out)


def _total(values: list[int | None]) -> int | None:
    return None if any(v is None for v in values) else int(sum(v for v in values if v is not None))


def _add_outputs(result: PlanResult, problem: Problem, route: Route) -> None:
    if not route.outputs or result.poses is None:
        return
    spacing = route.pose_spacing or default_pose_spacing(problem)
    if "nav_path" in route.outputs:
        dense = poses.densify(result.poses, spacing, max_poses=route.max_output_poses)
        result.nav_path = poses.nav_path(dense, frame_id=route.frame_id)
    if "vda5050" in route.outputs:
        result.vda5050 = poses.vda5050(result.poses, map_id=route.frame_id)


def default_pose_spacing(problem: Problem) -> float:
    """The map's resolution (a polygon map's raster resolution or its rasterisation default)."""
    env = problem.env
    if isinstance(env, GridEnv):
        return env.resolution
    xmin, ymin, xmax, ymax = env.extent
    return problem.raster_resolution or max(xmax - xmin, ymax - ymin) / DEFAULT_RASTER_CELLS
