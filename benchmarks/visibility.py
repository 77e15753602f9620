"""Our visibility graph against extremitypathfinder 2.7.2 on the same maps and queries.

Maps: (1) "regular": a 100 m × 60 m boundary with 10 regular polygons (3–8 sides, radius 7 m)
in a 5 × 2 layout; (2) "stars": a 200 m × 100 m boundary with 200 star-shaped 10-gons (2000
obstacle vertices, radii 1.5–3.5 m, jittered on a 20 × 10 lattice, ``default_rng(0)``). On each,
20 random start/goal pairs in free space (``numpy.random.default_rng(0)``). Each side does one
build (map → graph, including the map's validation) plus the 20 queries; both are warmed up
first (numba), and the whole build + 20 queries is repeated; the median total is reported, in
CPU time of the planning thread by default (``--clock wall`` for elapsed time).

extremitypathfinder pins numpy < 2, so it is installed (with its numba extra, its fastest
configuration) into its own venv ``.bench/visibility-venv`` and run in a subprocess that reads
the same maps and queries as JSON and prints its lengths and timings. It needs about a minute
per run on "stars", so it runs ``--anchor-repeats`` times there (default 1).

Run: ``.venv/bin/python benchmarks/visibility.py``
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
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
clock = getattr(time, spec["clock"])

def once(case):
    t0 = clock()
    env = PolygonEnvironment()
    env.store(case["boundary"], case["holes"], validate=False)  # also prepares the graph
    t1 = clock()
    lengths = []
    for s, g in case["queries"]:
        path, length = env.find_shortest_path(tuple(s), tuple(g))
        lengths.append(None if length is None else float(length))
    t2 = clock()
    return t1 - t0, t2 - t1, lengths

once(spec["cases"][0])  # warm-up: numba compilation
out = []
for case in spec["cases"]:
    runs = [once(case) for _ in range(case["repeats"])]
    out.append({"build_s": [r[0] for r in runs], "query_s": [r[1] for r in runs],
                "lengths": runs[-1][2]})
json.dump(out, sys.stdout)
"""
CLOCKS = {"cpu": "thread_time", "wall": "perf_counter"}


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


def star_map(seed: int = 0) -> tuple[list[list[float]], list[list[list[float]]]]:
    """Boundary and 200 star-shaped 10-gons (clockwise), 2000 obstacle vertices in all."""
    rng = np.random.default_rng(seed)
    boundary = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]
    holes = []
    for k in range(200):
        cx = 5.0 + 10.0 * (k % 20) + rng.uniform(-1.0, 1.0)
        cy = 5.0 + 10.0 * (k // 20) + rng.uniform(-1.0, 1.0)
        angles = 2 * math.pi * np.arange(10) / 10 + rng.uniform(0.0, 2 * math.pi)
        radii = rng.uniform(1.5, 3.5, 10)
        ring = np.column_stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)])
        holes.append(ring[::-1].tolist())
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
    boundary: list[list[float]],
    holes: list[list[list[float]]],
    queries: list,
    repeats: int,
    clock: Callable[[], float],
) -> tuple[list[float], list[float], list[float | None]]:
    def once() -> tuple[float, float, list[float | None]]:
        t0 = clock()
        env = PolygonEnv.from_spec(holes, boundary=boundary)
        graph = build(env)
        assert isinstance(graph, VisibilityGraph)
        t1 = clock()
        lengths: list[float | None] = []
        for s, g in queries:
            path = graph.shortest_path(tuple(s), tuple(g))
            lengths.append(None if path is None else metrics.length(path))
        t2 = clock()
        return t1 - t0, t2 - t1, lengths

    once()  # warm-up: load numba's cached machine code
    runs = [once() for _ in range(repeats)]
    return [r[0] for r in runs], [r[1] for r in runs], runs[-1][2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="our runs per map")
    parser.add_argument("--anchor-repeats", type=int, default=1, help="anchor runs on 'stars'")
    parser.add_argument("--queries", type=int, default=20)
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    args = parser.parse_args()
    clock_name = CLOCKS[args.clock]
    clock = getattr(time, clock_name)

    # name, description, (boundary, holes), anchor repeats, target ratio, target total (s)
    cases = [
        ("regular", "100x60, 10 regular polygons (3-8 sides, radius 7, 5x2)", benchmark_map(),
         args.repeats, 2.0, None),
        ("stars", "200x100, 200 star-shaped 10-gons (2000 vertices)", star_map(),
         args.anchor_repeats, 0.1, 0.050),
    ]  # fmt: skip
    specs = []
    for _, _, (boundary, holes), anchor_repeats, _, _ in cases:
        env = PolygonEnv.from_spec(holes, boundary=boundary)
        queries = random_queries(env, args.queries)
        specs.append({"boundary": boundary, "holes": holes, "queries": queries,
                      "repeats": anchor_repeats})  # fmt: skip
    print(
        f"{args.queries} random queries per map (seed 0); median of the runs of one build + all "
        f"queries after one warm-up run each; {args.clock} time (time.{clock_name})"
    )
    ours = [run_ours(c["boundary"], c["holes"], c["queries"], args.repeats, clock) for c in specs]

    python = ensure_anchor_venv()
    proc = subprocess.run(
        [str(python), "-c", ANCHOR_SCRIPT],
        input=json.dumps({"cases": specs, "clock": clock_name}),
        capture_output=True,
        text=True,
        check=True,
    )
    theirs_all = json.loads(proc.stdout)

    def summary(name: str, b: list[float], q: list[float], n: int) -> float:
        totals = np.add(b, q)
        total = float(np.median(totals))
        print(
            f"  {name:<28} build {np.median(b) * 1e3:9.2f} ms   {n} queries "
            f"{np.median(q) * 1e3:8.2f} ms   total {total * 1e3:9.2f} ms "
            f"(best {totals.min() * 1e3:.2f} ms, {len(b)} runs)"
        )
        return total

    for (name, text, _, _, ratio_target, total_target), spec, mine, theirs in zip(
        cases, specs, ours, theirs_all, strict=True
    ):
        env = PolygonEnv.from_spec(spec["holes"], boundary=spec["boundary"])
        print(f"\nmap {name}: {text}")
        ours_total = summary("ours (visibility_graph)", mine[0], mine[1], len(spec["queries"]))
        theirs_total = summary(
            "extremitypathfinder 2.7.2", theirs["build_s"], theirs["query_s"], len(spec["queries"])
        )
        goal = f"target <= {ratio_target}"
        if total_target is not None:
            goal += f" and ours <= {total_target * 1e3:.0f} ms"
        print(f"  ratio ours/theirs (total): {ours_total / theirs_total:.4f}  ({goal})")
        ours_len, their_len = mine[2], theirs["lengths"]
        equal = all(
            (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= 1e-6)
            for a, b in zip(ours_len, their_len, strict=True)
        )
        worst = max(
            (abs(a - b) for a, b in zip(ours_len, their_len, strict=True) if a and b),
            default=0.0,
        )
        print(f"  all lengths equal to 1e-6: {equal}  (max difference {worst:.2e})")
        if not equal:
            for i, (a, b) in enumerate(zip(ours_len, their_len, strict=True)):
                print(f"    query {i}: {spec['queries'][i]} ours {a} theirs {b}")
        # For reference: the same queries through the full runner (validation, reachability,
        # a fresh build per query, path check), as the service runs them.
        t0 = clock()
        for s, g in spec["queries"]:
            result = run("visibility_graph", Problem(env, tuple(s), tuple(g)), seed=0)
            assert result.status is Status.SOLVED
        per_query = (clock() - t0) / len(spec["queries"])
        print(f"  reference: runner.run per query (build included): {per_query * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
