"""Issue 9: the grid colonies learn, on maps nobody tuned for (generated here from fixed seeds,
and Moving AI maps), and every paper option still runs as printed.

Default run: 5 seeds per density on 100×100 random grids (10–25 % obstacles). ``slow``: the
full 10 seeds, pheromone against ``alpha = 0``, the first and last iterations, Moving AI maps,
and for ``aco_hybrid`` each mechanism claimed to matter against the same run without it (paired,
the 40 maps of seeds 0–9). Figures measured for docs/algorithms.md come from
``python benchmarks/scoreboard.py`` and ``python benchmarks/hybrid_ablation.py`` (map seeds
100–109, where the defaults and the thresholds here were chosen).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import pytest

from planners import metrics, runner
from planners.aco import classic
from planners.aco.core import Learning, run_colony
from planners.aco.lattice import grid_lattice
from planners.grid import GridEnv
from planners.problem import Budget, Motion, PlanResult, Problem, Status
from tests.planners.generated import (
    MOVINGAI_CASES,
    compute_optima,
    grid_key,
    movingai_problem,
    random_grid,
    stored_optima,
)

DENSITIES = (0.10, 0.15, 0.20, 0.25)
SYNC_LIMIT_S = 30.0  # PLANNER_SYNC_TIME_LIMIT_S default


def runs(name: str, density: float, seeds: range, params: dict | None = None) -> list[PlanResult]:
    return [
        runner.run(name, random_grid(100, density, s), params, seed=s, budget=Budget(SYNC_LIMIT_S))
        for s in seeds
    ]


def gaps(results: list[PlanResult], density: float, seeds: range, *, any_angle: bool) -> list:
    """Final length over the exact optimum (stored: the visibility graph of a 100×100 random
    grid takes 10–30 s; ``test_stored_optima_are_exact`` recomputes a sample)."""
    optima = stored_optima()
    out = []
    for result, s in zip(results, seeds, strict=True):
        optimum = optima[grid_key(density, s)]["any_angle" if any_angle else "grid"]
        out.append(result.length / optimum if result.solved else np.inf)
    return out


def check_aco(density: float, seeds: range) -> None:
    results = runs("aco", density, seeds)
    arrived = sum(r.status is Status.SOLVED for r in results)
    assert arrived >= 0.95 * len(results)
    assert float(np.median(gaps(results, density, seeds, any_angle=False))) <= 1.20


def check_hybrid(density: float, seeds: range) -> None:
    results = runs("aco_hybrid", density, seeds, {"refine": False})
    assert all(r.status is Status.SOLVED for r in results)  # no TIMEOUT within the sync limit
    assert all(not r.warnings for r in results)  # and no iteration cut short by the budget
    assert float(np.median(gaps(results, density, seeds, any_angle=True))) <= 1.10


@pytest.mark.parametrize("density", DENSITIES)
def test_aco_arrives_and_is_near_the_grid_optimum(density: float) -> None:
    check_aco(density, range(5))


@pytest.mark.parametrize("density", DENSITIES)
def test_aco_hybrid_is_near_the_any_angle_optimum_without_refine(density: float) -> None:
    check_hybrid(density, range(5))


@pytest.mark.slow
@pytest.mark.parametrize("density", DENSITIES)
def test_targets_over_ten_seeds(density: float) -> None:
    check_aco(density, range(10))
    check_hybrid(density, range(10))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
def test_pheromone_beats_alpha_zero_and_the_colony_improves(name: str) -> None:
    """Pheromone wins on >= 80 % of the 40 maps and the median with it is shorter at every
    density (``aco``: measured +3 % vs +41 % over the grid optimum at 10 %; ``aco_hybrid``,
    final smoothed length: 38 of 40 on the tuning maps 100–109, docs/algorithms.md)."""
    wins, total, improving = 0, 0, 0
    medians: dict[float, tuple[float, float]] = {}
    for density in DENSITIES:
        on_lengths, off_lengths = [], []
        for s in range(10):
            problem = random_grid(100, density, s)
            on = runner.run(name, problem, seed=s)
            off = runner.run(name, problem, {"alpha": 0.0}, seed=s)
            wins += on.length < off.length - 1e-9
            total += 1
            on_lengths.append(on.length)
            off_lengths.append(off.length)
            walks = on.convergence.iteration_best
            improving += np.nanmean(walks[-10:]) < np.nanmean(walks[:10])
        medians[density] = (float(np.median(on_lengths)), float(np.median(off_lengths)))
    assert improving >= 0.8 * total
    assert wins >= 0.8 * total, (wins, total)
    assert all(on < off for on, off in medians.values()), medians


# -- aco_hybrid: which mechanism changes what (docs/algorithms.md, ablation table) ------------


@functools.cache
def hybrid_run(density: float, seed: int, changes: tuple[tuple[str, object], ...]) -> PlanResult:
    problem = random_grid(100, density, seed)
    return runner.run("aco_hybrid", problem, dict(changes), seed=seed, budget=Budget(SYNC_LIMIT_S))


def paired(changes: dict, seeds: range, measure: Callable[[PlanResult], float]) -> list[int]:
    """Per map of ``DENSITIES`` × ``seeds``: +1 where ``changes`` make ``measure`` larger than
    under the defaults, −1 where smaller, 0 on a tie."""
    out = []
    for density in DENSITIES:
        for s in seeds:
            ref = measure(hybrid_run(density, s, ()))
            got = measure(hybrid_run(density, s, tuple(sorted(changes.items()))))
            out.append(int(np.sign(round(got - ref, 9))))
    return out


def final_length(r: PlanResult) -> float:
    assert r.solved and r.length is not None
    return r.length


def walk_length(r: PlanResult) -> float:
    assert r.solved
    return r.stages[0].length


def walk_turns(r: PlanResult) -> float:
    assert r.solved
    return r.stages[0].turns


def final_turns(r: PlanResult) -> float:
    assert r.solved
    return r.stages[-1].turns


def first_iteration(r: PlanResult) -> float:
    """The best final-stage length of the first iteration (convergence speed)."""
    assert r.solved and r.convergence is not None
    return float(r.convergence.best_length[0])


def first_ten(r: PlanResult) -> float:
    """The best final-stage length so far, averaged over iterations 1–10."""
    assert r.solved and r.convergence is not None
    return float(np.nanmean(r.convergence.best_length[:10]))


def test_hybrid_candidates_make_the_returned_path_shorter() -> None:
    """Default run, 8 maps: smoothing 10 walks per iteration and depositing on the shortest
    smoothed one (the default) returns a shorter path than the seed's single shortest walk
    (tuning maps 100–109: 38 of 40 shorter, docs/algorithms.md)."""
    signs = paired({"candidates": 1}, range(2), final_length)
    assert signs.count(1) >= 6, signs


def walk_clearance(problem: Problem, r: PlanResult) -> float:
    """Mean distance of the raw walk from the obstacles (``metrics.clearance``, cells)."""
    assert r.solved and isinstance(problem.env, GridEnv)
    env = problem.env
    return metrics.clearance(env.to_grid_coords(r.stages[0].path), env.blocked)[1]


def test_hybrid_field_keeps_the_walk_off_the_obstacles() -> None:
    """Default run, the 40 maps (seeds 0–9): with the potential field switched off (``b = 0``)
    the raw walk passes closer to the obstacles than under the default field (unit attraction,
    ``k_r = 10``) on at least 55 % of the maps and on more than 1.5× as many maps as it passes
    further (tuning maps 100–119: 61 / 24 of 85, docs/algorithms.md)."""
    off = {"b": 0.0}
    signs = []
    for density in DENSITIES:
        for s in range(10):
            problem = random_grid(100, density, s)
            on, without = (
                walk_clearance(problem, hybrid_run(density, s, changes))
                for changes in ((), tuple(off.items()))
            )
            signs.append(int(np.sign(round(on - without, 9))))
    assert signs.count(1) >= 0.55 * len(signs), signs
    assert signs.count(1) > 1.5 * signs.count(-1), signs


def test_hybrid_route_pheromone_shortens_the_first_iteration() -> None:
    """Default run, 20 maps (seeds 0–4), one iteration each: the default 'route' initial
    pheromone (pheromone on the moves of the shortest routes) gives a shorter first iteration
    than seed 004's printed pattern on at least 60 % of the maps and on more than 3× as many
    maps as it is longer (tuning maps 100–119: 73 / 11 of 85, docs/algorithms.md)."""
    signs = []
    for density in DENSITIES:
        for s in range(5):
            problem = random_grid(100, density, s)
            first = [
                runner.run(
                    "aco_hybrid",
                    problem,
                    {"initial_pheromone": shape},
                    seed=s,
                    budget=Budget(max_iterations=1),
                )  # fmt: skip
                for shape in ("route", "seed")
            ]
            assert all(r.length is not None for r in first)
            signs.append(int(np.sign(round(first[1].length - first[0].length, 9))))
    assert signs.count(1) >= 0.6 * len(signs), signs
    assert signs.count(1) > 3 * signs.count(-1), signs


@pytest.mark.slow
@pytest.mark.parametrize(
    ("changes", "measure", "least", "odds"),
    [
        ({"candidates": 1}, final_length, 0.75, 2.0),  # the learning signal: what is returned
        ({"tau_ratio": 0.001}, final_length, 0.65, 2.0),  # MAX-MIN floor 10× lower
        ({"angle_power": 0.0}, walk_length, 0.65, 2.0),  # angle factor off: longer raw walks
        ({"angle_power": 0.0}, walk_turns, 0.65, 2.0),  # … with more turns (the seed's aim)
        ({"angle_power": 0.0}, final_turns, 0.35, 1.3),  # … the returned path: weakly (35/22)
        ({"initial_pheromone": "seed"}, first_iteration, 0.75, 3.0),  # as printed: no route
        ({"initial_pheromone": "seed"}, first_ten, 0.75, 3.0),  # (tuning maps: 73/11, 78/6)
        ({"initial_pheromone": "uniform"}, first_ten, 0.75, 3.0),
        ({"c1": 0.0, "c2": 0.0}, final_length, 0.75, 2.0),  # PSO term off: no learning
        ({"smooth": False}, final_length, 1.0, 2.0),
    ],
)
def test_hybrid_mechanism_changes_the_result_in_the_claimed_direction(
    changes: dict, measure: Callable[[PlanResult], float], least: float, odds: float
) -> None:
    """Switching the mechanism off makes ``measure`` larger on at least ``least`` of the 40
    maps, and on more than ``odds`` times as many maps as it makes it smaller; thresholds set
    on the tuning maps 100–119 (``python benchmarks/hybrid_ablation.py --movingai --seeds
    100-119``, docs/algorithms.md)."""
    signs = paired(changes, range(10), measure)
    assert signs.count(1) >= least * len(signs), signs
    assert signs.count(1) > odds * signs.count(-1), signs


@pytest.mark.slow
@pytest.mark.parametrize(
    "changes",
    [
        {"initial_pheromone": "seed"},  # the route pattern speeds up the start, not the end
        {"initial_pheromone": "uniform"},
        {"initial_pheromone": "corridor"},
        {"b": 1.0},  # the field re-scaled to b = 5 costs no final length
    ],
)
def test_hybrid_mechanisms_documented_as_inert_on_the_final_length(changes: dict) -> None:
    """docs/algorithms.md: the initial pheromone (the default route pattern against the
    printed one, a uniform start or the S–G corridor) changes how fast the colony starts
    (checked above) and b = 1 against b = 5 the walk's clearance (the ablation table), neither
    the returned length: the median ratio over the 40 maps stays within 0.3 % (tuning maps
    100–119: within 0.1 %)."""
    ratios = [
        final_length(hybrid_run(d, s, tuple(sorted(changes.items()))))
        / final_length(hybrid_run(d, s, ()))
        for d in DENSITIES
        for s in range(10)
    ]
    assert abs(float(np.median(ratios)) - 1.0) <= 0.003, ratios


def test_stored_optima_cover_every_generated_map_and_match_a_sample() -> None:
    optima = stored_optima()
    assert len(optima) == 4 * 10 + len(MOVINGAI_CASES)
    for density in DENSITIES:  # the grid optimum is cheap: check every map
        for s in range(10):
            assert optima[grid_key(density, s)]["grid"] == pytest.approx(
                runner.optimal_length(random_grid(100, density, s), any_angle=False), abs=1e-9
            )
    for scenario, line in MOVINGAI_CASES:
        entry = optima[f"{scenario}:{line}"]
        assert entry["grid"] == pytest.approx(entry["published"], abs=5e-4)  # 6 digits printed


@pytest.mark.slow
@pytest.mark.parametrize("density", DENSITIES)
def test_stored_any_angle_optima_are_exact(density: float) -> None:
    for s in (0, 9):
        exact = compute_optima(random_grid(100, density, s))
        assert stored_optima()[grid_key(density, s)] == pytest.approx(exact, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "line"), MOVINGAI_CASES)
def test_moving_ai_maps(scenario: str, line: int) -> None:
    problem, optimum = movingai_problem(scenario, line)
    any_angle = stored_optima()[f"{scenario}:{line}"]["any_angle"]
    aco = [runner.run("aco", problem, seed=s) for s in range(5)]
    assert all(r.solved for r in aco)
    assert float(np.median([r.length for r in aco])) <= 1.20 * optimum
    hybrid = [runner.run("aco_hybrid", problem, seed=s) for s in range(5)]
    assert all(r.solved for r in hybrid)
    assert float(np.median([r.length for r in hybrid])) <= 1.15 * any_angle


# -- the paper options -------------------------------------------------------------------------

PAPER = {
    "aco": {
        "heuristic": "goal_distance",
        "beta": 5.0,
        "deposit": "paper",
        "dead_end": "discard",
        "pheromone": "cell",
        "restart_after": 0,
    },
    "aco_hybrid": {
        "heuristic": "paper",
        "beta": 6.0,
        "deposit": "paper",
        "dead_end": "discard",
        "pheromone": "cell",
        "restart_after": 0,
        "angle_power": 1.0,
        "b": 1.0,
        "initial_pheromone": "seed",
        "field_norm": "printed",
        "k_r": 1.0,
    },
}


@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
def test_each_paper_option_plans_on_a_small_map(name: str) -> None:
    env = GridEnv.from_rows(["........", "..##....", "..##.#..", "......#.", "........"])
    problem = Problem(env, (0.5, 4.5), (7.5, 0.5))
    for option, value in PAPER[name].items():
        result = runner.run(name, problem, {option: value, "iterations": 20}, seed=1)
        assert result.solved and result.params[option] == value, option
    result = runner.run(name, problem, {**PAPER[name], "iterations": 20}, seed=1)
    assert result.solved and env.path_free(result.path)


# -- the learning rules by hand ----------------------------------------------------------------


def test_backtracking_ant_arrives_past_a_dead_end_and_keeps_no_loop() -> None:
    # From (2, 0) a greedy ant goes right into the pocket of row 2; back out and round the top.
    env = GridEnv.from_rows(["....", ".##.", "...#"])
    lat = grid_lattice(env, Motion(4), (2, 0), (1, 3))
    params = classic.AcoParams(pheromone="cell")
    rules = classic.classic_rules(
        lat.goal_distance(), lat.targets(), lat.graph.neighbours >= 0, 1.0, params
    )
    for backtrack, arrivals in ((True, 20), (False, None)):
        run = run_colony(
            lat.graph, rules, ants=20, iterations=1, alpha=1.0, evaporation=0.1,
            rng=np.random.default_rng(0), budget=Budget(), learning=Learning(backtrack=backtrack),
        )  # fmt: skip
        if arrivals is not None:
            assert run.convergence.arrived_fraction[0] == 1.0
            assert run.best_nodes is not None and len(set(run.best_nodes)) == len(run.best_nodes)
        else:
            assert run.convergence.arrived_fraction[0] < 1.0  # some are discarded in the pocket


def test_max_min_bounds_follow_the_best_walk() -> None:
    # A 1×3 corridor: one walk of 2 m; τ_max = (Q/L)/evaporation = 0.5/0.1 = 5; every move
    # starts at τ_max, the unused ones evaporate to τ_min = 0.01·τ_max within 60 iterations.
    env = GridEnv.from_rows(["..."])
    lat = grid_lattice(env, Motion(), (0, 0), (0, 2))
    params = classic.AcoParams(pheromone="edge", Q=1.0)
    rules = classic.classic_rules(
        lat.goal_distance(), lat.targets(), lat.graph.neighbours >= 0, 1.0, params
    )
    learning = Learning(deposit="mmas", adaptive_bounds=True, tau_ratio=0.01)
    run = run_colony(
        lat.graph, rules, ants=3, iterations=60, alpha=1.0, evaporation=0.1,
        rng=np.random.default_rng(0), budget=Budget(), learning=learning,
    )  # fmt: skip
    assert run.pheromone is not None
    assert run.pheromone.max() == pytest.approx(5.0)
    assert run.pheromone.min() == pytest.approx(0.05)


def test_quality_warnings_name_the_gap_and_the_detour() -> None:
    env = GridEnv.from_rows(["." * 12] * 12)
    problem = Problem(env, (0.5, 0.5), (11.5, 11.5))
    params = {"ants": 1, "iterations": 1, "alpha": 0.0, "beta": 0.0}
    wander = runner.run("aco", problem, params, seed=3, compare_optimal=True)
    assert wander.optimality_gap is not None and wander.optimality_gap > 0.5
    assert any("longer than the optimum" in w for w in wander.warnings)
    exact = runner.run("astar", problem, compare_optimal=True)
    assert exact.warnings == []
