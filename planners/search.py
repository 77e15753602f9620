"""Exact grid searches: A*, Dijkstra and Theta*, one compiled search loop.

Citations: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic Determination
of Minimum Cost Paths", IEEE Trans. SSC 4(2), 1968 (A*); E. W. Dijkstra, "A Note on Two Problems
in Connexion with Graphs", Numerische Mathematik 1, 1959; A. Nash, K. Daniel, S. Koenig,
A. Felner, "Theta*: Any-Angle Path Planning on Grids", AAAI 2007. Not from the seeds
(ALGORITHMS.md §1, the yardsticks); choices the papers leave open, one line each:
- moves per ``problem.motion`` (ALGORITHMS.md §0): costs 1 and √2 cells, no corner cutting by
  default; the heuristic is octile for 8-connectivity, Manhattan for 4, Euclidean for Theta*.
- ties on f are broken towards the smaller h (deeper nodes), then by the heap's fixed order,
  so the same problem always gives the same path.
- closed nodes are never reopened (exact for consistent heuristics; Theta* as printed).
- Theta* differs only in its relaxation (the paper's "path 2"): when the parent of the expanded
  cell sees the neighbour (the shared ``cells_visible``), the neighbour is relaxed from it.

Strategy: the free cells live in a flat ``uint8`` array padded by one blocked ring, so a move
is one index offset with no bounds test; the same array holds each cell's search state. Open
is a 4-ary heap of (f, h, flat index), indexed (each open cell's slot in ``pos``) so that a
shorter way to an open cell decreases its key in place (lazy deletion left ~40 % of the pops
stale on a 10 % random map); the driver grows it when full. The best new successor of an
expansion that strictly precedes every heap entry is the next pop either way, so it is held in
one slot instead of pushed and popped (on open ground most expansions continue that way).
numba cannot read the clock, so the kernel is resumable: it runs at most ``chunk`` expansions
per call with all its state in arrays (the held entry goes back into the heap on return), and
the Python driver checks the budget between calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from planners.grid import GridEnv, cells_visible, motion_offsets
from planners.params import NoParams, param
from planners.problem import Budget, Motion, PlanResult, Problem, Status

CHUNK = 8192  # expansions per kernel call between budget checks

# Heuristic kinds (cell units).
H_ZERO, H_OCTILE, H_MANHATTAN, H_EUCLIDEAN = 0, 1, 2, 3
# Kernel return codes.
RUNNING, FOUND, OPEN_EMPTY, HEAP_FULL = 0, 1, 2, 3
# Cell states in the kernel's one flat array.
BLOCKED, UNSEEN, OPEN, CLOSED = 0, 1, 2, 3
ARITY = 4  # children per heap node: shallower than binary, measured faster on 1000x1000 grids

_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class AStarParams:
    heuristic_weight: float = param(
        1.0,
        doc="Weight w on the heuristic (f = g + w·h); 1 is exact A*, w > 1 expands fewer cells "
        "and returns a path at most w times the optimum.",
        ge=1.0,
        le=10.0,
    )


# -- the kernel ----------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _before(fa: float, ha: float, fb: float, hb: float) -> bool:
    """Heap order: f, then h. Bitwise, not short-circuit: branch-free, measured ~30 % faster."""
    return (fa < fb) | ((fa == fb) & (ha < hb))


@njit(cache=True, inline="always")
def _heuristic(kind: int, dr: int, dc: int) -> float:
    if kind == H_ZERO:
        return 0.0
    ar = abs(dr)
    ac = abs(dc)
    if kind == H_OCTILE:
        return (ar + ac) + (1.4142135623730951 - 2.0) * min(ar, ac)
    if kind == H_MANHATTAN:
        return float(ar + ac)
    return math.sqrt(float(ar * ar + ac * ac))


@njit(cache=True, inline="always")
def _sift_up(
    heap_key: np.ndarray,
    heap_node: np.ndarray,
    pos: np.ndarray,
    i: int,
    f: float,
    h: float,
    node: int,
) -> None:
    """Place ``node`` with key (f, h) at slot ``i`` or above (a push at ``i == size``, or a
    decrease-key at ``i == pos[node]``)."""
    while i > 0:
        p = (i - 1) // ARITY
        if not _before(f, h, heap_key[p, 0], heap_key[p, 1]):
            break
        heap_key[i, 0] = heap_key[p, 0]
        heap_key[i, 1] = heap_key[p, 1]
        moved = heap_node[p]
        heap_node[i] = moved
        pos[moved] = i
        i = p
    heap_key[i, 0] = f
    heap_key[i, 1] = h
    heap_node[i] = node
    pos[node] = i


@njit(cache=True)
def _expand(
    cell: np.ndarray,  # uint8 padded flat grid: BLOCKED / UNSEEN / OPEN / CLOSED
    blocked: np.ndarray,  # bool (H, W), unpadded, for Theta*'s line of sight
    moves: np.ndarray,  # int64 (K, 5): offset, side a, side b, drow, dcol (see _move_table)
    costs: np.ndarray,  # float64 (K,)
    conf: np.ndarray,  # int64: padded width, goal, heuristic kind, theta, max pinched sides
    weight: float,
    g: np.ndarray,  # float64 padded
    parent: np.ndarray,  # int32 padded
    pos: np.ndarray,  # int32 padded: heap slot of each OPEN cell
    heap_key: np.ndarray,  # float64 (capacity, 2): f, h
    heap_node: np.ndarray,  # int32 (capacity,)
    counters: np.ndarray,  # int64: heap size, expanded
    chunk: int,
) -> int:
    width = conf[0]
    goal = conf[1]
    hkind = conf[2]
    theta = conf[3] != 0
    max_pinched = conf[4]
    goal_r = goal // width
    goal_c = goal - goal_r * width
    nmoves = moves.shape[0]
    capacity = heap_key.shape[0]
    size = counters[0]
    expanded = counters[1]
    done = 0
    code = RUNNING
    side_free = np.zeros(4, dtype=np.bool_)
    held = -1  # a new successor that is strictly the next pop, kept out of the heap
    best_f = best_h = 0.0
    while done < chunk:
        if size + nmoves + 1 > capacity:  # room for one expansion's pushes and the held one
            code = HEAP_FULL
            break
        if held >= 0:
            node = held
            held = -1
        else:
            if size == 0:
                code = OPEN_EMPTY
                break
            # Pop the root, then sift the last entry down from the root (hole method).
            node = heap_node[0]
            size -= 1
            if size > 0:
                lf = heap_key[size, 0]
                lh = heap_key[size, 1]
                i = 0
                while True:
                    first = ARITY * i + 1
                    if first >= size:
                        break
                    best = first
                    bf = heap_key[first, 0]
                    bh = heap_key[first, 1]
                    for j in range(first + 1, min(first + ARITY, size)):
                        if _before(heap_key[j, 0], heap_key[j, 1], bf, bh):
                            best = j
                            bf = heap_key[j, 0]
                            bh = heap_key[j, 1]
                    if not _before(bf, bh, lf, lh):
                        break
                    heap_key[i, 0] = bf
                    heap_key[i, 1] = bh
                    moved = heap_node[best]
                    heap_node[i] = moved
                    pos[moved] = i
                    i = best
                heap_key[i, 0] = lf
                heap_key[i, 1] = lh
                last = heap_node[size]
                heap_node[i] = last
                pos[last] = i
        cell[node] = CLOSED
        expanded += 1
        done += 1
        if node == goal:
            code = FOUND
            break
        r = node // width
        c = node - r * width
        g_node = g[node]
        from_parent = False
        up = node
        up_r = up_c = 0
        g_up = 0.0
        if theta:  # only Theta* reads the parent: a random access A* need not pay
            up = parent[node]
            from_parent = up != node
            up_r = up // width
            up_c = up - up_r * width
            g_up = g[up]
        for k in range(nmoves):
            nb = node + moves[k, 0]
            seen = cell[nb]
            if k < 4:
                side_free[k] = seen != BLOCKED  # orthogonal moves come first
            if seen == BLOCKED or seen == CLOSED:
                continue
            if k >= 4:  # a diagonal: count the blocked orthogonal cells it passes
                pinched = (not side_free[moves[k, 1]]) + (not side_free[moves[k, 2]])
                if pinched > max_pinched:
                    continue
            nr = r + moves[k, 3]
            nc = c + moves[k, 4]
            cand = g_node + costs[k]
            via = node
            if from_parent and cells_visible(blocked, up_r - 1, up_c - 1, nr - 1, nc - 1):
                cand = g_up + math.sqrt(float((nr - up_r) ** 2 + (nc - up_c) ** 2))
                via = up
            if seen == OPEN and cand >= g[nb]:
                continue
            g[nb] = cand
            parent[nb] = via
            h = _heuristic(hkind, goal_r - nr, goal_c - nc)
            f = cand + weight * h
            if seen == OPEN:  # a shorter way to a cell in the heap: decrease its key in place
                _sift_up(heap_key, heap_node, pos, pos[nb], f, h, nb)
                continue
            cell[nb] = OPEN
            if held < 0:
                held, best_f, best_h = nb, f, h
            elif _before(f, h, best_f, best_h):
                _sift_up(heap_key, heap_node, pos, size, best_f, best_h, held)
                size += 1
                held, best_f, best_h = nb, f, h
            else:
                _sift_up(heap_key, heap_node, pos, size, f, h, nb)
                size += 1
        # The best new successor skips the heap only when it strictly precedes every entry
        # there (so it is popped next either way); on ties it goes in, to keep the heap's order.
        if held >= 0 and size > 0 and not _before(best_f, best_h, heap_key[0, 0], heap_key[0, 1]):
            _sift_up(heap_key, heap_node, pos, size, best_f, best_h, held)
            size += 1
            held = -1
    if held >= 0:
        _sift_up(heap_key, heap_node, pos, size, best_f, best_h, held)
        size += 1
    counters[0] = size
    counters[1] = expanded
    return code


@njit(cache=True)
def _trace(parent: np.ndarray, start: int, goal: int, width: int) -> np.ndarray:
    """Cells ``(N, 2)`` (row, col of the unpadded grid) from start to goal."""
    n = 1
    node = goal
    while node != start:
        node = parent[node]
        n += 1
    cells = np.empty((n, 2), dtype=np.int64)
    node = goal
    for i in range(n - 1, -1, -1):
        r = node // width
        cells[i, 0] = r - 1
        cells[i, 1] = node - r * width - 1
        node = parent[node]
    return cells


# -- the driver ----------------------------------------------------------------------------


def _move_table(motion: Motion, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Per move: flat offset, the two orthogonal moves a diagonal passes, drow, dcol; and costs.

    The four orthogonal moves come first, so the kernel knows which orthogonal neighbours are
    free before it tries a diagonal. A diagonal may pass no blocked orthogonal cell, or one when
    corner cutting is allowed: never two, as the line-of-sight rule forbids passing between
    cells touching at a corner.
    """
    offsets = motion_offsets(motion)
    dr, dc = offsets[:, 0], offsets[:, 1]
    ortho = [tuple(o) for o in offsets[:4].tolist()]
    assert all(abs(a) + abs(b) == 1 for a, b in ortho)
    pairs = list(zip(dr.tolist(), dc.tolist(), strict=True))
    side_a = [ortho.index((r, 0)) if r and c else 0 for r, c in pairs]
    side_b = [ortho.index((0, c)) if r and c else 0 for r, c in pairs]
    moves = np.column_stack([dr * width + dc, side_a, side_b, dr, dc]).astype(np.int64)
    costs = np.where((dr != 0) & (dc != 0), _SQRT2, 1.0)
    return moves, costs


def grid_search(
    env: GridEnv,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    motion: Motion,
    heuristic: int,
    weight: float = 1.0,
    theta: bool = False,
    budget: Budget | None = None,
    chunk: int = CHUNK,
    heap_capacity: int = 1 << 14,
) -> PlanResult:
    """Search from cell ``start`` to cell ``goal`` (``(row, col)``, both free).

    ``heuristic`` is one of ``H_*`` (cell units, scaled by ``weight``); ``theta`` switches on
    Theta*'s line-of-sight relaxation. The budget's deadline and stop flag are checked every
    ``chunk`` expansions; a search is one iteration, so ``max_iterations`` does not cut it short
    (``max_iterations=0`` stops it before the first expansion).
    """
    budget = budget or Budget()
    stop = budget.exhausted(0)
    if stop is not None:
        return PlanResult(stop, expanded=0)
    h, w = env.shape
    width = w + 2
    padded = np.zeros((h + 2, width), dtype=np.uint8)  # the padding ring stays BLOCKED
    padded[1:-1, 1:-1] = ~env.blocked  # True -> 1 == UNSEEN, False -> 0 == BLOCKED
    cell = padded.ravel()
    n = cell.shape[0]
    s = (start[0] + 1) * width + start[1] + 1
    t = (goal[0] + 1) * width + goal[1] + 1
    moves, costs = _move_table(motion, width)
    max_pinched = 1 if motion.allow_corner_cutting else 0
    conf = np.array([width, t, heuristic, int(theta), max_pinched], dtype=np.int64)
    g = np.empty(n)  # read only where cell is OPEN or CLOSED
    parent = np.empty(n, dtype=np.int32)
    pos = np.empty(n, dtype=np.int32)  # read only where cell is OPEN
    heap_key = np.empty((heap_capacity, 2))  # grown by doubling when full
    heap_node = np.empty(heap_capacity, dtype=np.int32)
    g[s], parent[s], cell[s] = 0.0, s, OPEN
    heap_key[0], heap_node[0], pos[s] = 0.0, s, 0
    counters = np.array([1, 0], dtype=np.int64)
    blocked = np.ascontiguousarray(env.blocked, dtype=np.bool_)
    while True:
        code = _expand(
            cell, blocked, moves, costs, conf, weight, g, parent, pos, heap_key, heap_node,
            counters, chunk,
        )  # fmt: skip
        expanded = int(counters[1])
        if code == FOUND:
            cells = _trace(parent, s, t, width)
            return PlanResult(
                Status.SOLVED, path=env.cell_centers(cells), cells=cells, expanded=expanded
            )
        if code == OPEN_EMPTY:
            return PlanResult(Status.NO_VALID_PATH, expanded=expanded, message="open set empty")
        if code == HEAP_FULL:
            heap_key = np.concatenate([heap_key, np.empty_like(heap_key)])
            heap_node = np.concatenate([heap_node, np.empty_like(heap_node)])
            continue
        stop = budget.exhausted(0)
        if stop is not None:
            return PlanResult(stop, expanded=expanded, message="budget exhausted during search")


def _cells(problem: Problem) -> tuple[GridEnv, tuple[int, int], tuple[int, int]]:
    env = problem.env
    if not isinstance(env, GridEnv):
        raise TypeError("grid planners need a GridEnv (planners.runner converts maps)")
    start, goal = env.cell_of(problem.start), env.cell_of(problem.goal)
    if start is None or goal is None:
        raise ValueError("start/goal outside the map; planners.runner validates them first")
    return env, start, goal


def _octile_kind(motion: Motion) -> int:
    return H_OCTILE if motion.connectivity == 8 else H_MANHATTAN


def plan_astar(
    problem: Problem, params: AStarParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    """A* (Hart, Nilsson, Raphael 1968) with the octile heuristic."""
    env, start, goal = _cells(problem)
    kind = _octile_kind(problem.motion)
    return grid_search(
        env, start, goal, motion=problem.motion, heuristic=kind,
        weight=params.heuristic_weight, budget=budget,
    )  # fmt: skip


def plan_dijkstra(
    problem: Problem, params: NoParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    """Dijkstra (1959): the same loop without a heuristic."""
    env, start, goal = _cells(problem)
    return grid_search(env, start, goal, motion=problem.motion, heuristic=H_ZERO, budget=budget)


def plan_theta_star(
    problem: Problem, params: NoParams, *, rng: np.random.Generator, budget: Budget
) -> PlanResult:
    """Theta* (Nash, Daniel, Koenig, Felner 2007): A*'s loop with the line-of-sight relaxation."""
    env, start, goal = _cells(problem)
    return grid_search(
        env, start, goal, motion=problem.motion, heuristic=H_EUCLIDEAN, theta=True,
        budget=budget,
    )  # fmt: skip
