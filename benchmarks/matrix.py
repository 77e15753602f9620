"""Cost matrix: a 50 x 50 matrix on a 500 x 500 random map (20 % blocked), target under 1 s.

Compares, on the same map and points:
- ``planners.fleet.matrix.cost_matrix`` in this process (one core; median of ``--repeat``
  runs, wall and CPU time);
- ``POST /v1/matrix`` through ``python -m service`` started here with 2 workers (the rows split
  over both), median wall time per request including the 250 kB body;
- per-pair A* through ``planners.runner.run`` (the way a client without the matrix gets the
  table), timed on ``--pairs`` random pairs and scaled to the 2500;
and checks the matrix against A*'s lattice path (its cells, with the exact ends) on those pairs
(|difference| <= 1e-9), printing how much shorter A*'s returned path is (its ends are shortcut).

    python benchmarks/matrix.py [--size 500] [--points 50] [--repeat 5] [--pairs 100]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from planners.fleet.matrix import cost_matrix
from planners.grid import GridEnv
from planners.problem import Problem
from planners.runner import run, warm_up

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from service import free_port, wait_ready  # noqa: E402  (benchmarks/service.py)

SEED = 20261215


def scenario(size: int, points: int) -> tuple[GridEnv, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(SEED)
    blocked = rng.random((size, size)) < 0.2
    env = GridEnv(blocked)
    free = np.argwhere(~blocked)
    cells = free[rng.choice(len(free), 2 * points, replace=False)]
    pts = env.cell_centers(cells) + rng.uniform(-0.3, 0.3, (2 * points, 2))
    return env, pts[:points], pts[points:]


def lattice_length(env: GridEnv, cells: np.ndarray, start: np.ndarray, goal: np.ndarray) -> float:
    if len(cells) == 1:
        return float(math.dist(start, goal))
    pts = np.vstack([start, env.cell_centers(cells), goal])
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())


def in_process(env: GridEnv, sources: np.ndarray, targets: np.ndarray, repeat: int) -> np.ndarray:
    cost_matrix(env, sources[:2], targets[:2])  # load the compiled kernels
    walls, cpus = [], []
    lengths = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        result = cost_matrix(env, sources, targets)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        lengths = result.lengths
    assert lengths is not None
    print(f"in-process cost_matrix        : median {1000 * statistics.median(walls):8.1f} ms wall, "
          f"{1000 * statistics.median(cpus):8.1f} ms CPU ({result.searches} searches, "
          f"{result.settled} cells settled)")  # fmt: skip
    return lengths


def per_pair(env, sources, targets, lengths, pairs: int) -> None:  # noqa: ANN001
    rng = np.random.default_rng(SEED + 1)
    picks = rng.integers(0, [len(sources), len(targets)], size=(pairs, 2))
    worst, shortcut, spent = 0.0, 0.0, 0.0
    for i, j in picks.tolist():
        t0 = time.process_time()
        plan = run("astar", Problem(env, tuple(sources[i]), tuple(targets[j])), seed=0)
        spent += time.process_time() - t0
        if plan.cells is None:
            assert not np.isfinite(lengths[i, j]), (i, j)
            continue
        worst = max(worst, abs(lattice_length(env, plan.cells, sources[i], targets[j])
                               - lengths[i, j]))  # fmt: skip
        shortcut = max(shortcut, lengths[i, j] - plan.length)
    total = spent / pairs * len(sources) * len(targets)
    print(
        f"per-pair A* (runner)          : {1000 * spent / pairs:8.2f} ms CPU per pair, "
        f"{total:8.2f} s for all {len(sources) * len(targets)} (scaled from {pairs} pairs)"
    )
    print(
        f"check on {pairs} pairs: |matrix - A* lattice path| <= {worst:.1e} "
        f"({'ok' if worst <= 1e-9 else 'FAILED'}); A*'s returned path (ends shortcut) is up "
        f"to {shortcut:.4f} m shorter"
    )


def through_service(env, sources, targets, lengths, repeat: int) -> None:  # noqa: ANN001
    port = free_port()
    (ROOT / ".bench").mkdir(exist_ok=True)
    server_env = {**os.environ, "PLANNER_PORT": str(port), "PLANNER_WORKERS": "2",
                  "PLANNER_ACCESS_LOG": "false", "PLANNER_LOG_LEVEL": "warning",
                  "PLANNER_DB": str(ROOT / ".bench" / f"matrix-{port}.sqlite3")}  # fmt: skip
    server = subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=server_env)
    rows = ["".join("@" if b else "." for b in row) for row in env.blocked]
    body = {"map": {"kind": "grid", "rows": rows}, "sources": sources.tolist(),
            "targets": targets.tolist()}  # fmt: skip
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as client:
            wait_ready(client, server)
            times = []
            for k in range(repeat + 1):  # the first request warms connections
                t0 = time.perf_counter()
                r = client.post("/v1/matrix", json=body)
                elapsed = time.perf_counter() - t0
                r.raise_for_status()
                if k:
                    times.append(elapsed)
            got = np.array(
                [[np.inf if v is None else v for v in row] for row in r.json()["lengths"]]
            )
            same = np.allclose(got, lengths, rtol=0, atol=1e-9, equal_nan=False) or bool(
                np.all((got == lengths) | np.isclose(got, lengths, rtol=0, atol=1e-9))
            )
            median = statistics.median(times)
            verdict = "meets" if median < 1.0 else "MISSES"
            print(
                f"POST /v1/matrix (2 workers)   : median {1000 * median:8.1f} ms wall "
                f"(same lengths as in-process: {same}); {verdict} the 1 s target"
            )
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--points", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--no-service", action="store_true", help="skip the HTTP measurement")
    args = parser.parse_args()
    env, sources, targets = scenario(args.size, args.points)
    print(f"{args.size}x{args.size} random map, 20 % blocked (seed {SEED}); "
          f"{args.points} sources x {args.points} targets; load {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} CPUs")  # fmt: skip
    warm_up()
    lengths = in_process(env, sources, targets, args.repeat)
    per_pair(env, sources, targets, lengths, args.pairs)
    if not args.no_service:
        through_service(env, sources, targets, lengths, args.repeat)


if __name__ == "__main__":
    main()
