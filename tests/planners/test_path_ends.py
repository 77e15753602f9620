"""Path ends of every grid planner: exact start and goal, no backward jog to a cell centre,
the final path never longer than the lattice path, and the same answer at any origin (UTM-like
coordinates up to 1e7 m) as at origin 0, up to translation."""

from __future__ import annotations

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.problem import Problem, Status
from planners.registry import REGISTRY
from planners.runner import run

GRID_PLANNERS = sorted(name for name, spec in REGISTRY.items() if spec.kind == "grid")
ORIGINS = [(0.0, 0.0), (500_000.0, 5_400_000.0), (-3.3e6, 9.1e6), (1e7, 1e7)]
QUICK = {  # small colonies: the ends are the runner's, not the colony's
    "aco": {"ants": 10, "iterations": 10},
    "aco_hybrid": {"ants": 10, "iterations": 10},
}


def random_case(seed: int) -> tuple[np.ndarray, float, tuple[float, float], tuple[float, float]]:
    """A random 14x14 grid (20 % blocked), a resolution, and off-centre start and goal in free
    cells of one component (offsets from the map's origin)."""
    rng = np.random.default_rng(seed)
    while True:
        blocked = rng.random((14, 14)) < 0.2
        resolution = float(rng.choice([0.05, 0.5, 1.0, 2.5]))
        env = GridEnv(blocked, resolution, (0.0, 0.0))
        labels = env.components(Problem(env, (0, 0), (0, 0)).motion)
        free = np.argwhere(labels > 0)
        a, b = free[rng.choice(len(free), 2, replace=False)]
        if labels[tuple(a)] != labels[tuple(b)]:
            continue
        offsets = rng.uniform(0.05, 0.95, size=(2, 2)) * resolution
        start = tuple(env.cell_centers(a[None])[0] - 0.5 * resolution + offsets[0])
        goal = tuple(env.cell_centers(b[None])[0] - 0.5 * resolution + offsets[1])
        return blocked, resolution, start, goal


def solve(name: str, blocked: np.ndarray, res: float, origin: tuple[float, float], s, g):
    env = GridEnv(blocked, res, origin)
    start = (origin[0] + s[0], origin[1] + s[1])
    goal = (origin[0] + g[0], origin[1] + g[1])
    return env, start, goal, run(name, Problem(env, start, goal), QUICK.get(name), seed=3)


def assert_good_ends(env: GridEnv, start, goal, result) -> None:
    path = result.path
    assert path[0].tolist() == list(start) and path[-1].tolist() == list(goal)
    if env.origin == (0.0, 0.0):
        # Elsewhere the path is this one moved (checked by the caller): at 5e6 m a world
        # coordinate is only good to 1e-9 m, too coarse to tell a path along an obstacle corner
        # from one 1e-9 m inside it.
        assert env.path_free(path)
    for ends in (path, path[::-1]):  # no obtuse step back to a vertex the end sees past
        if len(ends) >= 3 and env.segment_free(ends[0], ends[2]):
            assert np.dot(ends[1] - ends[0], ends[2] - ends[1]) > 0, path[:3]
    if result.raw is not None:
        assert result.length <= result.raw.length + 1e-9 * env.resolution


@pytest.mark.parametrize("name", GRID_PLANNERS)
def test_ends_exact_and_translation_invariant(name: str) -> None:
    solved = 0
    for seed in range(8):
        blocked, res, s, g = random_case(seed)
        env0, start0, goal0, base = solve(name, blocked, res, (0.0, 0.0), s, g)
        if base.path is not None and base.status is Status.SOLVED:
            assert_good_ends(env0, start0, goal0, base)
        for origin in ORIGINS:
            env, start, goal, result = solve(name, blocked, res, origin, s, g)
            assert result.status is base.status, (seed, origin)
            if result.path is None or result.status is not Status.SOLVED:
                continue
            solved += 1
            assert_good_ends(env, start, goal, result)
            moved = result.path - np.array(origin)
            assert moved.shape == base.path.shape, (seed, origin)
            assert np.abs(moved - base.path).max() <= 1e-6 * res, (seed, origin)
            assert result.length == pytest.approx(base.length, rel=1e-9, abs=1e-6 * res)
            assert result.turns == base.turns
    if name not in ("fdt",):  # the reactive tree may stall; the others solve every case
        assert solved == 8 * len(ORIGINS)


@pytest.mark.parametrize("origin", ORIGINS)
def test_start_equal_goal_is_the_two_point_path(origin: tuple[float, float]) -> None:
    env = GridEnv.from_rows(["...", "...", "..."], resolution=0.5, origin=origin)
    point = (origin[0] + 0.3, origin[1] + 0.7)
    for name in GRID_PLANNERS:
        result = run(name, Problem(env, point, point), QUICK.get(name), seed=0)
        assert result.status is Status.SOLVED, name
        assert result.path.tolist() == [list(point), list(point)] and result.length == 0.0


def test_readme_example_has_no_jog_at_either_end() -> None:
    """The issue's case: start (0.9, 2.9) on the README map went to (0.5, 2.5) and back."""
    env = GridEnv.from_rows(["....#", ".##.#", "....."])
    result = run("astar", Problem(env, (0.9, 2.9), (4.1, 0.1)), seed=0)
    assert result.path[0].tolist() == [0.9, 2.9] and result.path[-1].tolist() == [4.1, 0.1]
    assert [0.5, 2.5] not in result.path.tolist() and [4.5, 0.5] not in result.path.tolist()
    assert_good_ends(env, (0.9, 2.9), (4.1, 0.1), result)


def test_utm_origin_joins_the_real_start_and_goal() -> None:
    """At y = 5.4e6, allclose's relative tolerance (54 m) once hid the real endpoints."""
    env = GridEnv.from_rows(["...", "...", "..."], origin=(500000.0, 5400000.0))
    result = run("astar", Problem(env, (500000.1, 5400000.1), (500002.9, 5400002.9)), seed=0)
    assert result.path[0].tolist() == [500000.1, 5400000.1]
    assert result.path[-1].tolist() == [500002.9, 5400002.9]
    assert result.length == pytest.approx(np.hypot(2.8, 2.8), abs=1e-6)
