"""Compiled ant walks and pheromone deposits on a small dense graph (seed 003, §3).

Shared by ``aco_maklink_classic`` and ``aco_maklink``: an ant at node ``i`` picks an unvisited
candidate ``j`` with probability ∝ ``τ_ij^α · γ_ij^β / (d_ij + ω·d_jT)^β`` (the classic colony
has γ = 1 and ω = 0, i.e. η = 1/d). Random numbers come pre-drawn from the caller's generator,
so a seed reproduces the run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OMEGA_NONE = 0  # ω = 0: η = γ/d_ij (the classic colony)
OMEGA_PAPER = 1  # ω_j = M_current / M_max (seed 003's dynamic global factor)
OMEGA_GOAL = 2  # ω = 1: η = γ/(d_ij + d_jT), goal-directed from the first step (our extension)


def adjacency(candidate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR form ``(indptr, indices)`` of a boolean candidate matrix, columns ascending."""
    rows, cols = np.nonzero(candidate)
    indptr = np.zeros(len(candidate) + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=len(candidate)), out=indptr[1:])
    return indptr, cols.astype(np.int64)


@njit(cache=True)
def walk_colony(
    attraction: np.ndarray,  # (N, N) τ_ij^α · γ_ij^β
    indptr: np.ndarray,  # (N + 1,) CSR candidates: j may follow i for j in
    indices: np.ndarray,  # indices[indptr[i]:indptr[i + 1]] (ascending)
    dist: np.ndarray,  # (N, N) Euclidean distances
    goal_dist: np.ndarray,  # (N,) straight distance to T
    omega_mode: int,  # OMEGA_NONE, OMEGA_PAPER or OMEGA_GOAL
    beta: float,
    start: int,
    goal: int,
    uniforms: np.ndarray,  # (ants, N) in [0, 1)
    paths: np.ndarray,  # out (ants, N) node sequences, -1 padded
    lengths: np.ndarray,  # out (ants,) path length, inf when the ant got stuck
) -> None:
    n_ants, n = uniforms.shape
    visited = np.zeros(n, dtype=np.bool_)
    weights = np.zeros(n)
    d_floor = 1e-12 * (1.0 + dist.max())
    whole = int(beta) if beta == int(beta) and beta <= 8 else -1  # d^-β by products (no pow)
    for k in range(n_ants):
        visited[:] = False
        paths[k, :] = -1
        current = start
        visited[current] = True
        paths[k, 0] = current
        steps = 1
        total = 0.0
        while current != goal:
            if omega_mode == OMEGA_PAPER:
                omega = steps / n
            elif omega_mode == OMEGA_GOAL:
                omega = 1.0
            else:
                omega = 0.0
            lo, hi = indptr[current], indptr[current + 1]
            weight_sum = 0.0
            count = 0
            for s in range(lo, hi):
                j = indices[s]
                w = 0.0
                if not visited[j]:
                    count += 1
                    d = max(dist[current, j] + omega * goal_dist[j], d_floor)
                    if whole >= 0:
                        w = attraction[current, j]
                        for _ in range(whole):
                            w /= d
                    else:
                        w = attraction[current, j] * d ** (-beta)
                weights[s - lo] = w
                weight_sum += w
            if count == 0:
                break  # dead end: the ant is discarded for this iteration
            nxt = -1
            if weight_sum > 0.0:
                target = uniforms[k, steps - 1] * weight_sum
                acc = 0.0
                for s in range(lo, hi):
                    if weights[s - lo] > 0.0:
                        acc += weights[s - lo]
                        nxt = indices[s]
                        if acc > target:
                            break
            else:  # every weight underflowed: choose uniformly among the candidates
                pick = min(int(uniforms[k, steps - 1] * count), count - 1)
                for s in range(lo, hi):
                    if not visited[indices[s]]:
                        if pick == 0:
                            nxt = indices[s]
                            break
                        pick -= 1
            total += dist[current, nxt]
            current = nxt
            visited[current] = True
            paths[k, steps] = current
            steps += 1
        lengths[k] = total if current == goal else np.inf


@njit(cache=True)
def update_pheromone(
    tau: np.ndarray,  # (N, N), updated in place
    evaporation: np.ndarray,  # (N, N) ρ_ij for this iteration
    paths: np.ndarray,
    lengths: np.ndarray,
    deposit: float,  # Q
) -> None:
    """Seed 003's eq. (13)–(15): ``τ_ij ← (1 − ρ_ij)·τ_ij + Σ_k Q/L_k`` over the edges of every
    arriving ant (undirected)."""
    n = tau.shape[0]
    for i in range(n):
        for j in range(n):
            tau[i, j] *= 1.0 - evaporation[i, j]
    for k in range(paths.shape[0]):
        if np.isfinite(lengths[k]) and lengths[k] > 0.0:
            deposit_path(tau, paths[k], deposit / lengths[k])


@njit(cache=True)
def deposit_path(tau: np.ndarray, path: np.ndarray, amount: float) -> None:
    """Add ``amount`` to both directions of every edge of ``path`` (node ids, -1 padded)."""
    for s in range(path.shape[0] - 1):
        a, b = path[s], path[s + 1]
        if a < 0 or b < 0:
            break
        tau[a, b] += amount
        tau[b, a] += amount


@njit(cache=True)
def deposit_nodes(tau: np.ndarray, path: np.ndarray, amount: float) -> None:
    """Add ``amount`` to every edge *into* each node of ``path`` after the first: pheromone on
    nodes (τ_ij = τ_j), stored in the same matrix so evaporation and bounds are shared."""
    for s in range(1, path.shape[0]):
        b = path[s]
        if b < 0:
            break
        for a in range(tau.shape[0]):
            tau[a, b] += amount
