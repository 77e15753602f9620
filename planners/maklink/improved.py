"""``aco_maklink`` – seed 003's improved ant colony on the MAKLINK graph.

Seed 003 (``003_d2c73177e350b068.txt``, §3): the candidate set is every unvisited node visible
from the current one, the heuristic adds an obstacle-avoidance factor and a dynamic global term,
and evaporation varies with time and clearance.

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

Our extensions, on by default (``PAPER`` restores the paper; docs/algorithms.md has the
measurements): the shared learning rule of ``core`` (pheromone on nodes, best-so-far deposit,
MAX-MIN bounds), and β = 3 instead of 5: with ω_j = M_current/M_max small for most of
a walk, η^5 is a strong preference for the *nearest* visible node, which pheromone (bounded to a
ratio of 200) cannot overrule; at β = 3 the colony reaches a median of 1.05x the optimum on
generated maps, at β = 5 1.10x. ``global_factor = 'goal'`` (ω = 1) is offered but not the
default: that heuristic alone (α = 0) already reaches ~1.03x, and pheromone then adds nothing
measurable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from planners.maklink.core import (
    PAPER_LEARNING,
    Colony,
    ColonyParams,
    chunked,
    distances,
    plan_colony,
)
from planners.maklink.graph import Maklink, Network
from planners.maklink.kernels import OMEGA_GOAL, OMEGA_PAPER
from planners.params import param
from planners.problem import Budget, PlanResult, Problem, Status

# Seed 003's improved colony exactly: its β and pheromone mechanism.
PAPER: dict[str, object] = {**PAPER_LEARNING, "beta": 5.0, "global_factor": "paper"}


@dataclass(frozen=True)
class MaklinkParams(ColonyParams):
    beta: float = param(
        3.0,
        doc="Heuristic weight β (seed 003: 5; 3 by default, see the module docstring).",
        ge=0.0,
        le=20.0,
    )
    rho_max: float = param(
        0.5, doc="Upper bound ρ_max of the time-varying evaporation ρ_ij(t).", gt=0.0, lt=1.0
    )
    safety_margin: float = param(
        1.0, doc="Clearance (m) at which the obstacle-avoidance factor γ_ij reaches 1.", gt=0.0
    )
    gamma_min: float = param(
        0.05, doc="Floor γ_min of γ_ij for edges that touch an obstacle.", gt=0.0, le=1.0
    )
    global_factor: str = param(
        "paper",
        doc="ω in η = γ/(d_ij + ω·d_jT): 'paper' (ω = M_current/M_max, seed 003 eq. (11)) or "
        "'goal' (ω = 1, goal-directed from the first step; our extension).",
        choices=("paper", "goal"),
    )


def plan(
    problem: Problem, params: MaklinkParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    def build(maklink: Maklink, network: Network, budget: Budget) -> Colony | Status:
        return visible_colony(maklink, network, params, budget)

    return plan_colony(problem, params, build, rng=rng, budget=budget)


def visible_colony(
    maklink: Maklink, network: Network, params: MaklinkParams, budget: Budget
) -> Colony | Status:
    """Candidates = every visible node pair; γ from each edge's clearance; ρ_ij(t)."""
    nodes = network.nodes
    n = len(nodes)
    dist = distances(nodes)
    candidate = np.zeros((n, n), dtype=bool)
    gamma = np.ones((n, n))
    # Strategy: test every node pair (vectorised shapely, in chunks so that memory stays
    # bounded and the budget is checked between them), mirror to both directions.
    pi, pj = np.triu_indices(n, k=1)
    workspace = maklink.workspace
    obstacles = workspace.obstacle_union

    def free(s: slice) -> np.ndarray:
        return workspace.segments_free(nodes[pi[s]], nodes[pj[s]])

    visible = chunked(budget, len(pi), free, bool)
    if isinstance(visible, Status):
        return visible
    i, j = pi[visible], pj[visible]
    candidate[i, j] = candidate[j, i] = True

    def distance(s: slice) -> np.ndarray:
        lines = shapely.linestrings(np.stack([nodes[i[s]], nodes[j[s]]], axis=1))
        return np.asarray(shapely.distance(lines, obstacles))

    if not obstacles.is_empty:
        clearance = chunked(budget, len(i), distance, float)
        if isinstance(clearance, Status):
            return clearance
        # An edge answers only for passing closer than its own end points (T beside a
        # shelf must not make every edge into T look obstructed).
        own = shapely.distance(shapely.points(nodes), obstacles)
        scale = np.minimum(params.safety_margin, np.minimum(own[i], own[j]))
        ratio = np.divide(clearance, scale, out=np.ones_like(clearance), where=scale > 0)
        g = np.clip(ratio, params.gamma_min, 1.0)
        gamma[i, j] = gamma[j, i] = g
    n_iter = params.iterations
    rho0, rho_max = params.rho0, params.rho_max

    def evaporation(t: int) -> np.ndarray:
        # ρ_ij(t) = min(ρ_max, ρ0·(1 + N_current/N_max)·(2 − γ_ij)), N_current = t + 1.
        return np.minimum(rho_max, rho0 * (1.0 + (t + 1) / n_iter) * (2.0 - gamma))

    return Colony(
        candidate,
        dist,
        gamma,
        omega_mode=OMEGA_PAPER if params.global_factor == "paper" else OMEGA_GOAL,
        evaporation=evaporation,
    )
