"""The loop both MAKLINK colonies share (seed 003, ``003_d2c73177e350b068.txt``, §3).

``plan_colony`` builds the MAKLINK graph, proves S and T are located and connected, asks the
variant for its ``Colony`` (candidate sets, γ, whether ω is on, ρ_ij(t)) and runs the
iterations: walk the ants (``kernels.walk_colony``), record the convergence row, evaporate and
deposit. Smoothing (off by default) is the shared line-of-sight pass of ``planners.metrics``;
it and the request-level ``refine`` run on each iteration's best walk, as stages.

The learning rule, our extension (issue 9; ``PAPER_LEARNING`` restores seed 003's eq. (13)-(15)):
under the paper's rule every arriving ant deposits Q/L_k, so pheromone follows the routes the
heuristic samples most, not the shortest: on generated maps the iteration mean *rose* and the
best was an iteration-1 sample. Defaults: only the best walk so far deposits (MAX-MIN ant
system, Stützle & Hoos 2000), τ starts at and stays within [τ_max/200, τ_max] with
τ_max = Q/(ρ0·L_best), and pheromone lives on nodes (τ_ij = τ_j): with per-edge pheromone an
ant that leaves the best route finds no pheromone back onto it, so the colony only samples
"best prefix + random suffix"; per node, every route node stays attractive from anywhere, and
skipping one is a natural shortcut. Restarts (``restart_after``) are offered but off: measured,
they made the result worse.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from planners import metrics
from planners.maklink.graph import Maklink, Network, build_maklink
from planners.maklink.kernels import (
    adjacency,
    deposit_nodes,
    deposit_path,
    update_pheromone,
    walk_colony,
)
from planners.params import param
from planners.polygons import PolygonEnv
from planners.problem import (
    Budget,
    Convergence,
    PlanResult,
    Problem,
    RawPath,
    Stage,
    Status,
    prepared,
)


@dataclass(frozen=True)
class ColonyParams:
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
    deposit: str = param(
        "best_so_far",
        doc="Who deposits after an iteration: 'paper' (every arriving ant Q/L_k, seed 003 "
        "eq. (14)-(15)); our extension: 'best_so_far' (default), 'iteration_best', or 'rank' "
        "(the 5 best ants of the iteration by rank weight, plus the best so far).",
        choices=("paper", "iteration_best", "best_so_far", "rank"),
    )
    pheromone_bounds: bool = param(
        True,
        doc="MAX-MIN bounds (our extension): τ starts at, and stays within, "
        "[τ_max / tau_ratio, τ_max], τ_max = Q / (ρ0 · L_best); false = seed 003 (τ0, no bounds).",
    )
    tau_ratio: float = param(
        200.0, doc="τ_max / τ_min when pheromone_bounds is on.", gt=1.0, le=1e6
    )
    pheromone: str = param(
        "node",
        doc="Where pheromone lives: 'edge' (τ_ij, seed 003 eq. (1)) or 'node' (τ_j: every edge "
        "into a node shares it, so an ant that leaves the best route can rejoin it; our "
        "extension, default).",
        choices=("edge", "node"),
    )
    restart_after: int = param(
        0,
        doc="Reset τ to τ_max after this many iterations without a shorter walk (our extension; "
        "only with pheromone_bounds; 0 = never, as seed 003 and by default).",
        ge=0,
        le=10000,
    )


# The paper's pheromone mechanism (seed 003 eq. (13)-(15)): pheromone per edge, every arriving
# ant deposits Q/L_k, τ starts at τ0, no bounds, no restarts. As params it restores the paper.
PAPER_LEARNING: dict[str, object] = {
    "pheromone": "edge",
    "deposit": "paper",
    "pheromone_bounds": False,
    "restart_after": 0,
}


@dataclass(frozen=True)
class Colony:
    """What a variant hands the shared loop, precomputed once per problem (N nodes, the last
    two S and T)."""

    candidate: np.ndarray  # (N, N) bool: j may follow i
    dist: np.ndarray  # (N, N) Euclidean distances
    gamma: np.ndarray  # (N, N) obstacle-avoidance factor γ_ij (1 for the classic colony)
    omega_mode: int  # kernels.OMEGA_*: ω in the heuristic γ/(d_ij + ω·d_jT)
    evaporation: Callable[[int], np.ndarray]  # ρ_ij for the 0-based iteration t

    @property
    def start(self) -> int:
        return len(self.dist) - 2

    @property
    def goal(self) -> int:
        return len(self.dist) - 1


ColonyBuilder = Callable[[Maklink, Network, Budget], "Colony | Status"]


def distances(nodes: np.ndarray) -> np.ndarray:
    return np.asarray(np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1)))


def plan_colony(
    problem: Problem,
    params: ColonyParams,
    build: ColonyBuilder,
    *,
    rng: np.random.Generator,
    budget: Budget,
) -> PlanResult:
    stop = budget.exhausted(0)
    if stop is not None:
        return PlanResult(stop)
    env = problem.env
    if not isinstance(env, PolygonEnv):
        raise TypeError("MAKLINK planners need a polygon environment")
    maklink = prepared(problem, ("maklink",), lambda: build_maklink(env))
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
    colony = build(maklink, network, budget)
    if isinstance(colony, Status):  # the budget ran out while the candidate sets were built
        return PlanResult(colony, graph=graph, message="budget ran out while testing visibility")
    if not _connected(colony):
        return PlanResult(
            Status.NO_VALID_PATH,
            graph=graph,
            message="start and goal are not connected once obstacles are convex hulls "
            "(seed 003 rule 3)",
        )
    return _run_colony(
        colony, network, maklink.workspace, params, graph, rng, budget, refine=problem.refine
    )


def _unlocated(network: Network) -> str:
    if not network.start_located:
        return "the start lies inside the convex hull of an obstacle"
    if not network.goal_located:
        return "the goal lies inside the convex hull of an obstacle"
    return ""


_PAIR_CHUNK = 1024  # node pairs per vectorised shapely call (~0.1 s on a 2000-obstacle map)


def chunked(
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


def _connected(colony: Colony) -> bool:
    i, j = np.nonzero(colony.candidate)
    n = len(colony.dist)
    adjacency = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, labels = connected_components(adjacency, directed=False)
    return bool(labels[colony.start] == labels[colony.goal])


Finish = Callable[[np.ndarray], tuple[float, list[Stage]]]


def _finisher(
    workspace: PolygonEnv, *, smooth: bool, refine: bool, stop: Callable[[], bool]
) -> Finish | None:
    """The stages after a walk: the shared line-of-sight ``smooth`` (params.smooth) and the
    request-level ``refine`` (string pulling, ``metrics.refine``); None when neither is on.
    Returns the last stage's length and every stage, from ``walk`` on."""
    if not (smooth or refine):
        return None

    def visible(a: Any, b: Any) -> bool:
        return workspace.segment_free((a[0], a[1]), (b[0], b[1]))

    def finish(walk: np.ndarray) -> tuple[float, list[Stage]]:
        path, stages = walk, [Stage("walk", walk)]
        if smooth:
            path = metrics.smooth(path, visible)
            stages.append(Stage("smooth", path))
        if refine:
            path = metrics.refine(
                path, visible, tol=metrics.REFINE_TOL * workspace.scale, stop=stop
            )
            stages.append(Stage("refine", path))
        return metrics.length(path), stages

    return finish


def _run_colony(
    colony: Colony,
    network: Network,
    workspace: PolygonEnv,
    params: ColonyParams,
    graph: dict[str, Any],
    rng: np.random.Generator,
    budget: Budget,
    *,
    refine: bool,
) -> PlanResult:
    """The iterations. Each iteration's shortest walk goes through the stages after the walk
    (``_finisher``) when one is on; ``convergence.best_length`` is then the shortest final
    stage so far (what ``length`` measures), ``best_walk_length`` the shortest walk so far,
    ``iteration_best``/``mean_length`` are walks. The answer is the walk whose final stage is
    shortest, and that walk is what the best-so-far deposit reinforces."""
    n = len(colony.dist)
    n_iter = params.iterations
    tau = np.full((n, n), params.tau0)
    gamma_beta = colony.gamma**params.beta
    indptr, indices = adjacency(colony.candidate)
    goal_dist = colony.dist[:, colony.goal].copy()
    paths = np.full((params.ants, n), -1, dtype=np.int64)
    lengths = np.full(params.ants, np.inf)
    history = Convergence.empty(n_iter)
    finish = _finisher(workspace, smooth=params.smooth, refine=refine, stop=budget.should_stop)
    best_final, best_walk = np.inf, np.inf
    answer = np.full(n, -1, dtype=np.int64)  # node ids of the answer's walk, -1 padded
    answer_walk = np.inf  # its walk length (its deposit is Q / answer_walk)
    stages: list[Stage] = []
    seen: set[bytes] = set()
    bounded = params.pheromone_bounds
    improved_at = 0  # iteration of the last new best (for restart_after)
    status: Status | None = None
    done = 0
    for t in range(n_iter):
        status = budget.exhausted(t)
        if status is not None:
            break
        uniforms = rng.random((params.ants, n))
        attraction = (tau if params.alpha == 1.0 else tau**params.alpha) * gamma_beta
        walk_colony(
            attraction, indptr, indices, colony.dist, goal_dist,
            colony.omega_mode, params.beta, colony.start, colony.goal, uniforms, paths, lengths,
        )  # fmt: skip
        arrived = np.isfinite(lengths)
        first_best = not np.isfinite(best_final)
        if arrived.any():
            k = int(np.argmin(lengths))
            walk_nodes = paths[k][paths[k] >= 0]
            if lengths[k] < best_walk:
                best_walk = float(lengths[k])
                improved_at = t
            key = walk_nodes.tobytes()
            if finish is None:
                final, walk_stages = float(lengths[k]), None
            elif key not in seen:
                seen.add(key)
                final, walk_stages = finish(network.nodes[walk_nodes])
            else:
                final, walk_stages = np.inf, None
            if final < best_final:
                best_final, answer, answer_walk = final, paths[k].copy(), float(lengths[k])
                stages = walk_stages or []
                improved_at = t
            history.iteration_best[t] = lengths[k]
            history.mean_length[t] = lengths[arrived].mean()
        if np.isfinite(best_final):
            history.best_length[t] = best_final
            history.best_walk_length[t] = best_walk
        history.arrived_fraction[t] = arrived.mean()
        history.elapsed_ms[t] = budget.elapsed_ms()
        evaporation = colony.evaporation(t)
        if bounded and np.isfinite(answer_walk):
            tau_max = params.Q / (params.rho0 * answer_walk)
            if first_best or (params.restart_after and t - improved_at >= params.restart_after):
                tau.fill(tau_max)  # MAX-MIN start (and restart): every edge equally attractive
                improved_at = t
            else:
                _deposit(tau, evaporation, paths, lengths, answer, answer_walk, params)
                np.clip(tau, tau_max / params.tau_ratio, tau_max, out=tau)
        else:
            _deposit(tau, evaporation, paths, lengths, answer, answer_walk, params)
        done = t + 1
        if np.isfinite(best_final):
            budget.report(done, best_final, best_walk)
        else:
            budget.report(done, None, None)
    convergence = history.truncated(done)
    if not np.isfinite(best_final):
        message = "no ant reached the goal" + ("" if status else f" in {n_iter} iterations")
        return PlanResult(
            status or Status.TIMEOUT, convergence=convergence, graph=graph, message=message
        )
    result = PlanResult(Status.SOLVED, convergence=convergence, graph=graph)
    if status is not None:
        result.warnings.append(f"stopped after {done} of {n_iter} iterations ({status.value})")
    answer_nodes = answer[answer >= 0]
    graph["path_nodes"] = answer_nodes.tolist()
    walk = network.nodes[answer_nodes]
    if stages:
        result.stages = stages
        result.raw = RawPath(walk, metrics.length(walk), metrics.turns(walk))
        result.path = stages[-1].path
    else:
        result.stages = [Stage("walk", walk)]
        result.path = walk
    return result


_RANKED = 5  # ants of the iteration that deposit under deposit="rank" (w = 6 of Bullnheimer)


def _deposit(
    tau: np.ndarray,
    evaporation: np.ndarray,
    paths: np.ndarray,
    lengths: np.ndarray,
    best_path: np.ndarray,
    best_length: float,
    params: ColonyParams,
) -> None:
    """Evaporate, then deposit as ``params.deposit`` says (seed 003's eq. (13)–(15) for
    'paper')."""
    put = deposit_nodes if params.pheromone == "node" else deposit_path
    if params.deposit == "paper" and params.pheromone == "edge":
        update_pheromone(tau, evaporation, paths, lengths, params.Q)
        return
    tau *= 1.0 - evaporation
    if params.deposit == "paper":
        for k in np.flatnonzero(np.isfinite(lengths)).tolist():
            put(tau, paths[k], params.Q / lengths[k])
        return
    if not np.isfinite(best_length):
        return
    if params.deposit == "best_so_far":
        put(tau, best_path, params.Q / best_length)
    elif params.deposit == "iteration_best":
        k = int(np.argmin(lengths))
        if np.isfinite(lengths[k]):
            put(tau, paths[k], params.Q / lengths[k])
    else:  # rank-based elitist ant system (Bullnheimer, Hartl & Strauss 1999)
        order = np.argsort(lengths, kind="stable")[:_RANKED]
        for r, k in enumerate(order.tolist()):
            if np.isfinite(lengths[k]):
                put(tau, paths[k], (_RANKED - r) * params.Q / lengths[k])
        put(tau, best_path, (_RANKED + 1) * params.Q / best_length)
