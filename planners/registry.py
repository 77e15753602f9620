"""Every planner, in one literal dict: name → plan function, params class, map kind, docs.

Adding an algorithm = one module + one line here + its params class. ``kind`` is the map kind
the planner works on natively; the other kind is converted by ``planners.runner``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from planners import fuzzy, search, visibility
from planners.aco import classic as aco_classic
from planners.aco import hybrid as aco_hybrid
from planners.maklink import classic as maklink_classic
from planners.maklink import improved as maklink_improved
from planners.params import NoParams
from planners.problem import PlanResult

PlanFunction = Callable[..., PlanResult]  # plan(problem, params, *, rng, budget)


@dataclass(frozen=True)
class PlannerSpec:
    plan: PlanFunction
    params: type
    kind: str  # "grid" or "polygons"
    description: str
    citation: str
    any_angle: bool = False  # paths leave the 8-neighbour lattice (optimum = visibility graph)
    stochastic: bool = False
    reactive: bool = False  # may stop in a local minimum (LOCAL_MINIMUM) instead of searching on
    # Exhaustive search: its found path or its emptied open set is itself the proof of
    # (dis)connection, so the runner skips the separate reachability proof before it.
    complete: bool = False
    join_style: str = "round"  # robot-radius inflation of polygon maps
    warm_params: dict[str, Any] = field(default_factory=dict)  # small run for the pool's warm-up
    # A polygon planner that also plans grid maps as they are, with the same semantics as on
    # their polygons (the runner then does not convert them).
    plans_grids: bool = False


# One line per planner, in the order /v1/algorithms lists them.
REGISTRY: dict[str, PlannerSpec] = {
    "astar": PlannerSpec(
        search.plan_astar,
        search.AStarParams,
        "grid",
        "A* on the grid with the octile heuristic: the exact shortest 8-connected path "
        "(no corner cutting unless the motion allows it).",
        "Hart, P. E., Nilsson, N. J. and Raphael, B. (1968). A formal basis for the heuristic "
        "determination of minimum cost paths. IEEE Trans. Systems Science and Cybernetics 4(2), "
        "100-107.",
        complete=True,
    ),
    "dijkstra": PlannerSpec(
        search.plan_dijkstra,
        NoParams,
        "grid",
        "Dijkstra's algorithm on the grid: A*'s search loop without a heuristic (same optimum).",
        "Dijkstra, E. W. (1959). A note on two problems in connexion with graphs. Numerische "
        "Mathematik 1, 269-271.",
        complete=True,
    ),
    "theta_star": PlannerSpec(
        search.plan_theta_star,
        NoParams,
        "grid",
        "Theta*: any-angle A* that relaxes a neighbour from the expanded cell's parent whenever "
        "the parent sees it (the shared line of sight).",
        "Nash, A., Daniel, K., Koenig, S. and Felner, A. (2007). Theta*: any-angle path planning "
        "on grids. Proc. AAAI 2007, 1177-1183.",
        any_angle=True,
        complete=True,
    ),
    "visibility_graph": PlannerSpec(
        visibility.plan,
        NoParams,
        "polygons",
        "Exact Euclidean shortest path among polygons: visibility graph of the free region's "
        "reflex corners, then A* (grid maps: the cells' corners, edges found lazily).",
        "Lozano-Pérez, T. and Wesley, M. A. (1979). An algorithm for planning collision-free "
        "paths among polyhedral obstacles. Communications of the ACM 22(10), 560-570.",
        any_angle=True,
        plans_grids=True,
    ),
    "aco_maklink_classic": PlannerSpec(
        maklink_classic.plan,
        maklink_classic.MaklinkClassicParams,
        "polygons",
        "Seed 003's traditional ant colony on the MAKLINK network of link midpoints "
        "(eta = 1/d, constant evaporation).",
        "AGV path planning with an improved ant colony algorithm on a MAKLINK graph "
        "(seed 003_d2c73177e350b068).",
        any_angle=True,
        stochastic=True,
        join_style="mitre",
        warm_params={"ants": 4, "iterations": 3},
    ),
    "aco_maklink": PlannerSpec(
        maklink_improved.plan,
        maklink_improved.MaklinkParams,
        "polygons",
        "Seed 003's improved ant colony on a MAKLINK graph: visible-node candidates, "
        "obstacle-avoidance and global heuristic, time-varying evaporation.",
        "AGV path planning with an improved ant colony algorithm on a MAKLINK graph "
        "(seed 003_d2c73177e350b068).",
        any_angle=True,
        stochastic=True,
        join_style="mitre",
        warm_params={"ants": 4, "iterations": 3},
    ),
    "fdt": PlannerSpec(
        fuzzy.plan_fdt,
        fuzzy.FdtParams,
        "grid",
        "Seed 001's reactive agent: a fuzzy decision tree over five neighbour values of the "
        "environment matrix K_A·R_G; stops in local minima (LOCAL_MINIMUM).",
        "Iswanto, Wahyunggoro, O., Cahyadi, A. I. (2016). Path planning based on fuzzy "
        "decision trees and potential field. IJECE 6(1) (seed 001_d48d1542b73ab44c).",
        reactive=True,
        warm_params={"max_steps": 50},
    ),
    "fdt_apf": PlannerSpec(
        fuzzy.plan_fdt_apf,
        fuzzy.FdtApfParams,
        "grid",
        "Seed 001's fuzzy decision tree on a potential-field environment matrix "
        "(K_A·R_G + Σ K_R/R_O), escaping basins by visit penalties.",
        "Iswanto, Wahyunggoro, O., Cahyadi, A. I. (2016). Path planning based on fuzzy "
        "decision trees and potential field. IJECE 6(1) (seed 001_d48d1542b73ab44c).",
        reactive=True,
        warm_params={"max_steps": 50},
    ),
    "aco": PlannerSpec(
        aco_classic.plan,
        aco_classic.AcoParams,
        "grid",
        "Seed 002's classic ant algorithm on the grid: tabu list, roulette wheel on "
        "tau^alpha * eta^beta. Defaults ours (MAX-MIN deposit, pheromone per move, backtracking "
        "at dead ends, detour heuristic); the paper's per-cell pheromone, every-ant deposit and "
        "eta = 1/d(cell, goal) are options.",
        "The Ant Algorithm for Solving Robot Path Planning Problem (seed 002_1280895f1335535f).",
        stochastic=True,
        warm_params={"ants": 2, "iterations": 2, "pheromone": "cell"},  # hybrid warms "edge"
    ),
    "aco_hybrid": PlannerSpec(
        aco_hybrid.plan,
        aco_hybrid.AcoHybridParams,
        "grid",
        "Seed 004's improved ant colony hybrid: initial pheromone, angle and potential-field "
        "heuristic, PSO-style pheromone update, line-of-sight secondary optimisation.",
        "Improved Ant Colony Hybrid Algorithm for Robot Path Planning (seed 004_c1316c9a9b27baa1).",
        any_angle=True,
        stochastic=True,
        warm_params={"ants": 2, "iterations": 2},
    ),
}
