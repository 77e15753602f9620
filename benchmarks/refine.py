"""Benchmark: A* + the request-level ``refine`` stage as a near-any-angle planner.

On the generated 100×100 random grids (``tests/planners/generated.py``, densities 10–25 %,
seeds 0–4; exact optima in ``tests/data/generated/optima.json``): median wall time of A*
alone and of A* + refine through ``runner.run``, and the median gap of A* + refine to the
Euclidean optimum.

    python benchmarks/refine.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import runner  # noqa: E402
from tests.planners.generated import DENSITIES, grid_key, random_grid, stored_optima  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    runner.warm_up()
    optima = stored_optima()
    for density in DENSITIES:
        plain, pulled, gaps = [], [], []
        for seed in range(args.seeds):
            problem = random_grid(100, density, seed)
            t0 = time.perf_counter()
            runner.run("astar", problem)
            plain.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            result = runner.run("astar", replace(problem, refine=True))
            pulled.append(time.perf_counter() - t0)
            assert result.length is not None
            gaps.append(result.length / optima[grid_key(density, seed)]["any_angle"] - 1)
        sys.stdout.write(
            f"{100 * density:.0f} %: astar {1000 * np.median(plain):.1f} ms, astar + refine "
            f"{1000 * np.median(pulled):.1f} ms, gap to the Euclidean optimum "
            f"{100 * np.median(gaps):+.2f} % (median of {args.seeds})\n"
        )


if __name__ == "__main__":
    main()
