"""``aco_hybrid`` – improved ant colony hybrid: initial pheromone, angle and potential-field
heuristic, PSO-style pheromone update, secondary path optimisation.

Seed 004: "Improved Ant Colony Hybrid Algorithm for Robot Path Planning". Repairs
(ALGORITHMS.md §4):
- Angle factor ``A(θ1) = max(cos θ1, ε_turn)``: the printed ``cos θ1`` is ≤ 0 for turns ≥ 90°.
- ``A(θ1)`` enters as ``A^angle_power`` (default 1), not inside ``η^β``: with β = 6 a 90° turn
  weighs ``ε_turn⁶ = 1e-6``, ants cannot follow walls and miss the grid optimum.
- Field factor ``exp(b·χ·F̂·cos θ2)``: the printed ``b·χ·F·cos θ2`` is negative against the force.
- ``c2·r2·(L_avg − L_k)/L_avg``: the printed ``L_above − L_k`` has units of length and swamps Δτ.
- ``γ_k = exp(−tran_k/L_k) − 1``: the printed ``+tran`` exponent rewards zig-zags.
- Pheromone clipped to ``[τ_min, τ_max]`` so the signed Δτ never makes it negative.
- ``τ_floor`` added to the printed initial pheromone so no cell starts at zero; option
  ``corridor`` implements the seed's stated intent (more pheromone near the line S–G).
Our defaults (issue 9), each paper reading an option, measured in docs/algorithms.md:
``heuristic="detour"`` (the distance part of η is ``exp(−(d_ij + h_j − h_i)/r)``, β = 3; the
printed ``a/(d_ij + d_jN)``, β = 6, is nearly uniform on large maps), ``dead_end="backtrack"``,
``pheromone="edge"`` (τ per directed move; ``"cell"`` is §4's), ``deposit="mmas"`` (MAX–MIN:
the iteration-best walk's Δτ, every 5th iteration the answer's; a negative Δτ adds nothing);
the printed Δτ of every ant is ``deposit="paper"`` with ``[τ_min, τ_max]``. Each iteration's
shortest walk (fewest turns among equals) is smoothed and the shortest smoothed path is the
answer, so the history measures what is returned. ``refine`` (string pulling,
``planners.stages``) is off by default, as the request-level stage is.
Defaults the seed does not give: τ_min 0.02, τ_max 20, corridor σ 3 cells, angle_power 1
(chosen on the 20×20 maps of ``shared/benchmarks/seeds``).
Geometry of the field and the initial pheromone is in cell units (resolution-free); path
lengths in the heuristic and the update are in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from planners.aco.core import DEPOSITS, ColonyRules, Learning, run_colony
from planners.aco.lattice import (
    Lattice,
    detour_heuristic,
    finisher,
    grid_result,
    lattice,
    trivial_result,
)
from planners.params import param
from planners.problem import Budget, InvalidInput, PlanResult, Problem

PHEROMONE_SHAPES = ("seed", "corridor", "uniform")


@dataclass(frozen=True)
class AcoHybridParams:
    ants: int = param(50, doc="Ants per iteration (seed 004: M).", ge=1, le=1000)
    iterations: int = param(100, doc="Colony iterations (seed 004: k_max).", ge=1, le=10000)
    alpha: float = param(1.0, doc="Pheromone exponent α.", ge=0.0, le=20.0)
    beta: float = param(
        3.0,
        doc="Heuristic exponent β on η_ij (seed 004: 6, with its printed distance part; 3 "
        "with the scale-free 'detour' default, measured in docs/algorithms.md).",
        ge=0.0,
        le=20.0,
    )
    evaporation: float = param(
        0.3, doc="Evaporation rate ρ per iteration: τ ← (1 − ρ)·τ + Δτ.", gt=0.0, le=1.0
    )
    Q: float = param(
        1.0, doc="Deposit constant Q of the term ω·Q/L_k (L_k in metres).", ge=0.0, le=1e6
    )
    a: float = param(
        1.0,
        doc="Constant a of η_ij = a·A(θ1)/(d_ij + d_jN); cancels in the "
        "normalisation, kept for fidelity.",
        gt=0.0,
        le=1e6,
    )
    b: float = param(
        1.0, doc="Potential-field weight b of the factor exp(b·χ·F̂·cos θ2).", ge=0.0, le=100.0
    )
    k_a: float = param(
        1.0, doc="Attractive gain k_a of F_att = k_a·(goal − x), per cell.", ge=0.0, le=1e6
    )
    k_r: float = param(1.0, doc="Repulsive gain k_r of F_rep = k_r(1/D − 1/D0)/D².", ge=0.0, le=1e6)
    D0: float = param(3.0, doc="Repulsion range D0 (seed 004: D_x0), cells.", gt=0.0, le=1000.0)
    T: float = param(1.0, doc="Initial-pheromone amplitude T, pheromone units.", ge=0.0, le=1e6)
    tau_floor: float = param(
        0.1, doc="τ_floor added to every cell's initial pheromone.", gt=0.0, le=1e6
    )
    corridor_sigma: float = param(
        3.0,
        doc="σ of the corridor initial pheromone T·exp(−dist(cell, SG)²/(2σ²)), cells.",
        gt=0.0,
        le=1000.0,
    )
    omega_start: float = param(
        0.9, doc="Inertia weight ω_start (seed 004: ω_star) at k = 0.", ge=0.0, le=10.0
    )
    omega_end: float = param(0.4, doc="Inertia weight ω_end at k = k_max.", ge=0.0, le=10.0)
    c1: float = param(1.5, doc="Learning factor c1 of c1·r1·L_b/L_k.", ge=0.0, le=100.0)
    c2: float = param(1.5, doc="Learning factor c2 of c2·r2·(L_avg − L_k)/L_avg.", ge=0.0, le=100.0)
    eps_turn: float = param(
        0.1, doc="ε_turn: floor of the angle factor A(θ1) = max(cos θ1, ε_turn).", gt=0.0, le=1.0
    )
    angle_power: float = param(
        1.0,
        doc="Exponent of A(θ1) in the transition weight; the printed η^β form is "
        "angle_power = β, which all but forbids 90° turns.",
        ge=0.0,
        le=20.0,
    )
    tau_min: float = param(
        0.02, doc="τ_min: lower pheromone bound after each update.", gt=0.0, le=1e6
    )
    tau_max: float = param(
        20.0, doc="τ_max: upper pheromone bound after each update.", gt=0.0, le=1e9
    )
    initial_pheromone: str = param(
        "seed",
        doc="Initial pheromone: 'seed' T(|sin 2πx/W| + |sin 2πy/H|) + τ_floor as "
        "printed, 'corridor' (Gaussian around the segment S–G) or 'uniform' T + τ_floor.",
        choices=PHEROMONE_SHAPES,
    )
    pheromone: str = param(
        "edge",
        doc="Where pheromone is stored: 'cell' (seed 004's grid τ; the paper option) or 'edge' "
        "(per directed move; our default).",
        choices=("cell", "edge"),
    )
    smooth: bool = param(
        True,
        doc="Secondary path optimisation (seed 004): drop the middle "
        "of every triplet whose ends see each other, until nothing changes.",
    )
    refine: bool = param(
        False,
        doc="Our extension beyond seed 004's printed optimisation: string-pull the smoothed "
        "path onto the obstacle corners (metrics.refine); the same as the request-level "
        "'refine' stage. Off by default so the paper's own result shows.",
    )
    heuristic: str = param(
        "detour",
        doc="Distance part of η_ij: 'paper' a/(d_ij + d_jN) as printed (nearly uniform far "
        "from the goal on large maps) or 'detour' exp(−(d_ij + h_j − h_i)/r), h the octile "
        "distance to the goal (our extension, scale-free); both times A(θ1), raised to β.",
        choices=("detour", "paper"),
    )
    deposit: str = param(
        "mmas",
        doc="Who deposits Δτ (our extension; 'paper' = seed 004: every arriving ant): "
        "'iteration_best', 'best_so_far' or 'mmas' (MAX-MIN: iteration-best, every 5th "
        "iteration the best-so-far walk, τ within [tau_ratio·τ_max, τ_max] with τ_max = "
        "Δτ_best/evaporation; tau_min/tau_max then do not apply).",
        choices=DEPOSITS,
    )
    tau_ratio: float = param(
        0.001, doc="τ_min / τ_max of the MAX-MIN bounds (deposit 'mmas').", gt=0.0, le=1.0
    )
    restart_after: int = param(
        0,
        doc="Reset the pheromone after this many iterations without a shorter walk (our "
        "extension; 0 = never, as in seed 004).",
        ge=0,
        le=10000,
    )
    dead_end: str = param(
        "backtrack",
        doc="An ant with no allowed neighbour: 'discard' it (the paper option) or "
        "'backtrack' (step back, the dead end stays tabu).",
        choices=("backtrack", "discard"),
    )


def initial_pheromone(
    shape: tuple[int, int],
    kind: str,
    *,
    T: float,
    tau_floor: float,
    start: tuple[int, int],
    goal: tuple[int, int],
    sigma: float,
) -> np.ndarray:
    """``(H, W)`` initial pheromone; ``(x, y)`` are cell centres in cell units (§0 frame)."""
    h, w = shape
    rows, cols = np.mgrid[0:h, 0:w]
    x = cols + 0.5
    y = h - rows - 0.5
    if kind == "seed":
        level = np.abs(np.sin(2 * np.pi * x / w)) + np.abs(np.sin(2 * np.pi * y / h))
    elif kind == "corridor":
        level = np.exp(-(_segment_distance(x, y, start, goal, h) ** 2) / (2 * sigma**2))
    elif kind == "uniform":
        level = np.ones(shape)
    else:
        raise ValueError(f"unknown initial pheromone {kind!r}")
    return np.asarray(T * level + tau_floor)


def _segment_distance(
    x: np.ndarray, y: np.ndarray, a: tuple[int, int], b: tuple[int, int], h: int
) -> np.ndarray:
    """Distance of points ``(x, y)`` to the segment between the centres of cells ``a``, ``b``."""
    ax, ay = a[1] + 0.5, h - a[0] - 0.5
    bx, by = b[1] + 0.5, h - b[0] - 0.5
    dx, dy = bx - ax, by - ay
    span = dx * dx + dy * dy
    t = np.zeros_like(x) if span == 0 else np.clip(((x - ax) * dx + (y - ay) * dy) / span, 0, 1)
    return np.hypot(x - (ax + t * dx), y - (ay + t * dy))


def angle_factor(offsets: np.ndarray, eps_turn: float) -> np.ndarray:
    """``(K + 1, K)`` table of ``A(θ1) = max(cos θ1, ε_turn)``; row ``p + 1`` is the previous
    slot ``p``, row 0 the first move (θ1 = 0, A = 1)."""
    unit = offsets / np.hypot(offsets[:, 0], offsets[:, 1])[:, None]
    cos = np.clip(unit @ unit.T, -1.0, 1.0)
    table = np.ones((len(offsets) + 1, len(offsets)))
    table[1:] = np.maximum(cos, eps_turn)
    return table


def potential_field(
    blocked: np.ndarray, goal: tuple[int, int], *, k_a: float, k_r: float, D0: float
) -> np.ndarray:
    """``(H, W, 2)`` force ``F = F_att + F_rep`` at every cell centre in world axes (x right,
    y up), cell units. ``F_att = k_a (goal − x)``; from the nearest blocked cell ``o`` at
    distance ``D ≤ D0``: ``F_rep = k_r (1/D − 1/D0)(1/D²) unit(x − o)`` (one nearest cell, ties
    broken by scipy's distance transform)."""
    h, w = blocked.shape
    rows, cols = np.mgrid[0:h, 0:w].astype(float)
    force = np.stack([k_a * (goal[1] - cols), k_a * (rows - goal[0])], axis=-1)
    if blocked.any():
        dist, (orow, ocol) = ndimage.distance_transform_edt(~blocked, return_indices=True)
        near = (dist > 0) & (dist <= D0)
        safe = np.where(near, dist, 1.0)
        magnitude = np.where(near, k_r * (1 / safe - 1 / D0) / safe**2, 0.0)
        force[..., 0] += magnitude * (cols - ocol) / safe
        force[..., 1] += magnitude * (orow - rows) / safe
    return force


def field_cosines(lat: Lattice, force: np.ndarray) -> np.ndarray:
    """``(n, K)`` ``F̂_i · cos θ2`` with ``F̂_i = |F(i)| / max |F|`` over free cells and θ2 the
    angle between ``F(i)`` and the move of slot k (0 where ``F(i) = 0``)."""
    f = force[lat.cells[:, 0], lat.cells[:, 1]]
    norm = np.hypot(f[:, 0], f[:, 1])
    top = norm.max()
    moves = np.column_stack([lat.offsets[:, 1], -lat.offsets[:, 0]]).astype(float)
    moves /= np.hypot(moves[:, 0], moves[:, 1])[:, None]
    if top <= 0:
        return np.zeros(lat.graph.neighbours.shape)
    # F̂·cos θ2 = (|F|/max|F|)·(F·m)/(|F||m|) = (F·m)/max|F| for unit moves m.
    return np.asarray((f @ moves.T) / top)


def pheromone_deposit(
    lengths: np.ndarray,
    turns: np.ndarray,
    k: int,
    r: np.ndarray,
    params: AcoHybridParams,
) -> np.ndarray:
    """Δτ^k of each arriving ant at (1-based) iteration ``k``; ``r`` is ``(2, n)`` of r1, r2."""
    frac = k / params.iterations
    omega = params.omega_start - (params.omega_start - params.omega_end) * frac**2
    best, mean = lengths.min(), lengths.mean()
    return np.asarray(
        omega * params.Q / lengths
        + params.c1 * r[0] * best / lengths
        + params.c2 * r[1] * (mean - lengths) / mean
        + np.expm1(-turns / lengths)
    )


def hybrid_rules(lat: Lattice, params: AcoHybridParams) -> ColonyRules:
    env, graph = lat.env, lat.graph
    start = (int(lat.cells[graph.start, 0]), int(lat.cells[graph.start, 1]))
    goal = (int(lat.cells[graph.goal, 0]), int(lat.cells[graph.goal, 1]))
    tau0 = initial_pheromone(
        env.shape,
        params.initial_pheromone,
        T=params.T,
        tau_floor=params.tau_floor,
        start=start,
        goal=goal,
        sigma=params.corridor_sigma,
    )
    cell_tau = tau0[lat.cells[:, 0], lat.cells[:, 1]]
    valid = graph.neighbours >= 0
    d_goal = lat.goal_distance()
    if params.heuristic == "paper":
        heuristic = np.where(
            valid, (params.a / (graph.edge_length + d_goal[lat.targets()])) ** params.beta, 0.0
        )
    else:
        heuristic = detour_heuristic(lat, params.beta)
    force = potential_field(env.blocked, goal, k_a=params.k_a, k_r=params.k_r, D0=params.D0)

    def deposit(
        lengths: np.ndarray, turns: np.ndarray, k: int, rng: np.random.Generator
    ) -> np.ndarray:
        return pheromone_deposit(lengths, turns, k, rng.random((2, len(lengths))), params)

    return ColonyRules(
        initial_pheromone=cell_tau if params.pheromone == "cell" else cell_tau[lat.targets()],
        heuristic=heuristic,
        turn_weight=angle_factor(lat.offsets, params.eps_turn) ** params.angle_power,
        field=field_cosines(lat, force),
        field_gain=lambda k: params.b * (1.0 - k / params.iterations),
        deposit=deposit,
        tau_bounds=(params.tau_min, params.tau_max),
    )


def learning(params: AcoHybridParams) -> Learning:
    return Learning(
        deposit=params.deposit,
        adaptive_bounds=params.deposit == "mmas",
        tau_ratio=params.tau_ratio,
        restart_after=params.restart_after,
        backtrack=params.dead_end == "backtrack",
    )


def plan(
    problem: Problem, params: AcoHybridParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    if params.tau_min > params.tau_max:
        raise InvalidInput(
            f"Parameter 'tau_min' has value {params.tau_min!r}; must be <= tau_max "
            f"({params.tau_max!r}).",
            field="params.tau_min",
        )
    lat = lattice(problem)
    if lat.graph.start == lat.graph.goal:
        return trivial_result(lat)
    refine = params.refine or problem.refine
    run = run_colony(
        lat.graph,
        hybrid_rules(lat, params),
        ants=params.ants,
        iterations=params.iterations,
        alpha=params.alpha,
        evaporation=params.evaporation,
        rng=rng,
        budget=budget,
        learning=learning(params),
        finish=finisher(lat, smooth=params.smooth, refine=refine, stop=budget.should_stop),
    )
    return grid_result(lat, run, iterations=params.iterations)
