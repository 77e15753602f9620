"""Cost matrices: the grid distance field against an independent Dijkstra (scipy) and A*'s
lattice paths, polygon matrices against the visibility-graph planner, pair by pair."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners.fleet.distance_field import DistanceField
from planners.fleet.matrix import cost_matrix
from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import Budget, Motion, PlanResult, Problem, Status
from planners.runner import run

SQRT2 = math.sqrt(2.0)


def lattice_graph(blocked: np.ndarray, motion: Motion) -> csr_matrix:
    """The grid's move graph built edge by edge from the motion rule (the test's reference)."""
    h, w = blocked.shape
    rows, cols, weights = [], [], []
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if motion.connectivity == 8:
        steps += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    for r in range(h):
        for c in range(w):
            if blocked[r, c]:
                continue
            for dr, dc in steps:
                nr, nc = r + dr, c + dc
                if not (0 <= nr < h and 0 <= nc < w) or blocked[nr, nc]:
                    continue
                if dr and dc:
                    pinched = int(blocked[r + dr, c]) + int(blocked[r, c + dc])
                    if pinched > (1 if motion.allow_corner_cutting else 0):
                        continue
                rows.append(r * w + c)
                cols.append(nr * w + nc)
                weights.append(SQRT2 if dr and dc else 1.0)
    return csr_matrix((weights, (rows, cols)), shape=(h * w, h * w))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(2, 14),
    st.integers(2, 14),
    st.floats(0.0, 0.45),
    st.sampled_from([Motion(8, False), Motion(8, True), Motion(4, False)]),
)
def test_distance_field_equals_dijkstra_on_the_lattice_graph(
    seed: int, h: int, w: int, density: float, motion: Motion
) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    free = np.argwhere(~blocked)
    if len(free) == 0:
        return
    source = free[rng.integers(len(free))]
    field = DistanceField(GridEnv(blocked), motion)
    every = np.argwhere(np.ones_like(blocked))
    got = field.distances(int(field.flat(source[None])[0]), field.flat(every))
    assert not isinstance(got, Status)
    want = dijkstra(lattice_graph(blocked, motion), indices=int(source[0] * w + source[1]))
    want[blocked.ravel()] = np.inf
    assert np.array_equal(np.isinf(got), np.isinf(want))
    finite = np.isfinite(want)
    assert got[finite] == pytest.approx(want[finite], abs=1e-9)


def test_tiny_grid_exact_lengths() -> None:
    env = GridEnv.from_rows(["....", ".##.", "...."])
    sources = np.array([[0.5, 2.5], [0.5, 0.5]])
    targets = np.array([[3.5, 2.5], [3.5, 0.5], [0.75, 2.5]])
    result = cost_matrix(env, sources, targets)
    assert result.status is Status.SOLVED
    # no diagonal past the block's corners: around it is 5 either way; one cell: straight
    assert result.lengths.tolist() == [[3.0, 5.0, 0.25], [5.0, 3.0, 2.25]]


def _lattice_length(env: GridEnv, result: PlanResult, start: Any, goal: Any) -> float:
    """Length of A*'s lattice path (its cells) with the exact ends, as the matrix defines it."""
    if result.cells is None:
        return math.inf
    if len(result.cells) == 1:
        return math.dist(start, goal)
    pts = np.vstack([start, env.cell_centers(result.cells), goal])
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())


@pytest.mark.parametrize("motion", [Motion(8, False), Motion(8, True), Motion(4, False)])
def test_grid_matrix_equals_astar_per_pair_on_random_maps(motion: Motion) -> None:
    rng = np.random.default_rng(11)
    for _ in range(3):
        blocked = rng.random((40, 50)) < 0.3
        env = GridEnv(blocked, 0.5, (10.0, -3.0))
        free = np.argwhere(~blocked)

        cells = free[rng.choice(len(free), 12)]
        jitter = rng.uniform(-0.24, 0.24, (12, 2))
        sources, targets = np.split(env.cell_centers(cells) + jitter, [5])
        for s, t in ((sources, targets), (targets, sources)):  # both search directions
            result = cost_matrix(env, s, t, motion=motion)
            assert result.status is Status.SOLVED
            for i, a in enumerate(s):
                for j, b in enumerate(t):
                    problem = Problem(env, tuple(a), tuple(b), motion=motion)
                    plan = run("astar", problem, seed=0)
                    want = _lattice_length(env, plan, a, b)
                    if math.isinf(want):
                        assert plan.status is Status.NO_VALID_PATH
                        assert math.isinf(result.lengths[i, j])
                    else:
                        assert result.lengths[i, j] == pytest.approx(want, abs=1e-9)
                        assert plan.length <= result.lengths[i, j] + 1e-9  # ends shortcut


def test_grid_matrix_with_robot_radius_and_bad_points() -> None:
    env = GridEnv.from_rows(["......", "......", "..##..", "......", "......"])
    ok = cost_matrix(env, np.array([[0.5, 0.5]]), np.array([[5.5, 4.5]]), robot_radius=0.6)
    plan = run("astar", Problem(env, (0.5, 0.5), (5.5, 4.5), robot_radius=0.6), seed=0)
    assert ok.lengths[0, 0] == pytest.approx(_lattice_length(
        env.inflated(0.6), plan, (0.5, 0.5), (5.5, 4.5)), abs=1e-9)  # fmt: skip
    bad = cost_matrix(env, np.array([[0.5, 0.5], [2.5, 2.5]]), np.array([[5.5, 4.5]]))
    assert bad.status is Status.START_OCCUPIED and bad.where == "sources.1"
    out = cost_matrix(env, np.array([[0.5, 0.5]]), np.array([[5.5, 4.5], [9.0, 1.0]]))
    assert out.status is Status.GOAL_OUTSIDE_MAP and out.where == "targets.1"
    assert "Target 1 [9, 1]" in out.message


def test_unreachable_pairs_are_infinite_and_the_budget_is_kept() -> None:
    env = GridEnv.from_rows(["..#..", "..#..", "..#.."])
    result = cost_matrix(env, np.array([[0.5, 0.5]]), np.array([[1.5, 2.5], [4.5, 0.5]]))
    assert result.lengths[0, 0] == pytest.approx(1 + SQRT2)
    assert math.isinf(result.lengths[0, 1])
    stopped = cost_matrix(env, np.array([[0.5, 0.5]]), np.array([[1.5, 2.5]]), budget=Budget(0.0))
    assert stopped.status is Status.TIMEOUT


def _random_polygons(rng: np.random.Generator, n: int) -> PolygonEnv:
    obstacles = []
    while len(obstacles) < n:
        x, y = rng.uniform(5, 45), rng.uniform(5, 35)
        r = rng.uniform(1, 4)
        k = int(rng.integers(3, 7))
        angles = np.sort(rng.uniform(0, 2 * np.pi, k))
        poly = np.column_stack([x + r * np.cos(angles), y + r * np.sin(angles)])
        obstacles.append(poly.tolist())
    # keep the non-overlapping ones (the planners take any; overlap is fine, but keep it tidy)
    polys = [shapely.Polygon(p) for p in obstacles]
    keep = [p for i, p in enumerate(obstacles)
            if not any(polys[i].intersects(polys[j]) for j in range(i))]  # fmt: skip
    return PolygonEnv.from_spec(keep, bounds=[0, 0, 50, 40])


def test_polygon_matrix_equals_the_visibility_graph_per_pair() -> None:
    rng = np.random.default_rng(5)
    for _ in range(3):
        env = _random_polygons(rng, 8)
        pts = []
        while len(pts) < 9:
            p = (float(rng.uniform(0, 50)), float(rng.uniform(0, 40)))
            if not env.occupied(p):
                pts.append(p)
        sources, targets = np.array(pts[:4]), np.array(pts[4:])
        result = cost_matrix(env, sources, targets)
        assert result.status is Status.SOLVED
        for i, a in enumerate(sources):
            for j, b in enumerate(targets):
                plan = run("visibility_graph", Problem(env, tuple(a), tuple(b)), seed=0)
                assert plan.status is Status.SOLVED
                assert result.lengths[i, j] == pytest.approx(plan.length, abs=1e-9)


def test_polygon_matrix_separated_domain_and_bad_points() -> None:
    wall = [[[4, -1], [6, -1], [6, 11], [4, 11]]]
    env = PolygonEnv.from_spec(wall, bounds=[0, 0, 10, 10])
    result = cost_matrix(env, np.array([[1.0, 1.0]]), np.array([[2.0, 8.0], [9.0, 9.0]]))
    assert result.lengths[0, 0] == pytest.approx(math.hypot(1, 7))
    assert math.isinf(result.lengths[0, 1])
    bad = cost_matrix(env, np.array([[1.0, 1.0]]), np.array([[5.0, 5.0]]))
    assert bad.status is Status.GOAL_OCCUPIED and bad.where == "targets.0"


@pytest.mark.slow
def test_grid_matrix_equals_astar_on_every_pair_of_bigger_maps() -> None:
    rng = np.random.default_rng(2026)
    for density in (0.1, 0.25, 0.35):
        blocked = rng.random((150, 120)) < density
        env = GridEnv(blocked, 0.1, (3.0, 4.0))
        free = np.argwhere(~blocked)
        cells = free[rng.choice(len(free), 30, replace=False)]
        pts = env.cell_centers(cells) + rng.uniform(-0.049, 0.049, (30, 2))
        sources, targets = pts[:15], pts[15:]
        result = cost_matrix(env, sources, targets)
        for i, a in enumerate(sources):
            for j, b in enumerate(targets):
                plan = run("astar", Problem(env, tuple(a), tuple(b)), seed=0)
                want = _lattice_length(env, plan, a, b)
                if math.isinf(want):
                    assert math.isinf(result.lengths[i, j])
                else:
                    assert result.lengths[i, j] == pytest.approx(want, abs=1e-9)
