"""Our A* against nano-astar (PyPI, C++ core, octile heuristic, no corner cutting) on the same maps.

    python benchmarks/astar.py [--repeats 5] [--rounds 3] [--clock cpu|wall]

Maps: a 1000x1000 grid with 20 % random obstacles (``numpy.random.default_rng(0)``, start (0,0)
and goal (999,999) made free) and the Moving AI maps ``random512-10-0`` and ``maze512-1-0`` with
the last (longest-bucket) line of their ``.scen`` files. nano-astar runs in its own venv
(``.bench/astar-venv``, created on first use) in a persistent subprocess; ours runs in this
process. Single runs alternate (ours, theirs, ours through the runner) so that machine load
hits both alike; the ratios are medians over those adjacent pairs. Timed:

- ``plan``: ``planners.search.plan_astar`` on a prepared problem (the planner function itself,
  including its per-call array set-up) - the figure compared with nano-astar;
- ``run``: the same through ``planners.runner.run`` (validation, reachability proof, stitching,
  collision check of the result, metrics);
- ``reach``: the reachability proof alone (``scipy.ndimage.label`` of free space); the runner
  skips it for complete searches such as A* unless the search is cut short.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners.grid import GridEnv  # noqa: E402
from planners.metrics import length  # noqa: E402
from planners.problem import Budget, Problem  # noqa: E402
from planners.runner import reachable, run  # noqa: E402
from planners.search import AStarParams, plan_astar  # noqa: E402

MOVINGAI = ROOT / "tests" / "data" / "movingai"
VENV = ROOT / ".bench" / "astar-venv"
ANCHOR = "nano-astar==0.1.2"

# The anchor's side: reads "<index> <repeats>" lines, answers one JSON line each.
WORKER = r"""
import json, sys, time
clock = getattr(time, sys.argv[3])
import numpy as np
from nano_astar import astar
grids = [np.ascontiguousarray(np.load(p)) for p in sys.argv[1].split(",")]
ends = json.loads(sys.argv[2])
for line in sys.stdin:
    i, reps = (int(v) for v in line.split())
    (s, g) = ends[i]
    times = []
    for _ in range(reps):
        t = clock()
        out = astar(grids[i], tuple(s), tuple(g), heuristic="octile", diagonal=True)
        times.append((clock() - t) * 1000.0)
    path, cost = out
    print(json.dumps({"cost": cost, "cells": len(path), "times": times}), flush=True)
"""


def read_map(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    height = int(lines[1].split()[1])
    return lines[4 : 4 + height]


def last_scenario(path: Path) -> tuple[tuple[int, int], tuple[int, int], float]:
    """(start, goal) as (row, col) and the optimal length of the file's last line."""
    lines = [t for t in path.read_text().splitlines() if t.strip()]
    fields = lines[-1].split("\t")
    sx, sy, gx, gy = (int(v) for v in fields[4:8])
    return (sy, sx), (gy, gx), float(fields[8])


def maps() -> list[tuple[str, np.ndarray, tuple[int, int], tuple[int, int], float | None]]:
    rng = np.random.default_rng(0)
    blocked = rng.random((1000, 1000)) < 0.2
    blocked[0, 0] = blocked[999, 999] = False
    out: list[tuple[str, np.ndarray, tuple[int, int], tuple[int, int], float | None]] = [
        ("random 1000x1000 20%", blocked, (0, 0), (999, 999), None)
    ]
    for name in ("random512-10-0", "maze512-1-0"):
        env = GridEnv.from_rows(read_map(MOVINGAI / f"{name}.map"))
        start, goal, optimal = last_scenario(MOVINGAI / f"{name}.map.scen")
        out.append((name, env.blocked, start, goal, optimal))
    return out


def ensure_venv() -> Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    check = subprocess.run([str(python), "-c", "import nano_astar"], capture_output=True)
    if check.returncode != 0:
        subprocess.run([str(python), "-m", "pip", "install", "-q", ANCHOR], check=True)
    return python


CLOCKS = {"cpu": "thread_time", "wall": "perf_counter"}


def timings_ms(
    fn: Callable[..., object], repeats: int, clock: Callable[[], float], **kw: object
) -> list[float]:
    times = []
    for _ in range(repeats):
        t = clock()
        fn(**kw)
        times.append((clock() - t) * 1000.0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCKS),
        default="cpu",
        help="cpu: the thread's CPU time (both sides; robust on a shared machine); wall: elapsed",
    )
    args = parser.parse_args()
    clock_name = CLOCKS[args.clock]
    clock = getattr(time, clock_name)

    python = ensure_venv()
    cases = maps()
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for i, (_, blocked, *_rest) in enumerate(cases):
            files.append(str(Path(tmp) / f"grid{i}.npy"))
            np.save(files[-1], blocked.astype(np.uint8))
        ends = json.dumps([[list(c[2]), list(c[3])] for c in cases])
        worker = subprocess.Popen(
            [str(python), "-c", WORKER, ",".join(files), ends, clock_name],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert worker.stdin is not None and worker.stdout is not None

        def theirs(i: int, reps: int) -> dict[str, object]:
            worker.stdin.write(f"{i} {reps}\n")  # type: ignore[union-attr]
            worker.stdin.flush()  # type: ignore[union-attr]
            return json.loads(worker.stdout.readline())  # type: ignore[union-attr]

        print(f"A*: ours (planners.search, numba) vs {ANCHOR} (C++), 8-connected, octile,")
        print(f"no corner cutting; medians of {args.rounds} x {args.repeats} runs after warm-up,")
        print(f"{args.clock} time (time.{clock_name}) on both sides.\n")
        header = (
            f"{'map':<22}{'our cost':>12}{'their cost':>12}{'expanded':>10}{'plan ms':>9}"
            f"{'run ms':>9}{'reach ms':>9}{'nano ms':>9}{'plan/nano':>10}{'run/nano':>9}"
        )
        print(header)
        print("-" * len(header))
        for i, (name, blocked, start, goal, optimal) in enumerate(cases):
            env = GridEnv(blocked)
            a, b = env.cell_centers(np.array([start, goal]))
            problem = Problem(env, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
            plan_once = partial(plan_astar, problem, AStarParams(), rng=np.random.default_rng(0))
            run_once = partial(run, "astar", problem, seed=0)
            reach_once = partial(reachable, env, problem)

            result = plan_once(budget=Budget())  # warm-up (numba cache load)
            run_once(budget=Budget())
            anchor = theirs(i, 1)
            ours_plan: list[float] = []
            ours_run: list[float] = []
            ours_reach: list[float] = []
            nano: list[float] = []
            for _ in range(args.rounds * args.repeats):  # one of each in turn: same load
                ours_plan += timings_ms(plan_once, 1, clock, budget=Budget())
                nano += theirs(i, 1)["times"]  # type: ignore[arg-type]
                ours_run += timings_ms(run_once, 1, clock, budget=Budget())
                ours_reach += timings_ms(reach_once, 1, clock)
            cost = length(result.path)
            their_cost = float(anchor["cost"])  # type: ignore[arg-type]
            p, r, q, n = (float(np.median(x)) for x in (ours_plan, ours_run, ours_reach, nano))
            # Ratios: median over the adjacent pairs, robust to load that drifts between pairs.
            plan_ratio = float(np.median(np.array(ours_plan) / np.array(nano)))
            run_ratio = float(np.median(np.array(ours_run) / np.array(nano)))
            print(
                f"{name:<22}{cost:>12.5f}{their_cost:>12.5f}{result.expanded:>10}{p:>9.1f}"
                f"{r:>9.1f}{q:>9.1f}{n:>9.1f}{plan_ratio:>10.2f}{run_ratio:>9.2f}"
            )
            if abs(cost - their_cost) > 1e-6 * max(1.0, cost):
                print(f"  COST MISMATCH on {name}: {cost!r} vs {their_cost!r}")
            if optimal is not None:
                print(f"  {'':<20}Moving AI optimum of the .scen's last line: {optimal}")
        worker.stdin.close()
        worker.wait()


if __name__ == "__main__":
    main()
