"""Paired ablation of ``aco_hybrid``'s seed-004 mechanisms on generated grids (issue 9).

    python benchmarks/hybrid_ablation.py [--seeds 100-109] [--densities 0.10,0.15,0.20,0.25]
        [--size 100] [--movingai] [--only "field off (b=0);initial uniform"]
        [--set "b=2.0,k_r=4.0"] [--base "k=v"]

Every configuration runs on the same maps (``random_grid(size, density, seed)`` of
``tests/planners/generated.py``) with the same colony seed (= the map seed) as the defaults,
so each map gives a paired comparison (``--movingai`` adds the five Moving AI lines of
``MOVINGAI_CASES``, colony seeds 0–4). Per group the tables give the median final length over
the defaults' (< 1: the configuration is shorter) and how many maps it is shorter / longer on
(ties within 1e-9 m are neither), the same for the convergence (the first iteration's best
final-stage length, the best final-stage length so far averaged over iterations 1–10, and
after 10 iterations), the iteration that found the answer, the mean clearance from obstacles
(``metrics.clearance``, over the arc length) of the returned path and of the raw walk (the
least is 0 on most maps: smoothed paths touch corners), the raw walk, and the median change in
turns. ``--base`` changes the reference (and every row) from the defaults. The tests' maps
are seeds 0–9; the measurements in docs/algorithms.md use seeds 100–119, so nothing was tuned on the
maps the tests check.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import metrics, runner  # noqa: E402
from planners.grid import GridEnv  # noqa: E402
from planners.problem import Budget, Problem  # noqa: E402
from tests.planners.generated import MOVINGAI_CASES, movingai_problem, random_grid  # noqa: E402

CONFIGS: dict[str, dict[str, Any]] = {
    "alpha=0 (no pheromone)": {"alpha": 0.0},
    "candidates=1": {"candidates": 1},
    "tau_ratio=0.001": {"tau_ratio": 0.001},
    "candidates=1, tau_ratio=0.001 (before)": {"candidates": 1, "tau_ratio": 0.001},
    "initial as printed (seed)": {"initial_pheromone": "seed"},
    "initial uniform": {"initial_pheromone": "uniform"},
    "initial corridor": {"initial_pheromone": "corridor"},
    "initial descent": {"initial_pheromone": "descent"},
    "initial printed, tau_floor=0.01": {"initial_pheromone": "seed", "tau_floor": 0.01},
    "initial route, tau_floor=0.01": {"tau_floor": 0.01},
    "initial route, route_sigma=0.5": {"route_sigma": 0.5},
    "initial route, route_sigma=2": {"route_sigma": 2.0},
    "initial corridor, tau_floor=0.01": {"initial_pheromone": "corridor", "tau_floor": 0.01},
    "initial corridor, tau_floor=0.01, sigma=1.5": {
        "initial_pheromone": "corridor",
        "tau_floor": 0.01,
        "corridor_sigma": 1.5,
    },
    "angle off (angle_power=0)": {"angle_power": 0.0},
    "angle_power=3": {"angle_power": 3.0},
    "field off (b=0)": {"b": 0.0},
    "field as specified (b=1)": {"b": 1.0},
    "field b=10": {"b": 10.0},
    "field as printed (field_norm=printed, k_r=1)": {"field_norm": "printed", "k_r": 1.0},
    "field repulsion off (k_r=0)": {"k_r": 0.0},
    "field k_r=30, D0=5": {"k_r": 30.0, "D0": 5.0},
    "PSO term off (c1=c2=0)": {"c1": 0.0, "c2": 0.0},
    "smooth off": {"smooth": False},
}


EARLY = 10  # iterations: the convergence measures look at the first EARLY
TITLES = {
    "final": "final length / defaults' (median; maps shorter / longer), time per run",
    "at 1": "best final-stage length of the first iteration / defaults' (median; maps shorter "
    "/ longer)",
    "first 10": "convergence: mean over iterations 1-10 of the best final-stage length so far, "
    "/ defaults' (median; maps shorter / longer)",
    "at 10": "best final-stage length after 10 iterations / defaults' (median; maps shorter / "
    "longer)",
    "best iteration": "iteration that found the answer minus the defaults' (median; maps "
    "earlier / later)",
    "clearance": "mean clearance of the returned path (metrics.clearance, arc-length mean) / "
    "defaults' (median; maps less / more)",
    "walk clearance": "mean clearance of the raw walk (metrics.clearance) / defaults' (median; "
    "maps less / more)",
    "raw": "raw walk length / defaults' (median; maps shorter / longer)",
    "raw turns": "turns of the raw walk minus the defaults' (median; maps fewer / more)",
    "turns": "turns of the final path minus the defaults' (median; maps fewer / more)",
}
DIFFERENCES = ("best iteration", "raw turns", "turns")


def parse_set(text: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, value = item.split("=", 1)
        try:
            out[key] = float(value) if "." in value or "e" in value else int(value)
        except ValueError:
            out[key] = {"true": True, "false": False}.get(value, value)
    return out


def seeds_of(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100-109", help="map seeds, e.g. 100-109")
    parser.add_argument("--densities", default="0.10,0.15,0.20,0.25")
    parser.add_argument("--only", default="", help="configuration names, ';'-separated")
    parser.add_argument(
        "--set", action="append", default=[], help="extra configuration 'k=v,k=v' (repeatable)"
    )
    parser.add_argument("--size", type=int, default=100, help="side of the random grids")
    parser.add_argument("--movingai", action="store_true", help="add the five Moving AI lines")
    parser.add_argument("--base", default="", help="'k=v,k=v' applied to every row (defaults)")
    args = parser.parse_args()
    seeds = seeds_of(args.seeds)
    densities = [float(d) for d in args.densities.split(",")]
    wanted = {w.strip() for w in args.only.split(";") if w.strip()}
    configs = {k: v for k, v in CONFIGS.items() if k in wanted} if wanted else dict(CONFIGS)
    if args.set and not wanted:
        configs = {}
    unknown = wanted - set(CONFIGS)
    if unknown:
        parser.error(f"unknown configuration(s) {sorted(unknown)} (names are ';'-separated)")
    for extra in args.set:
        configs[extra] = parse_set(extra)
    base = parse_set(args.base)
    runner.warm_up()
    maps: list[tuple[str, int, Problem]] = [
        (f"{d:.0%}", s, random_grid(args.size, d, s)) for d in densities for s in seeds
    ]
    if args.movingai:
        maps += [("Moving AI", i, movingai_problem(*c)[0]) for i, c in enumerate(MOVINGAI_CASES)]
    groups = list(dict.fromkeys(m[0] for m in maps))

    def measure(params: dict[str, Any]) -> tuple[dict[str, np.ndarray], float]:
        out: dict[str, list[float]] = {key: [] for key in TITLES}
        t0 = time.perf_counter()
        for _, s, problem in maps:
            r = runner.run("aco_hybrid", problem, {**base, **params}, seed=s, budget=Budget(60))
            ok = r.solved and r.length is not None and r.convergence is not None
            row = dict.fromkeys(TITLES, np.inf)
            if ok:
                assert r.convergence is not None and r.path is not None
                best = r.convergence.best_length  # final-stage best so far, per iteration
                env = problem.env
                assert isinstance(env, GridEnv)
                _, mean = metrics.clearance(env.to_grid_coords(r.path), env.blocked)
                _, walk_mean = metrics.clearance(env.to_grid_coords(r.stages[0].path), env.blocked)
                row = {
                    "final": float(r.length or 0.0),
                    "at 1": float(best[0]),
                    "first 10": float(np.nanmean(best[:EARLY])),
                    "at 10": float(best[min(EARLY, len(best)) - 1]),
                    "best iteration": float(r.best_iteration or 0),
                    "clearance": mean,
                    "walk clearance": walk_mean,
                    "raw": r.stages[0].length,
                    "raw turns": r.stages[0].turns,
                    "turns": r.stages[-1].turns,
                }
            for key, value in row.items():
                out[key].append(value)
        return {k: np.array(v) for k, v in out.items()}, (time.perf_counter() - t0) / len(maps)

    ref, ref_s = measure({})
    print(f"maps: {', '.join(groups)} ({args.size}x{args.size} grids: seeds {args.seeds})")
    print(f"reference: {base or 'defaults'}")
    print(f"defaults: {ref_s * 1000:.0f} ms per run")
    header = "| configuration | " + " | ".join(groups) + " | all |"
    tables: dict[str, list[str]] = {k: [] for k in ref}
    for name, params in configs.items():
        got, sec = measure(params)
        for key, values in got.items():
            cells = []
            for g in [*groups, None]:
                sel = np.array([g is None or m[0] == g for m in maps])
                a, b = values[sel], ref[key][sel]
                less, more = int(np.sum(a < b - 1e-9)), int(np.sum(a > b + 1e-9))
                if key in DIFFERENCES:
                    cells.append(f"{np.median(a - b):+.1f} ({less}/{more})")
                else:
                    cells.append(f"{np.median(a / b):.3f} ({less}/{more})")
            extra = f" {sec * 1000:.0f} ms |" if key == "final" else ""
            tables[key].append(f"| {name} | " + " | ".join(cells) + " |" + extra)
        print(f"{name}: {tables['final'][-1]}", file=sys.stderr, flush=True)
    for key, rows in tables.items():
        print(f"\n{TITLES[key]}\n")
        print(header + (" time |" if key == "final" else ""))
        print("|---" * (len(groups) + 2 + (key == "final")) + "|")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
