"""``aco_hybrid`` (ALGORITHMS.md §4): hand-checked formulas (initial pheromone, angle factor,
potential field, one deposit), the seed maps over 20 fixed seeds, and refine (string pulling)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners import runner
from planners.aco import hybrid
from planners.aco.core import run_colony
from planners.aco.lattice import grid_lattice, lattice
from planners.grid import GridEnv, motion_offsets
from planners.problem import Budget, Motion, Problem, Status
from tests.planners.test_aco import MAPS, check_history, seed_map

# -- initial pheromone -----------------------------------------------------------------------


def test_seed_initial_pheromone_as_printed() -> None:
    # H = 2, W = 3: x = col + 0.5, y = H − row − 0.5; T·(|sin 2πx/W| + |sin 2πy/H|) + τ_floor.
    tau = hybrid.initial_pheromone(
        (2, 3), "seed", T=2.0, tau_floor=0.1, start=(0, 0), goal=(1, 2), sigma=1.0
    )
    corner = 2.0 * (math.sin(math.pi / 3) + 1.0) + 0.1  # x = 0.5 or 2.5, y = 1.5 or 0.5
    middle = 2.0 * (0.0 + 1.0) + 0.1  # x = 1.5: sin(π) = 0
    assert tau == pytest.approx(np.array([[corner, middle, corner], [corner, middle, corner]]))
    assert corner == pytest.approx(3.8320508075688772)


def test_corridor_initial_pheromone_is_gaussian_around_the_start_goal_segment() -> None:
    # 3×3, start (2, 0) and goal (2, 2): the segment runs along y = 0.5 from x = 0.5 to 2.5.
    tau = hybrid.initial_pheromone(
        (3, 3), "corridor", T=1.0, tau_floor=0.1, start=(2, 0), goal=(2, 2), sigma=2.0
    )
    ring = [math.exp(-(d**2) / 8.0) + 0.1 for d in (2.0, 1.0, 0.0)]  # distances 2, 1, 0
    assert tau == pytest.approx(np.array([[ring[0]] * 3, [ring[1]] * 3, [ring[2]] * 3]))
    beyond = hybrid.initial_pheromone(
        (1, 4), "corridor", T=1.0, tau_floor=0.1, start=(0, 0), goal=(0, 1), sigma=1.0
    )  # past the goal end the distance is to the end point: 1 and 2 cells
    assert beyond[0, 2:] == pytest.approx([math.exp(-0.5) + 0.1, math.exp(-2.0) + 0.1])


def test_uniform_initial_pheromone() -> None:
    tau = hybrid.initial_pheromone(
        (2, 2), "uniform", T=1.5, tau_floor=0.25, start=(0, 0), goal=(1, 1), sigma=1.0
    )
    assert tau.tolist() == [[1.75, 1.75], [1.75, 1.75]]


def test_route_initial_pheromone_is_highest_on_the_shortest_routes() -> None:
    """A 3 × 3 room, start bottom-left, goal bottom-right: per move, T·exp(−e/σ) + τ_floor with
    e = c_ij + D(j) − D(i) (cells): 0 for a move on a shortest route (E along the bottom row),
    2√2 − 2 for the diagonal up, 2 for a step back; per cell, e = D_S(j) + D(j) − D_S(G): 0 on
    the bottom row and 2√2 in the middle of the top row (1 + √2 each way, against 2)."""
    env = GridEnv.from_rows(["...", "...", "..."])
    problem = Problem(env, (0.5, 0.5), (2.5, 0.5))
    lat = lattice(problem)
    params = hybrid.AcoHybridParams(T=1.0, tau_floor=0.1, route_sigma=0.5)
    per_move = hybrid.route_pheromone(lat, params, per_move=True)
    assert per_move is not None
    slot = {tuple(o): k for k, o in enumerate(lat.offsets.tolist())}
    start = lat.graph.start
    assert per_move[start, slot[(0, 1)]] == pytest.approx(1.1)  # east: on the route
    assert per_move[start, slot[(-1, 1)]] == pytest.approx(math.exp(-4 * (2**0.5 - 1)) + 0.1)
    assert per_move[start, slot[(0, -1)]] == pytest.approx(0.1)  # no such move: the floor
    middle = int(np.flatnonzero((lat.cells == [2, 1]).all(axis=1))[0])
    assert per_move[middle, slot[(0, -1)]] == pytest.approx(math.exp(-4.0) + 0.1)  # back west
    per_cell = hybrid.route_pheromone(lat, params, per_move=False)
    assert per_cell is not None
    top_middle = int(np.flatnonzero((lat.cells == [0, 1]).all(axis=1))[0])
    assert per_cell[middle] == pytest.approx(1.1)
    assert per_cell[top_middle] == pytest.approx(math.exp(-4 * 2**0.5) + 0.1)


def test_route_initial_pheromone_gives_way_to_an_exhausted_budget() -> None:
    env = GridEnv.from_rows(["." * 600] * 600)  # more cells than one chunk of the search
    problem = Problem(env, (0.5, 0.5), (599.5, 599.5))
    budget = Budget(time_limit_s=0.0)
    assert hybrid.route_pheromone(lattice(problem), hybrid.AcoHybridParams(), True, budget) is None
    assert hybrid.route_pheromone(lattice(problem), hybrid.AcoHybridParams(), True) is not None


# -- angle factor ----------------------------------------------------------------------------


def test_angle_factor_floors_turns_of_ninety_degrees_and_more() -> None:
    table = hybrid.angle_factor(motion_offsets(Motion()), eps_turn=0.1)
    # slots: N, E, S, W, NE, SE, SW, NW; row 0 = first move, row p + 1 = previous slot p
    assert table[0].tolist() == [1.0] * 8
    after_north = table[1]
    assert after_north[0] == pytest.approx(1.0)  # straight on
    assert after_north[4] == pytest.approx(math.sqrt(0.5))  # 45°: cos 45°
    assert after_north[7] == pytest.approx(math.sqrt(0.5))
    assert after_north[[1, 3]].tolist() == [0.1, 0.1]  # 90°: cos = 0 → ε_turn
    assert after_north[[5, 6, 2]].tolist() == [0.1, 0.1, 0.1]  # 135° and reversing
    after_ne = table[5]
    assert after_ne[[0, 1]] == pytest.approx([math.sqrt(0.5)] * 2)
    assert after_ne[5] == pytest.approx(0.1)  # NE then SE: 90°


# -- potential field -------------------------------------------------------------------------


def test_potential_field_vectors_on_a_tiny_map() -> None:
    blocked = np.zeros((3, 4), dtype=bool)
    blocked[1, 1] = True
    force = hybrid.potential_field(blocked, (0, 3), k_a=1.0, k_r=1.0, D0=3.0)
    # world axes (x right, y up), cell units; F_att = (goal_col − col, row − goal_row)
    rep1 = 1.0 - 1.0 / 3.0  # D = 1: k_r (1/D − 1/D0)/D²
    assert force[1, 2] == pytest.approx([1.0 + rep1, 1.0])  # obstacle to the west
    assert force[2, 1] == pytest.approx([2.0, 2.0 - rep1])  # obstacle to the north
    d = math.sqrt(5.0)
    rep5 = (1.0 / d - 1.0 / 3.0) / 5.0
    assert force[2, 3] == pytest.approx([2 * rep5 / d, 2.0 - rep5 / d])
    assert force[0, 3] == pytest.approx([2 * rep5 / d, rep5 / d])  # at the goal: F_rep only
    d = math.sqrt(2.0)
    rep2 = (1.0 / d - 1.0 / 3.0) / 2.0
    assert force[0, 0] == pytest.approx([3.0 - rep2 / d, rep2 / d])
    short = hybrid.potential_field(blocked, (0, 3), k_a=1.0, k_r=1.0, D0=2.0)
    assert short[2, 3] == pytest.approx([0.0, 2.0])  # D = √5 > D0: no repulsion


def test_unit_attraction_has_magnitude_k_a_everywhere() -> None:
    blocked = np.zeros((5, 5), dtype=bool)
    force = hybrid.potential_field(blocked, (0, 4), k_a=2.0, k_r=1.0, D0=3.0, unit=True)
    norm = np.hypot(force[..., 0], force[..., 1])
    assert norm[0, 4] == 0.0  # at the goal
    assert np.delete(norm.ravel(), 4) == pytest.approx(2.0)
    assert force[4, 0] == pytest.approx([2.0 / math.sqrt(2), 2.0 / math.sqrt(2)])


def test_descent_pheromone_follows_the_field_and_stops_at_a_dead_end() -> None:
    # Open 3×6 map, start (1, 0), goal (1, 5): the descent is the straight row.
    env = GridEnv.from_rows(["......", "......", "......"])
    lat = grid_lattice(env, Motion(), (1, 0), (1, 5))
    params = hybrid.AcoHybridParams(T=1.0, tau_floor=0.1, corridor_sigma=1.0)
    force = hybrid.potential_field(env.blocked, (1, 5), k_a=1.0, k_r=0.0, D0=3.0)
    tau = hybrid.descent_pheromone(lat, force, params)
    on_row = lat.cells[:, 0] == 1
    assert tau[on_row] == pytest.approx(1.1)
    assert tau[~on_row] == pytest.approx(math.exp(-0.5) + 0.1)
    # A pocket open to the west in front of the goal: the greedy descent runs into it and
    # stops there (no unvisited move: the diagonals out would cut blocked corners).
    cup = GridEnv.from_rows(["......", "...#..", "....#.", "...#..", "......"])
    lat = grid_lattice(cup, Motion(), (2, 0), (2, 5))
    force = hybrid.potential_field(cup.blocked, (2, 5), k_a=1.0, k_r=0.0, D0=3.0)
    moves = np.column_stack([lat.offsets[:, 1], -lat.offsets[:, 0]]).astype(float)
    walk = hybrid.descend(lat.graph.neighbours, force[lat.cells[:, 0], lat.cells[:, 1]] @ moves.T,
                          lat.graph.start, lat.graph.goal)  # fmt: skip
    assert lat.cells[walk].tolist() == [[2, 0], [2, 1], [2, 2], [2, 3]]


def test_field_cosines_are_normalised_projections() -> None:
    env = GridEnv.from_rows(["...", "..."])
    lat = grid_lattice(env, Motion(), (1, 0), (1, 2))
    force = hybrid.potential_field(env.blocked, (1, 2), k_a=1.0, k_r=1.0, D0=3.0)
    cosines = hybrid.field_cosines(lat, force)
    # max |F| is at the top-left cell, F = (2, −1) (goal below); at the start F = (2, 0): F̂ = 2/√5.
    top = math.sqrt(5.0)
    start = lat.graph.start
    assert cosines[start, 1] == pytest.approx(2.0 / top)  # east, along F: cos θ2 = 1
    assert cosines[start, 0] == pytest.approx(0.0)  # north, across F
    assert cosines[start, 4] == pytest.approx(2.0 / top * math.sqrt(0.5))  # north-east
    corner = 0  # node of cell (0, 0): F̂ = 1, cos θ2 to the east = 2/√5
    assert cosines[corner, 1] == pytest.approx(2.0 / top)
    assert cosines[corner, 2] == pytest.approx(1.0 / top)  # south, towards the goal row
    assert cosines[corner, 0] == pytest.approx(-1.0 / top)  # north, against F


# -- pheromone update ------------------------------------------------------------------------


def test_one_hybrid_deposit_by_hand() -> None:
    params = hybrid.AcoHybridParams(iterations=100)
    lengths = np.array([10.0, 20.0])
    turns = np.array([2, 5])
    r = np.array([[0.5, 0.25], [1.0, 0.0]])  # r1, r2 per ant
    delta = hybrid.pheromone_deposit(lengths, turns, 50, r, params)
    omega = 0.9 - (0.9 - 0.4) * 0.5**2  # 0.775
    best, mean = 10.0, 15.0
    expected0 = omega / 10 + 1.5 * 0.5 * best / 10 + 1.5 * 1.0 * (mean - 10) / mean
    expected0 += math.exp(-2 / 10) - 1
    expected1 = omega / 20 + 1.5 * 0.25 * best / 20 + 0.0 + math.exp(-5 / 20) - 1
    assert delta == pytest.approx([expected0, expected1])
    assert delta == pytest.approx([1.1462307531, 0.0050507831])


def test_pheromone_stays_within_bounds() -> None:
    problem, _ = seed_map(MAPS[1])
    params = hybrid.AcoHybridParams(ants=10, iterations=10, tau_min=0.05, tau_max=2.0)
    lat = lattice(problem)
    run = run_colony(
        lat.graph, hybrid.hybrid_rules(lat, params), ants=10, iterations=10, alpha=1.0,
        evaporation=0.3, rng=np.random.default_rng(1), budget=Budget(),
    )  # fmt: skip
    assert run.pheromone.min() >= 0.05 and run.pheromone.max() <= 2.0
    assert run.pheromone.max() == 2.0  # the deposit saturates on the walks


# -- the seed maps: 20 fixed seeds, default params ------------------------------------------


@pytest.mark.parametrize("map_index", [0, 1])
def test_raw_path_near_the_grid_optimum_and_smoothing_only_shortens(map_index: int) -> None:
    problem, optimum = seed_map(MAPS[map_index])
    any_angle = runner.run("visibility_graph", problem, seed=0).length
    assert any_angle is not None
    near, gaps, refined = 0, [], []
    for seed in range(20):
        result = runner.run("aco_hybrid", problem, seed=seed)
        assert result.status is Status.SOLVED
        check_history(result)
        assert result.raw.length >= optimum - 1e-9
        # the shortest walk found (the answer's walk is the one that smooths shortest among
        # each iteration's candidates, which can be a longer one)
        near += float(np.nanmin(result.convergence.best_walk_length)) <= 1.05 * optimum
        assert any_angle - 1e-9 <= result.length <= result.raw.length + 1e-9
        assert problem.env.path_free(result.path)
        gaps.append(result.length / any_angle - 1)
        pulled = runner.run("aco_hybrid", problem, {"refine": True}, seed=seed)
        check_history(pulled)
        refined.append(pulled.length / any_angle - 1)
    assert near >= 16
    # The printed optimisation keeps cell centres, so on these small maps it cannot beat
    # Theta* by much (Theta* is +13.1 % and +8.1 % over the any-angle optimum here).
    theta = runner.run("theta_star", problem).length
    assert float(np.median(gaps)) <= theta / any_angle - 1 + 0.01
    # With refine the colony's homotopy class is pulled taut: most runs find the optimum's
    # class and are then exact.
    assert float(np.median(refined)) <= 0.005


@pytest.mark.parametrize("shape", hybrid.PHEROMONE_SHAPES)
def test_every_initial_pheromone_option_plans(shape: str) -> None:
    problem, optimum = seed_map(MAPS[1])
    result = runner.run("aco_hybrid", problem, {"initial_pheromone": shape}, seed=0)
    assert result.status is Status.SOLVED
    assert float(np.nanmin(result.convergence.best_walk_length)) <= 1.1 * optimum
    assert result.params["initial_pheromone"] == shape


# -- refine: string pulling after the printed secondary optimisation ------------------------


@pytest.mark.parametrize("map_index", [0, 1])
def test_refine_only_shortens_the_smoothed_path_and_keeps_raw(map_index: int) -> None:
    problem, _ = seed_map(MAPS[map_index])
    env = problem.env
    assert isinstance(env, GridEnv)
    for seed in range(4):
        on = runner.run("aco_hybrid", problem, seed=seed)
        off = runner.run("aco_hybrid", problem, {"refine": False}, seed=seed)
        assert on.raw is not None and off.raw is not None
        assert on.path is not None and off.path is not None
        assert np.array_equal(on.raw.path, off.raw.path)  # raw stays the colony's walk
        assert on.length is not None and off.length is not None
        assert on.length <= off.length + 1e-12
        # Without refine the bends are cell centres (the printed optimisation only).
        assert np.all(env.to_grid_coords(off.path) % 1 == 0.5)
        # Every vertex's cell is free and holds the vertex in its closure.
        uv = env.to_grid_coords(on.path)
        cells = np.asarray(on.cells)
        assert len(cells) == len(uv) and not env.blocked[cells[:, 0], cells[:, 1]].any()
        assert np.all((cells[:, ::-1] <= uv + 1e-9) & (uv <= cells[:, ::-1] + 1 + 1e-9))


def test_refine_defaults_off_and_bends_on_cell_corners() -> None:
    assert hybrid.AcoHybridParams().refine is False
    # The wall covers world x in [1, 4], y in [1, 3]; from (0.5, 2.5) to (4.5, 2.5) the
    # any-angle optimum goes over its top corners (1, 3) and (4, 3): length 3 + √2.
    env = GridEnv.from_rows([".....", ".....", ".###.", ".###.", "....."])
    problem = Problem(env, (0.5, 2.5), (4.5, 2.5))
    params = {"ants": 10, "iterations": 10, "refine": True}
    result = runner.run("aco_hybrid", problem, params, seed=0)
    assert result.status is Status.SOLVED and result.path is not None
    assert result.path.tolist() == [[0.5, 2.5], [1.0, 3.0], [4.0, 3.0], [4.5, 2.5]]
    assert [s.name for s in result.stages] == ["walk", "smooth", "refine"]
    assert result.length == pytest.approx(3.0 + math.sqrt(2.0), abs=1e-12)
