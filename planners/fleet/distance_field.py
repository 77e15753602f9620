"""Exact grid distances from one cell to every cell (or until given cells are settled): the
single-source search behind ``POST /v1/matrix``.

Dijkstra (1959) on the grid of ``planners.search``'s motion model (ALGORITHMS.md §0: moves of
cost 1 and √2, no corner cutting by default, the same move table). With only two edge costs a
priority queue is not needed: a node settled at distance d pushes its neighbours with keys
d + 1 and d + √2, and as settled distances never decrease, appending them to one FIFO queue per
cost keeps each queue sorted, so the smallest key is at one of the two heads (the k-queue
variant of Dijkstra's algorithm for few distinct edge lengths; rounding is monotone, so the
queues stay sorted in floating point too). O(1) per push and pop instead of a heap's O(log n).

Strategy: the grid is flat and padded by one blocked ring as in ``planners.search``; the kernel
runs at most ``chunk`` settlements per call with its state in arrays, and the driver checks the
budget between calls and grows a queue when it is full.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planners.grid import GridEnv
from planners.problem import Budget, Motion, Status
from planners.search import _move_table

CHUNK = 65_536  # settlements per kernel call between budget checks
RUNNING, DONE, EMPTY, FULL = 0, 1, 2, 3
BLOCKED_G = -1.0  # distance array value of blocked cells (and the padding ring)
# state slots
A_HEAD, A_TAIL, B_HEAD, B_TAIL, REMAINING, SETTLED = range(6)


@njit(cache=True)
def _settle(
    g: np.ndarray,  # float64 padded: BLOCKED_G on blocked cells, inf where not reached
    moves: np.ndarray,  # int64 (K, 5) from planners.search._move_table
    costs: np.ndarray,  # float64 (K,)
    max_pinched: int,
    a_key: np.ndarray,  # queue of cost-1 pushes
    a_node: np.ndarray,
    b_key: np.ndarray,  # queue of cost-√2 pushes
    b_node: np.ndarray,
    wanted: np.ndarray,  # uint8 padded: 1 at cells whose settlement counts down REMAINING
    state: np.ndarray,  # int64 (6,)
    chunk: int,
) -> int:
    a_head, a_tail = state[A_HEAD], state[A_TAIL]
    b_head, b_tail = state[B_HEAD], state[B_TAIL]
    remaining, settled = state[REMAINING], state[SETTLED]
    nmoves = moves.shape[0]
    offsets = moves[:, 0].copy()
    diag_cost = costs[nmoves - 1] if nmoves > 4 else 0.0
    side_free = np.zeros(4, dtype=np.bool_)
    done = 0
    code = RUNNING
    while done < chunk:
        if a_tail + 4 > a_key.shape[0] or b_tail + 4 > b_key.shape[0]:
            code = FULL
            break
        if a_head < a_tail and (b_head == b_tail or a_key[a_head] <= b_key[b_head]):
            node = a_node[a_head]
            key = a_key[a_head]
            a_head += 1
        elif b_head < b_tail:
            node = b_node[b_head]
            key = b_key[b_head]
            b_head += 1
        else:
            code = EMPTY
            break
        g_node = g[node]
        if key > g_node:
            continue  # stale: pushed again with a smaller key, settled from that one
        settled += 1
        done += 1
        if wanted[node]:
            remaining -= 1
            if remaining == 0:
                code = DONE
                break
        # Settled and blocked cells fail ``cand < g`` by themselves (g <= g_node < cand, and
        # BLOCKED_G < 0), so one array is the whole search state.
        straight = g_node + 1.0
        for k in range(4):  # orthogonal moves first: they decide which diagonals are open
            nb = node + offsets[k]
            g_nb = g[nb]
            side_free[k] = g_nb >= 0.0
            if straight < g_nb:
                g[nb] = straight
                a_key[a_tail] = straight
                a_node[a_tail] = nb
                a_tail += 1
        diagonal = g_node + diag_cost
        for k in range(4, nmoves):
            if (not side_free[moves[k, 1]]) + (not side_free[moves[k, 2]]) > max_pinched:
                continue  # a diagonal past blocked orthogonal cells
            nb = node + offsets[k]
            if diagonal < g[nb]:
                g[nb] = diagonal
                b_key[b_tail] = diagonal
                b_node[b_tail] = nb
                b_tail += 1
    state[A_HEAD], state[A_TAIL] = a_head, a_tail
    state[B_HEAD], state[B_TAIL] = b_head, b_tail
    state[REMAINING], state[SETTLED] = remaining, settled
    return code


class DistanceField:
    """Distances from single cells of one grid, reusing the padded arrays between sources."""

    def __init__(self, env: GridEnv, motion: Motion) -> None:
        h, w = env.shape
        self.shape = (h, w)
        self.width = w + 2
        padded = np.full((h + 2, self.width), BLOCKED_G)  # the ring stays blocked
        padded[1:-1, 1:-1] = np.where(env.blocked, BLOCKED_G, np.inf)
        self.initial = padded.ravel()
        self.moves, self.costs = _move_table(motion, self.width)
        self.max_pinched = 1 if motion.allow_corner_cutting else 0
        capacity = max(1024, self.initial.size // 4)
        self.queues: list[np.ndarray] = [
            np.empty(capacity), np.empty(capacity, dtype=np.int32),
            np.empty(capacity), np.empty(capacity, dtype=np.int32),
        ]  # fmt: skip
        self.settled = 0
        self._targets: np.ndarray | None = None
        self._mask = np.zeros(0, dtype=np.uint8)
        self._remaining = 0

    def flat(self, cells: np.ndarray) -> np.ndarray:
        """Padded flat indices of ``(N, 2)`` cells (row, col)."""
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        return (rc[:, 0] + 1) * self.width + rc[:, 1] + 1

    def distances(
        self, source: int, targets: np.ndarray, *, budget: Budget | None = None
    ) -> np.ndarray | Status:
        """Cell-unit distances from the padded flat cell ``source`` to the padded flat
        ``targets`` (inf where unreachable); stops once every target is settled. The budget's
        status when it runs out."""
        g = self.initial.copy()
        wanted, remaining = self._wanted(targets)
        a_key, a_node, b_key, b_node = self.queues
        g[source] = 0.0
        a_key[0], a_node[0] = 0.0, source
        state = np.array([0, 1, 0, 0, remaining, 0], dtype=np.int64)
        code = DONE if remaining == 0 else RUNNING
        while code != DONE and code != EMPTY:
            code = _settle(
                g, self.moves, self.costs, self.max_pinched, a_key, a_node, b_key, b_node,
                wanted, state, CHUNK,
            )  # fmt: skip
            if code == FULL:
                a_key, a_node = _room(a_key, a_node, state, A_HEAD, A_TAIL)
                b_key, b_node = _room(b_key, b_node, state, B_HEAD, B_TAIL)
                self.queues = [a_key, a_node, b_key, b_node]
            elif code == RUNNING and budget is not None:
                stop = budget.exhausted()
                if stop is not None:
                    return stop
        self.settled += int(state[SETTLED])
        out: np.ndarray = np.where(g[targets] < 0.0, np.inf, g[targets])
        return out

    def _wanted(self, targets: np.ndarray) -> tuple[np.ndarray, int]:
        """The target mask and the number of free target cells (kept for repeated targets)."""
        if self._targets is not None and np.array_equal(self._targets, targets):
            return self._mask, self._remaining
        mask = np.zeros(self.initial.size, dtype=np.uint8)
        mask[targets] = 1
        mask[self.initial < 0.0] = 0  # blocked targets are never settled
        self._targets, self._mask = np.array(targets, copy=True), mask
        self._remaining = int(np.count_nonzero(mask))
        return mask, self._remaining


def _room(
    key: np.ndarray, node: np.ndarray, state: np.ndarray, head: int, tail: int
) -> tuple[np.ndarray, np.ndarray]:
    """Free a queue's consumed front, doubling the arrays when that leaves less than half."""
    h, t = int(state[head]), int(state[tail])
    live = t - h
    if live + 4 > key.shape[0] // 2:
        key = np.concatenate([key, np.empty_like(key)])
        node = np.concatenate([node, np.empty_like(node)])
    key[:live] = key[h:t]
    node[:live] = node[h:t]
    state[head], state[tail] = 0, live
    return key, node
