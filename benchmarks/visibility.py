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

Part "movingai" (``--part movingai``): visibility_graph on the two 512×512 Moving AI maps in
``tests/data/movingai`` (random512-10-0: 10 % random obstacles, ~85 000 corners; maze512-1-0:
corridors of width 1), the last ``--queries`` scenario lines of each (the longest bucket),
planned through ``planners.runner.run`` exactly as a ``POST /v1/plan`` grid request is (no
registered map: every query prepares the grid's corners again) under a budget of the service's
default time limit (``sync_time_limit_s``); reported per query against that limit, with the
published octile optimum beside the any-angle length.

Part "large" (``--part large``, not in the default run): the largest grid the service takes
(2048×2048 = ``max_grid_cells``), random obstacles at 1 %, 5 % and 20 % (``default_rng(0)``),
one corner-to-corner query each through ``runner.run`` under the same budget.

Run: ``.venv/bin/python benchmarks/visibility.py`` (polygons and movingai;
``--part polygons|movingai|large``)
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
from typing import Any

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import metrics  # noqa: E402
from planners.grid import GridEnv  # noqa: E402
from planners.polygons import PolygonEnv  # noqa: E402
from planners.problem import Budget, Problem, Status  # noqa: E402
from planners.runner import run  # noqa: E402
from planners.visibility import VisibilityGraph, build  # noqa: E402
from service.settings import Settings  # noqa: E402

MOVINGAI = ROOT / "tests" / "data" / "movingai"
MOVINGAI_MAPS = ("random512-10-0", "maze512-1-0")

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


def movingai_queries(name: str, count: int) -> tuple[GridEnv, list[tuple[Any, Any, float]]]:
    """The map and its last ``count`` scenario lines as world (start, goal, published optimum)."""
    rows = (MOVINGAI / f"{name}.map").read_text().splitlines()
    height = int(rows[1].split()[1])
    env = GridEnv.from_rows(rows[4 : 4 + height])
    lines = [t for t in (MOVINGAI / f"{name}.map.scen").read_text().splitlines()[1:] if t]
    out = []
    for line in lines[-count:]:
        fields = line.split("\t")
        sx, sy, gx, gy = (int(v) for v in fields[4:8])
        out.append(((sx + 0.5, height - sy - 0.5), (gx + 0.5, height - gy - 0.5), float(fields[8])))
    return env, out


def movingai_part(count: int) -> None:
    limit = Settings().sync_time_limit_s
    warm = GridEnv.from_rows(["....", ".##.", "...."])
    run("visibility_graph", Problem(warm, (0.5, 0.5), (3.5, 2.5)), seed=0)  # load numba's code
    print(
        f"\nvisibility_graph on 512x512 Moving AI maps through planners.runner.run: the last "
        f"{count} scenario lines of each, budget = the default time limit ({limit:g} s), "
        "wall time per query (CPU time of the thread in brackets)"
    )
    for name in MOVINGAI_MAPS:
        env, queries = movingai_queries(name, count)
        walls, cpus, statuses, ratios = [], [], [], []
        for start, goal, published in queries:
            t0, c0 = time.perf_counter(), time.thread_time()
            result = run(
                "visibility_graph", Problem(env, start, goal), seed=0, budget=Budget(limit)
            )
            walls.append(time.perf_counter() - t0)
            cpus.append(time.thread_time() - c0)
            statuses.append(result.status.value)
            if result.length is not None:
                ratios.append(result.length / published)
        solved = statuses.count("SOLVED")
        print(
            f"  {name:<16} {solved}/{len(queries)} SOLVED; per query median "
            f"{np.median(walls):.3f} s ({np.median(cpus):.3f}), max {max(walls):.3f} s "
            f"({max(cpus):.3f}); max / limit {max(walls) / limit:.3f}; any-angle / octile "
            f"optimum {min(ratios, default=math.nan):.4f}-{max(ratios, default=math.nan):.4f}"
        )
        others = sorted(set(statuses) - {"SOLVED"})
        if others:
            print(f"    other statuses: {others}")


def large_part() -> None:
    limit = Settings().sync_time_limit_s
    size = 2048
    print(f"\nvisibility_graph on {size}x{size} random grids, corner to corner, budget {limit:g} s")
    for density in (0.01, 0.05, 0.20):
        blocked = np.random.default_rng(0).random((size, size)) < density
        blocked[-2:, :2] = blocked[:2, -2:] = False
        problem = Problem(GridEnv(blocked), (0.5, 0.5), (size - 0.5, size - 0.5))
        t0, c0 = time.perf_counter(), time.thread_time()
        result = run("visibility_graph", problem, seed=0, budget=Budget(limit))
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        print(
            f"  {density:4.0%}: {result.status.value}, length {result.length}, "
            f"{result.extras.get('expanded_corners')} corners expanded of "
            f"{result.extras.get('graph_nodes')}; {wall:.2f} s wall ({cpu:.2f} s CPU)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="our runs per map")
    parser.add_argument("--anchor-repeats", type=int, default=1, help="anchor runs on 'stars'")
    parser.add_argument("--queries", type=int, default=20)
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    parser.add_argument("--part", choices=["all", "polygons", "movingai", "large"], default="all")
    args = parser.parse_args()
    if args.part in ("all", "polygons"):
        polygon_part(args)
    if args.part in ("all", "movingai"):
        movingai_part(args.queries)
    if args.part == "large":
        large_part()


def polygon_part(args: argparse.Namespace) -> None:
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
