"""Paired ablation of ``aco_hybrid``'s seed-004 mechanisms on generated grids (issue 9).

    python benchmarks/hybrid_ablation.py [--seeds 100-104] [--densities 0.10,0.15,0.20,0.25]
                                         [--only "field off,angle off"] [--set "b=2;k_r=4"]

Every configuration runs on the same maps (``random_grid(100, density, seed)`` of
``tests/planners/generated.py``) with the same colony seed (= the map seed) as the defaults,
so each map gives a paired comparison. Per density the table gives the median final length
over the defaults' (< 1: the configuration is shorter), how many maps it is shorter / longer
on (ties within 1e-9 m are neither), and the same for the raw walk. The defaults of the
tests' maps are seeds 0–9; the measurements in docs/algorithms.md use other seeds (100–109),
so nothing was tuned on the maps the tests check.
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

from planners import runner  # noqa: E402
from planners.problem import Budget  # noqa: E402
from tests.planners.generated import random_grid  # noqa: E402

CONFIGS: dict[str, dict[str, Any]] = {
    "alpha=0": {"alpha": 0.0},
    "initial uniform": {"initial_pheromone": "uniform"},
    "initial seed (printed)": {"initial_pheromone": "seed"},
    "initial corridor": {"initial_pheromone": "corridor"},
    "angle off": {"angle_power": 0.0},
    "field off": {"b": 0.0},
    "PSO term off": {"c1": 0.0, "c2": 0.0},
    "smooth off": {"smooth": False},
}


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
    parser.add_argument("--seeds", default="100-104", help="map seeds, e.g. 100-109")
    parser.add_argument("--densities", default="0.10,0.15,0.20,0.25")
    parser.add_argument("--only", default="", help="comma-separated configuration names")
    parser.add_argument(
        "--set", action="append", default=[], help="extra configuration 'k=v,k=v' (repeatable)"
    )
    parser.add_argument("--base", default="", help="'k=v,k=v' applied to every row (defaults)")
    args = parser.parse_args()
    seeds = seeds_of(args.seeds)
    densities = [float(d) for d in args.densities.split(",")]
    wanted = {w.strip() for w in args.only.split(",") if w.strip()}
    configs = {k: v for k, v in CONFIGS.items() if k in wanted} if wanted else dict(CONFIGS)
    if args.set and not wanted:
        configs = {}
    for extra in args.set:
        configs[extra] = parse_set(extra)
    base = parse_set(args.base)
    runner.warm_up()
    maps = [(d, s, random_grid(100, d, s)) for d in densities for s in seeds]

    def measure(params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, float]:
        final, raw = [], []
        t0 = time.perf_counter()
        for _, s, problem in maps:
            r = runner.run("aco_hybrid", problem, {**base, **params}, seed=s, budget=Budget(60))
            final.append(r.length if r.solved else np.inf)
            raw.append(r.stages[0].length if r.solved else np.inf)
        return np.array(final), np.array(raw), (time.perf_counter() - t0) / len(maps)

    ref_final, ref_raw, ref_s = measure({})
    print(f"maps: 100x100, densities {densities}, seeds {args.seeds}; base {base or 'defaults'}")
    print(f"defaults: {ref_s * 1000:.0f} ms per run")
    header = "| configuration | " + " | ".join(f"{d:.0%}" for d in densities) + " | all |"
    print("\nfinal length / defaults' (median; maps shorter / longer)\n")
    print(header)
    print("|---" * (len(densities) + 2) + "|")
    rows_raw = []
    for name, params in configs.items():
        final, raw, sec = measure(params)
        cells, cells_raw = [], []
        for d in [*densities, None]:
            sel = np.array([d is None or m[0] == d for m in maps])
            for values, ref, out in ((final, ref_final, cells), (raw, ref_raw, cells_raw)):
                ratio = values[sel] / ref[sel]
                shorter = int(np.sum(values[sel] < ref[sel] - 1e-9))
                longer = int(np.sum(values[sel] > ref[sel] + 1e-9))
                out.append(f"{np.median(ratio):.3f} ({shorter}/{longer})")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
        rows_raw.append(f"| {name} | " + " | ".join(cells_raw) + f" | {sec * 1000:.0f} ms |")
    print("\nraw walk / defaults' (median; maps shorter / longer), time per run\n")
    print(header + " time |")
    print("|---" * (len(densities) + 3) + "|")
    print("\n".join(rows_raw))


if __name__ == "__main__":
    main()
