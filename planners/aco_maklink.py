"""Ant colonies on the MAKLINK graph for AGV path planning (seed 003, ``003_d2c73177e350b068.txt``).

``aco_maklink_classic`` is the paper's traditional colony: ants walk the MAKLINK network
(Fig. 3) with ``η_ij = 1/d_ij``, pheromone on edges, constant evaporation ρ0.
``aco_maklink`` is its improved colony: the candidate set is every unvisited node visible from
the current one, the heuristic adds an obstacle-avoidance factor and a dynamic global term, and
evaporation varies with time and clearance.

Repairs (ALGORITHMS.md §3; eqs. (9)–(11), (16)–(17) were lost in extraction):
- γ_ij, repaired: colliding edges are never candidates, so γ_ij = clip(clearance/safety_margin,
  γ_min, 1) penalises edges that graze obstacles instead;
- γ_ij, our repair of that repair: the margin is capped by the clearance of the edge's own end
  points, min(safety_margin, c_i, c_j), else a goal within safety_margin of an obstacle makes
  every edge into T look obstructed and ants postpone T until nothing else is left;
- η'_ij = γ_ij / (d_ij + ω_j·d_jT), ω_j = M_current/M_max (reconstructed eq. (10)–(11));
- ρ_ij(t) = min(ρ_max, ρ0·(1 + N_current/N_max)·(2 − γ_ij)) (reconstructed eq. (16)–(17));
- "pheromone concentration 10, initial volatilisation 0.1, initial pheromone 0.004" are read as
  Q = 10, ρ0 = 0.1, τ0 = 0.004;
- smoothing (off by default) is the shared line-of-sight pass of ``planners.metrics``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from planners import metrics
from planners.maklink import Maklink, Network, build_maklink
from planners.maklink_colony import update_pheromone, walk_colony
from planners.params import param
from planners.polygons import PolygonEnv
from planners.problem import Budget, Convergence, PlanResult, Problem, RawPath, Status


@dataclass(frozen=True)
class MaklinkClassicParams:
    ants: int = param(20, doc="Ants per iteration (seed 003: 20).", ge=1, le=1000)
    iterations: int = param(100, doc="Iterations N_max (seed 003: 100).", ge=1, le=10000)
    alpha: float = param(1.0, doc="Pheromone weight α (seed 003: 1).", ge=0.0, le=20.0)
    beta: float = param(5.0, doc="Heuristic weight β (seed 003: 5).", ge=0.0, le=20.0)
    Q: float = param(10.0, doc="Deposit constant Q: Δτ = Q / L_k, L_k in metres.", gt=0.0)
    tau0: float = param(0.004, doc="Initial pheromone τ0 on every edge.", gt=0.0)
    rho0: float = param(
        0.1,
        doc="Evaporation rate ρ0 per iteration, seed 003's volatilisation (1 − ρ0 persists).",
        gt=0.0,
        lt=1.0,
    )
    smooth: bool = param(False, doc="Drop path points whose neighbours see each other.")


@dataclass(frozen=True)
class MaklinkParams(MaklinkClassicParams):
    rho_max: float = param(
        0.5, doc="Upper bound ρ_max of the time-varying evaporation ρ_ij(t).", gt=0.0, lt=1.0
    )
    safety_margin: float = param(
        1.0, doc="Clearance (m) at which the obstacle-avoidance factor γ_ij reaches 1.", gt=0.0
    )
    gamma_min: float = param(
        0.05, doc="Floor γ_min of γ_ij for edges that touch an obstacle.", gt=0.0, le=1.0
    )


def plan_classic(
    problem: Problem, params: MaklinkClassicParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    return _plan(problem, params, rng=rng, budget=budget, improved=False)


def plan_improved(
    problem: Problem, params: MaklinkParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    return _plan(problem, params, rng=rng, budget=budget, improved=True)


@dataclass(frozen=True)
class _Colony:
    """Everything the walk needs, precomputed once per problem."""

    candidate: np.ndarray
    dist: np.ndarray
    goal_dist: np.ndarray
    gamma: np.ndarray
    start: int
    goal: int


def _plan(
    problem: Problem,
    params: MaklinkClassicParams,
    *,
    rng: np.random.Generator,
    budget: Budget,
    improved: bool,
) -> PlanResult:
    stop = budget.exhausted(0)
    if stop is not None:
        return PlanResult(stop)
    env = problem.env
    if not isinstance(env, PolygonEnv):
        raise TypeError("MAKLINK planners need a polygon environment")
    maklink = build_maklink(env)
    network = maklink.network(problem.start, problem.goal)
    graph = maklink.drawing(network)
    stop = budget.exhausted(0)
    if stop is not None:  # building the graph of a map with thousands of obstacles takes seconds
        return PlanResult(stop, graph=graph, message="budget ran out while building the graph")
    unlocated = _unlocated(network)
    if unlocated:
        return PlanResult(
            Status.NO_VALID_PATH, graph=graph, message=f"{unlocated} (seed 003 rule 3)"
        )
    colony = _colony(maklink, network, params, budget, improved=improved)
    if isinstance(colony, Status):  # the budget ran out while the candidate sets were built
        return PlanResult(colony, graph=graph, message="budget ran out while testing visibility")
    if not _connected(colony):
        return PlanResult(
            Status.NO_VALID_PATH,
            graph=graph,
            message="start and goal are not connected once obstacles are convex hulls "
            "(seed 003 rule 3)",
        )
    return _run_colony(colony, network, maklink.workspace, params, graph, rng, budget, improved)


def _unlocated(network: Network) -> str:
    if not network.start_located:
        return "the start lies inside the convex hull of an obstacle"
    if not network.goal_located:
        return "the goal lies inside the convex hull of an obstacle"
    return ""


def _colony(
    maklink: Maklink,
    network: Network,
    params: MaklinkClassicParams,
    budget: Budget,
    *,
    improved: bool,
) -> _Colony | Status:
    nodes = network.nodes
    n = len(nodes)
    dist = np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1))
    start, goal = n - 2, n - 1
    goal_dist = dist[:, goal].copy()
    candidate = np.zeros((n, n), dtype=bool)
    gamma = np.ones((n, n))
    if improved and isinstance(params, MaklinkParams):
        # Strategy: test every node pair (vectorised shapely, in chunks so that memory stays
        # bounded and the budget is checked between them), mirror to both directions.
        pi, pj = np.triu_indices(n, k=1)
        workspace = maklink.workspace
        obstacles = workspace.obstacle_union

        def free(s: slice) -> np.ndarray:
            return workspace.segments_free(nodes[pi[s]], nodes[pj[s]])

        visible = _chunked(budget, len(pi), free, bool)
        if isinstance(visible, Status):
            return visible
        i, j = pi[visible], pj[visible]
        candidate[i, j] = candidate[j, i] = True

        def distance(s: slice) -> np.ndarray:
            lines = shapely.linestrings(np.stack([nodes[i[s]], nodes[j[s]]], axis=1))
            return np.asarray(shapely.distance(lines, obstacles))

        if not obstacles.is_empty:
            clearance = _chunked(budget, len(i), distance, float)
            if isinstance(clearance, Status):
                return clearance
            # An edge answers only for passing closer than its own end points (T beside a
            # shelf must not make every edge into T look obstructed).
            own = shapely.distance(shapely.points(nodes), obstacles)
            scale = np.minimum(params.safety_margin, np.minimum(own[i], own[j]))
            ratio = np.divide(clearance, scale, out=np.ones_like(clearance), where=scale > 0)
            g = np.clip(ratio, params.gamma_min, 1.0)
            gamma[i, j] = gamma[j, i] = g
    else:
        e = network.edges
        candidate[e[:, 0], e[:, 1]] = candidate[e[:, 1], e[:, 0]] = True
    return _Colony(candidate, dist, goal_dist, gamma, start, goal)


_PAIR_CHUNK = 1024  # node pairs per vectorised shapely call (~0.1 s on a 2000-obstacle map)


def _chunked(
    budget: Budget, total: int, compute: Callable[[slice], np.ndarray], dtype: type
) -> np.ndarray | Status:
    """``compute`` over ``range(total)`` in chunks, concatenated; the budget's status if it
    runs out between two chunks (a map of thousands of nodes has millions of pairs)."""
    parts = []
    for lo in range(0, total, _PAIR_CHUNK):
        stop = budget.exhausted(0)
        if stop is not None:
            return stop
        parts.append(np.asarray(compute(slice(lo, lo + _PAIR_CHUNK))))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


def _connected(colony: _Colony) -> bool:
    i, j = np.nonzero(colony.candidate)
    n = len(colony.dist)
    adjacency = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, labels = connected_components(adjacency, directed=False)
    return bool(labels[colony.start] == labels[colony.goal])


def _run_colony(
    colony: _Colony,
    network: Network,
    workspace: PolygonEnv,
    params: MaklinkClassicParams,
    graph: dict[str, Any],
    rng: np.random.Generator,
    budget: Budget,
    improved: bool,
) -> PlanResult:
    n = len(colony.dist)
    n_iter = params.iterations
    tau = np.full((n, n), params.tau0)
    gamma_beta = colony.gamma**params.beta
    if improved and isinstance(params, MaklinkParams):
        rho0, rho_max = params.rho0, params.rho_max
    else:
        rho0, rho_max = params.rho0, params.rho0
    paths = np.full((params.ants, n), -1, dtype=np.int64)
    lengths = np.full(params.ants, np.inf)
    history = Convergence.empty(n_iter)
    best_length, best_nodes = np.inf, np.zeros(0, dtype=np.int64)
    status: Status | None = None
    done = 0
    for t in range(n_iter):
        status = budget.exhausted(t)
        if status is not None:
            break
        uniforms = rng.random((params.ants, n))
        walk_colony(
            tau**params.alpha, gamma_beta, colony.candidate, colony.dist, colony.goal_dist,
            improved, params.beta, colony.start, colony.goal, uniforms, paths, lengths,
        )  # fmt: skip
        arrived = np.isfinite(lengths)
        if arrived.any():
            k = int(np.argmin(lengths))
            if lengths[k] < best_length:
                best_length = float(lengths[k])
                best_nodes = paths[k][paths[k] >= 0].copy()
            history.iteration_best[t] = lengths[k]
            history.mean_length[t] = lengths[arrived].mean()
        if np.isfinite(best_length):
            history.best_length[t] = best_length
        history.arrived_fraction[t] = arrived.mean()
        history.elapsed_ms[t] = budget.elapsed_ms()
        # ρ_ij(t) = min(ρ_max, ρ0·(1 + N_current/N_max)·(2 − γ_ij)); constant ρ0 for the classic.
        evaporation = (
            np.minimum(rho_max, rho0 * (1.0 + (t + 1) / n_iter) * (2.0 - colony.gamma))
            if improved
            else np.full((n, n), rho0)
        )
        update_pheromone(tau, evaporation, paths, lengths, params.Q)
        done = t + 1
        budget.report(done, best_length if np.isfinite(best_length) else None)
    convergence = history.truncated(done)
    if not np.isfinite(best_length):
        message = "no ant reached the goal" + ("" if status else f" in {n_iter} iterations")
        return PlanResult(
            status or Status.TIMEOUT, convergence=convergence, graph=graph, message=message
        )
    result = PlanResult(Status.SOLVED, convergence=convergence, graph=graph)
    if status is not None:
        result.warnings.append(f"stopped after {done} of {n_iter} iterations ({status.value})")
    path = network.nodes[best_nodes]
    graph["path_nodes"] = best_nodes.tolist()
    if params.smooth:
        raw = path
        path = metrics.smooth(raw, lambda a, b: workspace.segment_free(tuple(a), tuple(b)))
        result.raw = RawPath(raw, metrics.length(raw), metrics.turns(raw))
    result.path = path
    return result
