"""Benchmark: our ``aco`` and ``aco_hybrid`` against python-motion-planning 1.1.1's ACO.

The anchor (GPL) is installed by this script into its own venv ``.bench/aco-venv`` and runs in
that venv's interpreter (a child process driven from here); the product never imports it. Both
sides plan the anchor's 30×30 grid: border walls, a wall at x = 10 for y in [0, 20), a wall at
x = 20 for y in [10, 30), a block x in [13, 17) × y in [4, 8), start (3, 3), goal (26, 26) –
anchor cell (x, y) is our cell (row 29 − y, col x), centre (x + 0.5, y + 0.5). 50 ants ×
100 iterations, the anchor's defaults otherwise (alpha 1, beta 5, rho 0.1, Q 1), 5 seeds each;
``aco`` also with seed 002's options, ``aco_hybrid`` with its default (``refine`` off: seed
004's printed optimisation only) and with the ``refine`` stage. Also:
``aco_hybrid`` on a 100×100 grid with 10 % random obstacles.

    python benchmarks/aco.py [--seeds 5] [--skip-anchor]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import venv
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import runner  # noqa: E402
from planners.grid import GridEnv  # noqa: E402
from planners.problem import Budget, Problem, Status  # noqa: E402

ANCHOR = "python-motion-planning==1.1.1"
VENV = ROOT / ".bench" / "aco-venv"
SIZE = 30
START, GOAL = (3, 3), (26, 26)
COLONY = {"ants": 50, "iterations": 100}
# seed 002 as printed (per-cell τ, every ant deposits, η = 1/d(cell, goal), discard at dead ends)
PAPER_ACO = {
    "pheromone": "cell",
    "deposit": "paper",
    "heuristic": "goal_distance",
    "beta": 5.0,
    "dead_end": "discard",
}

ANCHOR_DRIVER = r"""
import json, random, sys, time
import python_motion_planning as pmp
env = pmp.Grid(30, 30)  # border walls come with the Grid
obstacles = env.obstacles
for y in range(0, 20):
    obstacles.add((10, y))
for y in range(10, 30):
    obstacles.add((20, y))
for x in range(13, 17):
    for y in range(4, 8):
        obstacles.add((x, y))
env.update(obstacles)
for seed in json.loads(sys.argv[1]):
    random.seed(seed)  # the anchor draws from the global `random`
    planner = pmp.ACO(start=(3, 3), goal=(26, 26), env=env, n_ants=50, alpha=1.0, beta=5.0,
                      rho=0.1, Q=1.0, max_iter=100)
    t0 = time.perf_counter()
    cost, path, _ = planner.plan()
    wall = time.perf_counter() - t0
    print(json.dumps({"seed": seed, "wall_s": wall, "length": cost, "points": len(path)}),
          flush=True)
"""


def anchor_blocked() -> np.ndarray:
    """The anchor's map as our boolean grid (row 0 = top)."""
    by_xy = np.zeros((SIZE, SIZE), dtype=bool)
    by_xy[0, :] = by_xy[-1, :] = by_xy[:, 0] = by_xy[:, -1] = True
    by_xy[10, 0:20] = True
    by_xy[20, 10:30] = True
    by_xy[13:17, 4:8] = True
    return by_xy.T[::-1].copy()


def anchor_problem() -> Problem:
    env = GridEnv(anchor_blocked())
    centre = lambda xy: (xy[0] + 0.5, xy[1] + 0.5)  # noqa: E731
    return Problem(env, centre(START), centre(GOAL))


def ensure_anchor() -> Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        print(f"creating {VENV} and installing {ANCHOR} (GPL; benchmark only) ...", flush=True)
        venv.create(VENV, with_pip=True)
    probe = subprocess.run([python, "-c", "import python_motion_planning"], capture_output=True)
    if probe.returncode != 0:
        subprocess.run([python, "-m", "pip", "install", "-q", ANCHOR], check=True)
    return python


def run_anchor(seeds: list[int]) -> list[dict]:
    python = ensure_anchor()
    out = subprocess.run(
        [python, "-c", ANCHOR_DRIVER, json.dumps(seeds)], capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def run_ours(name: str, problem: Problem, params: dict, seeds: list[int]) -> list[dict]:
    tiny = Problem(GridEnv.from_rows(["....", ".##.", "...."]), (0.5, 0.5), (3.5, 2.5))
    for pheromone in ("cell", "edge"):  # load every compiled function outside the timing
        runner.run(name, tiny, {"ants": 4, "iterations": 2, "pheromone": pheromone}, seed=0)
    rows = []
    for seed in seeds:
        t0 = time.perf_counter()
        result = runner.run(name, problem, params, seed=seed, budget=Budget(120.0))
        wall = time.perf_counter() - t0
        assert result.status is Status.SOLVED, (name, seed, result.status)
        rows.append(
            {
                "seed": seed,
                "wall_s": wall,
                "length": result.length,
                "raw": result.raw.length if result.raw else result.length,
                "turns": result.turns,
                "best_iteration": result.best_iteration,
            }
        )
    return rows


def random_grid(size: int, density: float, seed: int) -> Problem:
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size)) < density
    blocked[:2, :2] = blocked[-2:, -2:] = False
    env = GridEnv(blocked)
    return Problem(env, (0.5, size - 0.5), (size - 0.5, 0.5))


def median(rows: list[dict], key: str) -> float:
    return float(np.median([r[key] for r in rows]))


def show(label: str, rows: list[dict]) -> None:
    lengths = " ".join(f"{r['length']:.3f}" for r in rows)
    walls = " ".join(f"{r['wall_s'] * 1000:.1f}" for r in rows)
    print(f"  {label:<28} median length {median(rows, 'length'):8.3f}   [{lengths}]")
    print(f"  {'':<28} median wall   {median(rows, 'wall_s') * 1000:8.1f} ms [{walls}]")


def verdict(ok: bool) -> str:
    return "MET" if ok else "MISSED"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--skip-anchor", action="store_true")
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    problem = anchor_problem()
    grid_opt = runner.run("astar", problem, seed=0).length
    any_opt = runner.run("visibility_graph", problem, seed=0).length
    print(f"Map: anchor 30x30, start {START}, goal {GOAL}; {COLONY['ants']} ants x "
          f"{COLONY['iterations']} iterations, seeds {seeds}")  # fmt: skip
    print(f"  grid optimum (astar) {grid_opt:.4f}; any-angle optimum (visibility_graph) "
          f"{any_opt:.4f}")  # fmt: skip

    ours = {
        "aco": run_ours("aco", problem, COLONY, seeds),
        "aco (seed 002 options)": run_ours("aco", problem, {**COLONY, **PAPER_ACO}, seeds),
        "aco_hybrid + refine": run_ours("aco_hybrid", problem, {**COLONY, "refine": True}, seeds),
        "aco_hybrid (refine off)": run_ours("aco_hybrid", problem, COLONY, seeds),
    }
    anchor = None if args.skip_anchor else run_anchor(seeds)
    if anchor:
        show(f"anchor {ANCHOR}", anchor)
    for label, rows in ours.items():
        show(label, rows)
    hybrid = ours["aco_hybrid + refine"]
    raw, turns = median(hybrid, "raw"), median(hybrid, "turns")
    print(f"  aco_hybrid median raw {raw:.3f}, turns {turns:.0f}, "
          f"best iteration {median(hybrid, 'best_iteration'):.0f}")  # fmt: skip

    print("Targets:")
    if anchor:
        a_wall, a_len = median(anchor, "wall_s"), median(anchor, "length")
        for label in ("aco", "aco (seed 002 options)"):
            rows = ours[label]
            speed = a_wall / median(rows, "wall_s")
            length = median(rows, "length")
            print(f"  {label}: {speed:.0f}x faster than the anchor (target >= 50x: "
                  f"{verdict(speed >= 50)}); median length {length:.3f} vs anchor {a_len:.3f} "
                  f"(target <=: {verdict(length <= a_len + 1e-9)})")  # fmt: skip
        speed = a_wall / median(hybrid, "wall_s")
        print(f"  aco_hybrid: {speed:.0f}x faster than the anchor (target >= 30x: "
              f"{verdict(speed >= 30)})")  # fmt: skip
    gap = median(hybrid, "length") / any_opt - 1
    print(f"  aco_hybrid + refine: median final {median(hybrid, 'length'):.3f} = any-angle optimum "
          f"{any_opt:.3f} {gap:+.3%} (target <= +3%: {verdict(gap <= 0.03)})")  # fmt: skip
    printed = median(ours["aco_hybrid (refine off)"], "length")
    print(f"  aco_hybrid with refine off (seed 004's printed optimisation only): median final "
          f"{printed:.3f} = {printed / any_opt - 1:+.3%}")  # fmt: skip

    big = random_grid(100, 0.10, seed=7)
    reach = runner.run("astar", big, seed=0)
    assert reach.status is Status.SOLVED
    big_any = runner.run("visibility_graph", big, seed=0).length
    rows = run_ours("aco_hybrid", big, COLONY, seeds)
    wall = median(rows, "wall_s")
    print(f"Map: 100x100, 10 % random obstacles (numpy seed 7), corner to corner; grid optimum "
          f"{reach.length:.3f}; any-angle optimum {big_any:.3f}")  # fmt: skip
    show("aco_hybrid", rows)
    print(f"  aco_hybrid median final {median(rows, 'length') / big_any - 1:+.3%} over the "
          "any-angle optimum")  # fmt: skip
    print(f"  aco_hybrid median raw {median(rows, 'raw'):.3f}")
    print(f"  aco_hybrid 50 ants x 100 iterations: median {wall:.2f} s (target < 2 s: "
          f"{verdict(wall < 2.0)})")  # fmt: skip


if __name__ == "__main__":
    main()
