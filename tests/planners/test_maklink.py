"""MAKLINK graph: convex workspace preparation and the invariants of the free links (seed 003)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, box

from planners.convert import grid_to_polygons
from planners.generate import random_polygon_map
from planners.grid import GridEnv
from planners.maklink.graph import Maklink, boundary_links, build_maklink, convex_workspace
from planners.polygons import PolygonEnv
from planners.problem import InvalidInput

FACTORY = json.loads((Path(__file__).parent / "factory_map.json").read_text())


def factory_env() -> PolygonEnv:
    return PolygonEnv.from_spec(FACTORY["obstacles"], bounds=FACTORY["bounds"])


def random_env(seed: int) -> PolygonEnv:
    """Random obstacles (non-convex and overlapping ones too) from a fixed-seed generator."""
    gen = np.random.default_rng(seed)
    obstacles = []
    for _ in range(gen.integers(3, 9)):
        centre = gen.uniform([5, 5], [45, 35])
        angles = np.sort(gen.uniform(0, 2 * np.pi, gen.integers(3, 8)))
        radii = gen.uniform(1.0, 6.0, len(angles))
        pts = centre + np.c_[radii * np.cos(angles), radii * np.sin(angles)]
        poly = Polygon(pts)
        if poly.is_valid and poly.area > 0.5:
            obstacles.append(pts.tolist())
    return PolygonEnv.from_spec(obstacles, bounds=[0, 0, 50, 40])


MAPS = {
    "centred_square": PolygonEnv.from_spec(
        [[[4, 4], [6, 4], [6, 6], [4, 6]]], bounds=[0, 0, 10, 10]
    ),
    "factory": factory_env(),
    "touching_boundary": PolygonEnv.from_spec(
        [[[0, 3], [4, 3], [4, 5], [0, 5]], [[6, 10], [7, 6], [8, 10]], [[5, 0], [6, 1], [7, 0]]],
        bounds=[0, 0, 10, 10],
    ),
    "empty": PolygonEnv.from_spec([], bounds=[0, 0, 3, 2]),
    **{f"random_{s}": random_env(s) for s in range(6)},
}


def is_convex(vertices: np.ndarray) -> bool:
    edges = np.roll(vertices, -1, axis=0) - vertices
    nxt = np.roll(edges, -1, axis=0)
    turn = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    scale = np.hypot(*edges.T) * np.roll(np.hypot(*edges.T), -1)
    return bool((turn >= -1e-9 * scale).all())


@pytest.fixture(scope="module", params=sorted(MAPS))
def maklink(request: pytest.FixtureRequest) -> Maklink:
    return build_maklink(MAPS[request.param])


def test_every_region_is_convex(maklink: Maklink) -> None:
    assert maklink.regions
    for region in maklink.regions:
        assert Polygon(region).is_valid and Polygon(region).exterior.is_ccw
        assert is_convex(region)


def test_regions_tile_free_space(maklink: Maklink) -> None:
    free = maklink.workspace.free
    areas = np.array([Polygon(r).area for r in maklink.regions])
    assert areas.sum() == pytest.approx(free.area, rel=1e-9)
    union = shapely.union_all([Polygon(r) for r in maklink.regions])
    assert union.symmetric_difference(free).area <= 1e-9 * free.area


def test_links_stay_in_free_space_and_never_cross(maklink: Maklink) -> None:
    links = maklink.links
    if len(links) == 0:
        return
    assert maklink.workspace.segments_free(links[:, 0], links[:, 1]).all()
    lines = shapely.linestrings(links)
    left, right = shapely.STRtree(lines).query(lines, predicate="intersects")
    ends = {tuple(p) for p in links.reshape(-1, 2).tolist()}
    for i, j in zip(left.tolist(), right.tolist(), strict=True):
        if i < j:
            common = shapely.get_coordinates(lines[i].intersection(lines[j]))
            assert {tuple(p) for p in common.tolist()} <= ends, (i, j)


def test_each_link_separates_two_regions_and_is_needed(maklink: Maklink) -> None:
    """Hertel–Mehlhorn leaves only essential links: merging across any of them breaks convexity."""
    owners: dict[int, list[int]] = {}
    for r, links in enumerate(maklink.region_links):
        for k in links.tolist():
            owners.setdefault(k, []).append(r)
    assert sorted(owners) == list(range(len(maklink.links)))
    for k, regions in owners.items():
        assert len(regions) == 2, k
        merged = Polygon(maklink.regions[regions[0]]).union(Polygon(maklink.regions[regions[1]]))
        assert merged.convex_hull.area > merged.area * (1 + 1e-9), k


def test_every_network_edge_is_collision_free(maklink: Maklink) -> None:
    free = maklink.workspace.free
    start = tuple(shapely.get_coordinates(free.representative_point())[0])
    goal = tuple(shapely.get_coordinates(Polygon(maklink.regions[-1]).centroid)[0])
    network = maklink.network(start, goal)
    assert network.start_located and network.goal_located
    a, b = network.nodes[network.edges[:, 0]], network.nodes[network.edges[:, 1]]
    assert maklink.workspace.segments_free(a, b).all()
    assert np.allclose(network.nodes[: len(maklink.links)], maklink.links.mean(axis=1))


def test_centred_square_has_four_perpendicular_boundary_links() -> None:
    """Links end anywhere on the workspace boundary (seed 003's Fig. 2): each corner of the
    square reaches the wall straight across, a pinwheel of four 4 m links (not the 5.66 m
    diagonals to the workspace corners)."""
    maklink = build_maklink(MAPS["centred_square"])
    links = {tuple(sorted(map(tuple, link))) for link in maklink.links.tolist()}
    assert links == {
        ((0.0, 4.0), (4.0, 4.0)),
        ((4.0, 6.0), (4.0, 10.0)),
        ((6.0, 0.0), (6.0, 4.0)),
        ((6.0, 6.0), (10.0, 6.0)),
    }
    assert sorted(Polygon(r).area for r in maklink.regions) == [24.0] * 4
    # S and T in opposite rectangles: 2 links each, no common region.
    network = maklink.network((5.0, 1.0), (5.0, 9.0))
    assert len(network.nodes) == 6
    assert len(network.edges) == 4 * 1 + 2 * 2  # one pair per region + S and T to their links


def test_boundary_links_are_short_on_generated_maps() -> None:
    """On maps of 15-30 obstacles most boundary links are the perpendicular from an obstacle
    vertex to the nearest wall; corner-only links were 3.2x that length at the median."""
    ratios, at_corner = [], 0
    for seed in range(8):
        spec = random_polygon_map(seed)
        maklink = build_maklink(PolygonEnv.from_spec(spec["obstacles"], bounds=spec["bounds"]))
        lengths, shortest = boundary_links(maklink)
        ratios.extend((lengths / shortest).tolist())
        corners = np.asarray(maklink.workspace.boundary.exterior.coords)
        ends = maklink.links.reshape(-1, 2)
        at_corner += int((np.hypot(*(ends[:, None] - corners[None]).T) < 1e-9).any(axis=0).sum())
    assert len(ratios) > 100
    assert np.median(ratios) <= 1.0 + 1e-9
    assert np.percentile(ratios, 75) <= 1.5
    assert at_corner <= 0.05 * len(ratios)


def test_start_on_a_link_joins_both_regions() -> None:
    maklink = build_maklink(MAPS["centred_square"])
    assert len(maklink.regions_of((2.0, 4.0))) == 2
    assert len(maklink.regions_of((5.0, 1.0))) == 1


def test_empty_workspace_is_one_region_without_links() -> None:
    maklink = build_maklink(MAPS["empty"])
    assert len(maklink.links) == 0 and len(maklink.regions) == 1
    network = maklink.network((0.5, 0.5), (2.5, 1.5))
    assert network.edges.tolist() == [[0, 1]]


# -- workspace preparation -------------------------------------------------------------------
def test_obstacles_become_convex_hulls() -> None:
    l_shape = [[2, 2], [6, 2], [6, 3], [3, 3], [3, 6], [2, 6]]
    env = convex_workspace(PolygonEnv.from_spec([l_shape], bounds=[0, 0, 10, 10]))
    assert len(env.obstacles) == 1
    assert env.obstacles[0].equals(Polygon([(2, 2), (6, 2), (6, 3), (3, 6), (2, 6)]))


def test_overlapping_hulls_merge_until_none_touch() -> None:
    # a and b overlap; hull(a ∪ b) reaches c although neither a nor b touches c.
    a = [[1, 1], [7, 1], [7, 2], [1, 2]]
    b = [[1, 1], [2, 1], [2, 7], [1, 7]]
    c = [[3.5, 3.5], [4, 3.5], [4, 4]]
    far = [[8, 8], [9, 8], [9, 9]]
    env = convex_workspace(PolygonEnv.from_spec([a, b, c, far], bounds=[0, 0, 10, 10]))
    assert len(env.obstacles) == 2
    merged = max(env.obstacles, key=lambda p: p.area)
    expected = shapely.union_all([Polygon(p) for p in (a, b, c)]).convex_hull
    assert merged.equals(expected)
    for i, p in enumerate(env.obstacles):
        for q in env.obstacles[i + 1 :]:
            assert not p.intersects(q)


def test_hulls_outside_the_workspace_are_dropped() -> None:
    env = PolygonEnv(box(0, 0, 10, 10), (box(20, 20, 21, 21), box(4, 4, 5, 5)))
    assert [p.bounds for p in convex_workspace(env).obstacles] == [(4.0, 4.0, 5.0, 5.0)]


@pytest.mark.parametrize(
    ("bad", "needle"),
    [
        (Polygon([(2, 2), (4, 4), (4, 2), (2, 4)]), "not a valid polygon"),
        (Polygon([(2, 2), (3, 3), (4, 4)]), "not a valid polygon"),
        (Polygon(), "not a polygon"),
        (LineString([(1, 1), (2, 2)]), "not a polygon"),
    ],
)
def test_invalid_obstacles_name_their_index(bad: object, needle: str) -> None:
    env = PolygonEnv(box(0, 0, 10, 10), (box(6, 6, 7, 7), bad))  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match=needle) as info:
        build_maklink(env)
    assert info.value.field == "map.obstacles.1"
    assert "Obstacle 1" in str(info.value)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(200))
def test_invariants_on_many_random_maps(seed: int) -> None:
    maklink = build_maklink(random_env(1000 + seed))
    test_every_region_is_convex(maklink)
    test_regions_tile_free_space(maklink)
    test_links_stay_in_free_space_and_never_cross(maklink)
    test_each_link_separates_two_regions_and_is_needed(maklink)
    test_every_network_edge_is_collision_free(maklink)


def test_invariants_on_blocked_cell_polygons() -> None:
    """Grid maps reach these planners as unions of cell squares (collinear runs, pinch points)."""
    gen = np.random.default_rng(7)
    for _ in range(5):
        grid = GridEnv(gen.random((12, 15)) < 0.08, 0.5, (1.0, -2.0))
        maklink = build_maklink(grid_to_polygons(grid))
        test_every_region_is_convex(maklink)
        test_regions_tile_free_space(maklink)
        test_links_stay_in_free_space_and_never_cross(maklink)
        test_each_link_separates_two_regions_and_is_needed(maklink)
