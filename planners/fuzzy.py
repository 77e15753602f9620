"""``fdt`` and ``fdt_apf``: a reactive agent steered by a fuzzy decision tree over an
environment matrix, without and with potential-field weights (seed 001, ALGORITHMS.md §5).

Iswanto, Wahyunggoro, Cahyadi, "Path Planning Based on Fuzzy Decision Trees and Potential
Field", IJECE 6(1), 2016 (``shared/seeds/001_d48d1542b73ab44c.txt``). The tree itself is
``planners.fuzzy_tree`` (with its own repairs). Here, one line each:
- ``fdt`` repaired: Fig. 2's ``A = 1/R_G + R_O`` would drive a minimum-seeking agent away from
  the goal and onto obstacles; the baseline is ``A = K_A·R_G``, blocked cells = cap.
- ``fdt_apf`` as printed (Fig. 6, eq. 4-5): ``A = K_A·R_G + Σ_n K_R / R_On``, capped, blocked
  cells = cap. Obstacle n is an 8-connected component of blocked cells; ``R_On`` is the exact
  distance from the cell centre to the union of its cell squares.
- ``K_A`` and ``K_R`` default to the map (the paper gives no values): ``K_A = cap / diagonal``
  so ``K_A·R_G`` spans [0, cap]; ``K_R = cap·r/2`` so ``K_R/R_O`` is the cap half a cell from an
  obstacle and cap/10 five cells away.
- The agent loop is not printed: it faces the goal, reads A at the five looks (left, 45° left,
  front, 45° right, right), asks the tree for a direction and moves to the free look nearest
  to it; a look it may not enter (blocked, off the map, a diagonal that would cut a corner) is
  read as a wall above every free value; with no free look it turns around.
- Local minima: ``fdt`` stops at the first revisit or after ``patience`` steps without getting
  closer (the failure of the paper's experiment 3); ``fdt_apf`` adds ``visit_penalty`` to a
  cell's value per visit so it climbs out of basins, and gives up after ``max_steps``. Both
  report ``LOCAL_MINIMUM`` with the partial trajectory; only reaching the goal cell is SOLVED.

Strategy: the matrix is numpy over the whole grid; each component's distance is one exact
Euclidean distance transform on the half-cell lattice (the point of a square nearest to a cell
centre is a corner, an edge midpoint or the centre, all lattice points), compiled with numba
as a row pass and a lower-envelope column pass. The walk is a resumable numba kernel run in
chunks between budget checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from scipy import ndimage

from planners.fuzzy_tree import TreeShape, decide_into, steering_angle
from planners.grid import GridEnv
from planners.params import param
from planners.problem import Budget, InvalidInput, PlanResult, Problem, Status

CHUNK = 4096  # moves per kernel call between budget checks
WALL = 1e12  # what a look the agent may not enter reads as: above every free value
# Headings 0..7 counter-clockwise from east (world frame, y up): row and column steps.
HEADING_DROW = np.array([0, -1, -1, -1, 0, 1, 1, 1], dtype=np.int64)
HEADING_DCOL = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
# Kernel return codes.
RUNNING, REACHED, REVISIT, NO_PROGRESS, OUT_OF_STEPS = 0, 1, 2, 3, 4
# Kernel state slots (int64 array).
S_ROW, S_COL, S_HEADING, S_STEPS, S_STALL = range(5)


# -- parameters ----------------------------------------------------------------------------


@dataclass(frozen=True)
class FuzzyCommon:
    k_a: float = param(
        0.0,
        doc="K_A, attraction per metre of distance to the goal (eq. 4); 0 = auto: cap / map "
        "diagonal, so K_A·R_G spans [0, cap].",
        ge=0.0,
    )
    cap: float = param(
        300.0,
        doc="Upper limit of the environment matrix, and the value of blocked cells (Fig. 2, 6).",
        gt=0.0,
        le=1e6,
    )
    small_medium: float = param(
        90.0, doc="Input breakpoint between the sets Small and Medium (Fig. 4a).", ge=0.0
    )
    medium_big: float = param(
        210.0, doc="Input breakpoint between the sets Medium and Big (Fig. 4a).", ge=0.0
    )
    input_shoulder: float = param(
        30.0,
        doc="Half-width of the linear overlap of neighbouring input sets at each breakpoint; "
        "0 = crisp sets.",
        ge=0.0,
    )
    output_zero: float = param(
        0.4,
        doc="Output breakpoints ∓output_zero between Negative, Zero and Positive (Fig. 4b).",
        gt=0.0,
        lt=1.0,
    )
    output_shoulder: float = param(
        0.1,
        doc="Half-width of the linear overlap of neighbouring output sets; 0 = crisp sets.",
        ge=0.0,
        lt=1.0,
    )
    softness: float = param(
        1.0,
        doc="s: each test A_i < A_j of Fig. 5 is the logistic of (A_j − A_i)/s within a "
        "shared input set; 0 = crisp, exactly Fig. 5.",
        ge=0.0,
    )
    max_steps: int = param(
        20000, doc="Moves before the agent gives up (LOCAL_MINIMUM).", ge=1, le=1_000_000
    )
    include_field: bool = param(
        False, doc="Return the environment matrix A (rows top first) in extras.field."
    )


@dataclass(frozen=True)
class FdtParams(FuzzyCommon):
    patience: int = param(
        50,
        doc="Stop with LOCAL_MINIMUM after this many moves without getting closer to the goal "
        "(the agent also stops at its first revisit).",
        ge=1,
        le=1_000_000,
    )


@dataclass(frozen=True)
class FdtApfParams(FuzzyCommon):
    k_r: float = param(
        0.0,
        doc="K_R, repulsion of each obstacle (eq. 5: K_R / R_On, R_On in metres); 0 = auto: "
        "cap·resolution/2, so the repulsion is the cap half a cell from an obstacle.",
        ge=0.0,
    )
    visit_penalty: float = param(
        30.0,
        doc="Our extension, not in seed 001: added to a cell's value per visit, so the agent "
        "climbs out of basins (units of A); 0 is the paper's planner, which stays in the U-trap.",
        ge=0.0,
    )


def tree_shape(params: FuzzyCommon) -> TreeShape:
    """The tree's breakpoints, checked against each other (the one cross-field rule)."""
    h, g = params.input_shoulder, params.output_shoulder
    if not params.small_medium + h <= params.medium_big - h:
        raise InvalidInput(
            f"Parameter 'medium_big' has value {params.medium_big!r}; must be at least "
            f"small_medium + 2·input_shoulder = {params.small_medium + 2 * h!r}.",
            field="params.medium_big",
        )
    if not g < params.output_zero <= 1.0 - g:
        raise InvalidInput(
            f"Parameter 'output_shoulder' has value {g!r}; must be below output_zero and "
            f"1 − output_zero ({params.output_zero!r}).",
            field="params.output_shoulder",
        )
    return TreeShape(
        params.small_medium, params.medium_big, h, params.output_zero, g, params.softness
    )


# -- the environment matrix ----------------------------------------------------------------


def auto_k_a(env: GridEnv, cap: float) -> float:
    h, w = env.shape
    return cap / math.hypot(h * env.resolution, w * env.resolution)


def auto_k_r(env: GridEnv, cap: float) -> float:
    return cap * env.resolution / 2.0


def attraction(env: GridEnv, goal: tuple[float, float], k_a: float) -> np.ndarray:
    """``K_A·R_G``: K_A times the distance (metres) of every cell centre to the goal (eq. 4)."""
    h, w = env.shape
    x = env.origin[0] + (np.arange(w) + 0.5) * env.resolution
    y = env.origin[1] + (h - np.arange(h) - 0.5) * env.resolution
    return np.asarray(k_a * np.hypot(x[None, :] - goal[0], y[:, None] - goal[1]))


@njit(cache=True)
def _lower_envelope(f: np.ndarray, out: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """``out[q] = min_p (q − p)² + f[p]`` (Felzenszwalb-Huttenlocher; ``f`` may hold inf)."""
    n = f.shape[0]
    k = -1
    for q in range(n):
        if f[q] == np.inf:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
            z[1] = np.inf
            continue
        while True:
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k] and k > 0:
                k -= 1
            else:
                break
        if s <= z[k]:  # k == 0 and q dominates p everywhere
            v[0] = q
        else:
            k += 1
            v[k] = q
            z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        out[:] = np.inf
        return
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        out[q] = (q - v[k]) ** 2 + f[v[k]]


@njit(cache=True)
def _component_distance(labels: np.ndarray, label: int, out: np.ndarray) -> None:
    """Squared distance (cells²) from every cell centre to the union of the cell squares
    labelled ``label``, written to ``out``.

    Strategy: the point of a square nearest to a cell centre is a corner, an edge midpoint or
    the centre, all on the half-cell lattice, so the exact squared Euclidean transform of that
    lattice, read at the centres, is the answer. Pass 1 runs along each row in cell steps
    (``max(d − ½, 0)²`` to the nearest labelled cell), spread to the three lattice rows a
    square covers; pass 2 is the 1-D lower envelope down each column of the lattice.
    """
    h, w = labels.shape
    inf = np.inf
    lattice = np.full((2 * h + 1, w), inf)
    row_d = np.empty(w)
    for r in range(h):
        last = -1
        for c in range(w):
            if labels[r, c] == label:
                last = c
            row_d[c] = c - last if last >= 0 else inf
        nxt = -1
        any_cell = False
        for c in range(w - 1, -1, -1):
            if labels[r, c] == label:
                nxt = c
                any_cell = True
            if nxt >= 0:
                row_d[c] = min(row_d[c], nxt - c)
        if not any_cell:
            continue
        for c in range(w):
            d = max(row_d[c] - 0.5, 0.0)
            g = d * d
            for a in (2 * r, 2 * r + 1, 2 * r + 2):
                if g < lattice[a, c]:
                    lattice[a, c] = g
    n = 2 * h + 1
    column = np.empty(n)
    env = np.empty(n)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1)
    for c in range(w):
        for a in range(n):
            column[a] = 4.0 * lattice[a, c]  # half-cell units
        _lower_envelope(column, env, v, z)
        for r in range(h):
            out[r, c] = env[2 * r + 1] / 4.0


def obstacle_distances(env: GridEnv) -> np.ndarray:
    """``(n, H, W)``: for every obstacle n (8-connected component of blocked cells), the exact
    distance in metres from each cell centre to the union of the obstacle's cell squares."""
    labels, n = ndimage.label(env.blocked, structure=np.ones((3, 3), bool))
    labels = np.ascontiguousarray(labels, dtype=np.int64)
    out = np.empty((n, *env.shape))
    for k in range(n):
        _component_distance(labels, k + 1, out[k])
    return np.sqrt(out) * env.resolution


def repulsion(env: GridEnv, k_r: float) -> np.ndarray:
    """``Σ_n K_R / R_On`` over the obstacles, accumulated one obstacle at a time: the same sum
    as over ``obstacle_distances`` (in the same order), in two grids of memory instead of n
    (a random 2000x2000 map has ~10^5 obstacles: terabytes)."""
    labels, n = ndimage.label(env.blocked, structure=np.ones((3, 3), bool))
    labels = np.ascontiguousarray(labels, dtype=np.int64)
    total = np.zeros(env.shape)
    squared = np.empty(env.shape)
    for k in range(n):
        _component_distance(labels, k + 1, squared)
        with np.errstate(divide="ignore"):
            total += k_r / (np.sqrt(squared) * env.resolution)
    return total


def environment_matrix(
    env: GridEnv,
    goal: tuple[float, float],
    *,
    k_a: float,
    k_r: float | None,
    cap: float,
) -> np.ndarray:
    """``A`` of ``fdt`` (``k_r`` None: ``K_A·R_G``) or ``fdt_apf`` (``K_A·R_G + Σ K_R/R_On``),
    capped at ``cap``; blocked cells are ``cap``. Rows top first, like ``env.blocked``."""
    field = attraction(env, goal, k_a)
    if k_r is not None and k_r > 0 and env.blocked.any():
        field = field + repulsion(env, k_r)
    capped: np.ndarray = np.minimum(field, cap)
    capped[env.blocked] = cap
    return capped


# -- the agent ----------------------------------------------------------------------------


@njit(cache=True)
def _look_value(
    field: np.ndarray,
    blocked: np.ndarray,
    visits: np.ndarray,
    row: int,
    col: int,
    heading: int,
    diagonal_ok: int,
    visit_penalty: float,
) -> float:
    """A at the neighbour in direction ``heading``, or WALL if the agent may not go there.
    ``diagonal_ok``: 0 = no diagonal moves, 1 = both orthogonal cells free, 2 = at least one."""
    h, w = blocked.shape
    dr = HEADING_DROW[heading]
    dc = HEADING_DCOL[heading]
    r = row + dr
    c = col + dc
    if r < 0 or c < 0 or r >= h or c >= w or blocked[r, c]:
        return WALL
    if dr != 0 and dc != 0:
        free_a = not blocked[row + dr, col]
        free_b = not blocked[row, col + dc]
        if diagonal_ok == 0 or (diagonal_ok == 1 and not (free_a and free_b)):
            return WALL
        if not (free_a or free_b):
            return WALL
    return float(field[r, c] + visit_penalty * visits[r, c])


@njit(cache=True)
def walk(
    field: np.ndarray,
    blocked: np.ndarray,
    visits: np.ndarray,
    cells: np.ndarray,
    state: np.ndarray,
    best: np.ndarray,
    goal_row: int,
    goal_col: int,
    goal_u: float,
    goal_v: float,
    shape: TreeShape,
    diagonal_ok: int,
    visit_penalty: float,
    stop_on_revisit: bool,
    patience: int,
    max_steps: int,
    chunk: int,
) -> int:
    """Move the agent at most ``chunk`` times; all state lives in the arrays (resumable).

    ``cells[i]`` is the cell after move i (``cells[0]`` the start), ``state`` holds row, col,
    heading, steps and moves-without-progress, ``best[0]`` the closest distance to the goal so
    far (cell units). Returns a kernel code (RUNNING after ``chunk`` moves).
    """
    looks = np.empty(5)
    work = np.empty(5)
    row = state[S_ROW]
    col = state[S_COL]
    heading = state[S_HEADING]
    steps = state[S_STEPS]
    stall = state[S_STALL]
    code = RUNNING
    for _ in range(chunk):
        if row == goal_row and col == goal_col:
            code = REACHED
            break
        if steps >= max_steps:
            code = OUT_OF_STEPS
            break
        for i in range(5):  # A1..A5: left, 45° left, front, 45° right, right
            looks[i] = _look_value(
                field, blocked, visits, row, col, (heading + 2 - i) % 8, diagonal_ok, visit_penalty
            )
        choice = -1
        if looks.min() >= WALL:
            heading = (heading + 4) % 8  # dead end ahead: turn around, then look again
            for i in range(5):
                looks[i] = _look_value(
                    field,
                    blocked,
                    visits,
                    row,
                    col,
                    (heading + 2 - i) % 8,
                    diagonal_ok,
                    visit_penalty,
                )
        x, y = decide_into(looks, shape, work)
        alpha = steering_angle(x, y)
        nearest = np.inf
        for i in (2, 1, 3, 0, 4):  # ties go to the front, then the 45° looks
            if looks[i] < WALL:
                off = abs(alpha - (2 - i) * (math.pi / 4.0))
                if off < nearest - 1e-12:
                    nearest = off
                    choice = i
        if choice < 0:
            code = NO_PROGRESS  # boxed in on all eight sides (cannot happen on a connected map)
            break
        new_heading = (heading + 2 - choice) % 8
        r = row + HEADING_DROW[new_heading]
        c = col + HEADING_DCOL[new_heading]
        if stop_on_revisit and visits[r, c] > 0:
            code = REVISIT
            break
        row = r
        col = c
        heading = new_heading
        steps += 1
        visits[row, col] += 1
        cells[steps, 0] = row
        cells[steps, 1] = col
        dist = math.hypot(col + 0.5 - goal_u, row + 0.5 - goal_v)
        if dist < best[0] - 1e-12:
            best[0] = dist
            stall = 0
        else:
            stall += 1
            if patience > 0 and stall >= patience:
                code = NO_PROGRESS
                break
    state[S_ROW] = row
    state[S_COL] = col
    state[S_HEADING] = heading
    state[S_STEPS] = steps
    state[S_STALL] = stall
    if code == RUNNING and row == goal_row and col == goal_col:
        code = REACHED
    return code


def initial_heading(
    env: GridEnv, start: tuple[int, int], goal: tuple[float, float], *, step: int = 1
) -> int:
    """The heading (0..7, counter-clockwise from east; a multiple of ``step``) nearest to the
    direction of the goal."""
    ((x, y),) = env.cell_centers(np.array([start]))
    angle = math.atan2(goal[1] - y, goal[0] - x)
    return int(round(angle / (step * math.pi / 4.0))) * step % 8


STOP_MESSAGES = {
    REVISIT: "the agent would revisit a cell (local minimum)",
    NO_PROGRESS: "no progress towards the goal for `patience` moves (local minimum)",
    OUT_OF_STEPS: "goal not reached within max_steps (local minimum)",
}


def _plan(
    problem: Problem,
    common: FuzzyCommon,
    *,
    k_r: float | None,
    visit_penalty: float,
    stop_on_revisit: bool,
    patience: int,
    budget: Budget,
) -> PlanResult:
    env = problem.env
    assert isinstance(env, GridEnv)
    shape = tree_shape(common)
    stop = budget.exhausted()
    if stop is not None:
        return PlanResult(stop, message="budget exhausted before the first move")
    start = env.cell_of(problem.start)
    goal = env.cell_of(problem.goal)
    assert start is not None and goal is not None  # validated by the runner
    k_a = common.k_a or auto_k_a(env, common.cap)
    field = environment_matrix(env, problem.goal, k_a=k_a, k_r=k_r, cap=common.cap)

    if problem.motion.connectivity == 8:
        diagonal_ok = 2 if problem.motion.allow_corner_cutting else 1
    else:
        diagonal_ok = 0
    heading = initial_heading(env, start, problem.goal, step=1 if diagonal_ok else 2)
    blocked = np.ascontiguousarray(env.blocked)
    visits = np.zeros(env.shape, dtype=np.int64)
    visits[start] = 1
    cells = np.empty((common.max_steps + 1, 2), dtype=np.int64)
    cells[0] = start
    state = np.array([start[0], start[1], heading, 0, 0], dtype=np.int64)
    ((goal_u, goal_v),) = env.to_grid_coords(np.array([problem.goal]))
    ((su, sv),) = env.to_grid_coords(np.array([env.cell_centers(np.array([start]))[0]]))
    best = np.array([math.hypot(su - goal_u, sv - goal_v)])

    code = RUNNING
    while code == RUNNING:
        code = walk(
            field,
            blocked,
            visits,
            cells,
            state,
            best,
            goal[0],
            goal[1],
            goal_u,
            goal_v,
            shape,
            diagonal_ok,
            visit_penalty,
            stop_on_revisit,
            patience,
            common.max_steps,
            CHUNK,
        )
        if code == RUNNING:
            stop = budget.exhausted()
            if stop is not None:
                break

    steps = int(state[S_STEPS])
    trajectory = cells[: steps + 1].copy()
    centres = env.cell_centers(trajectory)
    dist = np.hypot(centres[:, 0] - problem.goal[0], centres[:, 1] - problem.goal[1])
    extras: dict[str, Any] = {"steps": steps, "distance_to_goal": dist.tolist()}
    if common.include_field:
        extras["field"] = field.tolist()
    if code == RUNNING:  # budget ran out mid-walk
        assert stop is not None
        return PlanResult(stop, extras=extras, message=f"budget exhausted after {steps} moves")
    if code == REACHED:
        return PlanResult(Status.SOLVED, path=centres, cells=trajectory, extras=extras)
    return PlanResult(
        Status.LOCAL_MINIMUM,
        path=centres,
        cells=trajectory,
        extras=extras,
        message=f"{STOP_MESSAGES[code]} after {steps} moves",
    )


def plan_fdt(
    problem: Problem, params: FdtParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    """``fdt``: the tree on the unweighted matrix ``K_A·R_G``; stops at the first revisit."""
    return _plan(
        problem,
        params,
        k_r=None,
        visit_penalty=0.0,
        stop_on_revisit=True,
        patience=params.patience,
        budget=budget,
    )


def plan_fdt_apf(
    problem: Problem, params: FdtApfParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    """``fdt_apf``: the tree on the potential-field matrix, escaping basins by visit penalties."""
    env = problem.env
    assert isinstance(env, GridEnv)
    k_r = params.k_r or auto_k_r(env, params.cap)
    return _plan(
        problem,
        params,
        k_r=k_r,
        visit_penalty=params.visit_penalty,
        stop_on_revisit=False,
        patience=0,
        budget=budget,
    )
