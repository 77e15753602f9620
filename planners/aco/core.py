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
from dataclasses import dataclass
from typing import Any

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


DEPOSITS = ("paper", "iteration_best", "best_so_far", "mmas")


@dataclass(frozen=True)
class Learning:
    """How the colony learns: who deposits, pheromone bounds, restarts, dead ends.

    - ``deposit``: ``paper`` – every arriving ant deposits its ``Δτ`` (seeds 002/004 as
      printed); ``iteration_best`` – only the iteration's shortest walk; ``best_so_far`` – only
      the shortest walk found so far; ``mmas`` – MAX–MIN ant system (Stützle & Hoos 2000): the
      iteration-best walk, and every ``best_every``-th iteration the best-so-far walk. The
      best-so-far walk is the answer's walk (shortest final stage after ``finish``).
    - ``adaptive_bounds`` (MAX–MIN): ``τ_max = Δτ_best / evaporation`` (the steady state of a
      walk that deposits every iteration), ``τ_min = tau_ratio · τ_max``; ``τ`` starts at (and
      restarts to) the initial pheromone rescaled so its largest value is ``τ_max``, once the
      first ant has arrived. Otherwise ``rules.tau_bounds`` is used as given.
    - ``restart_after``: iterations without a shorter walk before ``τ`` is reset (0: never).
    - ``backtrack``: an ant at a dead end steps back instead of being discarded.
    - ``finish_top``: how many of each iteration's shortest distinct walks go through
      ``finish`` (the planner's smoothing); the answer is the shortest final stage.
    - ``learn_final``: the iteration-best deposit goes to the walk with the shortest final
      stage among those ``finish_top`` (otherwise to the shortest walk); with
      ``finish_top = 1`` the two are the same walk.
    """

    deposit: str = "paper"
    adaptive_bounds: bool = False
    tau_ratio: float = 0.01
    best_every: int = 5
    restart_after: int = 0
    backtrack: bool = False
    finish_top: int = 1
    learn_final: bool = False


PAPER = Learning()

# finish(walk nodes) -> (final-stage length, payload): the planner's post-processing of a walk
# (e.g. smoothing); the run keeps the payload of the shortest final stage.
FinishRule = Callable[[np.ndarray], tuple[float, Any]]


@dataclass
class ColonyRun:
    """Outcome of ``run_colony``: the answer's walk (node ids), its final stage and the history.

    ``best_nodes`` is the walk whose final stage is the shortest seen (``best_length``, with
    ``finish``'s ``payload``); ``best_walk_length`` the shortest walk seen (which may be
    another walk when a longer one smooths shorter)."""

    best_nodes: np.ndarray | None
    best_length: float
    best_turns: int
    convergence: Convergence
    stopped: Status | None  # budget status that ended the run early, if any
    pheromone: np.ndarray | None = None  # τ after the last update
    best_walk_length: float = np.inf
    payload: Any = None
    restarts: int = 0
    finished: int = 0  # walks passed through ``finish``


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
    learning: Learning = PAPER,
    finish: FinishRule | None = None,
) -> ColonyRun:
    """Run ``iterations`` colony iterations of ``ants`` ants (fewer if the budget runs out).

    Iteration numbers ``k`` passed to the hooks are 1-based (``k = iterations`` is the last).
    The budget is checked before and reported after every iteration. Each iteration's shortest
    walk, when it was not seen before, goes through ``finish`` (default: the walk's own
    length); ``convergence.best_length`` is the shortest final stage so far,
    ``best_walk_length`` the shortest walk so far.
    """
    t0 = time.perf_counter()
    n = graph.size
    pattern = np.array(rules.initial_pheromone, dtype=np.float64, copy=True)
    tau = pattern.copy()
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
    visited = np.zeros(n + 1, dtype=np.int64)  # tabu stamps, see walk_colony
    block = ants * min(n, 32 + 4 * int(np.sqrt(n)))
    history = Convergence.empty(iterations)
    best_nodes: np.ndarray | None = None
    best_length, best_turns, best_walk = np.inf, 0, np.inf
    best_payload: Any = None
    best_walk_nodes: np.ndarray | None = None
    best_walk_slots: np.ndarray | None = None
    best_walk_amount = 0.0
    seen: dict[bytes, float] = {}  # final stage of every walk passed through finish
    stopped: Status | None = None
    top_amount = 0.0  # largest single deposit so far (adaptive bounds)
    since_better, restarts = 0, 0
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
                learning.backtrack,
            )
            if first < 0:  # out of room: grow the buffer, walk that ant again
                first = -first - 1
                size = max(2 * len(nodes), int(offset[first]) + n)
                nodes, slots = np.resize(nodes, size), np.resize(slots, size)
        path_len = np.diff(offset)
        arrived = path_len > 0
        amounts = np.zeros(ants)
        winner = learner = -1
        improved = False
        if arrived.any():
            amounts[arrived] = rules.deposit(lengths[arrived], turns[arrived], k, rng)
            # The shortest walk; among equally long ones (8-connected grids have many) the one
            # with the fewest turns, which smooths best.
            ids = np.flatnonzero(arrived)
            ranked = ids[np.lexsort((turns[ids], np.round(lengths[ids], 9)))]
            winner = int(ranked[0])
            if lengths[winner] < best_walk - 1e-12:
                best_walk = float(lengths[winner])
                improved = True
            learner, learner_final = winner, np.inf
            for ant in ranked[: learning.finish_top]:
                walk = nodes[offset[ant] : offset[ant + 1]]
                key = walk.tobytes()
                if key in seen:
                    final = seen[key]
                    if final < learner_final:
                        learner, learner_final = int(ant), final
                    continue
                final, payload = (
                    (float(lengths[ant]), None) if finish is None else finish(walk.astype(np.int64))
                )
                seen[key] = final
                if final < learner_final:
                    learner, learner_final = int(ant), final
                if final < best_length - 1e-12:
                    best_length, best_payload = final, payload
                    best_turns = int(turns[ant])
                    best_nodes = walk.astype(np.int64)
                    # the best-so-far deposit reinforces the answer's walk: what is reported
                    # is what the colony learns (its final stage may beat a shorter walk's)
                    best_walk_nodes = walk.copy()
                    best_walk_slots = slots[offset[ant] : offset[ant + 1] - 1].copy()
                    best_walk_amount = float(amounts[ant])
                    improved = True
            history.iteration_best[it] = lengths[winner]
            history.mean_length[it] = lengths[arrived].mean()
        amounts = _who_deposits(
            learning, amounts, arrived, learner if learning.learn_final else winner, k
        )
        if learning.adaptive_bounds:  # MAX–MIN adds pheromone; a negative Δτ counts as none
            np.maximum(amounts, 0.0, out=amounts)
        tau *= 1.0 - evaporation
        if on_edges:
            deposit_edges(tau, nodes, slots, offset, amounts)
        else:
            deposit_nodes(tau, nodes, offset, amounts)
        if learning.deposit in ("best_so_far", "mmas") and best_walk_nodes is not None:
            if learning.deposit == "best_so_far" or k % learning.best_every == 0:
                _deposit_walk(tau, best_walk_nodes, best_walk_slots, best_walk_amount, on_edges)
        candidate = max(top_amount, float(amounts.max()), best_walk_amount)
        if learning.adaptive_bounds and winner >= 0 and candidate > 0.0:
            fresh = top_amount == 0.0
            top_amount = candidate
            hi = top_amount / evaporation
            lo = learning.tau_ratio * hi
            if fresh:  # MAX–MIN start: every move at τ_max (in the initial pattern's shape)
                tau[...] = pattern * (hi / pattern.max())
        since_better = 0 if improved else since_better + 1
        stale = learning.restart_after and since_better >= learning.restart_after
        if stale and best_nodes is not None:
            tau[...] = pattern * (hi / pattern.max()) if learning.adaptive_bounds else pattern
            since_better, restarts = 0, restarts + 1
        np.clip(tau, lo, hi, out=tau)
        if best_nodes is not None:
            history.best_length[it] = best_length
            history.best_walk_length[it] = best_walk
        history.arrived_fraction[it] = arrived.mean()
        history.elapsed_ms[it] = (time.perf_counter() - t0) * 1000.0
        done = k
        budget.report(
            k,
            best_length if best_nodes is not None else None,
            best_walk if best_nodes is not None else None,
        )
    return ColonyRun(
        best_nodes,
        best_length,
        best_turns,
        history.truncated(done),
        stopped,
        tau,
        best_walk,
        best_payload,
        restarts,
        len(seen),
    )


def _who_deposits(
    learning: Learning, amounts: np.ndarray, arrived: np.ndarray, winner: int, k: int
) -> np.ndarray:
    """The ants' deposits under ``learning.deposit`` (the best-so-far walk is separate)."""
    if learning.deposit == "paper":
        return amounts
    out = np.zeros_like(amounts)
    if winner >= 0 and learning.deposit in ("iteration_best", "mmas"):
        if learning.deposit == "iteration_best" or k % learning.best_every != 0:
            out[winner] = amounts[winner]
    return out


def _deposit_walk(
    tau: np.ndarray, walk: np.ndarray, slots: np.ndarray | None, amount: float, on_edges: bool
) -> None:
    if on_edges:
        assert slots is not None
        np.add.at(tau, (walk[:-1], slots), amount)
    else:
        np.add.at(tau, walk, amount)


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
    backtrack: bool = False,
) -> int:
    """Walk ants ``first_ant..`` of one iteration (``tau_alpha`` is ``τ^α`` per move, ``(n, K)``).

    Returns the number of ants when all are done; ``a`` when ``uniforms`` ran out at ant ``a``
    (draw more and resume there); ``-(a + 1)`` when ``nodes`` is full at ant ``a`` (grow it and
    resume there). Writes ant a's walk to ``nodes[offset[a]:offset[a + 1]]`` (start to goal;
    empty when it hit a dead end), the move slots to ``slots``, ``lengths[a]`` (metres, NaN
    unless it arrived) and ``turns[a]`` (slot changes). ``visited`` is an int64 stamp per node
    with the last stamp used in ``visited[n]`` (one past the nodes): node j is on the current
    ant's tabu list when ``visited[j]`` equals the ant's stamp, so nothing is reset per ant.
    With ``backtrack`` an ant at a dead end steps back along its walk (the dead-end cell stays
    tabu) instead of being discarded; it is discarded only when it is back at the start with
    no move left.
    """
    n_ants = offset.shape[0] - 1
    n_slots = neighbours.shape[1]
    n_nodes = neighbours.shape[0]
    capacity = nodes.shape[0]
    weights = np.empty(n_slots)
    pos = 0
    for ant in range(first_ant, n_ants):
        base = offset[ant]
        if base >= capacity:
            return -(ant + 1)
        visited[n_nodes] += 1
        stamp = visited[n_nodes]
        cur = start
        prev = -1
        nodes[base] = start
        visited[start] = stamp
        m = 1
        arrived = cur == goal
        status = 0  # 0 walking, 1 out of random numbers, 2 out of room
        while not arrived:
            total = 0.0
            for k in range(n_slots):
                j = neighbours[cur, k]
                w = 0.0
                if j >= 0 and visited[j] != stamp:
                    w = tau_alpha[cur, k] * heuristic[cur, k] * turn_weight[prev + 1, k]
                    if field_gain != 0.0:
                        w *= np.exp(field_gain * field[cur, k])
                weights[k] = w
                total += w
            if not total > 0.0:
                if backtrack and m > 1:  # step back; cur stays tabu, so it is never re-entered
                    m -= 1
                    cur = nodes[base + m - 1]
                    prev = slots[base + m - 2] if m > 1 else -1
                    continue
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
            slots[base + m - 1] = chosen
            cur = neighbours[cur, chosen]
            prev = chosen
            visited[cur] = stamp
            nodes[base + m] = cur
            m += 1
            arrived = cur == goal
        if status == 1:
            return ant
        if status == 2:
            return -(ant + 1)
        if arrived:
            length = 0.0
            n_turns = 0
            for i in range(m - 1):
                length += edge_length[nodes[base + i], slots[base + i]]
                if i > 0 and slots[base + i] != slots[base + i - 1]:
                    n_turns += 1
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
