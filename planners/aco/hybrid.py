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
``candidates`` (10) shortest distinct walks (fewest turns first among equals) are smoothed, the
iteration-best deposit goes to the one that smooths shortest and the shortest smoothed path is
the answer, so the colony learns, and the history measures, what is returned; ``tau_ratio``
0.01 (``aco``: 0.001). Two mechanisms are re-scaled so that they do what the seed says they are
for: the initial pheromone is ``"route"`` – the seed's intent, more pheromone where the
start–goal route runs, with the route the grid's shortest one (its distances from a
``DistanceField`` pass, two with per-cell pheromone) instead of a map-scale sine that knows no
obstacles (the printed pattern, ``"seed"``, is the paper option and changes nothing) – which
makes the early iterations shorter; the potential field's attraction is a unit vector and its
repulsion ``k_r`` 10 (``field_norm="unit"``; the printed ``k_a·(goal − x)`` dwarfs the
repulsion), so that the field, whose goal direction the route pattern already gives, keeps the
ants' walks further from the obstacles. Measured (``benchmarks/hybrid_ablation.py``):
pheromone, ``candidates``, ``tau_ratio``, the PSO term (the positive part of Δτ) and the
smoothing change the returned length; the initial pheromone changes the convergence, the field
(gain ``b`` 5; §4's 1 is the paper option) the walk's clearance, and the angle factor shortens
and straightens the raw walk. ``refine`` (string pulling, ``planners.stages``) is off by
default, as the request-level stage is.
Defaults the seed does not give: τ_min 0.02, τ_max 20, corridor σ 3 cells, angle_power 1
(chosen on the 20×20 maps of ``shared/benchmarks/seeds``); route σ 1 cell (0.5 starts faster,
but the colony then improves on its own start less often: docs/algorithms.md).
Geometry of the field and the initial pheromone is in cell units (resolution-free); path
lengths in the heuristic and the update are in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from planners.aco.core import ColonyRules
from planners.aco.lattice import (
    GridColonyParams,
    Lattice,
    candidates_param,
    detour_heuristic,
    plan_colony,
    tau_ratio_param,
)
from planners.fleet.distance_field import DistanceField
from planners.params import param
from planners.problem import Budget, InvalidInput, PlanResult, Problem

PHEROMONE_SHAPES = ("route", "seed", "corridor", "uniform", "descent")


@dataclass(frozen=True)
class AcoHybridParams(GridColonyParams):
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
        5.0,
        doc="Potential-field weight b of the factor exp(b·χ·F̂·cos θ2). ALGORITHMS.md §4: 1 "
        "(the paper option), which changes nothing measurable; 5 (our re-scaling) makes the "
        "early iterations shorter at the same final length (measured in docs/algorithms.md).",
        ge=0.0,
        le=100.0,
    )
    k_a: float = param(
        1.0, doc="Attractive gain k_a of F_att = k_a·(goal − x), per cell.", ge=0.0, le=1e6
    )
    k_r: float = param(
        10.0,
        doc="Repulsive gain k_r of F_rep = k_r(1/D − 1/D0)/D² (ALGORITHMS.md §4 and the paper "
        "option: 1; 10 with field_norm 'unit', our re-scaling, measured in docs/algorithms.md).",
        ge=0.0,
        le=1e6,
    )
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
        "route",
        doc="Initial pheromone: 'route' (our re-scaling of the seed's intent, the default) "
        "T·exp(−e/σ_route) + τ_floor, e the excess length (cells) of the shortest route "
        "through the move (per-move pheromone: c_ij + D(j) − D(i), D the grid distance to "
        "the goal) or through the cell (per-cell: D_S(j) + D(j) − D_S(G)); 'seed' T(|sin "
        "2πx/W| + |sin 2πy/H|) + τ_floor as printed (the paper option: no obstacle "
        "information, inert); 'corridor' (Gaussian around the segment S–G), 'descent' "
        "(Gaussian around the greedy descent of the potential field from S, up to its first "
        "dead end) or 'uniform' T + τ_floor; the ratio of the largest to the smallest is "
        "(T + τ_floor) / τ_floor.",
        choices=PHEROMONE_SHAPES,
    )
    route_sigma: float = param(
        1.0,
        doc="σ_route of the 'route' initial pheromone, cells of excess length (a diagonal "
        "0.83 cells longer than the shortest route starts at 44 % of a move on it).",
        gt=0.0,
        le=1000.0,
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
    candidates: int = candidates_param(10)
    tau_ratio: float = tau_ratio_param(0.01)
    field_norm: str = param(
        "unit",
        doc="Attraction of the field: 'unit' F_att = k_a·unit(goal − x) (our re-scaling, the "
        "default), so that the repulsion competes with it, or 'printed' F_att = k_a·(goal − x) "
        "(the paper option), which grows with the distance and dwarfs the repulsion (≤ "
        "0.67·k_r one cell from an obstacle); F̂ = |F|/max|F| either way (measured in "
        "docs/algorithms.md).",
        choices=("printed", "unit"),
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


def descent_pheromone(lat: Lattice, force: np.ndarray, params: AcoHybridParams) -> np.ndarray:
    """``(n,)`` initial pheromone ``T·exp(−dist(cell, descent)²/(2σ²)) + τ_floor`` around the
    potential field's greedy descent from the start (``descend``), σ = ``corridor_sigma``."""
    f = force[lat.cells[:, 0], lat.cells[:, 1]]
    moves = np.column_stack([lat.offsets[:, 1], -lat.offsets[:, 0]]).astype(float)
    moves /= np.hypot(moves[:, 0], moves[:, 1])[:, None]
    score = f @ moves.T
    walk = descend(lat.graph.neighbours, score, lat.graph.start, lat.graph.goal)
    h, w = lat.env.shape
    mask = np.ones((h, w), dtype=bool)
    mask[lat.cells[walk, 0], lat.cells[walk, 1]] = False
    dist = ndimage.distance_transform_edt(mask)
    level = np.exp(-(dist**2) / (2 * params.corridor_sigma**2))
    return np.asarray(params.T * level[lat.cells[:, 0], lat.cells[:, 1]] + params.tau_floor)


@njit(cache=True)
def descend(neighbours: np.ndarray, score: np.ndarray, start: int, goal: int) -> np.ndarray:
    """Node ids of the greedy walk from ``start`` along the best-scored unvisited move (even
    against the force; ``score[i, k]``: the force at i projected on slot k) until the goal or
    a node with no unvisited move."""
    n, k_slots = neighbours.shape
    seen = np.zeros(n, dtype=np.bool_)
    out = np.empty(n, dtype=np.int64)
    cur = start
    m = 0
    while True:
        out[m] = cur
        m += 1
        seen[cur] = True
        if cur == goal:
            break
        best, pick = -np.inf, -1
        for k in range(k_slots):
            j = neighbours[cur, k]
            if j >= 0 and not seen[j] and score[cur, k] > best:
                best, pick = score[cur, k], j
        if pick < 0:
            break
        cur = pick
    return out[:m]


def angle_factor(offsets: np.ndarray, eps_turn: float) -> np.ndarray:
    """``(K + 1, K)`` table of ``A(θ1) = max(cos θ1, ε_turn)``; row ``p + 1`` is the previous
    slot ``p``, row 0 the first move (θ1 = 0, A = 1)."""
    unit = offsets / np.hypot(offsets[:, 0], offsets[:, 1])[:, None]
    cos = np.clip(unit @ unit.T, -1.0, 1.0)
    table = np.ones((len(offsets) + 1, len(offsets)))
    table[1:] = np.maximum(cos, eps_turn)
    return table


def potential_field(
    blocked: np.ndarray,
    goal: tuple[int, int],
    *,
    k_a: float,
    k_r: float,
    D0: float,
    unit: bool = False,
) -> np.ndarray:
    """``(H, W, 2)`` force ``F = F_att + F_rep`` at every cell centre in world axes (x right,
    y up), cell units. ``F_att = k_a (goal − x)``; from the nearest blocked cell ``o`` at
    distance ``D ≤ D0``: ``F_rep = k_r (1/D − 1/D0)(1/D²) unit(x − o)`` (one nearest cell, ties
    broken by scipy's distance transform)."""
    h, w = blocked.shape
    rows, cols = np.mgrid[0:h, 0:w].astype(float)
    force = np.stack([k_a * (goal[1] - cols), k_a * (rows - goal[0])], axis=-1)
    if unit:
        norm = np.hypot(force[..., 0], force[..., 1])
        force /= np.where(norm > 0, norm / k_a if k_a > 0 else 1.0, 1.0)[..., None]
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


def route_pheromone(
    lat: Lattice, params: AcoHybridParams, per_move: bool, budget: Budget | None = None
) -> np.ndarray | None:
    """The 'route' initial pheromone ``T·exp(−e/σ_route) + τ_floor``: ``(n, K)`` per move, e
    = ``c_ij/r + D(j) − D(i)`` (how much longer the shortest route to the goal is when it
    starts with this move), or ``(n,)`` per cell, e = ``D_S(j) + D(j) − D_S(G)`` (how much
    longer the shortest start–goal route through the cell is); D, D_S the grid distances (cells,
    ``DistanceField``, the motion model of the search) to the goal and from the start. None if
    the budget ran out while measuring them."""
    graph, env = lat.graph, lat.env
    field = DistanceField(env, lat.motion)
    nodes = field.flat(lat.cells)
    to_goal = field.distances(int(nodes[graph.goal]), nodes, budget=budget)
    if not isinstance(to_goal, np.ndarray):
        return None
    with np.errstate(invalid="ignore"):  # inf − inf off the goal's component: no route
        if per_move:
            step = graph.edge_length / env.resolution
            excess = step + to_goal[lat.targets()] - to_goal[:, None]
        else:
            from_start = field.distances(int(nodes[graph.start]), nodes, budget=budget)
            if not isinstance(from_start, np.ndarray):
                return None
            excess = from_start + to_goal - to_goal[graph.start]
    excess = np.where(np.isfinite(excess), np.maximum(excess, 0.0), np.inf)
    if per_move:
        excess = np.where(graph.neighbours >= 0, excess, np.inf)
    return np.asarray(params.T * np.exp(-excess / params.route_sigma) + params.tau_floor)


def hybrid_rules(
    lat: Lattice, params: AcoHybridParams, budget: Budget | None = None
) -> ColonyRules:
    env, graph = lat.env, lat.graph
    start = (int(lat.cells[graph.start, 0]), int(lat.cells[graph.start, 1]))
    goal = (int(lat.cells[graph.goal, 0]), int(lat.cells[graph.goal, 1]))
    valid = graph.neighbours >= 0
    d_goal = lat.goal_distance()
    if params.heuristic == "paper":
        heuristic = np.where(
            valid, (params.a / (graph.edge_length + d_goal[lat.targets()])) ** params.beta, 0.0
        )
    else:
        heuristic = detour_heuristic(lat, params.beta)
    force = potential_field(
        env.blocked,
        goal,
        k_a=params.k_a,
        k_r=params.k_r,
        D0=params.D0,
        unit=params.field_norm == "unit",
    )
    per_move = params.pheromone != "cell"
    if params.initial_pheromone == "route":
        tau0 = route_pheromone(lat, params, per_move, budget)
        if tau0 is None:  # out of budget: the colony stops before its first iteration
            shape = graph.neighbours.shape if per_move else (graph.size,)
            tau0 = np.full(shape, params.T + params.tau_floor)
    else:
        if params.initial_pheromone == "descent":
            cell_tau = descent_pheromone(lat, force, params)
        else:
            pattern = initial_pheromone(
                env.shape,
                params.initial_pheromone,
                T=params.T,
                tau_floor=params.tau_floor,
                start=start,
                goal=goal,
                sigma=params.corridor_sigma,
            )
            cell_tau = pattern[lat.cells[:, 0], lat.cells[:, 1]]
        tau0 = cell_tau[lat.targets()] if per_move else cell_tau

    def deposit(
        lengths: np.ndarray, turns: np.ndarray, k: int, rng: np.random.Generator
    ) -> np.ndarray:
        return pheromone_deposit(lengths, turns, k, rng.random((2, len(lengths))), params)

    return ColonyRules(
        initial_pheromone=tau0,
        heuristic=heuristic,
        turn_weight=angle_factor(lat.offsets, params.eps_turn) ** params.angle_power,
        field=field_cosines(lat, force),
        field_gain=lambda k: params.b * (1.0 - k / params.iterations),
        deposit=deposit,
        tau_bounds=(params.tau_min, params.tau_max),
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
    return plan_colony(
        problem,
        params,
        lambda lat: hybrid_rules(lat, params, budget),
        smooth=params.smooth,
        refine=params.refine or problem.refine,
        rng=rng,
        budget=budget,
    )
