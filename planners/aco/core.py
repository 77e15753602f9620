"""The shared ant-colony loop: ant construction, evaporation, deposit, convergence, budget.

A colony runs on a *fixed-degree graph*: nodes ``0..n-1``, each with ``K`` neighbour slots
(``neighbours[i, k]`` is a node or ``-1``), ``edge_length[i, k]`` in metres. Pheromone lives
**per node** (``τ`` of shape ``(n,)``; seeds 002 and 004 store it per grid cell) or **per
directed edge** (``(n, K)``), whichever shape the initial pheromone has. A variant is a
``ColonyRules`` value – its hooks are arrays and small callables the loop consults, never
subclasses:

- ``initial_pheromone`` – ``τ0``, ``(n,)`` or ``(n, K)``;
- ``heuristic`` – ``(n, K)`` static move weight (already raised to ``β``);
- ``turn_weight`` – ``(K + 1, K)`` factor of the previous slot (row 0: first move) and the
  next one (the angle factor; all ones for the classic colony);
- ``field`` and ``field_gain(k)`` – the extra transition factor ``exp(field_gain(k) · field[i, k])``
  (potential field of seed 004; ``field_gain`` returns 0 to switch it off);
- ``deposit(lengths, turns, k, rng)`` – ``Δτ`` of each arriving ant;
- ``tau_bounds`` – pheromone is clipped to ``[lo, hi]`` after each update.

Transition: ``P(i → j = neighbours[i, k]) ∝ τ^α · heuristic[i, k] · turn_weight[prev + 1, k] ·
exp(field_gain · field[i, k])`` over unvisited neighbours (tabu list = the ant's path). An ant
with no allowed neighbour is discarded for the iteration. Update after all ants:
``τ ← (1 − evaporation)·τ + Σ_k Δτ^k`` on every node (or move) of ant k's walk, then clipped.
(``τ`` is ``τ_j`` of the target node, or ``τ_ij`` of the move.)

Randomness: every random number comes from the caller's ``numpy.random.Generator``: each
iteration draws a block of uniforms that the compiled walk consumes in order (one per step); if
a long iteration exhausts the block, the walk stops at that ant, a new block is drawn and that
ant starts again – so a run is a pure function of the seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from planners.problem import Budget, Convergence, Status

DepositRule = Callable[[np.ndarray, np.ndarray, int, np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class ColonyGraph:
    """Fixed-degree graph the ants walk: ``neighbours``/``edge_length`` are ``(n, K)``."""

    neighbours: np.ndarray  # int64, -1 = no edge in this slot
    edge_length: np.ndarray  # float64 metres
    start: int
    goal: int

    @property
    def size(self) -> int:
        return int(self.neighbours.shape[0])


@dataclass(frozen=True)
class ColonyRules:
    """A variant's hooks (see the module docstring)."""

    initial_pheromone: np.ndarray
    heuristic: np.ndarray
    turn_weight: np.ndarray
    field: np.ndarray
    field_gain: Callable[[int], float]
    deposit: DepositRule
    tau_bounds: tuple[float, float] = (0.0, np.inf)


@dataclass
class ColonyRun:
    """Outcome of ``run_colony``: the best walk (node ids) and the history."""

    best_nodes: np.ndarray | None
    best_length: float
    best_turns: int
    convergence: Convergence
    stopped: Status | None  # budget status that ended the run early, if any
    elite: list[np.ndarray] = field(default_factory=list)  # shortest distinct walks, best first
    pheromone: np.ndarray | None = None  # τ after the last update


def run_colony(
    graph: ColonyGraph,
    rules: ColonyRules,
    *,
    ants: int,
    iterations: int,
    alpha: float,
    evaporation: float,
    rng: np.random.Generator,
    budget: Budget,
    elite_size: int = 1,
) -> ColonyRun:
    """Run ``iterations`` colony iterations of ``ants`` ants (fewer if the budget runs out).

    Iteration numbers ``k`` passed to the hooks are 1-based (``k = iterations`` is the last).
    The budget is checked before and reported after every iteration.
    """
    t0 = time.perf_counter()
    n = graph.size
    tau = np.array(rules.initial_pheromone, dtype=np.float64, copy=True)
    lo, hi = rules.tau_bounds
    on_edges = tau.ndim == 2
    targets = np.maximum(graph.neighbours, 0)
    # One iteration's walks, back to back: ant a's nodes are nodes[offset[a]:offset[a + 1]]
    # (empty when it hit a dead end) and slots[i] is the move from nodes[i] to nodes[i + 1].
    capacity = ants * min(n, 64 + 8 * int(np.sqrt(n)))
    nodes = np.empty(capacity, dtype=np.int32)
    slots = np.empty(capacity, dtype=np.int32)
    offset = np.zeros(ants + 1, dtype=np.int64)
    lengths = np.empty(ants)
    turns = np.zeros(ants, dtype=np.int64)
    visited = np.zeros(n, dtype=np.bool_)
    block = ants * min(n, 32 + 4 * int(np.sqrt(n)))
    history = Convergence.empty(iterations)
    best_nodes: np.ndarray | None = None
    best_length, best_turns = np.inf, 0
    stopped: Status | None = None
    elite: list[tuple[float, np.ndarray]] = []
    done = 0
    for it in range(iterations):
        stopped = budget.exhausted(it)
        if stopped is not None:
            break
        k = it + 1
        tau_alpha = tau**alpha if on_edges else (tau**alpha)[targets]
        gain = float(rules.field_gain(k))
        first = 0
        while first < ants:
            uniforms = rng.random(block)
            first = walk_colony(
                graph.neighbours,
                graph.edge_length,
                rules.heuristic,
                rules.turn_weight,
                rules.field,
                gain,
                tau_alpha,
                graph.start,
                graph.goal,
                first,
                uniforms,
                visited,
                nodes,
                slots,
                offset,
                lengths,
                turns,
            )
            if first < 0:  # out of room: grow the buffer, walk that ant again
                first = -first - 1
                size = max(2 * len(nodes), int(offset[first]) + n)
                nodes, slots = np.resize(nodes, size), np.resize(slots, size)
        path_len = np.diff(offset)
        arrived = path_len > 0
        amounts = np.zeros(ants)
        if arrived.any():
            amounts[arrived] = rules.deposit(lengths[arrived], turns[arrived], k, rng)
        tau *= 1.0 - evaporation
        if on_edges:
            deposit_edges(tau, nodes, slots, offset, amounts)
        else:
            deposit_nodes(tau, nodes, offset, amounts)
        np.clip(tau, lo, hi, out=tau)
        if arrived.any():
            winner = int(np.flatnonzero(arrived)[np.argmin(lengths[arrived])])
            if lengths[winner] < best_length:
                best_length = float(lengths[winner])
                best_turns = int(turns[winner])
                best_nodes = nodes[offset[winner] : offset[winner + 1]].astype(np.int64)
            _update_elite(elite, nodes, offset, lengths, arrived, elite_size)
            history.iteration_best[it] = lengths[winner]
            history.mean_length[it] = lengths[arrived].mean()
        history.best_length[it] = best_length if best_nodes is not None else np.nan
        history.arrived_fraction[it] = arrived.mean()
        history.elapsed_ms[it] = (time.perf_counter() - t0) * 1000.0
        done = k
        budget.report(k, best_length if best_nodes is not None else None)
    return ColonyRun(
        best_nodes,
        best_length,
        best_turns,
        history.truncated(done),
        stopped,
        [walk for _, walk in elite],
        tau,
    )


def _update_elite(
    elite: list[tuple[float, np.ndarray]],
    nodes: np.ndarray,
    offset: np.ndarray,
    lengths: np.ndarray,
    arrived: np.ndarray,
    size: int,
) -> None:
    """Keep the ``size`` shortest distinct walks seen so far (ties: first seen first)."""
    for a in np.flatnonzero(arrived)[np.argsort(lengths[arrived], kind="stable")]:
        length = float(lengths[a])
        if len(elite) >= size and length >= elite[-1][0]:
            return
        walk = nodes[offset[a] : offset[a + 1]]
        if any(abs(length - seen) < 1e-9 and np.array_equal(walk, w) for seen, w in elite):
            continue
        elite.append((length, walk.astype(np.int64)))
        elite.sort(key=lambda item: item[0])
        del elite[size:]


@njit(cache=True)
def walk_colony(
    neighbours: np.ndarray,
    edge_length: np.ndarray,
    heuristic: np.ndarray,
    turn_weight: np.ndarray,
    field: np.ndarray,
    field_gain: float,
    tau_alpha: np.ndarray,
    start: int,
    goal: int,
    first_ant: int,
    uniforms: np.ndarray,
    visited: np.ndarray,
    nodes: np.ndarray,
    slots: np.ndarray,
    offset: np.ndarray,
    lengths: np.ndarray,
    turns: np.ndarray,
) -> int:
    """Walk ants ``first_ant..`` of one iteration (``tau_alpha`` is ``τ^α`` per move, ``(n, K)``).

    Returns the number of ants when all are done; ``a`` when ``uniforms`` ran out at ant ``a``
    (draw more and resume there); ``-(a + 1)`` when ``nodes`` is full at ant ``a`` (grow it and
    resume there). Writes ant a's walk to ``nodes[offset[a]:offset[a + 1]]`` (start to goal;
    empty when it hit a dead end), the move slots to ``slots``, ``lengths[a]`` (metres, NaN
    unless it arrived) and ``turns[a]`` (slot changes). ``visited`` is all False on return.
    """
    n_ants = offset.shape[0] - 1
    n_slots = neighbours.shape[1]
    capacity = nodes.shape[0]
    weights = np.empty(n_slots)
    pos = 0
    for ant in range(first_ant, n_ants):
        base = offset[ant]
        if base >= capacity:
            return -(ant + 1)
        cur = start
        prev = -1
        nodes[base] = start
        visited[start] = True
        m = 1
        length = 0.0
        n_turns = 0
        arrived = cur == goal
        status = 0  # 0 walking, 1 out of random numbers, 2 out of room
        while not arrived:
            total = 0.0
            for k in range(n_slots):
                j = neighbours[cur, k]
                w = 0.0
                if j >= 0 and not visited[j]:
                    w = tau_alpha[cur, k] * heuristic[cur, k] * turn_weight[prev + 1, k]
                    if field_gain != 0.0:
                        w *= np.exp(field_gain * field[cur, k])
                weights[k] = w
                total += w
            if not total > 0.0:
                break  # dead end: the ant is discarded
            if pos >= uniforms.shape[0]:
                status = 1
                break
            if base + m >= capacity:
                status = 2
                break
            target = uniforms[pos] * total
            pos += 1
            chosen = -1
            acc = 0.0
            for k in range(n_slots):
                if weights[k] > 0.0:
                    chosen = k
                    acc += weights[k]
                    if acc > target:
                        break
            if prev >= 0 and chosen != prev:
                n_turns += 1
            length += edge_length[cur, chosen]
            slots[base + m - 1] = chosen
            cur = neighbours[cur, chosen]
            prev = chosen
            visited[cur] = True
            nodes[base + m] = cur
            m += 1
            arrived = cur == goal
        for i in range(m):
            visited[nodes[base + i]] = False
        if status == 1:
            return ant
        if status == 2:
            return -(ant + 1)
        if arrived:
            offset[ant + 1] = base + m
            lengths[ant] = length
            turns[ant] = n_turns
        else:
            offset[ant + 1] = base
            lengths[ant] = np.nan
            turns[ant] = 0
    return int(n_ants)


@njit(cache=True)
def deposit_nodes(
    tau: np.ndarray, nodes: np.ndarray, offset: np.ndarray, amounts: np.ndarray
) -> None:
    """``τ[node] += amounts[a]`` for every node of ant ``a``'s walk (arrived ants only)."""
    for a in range(offset.shape[0] - 1):
        for i in range(offset[a], offset[a + 1]):
            tau[nodes[i]] += amounts[a]


@njit(cache=True)
def deposit_edges(
    tau: np.ndarray,
    nodes: np.ndarray,
    slots: np.ndarray,
    offset: np.ndarray,
    amounts: np.ndarray,
) -> None:
    """``τ[node, slot] += amounts[a]`` for every move of ant ``a``'s walk (arrived ants only)."""
    for a in range(offset.shape[0] - 1):
        for i in range(offset[a], offset[a + 1] - 1):
            tau[nodes[i], slots[i]] += amounts[a]
