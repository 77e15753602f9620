"""Compiled ant walks and pheromone updates on a small dense graph (seed 003, §3).

Shared by ``aco_maklink_classic`` and ``aco_maklink``: an ant at node ``i`` picks an unvisited
candidate ``j`` with probability ∝ ``τ_ij^α · γ_ij^β / (d_ij + ω·d_jT)^β`` (the classic colony
has γ = 1 and ω = 0, i.e. η = 1/d). Random numbers come pre-drawn from the caller's generator,
so a seed reproduces the run.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def walk_colony(
    tau_alpha: np.ndarray,  # (N, N) τ^α
    gamma_beta: np.ndarray,  # (N, N) γ^β
    candidate: np.ndarray,  # (N, N) bool: j may follow i
    dist: np.ndarray,  # (N, N) Euclidean distances
    goal_dist: np.ndarray,  # (N,) straight distance to T
    global_factor: bool,  # ω_j = M_current / M_max (improved) or 0 (classic)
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
    for k in range(n_ants):
        visited[:] = False
        paths[k, :] = -1
        current = start
        visited[current] = True
        paths[k, 0] = current
        steps = 1
        total = 0.0
        while current != goal:
            omega = steps / n if global_factor else 0.0
            weight_sum = 0.0
            count = 0
            for j in range(n):
                w = 0.0
                if candidate[current, j] and not visited[j]:
                    count += 1
                    d = max(dist[current, j] + omega * goal_dist[j], d_floor)
                    w = tau_alpha[current, j] * gamma_beta[current, j] * d ** (-beta)
                weights[j] = w
                weight_sum += w
            if count == 0:
                break  # dead end: the ant is discarded for this iteration
            nxt = -1
            if weight_sum > 0.0:
                target = uniforms[k, steps - 1] * weight_sum
                acc = 0.0
                for j in range(n):
                    if weights[j] > 0.0:
                        acc += weights[j]
                        nxt = j
                        if acc > target:
                            break
            else:  # every weight underflowed: choose uniformly among the candidates
                pick = min(int(uniforms[k, steps - 1] * count), count - 1)
                for j in range(n):
                    if candidate[current, j] and not visited[j]:
                        if pick == 0:
                            nxt = j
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
    """``τ_ij ← (1 − ρ_ij)·τ_ij + Σ_k Q/L_k`` over the edges of every arriving ant (undirected)."""
    n = tau.shape[0]
    for i in range(n):
        for j in range(n):
            tau[i, j] *= 1.0 - evaporation[i, j]
    for k in range(paths.shape[0]):
        if not np.isfinite(lengths[k]) or lengths[k] <= 0.0:
            continue
        amount = deposit / lengths[k]
        for s in range(paths.shape[1] - 1):
            a, b = paths[k, s], paths[k, s + 1]
            if b < 0:
                break
            tau[a, b] += amount
            tau[b, a] += amount
