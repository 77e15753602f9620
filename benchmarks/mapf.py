"""Our MAPF solvers against pymapf 0.9.0 (PyPI, pure Python) on the Moving AI MAPF benchmark.

    python benchmarks/mapf.py [--limit 10] [--maps random-32-32-10,...] [--no-anchor]
                              [--coverage]

Instances: the first k agents of the ``-random-1`` and ``-even-1`` scenario files of
``random-32-32-10``, ``room-32-32-4``, ``maze-32-32-4`` (k = 10, 20, 50, 100),
``random-64-64-10`` (50, 100, 200, 400) and ``den312d`` (100, 250, 500, 1000); a k beyond the
file's agent count is skipped (the even-1 files are short: 90 agents on random-32-32-10, 200 on
random-64-64-10, 290 on den312d). Every solver gets ``--limit`` seconds per instance (10 s);
once a solver fails on a (map, scenario) the larger k are not tried (counted unsolved).

Ours run in this process through ``planners.mapf.runner.run`` (numba warmed first; every
solution re-checked by our conflict checker). pymapf runs in its own venv (``.bench/mapf-venv``,
created on first use) in one subprocess per run, killed at the limit + 5 s (its prioritized
planner has no time limit); its solutions are re-checked by our checker too. Times: ours
``planning_time_ms`` (lacam: also the time to its first solution), theirs ``Solution.runtime``.
lacam runs with its defaults: refinement while time remains, ending at the limit, at the lower
bound or after ``patience_s`` (2 s) without a cheaper plan; pymapf's LaCAM without its anytime
mode (so lacam's time column is its first solution, its cost the refined one). pibt and
prioritized run with their defaults too (iterated PIBT with 8 runs; prioritized with 8 further
orders after the first plan), their times include every run. Suboptimality = sum of costs /
sum of the agents' own distances (a lower bound). The load average (``os.getloadavg``) is
printed at the start and the end: the machine is shared.

``--coverage`` runs only lacam on every MAPF map in tests/data with all agents of both
scenario files (capped at 1000), to compare with the LaCAM* paper's 99 % within 10 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners.mapf.checker import find_conflicts  # noqa: E402
from planners.mapf.instance import MapfProblem  # noqa: E402
from planners.mapf.runner import run, warm_up  # noqa: E402
from planners.problem import Budget  # noqa: E402

MOVINGAI = ROOT / "tests" / "data" / "movingai"
VENV = ROOT / ".bench" / "mapf-venv"
ANCHOR = "pymapf==0.9.0"
CASES = {
    "random-32-32-10": (10, 20, 50, 100),
    "room-32-32-4": (10, 20, 50, 100),
    "maze-32-32-4": (10, 20, 50, 100),
    "random-64-64-10": (50, 100, 200, 400),
    "den312d": (100, 250, 500, 1000),
}
OURS = ("lacam", "pibt", "prioritized", "cbs")
THEIRS = ("lacam", "pibt", "prioritized", "cbs")

# The anchor's side: one instance as JSON on stdin, one JSON line out.
WORKER = r"""
import json, sys
import pymapf
job = json.load(sys.stdin)
grid = pymapf.GridMap(job["blocked"])
agents = [pymapf.Agent(f"a{i}", tuple(s), tuple(g))
          for i, (s, g) in enumerate(zip(job["starts"], job["goals"]))]
problem = pymapf.MAPFProblem(grid, agents)
limit = job["limit"]
kwargs = {
    "lacam": {"time_limit": limit, "max_expansions": 10**9, "anytime": False, "seed": 0},
    "pibt": {"time_limit": limit, "max_timestep": 10000, "seed": 0},
    "prioritized": {},
    "cbs": {"time_limit": limit, "max_expansions": 10**9},
}[job["solver"]]
solution = pymapf.get_solver(job["solver"], **kwargs).solve(problem)
if solution is None:
    print(json.dumps({"solved": False}))
else:
    paths = [solution.paths[a.name] for a in agents]
    print(json.dumps({"solved": True, "runtime": solution.runtime,
                      "paths": [[list(c) for c in p] for p in paths]}))
"""


@dataclass
class Outcome:
    solved: bool
    ms: float | None = None
    soc: int | None = None
    first_ms: float | None = None
    note: str = ""


@dataclass
class Instance:
    map_name: str
    scen: str
    k: int
    problem: MapfProblem
    lower_bound: int = 0
    results: dict[str, Outcome] = field(default_factory=dict)


def read_map(name: str) -> np.ndarray:
    lines = (MOVINGAI / f"{name}.map").read_text().splitlines()
    height = int(lines[1].removeprefix("height "))
    return np.array([[c not in ".G" for c in row] for row in lines[4 : 4 + height]])


def read_agents(name: str, scen: str) -> tuple[np.ndarray, np.ndarray]:
    """All agents of a scenario file as (row, col) cells: Moving AI (x, y) = (col, row)."""
    rows = (MOVINGAI / f"{name}-{scen}.scen").read_text().splitlines()[1:]
    fields = [r.split("\t") for r in rows if r.count("\t") == 8]
    starts = np.array([(int(f[5]), int(f[4])) for f in fields])
    goals = np.array([(int(f[7]), int(f[6])) for f in fields])
    return starts, goals


def ensure_venv() -> Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    check = subprocess.run([str(python), "-c", "import pymapf"], capture_output=True)
    if check.returncode != 0:
        subprocess.run([str(python), "-m", "pip", "install", "-q", ANCHOR], check=True)
    return python


def ours(solver: str, inst: Instance, limit: float) -> Outcome:
    result = run(solver, inst.problem, seed=0, budget=Budget(limit))
    inst.lower_bound = result.lower_bound or inst.lower_bound
    if not result.solved:
        return Outcome(False, note=result.status.value)
    return Outcome(True, result.planning_time_ms, result.sum_of_costs, result.first_solution_ms)


def theirs(python: Path, solver: str, inst: Instance, limit: float) -> Outcome:
    p = inst.problem
    job = {
        "blocked": p.blocked.astype(int).tolist(),
        "starts": p.starts.tolist(),
        "goals": p.goals.tolist(),
        "solver": solver,
        "limit": limit,
    }
    try:
        out = subprocess.run(
            [str(python), "-c", WORKER],
            input=json.dumps(job),
            capture_output=True,
            text=True,
            timeout=limit + 5,
        )
    except subprocess.TimeoutExpired:
        return Outcome(False, note="killed at the limit")
    if out.returncode != 0:
        return Outcome(False, note=out.stderr.strip().splitlines()[-1][:60])
    answer = json.loads(out.stdout)
    if not answer["solved"] or answer["runtime"] > limit:
        return Outcome(False, note="no solution")
    paths = [np.array(q) for q in answer["paths"]]
    # pymapf pads or trims paths its own way: cut each after its last arrival
    cut = []
    for q, g in zip(paths, p.goals, strict=True):
        away = np.flatnonzero((q != g).any(axis=1))
        cut.append(q[: (int(away[-1]) + 2 if away.size else 1)])
    conflicts = find_conflicts(p.blocked, p.starts, p.goals, cut)
    if conflicts:
        return Outcome(False, note=f"INVALID: {conflicts[0].describe()}")
    soc = sum(len(q) - 1 for q in cut)
    return Outcome(True, answer["runtime"] * 1000.0, soc)


def instances(maps: list[str]) -> list[Instance]:
    out = []
    for name in maps:
        blocked = read_map(name)
        for scen in ("random-1", "even-1"):
            starts, goals = read_agents(name, scen)
            for k in CASES[name]:
                if k <= len(starts):
                    out.append(Instance(name, scen, k, MapfProblem(blocked, starts[:k], goals[:k])))
    return out


def cell(o: Outcome | None) -> str:
    if o is None:
        return "–"
    if not o.solved:
        return "✘"
    return f"{o.ms:,.0f} ms / {o.soc}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--limit", type=float, default=10.0, help="seconds per instance")
    parser.add_argument("--maps", default=",".join(CASES))
    parser.add_argument("--no-anchor", action="store_true", help="skip pymapf")
    parser.add_argument("--coverage", action="store_true", help="lacam on every MAPF map")
    args = parser.parse_args()
    warm_up()
    print(f"load average at start: {os.getloadavg()}", file=sys.stderr, flush=True)
    if args.coverage:
        coverage(args.limit)
        return
    start_load = os.getloadavg()
    python = None if args.no_anchor else ensure_venv()
    solvers = [("ours", s) for s in OURS] + (
        [] if python is None else [("pymapf", s) for s in THEIRS]
    )
    failed: set[tuple[str, str, str, str]] = set()  # (side, solver, map, scen) that failed
    table = instances(args.maps.split(","))
    for inst in table:
        for side, solver in solvers:
            key = (side, solver, inst.map_name, inst.scen)
            if key in failed:
                continue
            started = time.perf_counter()
            if side == "ours":
                outcome = ours(solver, inst, args.limit)
            else:
                assert python is not None
                outcome = theirs(python, solver, inst, args.limit)
            inst.results[f"{side}:{solver}"] = outcome
            if not outcome.solved:
                failed.add(key)
            print(
                f"# {inst.map_name} {inst.scen} k={inst.k} {side}:{solver} "
                f"{cell(outcome)} {outcome.note} ({time.perf_counter() - started:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    report(table, solvers, args.limit)
    print(f"\nload average at start / end: {start_load} / {os.getloadavg()}")


def report(table: list[Instance], solvers: list[tuple[str, str]], limit: float) -> None:
    names = [f"{side}:{s}" for side, s in solvers]
    print(f"\nTime / sum of costs per instance ({limit:g} s limit; ✘ failed, – not tried)\n")
    print("| map | scen | k | lower bound | " + " | ".join(names) + " |")
    print("|---|---|---|---|" + "---|" * len(names))
    for inst in table:
        cells = " | ".join(cell(inst.results.get(n)) for n in names)
        print(f"| {inst.map_name} | {inst.scen} | {inst.k} | {inst.lower_bound} | {cells} |")
    print("\nlacam (first solution / after refinement, suboptimality):")
    for inst in table:
        o = inst.results.get("ours:lacam")
        if o and o.solved and o.soc is not None and inst.lower_bound:
            print(
                f"  {inst.map_name} {inst.scen} k={inst.k}: first {o.first_ms:,.0f} ms, "
                f"total {o.ms:,.0f} ms, SOC {o.soc}, suboptimality {o.soc / inst.lower_bound:.3f}"
            )
    print("\nSolved within the limit:")
    for n in names:
        solved = sum(1 for i in table if (o := i.results.get(n)) and o.solved)
        print(f"  {n}: {solved}/{len(table)}")
    lacam_all = [
        i.results["ours:lacam"].soc / i.lower_bound  # type: ignore[operator]
        for i in table
        if i.results.get("ours:lacam") and i.results["ours:lacam"].solved and i.lower_bound
    ]
    others = [n for n in names if n != "ours:lacam"]
    shared = [
        i for i in table
        if all((o := i.results.get(n)) and o.solved for n in ["ours:lacam", *others])
    ]  # fmt: skip
    if lacam_all:
        print(f"\nlacam median suboptimality: {statistics.median(lacam_all):.3f} on all it solved")
    if shared:
        med = statistics.median(i.results["ours:lacam"].soc / i.lower_bound for i in shared)  # type: ignore[operator]
        print(f"lacam median suboptimality where every other solver also solved ({len(shared)} "
              f"instances): {med:.3f}")  # fmt: skip
    print("\nOurs against pymapf, same solver, where both solve:")
    for s in OURS:
        a, b = f"ours:{s}", f"pymapf:{s}"
        if b not in names:
            continue
        both = [
            (i.results[a], i.results[b]) for i in table
            if (x := i.results.get(a)) and x.solved and (y := i.results.get(b)) and y.solved
        ]  # fmt: skip
        if not both:
            print(f"  {s}: no instance solved by both")
            continue
        ratio = statistics.median(
            ((x.first_ms if x.first_ms is not None else x.ms) or 0) / max(y.ms or 1e-9, 1e-9)
            for x, y in both
        )
        better = sum(1 for x, y in both if (x.soc or 0) <= (y.soc or 0))
        soc_ratio = statistics.median((x.soc or 0) / max(y.soc or 1, 1) for x, y in both)
        print(
            f"  {s}: {len(both)} instances; median time ratio ours/theirs {ratio:.4f} "
            f"({1 / ratio:,.0f}x faster); SOC <= theirs on {better}/{len(both)}, median SOC "
            f"ratio {soc_ratio:.3f}"
        )


def coverage(limit: float) -> None:
    names = sorted({p.name.split("-random-1")[0] for p in MOVINGAI.glob("*-random-1.scen")})
    rows = []
    for name in names:
        blocked = read_map(name)
        for scen in ("random-1", "even-1"):
            starts, goals = read_agents(name, scen)
            k = min(len(starts), 1000)
            problem = MapfProblem(blocked, starts[:k], goals[:k])
            result = run("lacam", problem, {"refine_s": 0.0}, seed=0, budget=Budget(limit))
            ms = result.first_solution_ms if result.solved else None
            rows.append((name, scen, k, result.status.value, ms, result.suboptimality))
            print(f"# {name} {scen} k={k} {result.status.value} {ms}", file=sys.stderr, flush=True)
    print(f"\nlacam, first solution, all agents of each file (<= 1000), {limit:g} s\n")
    print("| map | scen | k | status | first solution | suboptimality |")
    print("|---|---|---|---|---|---|")
    for name, scen, k, status, ms, sub in rows:
        shown = "" if ms is None else f"{ms:,.0f} ms"
        quality = "" if sub is None else f"{sub:.3f}"
        print(f"| {name} | {scen} | {k} | {status} | {shown} | {quality} |")
    solved = sum(1 for r in rows if r[3] == "SOLVED")
    print(f"\nsolved {solved}/{len(rows)} ({100 * solved / len(rows):.0f} %)")


if __name__ == "__main__":
    main()
