"""Seed 003's Table 1 on our reconstruction of its factory, plus MAKLINK timings.

Run: ``.venv/bin/python benchmarks/maklink.py [--runs 50] [--random 20]``

Compares ``aco_maklink_classic`` (the paper's traditional colony) and ``aco_maklink`` (its
improved colony), with the paper's parameters, over ``--runs`` seeds on the factory map in
``tests/planners/factory_map.json`` (the paper's map was not published; ours is a
reconstruction). Prints mean best length, mean convergence iteration, the visibility-graph
optimum, the best path through the MAKLINK nodes, and the median time per run; then the same
ratios on random layouts from a fixed-seed generator, to show how map-dependent the figures are.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Point, Polygon

from planners.maklink.graph import build_maklink
from planners.polygons import PolygonEnv
from planners.problem import Problem, Status
from planners.runner import run

ROOT = Path(__file__).resolve().parents[1]
FACTORY = ROOT / "tests" / "planners" / "factory_map.json"
PAPER = {"aco_maklink": (60.31, 46), "aco_maklink_classic": (68.24, 75)}
CONFIGS = [
    ("traditional", "aco_maklink_classic", False),
    ("improved", "aco_maklink", False),
    ("improved+smooth", "aco_maklink", True),
]


def midpoint_bound(env: PolygonEnv, start: tuple[float, float], goal: tuple[float, float]) -> float:
    """Shortest path that only turns at MAKLINK nodes (what the improved colony can reach)."""
    maklink = build_maklink(env)
    nodes = maklink.network(start, goal).nodes
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    visible = maklink.workspace.segments_free(nodes[i], nodes[j])
    weights = np.zeros((n, n))
    weights[i[visible], j[visible]] = np.hypot(*(nodes[i] - nodes[j]).T)[visible]
    dist = dijkstra(csr_matrix(weights + weights.T), indices=n - 2)
    return float(dist[n - 1])


def colony_runs(name: str, problem: Problem, smooth: bool, seeds: range) -> dict[str, float]:
    lengths, iterations, times = [], [], []
    for seed in seeds:
        result = run(name, problem, {"smooth": smooth}, seed=seed)
        if result.status is not Status.SOLVED or result.length is None:
            raise SystemExit(f"{name} seed {seed}: {result.status} {result.message}")
        lengths.append(result.length)
        iterations.append(result.best_iteration or 0)
        times.append(result.planning_time_ms)
    return {
        "mean": float(np.mean(lengths)),
        "min": float(np.min(lengths)),
        "max": float(np.max(lengths)),
        "iter": float(np.mean(iterations)),
        "ms": statistics.median(times),
    }


def factory_table(runs: int) -> None:
    spec = json.loads(FACTORY.read_text())
    env = PolygonEnv.from_spec(spec["obstacles"], bounds=spec["bounds"])
    start, goal = tuple(spec["start"]), tuple(spec["goal"])
    problem = Problem(env, start, goal)
    for name in ("aco_maklink_classic", "aco_maklink"):
        run(name, problem, {"iterations": 2}, seed=0)  # compile / load numba code first

    build_ms = []
    for _ in range(200):
        t0 = time.perf_counter()
        maklink = build_maklink(env)
        build_ms.append((time.perf_counter() - t0) * 1000.0)
    optimum = run("visibility_graph", problem, seed=0).length or float("nan")
    bound = midpoint_bound(env, start, goal)

    print(f"Map: {FACTORY.relative_to(ROOT)} (reconstruction; the paper's map is unpublished)")
    print(f"  50 m x 40 m, S{start}, T{goal}, {len(env.obstacles)} convex obstacles")
    print(
        f"MAKLINK construction: median {statistics.median(build_ms):.2f} ms over 200 builds "
        f"(target < 20 ms); {len(maklink.links)} free links, {len(maklink.regions)} convex regions"
    )
    print(f"Visibility-graph optimum: {optimum:.2f} m")
    print(
        f"Shortest path turning only at MAKLINK nodes: {bound:.2f} m "
        "(no colony path, smoothed or not, is shorter)"
    )
    print()
    print(f"Seed 003 Table 1, {runs} runs each (seeds 0..{runs - 1}), paper's parameters:")
    header = (
        f"{'algorithm':<16} {'mean best (m)':>13} {'min':>7} {'max':>7} {'/optimum':>9} "
        f"{'mean conv. iter':>15} {'median ms/run':>13} {'paper (m / iter)':>17}"
    )
    print(header)
    print("-" * len(header))
    rows = {}
    for label, name, smooth in CONFIGS:
        r = colony_runs(name, problem, smooth, range(runs))
        rows[label] = r
        paper = PAPER[name] if not smooth else None
        paper_txt = f"{paper[0]:.2f} / {paper[1]}" if paper else "-"
        print(
            f"{label:<16} {r['mean']:>13.2f} {r['min']:>7.2f} {r['max']:>7.2f} "
            f"{r['mean'] / optimum:>9.3f} {r['iter']:>15.1f} {r['ms']:>13.1f} {paper_txt:>17}"
        )
    ratio = rows["improved"]["mean"] / rows["traditional"]["mean"]
    print(
        f"improved / traditional mean length: {ratio:.3f} (paper: {60.31 / 68.24:.3f}); "
        f"targets: one 20-ant x 100-iteration run < 100 ms"
    )


def random_layout(gen: np.random.Generator) -> PolygonEnv | None:
    start, goal = Point(5, 35), Point(45, 5)
    polygons: list[Polygon] = []
    for _ in range(200):
        t, offset = gen.uniform(0.2, 0.8), gen.uniform(-8.0, 8.0)
        centre = np.array([5 + 40 * t, 35 - 30 * t]) + offset * np.array([0.6, 0.8])
        pts = centre + gen.uniform(-1, 1, (6, 2)) * gen.uniform(3, 8, 2)
        hull = Polygon(pts).convex_hull
        if hull.area < 10 or hull.distance(start) < 3 or hull.distance(goal) < 3:
            continue
        if not Polygon([(1, 1), (49, 1), (49, 39), (1, 39)]).contains(hull):
            continue
        if any(hull.distance(q) < 2.0 for q in polygons):
            continue
        polygons.append(hull)
        if len(polygons) == 4:
            obstacles = [np.asarray(p.exterior.coords)[:-1].tolist() for p in polygons]
            env = PolygonEnv.from_spec(obstacles, bounds=[0, 0, 50, 40])
            return None if env.segment_free((5, 35), (45, 5)) else env
    return None


def random_table(layouts: int, seeds: int) -> None:
    gen = np.random.default_rng(2024)
    ratios: dict[str, list[float]] = {label: [] for label, _, _ in CONFIGS}
    bounds: list[float] = []
    done = 0
    while done < layouts:
        env = random_layout(gen)
        if env is None:
            continue
        problem = Problem(env, (5, 35), (45, 5))
        optimum = run("visibility_graph", problem, seed=0).length or float("nan")
        bounds.append(midpoint_bound(env, (5, 35), (45, 5)) / optimum)
        for label, name, smooth in CONFIGS:
            ratios[label].append(colony_runs(name, problem, smooth, range(seeds))["mean"] / optimum)
        done += 1
    print()
    print(
        f"{layouts} random layouts of 4 convex obstacles between S and T (generator seed 2024), "
        f"{seeds} runs each: mean length / visibility-graph optimum"
    )
    print(f"{'':<16} {'median':>8} {'min':>8} {'max':>8}")
    for label, values in [("MAKLINK bound", bounds), *ratios.items()]:
        v = np.array(values)
        print(f"{label:<16} {np.median(v):>8.3f} {v.min():>8.3f} {v.max():>8.3f}")
    better = np.mean(np.array(ratios["improved"]) < np.array(ratios["traditional"]))
    print(f"improved mean below traditional on {better:.0%} of the layouts")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--random", type=int, default=20, help="random layouts (0 to skip)")
    parser.add_argument("--random-seeds", type=int, default=10)
    args = parser.parse_args()
    factory_table(args.runs)
    if args.random:
        random_table(args.random, args.random_seeds)


if __name__ == "__main__":
    main()
