"""``aco`` – the classic ant algorithm on a grid.

Seed 002: "The Ant Algorithm for Solving Robot Path Planning Problem" (free cells as nodes,
pheromone per cell, tabu list, roulette wheel on ``τ^α · η^β``, ``τ ← ρ·τ + Σ Q/L_k``).
Repairs (ALGORITHMS.md §2):
- ``η_j = 1 / max(d(j, goal), r/2)``, not the printed ``1/d_ij`` (uniform on unit steps).
- Seed 002's ``ρ`` is the persistence; the API's ``evaporation`` is ``1 − ρ``.
- An ant at a dead end is discarded for the iteration (the seed does not say).
Our defaults (issue 9: the printed colony does not learn on 100×100 maps – no ant arrived in
12 of 12 runs); each paper reading stays an option, measured in docs/algorithms.md:
- ``heuristic="detour"``: ``η_ij = exp(−(c_ij + h_j − h_i)/r)`` with ``h`` the octile distance
  to the goal, β = 1; the printed ``1/d(j, goal)`` is nearly uniform far from the goal
  (``heuristic="goal_distance"``, β = 5).
- ``dead_end="backtrack"``: an ant at a dead end steps back (the dead end stays tabu) instead of
  being discarded (``"discard"``).
- ``pheromone="edge"``: τ per directed move; per-cell τ (``"cell"``, seed 002) carries no
  direction, so ants cannot learn the way out of a pocket.
- ``deposit="mmas"``: MAX–MIN (iteration-best, every 5th iteration the answer's walk, τ within
  ``[tau_ratio·τ_max, τ_max]``); ``"paper"``: every arriving ant deposits ``Q/L_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.aco.core import ColonyRules
from planners.aco.lattice import GridColonyParams, Lattice, detour_heuristic, plan_colony
from planners.params import param
from planners.problem import Budget, PlanResult, Problem


@dataclass(frozen=True)
class AcoParams(GridColonyParams):
    ants: int = param(20, doc="Ants per iteration (seed 002: m).", ge=1, le=1000)
    iterations: int = param(100, doc="Colony iterations (seed 002: nc_max).", ge=1, le=10000)
    alpha: float = param(1.0, doc="Pheromone exponent α (seed 002: α).", ge=0.0, le=20.0)
    beta: float = param(
        1.0,
        doc="Heuristic exponent β on η (seed 002: β; 5 in seed 003's experiment, with the "
        "printed η; 1 with the 'detour' default, measured in docs/algorithms.md).",
        ge=0.0,
        le=20.0,
    )
    evaporation: float = param(
        0.1,
        doc="Evaporation rate per iteration, 1 − ρ of seed 002 (ρ = persistence).",
        gt=0.0,
        le=1.0,
    )
    Q: float = param(
        1.0,
        doc="Deposit constant Q: each cell of ant k's path gains Q/L_k (L_k in metres).",
        gt=0.0,
        le=1e6,
    )
    tau0: float = param(
        1.0, doc="Initial pheromone per cell, τ(0) = C of seed 002.", gt=0.0, le=1e6
    )
    smooth: bool = param(
        False,
        doc="Apply line-of-sight secondary optimisation to the best "
        "path (off: the raw grid path is returned).",
    )
    heuristic: str = param(
        "detour",
        doc="η of a move: 'goal_distance' η_j = 1/max(d(j, goal), r/2) (seed 002, repaired; "
        "nearly uniform far from the goal) or 'detour' η_ij = exp(−(c_ij + h_j − h_i)/r), h "
        "the octile (4-connected: Manhattan) distance to the goal (our extension, scale-free).",
        choices=("detour", "goal_distance"),
    )


def classic_rules(
    lat_goal_distance: np.ndarray,
    targets: np.ndarray,
    valid: np.ndarray,
    resolution: float,
    params: AcoParams,
    heuristic: np.ndarray | None = None,
) -> ColonyRules:
    """Hooks of the classic colony: η^β of the move (default: seed 002's η_j^β of the target
    cell), no turn or field factor."""
    if heuristic is None:
        eta = 1.0 / np.maximum(lat_goal_distance, resolution / 2.0)
        heuristic = np.where(valid, eta[targets] ** params.beta, 0.0)
    slots = targets.shape[1]
    q = params.Q

    def deposit(
        lengths: np.ndarray, turns: np.ndarray, k: int, rng: np.random.Generator
    ) -> np.ndarray:
        return q / lengths

    return ColonyRules(
        initial_pheromone=np.full(
            targets.shape if params.pheromone == "edge" else targets.shape[0], params.tau0
        ),
        heuristic=heuristic,
        turn_weight=np.ones((slots + 1, slots)),
        field=np.zeros(targets.shape),
        field_gain=lambda k: 0.0,
        deposit=deposit,
    )


def plan(
    problem: Problem, params: AcoParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    def rules(lat: Lattice) -> ColonyRules:
        detour = detour_heuristic(lat, params.beta) if params.heuristic == "detour" else None
        return classic_rules(
            lat.goal_distance(),
            lat.targets(),
            lat.graph.neighbours >= 0,
            lat.env.resolution,
            params,
            detour,
        )

    return plan_colony(
        problem, params, rules, smooth=params.smooth, refine=problem.refine, rng=rng, budget=budget
    )
