"""``aco_maklink_classic`` and ``aco_maklink`` (seed 003): kernels on hand-made graphs, conformance,
reproducibility, lower bounds, map-kind conversion and the paper's factory experiment."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planners.generate import random_polygon_map
from planners.grid import GridEnv
from planners.maklink import classic, improved
from planners.maklink.classic import MaklinkClassicParams
from planners.maklink.improved import MaklinkParams
from planners.maklink.kernels import (
    OMEGA_GOAL,
    OMEGA_NONE,
    OMEGA_PAPER,
    adjacency,
    update_pheromone,
    walk_colony,
)
from planners.params import build_params
from planners.polygons import PolygonEnv
from planners.problem import Budget, InvalidInput, Problem, Status
from planners.runner import run

NAMES = ["aco_maklink_classic", "aco_maklink"]
FACTORY = json.loads((Path(__file__).parent / "factory_map.json").read_text())
SEEDS = range(20)


def factory_problem() -> Problem:
    env = PolygonEnv.from_spec(FACTORY["obstacles"], bounds=FACTORY["bounds"])
    return Problem(env, tuple(FACTORY["start"]), tuple(FACTORY["goal"]))


def small_problem() -> Problem:
    env = PolygonEnv.from_spec(
        [
            [[3, 3], [7, 3], [7, 4], [3, 4]],
            [[5, 6], [9, 6], [8, 9], [6, 8]],
            [[1, 7], [3, 7], [2, 9.5]],
        ],
        bounds=[0, 0, 10, 10],
    )
    return Problem(env, (0.5, 0.5), (9.5, 9.5))


@pytest.fixture(scope="module")
def optimum() -> float:
    result = run("visibility_graph", factory_problem(), seed=0)
    assert result.status is Status.SOLVED and result.length is not None
    return result.length


# -- kernels on hand-made graphs -------------------------------------------------------------
def _line_graph() -> tuple[np.ndarray, np.ndarray]:
    """Nodes 0 (S), 1, 2, 3 (T) on the x axis at 0, 1, 3, 6; 0 sees 1 and 2, 1 and 2 see 3."""
    x = np.array([0.0, 1.0, 3.0, 6.0])
    dist = np.abs(x[:, None] - x[None, :])
    candidate = np.zeros((4, 4), dtype=bool)
    for i, j in [(0, 1), (0, 2), (1, 3), (2, 3)]:
        candidate[i, j] = candidate[j, i] = True
    return dist, candidate


def test_walk_picks_by_roulette_on_tau_eta() -> None:
    dist, candidate = _line_graph()
    ones = np.ones((4, 4))
    # From S: weights 1/1 (node 1) and 1/3 (node 2), beta = 1: P(node 1) = 0.75.
    uniforms = np.array([[0.74, 0.0, 0.0, 0.0], [0.76, 0.0, 0.0, 0.0]])
    paths = np.full((2, 4), -1, dtype=np.int64)
    lengths = np.zeros(2)
    walk_colony(
        ones,
        *adjacency(candidate),
        dist,
        dist[:, 3],
        OMEGA_NONE,
        1.0,
        0,
        3,
        uniforms,
        paths,
        lengths,
    )
    assert paths.tolist() == [[0, 1, 3, -1], [0, 2, 3, -1]]
    assert lengths.tolist() == [6.0, 6.0]


def test_walk_global_factor_and_gamma_enter_the_heuristic() -> None:
    dist, candidate = _line_graph()
    ones = np.ones((4, 4))
    gamma_beta = ones.copy()
    gamma_beta[0, 1] = 1.0 / 9.0  # γ_01^β: node 1 now weighs (1/9)/(1 + ω·5) vs 1/(3 + ω·3)
    uniforms = np.array([[0.5, 0.0, 0.0, 0.0]])
    paths = np.full((1, 4), -1, dtype=np.int64)
    lengths = np.zeros(1)
    # ω = 1/4 at the first step: w1 = (1/9)/2.25 = 0.0494, w2 = 1/3.75 = 0.267 → node 2 (P = 0.84).
    walk_colony(
        gamma_beta, *adjacency(candidate), dist, dist[:, 3], OMEGA_PAPER, 1.0, 0, 3, uniforms,
        paths, lengths,
    )  # fmt: skip
    assert paths[0].tolist() == [0, 2, 3, -1]
    # ω = 1 ('goal'): w1 = (1/9)/6 = 0.0185, w2 = 1/6 = 0.167 → node 2 from u = 0.5 as well;
    # u = 0.05 picks node 1 (P = 0.1).
    uniforms[0, 0] = 0.05
    walk_colony(
        gamma_beta, *adjacency(candidate), dist, dist[:, 3], OMEGA_GOAL, 1.0, 0, 3, uniforms,
        paths, lengths,
    )  # fmt: skip
    assert paths[0].tolist() == [0, 1, 3, -1]


def test_dead_end_ant_is_discarded() -> None:
    dist, candidate = _line_graph()
    candidate[1, 3] = candidate[3, 1] = candidate[2, 3] = candidate[3, 2] = False
    ones = np.ones((4, 4))
    paths = np.full((1, 4), -1, dtype=np.int64)
    lengths = np.zeros(1)
    walk_colony(
        ones, *adjacency(candidate), dist, dist[:, 3], OMEGA_NONE, 1.0, 0, 3, np.zeros((1, 4)),
        paths, lengths,
    )  # fmt: skip
    assert lengths[0] == np.inf


def test_pheromone_update_evaporates_then_deposits_both_ways() -> None:
    tau = np.ones((3, 3))
    evaporation = np.full((3, 3), 0.5)
    evaporation[1, 2] = evaporation[2, 1] = 0.25
    paths = np.array([[0, 1, 2], [0, 2, -1], [0, -1, -1]], dtype=np.int64)
    lengths = np.array([4.0, 2.0, np.inf])
    update_pheromone(tau, evaporation, paths, lengths, 2.0)
    expected = np.full((3, 3), 0.5)
    expected[1, 2] = expected[2, 1] = 0.75 + 0.5
    expected[0, 1] = expected[1, 0] = 0.5 + 0.5
    expected[0, 2] = expected[2, 0] = 0.5 + 1.0
    assert np.array_equal(tau, expected)


# -- planners through the runner -------------------------------------------------------------
def test_params_defaults_and_the_papers_options() -> None:
    """Defaults keep the paper's experiment except the pheromone mechanism (and the improved
    colony's β); ``PAPER`` restores seed 003 exactly."""
    p = build_params(MaklinkParams, {})
    assert (p.ants, p.iterations, p.alpha, p.beta, p.Q) == (20, 100, 1.0, 3.0, 10.0)
    assert (p.rho0, p.tau0, p.rho_max, p.safety_margin, p.gamma_min) == (0.1, 0.004, 0.5, 1.0, 0.05)
    assert (p.deposit, p.pheromone_bounds, p.tau_ratio, p.restart_after) == (
        "best_so_far",
        True,
        200.0,
        0,
    )
    assert p.global_factor == "paper" and p.pheromone == "node" and p.smooth is False
    paper = build_params(MaklinkParams, improved.PAPER)
    assert (paper.beta, paper.deposit, paper.pheromone_bounds, paper.restart_after) == (
        5.0,
        "paper",
        False,
        0,
    )
    assert paper.global_factor == "paper" and paper.pheromone == "edge"
    c = build_params(MaklinkClassicParams, classic.PAPER)
    assert (c.beta, c.deposit, c.pheromone_bounds, c.restart_after) == (5.0, "paper", False, 0)
    assert build_params(MaklinkClassicParams, {}).beta == 5.0
    with pytest.raises(InvalidInput) as info:
        build_params(MaklinkClassicParams, {"rho_max": 0.3})
    assert info.value.field == "params.rho_max"
    with pytest.raises(InvalidInput):
        build_params(MaklinkParams, {"rho0": 1.5})
    with pytest.raises(InvalidInput) as info:
        build_params(MaklinkParams, {"deposit": "all"})
    assert info.value.field == "params.deposit"


PAPER_OPTIONS = [
    ("aco_maklink", {"deposit": "paper"}),
    ("aco_maklink", {"pheromone": "edge"}),
    ("aco_maklink", {"pheromone": "edge", "deposit": "rank"}),
    ("aco_maklink", {"deposit": "iteration_best"}),
    ("aco_maklink", {"deposit": "rank"}),
    ("aco_maklink", {"pheromone_bounds": False}),
    ("aco_maklink", {"restart_after": 10}),
    ("aco_maklink", {"beta": 5.0}),
    ("aco_maklink", {"global_factor": "goal"}),
    ("aco_maklink", dict(improved.PAPER)),
    ("aco_maklink_classic", {"deposit": "paper"}),
    ("aco_maklink_classic", dict(classic.PAPER)),
]


@pytest.mark.parametrize(("name", "params"), PAPER_OPTIONS)
def test_each_paper_option_and_extension_plans(name: str, params: dict[str, object]) -> None:
    """Every option value runs to a valid path on a generated map, the history is consistent,
    and the paper's options keep the paper's pheromone rule (no bounds: τ0 start)."""
    spec = random_polygon_map(3)
    env = PolygonEnv.from_spec(spec["obstacles"], bounds=spec["bounds"])
    problem = Problem(env, tuple(spec["start"]), tuple(spec["goal"]))
    result = run(name, problem, {**params, "iterations": 30}, seed=4, compare_optimal=True)
    assert result.status is Status.SOLVED, result.message
    assert result.path is not None and env.path_free(result.path)
    assert result.length is not None and result.optimal is not None
    assert result.length >= result.optimal - 1e-9
    c = result.convergence
    assert c is not None and c.iterations == 30
    assert np.nanmin(c.iteration_best) == pytest.approx(result.length)
    assert [s.name for s in result.stages] == ["walk"]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("make", [small_problem, factory_problem])
def test_conformance_and_lower_bound(name: str, make: object) -> None:
    problem = make()  # type: ignore[operator]
    result = run(name, problem, {"iterations": 20}, seed=5, compare_optimal=True)
    assert result.status is Status.SOLVED, result.message
    assert result.path is not None and result.length is not None and result.optimal is not None
    assert np.allclose(result.path[0], problem.start) and np.allclose(result.path[-1], problem.goal)
    assert problem.env.path_free(result.path)
    assert result.length >= result.optimal - 1e-9
    assert result.convergence is not None and result.iterations == 20
    assert result.best_iteration is not None and 1 <= result.best_iteration <= 20


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_result(name: str) -> None:
    a = run(name, factory_problem(), {"iterations": 30}, seed=42)
    b = run(name, factory_problem(), {"iterations": 30}, seed=42)
    assert a.path is not None and b.path is not None
    assert np.array_equal(a.path, b.path)
    assert a.convergence is not None and b.convergence is not None
    for column in ("best_length", "iteration_best", "mean_length", "arrived_fraction"):
        assert np.array_equal(
            getattr(a.convergence, column), getattr(b.convergence, column), equal_nan=True
        )


def test_classic_walks_the_network_and_improved_jumps_between_visible_nodes() -> None:
    problem = factory_problem()
    classic = run("aco_maklink_classic", problem, {"iterations": 10}, seed=1)
    improved = run("aco_maklink", problem, {"iterations": 10}, seed=1)
    assert classic.graph is not None and improved.graph is not None
    edges = {tuple(e) for e in classic.graph["edges"]}
    hops = list(zip(classic.graph["path_nodes"], classic.graph["path_nodes"][1:], strict=False))
    assert all((min(h), max(h)) in edges for h in hops)
    nodes = np.array(improved.graph["nodes"])
    route = improved.graph["path_nodes"]
    assert route[0] == improved.graph["start_node"] and route[-1] == improved.graph["goal_node"]
    assert problem.env.path_free(nodes[route])


def test_graph_is_plain_lists_for_drawing() -> None:
    result = run("aco_maklink", factory_problem(), {"iterations": 2}, seed=0)
    graph = result.graph
    assert graph is not None
    assert set(graph) >= {"obstacles", "links", "nodes", "edges", "start_node", "goal_node"}
    assert json.loads(json.dumps(graph)) == graph
    n_links = len(graph["links"])
    assert len(graph["nodes"]) == n_links + 2 == graph["goal_node"] + 1
    assert graph["nodes"][graph["start_node"]] == list(FACTORY["start"])
    assert all(0 <= i < j < len(graph["nodes"]) for i, j in graph["edges"])
    assert len(graph["obstacles"]) == 4


def test_smoothing_is_a_stage_and_the_history_measures_it() -> None:
    """``smooth`` is the ``smooth`` stage after the ``walk``; ``best_length`` is the shortest
    smoothed walk so far (= ``length`` at the end), ``best_walk_length`` the shortest walk."""
    result = run("aco_maklink", factory_problem(), {"iterations": 10, "smooth": True}, seed=3)
    assert result.raw is not None and result.length is not None
    assert [s.name for s in result.stages] == ["walk", "smooth"]
    walk, smooth = result.stages
    assert walk.length == pytest.approx(result.raw.length) and smooth.length == result.length
    assert result.length <= result.raw.length + 1e-9
    assert len(result.path) <= len(result.raw.path)  # type: ignore[arg-type]
    c = result.convergence
    assert c is not None and c.best_length[-1] == pytest.approx(result.length)
    assert np.all(c.best_length <= c.best_walk_length + 1e-9)
    assert c.best_walk_length[-1] == pytest.approx(np.nanmin(c.iteration_best))
    assert result.best_iteration == c.best_iteration()


def test_request_refine_runs_inside_the_colony() -> None:
    """The request-level ``refine`` stage string-pulls each iteration's best walk (so the
    history measures it) and ends the stages."""
    problem = replace(factory_problem(), refine=True)
    result = run("aco_maklink", problem, {"iterations": 10}, seed=3, compare_optimal=True)
    assert [s.name for s in result.stages] == ["walk", "refine"]
    assert result.length is not None and result.optimal is not None
    assert result.length <= result.stages[0].length + 1e-9
    assert result.length <= 1.01 * result.optimal
    assert result.convergence is not None
    assert result.convergence.best_length[-1] == pytest.approx(result.length)


def test_budget_stops_with_a_warning_and_reports_every_iteration() -> None:
    seen: list[int] = []
    budget = Budget(60.0, max_iterations=7, progress=lambda p: seen.append(p.iteration))
    result = run("aco_maklink", factory_problem(), {"iterations": 50}, seed=0, budget=budget)
    assert result.status is Status.SOLVED and result.warnings
    assert result.iterations == 7 and seen == list(range(1, 8))


def test_grid_map_through_blocked_cell_polygons() -> None:
    rows = [
        "..........",
        "..........",
        "..####....",
        "..####....",
        "......##..",
        "......##..",
        "......##..",
        "..........",
    ]
    grid = GridEnv.from_rows(rows, resolution=0.5)
    problem = Problem(grid, (0.25, 0.25), (4.75, 3.75))
    for name in NAMES:
        result = run(name, problem, {"iterations": 10}, seed=2)
        assert result.status is Status.SOLVED, result.message
        assert result.path is not None and grid.path_free(result.path)


def test_start_in_a_hull_pocket_is_no_valid_path_for_this_model() -> None:
    cup = [[2, 2], [8, 2], [8, 8], [7, 8], [7, 3], [3, 3], [3, 8], [2, 8]]
    env = PolygonEnv.from_spec([cup], bounds=[0, 0, 10, 10])
    result = run("aco_maklink", Problem(env, (5, 5), (9.5, 9.5)), {"iterations": 2}, seed=0)
    assert result.status is Status.NO_VALID_PATH
    assert "convex hull" in result.message


# -- the paper's experiment on our reconstruction of its factory -----------------------------
FACTORY_CONFIGS = {
    "classic paper": ("aco_maklink_classic", dict(classic.PAPER)),
    "improved paper": ("aco_maklink", dict(improved.PAPER)),
    "classic": ("aco_maklink_classic", {}),
    "improved": ("aco_maklink", {}),
    "improved smooth": ("aco_maklink", {"smooth": True}),
}


@pytest.fixture(scope="module")
def factory_runs() -> dict[str, list[float]]:
    problem = factory_problem()
    out: dict[str, list[float]] = {}
    for label, (name, params) in FACTORY_CONFIGS.items():
        lengths = []
        for seed in SEEDS:
            result = run(name, problem, params, seed=seed)
            assert result.status is Status.SOLVED and result.length is not None, (label, seed)
            lengths.append(result.length)
        out[label] = lengths
    return out


def test_factory_improved_beats_traditional(factory_runs: dict[str, list[float]]) -> None:
    """Seed 003's Table 1 claim, with the paper's options and with our defaults."""
    assert np.mean(factory_runs["improved paper"]) < np.mean(factory_runs["classic paper"])
    assert np.mean(factory_runs["improved"]) < np.mean(factory_runs["classic"])


def test_factory_improved_is_near_optimal(
    factory_runs: dict[str, list[float]], optimum: float
) -> None:
    assert np.mean(factory_runs["improved"]) <= 1.10 * optimum
    assert np.mean(factory_runs["improved paper"]) <= 1.10 * optimum
    assert np.mean(factory_runs["improved smooth"]) <= 1.02 * optimum
    assert min(min(v) for v in factory_runs.values()) >= optimum - 1e-9


@pytest.mark.parametrize("name", ["astar", "theta_star", "visibility_graph"])
def test_factory_map_works_with_the_exact_planners(name: str, optimum: float) -> None:
    """The same polygon map is rasterised for grid planners, so every algorithm compares on it."""
    problem = replace(factory_problem(), raster_resolution=0.5)
    result = run(name, problem, seed=0)
    assert result.status is Status.SOLVED and result.path is not None
    assert problem.env.path_free(result.path)
    assert result.length is not None and result.length >= optimum - 1e-9


def test_goal_beside_an_obstacle_is_not_postponed() -> None:
    """S and T on obstacle corners: edges into T touch the obstacle only where T does, so the
    ants go S → one link midpoint → T (the best route through the MAKLINK nodes: the midpoint
    of the perpendicular link (6, 0)–(6, 3), or of (0, 6)–(3, 6), then along the side)."""
    env = PolygonEnv.from_spec([[[3, 3], [6, 3], [6, 6], [3, 6]]], bounds=[0, 0, 10, 10])
    best = math.dist((3, 3), (6, 1.5)) + math.dist((6, 1.5), (6, 6))
    for seed in range(5):
        result = run("aco_maklink", Problem(env, (3, 3), (6, 6)), seed=seed)
        assert result.length == pytest.approx(best, rel=1e-12)
