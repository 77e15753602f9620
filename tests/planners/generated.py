"""Generated grid maps for the statistical checks and the scoreboard (``benchmarks/scoreboard``).

``random_grid(size, density, seed)``: a ``size × size`` grid, each cell blocked with
probability ``density`` (``numpy`` PCG64 from ``seed``), the 3×3 corners around the start
(bottom-left cell) and the goal (top-right cell) cleared; if start and goal are not connected
the next sub-seed is drawn, so every map returned is solvable. Start and goal are cell centres.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from planners.grid import GridEnv
from planners.problem import Motion, Problem


def random_grid(size: int, density: float, seed: int) -> Problem:
    """A solvable random grid problem, corner to corner (see the module docstring)."""
    for attempt in range(100):
        rng = np.random.Generator(np.random.PCG64([seed, attempt]))
        blocked = rng.random((size, size)) < density
        blocked[-3:, :3] = False  # bottom-left: the start
        blocked[:3, -3:] = False  # top-right: the goal
        env = GridEnv(blocked)
        labels = env.components(Motion())
        if labels[size - 1, 0] != 0 and labels[size - 1, 0] == labels[0, size - 1]:
            return Problem(env, (0.5, 0.5), (size - 0.5, size - 0.5))
    raise RuntimeError(f"no connected {size}x{size} map at density {density} from seed {seed}")


MOVINGAI = Path(__file__).resolve().parents[1] / "data" / "movingai"


def movingai_problem(scenario: str, line: int) -> tuple[Problem, float]:
    """Line ``line`` (1-based, after the version line) of a Moving AI scenario file in
    ``tests/data/movingai`` as a problem on its map, with the published optimal length."""
    fields = (MOVINGAI / scenario).read_text().splitlines()[line].split("\t")
    map_rows = (MOVINGAI / Path(fields[1]).name).read_text().splitlines()
    height = int(map_rows[1].removeprefix("height "))
    env = GridEnv.from_rows(map_rows[4 : 4 + height])
    sx, sy, gx, gy = (int(v) for v in fields[4:8])
    start = (sx + 0.5, height - sy - 0.5)
    goal = (gx + 0.5, height - gy - 0.5)
    return Problem(env, start, goal), float(fields[8])


# Long scenario lines (bucket near the top of each file) on five map families: random,
# room, maze, warehouse, game (Dragon Age). Used by the statistical checks and the scoreboard.
MOVINGAI_CASES = (
    ("random-64-64-10-random-1.scen", 1),
    ("room-64-64-8-random-1.scen", 1),
    ("maze-32-32-4-random-1.scen", 2),
    ("warehouse-10-20-10-2-1-random-1.scen", 1),
    ("den312d.map.scen", 300),
)


OPTIMA = Path(__file__).resolve().parents[1] / "data" / "generated" / "optima.json"
SIZE = 100
DENSITIES = (0.10, 0.15, 0.20, 0.25)
SEEDS = range(10)


def grid_key(density: float, seed: int) -> str:
    return f"random-{SIZE}-{density:.2f}-{seed}"


def stored_optima() -> dict[str, dict[str, float]]:
    """``{map key: {"grid": A* length, "any_angle": visibility-graph length}}`` of every
    generated map and Moving AI case, as written by ``python -m tests.planners.generated``
    (with the polygon route a grid then took, 10–30 s per 100×100 map; the grid visibility
    graph now recomputes all of them in about a second, and a slow test recomputes a sample)."""
    data: dict[str, dict[str, float]] = json.loads(OPTIMA.read_text())["optima"]
    return data


def compute_optima(problem: Problem) -> dict[str, float]:
    from planners import runner  # the runner imports the registry; keep this module light

    grid = runner.optimal_length(problem, any_angle=False)
    any_angle = runner.optimal_length(problem, any_angle=True)
    assert grid is not None and any_angle is not None
    return {"grid": grid, "any_angle": any_angle}


def main() -> None:
    """Write ``tests/data/generated/optima.json`` (the exact optima of the generated maps)."""
    optima: dict[str, dict[str, float]] = {}
    for density in DENSITIES:
        for seed in SEEDS:
            optima[grid_key(density, seed)] = compute_optima(random_grid(SIZE, density, seed))
    for scenario, line in MOVINGAI_CASES:
        problem, published = movingai_problem(scenario, line)
        optima[f"{scenario}:{line}"] = {**compute_optima(problem), "published": published}
    OPTIMA.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "generator": "python -m tests.planners.generated (tests/planners/generated.py)",
        "optima": optima,
    }
    OPTIMA.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
