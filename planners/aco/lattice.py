"""Grid maps as colony graphs, and colony runs back to grid results (shared by the variants).

Nodes are the free cells in row-major order; neighbour slots follow ``motion_offsets``
(orthogonal first, then diagonal) and honour the motion model of ALGORITHMS.md §0 (no corner
cutting unless allowed, and never a squeeze between two blocked cells). Post-processing
(``finisher``: secondary optimisation ``metrics.smooth`` as ``stages.smooth_grid``, optional
``refine``) uses the grid's own line of sight; the colony loop runs it on each iteration's
``candidates`` shortest new walks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners import metrics
from planners.aco.core import (
    DEPOSITS,
    ColonyGraph,
    ColonyRules,
    ColonyRun,
    FinishRule,
    Learning,
    run_colony,
)
from planners.grid import GridEnv, motion_offsets
from planners.params import param
from planners.problem import (
    Budget,
    Convergence,
    Motion,
    PlanResult,
    Problem,
    RawPath,
    Stage,
    Status,
)
from planners.stages import refine_grid_path, smooth_grid, vertex_cells


def candidates_param(default: int) -> int:
    """The ``candidates`` field (shared doc and bounds; each colony picks its default)."""
    out: int = param(
        default,
        doc="How many of each iteration's shortest distinct walks go through the final stage "
        "(smoothing, refine); the iteration-best deposit goes to the one whose final stage is "
        "shortest, so the colony learns what it returns (our extension; 1 = only the shortest "
        "walk, as in the seeds; measured in docs/algorithms.md).",
        ge=1,
        le=50,
    )
    return out


def tau_ratio_param(default: float) -> float:
    """The ``tau_ratio`` field (shared doc and bounds; each colony picks its default)."""
    out: float = param(
        default, doc="τ_min / τ_max of the MAX-MIN bounds (deposit 'mmas').", gt=0.0, le=1.0
    )
    return out


@dataclass(frozen=True)
class GridColonyParams:
    """The learning options both grid colonies (``aco``, ``aco_hybrid``) share, declared once;
    each planner's params class extends it (our extensions of issue 9, each with the seed's
    reading as an option). The colony size (``ants`` … ``evaporation``) is declared by each
    subclass with its seed's defaults and docs."""

    ants: int
    iterations: int
    alpha: float
    evaporation: float
    pheromone: str = param(
        "edge",
        doc="Where pheromone lives: 'cell' (τ of a grid cell, as seeds 002 and 004 store it; "
        "the paper option) or 'edge' (per directed move; our default: per-cell τ carries no "
        "direction, so ants cannot learn the way out of a pocket).",
        choices=("cell", "edge"),
    )
    deposit: str = param(
        "mmas",
        doc="Who deposits Δτ (our extension; 'paper' = the seed: every arriving ant): "
        "'iteration_best', 'best_so_far' or 'mmas' (MAX-MIN: iteration-best, every 5th "
        "iteration the best-so-far walk, τ within [tau_ratio·τ_max, τ_max] with τ_max = "
        "Δτ_best/evaporation; a negative Δτ adds nothing; aco_hybrid's tau_min/tau_max then "
        "do not apply).",
        choices=DEPOSITS,
    )
    tau_ratio: float = tau_ratio_param(0.001)
    restart_after: int = param(
        0,
        doc="Reset the pheromone after this many iterations without a shorter walk (our "
        "extension; 0 = never, as in the seeds).",
        ge=0,
        le=10000,
    )
    dead_end: str = param(
        "backtrack",
        doc="An ant with no allowed neighbour: 'discard' it for the iteration (the paper "
        "option; the seeds do not say) or 'backtrack' (step back, the dead end stays tabu).",
        choices=("backtrack", "discard"),
    )
    candidates: int = candidates_param(1)


def learning(params: GridColonyParams) -> Learning:
    """The ``Learning`` of a grid colony's params."""
    return Learning(
        deposit=params.deposit,
        adaptive_bounds=params.deposit == "mmas",
        tau_ratio=params.tau_ratio,
        restart_after=params.restart_after,
        backtrack=params.dead_end == "backtrack",
        finish_top=params.candidates,
        learn_final=True,
    )


def plan_colony(
    problem: Problem,
    params: GridColonyParams,
    rules: Callable[[Lattice], ColonyRules],
    *,
    smooth: bool,
    refine: bool,
    rng: np.random.Generator,
    budget: Budget,
) -> PlanResult:
    """Run a grid colony on ``problem``: its lattice, ``rules(lattice)``, ``run_colony`` with
    the ``finisher`` of ``smooth``/``refine``, and the grid result."""
    lat = lattice(problem)
    if lat.graph.start == lat.graph.goal:
        return trivial_result(lat)
    run = run_colony(
        lat.graph,
        rules(lat),
        ants=params.ants,
        iterations=params.iterations,
        alpha=params.alpha,
        evaporation=params.evaporation,
        rng=rng,
        budget=budget,
        learning=learning(params),
        finish=finisher(lat, smooth=smooth, refine=refine, stop=budget.should_stop),
    )
    return grid_result(lat, run, iterations=params.iterations)


@dataclass(frozen=True)
class Lattice:
    """A grid's free cells as a ``ColonyGraph`` plus what maps nodes back to the grid."""

    env: GridEnv
    graph: ColonyGraph
    cells: np.ndarray  # (n, 2) row, col of each node
    offsets: np.ndarray  # (K, 2) drow, dcol of each slot
    motion: Motion  # the motion model the slots follow

    def goal_distance(self) -> np.ndarray:
        """Euclidean distance (metres) of every node's centre to the goal cell's centre."""
        d = self.cells - self.cells[self.graph.goal]
        return np.asarray(np.hypot(d[:, 0], d[:, 1]) * self.env.resolution)

    def targets(self) -> np.ndarray:
        """``(n, K)`` node reached through each slot, clipped to 0 where there is none (use
        with ``graph.neighbours >= 0``)."""
        return np.asarray(np.maximum(self.graph.neighbours, 0))


def detour_heuristic(lat: Lattice, beta: float) -> np.ndarray:
    """``(n, K)`` ``exp(−β·(c_ij + h_j − h_i)/r)``, h the octile (4-connected: Manhattan)
    distance to the goal: 1 on every move of a shortest path in open space, ``e^{−β}`` for a
    step sideways; 0 where there is no move."""
    d = np.abs(lat.cells - lat.cells[lat.graph.goal]).astype(float)
    lo, hi = d.min(axis=1), d.max(axis=1)
    diagonal = bool((lat.offsets != 0).all(axis=1).any())
    h = (hi + (np.sqrt(2) - 1) * lo) if diagonal else (hi + lo)
    step = lat.graph.edge_length / lat.env.resolution
    detour = step + h[lat.targets()] - h[:, None]
    return np.where(lat.graph.neighbours >= 0, np.exp(-beta * np.maximum(detour, 0.0)), 0.0)


def lattice(problem: Problem) -> Lattice:
    """The colony graph of ``problem``'s (native, inflated) grid and its start/goal cells."""
    env = problem.env
    assert isinstance(env, GridEnv)
    return grid_lattice(env, problem.motion, _cell(env, problem.start), _cell(env, problem.goal))


def grid_lattice(
    env: GridEnv, motion: Motion, start: tuple[int, int], goal: tuple[int, int]
) -> Lattice:
    free = ~env.blocked
    h, w = free.shape
    index = np.full((h, w), -1, dtype=np.int64)
    cells = np.argwhere(free)
    index[free] = np.arange(len(cells))
    offsets = motion_offsets(motion)
    # Strategy: one (n, K) array of target rows/cols; pad the grid by one blocked ring so every
    # lookup is in range and the border needs no special case.
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    tr = cells[:, :1] + offsets[:, 0]
    tc = cells[:, 1:] + offsets[:, 1]
    ok = padded[tr + 1, tc + 1]
    # A diagonal needs both side cells free; with corner cutting one (never between two blocked
    # cells touching at a corner: the line-of-sight rule forbids it).
    diagonal = (offsets[:, 0] != 0) & (offsets[:, 1] != 0)
    side_a = padded[tr + 1, cells[:, 1:] + 1]
    side_b = padded[cells[:, :1] + 1, tc + 1]
    sides = (side_a | side_b) if motion.allow_corner_cutting else (side_a & side_b)
    ok &= ~diagonal | sides
    neighbours = np.where(ok, index[np.clip(tr, 0, h - 1), np.clip(tc, 0, w - 1)], -1)
    step = np.hypot(offsets[:, 0], offsets[:, 1]) * env.resolution
    edge_length = np.broadcast_to(step, neighbours.shape).copy()
    graph = ColonyGraph(neighbours, edge_length, int(index[start]), int(index[goal]))
    return Lattice(env, graph, cells, offsets, motion)


def _cell(env: GridEnv, point: tuple[float, float]) -> tuple[int, int]:
    cell = env.cell_of(point)
    assert cell is not None  # the runner validated start and goal
    return cell


def finisher(
    lat: Lattice, *, smooth: bool, refine: bool, stop: Callable[[], bool] | None = None
) -> FinishRule:
    """The colony's post-processing of a walk: its cell centres (stage ``walk``), with
    ``smooth`` the printed secondary optimisation (``smooth``), with ``refine`` string pulling
    (``refine``). Returns the last stage's length and the stages.

    String pulling costs 10–100× a smoothing pass, so with ``refine`` it runs only on a walk
    whose stage before it is the shortest so far; any other walk is not a candidate (length
    ``inf``). The answer is therefore always refined, and the history measures it."""
    best_before = [np.inf]

    def finish(walk: np.ndarray) -> tuple[float, list[Stage]]:
        path = lat.env.cell_centers(lat.cells[walk])
        stages = [Stage("walk", path)]
        if smooth:
            path = smooth_grid(lat.env, path)  # metrics.smooth, compiled
            stages.append(Stage("smooth", path))
        if refine:
            before = metrics.length(path)
            if before >= best_before[0] - 1e-12:
                return np.inf, stages
            best_before[0] = before
            path = refine_grid_path(lat.env, path, stop=stop)
            stages.append(Stage("refine", path))
        return metrics.length(path), stages

    return finish


def grid_result(lat: Lattice, run: ColonyRun, *, iterations: int) -> PlanResult:
    """The ``PlanResult`` of a colony run whose walks went through ``finisher``: the stages of
    the walk with the shortest final stage; ``raw`` is that walk, ``path`` its last stage."""
    warnings: list[str] = []
    if run.best_nodes is None:
        status = run.stopped or Status.TIMEOUT
        message = f"no ant reached the goal in {run.convergence.iterations} iteration(s)"
        return PlanResult(status, convergence=run.convergence, message=message)
    if run.stopped is Status.TIMEOUT:
        warnings.append(
            f"budget ran out after {run.convergence.iterations} of {iterations} iterations; "
            "returning the best path so far"
        )
    status = Status.CANCELLED if run.stopped is Status.CANCELLED else Status.SOLVED
    stages: list[Stage] = run.payload
    raw, path = stages[0].path, stages[-1].path
    if stages[-1].name == "refine":
        cells = vertex_cells(lat.env, path)
    else:
        uv = lat.env.to_grid_coords(path)
        cells = np.column_stack([np.floor(uv[:, 1]), np.floor(uv[:, 0])]).astype(np.int64)
    return PlanResult(
        status,
        path=path,
        cells=cells,
        raw=RawPath(raw, metrics.length(raw), metrics.turns(raw)),
        convergence=run.convergence,
        stages=stages,
        warnings=warnings,
    )


def trivial_result(lat: Lattice) -> PlanResult:
    """Start and goal share a cell: the one-cell path, no iterations."""
    cells = lat.cells[[lat.graph.start]]
    raw = lat.env.cell_centers(cells)
    return PlanResult(
        Status.SOLVED,
        path=raw,
        cells=cells,
        raw=RawPath(raw, 0.0, 0),
        convergence=Convergence.empty(0),
        stages=[Stage("walk", raw)],
    )
