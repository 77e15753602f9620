"""The one way a problem gets planned: validate, convert, prove reachability, plan, measure.

Every caller (the service's workers, tests, benchmarks) goes through ``run`` so that start/goal
validation, robot-radius inflation, map-kind conversion, the reachability proof, endpoint
stitching, metrics and ``compare_optimal`` happen once, the same way, for every planner.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from planners import metrics
from planners.convert import grid_to_polygons, rasterise
from planners.grid import GridEnv
from planners.mapf import runner as mapf_runner
from planners.params import as_dict, build_params
from planners.polygons import PolygonEnv
from planners.problem import Budget, InvalidInput, PlanResult, Problem, Stage, Status, prepared
from planners.registry import REGISTRY, PlannerSpec
from planners.stages import refine_grid_path, vertex_cells

DEFAULT_RASTER_CELLS = 200  # cells along the longer side when no raster resolution is given


def spec_for(name: str) -> PlannerSpec:
    try:
        return REGISTRY[name]
    except KeyError:
        raise InvalidInput(
            f"Unknown algorithm {name!r}; available: {sorted(REGISTRY)}.",
            code="INVALID_PLANNER",
            field="algorithm",
        ) from None


def native_env(
    problem: Problem, kind: str, *, join_style: str = "round", max_cells: int | None = None
) -> GridEnv | PolygonEnv:
    """The problem's environment inflated by the robot radius, in the planner's map kind."""
    env = problem.env
    if isinstance(env, GridEnv):
        env = env.inflated(problem.robot_radius)
        return env if kind == "grid" else grid_to_polygons(env)
    env = env.inflated(problem.robot_radius, join_style=join_style)
    if kind == "grid":
        xmin, ymin, xmax, ymax = env.extent
        res = problem.raster_resolution or max(xmax - xmin, ymax - ymin) / DEFAULT_RASTER_CELLS
        return rasterise(env, res, max_cells=max_cells)
    return env


def planning_kind(spec: PlannerSpec, given_kind: str) -> str:
    """The map kind ``spec`` plans a map of ``given_kind`` in: its own, or a grid as it is when
    the planner plans grids too (``plans_grids``)."""
    return given_kind if spec.plans_grids and given_kind == "grid" else spec.kind


def endpoint_status(env: GridEnv | PolygonEnv, problem: Problem) -> Status | None:
    """Outside/occupied checks for start then goal; None when both are valid."""
    checks = (
        (problem.start, Status.START_OUTSIDE_MAP, Status.START_OCCUPIED),
        (problem.goal, Status.GOAL_OUTSIDE_MAP, Status.GOAL_OCCUPIED),
    )
    for point, outside, occupied in checks:
        if not env.contains(point):
            return outside
        if isinstance(env, GridEnv):
            cell = env.cell_of(point)
            if cell is None or env.blocked[cell]:
                return occupied
        elif env.occupied(point):
            return occupied
    return None


def reachable(env: GridEnv | PolygonEnv, problem: Problem) -> bool:
    """Proof of connectivity between start and goal (components of free space)."""
    if isinstance(env, GridEnv):
        labels = prepared(problem, ("components",), lambda: env.components(problem.motion))
        a, b = env.cell_of(problem.start), env.cell_of(problem.goal)
        return a is not None and b is not None and labels[a] != 0 and labels[a] == labels[b]
    if len(env.components[0]) == 1:
        return True
    return bool(env.component_labels(problem.start) & env.component_labels(problem.goal))


def stitch(
    path: np.ndarray, problem: Problem, env: GridEnv | None = None, *, reached: bool = True
) -> np.ndarray:
    """Make a grid path (cell centres) start at the exact start and, when it ``reached`` the
    goal cell, end at the exact goal (a partial trajectory, e.g. LOCAL_MINIMUM, keeps its end).

    With ``env``, the path also never steps back to a cell centre that the next vertex is
    visible past: the first (last) centre is dropped when the start (goal) sees the vertex
    after (before) it under the shared line-of-sight rule. Without it (the ``raw`` lattice
    path) the centres stay. Endpoints are compared exactly: a tolerance here would be relative
    to the coordinates' magnitude, which at UTM-like origins is metres.
    """
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    start = np.array(problem.start[:2], dtype=float)
    goal = np.array(problem.goal[:2], dtype=float)
    if len(pts) == 0 or not np.array_equal(pts[0], start):
        pts = _trim_front(np.vstack([start, pts]), env)
    if reached and not np.array_equal(pts[-1], goal):
        pts = _trim_front(np.vstack([pts, goal])[::-1], env)[::-1]
    if len(pts) == 1:  # start == goal exactly: the two-point path of length 0
        pts = np.vstack([pts, pts])
    return np.ascontiguousarray(pts)


def _trim_front(pts: np.ndarray, env: GridEnv | None) -> np.ndarray:
    """Drop the centre after ``pts[0]`` when ``pts[0]`` sees the vertex after it; then keep
    dropping while the path would step backwards (an obtuse turn) to a vertex seen past."""
    if env is None:
        return pts
    first = True
    while len(pts) >= 3 and env.segment_free(pts[0], pts[2]):
        backwards = float(np.dot(pts[1] - pts[0], pts[2] - pts[1])) <= 0.0
        if not (first or backwards):
            break
        pts = np.delete(pts, 1, axis=0)
        first = False
    return pts


def trivial(env: GridEnv | PolygonEnv, problem: Problem) -> PlanResult | None:
    """start == goal, or both in one grid cell with line of sight: the two-point path, without
    asking the planner (a colony or a tree has nothing to decide there)."""
    start, goal = problem.start[:2], problem.goal[:2]
    same = tuple(start) == tuple(goal)
    if not same and isinstance(env, GridEnv):
        same = env.cell_of(start) == env.cell_of(goal) and env.segment_free(start, goal)
    if not same:
        return None
    path = np.array([start, goal], dtype=float)
    cell = env.cell_of(start) if isinstance(env, GridEnv) else None
    cells = None if cell is None else np.array([cell])
    return PlanResult(Status.SOLVED, path=path, cells=cells, expanded=0)


def localised(problem: Problem) -> tuple[Problem, np.ndarray | None]:
    """A grid problem moved to origin (0, 0), and the offset to move its answer back.

    Planners and collision checks then work at the precision of the map (its cells), not of
    the coordinates: at a UTM-like origin (5e6 m) a float64 coordinate is only good to 1e-9 m,
    which is 2e-8 cells at 5 cm and turns a path along a corner into a collision."""
    env = problem.env
    if not isinstance(env, GridEnv) or env.origin == (0.0, 0.0):
        return problem, None
    ox, oy = env.origin
    start = (problem.start[0] - ox, problem.start[1] - oy)
    goal = (problem.goal[0] - ox, problem.goal[1] - oy)
    local = replace(problem, env=replace(env, origin=(0.0, 0.0)), start=start, goal=goal)
    return local, np.array([ox, oy])


def to_world(result: PlanResult, problem: Problem, offset: np.ndarray | None) -> PlanResult:
    """Move a localised result back; its ends are the request's points, bit for bit."""
    if offset is None:
        return result
    start, goal = np.array(problem.start[:2], float), np.array(problem.goal[:2], float)
    for holder in (result, result.raw, *result.stages):
        if holder is None or holder.path is None:
            continue
        path = np.asarray(holder.path, dtype=float) + offset
        path[0] = start
        if result.status is Status.SOLVED:
            path[-1] = goal
        holder.path = path
    return result


def run(
    name: str,
    problem: Problem,
    params: dict[str, Any] | None = None,
    *,
    seed: int | None = None,
    budget: Budget | None = None,
    compare_optimal: bool = False,
    max_cells: int | None = None,
) -> PlanResult:
    """Plan ``problem`` with the registered planner ``name``; see the module docstring."""
    local, offset = localised(problem)
    result = _run_local(name, local, params, seed, budget, compare_optimal, max_cells)
    return to_world(result, problem, offset)


def _run_local(
    name: str,
    problem: Problem,
    params: dict[str, Any] | None,
    seed: int | None,
    budget: Budget | None,
    compare_optimal: bool,
    max_cells: int | None,
) -> PlanResult:
    t0 = time.perf_counter()
    spec = spec_for(name)
    built: Any = build_params(spec.params, params)
    budget = budget or Budget()
    if seed is None:
        seed = int(np.random.default_rng().integers(0, 2**63 - 1))
    rng = np.random.Generator(np.random.PCG64(seed))

    def finish(result: PlanResult) -> PlanResult:
        result.seed = seed
        result.params = as_dict(built)
        result.planning_time_ms = (time.perf_counter() - t0) * 1000.0
        return result

    # Endpoints are judged on the map as given (inflated), then on the planner's own kind.
    # On a registered map every derived environment is cached under how it was derived.
    given_kind = "grid" if isinstance(problem.env, GridEnv) else "polygons"
    given_key = ("native", given_kind, problem.robot_radius, spec.join_style)
    given = prepared(
        problem, given_key, lambda: native_env(problem, given_kind, join_style=spec.join_style)
    )
    env_key: tuple[Any, ...] = given_key
    status = endpoint_status(given, problem)
    kind = planning_kind(spec, given_kind)
    if status is None:
        if kind != given_kind:
            res = problem.raster_resolution
            env_key = ("native", spec.kind, problem.robot_radius, spec.join_style, res, max_cells)
        env = (
            given
            if kind == given_kind
            else prepared(
                problem,
                env_key,
                lambda: native_env(
                    problem, spec.kind, join_style=spec.join_style, max_cells=max_cells
                ),
            )
        )
        status = endpoint_status(env, problem)
        if status is not None and env is not given:
            status_msg = "after rasterisation; try a finer raster_resolution"
            return finish(PlanResult(status, message=f"{status.value} {status_msg}"))
    if status is not None:
        return finish(PlanResult(status))
    scoped = None if problem.prepared is None else problem.prepared.scoped(*env_key)
    native = replace(problem, env=env, robot_radius=0.0, prepared=scoped)
    unconnected = PlanResult(Status.NO_VALID_PATH, message="start and goal are not connected")
    # A complete search proves (dis)connection itself; the separate proof (a labelling of the
    # whole free space) would cost up to a third of its time on a 1000x1000 grid.
    proved_by_search = spec.complete and isinstance(env, GridEnv)
    if not proved_by_search and not reachable(env, native):
        return finish(unconnected)
    stop = budget.exhausted()
    if stop is not None:
        return finish(PlanResult(stop))

    result = trivial(env, problem) or spec.plan(native, built, rng=rng, budget=budget)
    if proved_by_search and result.path is None and result.status is not Status.NO_VALID_PATH:
        if not reachable(env, native):  # cut short (e.g. TIMEOUT) on an unconnected map
            return finish(unconnected)

    if result.path is not None:
        path = np.asarray(result.path, dtype=float)
        if isinstance(env, GridEnv):
            path = stitch(path, problem, env, reached=result.status is Status.SOLVED)
        if not given.path_free(path) or (env is not given and not env.path_free(path)):
            raise RuntimeError(f"planner {name!r} returned a colliding path")  # a bug, never hide
        result.path = path
        if result.raw is not None and isinstance(env, GridEnv):
            result.raw.path = stitch(result.raw.path, problem)
        if result.raw is not None:
            result.raw.length = metrics.length(result.raw.path)
            result.raw.turns = metrics.turns(result.raw.path)
        settle_stages(result, spec, env, problem)
        if problem.refine and result.status is Status.SOLVED and result.stages[-1].name != "refine":
            refine_stage(result, env, given, budget)
        result.length = metrics.length(result.path)
        result.turns = metrics.turns(result.path)
    if result.convergence is not None:
        settle_convergence(result)
    if compare_optimal and result.length is not None:
        any_angle = spec.any_angle or spec.kind != "grid" or problem.refine
        try:
            optimum = optimal_length(problem, any_angle=any_angle, budget=budget.remainder())
        except Exception as exc:  # the reference failing must not cost the good answer
            optimum = None
            result.warnings.append(f"optimum not computed: the reference planner failed ({exc})")
        if optimum is not None:
            result.optimal = optimum
            result.optimality_gap = metrics.optimality_gap(result.length, optimum)
        elif not any(w.startswith("optimum not computed") for w in result.warnings):
            result.warnings.append("optimum not computed within the time limit")
    result.warnings.extend(quality_warnings(result, spec, problem))
    return finish(result)


def first_stage_name(spec: PlannerSpec) -> str:
    """What a planner's own path is called: a colony's ``walk``, a reactive agent's
    ``trajectory``, a search's ``search``."""
    if spec.reactive:
        return "trajectory"
    return "walk" if spec.stochastic else "search"


def settle_stages(
    result: PlanResult, spec: PlannerSpec, env: GridEnv | PolygonEnv, problem: Problem
) -> None:
    """Complete ``result.stages`` and measure every stage on its final (stitched) path.

    A planner that did not list its stages gets ``[search|walk|trajectory]`` – or, when it
    reports a ``raw`` path, ``[walk, smooth]``. Grid stages get the exact endpoints like the
    path; the last stage is the result's path."""
    assert result.path is not None
    if not result.stages:
        if result.raw is not None:
            result.stages = [
                Stage(first_stage_name(spec), result.raw.path),
                Stage("smooth", result.path),
            ]
        else:
            result.stages = [Stage(first_stage_name(spec), result.path)]
    reached = result.status is Status.SOLVED
    for stage in result.stages[:-1]:
        if isinstance(env, GridEnv):
            stage.path = stitch(stage.path, problem, reached=reached)
    result.stages[-1].path = result.path
    for stage in result.stages:
        stage.length = metrics.length(stage.path)
        stage.turns = metrics.turns(stage.path)


def refine_stage(
    result: PlanResult, env: GridEnv | PolygonEnv, given: GridEnv | PolygonEnv, budget: Budget
) -> None:
    """The request-level ``refine`` stage for a planner that did not run it itself."""
    assert result.path is not None
    if isinstance(env, GridEnv):
        path = refine_grid_path(env, result.path, stop=budget.should_stop)
    else:
        workspace = env

        def visible(a: Any, b: Any) -> bool:
            return workspace.segment_free((a[0], a[1]), (b[0], b[1]))

        path = metrics.refine(result.path, visible, tol=metrics.REFINE_TOL * env.scale)
    if not given.path_free(path) or (env is not given and not env.path_free(path)):
        raise RuntimeError("refine returned a colliding path")  # a bug, never hide
    result.path = path
    if isinstance(env, GridEnv):
        result.cells = vertex_cells(env, path)
    result.stages.append(Stage("refine", path, metrics.length(path), metrics.turns(path)))


def settle_convergence(result: PlanResult) -> None:
    """``iterations``/``best_iteration`` from the history, with ``best_length`` measuring the
    same path as ``length`` (ALGORITHMS.md §0, issue 9).

    A planner that reports only one series (its walks) gets it as ``best_walk_length``; when
    a stage after the walk then changed the path, ``best_length`` is known only for the walk
    that became the answer: null before the iteration that found it, ``length`` from there.
    From ``best_iteration`` on, ``best_length`` is the answer itself, measured with the exact
    endpoints."""
    c = result.convergence
    assert c is not None
    result.iterations = c.iterations
    tracked = bool(np.isfinite(c.best_walk_length).any())
    if not tracked:
        c.best_walk_length[:] = c.best_length
        if len(result.stages) > 1 and result.length is not None:
            walk_best = c.best_iteration()
            c.best_length[:] = np.nan
            if walk_best is not None:
                c.best_length[walk_best - 1 :] = result.length
    result.best_iteration = c.best_iteration()
    if result.best_iteration is not None and result.length is not None and result.solved:
        c.best_length[result.best_iteration - 1 :] = result.length


GAP_WARNING = 0.5  # compare_optimal: warn when the path is more than 50 % over the optimum
DETOUR_WARNING = 5.0  # reactive planners: warn when the path is over 5x the straight line


def quality_warnings(result: PlanResult, spec: PlannerSpec, problem: Problem) -> list[str]:
    """Warnings a client must not miss: a long path reported as SOLVED (issue 9)."""
    out: list[str] = []
    if not result.solved or result.length is None:
        return out
    if result.optimality_gap is not None and result.optimality_gap > GAP_WARNING:
        out.append(
            f"path is {100 * result.optimality_gap:.0f} % longer than the optimum "
            f"({result.length:.6g} m vs {result.optimal:.6g} m)"
        )
    if spec.reactive:
        straight = float(np.hypot(*np.subtract(problem.goal, problem.start)))
        if straight > 0 and result.length > DETOUR_WARNING * straight:
            out.append(
                f"path is {result.length / straight:.1f}x the straight-line distance "
                f"({result.length:.6g} m vs {straight:.6g} m): the reactive planner wandered"
            )
    return out


def optimal_length(
    problem: Problem, *, any_angle: bool, budget: Budget | None = None
) -> float | None:
    """A* length (grid paths) or visibility-graph length (any-angle and polygon paths), within
    ``budget`` (the rest of the request's time); None when it could not be computed."""
    reference = "visibility_graph" if any_angle else "astar"
    if reference not in REGISTRY:
        return None
    result = run(reference, replace(problem, refine=False), seed=0, budget=budget)
    return result.length if result.status is Status.SOLVED else None


def warm_up() -> None:
    """Run every planner once on tiny maps so numba's compiled code is loaded (pool initializer)."""
    grid = GridEnv.from_rows(["....", ".##.", "....", "...."])
    polygons = PolygonEnv.from_spec(
        [[[1.5, 1.5], [2.5, 1.5], [2.5, 2.5], [1.5, 2.5]]], bounds=[0, 0, 4, 4]
    )
    for name in REGISTRY:
        for env in (grid, polygons):
            problem = Problem(env, (0.5, 0.5), (3.5, 3.5), raster_resolution=0.5)
            params = dict(REGISTRY[name].warm_params)
            run(name, problem, params, seed=0, budget=Budget(30.0))
    mapf_runner.warm_up()
    from planners.fleet import matrix  # imports this module: loaded here, not at import time

    matrix.warm_up()
