"""The ant-colony core and the classic ``aco`` (ALGORITHMS.md §2): reproducibility, convergence
bookkeeping, budget handling, one deposit by hand, and the seed maps over fixed seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planners import runner
from planners.aco import classic
from planners.aco.core import ColonyGraph, run_colony, walk_colony
from planners.aco.lattice import grid_lattice
from planners.grid import GridEnv
from planners.problem import Budget, Convergence, InvalidInput, Motion, PlanResult, Problem, Status

SEEDS = Path(__file__).resolve().parents[1] / "data" / "aco_grids"
MAPS = json.loads((SEEDS / "aco_grid_maps.json").read_text())["maps"]
NO_CUT = "8_connected_no_corner_cutting (MovingAI rule)"

OPEN = GridEnv.from_rows(["........", "..##....", "..##.#..", "......#.", "........"])


def seed_map(entry: dict) -> tuple[Problem, float]:
    env = GridEnv.from_cells([[int(c) for c in row] for row in entry["grid"]])
    start = tuple(entry["start"]["xy_cell_centre"])
    goal = tuple(entry["goal"]["xy_cell_centre"])
    return Problem(env, start, goal), float(entry["optimal_length"][NO_CUT])


def open_problem() -> Problem:
    return Problem(OPEN, (0.5, 4.5), (7.5, 0.5))


def check_history(result: PlanResult) -> None:
    """The convergence invariants of ALGORITHMS.md §0 and issue 9: ``best_walk_length`` is the
    running minimum of the raw iteration-best walks, ``best_length`` the best final stage so
    far (never longer than the best walk: stages only shorten), its last value ``length``, and
    ``best_iteration`` its first iteration at that value."""
    conv = result.convergence
    assert conv is not None and conv.iterations == result.iterations
    finite = np.isfinite(conv.best_length)
    best = conv.best_length[finite]
    assert np.all(np.diff(best) <= 1e-12), "best-so-far must be non-increasing"
    assert np.all(finite[np.argmax(finite) :]), "once found, best-so-far stays defined"
    none = conv.arrived_fraction == 0
    assert np.array_equal(np.isnan(conv.iteration_best), none)
    assert np.array_equal(np.isnan(conv.mean_length), none)
    running = np.fmin.accumulate(conv.iteration_best)
    walk = np.isfinite(conv.best_walk_length)
    assert np.array_equal(walk, finite)
    assert np.allclose(conv.best_walk_length[walk], running[walk])
    assert np.all(conv.best_length[finite] <= conv.best_walk_length[finite] + 1e-9)
    assert np.all(conv.mean_length[~none] >= conv.iteration_best[~none] - 1e-12)
    assert np.all((conv.arrived_fraction >= 0) & (conv.arrived_fraction <= 1))
    assert np.all(np.diff(conv.elapsed_ms) >= 0)
    if result.path is not None:
        final = best[-1]
        assert final == pytest.approx(result.length, abs=1e-12)
        assert result.best_iteration == int(np.flatnonzero(conv.best_length <= final)[0]) + 1
        assert result.stages[-1].length == pytest.approx(result.length)
        assert result.raw is not None and result.raw.length == pytest.approx(
            result.stages[0].length
        )
        assert result.raw.length >= conv.best_walk_length[-1] - 1e-9


# -- reproducibility -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
def test_same_seed_gives_identical_path_and_history(name: str) -> None:
    params = {"ants": 10, "iterations": 15}
    a = runner.run(name, open_problem(), params, seed=42)
    b = runner.run(name, open_problem(), params, seed=42)
    assert a.status is Status.SOLVED and a.seed == 42
    assert np.array_equal(a.path, b.path) and np.array_equal(a.raw.path, b.raw.path)
    for column in ("best_length", "iteration_best", "mean_length", "arrived_fraction"):
        assert np.array_equal(
            getattr(a.convergence, column), getattr(b.convergence, column), equal_nan=True
        )


@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
def test_different_seeds_walk_differently(name: str) -> None:
    params = {"ants": 5, "iterations": 5}
    problem, _ = seed_map(MAPS[0])
    histories = {
        tuple(np.nan_to_num(runner.run(name, problem, params, seed=s).convergence.mean_length))
        for s in range(6)
    }
    assert len(histories) >= 4


# -- convergence bookkeeping and results -----------------------------------------------------


@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
@pytest.mark.parametrize("map_index", [0, 1])
def test_convergence_columns_follow_the_common_model(name: str, map_index: int) -> None:
    problem, optimum = seed_map(MAPS[map_index])
    for seed in range(3):
        result = runner.run(name, problem, {"ants": 8, "iterations": 30}, seed=seed)
        check_history(result)
        assert result.raw.length >= optimum - 1e-9  # no grid walk beats the grid optimum
        assert result.params["ants"] == 8 and result.iterations == 30


def test_iteration_best_is_null_exactly_when_no_ant_arrived() -> None:
    # A dead-end pocket next to the start traps most ants of a one-ant colony.
    env = GridEnv.from_rows(["....#....", ".##.#.##.", ".#..#..#.", ".#.###.#.", "........."])
    params = {"ants": 1, "dead_end": "discard", "heuristic": "goal_distance", "pheromone": "cell"}
    result = runner.run("aco", Problem(env, (2.5, 2.5), (5.5, 2.5)), params, seed=3)
    conv = result.convergence
    assert 0 < (conv.arrived_fraction == 0).sum() < conv.iterations  # both cases occur
    check_history(result)


def test_result_carries_raw_path_params_seed_and_cells() -> None:
    result = runner.run("aco", open_problem(), {"ants": 6, "iterations": 10}, seed=5)
    assert result.status is Status.SOLVED
    assert result.params == {**vars(classic.AcoParams()), "ants": 6, "iterations": 10}
    assert result.seed == 5
    assert np.array_equal(result.path, result.raw.path)  # smoothing off by default
    assert result.turns == result.raw.turns
    assert np.array_equal(OPEN.cell_centers(result.cells), result.path)
    assert OPEN.path_free(result.path)


def test_smoothing_never_lengthens_the_walk() -> None:
    problem, _ = seed_map(MAPS[1])
    for seed in range(5):
        result = runner.run(
            "aco", problem, {"ants": 10, "iterations": 20, "smooth": True}, seed=seed
        )
        assert result.length <= result.raw.length + 1e-9
        assert problem.env.path_free(result.path)


def test_start_and_goal_in_one_cell() -> None:
    result = runner.run("aco", Problem(OPEN, (0.2, 4.2), (0.8, 4.9)), seed=1)
    assert result.status is Status.SOLVED
    # One cell with line of sight: the straight two-point path, no detour via the centre.
    assert result.path.tolist() == [[0.2, 4.2], [0.8, 4.9]]
    assert result.length == pytest.approx(np.hypot(0.6, 0.7))
    assert result.iterations in (0, None) and result.best_iteration is None


def test_edge_pheromone_option_arrives() -> None:
    problem, optimum = seed_map(MAPS[1])
    result = runner.run("aco", problem, {"pheromone": "edge", "ants": 20}, seed=2)
    assert result.status is Status.SOLVED and result.length >= optimum - 1e-9
    check_history(result)


# -- budget ----------------------------------------------------------------------------------


def test_iteration_budget_returns_best_so_far_with_a_warning() -> None:
    seen: list[int] = []
    budget = Budget(max_iterations=7, progress=lambda p: seen.append(p.iteration))
    result = runner.run("aco", open_problem(), {"ants": 5}, seed=0, budget=budget)
    assert result.status is Status.SOLVED and result.iterations == 7
    assert seen == list(range(1, 8))
    assert result.warnings and "7 of 100" in result.warnings[0]


def test_stop_flag_is_honoured_once_per_iteration() -> None:
    calls = {"n": 0}

    def stop() -> bool:
        calls["n"] += 1
        return calls["n"] > 4  # the runner's pre-check, then three iterations

    result = runner.run("aco_hybrid", open_problem(), {"ants": 5}, seed=0, budget=Budget(stop=stop))
    assert result.status is Status.CANCELLED
    assert result.iterations == 3


def test_no_arrival_within_budget_is_a_timeout() -> None:
    problem, _ = seed_map(MAPS[0])
    result = runner.run("aco", problem, {"ants": 1, "iterations": 1}, seed=11)
    if result.path is None:
        assert result.status is Status.TIMEOUT and "no ant" in result.message
    else:  # the one ant happened to arrive: its walk is the result
        assert result.status is Status.SOLVED and result.iterations == 1


def test_bad_params_are_rejected() -> None:
    with pytest.raises(InvalidInput) as err:
        runner.run("aco", open_problem(), {"ants": 0})
    assert err.value.field == "params.ants"
    with pytest.raises(InvalidInput) as err:
        runner.run("aco_hybrid", open_problem(), {"tau_min": 5.0, "tau_max": 1.0})
    assert err.value.field == "params.tau_min"


# -- the core by hand ------------------------------------------------------------------------


def corridor() -> tuple[GridEnv, ColonyGraph]:
    env = GridEnv.from_rows(["..."])
    lat = grid_lattice(env, Motion(), (0, 0), (0, 2))
    return env, lat.graph


def test_lattice_honours_the_motion_model() -> None:
    env = GridEnv.from_rows([".#", ".."])
    lat = grid_lattice(env, Motion(), (0, 0), (1, 1))
    # cells (0,0)=0, (1,0)=1, (1,1)=2; slots N, E, S, W, NE, SE, SW, NW
    assert lat.graph.neighbours.tolist() == [
        [-1, -1, 1, -1, -1, -1, -1, -1],  # the SE diagonal would cut the blocked corner
        [0, 2, -1, -1, -1, -1, -1, -1],
        [-1, -1, -1, 1, -1, -1, -1, -1],
    ]
    cut = grid_lattice(env, Motion(allow_corner_cutting=True), (0, 0), (1, 1))
    assert cut.graph.neighbours[0, 5] == 2
    assert cut.graph.edge_length[0, 5] == pytest.approx(np.sqrt(2))
    squeeze = GridEnv.from_rows([".#", "#."])  # never between two blocked cells
    lat = grid_lattice(squeeze, Motion(allow_corner_cutting=True), (0, 0), (1, 1))
    assert (lat.graph.neighbours == -1).all()


@pytest.mark.parametrize("name", ["aco", "aco_hybrid"])
@pytest.mark.parametrize("motion", [Motion(4), Motion(8, True)])
def test_other_motion_models_give_valid_paths(name: str, motion: Motion) -> None:
    env = GridEnv.from_rows(["..#.....", ".#..##..", "...#..#.", "#.#...#.", "........"])
    problem = Problem(env, (0.5, 4.5), (7.5, 0.5), motion=motion)
    for seed in range(3):
        result = runner.run(name, problem, {"ants": 10, "iterations": 10}, seed=seed)
        assert result.status is Status.SOLVED  # the runner checked it is collision-free
        raw_cells = np.column_stack([4 - np.floor(result.raw.path[:, 1]), result.raw.path[:, 0]])
        steps = np.abs(np.diff(np.floor(raw_cells), axis=0))
        if motion.connectivity == 4:
            assert (steps.sum(axis=1) == 1).all()  # orthogonal moves only
        else:
            assert steps.max() == 1


def test_one_classic_deposit_by_hand() -> None:
    env, graph = corridor()
    params = classic.AcoParams(
        ants=1, iterations=1, tau0=1.0, evaporation=0.1, Q=1.0, pheromone="cell"
    )
    rules = classic.classic_rules(
        np.array([2.0, 1.0, 0.0]), np.maximum(graph.neighbours, 0), graph.neighbours >= 0, 1.0,
        params,
    )  # fmt: skip
    run = run_colony(
        graph, rules, ants=1, iterations=1, alpha=1.0, evaporation=0.1,
        rng=np.random.default_rng(0), budget=Budget(),
    )  # fmt: skip
    # τ = (1 − 0.1)·1 + Q/L with L = 2 m on each of the three cells of the only walk.
    assert run.pheromone.tolist() == pytest.approx([1.4, 1.4, 1.4])
    assert run.best_length == 2.0 and run.best_nodes.tolist() == [0, 1, 2]


def test_walk_resumes_when_random_numbers_or_room_run_out() -> None:
    _, graph = corridor()
    k = graph.neighbours.shape[1]
    ones = np.ones(graph.neighbours.shape)
    offset = np.zeros(3, dtype=np.int64)
    lengths = np.zeros(2)
    turns = np.zeros(2, dtype=np.int64)
    visited = np.zeros(4, dtype=np.int64)  # tabu stamps, the last one used in visited[3]

    def walk(first: int, uniforms: np.ndarray, nodes: np.ndarray) -> int:
        slots = np.zeros(len(nodes), dtype=np.int32)
        return walk_colony(
            graph.neighbours, graph.edge_length, ones, np.ones((k + 1, k)), ones, 0.0, ones,
            graph.start, graph.goal, first, uniforms, visited, nodes, slots, offset, lengths,
            turns,
        )  # fmt: skip

    nodes = np.zeros(6, dtype=np.int32)
    assert walk(0, np.full(3, 0.5), nodes) == 1  # ant 0 used two numbers, ant 1 ran out
    assert visited[3] == 2  # two ants started (one stamp each)
    assert offset[1] == 3 and lengths[0] == 2.0 and nodes[:3].tolist() == [0, 1, 2]
    assert walk(1, np.full(2, 0.5), nodes) == 2
    assert offset.tolist() == [0, 3, 6] and nodes[3:].tolist() == [0, 1, 2]
    short = np.zeros(4, dtype=np.int32)
    assert walk(0, np.full(9, 0.5), short) == -2  # ant 1 does not fit: grow, resume at 1


def test_empty_convergence_has_no_best_iteration() -> None:
    assert Convergence.empty(0).best_iteration() is None


# -- the seed maps ---------------------------------------------------------------------------


@pytest.mark.parametrize("map_index", [0, 1])
def test_aco_arrives_in_every_run_on_the_seed_maps(map_index: int) -> None:
    problem, optimum = seed_map(MAPS[map_index])
    for seed in range(20):
        result = runner.run("aco", problem, seed=seed)
        assert result.status is Status.SOLVED, seed
        assert result.length >= optimum - 1e-9
