"""Every MAPF solver, in one literal dict: name → solve function, params class, docs, citation.

Listed apart from the single-robot ``planners.registry`` (a different problem and result); the
service publishes both in ``GET /v1/algorithms``. Each solve function is
``plan(problem, graph, dist, starts, goals, params, *, rng, budget) -> (MapfResult, paths)``
with per-agent vertex paths; ``planners.mapf.runner`` does everything around it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from planners.mapf import cbs, lacam, pibt, prioritized

SolveFunction = Callable[..., Any]

DEFAULT_SOLVER = "lacam"


@dataclass(frozen=True)
class MapfSolverSpec:
    plan: SolveFunction
    params: type
    description: str
    citation: str
    complete: bool  # finds a solution whenever one exists (and proves when none does)
    optimal: bool  # optimal for sum_of_costs
    warm_params: dict[str, Any] = field(default_factory=dict)


# One line per solver, in the order /v1/algorithms lists them.
MAPF_REGISTRY: dict[str, MapfSolverSpec] = {
    "lacam": MapfSolverSpec(
        lacam.plan,
        lacam.LacamParams,
        "LaCAM: depth-first search over configurations with lazily added constraints, PIBT "
        "as the successor generator; complete; then, while time remains (until the lower bound "
        "or patience_s without a cheaper plan), LaCAM*'s anytime refinement and MAPF-LNS "
        "improve the solution. The default, for large teams.",
        "Okumura, K. (2023). LaCAM: search-based algorithm for quick multi-agent pathfinding. "
        "Proc. AAAI 2023, 11655-11662; Okumura, K. (2023). Improving LaCAM for scalable "
        "eventually optimal multi-agent pathfinding. Proc. IJCAI 2023, 243-251; Li, J., Chen, "
        "Z., Harabor, D., Stuckey, P. J. and Koenig, S. (2021). Anytime multi-agent path finding "
        "via large neighborhood search. Proc. IJCAI 2021, 4127-4135.",
        complete=True,
        optimal=False,
        warm_params={"refine_s": 0.01},
    ),
    "pibt": MapfSolverSpec(
        pibt.plan,
        pibt.PibtParams,
        "PIBT: one step at a time, agents in priority order take the neighbour nearest their "
        "goal (a free cell before an occupied one among equals); priority inheritance with "
        "backtracking moves blockers out of the way; iterated: up to runs runs with new "
        "tie-breakers, the cheapest kept. Fast, incomplete (gives up after max_steps).",
        "Okumura, K., Machida, M., Défago, X. and Tamura, Y. (2022). Priority inheritance with "
        "backtracking for iterative multi-agent path finding. Artificial Intelligence 310, "
        "103752.",
        complete=False,
        optimal=False,
    ),
    "prioritized": MapfSolverSpec(
        prioritized.plan,
        prioritized.PrioritizedParams,
        "Prioritized planning: space-time A* for one agent after another around a reservation "
        "table of the earlier agents; restarts after a failed order, then up to improve_orders "
        "further orders with the cheapest plan kept; the classic fleet baseline, incomplete.",
        "Silver, D. (2005). Cooperative pathfinding. Proc. AIIDE 2005, 117-122; Erdmann, M. and "
        "Lozano-Pérez, T. (1987). On multiple moving objects. Algorithmica 2, 477-521.",
        complete=False,
        optimal=False,
    ),
    "cbs": MapfSolverSpec(
        cbs.plan,
        cbs.CbsParams,
        "Conflict-based search: best-first search over a constraint tree, space-time A* per "
        "agent; optimal for sum_of_costs, for small teams.",
        "Sharon, G., Stern, R., Felner, A. and Sturtevant, N. R. (2015). Conflict-based search "
        "for optimal multi-agent pathfinding. Artificial Intelligence 219, 40-66.",
        complete=False,
        optimal=True,
    ),
}
