"""Seed 001's experiments, reproduced on maps of our own: fdt and fdt_apf beside A* and Theta*.

The paper's maps (100x100 cells of 0.1 m, after Liang) were not published, so this script
builds two: "multi" (six obstacles: rectangles and discs) and "trap" (a U-shaped cup open
towards the bottom, plus two obstacles). It runs the paper's four start/goal pairs on both,
plus one start inside the cup, through ``planners.runner.run`` (the path of every run is
checked collision-free there) and prints status, length, turns and time.

Paper cell coordinates: Fig. 2 computes ``R_G = sqrt((J/10 − Y_G)² + (I/10 − X_G)²)`` for
``A(I, J)``, so the first index I pairs with x and the second J with y. A pair ``(I, J)`` is
therefore column ``I − 1`` counted from the left and row ``J − 1`` counted from the bottom (y
up), i.e. the world point ``((I − 0.5)·0.1, (J − 0.5)·0.1)`` m: (30, 95) → (30, 10) runs from
the top of the map to the bottom at x = 2.95 m.

    .venv/bin/python benchmarks/fuzzy.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from planners.grid import GridEnv
from planners.problem import Budget, Problem, Status
from planners.registry import REGISTRY
from planners.runner import run

CELLS = 100
RESOLUTION = 0.1
PAPER_PAIRS = [((30, 95), (30, 10)), ((10, 10), (90, 90)), ((5, 5), (95, 95)), ((45, 25), (75, 80))]
TRAP_PAIR = ((50, 45), (50, 85))  # inside the cup, goal above its bar
PLANNERS = [
    ("fdt", "fdt", {}),
    ("fdt_apf", "fdt_apf", {}),
    # auto K_R = cap·r/2 = 15 on these maps; a tenth of it, to show the constant's effect
    ("fdt_apf K_R/10", "fdt_apf", {"k_r": 300 * RESOLUTION / 2 / 10}),
    ("astar", "astar", {}),
    ("theta_star", "theta_star", {}),
]


def _xy() -> tuple[np.ndarray, np.ndarray]:
    """Cell x (column from the left) and y (row from the bottom) indices, rows top first."""
    return np.arange(CELLS)[None, :], (CELLS - 1 - np.arange(CELLS))[:, None]


def _rect(blocked: np.ndarray, x0: int, x1: int, y0: int, y1: int) -> None:
    x, y = _xy()
    blocked |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def _disc(blocked: np.ndarray, cx: int, cy: int, r: int) -> None:
    x, y = _xy()
    blocked |= (x - cx) ** 2 + (y - cy) ** 2 <= r * r


def multi_obstacle_map() -> GridEnv:
    blocked = np.zeros((CELLS, CELLS), bool)
    _rect(blocked, 20, 40, 70, 80)
    _rect(blocked, 12, 42, 40, 47)
    _disc(blocked, 72, 62, 10)
    _rect(blocked, 55, 64, 12, 34)
    _disc(blocked, 30, 24, 7)
    _disc(blocked, 50, 56, 7)
    return GridEnv(blocked, RESOLUTION)


def trap_map() -> GridEnv:
    blocked = np.zeros((CELLS, CELLS), bool)
    _rect(blocked, 35, 65, 62, 65)  # the cup's bar
    _rect(blocked, 35, 38, 35, 65)  # left arm
    _rect(blocked, 62, 65, 35, 65)  # right arm
    _disc(blocked, 82, 28, 8)
    _rect(blocked, 10, 25, 72, 80)
    return GridEnv(blocked, RESOLUTION)


def paper_point(cell: tuple[int, int]) -> tuple[float, float]:
    i, j = cell
    return ((i - 0.5) * RESOLUTION, (j - 0.5) * RESOLUTION)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per case (median)")
    args = parser.parse_args()

    planners = [p for p in PLANNERS if p[1] in REGISTRY]
    missing = sorted({p[1] for p in PLANNERS} - set(REGISTRY))
    maps = {"multi": multi_obstacle_map(), "trap": trap_map()}
    cases = [(m, s, g) for m in maps for s, g in PAPER_PAIRS] + [("trap", *TRAP_PAIR)]

    print("Seed 001 reproduction: fdt / fdt_apf vs A* / Theta* on two 100x100 maps at 0.1 m")
    print("(our own maps; the paper's were not published). Paper cells (I, J) = (x, y) from the")
    print(f"bottom-left, 1-based. Median of {args.repeat} runs of planners.runner.run, warm JIT.")
    if missing:
        print(f"not registered (skipped): {', '.join(missing)}")
    print()
    header = ["map", "start → goal", "planner", "status", "length m", "×A*", "turns", "steps"]
    print("| " + " | ".join([*header, "ms med", "ms min"]) + " |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|")
    times: dict[str, list[float]] = {label: [] for label, _, _ in planners}
    fastest: dict[str, list[float]] = {label: [] for label, _, _ in planners}
    solved: dict[str, int] = {label: 0 for label, _, _ in planners}
    for map_name, start, goal in cases:
        problem = Problem(maps[map_name], paper_point(start), paper_point(goal))
        measured = []
        for label, name, params in planners:
            run(name, problem, params, seed=0, budget=Budget(60.0))  # warm-up (JIT, caches)
            samples = []
            for _ in range(args.repeat):
                result = run(name, problem, params, seed=0, budget=Budget(60.0))
                samples.append(result.planning_time_ms)
            ms = statistics.median(samples)
            times[label].append(ms)
            fastest[label].append(min(samples))
            solved[label] += result.status is Status.SOLVED
            measured.append((label, name, result, ms, min(samples)))
        optimum = next(
            (r.length for _, n, r, _, _ in measured if n == "astar" and r.status is Status.SOLVED),
            None,
        )
        for label, _, result, ms, ms_min in measured:
            length = "–" if result.length is None else f"{result.length:.2f}"
            ratio = ""
            if optimum is not None and result.length is not None and result.solved:
                ratio = f"{result.length / optimum:.2f}"
            cells = [
                map_name,
                f"{start} → {goal}",
                label,
                result.status.value,
                length,
                ratio,
                "" if result.turns is None else str(result.turns),
                str(result.extras.get("steps", "")),
                f"{ms:.1f}",
                f"{ms_min:.1f}",
            ]
            print("| " + " | ".join(cells) + " |")
    print()
    print("×A* = length / A* length; a LOCAL_MINIMUM row's length is its partial trajectory.")
    for label, _, _ in planners:
        ts = times[label]
        best = max(fastest[label])
        verdict = "met" if best < 20 else "NOT met"
        print(
            f"{label:>15}: SOLVED {solved[label]}/{len(cases)}; per-case median ms: median "
            f"{statistics.median(ts):.1f}, max {max(ts):.1f}; slowest case's min {best:.1f} ms "
            f"(target < 20 ms per run: {verdict})"
        )


if __name__ == "__main__":
    main()
