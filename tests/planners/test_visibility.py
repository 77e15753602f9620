"""visibility_graph: exact lengths on the external benchmark cases and on hand-made maps.

The reference data is ``tests/data/polygons`` (extremitypathfinder's and pyvisgraph's
test cases). Every returned path is checked collision-free on the map as given.
"""

from __future__ import annotations

import itertools
import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planners import metrics
from planners.grid import GridEnv
from planners.params import NoParams
from planners.polygons import PolygonEnv
from planners.problem import Budget, PlanResult, Problem, Status
from planners.registry import REGISTRY
from planners.runner import run
from planners.visibility import VisibilityGraph, build, plan

DATA = Path(__file__).resolve().parents[1] / "data" / "polygons"


@cache
def cases() -> dict[str, Any]:
    return json.loads((DATA / "extremitypathfinder_cases.json").read_text())


@cache
def pyvisgraph_cases() -> dict[str, Any]:
    return json.loads((DATA / "pyvisgraph_cases.json").read_text())


@cache
def benchmark_env(name: str) -> PolygonEnv:
    """The benchmark's environments as polygon maps (grid_env: one square per blocked cell)."""
    spec = cases()["environments"][name]
    if spec["kind"] == "grid_cells":
        squares = [
            [[x, y], [x + 1, y], [x + 1, y + 1], [x, y + 1]] for x, y in spec["blocked_cells"]
        ]
        return PolygonEnv.from_spec(squares, bounds=[0, 0, spec["size_x"], spec["size_y"]])
    return PolygonEnv.from_spec(spec["holes"], boundary=spec["boundary"])


def plan_on(
    env: PolygonEnv | GridEnv, start: tuple[float, float], goal: tuple[float, float]
) -> PlanResult:
    result = run("visibility_graph", Problem(env, start, goal), seed=0)
    if result.path is not None:
        assert np.allclose(result.path[0], start) and np.allclose(result.path[-1], goal)
        assert env.path_free(result.path)
    return result


def query_ids() -> list[tuple[str, tuple[float, float], tuple[float, float], float | None]]:
    out = []
    for q in cases()["queries"]:
        s, g = tuple(q["start"]), tuple(q["goal"])
        out.append((q["env"], s, g, q["expected_length"]))
        out.append((q["env"], g, s, q["expected_length"]))
    return out


def test_the_reference_cases_are_all_there() -> None:
    """39 extremitypathfinder queries and 14 invalid points (tests/data/polygons/README.md)."""
    assert len(query_ids()) == 78  # every query both ways
    assert len(cases()["invalid_queries"]) == 14


def test_registry_entry() -> None:
    spec = REGISTRY["visibility_graph"]
    assert spec.kind == "polygons" and spec.any_angle and not spec.stochastic
    assert "Lozano-P" in spec.citation and "1979" in spec.citation


@pytest.mark.parametrize(("env_name", "start", "goal", "expected"), query_ids())
def test_extremitypathfinder_queries_both_directions(
    env_name: str, start: tuple[float, float], goal: tuple[float, float], expected: float | None
) -> None:
    result = plan_on(benchmark_env(env_name), start, goal)
    if expected is None:
        assert result.status is Status.NO_VALID_PATH and result.path is None
    else:
        assert result.status is Status.SOLVED
        assert result.length == pytest.approx(expected, abs=1e-6)


def test_one_build_answers_every_query_of_its_map() -> None:
    graphs = {name: build(benchmark_env(name)) for name in cases()["environments"]}
    for env_name, start, goal, expected in query_ids():
        graph = graphs[env_name]
        assert isinstance(graph, VisibilityGraph)
        path = graph.shortest_path(start, goal)
        if expected is None:
            assert path is None  # the graph itself finds no chain, not only the runner's proof
        else:
            assert path is not None and metrics.length(path) == pytest.approx(expected, abs=1e-6)


# The invalid point of each invalid query (the other one is (17, 0.5), on an edge) and where it
# lies: outside the 19x10 rectangle, or inside a blocked cell.
INVALID_POINTS = {
    (-1.0, 5.0): "OUTSIDE_MAP",
    (20.0, 5.0): "OUTSIDE_MAP",
    (1.0, -5.0): "OUTSIDE_MAP",
    (1.0, 11.0): "OUTSIDE_MAP",
    (17.5, 5.0): "OCCUPIED",  # cell (17, 5)
    (1.0, 1.5): "OCCUPIED",  # cell (1, 1)
    (6.5, 6.5): "OCCUPIED",  # cell (6, 6)
}


@pytest.mark.parametrize("index", range(14))
def test_invalid_queries_are_rejected_with_the_right_code(index: int) -> None:
    q = cases()["invalid_queries"][index]
    start, goal = tuple(q["start"]), tuple(q["goal"])
    if start in INVALID_POINTS:
        expected = "START_" + INVALID_POINTS[start]
    else:
        expected = "GOAL_" + INVALID_POINTS[goal]
    result = plan_on(benchmark_env(q["env"]), start, goal)
    assert result.status.value == expected and result.path is None


def test_separated_domain_is_no_valid_path_both_ways() -> None:
    env = benchmark_env("separated_env")
    assert plan_on(env, (0.0, 0.0), (0.0, 4.0)).status is Status.NO_VALID_PATH
    assert plan_on(env, (0.0, 4.0), (0.0, 0.0)).status is Status.NO_VALID_PATH
    # Called directly (no reachability proof first), the planner agrees.
    result = plan(Problem(env, (0.0, 0.0), (0.0, 4.0)), NoParams(), rng=None, budget=Budget())
    assert result.status is Status.NO_VALID_PATH


def test_poly_env_nodes_are_its_four_extremities() -> None:
    graph = build(benchmark_env("poly_env"))
    assert isinstance(graph, VisibilityGraph)
    nodes = {tuple(p) for p in graph.nodes.tolist()}
    # Hole corners where the hole is convex, and the boundary's reflex corner (9, 5); the
    # hole's reflex corner (4.6, 7) can never be on a shortest path.
    assert nodes == {(3.0, 7.0), (5.0, 9.0), (5.0, 4.0), (9.0, 5.0)}


def pyvisgraph_env(case: dict[str, Any]) -> PolygonEnv:
    """No outer boundary upstream: a box 10 m beyond everything stands in for the plane."""
    pts = np.vstack([np.vstack(case["obstacles"]), [case["start"], case["goal"]]])
    lo, hi = pts.min(axis=0) - 10.0, pts.max(axis=0) + 10.0
    return PolygonEnv.from_spec(case["obstacles"], bounds=[lo[0], lo[1], hi[0], hi[1]])


@pytest.mark.parametrize("name", ["readme_example", "collin5_square_diagonal"])
def test_pyvisgraph_cases(name: str) -> None:
    case = next(c for c in pyvisgraph_cases()["cases"] if c["name"] == name)
    start, goal = tuple(case["start"]), tuple(case["goal"])
    result = plan_on(pyvisgraph_env(case), start, goal)
    assert result.status is Status.SOLVED
    assert result.length == pytest.approx(case["expected_length"], abs=1e-6)
    if "expected_path" in case:
        np.testing.assert_allclose(result.path, case["expected_path"], atol=1e-9)
    for vertex in case.get("forbidden_vertices", []):
        assert not np.any(np.all(np.isclose(result.path, vertex, atol=1e-9), axis=1))


# -- hand-made maps with exact lengths ------------------------------------------------------

SQUARE = [[2, 2], [4, 2], [4, 4], [2, 4]]
U_BOUNDARY = [[0, 0], [10, 0], [10, 10], [7, 10], [7, 3], [3, 3], [3, 10], [0, 10]]


@pytest.mark.parametrize(
    ("obstacles", "region", "start", "goal", "expected"),
    [
        pytest.param([], [0, 0, 6, 6], (1, 1), (5, 4), 5.0, id="empty map: straight line"),
        pytest.param([SQUARE], [0, 0, 6, 6], (1, 3), (5, 3), 2 + 2 * math.sqrt(2), id="square"),
        pytest.param(
            [SQUARE], [0, 0, 6, 6], (2, 3), (5, 3), 1 + 2 + math.sqrt(2), id="start on an edge"
        ),
        pytest.param([SQUARE], [0, 0, 6, 6], (2, 2), (4, 2), 2.0, id="along an edge"),
        pytest.param([SQUARE], [0, 0, 6, 6], (2, 2), (4, 4), 4.0, id="vertex to vertex"),
        pytest.param(
            [[[4, 0], [6, 0], [6, 8], [4, 8]]],
            [0, 0, 10, 10],
            (1, 1),
            (9, 1),
            2 + 2 * math.sqrt(58),
            id="wall touching the boundary",
        ),
        pytest.param(
            [[[4, 0], [6, 0], [6, 5], [4, 5]], [[4, 5], [6, 5], [6, 9], [4, 9]]],
            [0, 0, 10, 10],
            (1, 1),
            (9, 1),
            2 + 2 * math.sqrt(9 + 64),
            id="two obstacles sharing an edge form one wall",
        ),
        pytest.param(
            [], U_BOUNDARY, (1, 9), (9, 9), 4 + 2 * math.sqrt(40), id="non-convex boundary"
        ),
        pytest.param(
            [[[0, 2], [2, 2], [2, 4], [0, 4]], [[2, 0], [4, 0], [4, 2], [2, 2]]],
            [0, 0, 4, 4],
            (0.5, 1.5),
            (3.5, 3.5),
            math.sqrt(2.5) + math.sqrt(4.5),
            id="through a pinch point between two free parts",
        ),
        pytest.param(
            [[[1, 1], [2, 1], [2, 2], [1, 2]], [[2, 2], [3, 2], [3, 3], [2, 3]]],
            [0, 0, 4, 4],
            (1.5, 2.5),
            (2.5, 1.5),
            math.sqrt(2),
            id="diagonally between two touching squares",
        ),
        pytest.param([SQUARE], [0, 0, 6, 6], (1, 1), (1, 1), 0.0, id="start equals goal"),
    ],
)
def test_hand_made_maps(
    obstacles: list[Any],
    region: list[float],
    start: tuple[float, float],
    goal: tuple[float, float],
    expected: float,
) -> None:
    if len(region) == 4 and not isinstance(region[0], list):
        env = PolygonEnv.from_spec(obstacles, bounds=region)
    else:
        env = PolygonEnv.from_spec(obstacles, boundary=region)
    for s, g in ((start, goal), (goal, start)):
        result = plan_on(env, s, g)
        assert result.status is Status.SOLVED
        assert result.length == pytest.approx(expected, abs=1e-9)


def test_wall_across_the_map_is_no_valid_path() -> None:
    env = PolygonEnv.from_spec(
        [[[4, 0], [6, 0], [6, 5], [4, 5]], [[4, 5], [6, 5], [6, 10], [4, 10]]],
        bounds=[0, 0, 10, 10],
    )
    assert plan_on(env, (1, 1), (9, 1)).status is Status.NO_VALID_PATH


def test_grid_map_is_planned_on_its_corners() -> None:
    grid = GridEnv.from_rows(["....", ".##.", "....", "...."])  # blocked: [1,3] x [2,3]
    result = plan_on(grid, (0.5, 0.5), (3.5, 3.5))
    assert result.status is Status.SOLVED
    assert result.length == pytest.approx(math.sqrt(8.5) + math.sqrt(2.5), abs=1e-9)
    np.testing.assert_allclose(result.path, [[0.5, 0.5], [3.0, 2.0], [3.5, 3.5]], atol=1e-9)


def test_robot_radius_wraps_the_rounded_obstacle() -> None:
    """Over the top of the 2x2 square grown by r = 0.3 (round joins): tangent, arc of the
    corner circle, the top side, and back. Buffer arcs are inscribed polygons, so the planned
    length is at most the smooth one and within 1e-3 of it."""
    env = PolygonEnv.from_spec([SQUARE], bounds=[0, 0, 6, 6])
    r = 0.3
    result = run("visibility_graph", Problem(env, (0.5, 3), (5.5, 3), robot_radius=r), seed=0)
    assert result.status is Status.SOLVED and result.length is not None
    assert env.inflated(r).path_free(result.path)
    dist = math.hypot(1.5, 1.0)  # from (0.5, 3) to the corner circle's centre (2, 4)
    touch = (math.atan2(-1.0, -1.5) - math.acos(r / dist)) % (2 * math.pi)
    smooth = 2 * (math.sqrt(dist**2 - r**2) + r * (touch - math.pi / 2)) + 2
    assert smooth - 1e-3 < result.length <= smooth + 1e-12


# -- budget ------------------------------------------------------------------------------


def test_exhausted_budget_stops_the_build() -> None:
    env = benchmark_env("overlap_poly_env")
    assert build(env, budget=Budget(0.0)) is Status.TIMEOUT
    assert build(env, budget=Budget(stop=lambda: True)) is Status.CANCELLED
    result = plan(Problem(env, (1, 1), (5, 20)), NoParams(), rng=None, budget=Budget(0.0))
    assert result.status is Status.TIMEOUT and result.path is None
    assert run("visibility_graph", Problem(env, (1, 1), (5, 20)), budget=Budget(0.0)).status is (
        Status.TIMEOUT
    )


# -- against an independent oracle ---------------------------------------------------------


def oracle_length(env: PolygonEnv, start: tuple[float, float], goal: tuple[float, float]) -> float:
    """Full visibility graph over every vertex of the free region, shapely's covers test,
    scipy's Dijkstra: no reflex-corner or tangency reduction."""
    verts = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(env.free)))
    pts = np.unique(np.vstack([verts, [start, goal]]), axis=0)
    i_s = int(np.flatnonzero(np.all(pts == start, axis=1))[0])
    i_g = int(np.flatnonzero(np.all(pts == goal, axis=1))[0])
    i, j = np.triu_indices(len(pts), k=1)
    free = env.segments_free(pts[i], pts[j])
    i, j = i[free], j[free]
    w = np.hypot(*(pts[i] - pts[j]).T)
    graph = coo_matrix((w, (i, j)), shape=(len(pts), len(pts))).tocsr()
    return float(dijkstra(graph, directed=False, indices=i_s)[i_g])


def random_map(rng: np.random.Generator) -> PolygonEnv:
    """Overlapping random triangles and rectangles in a 20 x 20 box."""
    obstacles = []
    for _ in range(int(rng.integers(3, 9))):
        cx, cy = rng.uniform(2, 18, size=2)
        if rng.random() < 0.5:
            w, h = rng.uniform(1, 5, size=2)
            obstacles.append([[cx, cy], [cx + w, cy], [cx + w, cy + h], [cx, cy + h]])
        else:
            angles = np.sort(rng.uniform(0, 2 * np.pi, size=3))
            r = rng.uniform(1.5, 4)
            obstacles.append(np.column_stack([cx + r * np.cos(angles), cy + r * np.sin(angles)]))
    return PolygonEnv.from_spec([np.asarray(o).tolist() for o in obstacles], bounds=[0, 0, 20, 20])


def free_point(env: PolygonEnv, rng: np.random.Generator) -> tuple[float, float]:
    while True:
        p = (float(rng.uniform(0, 20)), float(rng.uniform(0, 20)))
        if env.free.contains(shapely.Point(p)):
            return p


@pytest.mark.parametrize("seed", range(12))
def test_matches_full_visibility_graph_on_random_maps(seed: int) -> None:
    rng = np.random.default_rng(seed)
    env = random_map(rng)
    graph = build(env)
    assert isinstance(graph, VisibilityGraph)
    for _ in range(4):
        start, goal = free_point(env, rng), free_point(env, rng)
        expected = oracle_length(env, start, goal)
        path = graph.shortest_path(start, goal)
        if not math.isfinite(expected):
            assert path is None
            continue
        assert path is not None and env.path_free(path)
        assert metrics.length(path) == pytest.approx(expected, abs=1e-9)


def random_cells_map(rng: np.random.Generator) -> PolygonEnv:
    """Blocked unit squares as in the benchmark's grid_env: squares that touch only at a
    corner leave the diagonal gap open (many pinch points)."""
    cells = np.argwhere(rng.random((10, 12)) < 0.3)
    squares = [[[x, y], [x + 1, y], [x + 1, y + 1], [x, y + 1]] for y, x in cells.tolist()]
    return PolygonEnv.from_spec(squares, bounds=[0, 0, 12, 10])


@pytest.mark.parametrize("seed", range(6))
def test_matches_full_visibility_graph_on_random_cell_maps(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    env = random_cells_map(rng)
    graph = build(env)
    assert isinstance(graph, VisibilityGraph)
    points = [tuple(p) for p in rng.uniform([0, 0], [12, 10], size=(40, 2)).tolist()]
    points = [p for p in points if not env.occupied(p)][:8]
    # Lattice points too: they sit on corners and edges, where the hard cases are.
    lattice = rng.integers([0, 0], [13, 11], size=(8, 2)).astype(float)
    points += [p for p in map(tuple, lattice.tolist()) if not env.occupied(p)]
    for start, goal in zip(points[::2], points[1::2], strict=False):
        expected = oracle_length(env, start, goal)
        path = graph.shortest_path(start, goal)
        if not math.isfinite(expected):
            assert path is None
            continue
        assert path is not None and env.path_free(path)
        assert metrics.length(path) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("env_name", ["grid_env", "overlap_poly_env", "poly_env"])
def test_exact_segment_test_agrees_with_shapely(env_name: str) -> None:
    """Segments between vertices (the hard cases: along edges, through shared corners) and
    random points: the compiled test and ``PolygonEnv.segments_free`` agree on every one."""
    env = benchmark_env(env_name)
    graph = build(env)
    assert isinstance(graph, VisibilityGraph)
    rng = np.random.default_rng(7)
    verts = np.unique(graph.boundary_edges[:, :2], axis=0)
    xmin, ymin, xmax, ymax = env.extent
    randoms = rng.uniform([xmin, ymin], [xmax, ymax], size=(60, 2))
    pts = np.vstack([verts, randoms])
    i, j = np.triu_indices(len(pts), k=1)
    pick = rng.choice(len(i), size=min(len(i), 3000), replace=False)
    a, b = pts[i[pick]], pts[j[pick]]
    expected = env.segments_free(a, b)
    got = np.array([graph.segment_free(tuple(p), tuple(q)) for p, q in zip(a, b, strict=True)])
    assert expected.any() and not expected.all()
    np.testing.assert_array_equal(got, expected)


# -- the build's edge set against a slow reference -----------------------------------------


def reference_edges(graph: VisibilityGraph, env: PolygonEnv) -> set[tuple[int, int]]:
    """Every corner pair by brute force: tangent at both ends (both ring neighbours on one
    side of the line, up to the tolerance; pinch points exempt) and free by shapely's covers
    test. No ordering, no cached blocker, no edge grid."""
    nodes, before, after = graph.nodes, graph.before, graph.after
    tol = graph.index[1][3]
    i, j = np.triu_indices(len(nodes), k=1)
    d = nodes[j] - nodes[i]

    def tangent(at: np.ndarray, towards: np.ndarray) -> np.ndarray:
        v = nodes[towards] - nodes[at]
        c1 = v[:, 0] * (before[at, 1] - nodes[at, 1]) - v[:, 1] * (before[at, 0] - nodes[at, 0])
        c2 = v[:, 0] * (after[at, 1] - nodes[at, 1]) - v[:, 1] * (after[at, 0] - nodes[at, 0])
        near = np.minimum(abs(c1), abs(c2)) <= tol * np.hypot(*v.T)
        return ~graph.tangent_only[at] | (c1 * c2 >= 0) | near

    apart = ~((abs(d[:, 0]) <= tol) & (abs(d[:, 1]) <= tol))
    keep = apart & tangent(i, j) & tangent(j, i)
    i, j = i[keep], j[keep]
    free = env.segments_free(nodes[i], nodes[j])
    return set(zip(i[free].tolist(), j[free].tolist(), strict=True))


def star_polygon_map(rng: np.random.Generator) -> PolygonEnv:
    """The benchmark's "stars" map in small: jittered star-shaped 10-gons on a lattice."""
    holes = []
    for k in range(12):
        cx, cy = (
            5.0 + 10.0 * (k % 4) + rng.uniform(-1, 1),
            5.0 + 10.0 * (k // 4) + rng.uniform(-1, 1),
        )
        angles = 2 * np.pi * np.arange(10) / 10 + rng.uniform(0, 2 * np.pi)
        radii = rng.uniform(1.5, 3.5, 10)
        ring = np.column_stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)])
        holes.append(ring[::-1].tolist())
    return PolygonEnv.from_spec(holes, bounds=[0, 0, 40, 30])


@pytest.mark.parametrize(
    ("kind", "seed"),
    [("triangles", s) for s in range(6)] + [("cells", s) for s in range(4)]
    + [("stars", s) for s in range(3)],
)  # fmt: skip
def test_build_edges_equal_a_brute_force_reference(kind: str, seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    env = {"triangles": random_map, "cells": random_cells_map, "stars": star_polygon_map}[kind](rng)
    graph = build(env)
    assert isinstance(graph, VisibilityGraph)
    n = len(graph.nodes)
    src = np.repeat(np.arange(n), np.diff(graph.indptr))
    pairs = set(zip(src.tolist(), graph.indices.tolist(), strict=True))
    assert all((j, i) in pairs for i, j in pairs)  # symmetric
    expected = reference_edges(graph, env)
    assert expected  # the maps have edges, so the comparison can fail
    assert {(i, j) for i, j in pairs if i < j} == expected
    # CSR rows are sorted, weights are the Euclidean lengths.
    assert all(np.all(np.diff(graph.indices[a:b]) > 0) for a, b in itertools.pairwise(graph.indptr))
    np.testing.assert_allclose(
        graph.weights,
        np.hypot(*(graph.nodes[graph.indices] - graph.nodes[src]).T),
        rtol=0,
        atol=1e-12,
    )
