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
Extensions: ``pheromone="edge"`` (τ per directed move; default per cell as §4 says); the
elite: with smoothing on, the 8 shortest distinct walks are smoothed and the shortest result
is returned (the best walk first, so the final path is never longer than ``raw``); and
``refine`` (default on): the printed triplet deletion keeps only cell centres (+4.9 % over the
any-angle optimum even on the A* path), so the smoothed path is then string-pulled onto the
obstacle corners by ``metrics.refine`` – never longer, same line of sight, endpoints fixed.
Defaults the seed does not give: τ_min 0.02, τ_max 20, corridor σ 3 cells, angle_power 1
(chosen on the 20×20 maps of ``shared/benchmarks/seeds``).
Geometry of the field and the initial pheromone is in cell units (resolution-free); path
lengths in the heuristic and the update are in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from planners import metrics
from planners.aco.core import ColonyRules, run_colony
from planners.aco.lattice import (
    ELITE,
    Lattice,
    grid_result,
    lattice,
    line_of_sight,
    trivial_result,
)
from planners.grid import GridEnv
from planners.params import param
from planners.problem import Budget, InvalidInput, PlanResult, Problem

PHEROMONE_SHAPES = ("seed", "corridor", "uniform")
NUDGE = 1e-6  # cells: how far a vertex on a cell boundary is pushed to find its free cell
SNAP = 1e-4  # cells: a refined coordinate this close to a grid line is offered the line


@dataclass(frozen=True)
class AcoHybridParams:
    ants: int = param(50, doc="Ants per iteration (seed 004: M).", ge=1, le=1000)
    iterations: int = param(100, doc="Colony iterations (seed 004: k_max).", ge=1, le=10000)
    alpha: float = param(1.0, doc="Pheromone exponent α.", ge=0.0, le=20.0)
    beta: float = param(6.0, doc="Heuristic exponent β on η_ij.", ge=0.0, le=20.0)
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
        "cell",
        doc="Where pheromone is stored: 'cell' (seed 004's grid τ) or 'edge' (per directed move).",
        choices=("cell", "edge"),
    )
    smooth: bool = param(
        True,
        doc="Secondary path optimisation (seed 004): drop the middle "
        "of every triplet whose ends see each other, until nothing changes.",
    )
    refine: bool = param(
        True,
        doc="Our extension beyond seed 004's printed optimisation: string-pull the smoothed "
        "path onto the obstacle corners (metrics.refine); needs smooth.",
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
    eta = params.a / (graph.edge_length + d_goal[lat.targets()])
    force = potential_field(env.blocked, goal, k_a=params.k_a, k_r=params.k_r, D0=params.D0)

    def deposit(
        lengths: np.ndarray, turns: np.ndarray, k: int, rng: np.random.Generator
    ) -> np.ndarray:
        return pheromone_deposit(lengths, turns, k, rng.random((2, len(lengths))), params)

    return ColonyRules(
        initial_pheromone=cell_tau if params.pheromone == "cell" else cell_tau[lat.targets()],
        heuristic=np.where(valid, eta**params.beta, 0.0),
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
    lat = lattice(problem)
    if lat.graph.start == lat.graph.goal:
        return trivial_result(lat)
    run = run_colony(
        lat.graph,
        hybrid_rules(lat, params),
        ants=params.ants,
        iterations=params.iterations,
        alpha=params.alpha,
        evaporation=params.evaporation,
        rng=rng,
        budget=budget,
        elite_size=ELITE if params.smooth else 1,
    )
    result = grid_result(lat, run, smooth=params.smooth, iterations=params.iterations)
    if params.smooth and params.refine and result.path is not None:
        result = refined(lat.env, result, stop=lambda: budget.timed_out() or budget.cancelled())
    return result


def refined(
    env: GridEnv, result: PlanResult, *, stop: Callable[[], bool] | None = None
) -> PlanResult:
    """``result`` with its smoothed path string-pulled by ``metrics.refine`` under the grid's
    line of sight, bends snapped to lattice points; ``raw`` stays the colony's walk. ``stop``
    (the budget's deadline) ends the sweeps early, with a path that is still never longer."""
    assert result.path is not None
    tol = metrics.REFINE_TOL * env.resolution  # in cells, like the line of sight's rounding
    path = metrics.refine(
        result.path, line_of_sight(env), snap=lattice_snap(env), tol=tol, stop=stop
    )
    return replace(result, path=path, cells=vertex_cells(env, path))


def lattice_snap(
    env: GridEnv, within: float = SNAP
) -> Callable[[tuple[float, float]], tuple[float, float]]:
    """Round each coordinate of a world point lying ``within`` cells of a grid line onto it
    (shortest grid paths bend at cell corners; the exact corner keeps the length exact)."""
    ox, oy = env.origin
    res = env.resolution

    def onto_line(value: float, origin: float) -> float:
        cells = (value - origin) / res
        line = round(cells)
        return origin + line * res if abs(cells - line) < within else value

    def snap(point: tuple[float, float]) -> tuple[float, float]:
        return onto_line(point[0], ox), onto_line(point[1], oy)

    return snap


def vertex_cells(env: GridEnv, path: np.ndarray) -> np.ndarray:
    """``(N, 2)`` row, col of a free cell whose closure holds each vertex (a bend on a corner
    touches blocked cells too).

    Strategy: try the containing cell of the vertex nudged by ``±NUDGE`` cells along each axis,
    all vertices at once, and keep the first nudge that lands in a free cell."""
    h, w = env.shape
    uv = env.to_grid_coords(path)
    cells = np.full((len(uv), 2), -1, dtype=np.int64)
    for du, dv in ((0.0, 0.0), (-1, -1), (1, -1), (-1, 1), (1, 1)):
        guess = uv + NUDGE * np.array([du, dv])
        row = np.clip(np.floor(guess[:, 1]), 0, h - 1).astype(np.int64)
        col = np.clip(np.floor(guess[:, 0]), 0, w - 1).astype(np.int64)
        take = (cells[:, 0] < 0) & ~env.blocked[row, col]
        cells[take] = np.column_stack([row, col])[take]
    return cells
