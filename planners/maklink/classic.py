"""``aco_maklink_classic`` – seed 003's traditional ant colony on the MAKLINK network.

Seed 003 (``003_d2c73177e350b068.txt``, §3.1 eq. (1)–(2), §3.2 eq. (13)–(15)): ants walk the
MAKLINK network of link midpoints (Fig. 3) from S to T, choosing the next node with probability
∝ ``τ_ij^α · η_ij^β``, ``η_ij = 1/d_ij``; pheromone lives on edges and evaporates at the constant
rate ρ0. The network, the walk and the update are shared with ``aco_maklink`` (``core``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.maklink.core import PAPER_LEARNING, Colony, ColonyParams, distances, plan_colony
from planners.maklink.graph import Maklink, Network
from planners.maklink.kernels import OMEGA_NONE
from planners.problem import Budget, PlanResult, Problem, Status


@dataclass(frozen=True)
class MaklinkClassicParams(ColonyParams):
    """The traditional colony has only the shared parameters."""


# Seed 003's traditional colony exactly (the defaults differ only in the pheromone mechanism).
PAPER: dict[str, object] = dict(PAPER_LEARNING)


def plan(
    problem: Problem, params: MaklinkClassicParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    def build(maklink: Maklink, network: Network, budget: Budget) -> Colony | Status:
        dist = distances(network.nodes)
        n = len(dist)
        candidate = np.zeros((n, n), dtype=bool)
        e = network.edges
        candidate[e[:, 0], e[:, 1]] = candidate[e[:, 1], e[:, 0]] = True
        evaporation = np.full((n, n), params.rho0)
        return Colony(
            candidate,
            dist,
            np.ones((n, n)),
            omega_mode=OMEGA_NONE,
            evaporation=lambda t: evaporation,
        )

    return plan_colony(problem, params, build, rng=rng, budget=budget)
