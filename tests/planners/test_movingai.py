"""A*, Dijkstra and Theta* against the Moving AI benchmarks (``tests/data/movingai``).

Each scenario line gives the proven optimal 8-connected, no-corner-cutting length. Moving AI
coordinates are x = column, y = row from the top; on ``GridEnv.from_rows(map rows)`` (resolution
1, origin (0, 0)) the cell centre is the world point ``(x + 0.5, H - y - 0.5)``.

The fast suite checks 20 evenly spaced lines of every scenario file (the files are sorted by
bucket, so the sample spans short to long paths); the ``slow`` test checks every line.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.problem import Budget, PlanResult, Problem, Status
from planners.registry import REGISTRY
from planners.runner import run

DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"
SCENARIO_FILES = sorted(DATA.glob("*.scen")) + sorted(DATA.glob("variants/*/*.scen"))
FILE_IDS = [str(p.relative_to(DATA)) for p in SCENARIO_FILES]
SAMPLE = 20  # lines per file in the fast suite


def test_the_benchmark_data_is_in_the_repo() -> None:
    """36 scenario files over 18 maps (tests/data/movingai/README.md); a missing folder fails
    here instead of collecting nothing."""
    assert len(SCENARIO_FILES) == 36, DATA
    assert len(list(DATA.glob("*.map"))) == 18, DATA


@dataclass(frozen=True)
class Scenario:
    line: int  # 1-based line number in its file
    map_name: str
    width: int
    height: int
    start: tuple[int, int]  # (x, y) = (column, row from the top)
    goal: tuple[int, int]
    optimal: float
    decimals: int  # digits printed after the point
    classic: bool  # a classic set (6 significant digits), not MAPF (8 decimals)


def read_map(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    assert lines[0] == "type octile" and lines[3] == "map", path
    height = int(lines[1].removeprefix("height "))
    width = int(lines[2].removeprefix("width "))
    rows = lines[4 : 4 + height]
    assert len(rows) == height and all(len(r) == width for r in rows), path
    return rows


def parse_scenario(text: str, line: int) -> Scenario | None:
    fields = text.split("\t")
    if len(fields) != 9:
        return None
    try:
        width, height, sx, sy, gx, gy = (int(v) for v in fields[2:8])
        optimal = float(fields[8])
    except ValueError:
        return None
    decimals = len(fields[8].partition(".")[2])
    classic = "/" in fields[1]
    name = fields[1].rsplit("/", 1)[-1]
    return Scenario(line, name, width, height, (sx, sy), (gx, gy), optimal, decimals, classic)


def read_scenarios(path: Path) -> list[Scenario]:
    """All scenario lines; the data ends at the first line that is not one (the AnonSar
    variant appends a BibTeX block), and nothing after it may look like a scenario."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("version 1"), path
    out: list[Scenario] = []
    for number, text in enumerate(lines[1:], start=2):
        scenario = parse_scenario(text, number)
        if scenario is None:
            break
        out.append(scenario)
    trailing = lines[1 + len(out) :]
    assert not any(parse_scenario(t, 0) for t in trailing), f"{path}: data after a bad line"
    return out


def evenly_spaced(items: list[Scenario], k: int) -> list[Scenario]:
    """A fixed sample of ``k`` items spread from the first to the last."""
    if len(items) <= k:
        return items
    picks = np.unique(np.linspace(0, len(items) - 1, k).round().astype(int))
    return [items[i] for i in picks]


def printed_precision(scenario: Scenario) -> float:
    """Half a unit of the last digit the file could print. The classic sets (map field
    ``maps/...``) print 6 significant digits with trailing zeros dropped (3.41421, 235.764,
    1); the MAPF sets and the AnonSar variant print 8 decimals."""
    if not scenario.classic:
        return 0.5 * 10.0**-scenario.decimals
    if scenario.optimal <= 0:
        return 0.0
    return 0.5 * 10.0 ** (math.floor(math.log10(scenario.optimal)) - 5)


def assert_optimal(length: float | None, scenario: Scenario) -> None:
    """Relative error <= 1e-6 beyond the rounding of the printed optimum."""
    assert length is not None, scenario
    slack = 1e-6 * scenario.optimal + printed_precision(scenario)
    assert abs(length - scenario.optimal) <= slack, (scenario, length)


# -- shared, module-scoped parsing ----------------------------------------------------------

Loader = Callable[[str], GridEnv]


@pytest.fixture(scope="module")
def grid_of() -> Loader:
    cache: dict[str, GridEnv] = {}

    def load(name: str) -> GridEnv:
        if name not in cache:
            cache[name] = GridEnv.from_rows(read_map(DATA / name))
        return cache[name]

    return load


@pytest.fixture(scope="module")
def scenarios_of() -> Callable[[Path], list[Scenario]]:
    cache: dict[Path, list[Scenario]] = {}

    def load(path: Path) -> list[Scenario]:
        if path not in cache:
            cache[path] = read_scenarios(path)
        return cache[path]

    return load


def problem_for(env: GridEnv, scenario: Scenario) -> Problem:
    h, w = env.shape
    assert (w, h) == (scenario.width, scenario.height), scenario
    (sx, sy), (gx, gy) = scenario.start, scenario.goal
    return Problem(env, (sx + 0.5, h - sy - 0.5), (gx + 0.5, h - gy - 0.5))


def plan(name: str, problem: Problem) -> PlanResult:
    return run(name, problem, seed=0, budget=Budget(60.0))


# -- the data itself ------------------------------------------------------------------------


def test_scenario_files_parse_completely(scenarios_of: Callable[[Path], list[Scenario]]) -> None:
    assert len(SCENARIO_FILES) == 36
    counts = {p.relative_to(DATA).as_posix(): len(scenarios_of(p)) for p in SCENARIO_FILES}
    assert sum(counts.values()) == 31_933  # the README's total
    assert counts["variants/AnonSar/arena.map.scen"] == 130  # BibTeX block skipped
    for path in SCENARIO_FILES:
        lines = [t for t in path.read_text().splitlines() if t.strip()]
        if "variants" not in path.parts:  # every non-blank line but the header is data
            assert counts[path.relative_to(DATA).as_posix()] == len(lines) - 1


def test_coordinates_map_to_cell_centres(grid_of: Loader) -> None:
    env = grid_of("arena.map")
    # Line 2 of arena.map.scen: (1, 11) -> (1, 12), length 1: one step down the map.
    scenario = parse_scenario("0\tmaps/dao/arena.map\t49\t49\t1\t11\t1\t12\t1", 2)
    assert scenario is not None
    problem = problem_for(env, scenario)
    assert problem.start == (1.5, 37.5) and problem.goal == (1.5, 36.5)
    assert env.cell_of(problem.start) == (11, 1)
    assert not env.blocked[11, 1] and not env.blocked[12, 1]


# -- A*, Dijkstra and Theta* on every file --------------------------------------------------


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=FILE_IDS)
def test_astar_is_optimal_on_a_sample(
    path: Path, grid_of: Loader, scenarios_of: Callable[[Path], list[Scenario]]
) -> None:
    sample = evenly_spaced(scenarios_of(path), SAMPLE)
    assert len(sample) == SAMPLE
    for scenario in sample:
        result = plan("astar", problem_for(grid_of(scenario.map_name), scenario))
        assert result.status is Status.SOLVED, scenario
        assert_optimal(result.length, scenario)
        assert result.expanded is not None and result.expanded >= len(result.cells)


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=FILE_IDS)
def test_dijkstra_agrees_with_astar(
    path: Path, grid_of: Loader, scenarios_of: Callable[[Path], list[Scenario]]
) -> None:
    for scenario in evenly_spaced(scenarios_of(path), 6):
        problem = problem_for(grid_of(scenario.map_name), scenario)
        dijkstra, astar = plan("dijkstra", problem), plan("astar", problem)
        assert dijkstra.length == pytest.approx(astar.length, rel=1e-12, abs=1e-12)
        assert_optimal(dijkstra.length, scenario)
        assert dijkstra.expanded >= astar.expanded


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=FILE_IDS)
def test_theta_star_is_free_and_never_longer_than_astar(
    path: Path, grid_of: Loader, scenarios_of: Callable[[Path], list[Scenario]]
) -> None:
    for scenario in evenly_spaced(scenarios_of(path), 10):
        env = grid_of(scenario.map_name)
        problem = problem_for(env, scenario)
        theta = plan("theta_star", problem)
        assert theta.status is Status.SOLVED
        assert env.path_free(theta.path)
        assert np.allclose(theta.path[[0, -1]], [problem.start, problem.goal])
        astar = plan("astar", problem)
        straight = math.dist(problem.start, problem.goal)
        assert straight - 1e-9 <= theta.length <= astar.length + 1e-9


SMALL_MAPS = [p for p in SCENARIO_FILES if "-32-32-" in p.name and "random-1" in p.name]


@pytest.mark.skipif("visibility_graph" not in REGISTRY, reason="visibility_graph not registered")
@pytest.mark.parametrize("path", SMALL_MAPS, ids=[p.name for p in SMALL_MAPS])
def test_theta_star_never_beats_the_any_angle_optimum(
    path: Path, grid_of: Loader, scenarios_of: Callable[[Path], list[Scenario]]
) -> None:
    for scenario in evenly_spaced(scenarios_of(path), 3):
        problem = problem_for(grid_of(scenario.map_name), scenario)
        optimum = plan("visibility_graph", problem)
        theta = plan("theta_star", problem)
        assert optimum.length is not None and theta.length is not None
        assert theta.length >= optimum.length - 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIO_FILES, ids=FILE_IDS)
def test_astar_is_optimal_on_every_line(
    path: Path, grid_of: Loader, scenarios_of: Callable[[Path], list[Scenario]]
) -> None:
    for scenario in scenarios_of(path):
        result = plan("astar", problem_for(grid_of(scenario.map_name), scenario))
        assert result.status is Status.SOLVED, scenario
        assert_optimal(result.length, scenario)
