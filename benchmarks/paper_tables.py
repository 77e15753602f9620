"""Seed 004's comparison tables (shortest path, number of turns, best iteration) for our planners.

Runs ``aco``, ``aco_hybrid`` (each initial-pheromone option), ``astar`` and ``theta_star`` with
default parameters on the two 20x20 maps of ``tests/data/aco_grids/aco_grid_maps.json`` (no
corner cutting) and on a 30x30 map of our own, over 10 fixed seeds, and prints the paper's numbers
beside them. The paper's maps were NOT published, so its rows are not comparable cell for cell.

    python benchmarks/paper_tables.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import runner  # noqa: E402
from planners.grid import GridEnv  # noqa: E402
from planners.problem import Problem, Status  # noqa: E402

SEED_MAPS = ROOT / "tests" / "data" / "aco_grids" / "aco_grid_maps.json"
PAPER = {  # seed 004's "Our Algorithm" rows: shortest path (cm), turns, best iteration
    "20x20": (29.2, 7, 17),
    "30x30": (47.4, 7, 12),
}
# Our own 30x30 map: rectangular blocks (rows, cols, half-open), start top-left, goal bottom-right.
OWN_BLOCKS = [
    ((3, 13), (5, 8)),
    ((0, 6), (12, 15)),
    ((8, 11), (10, 21)),
    ((14, 25), (3, 6)),
    ((15, 18), (8, 19)),
    ((12, 23), (22, 25)),
    ((20, 28), (12, 15)),
    ((25, 28), (17, 27)),
    ((3, 7), (20, 28)),
]
PLANNERS = [
    ("aco", {}),
    ("aco_hybrid (route)", {}),
    ("aco_hybrid (seed)", {"initial_pheromone": "seed"}),
    ("aco_hybrid (corridor)", {"initial_pheromone": "corridor"}),
    ("aco_hybrid (uniform)", {"initial_pheromone": "uniform"}),
    ("astar", {}),
    ("theta_star", {}),
]


def own_map() -> Problem:
    blocked = np.zeros((30, 30), dtype=bool)
    for (r0, r1), (c0, c1) in OWN_BLOCKS:
        blocked[r0:r1, c0:c1] = True
    return Problem(GridEnv(blocked), (0.5, 29.5), (29.5, 0.5))


def seed_maps() -> list[tuple[str, Problem]]:
    maps = json.loads(SEED_MAPS.read_text())["maps"]
    out = []
    for entry in maps:
        env = GridEnv.from_cells([[int(c) for c in row] for row in entry["grid"]])
        start = tuple(entry["start"]["xy_cell_centre"])
        goal = tuple(entry["goal"]["xy_cell_centre"])
        out.append((entry["name"], Problem(env, start, goal)))
    return out


def row(label: str, name: str, params: dict, problem: Problem, seeds: list[int]) -> str:
    planner = name.split(" ")[0]
    results = [runner.run(planner, problem, params, seed=s) for s in seeds]
    assert all(r.status is Status.SOLVED for r in results), label
    lengths = np.array([r.length for r in results])
    turns = np.array([r.turns for r in results])
    best_its = [r.best_iteration for r in results if r.best_iteration is not None]
    k = int(np.argmin(lengths))
    it = f"{int(np.median(best_its)):>9d}" if best_its else f"{'-':>9}"
    if len(set(np.round(lengths, 9))) == 1:
        spread = ""
    else:
        spread = f"  (median {np.median(lengths):.3f}, turns median {np.median(turns):.0f})"
    return f"  {label:<24}{lengths[k]:>9.3f}{turns[k]:>7d}{it}{spread}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    print("Seed 004 tables. The paper's 20x20 and 30x30 maps were not published: its numbers")
    print("below are printed for reference only; our rows are on different (published) maps.")
    print(f"Shortest path = best of {len(seeds)} seeds (metres = cells); turns of that path; best")
    print("iteration = median first iteration reaching the run's final best. Default params.")
    cases = [*seed_maps(), ("own_30x30", own_map())]
    for title, problem in cases:
        size = "30x30" if problem.env.shape[0] == 30 else "20x20"
        grid_opt = runner.run("astar", problem, seed=0).length
        vis = runner.run("visibility_graph", problem, seed=0)
        print(f"\n{title} ({size}); grid optimum {grid_opt:.4f}, any-angle optimum "
              f"{vis.length:.4f}")  # fmt: skip
        print(f"  {'algorithm':<24}{'shortest':>9}{'turns':>7}{'best it.':>9}")
        length, turns, it = PAPER[size]
        print(f"  {'paper (seed 004), n/p':<24}{length:>9.1f}{turns:>7d}{it:>9d}")
        for label, params in PLANNERS:
            print(row(label, label, params, problem, seeds), flush=True)


if __name__ == "__main__":
    main()
