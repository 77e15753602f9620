"""The MAKLINK colonies learn (issue 9): statistical checks of the defaults over fixed seeds on
generated polygon maps (``planners.generate``, 15-30 convex obstacles; map seeds from 2000 on
were never used to tune the defaults). Per map, 10 runs (seeds 0-9) of ``aco_maklink``, of
``aco_maklink`` with ``alpha = 0`` (pheromone off) and of ``aco_maklink_classic``; "beats" is a
strictly shorter per-map median. The full suite (30 maps) is ``benchmarks/maklink.py``; the
slow test runs 24 maps."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from planners.generate import random_polygon_map
from planners.polygons import PolygonEnv
from planners.problem import Problem, Status
from planners.runner import run

SEEDS = range(10)
CONFIGS: dict[str, tuple[str, dict[str, Any]]] = {
    "default": ("aco_maklink", {}),
    "alpha0": ("aco_maklink", {"alpha": 0.0}),
    "classic": ("aco_maklink_classic", {}),
}


def suite(maps: range) -> dict[str, Any]:
    """Per map and configuration: the median length / optimum over the seeds, and per run the
    mean iteration-best walk of the first and of the last 10 iterations."""
    medians: dict[str, list[float]] = {label: [] for label in CONFIGS}
    first, last = [], []
    for m in maps:
        spec = random_polygon_map(m)
        env = PolygonEnv.from_spec(spec["obstacles"], bounds=spec["bounds"])
        problem = Problem(env, tuple(spec["start"]), tuple(spec["goal"]))
        optimum = run("visibility_graph", problem, seed=0).length
        assert optimum is not None
        for label, (name, params) in CONFIGS.items():
            lengths = []
            for seed in SEEDS:
                result = run(name, problem, params, seed=seed)
                assert result.status is Status.SOLVED and result.length is not None, (m, label)
                assert result.length >= optimum - 1e-9
                lengths.append(result.length / optimum)
                if label == "default":
                    assert result.convergence is not None
                    walks = result.convergence.iteration_best
                    first.append(float(np.nanmean(walks[:10])))
                    last.append(float(np.nanmean(walks[-10:])))
            medians[label].append(float(np.median(lengths)))
    return {
        "medians": {k: np.array(v) for k, v in medians.items()},
        "first": np.array(first),
        "last": np.array(last),
    }


@pytest.fixture(scope="module")
def small() -> dict[str, Any]:
    return suite(range(2000, 2006))


def check_targets(s: dict[str, Any]) -> None:
    med = s["medians"]
    assert np.median(med["default"]) <= 1.10
    assert np.mean(med["default"] < med["classic"]) >= 0.8
    assert np.mean(med["default"] < med["alpha0"]) >= 0.8
    assert s["last"].mean() < s["first"].mean()
    assert np.mean(s["last"] < s["first"]) >= 0.8  # most runs improve, not just the average


def test_median_within_ten_percent_of_the_optimum(small: dict[str, Any]) -> None:
    assert np.median(small["medians"]["default"]) <= 1.10


def test_beats_the_classic_colony(small: dict[str, Any]) -> None:
    med = small["medians"]
    assert np.mean(med["default"] < med["classic"]) >= 0.8


def test_pheromone_beats_alpha_zero(small: dict[str, Any]) -> None:
    med = small["medians"]
    assert np.mean(med["default"] < med["alpha0"]) >= 0.8


def test_iteration_best_improves_over_the_iterations(small: dict[str, Any]) -> None:
    """The last 10 iterations' best walks are shorter than the first 10's (they rose under the
    paper's deposit: issue 9)."""
    assert small["last"].mean() < small["first"].mean()
    assert np.mean(small["last"] < small["first"]) >= 0.8


@pytest.mark.slow
def test_targets_on_24_maps() -> None:
    check_targets(suite(range(2000, 2024)))
