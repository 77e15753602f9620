"""Our visibility graph against extremitypathfinder 2.7.2 on the same map and queries.

Map: a 100 m × 60 m boundary with 10 regular polygons (3–8 sides, radius 7 m) in a 5 × 2
layout; 20 random start/goal pairs in free space (``numpy.random.default_rng(0)``). Each side
does one build (map → graph) plus the 20 queries; both are warmed up once first (numba), and
the whole build + 20 queries is repeated ``--repeats`` times; the median total is reported.

extremitypathfinder pins numpy < 2, so it is installed (with its numba extra, its fastest
configuration) into its own venv ``.bench/visibility-venv`` and run in a subprocess that reads
the same map and queries as JSON and prints its lengths and timings.

Run: ``.venv/bin/python benchmarks/visibility.py``
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import metrics  # noqa: E402
from planners.polygons import PolygonEnv  # noqa: E402
from planners.problem import Problem, Status  # noqa: E402
from planners.runner import run  # noqa: E402
from planners.visibility import VisibilityGraph, build  # noqa: E402

ANCHOR = "extremitypathfinder[numba]==2.7.2"
VENV = ROOT / ".bench" / "visibility-venv"

ANCHOR_SCRIPT = r"""
import json, sys, time
import numpy as np
from extremitypathfinder import PolygonEnvironment

spec = json.load(sys.stdin)
boundary = spec["boundary"]
holes = spec["holes"]
queries = spec["queries"]

def once():
    t0 = time.perf_counter()
    env = PolygonEnvironment()
    env.store(boundary, holes, validate=False)  # also prepares the graph
    t1 = time.perf_counter()
    lengths = []
    for s, g in queries:
        path, length = env.find_shortest_path(tuple(s), tuple(g))
        lengths.append(None if length is None else float(length))
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, lengths

once()  # warm-up: numba compilation
runs = [once() for _ in range(spec["repeats"])]
json.dump({"build_s": [r[0] for r in runs], "query_s": [r[1] for r in runs],
           "lengths": runs[-1][2]}, sys.stdout)
"""


def benchmark_map() -> tuple[list[list[float]], list[list[list[float]]]]:
    """Boundary (counter-clockwise) and 10 regular polygons (clockwise), as vertex lists."""
    boundary = [[0.0, 0.0], [100.0, 0.0], [100.0, 60.0], [0.0, 60.0]]
    holes = []
    sides = [3, 4, 5, 6, 7, 8, 3, 4, 5, 6]
    for k, n in enumerate(sides):
        cx, cy = 10.0 + 20.0 * (k % 5), 15.0 + 30.0 * (k // 5)
        angles = 2 * math.pi * np.arange(n) / n + math.pi / 2
        ring = np.column_stack([cx + 7.0 * np.cos(angles), cy + 7.0 * np.sin(angles)])
        holes.append(ring[::-1].tolist())  # clockwise
    return boundary, holes


def random_queries(env: PolygonEnv, count: int, seed: int = 0) -> list[list[list[float]]]:
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = env.extent
    points: list[list[float]] = []
    # Strictly free points (a margin keeps both libraries' point-in-polygon tests unambiguous).
    clear = env.free.buffer(-1e-3)
    while len(points) < 2 * count:
        p = [float(rng.uniform(xmin, xmax)), float(rng.uniform(ymin, ymax))]
        if clear.contains(shapely.Point(p)):
            points.append(p)
    return [[points[2 * i], points[2 * i + 1]] for i in range(count)]


def ensure_anchor_venv() -> Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        print(f"creating {VENV} and installing {ANCHOR} ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    check = subprocess.run(
        [
            str(python),
            "-c",
            "import extremitypathfinder, importlib.metadata as m; "
            "print(m.version('extremitypathfinder'))",
        ],
        capture_output=True,
        text=True,
    )
    if check.returncode != 0 or check.stdout.strip() != "2.7.2":
        subprocess.run([str(python), "-m", "pip", "install", "-q", ANCHOR], check=True)
    return python


def run_ours(
    boundary: list[list[float]], holes: list[list[list[float]]], queries: list, repeats: int
) -> tuple[list[float], list[float], list[float | None]]:
    def once() -> tuple[float, float, list[float | None]]:
        t0 = time.perf_counter()
        env = PolygonEnv.from_spec(holes, boundary=boundary)
        graph = build(env)
        assert isinstance(graph, VisibilityGraph)
        t1 = time.perf_counter()
        lengths: list[float | None] = []
        for s, g in queries:
            path = graph.shortest_path(tuple(s), tuple(g))
            lengths.append(None if path is None else metrics.length(path))
        t2 = time.perf_counter()
        return t1 - t0, t2 - t1, lengths

    once()  # warm-up: load numba's cached machine code
    runs = [once() for _ in range(repeats)]
    return [r[0] for r in runs], [r[1] for r in runs], runs[-1][2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--queries", type=int, default=20)
    args = parser.parse_args()

    boundary, holes = benchmark_map()
    env = PolygonEnv.from_spec(holes, boundary=boundary)
    queries = random_queries(env, args.queries)
    print(
        f"map: 100x60 boundary, {len(holes)} regular polygons (3-8 sides, radius 7, 5x2), "
        f"{len(queries)} random queries (seed 0); median of {args.repeats} runs of "
        "one build + all queries, after one warm-up run each"
    )

    ours_build, ours_query, ours_len = run_ours(boundary, holes, queries, args.repeats)

    python = ensure_anchor_venv()
    spec = {"boundary": boundary, "holes": holes, "queries": queries, "repeats": args.repeats}
    proc = subprocess.run(
        [str(python), "-c", ANCHOR_SCRIPT],
        input=json.dumps(spec),
        capture_output=True,
        text=True,
        check=True,
    )
    theirs = json.loads(proc.stdout)

    def summary(name: str, b: list[float], q: list[float]) -> float:
        totals = np.add(b, q)
        total = float(np.median(totals))
        print(
            f"{name:<28} build {np.median(b) * 1e3:8.2f} ms   {len(queries)} queries "
            f"{np.median(q) * 1e3:8.2f} ms   total {total * 1e3:8.2f} ms "
            f"(best {totals.min() * 1e3:.2f} ms)"
        )
        return total

    ours_total = summary("ours (visibility_graph)", ours_build, ours_query)
    theirs_total = summary("extremitypathfinder 2.7.2", theirs["build_s"], theirs["query_s"])
    print(f"ratio ours/theirs (total): {ours_total / theirs_total:.3f}  (target <= 2)")

    equal = all(
        (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= 1e-6)
        for a, b in zip(ours_len, theirs["lengths"], strict=True)
    )
    worst = max(
        (abs(a - b) for a, b in zip(ours_len, theirs["lengths"], strict=True) if a and b),
        default=0.0,
    )
    print(f"all {len(queries)} lengths equal to 1e-6: {equal}  (max difference {worst:.2e})")
    if not equal:
        for i, (a, b) in enumerate(zip(ours_len, theirs["lengths"], strict=True)):
            print(f"  query {i}: {queries[i]} ours {a} theirs {b}")

    # For reference: the same queries through the full runner (validation, reachability,
    # a fresh build per query, path check), as the service runs them.
    t0 = time.perf_counter()
    for s, g in queries:
        result = run("visibility_graph", Problem(env, tuple(s), tuple(g)), seed=0)
        assert result.status is Status.SOLVED
    per_query = (time.perf_counter() - t0) / len(queries)
    print(f"reference: runner.run per query (build included): {per_query * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
