"""Planner scoreboard (issue 9): every registered planner on one fixed, published map suite.

    python benchmarks/scoreboard.py [--seeds 5] [--polygon-seeds 8] [--only aco,astar]
                                    [--out docs/scoreboard.md]

Suite (every seed is in this file):

- ``grids``: ``random_grid(100, density, seed)`` of ``tests/planners/generated.py``, densities
  10/15/20/25 %, seeds ``0..seeds-1`` (corner to corner);
- ``movingai``: ``MOVINGAI_CASES`` of the same module (five long scenario lines: random, room,
  maze, warehouse, Dragon Age ``den312d``);
- ``polygons``: ``planners.generate.random_polygon_map(seed)``, seeds ``0..polygon_seeds-1``
  (15–30 convex obstacles in 100 m × 80 m, four layouts); grid planners plan them rasterised at
  ``RASTER`` m.

Polygon planners (``visibility_graph``, ``aco_maklink*``) run on the polygon suite only (their
grid-map conversion of a 100×100 random grid has thousands of cell squares). Every gap is to
the map's exact Euclidean optimum (visibility graph; stored in ``tests/data/generated`` for
the grid suites, computed here for the polygon maps): ``raw`` is the planner's own path (its
walk, search or trajectory), ``paper smoothing`` the path after the planner's own smoothing
stage (seed 004's triplet deletion; "–" where it has none), ``final`` the returned length, and
``+ refine`` a second run of the same row with the request-level ``refine`` stage. A run that
does not return SOLVED within the sync time limit counts as a failure and is left out of the
gaps. Rows are the defaults, then the ablations: ``alpha = 0`` (no pheromone), each paper
option and each seed-004 mechanism switched off, A* + refine (the ``+ refine`` column of
``astar``) and one colony iteration + refine; ``+ refine`` is run for the rows where it is
asked about (the rest: "–").
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import runner  # noqa: E402
from planners.generate import random_polygon_map  # noqa: E402
from planners.polygons import PolygonEnv  # noqa: E402
from planners.problem import Budget, PlanResult, Problem  # noqa: E402
from planners.registry import REGISTRY  # noqa: E402
from tests.planners.generated import (  # noqa: E402
    DENSITIES,
    MOVINGAI_CASES,
    grid_key,
    movingai_problem,
    random_grid,
    stored_optima,
)

TIME_LIMIT_S = 30.0  # PLANNER_SYNC_TIME_LIMIT_S default
RASTER = 1.0  # m: grid planners on the polygon maps (100 × 80 cells)
PAPER_ACO = {
    "heuristic": "goal_distance",
    "beta": 5.0,
    "deposit": "paper",
    "dead_end": "discard",
    "pheromone": "cell",
}
PAPER_HYBRID = {
    "heuristic": "paper",
    "beta": 6.0,
    "deposit": "paper",
    "dead_end": "discard",
    "pheromone": "cell",
    "b": 1.0,
    "initial_pheromone": "seed",
    "field_norm": "printed",
    "k_r": 1.0,
}


@dataclass(frozen=True)
class Row:
    label: str
    planner: str
    params: dict[str, Any]
    note: str = ""
    refine: bool = False  # also run it with the request-level refine stage (+ refine column)


ROWS = [
    Row("astar", "astar", {}, "exact on the 8-connected lattice; + refine: A* + refine", True),
    Row("dijkstra", "dijkstra", {}),
    Row("theta_star", "theta_star", {}, "", True),
    Row("visibility_graph", "visibility_graph", {}, "the optimum itself"),
    Row("aco", "aco", {}, "defaults", True),
    Row("aco alpha=0", "aco", {"alpha": 0.0}, "no pheromone"),
    Row("aco paper (seed 002)", "aco", PAPER_ACO, "all paper options"),
    Row("aco deposit=paper", "aco", {"deposit": "paper"}, "every ant deposits"),
    Row("aco heuristic=goal_distance", "aco", {"heuristic": "goal_distance", "beta": 5.0}),
    Row("aco dead_end=discard", "aco", {"dead_end": "discard"}),
    Row("aco beta=5", "aco", {"beta": 5.0}, "the paper's β with the detour heuristic"),
    Row("aco restart_after=10", "aco", {"restart_after": 10}, "stagnation restarts"),
    Row("aco 1 iteration", "aco", {"iterations": 1}, "+ refine: one iteration + refine", True),
    Row("aco_hybrid", "aco_hybrid", {}, "defaults (refine off)", True),
    Row("aco_hybrid alpha=0", "aco_hybrid", {"alpha": 0.0}, "no pheromone"),
    Row("aco_hybrid paper (seed 004)", "aco_hybrid", PAPER_HYBRID, "all paper options"),
    Row("aco_hybrid candidates=1", "aco_hybrid", {"candidates": 1}, "only the shortest walk"),
    Row("aco_hybrid tau_ratio=0.001", "aco_hybrid", {"tau_ratio": 0.001}),
    Row(
        "aco_hybrid candidates=1 tau_ratio=0.001",
        "aco_hybrid",
        {"candidates": 1, "tau_ratio": 0.001},
        "the defaults before",
    ),
    Row(
        "aco_hybrid initial as printed",
        "aco_hybrid",
        {"initial_pheromone": "seed"},
        "seed 004's sine pattern",
    ),  # fmt: skip
    Row("aco_hybrid initial uniform", "aco_hybrid", {"initial_pheromone": "uniform"}),
    Row("aco_hybrid initial descent", "aco_hybrid", {"initial_pheromone": "descent"}),
    Row(
        "aco_hybrid field as printed",
        "aco_hybrid",
        {"field_norm": "printed", "k_r": 1.0},
        "F_att = k_a·(goal − x), k_r 1",
    ),  # fmt: skip
    Row("aco_hybrid angle off", "aco_hybrid", {"angle_power": 0.0}),
    Row("aco_hybrid field off", "aco_hybrid", {"b": 0.0}),
    Row("aco_hybrid PSO term off", "aco_hybrid", {"c1": 0.0, "c2": 0.0}),
    Row("aco_hybrid b=1", "aco_hybrid", {"b": 1.0}, "the spec's field weight"),
    Row("aco_hybrid repulsion off", "aco_hybrid", {"k_r": 0.0}, "k_r = 0"),
    Row("aco_hybrid k_a=0.01", "aco_hybrid", {"k_a": 0.01}, "attraction ~ repulsion"),
    Row("aco_hybrid smooth off", "aco_hybrid", {"smooth": False}),
    Row("aco_hybrid 1 iteration", "aco_hybrid", {"iterations": 1}, "", True),
    Row("aco_maklink", "aco_maklink", {}, "defaults"),
    Row("aco_maklink alpha=0", "aco_maklink", {"alpha": 0.0}, "no pheromone"),
    Row("aco_maklink_classic", "aco_maklink_classic", {}),
    Row("fdt", "fdt", {}, "", True),
    Row("fdt_apf", "fdt_apf", {}, "visit_penalty 30 (our extension)", True),
    Row("fdt_apf visit_penalty=0", "fdt_apf", {"visit_penalty": 0.0}, "the paper's planner"),
]


@dataclass
class Case:
    suite: str
    key: str
    problem: Problem
    optimum: float  # Euclidean (any-angle) optimum
    lattice: float  # 8-connected optimum (A*; on polygon maps of the RASTER grid)


def suite(seeds: int, polygon_seeds: int) -> list[Case]:
    optima = stored_optima()
    cases = [
        Case(
            "grids",
            grid_key(d, s),
            random_grid(100, d, s),
            optima[grid_key(d, s)]["any_angle"],
            optima[grid_key(d, s)]["grid"],
        )
        for d in DENSITIES
        for s in range(seeds)
    ]
    for scenario, line in MOVINGAI_CASES:
        problem, _ = movingai_problem(scenario, line)
        key = f"{scenario}:{line}"
        cases.append(Case("movingai", key, problem, optima[key]["any_angle"], optima[key]["grid"]))
    for s in range(polygon_seeds):
        spec = random_polygon_map(s)
        env = PolygonEnv.from_spec(spec["obstacles"], bounds=spec["bounds"])
        problem = Problem(env, tuple(spec["start"]), tuple(spec["goal"]), raster_resolution=RASTER)
        optimum = runner.run("visibility_graph", problem, seed=0).length
        lattice = runner.optimal_length(problem, any_angle=False)
        assert optimum is not None and lattice is not None
        key = f"polygon-{s}-{spec['layout']}"
        cases.append(Case("polygons", key, problem, optimum, lattice))
    return cases


def applies(row: Row, case: Case) -> bool:
    return REGISTRY[row.planner].kind == "grid" or case.suite == "polygons"


@dataclass
class Outcome:
    solved: bool
    raw: float = np.nan
    raw_lattice: float = np.nan  # raw walk over the 8-connected optimum (grid planners)
    smooth: float = np.nan
    final: float = np.nan
    refined: float = np.nan
    ms: float = np.nan


def plan(row: Row, case: Case, *, refine: bool) -> PlanResult:
    from dataclasses import replace

    problem = replace(case.problem, refine=refine)
    return runner.run(row.planner, problem, row.params, seed=7, budget=Budget(TIME_LIMIT_S))


def measure(row: Row, case: Case) -> Outcome:
    t0 = time.perf_counter()
    result = plan(row, case, refine=False)
    ms = (time.perf_counter() - t0) * 1000.0
    if not result.solved or result.length is None:
        return Outcome(False, ms=ms)
    gap = lambda length: length / case.optimum - 1.0  # noqa: E731
    by_name = {stage.name: stage.length for stage in result.stages}
    out = Outcome(True, raw=gap(result.stages[0].length), final=gap(result.length), ms=ms)
    if REGISTRY[row.planner].kind == "grid":
        out.raw_lattice = result.stages[0].length / case.lattice - 1.0
    if "smooth" in by_name:
        out.smooth = gap(by_name["smooth"])
    if row.refine:
        pulled = plan(row, case, refine=True)
        if pulled.solved and pulled.length is not None:
            out.refined = gap(pulled.length)
    return out


def pct(values: list[float], q: float) -> str:
    finite = [v for v in values if np.isfinite(v)]
    return f"{100 * float(np.percentile(finite, q)):+.1f} %" if finite else "–"


def table(rows: list[Row], cases: list[Case], results: dict[tuple[str, str], Outcome]) -> str:
    out = []
    for name in ("grids", "movingai", "polygons"):
        members = [c for c in cases if c.suite == name]
        if not members:
            continue
        out.append(f"\n### {name} ({len(members)} maps)\n")
        out.append(
            "| row | success | raw median (vs 8-conn.) | paper smoothing median | final median "
            "| final p90 | + refine median | median time | note |"
        )
        out.append("|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            got = [results[(row.label, c.key)] for c in members if (row.label, c.key) in results]
            if not got:
                continue
            solved = [o for o in got if o.solved]
            out.append(
                f"| {row.label} | {len(solved)}/{len(got)} "
                f"| {pct([o.raw for o in solved], 50)} "
                f"({pct([o.raw_lattice for o in solved], 50)}) "
                f"| {pct([o.smooth for o in solved], 50)} "
                f"| {pct([o.final for o in solved], 50)} | {pct([o.final for o in solved], 90)} "
                f"| {pct([o.refined for o in solved], 50)} "
                f"| {float(np.median([o.ms for o in got])):.0f} ms | {row.note} |"
            )
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="random grids per density")
    parser.add_argument("--polygon-seeds", type=int, default=4)
    parser.add_argument("--only", default="", help="comma-separated row labels or planners")
    parser.add_argument("--out", default="", help="also write the markdown here")
    args = parser.parse_args()
    wanted = {w for w in args.only.split(",") if w}
    rows = [r for r in ROWS if not wanted or r.label in wanted or r.planner in wanted]
    runner.warm_up()
    cases = suite(args.seeds, args.polygon_seeds)
    results: dict[tuple[str, str], Outcome] = {}
    for row in rows:
        t0 = time.perf_counter()
        for case in cases:
            if applies(row, case):
                results[(row.label, case.key)] = measure(row, case)
        sys.stderr.write(f"{row.label}: {time.perf_counter() - t0:.0f} s\n")
    text = (
        "## Planner scoreboard\n\n"
        f"`python benchmarks/scoreboard.py --seeds {args.seeds} --polygon-seeds "
        f"{args.polygon_seeds}`: gaps to the exact Euclidean optimum, seed 7 for every "
        f"stochastic run, time limit {TIME_LIMIT_S:g} s. In brackets: the raw path over the "
        f"8-connected optimum (grid planners; on polygon maps of the {RASTER:g} m raster).\n"
        + table(rows, cases, results)
    )
    sys.stdout.write(text)
    if args.out:
        Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
