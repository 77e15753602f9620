"""MAPF solvers on tiny hand-checked instances, CBS against brute force, and every solver on the
Moving AI MAPF maps (``tests/data/movingai``), every solution re-checked here by the checker."""

from __future__ import annotations

import heapq
import itertools
from pathlib import Path

import numpy as np
import pytest

from planners.mapf.checker import find_conflicts
from planners.mapf.instance import MapfProblem
from planners.mapf.registry import MAPF_REGISTRY
from planners.mapf.runner import run
from planners.problem import Budget, InvalidInput, Status

SOLVERS = list(MAPF_REGISTRY)
DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"


def grid(rows: list[str]) -> np.ndarray:
    return np.array([[c == "#" for c in row] for row in rows])


def problem(rows: list[str], starts: list[tuple[int, int]], goals: list[tuple[int, int]],
            **kw: str) -> MapfProblem:  # fmt: skip
    return MapfProblem(grid(rows), np.array(starts), np.array(goals), **kw)  # type: ignore[arg-type]


def solve(name: str, p: MapfProblem, seconds: float = 10.0, **params: object):  # type: ignore[no-untyped-def]
    result = run(name, p, dict(params), seed=1, budget=Budget(seconds))
    if result.solved:
        assert result.paths is not None
        conflicts = find_conflicts(
            p.blocked, p.starts, p.goals, result.paths, goal_behavior=p.goal_behavior.value
        )
        assert conflicts == [], conflicts
        assert result.sum_of_costs == sum(len(q) - 1 for q in result.paths)
        assert result.sum_of_costs is not None and result.lower_bound is not None
        assert result.sum_of_costs >= result.lower_bound
    return result


# -- tiny instances ------------------------------------------------------------------------
BAY = ["##.##", "....."]  # a corridor with one passing bay above its middle


@pytest.mark.parametrize("name", SOLVERS)
def test_corridor_swap_uses_the_passing_bay(name: str) -> None:
    """Two agents swap ends of a corridor. By hand: one must step into the bay (0, 2), which it
    reaches at t = 3 at the earliest and leaves again (cost >= 6), and the other can only pass
    (1, 2) after that (cost >= 5): the optimum is 11 (makespan 6), lower bound 8."""
    p = problem(BAY, [(1, 0), (1, 4)], [(1, 4), (1, 0)])
    result = solve(name, p)
    if name == "prioritized":
        # whichever agent goes first takes the straight corridor (reaching (1, 2) at t = 2),
        # and the other cannot reach the bay before t = 3: no order works (incomplete)
        assert result.status is Status.LOCAL_MINIMUM
        return
    assert result.solved, result.message
    assert result.lower_bound == 8
    assert any((q == (0, 2)).all(axis=1).any() for q in result.paths)  # someone used the bay
    if name == "cbs":
        assert result.sum_of_costs == 11 and result.makespan == 6


def test_corridor_swap_without_a_bay_is_proved_unsolvable() -> None:
    """No bay: the agents can never pass; lacam exhausts every configuration."""
    p = problem(["....."], [(0, 0), (0, 4)], [(0, 4), (0, 0)])
    result = solve("lacam", p)
    assert result.status is Status.NO_VALID_PATH
    assert "no solution" in result.message


@pytest.mark.parametrize("name", SOLVERS)
def test_disconnected_goal_is_no_valid_path_before_solving(name: str) -> None:
    p = problem(["..#..", "..#.."], [(0, 0), (1, 0)], [(0, 1), (1, 4)])
    result = run(name, p, seed=0)
    assert result.status is Status.NO_VALID_PATH
    assert "agent 1" in result.message


@pytest.mark.parametrize("name", SOLVERS)
def test_two_agents_cycle_around_a_block(name: str) -> None:
    """Opposite corners of a 3x3 ring: each goes its own way round, 4 + 4 steps."""
    p = problem(["...", ".#.", "..."], [(0, 0), (2, 2)], [(2, 2), (0, 0)])
    result = solve(name, p)
    assert result.solved
    if name in ("cbs", "prioritized"):
        assert result.sum_of_costs == 8 and result.makespan == 4


@pytest.mark.parametrize("name", SOLVERS)
def test_four_agents_rotate_in_one_step(name: str) -> None:
    """A full 2x2 square rotates by one cell: a cycle, not a swap, so it is allowed (cost 4)."""
    p = problem(["..", ".."], [(0, 0), (0, 1), (1, 1), (1, 0)], [(0, 1), (1, 1), (1, 0), (0, 0)])
    result = solve(name, p)
    assert result.solved
    if name == "cbs":
        assert result.sum_of_costs == 4 and result.makespan == 1


@pytest.mark.parametrize("name", SOLVERS)
def test_disappear_lets_agents_pass_through_finished_goals(name: str) -> None:
    """On a line, agent 0 (at (0, 1)) has its goal (0, 2) on agent 1's route to (0, 4). With
    "disappear" agent 0 is gone at t = 2 and both go straight: 1 + 4 = the lower bound 5. With
    "stay" it would block the line for ever: no solution."""
    starts, goals = [(0, 1), (0, 0)], [(0, 2), (0, 4)]
    result = solve(name, problem(["....."], starts, goals, goal_behavior="disappear"))
    assert result.solved
    assert result.sum_of_costs == 5 and result.makespan == 4
    if name == "lacam":
        stay = solve(name, problem(["....."], starts, goals))
        assert stay.status is Status.NO_VALID_PATH


def test_same_seed_same_plan() -> None:
    p = problem(["......", ".##...", "......"], [(0, 0), (2, 5), (0, 5)], [(2, 5), (0, 0), (2, 0)])
    a = run("lacam", p, seed=3, budget=Budget(5))
    b = run("lacam", p, {"refine_s": 0.0}, seed=3, budget=Budget(5))
    c = run("lacam", p, {"refine_s": 0.0}, seed=3, budget=Budget(5))
    assert a.solved and b.solved
    assert [q.tolist() for q in b.paths or []] == [q.tolist() for q in c.paths or []]


@pytest.mark.parametrize("name", SOLVERS)
def test_exhausted_budget_is_timeout(name: str) -> None:
    p = problem(BAY, [(1, 0), (1, 4)], [(1, 4), (1, 0)])
    assert run(name, p, seed=0, budget=Budget(0.0)).status is Status.TIMEOUT


@pytest.mark.parametrize(
    ("starts", "goals", "field"),
    [
        ([(0, 0), (0, 0)], [(0, 1), (0, 2)], "agents.1.start"),
        ([(0, 0), (0, 1)], [(0, 2), (0, 2)], "agents.1.goal"),
        ([(0, 0), (1, 1)], [(0, 2), (0, 3)], "agents.1.start"),
        ([(0, 0), (0, 1)], [(0, 2), (5, 3)], "agents.1.goal"),
    ],
)
def test_invalid_agents_name_the_agent(starts: list, goals: list, field: str) -> None:  # type: ignore[type-arg]
    p = problem(["....", ".#.."], starts, goals)
    with pytest.raises(InvalidInput) as info:
        run("lacam", p, seed=0)
    assert info.value.field == field


# -- CBS is optimal: brute force over joint states -----------------------------------------
def brute_force_soc(p: MapfProblem) -> int | None:
    """Dijkstra over (configuration, finished flags): a finished agent rests at its goal for
    ever, every step costs the number of unfinished agents (= sum of last arrival times)."""
    blocked = p.blocked
    h, w = blocked.shape
    goals = tuple(map(tuple, p.goals.tolist()))
    n = len(goals)

    def moves(c: tuple[int, int]) -> list[tuple[int, int]]:
        out = [c]
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            r, k = c[0] + dr, c[1] + dc
            if 0 <= r < h and 0 <= k < w and not blocked[r, k]:
                out.append((r, k))
        return out

    start = (tuple(map(tuple, p.starts.tolist())), (False,) * n)
    best = {start: 0}
    queue = [(0, start)]
    while queue:
        cost, (config, done) = heapq.heappop(queue)
        if cost > best[(config, done)]:
            continue
        if all(done):
            return cost
        # finishing is free for an agent at its goal
        for i in range(n):
            if not done[i] and config[i] == goals[i]:
                state = (config, done[:i] + (True,) + done[i + 1 :])
                if best.get(state, 1 << 30) > cost:
                    best[state] = cost
                    heapq.heappush(queue, (cost, state))
        options = [[config[i]] if done[i] else moves(config[i]) for i in range(n)]
        step = sum(not d for d in done)
        for nxt in itertools.product(*options):
            if len(set(nxt)) < n:
                continue
            if any(nxt[i] == config[j] and nxt[j] == config[i] for i in range(n)
                   for j in range(i + 1, n) if nxt[i] != config[i]):  # fmt: skip
                continue
            state = (tuple(nxt), done)
            if best.get(state, 1 << 30) > cost + step:
                best[state] = cost + step
                heapq.heappush(queue, (cost + step, state))
    return None


def small_instances(count: int) -> list[MapfProblem]:
    rng = np.random.default_rng(2024)
    out = []
    while len(out) < count:
        h, w = 3, 4
        blocked = rng.random((h, w)) < 0.15
        free = np.argwhere(~blocked)
        n = 3
        if len(free) < 2 * n:
            continue
        starts = free[rng.choice(len(free), n, replace=False)]
        goals = free[rng.choice(len(free), n, replace=False)]
        candidate = MapfProblem(blocked, starts, goals)
        if brute_force_soc(candidate) is not None:  # CBS does not terminate on unsolvable ones
            out.append(candidate)
    return out


SMALL = small_instances(12)


@pytest.mark.parametrize("index", range(12))
def test_cbs_equals_brute_force(index: int) -> None:
    p = SMALL[index]
    optimum = brute_force_soc(p)
    result = run("cbs", p, seed=0, budget=Budget(20))
    assert result.solved, result.message
    assert result.sum_of_costs == optimum
    for name in ("lacam", "prioritized", "pibt"):
        other = solve(name, p)
        if other.solved:
            assert other.sum_of_costs is not None and other.sum_of_costs >= optimum


# -- the Moving AI MAPF benchmark maps -----------------------------------------------------
def movingai(name: str, scen: str, k: int) -> MapfProblem:
    """First k agents of a scenario. Moving AI (x, y) is (column, row from the top)."""
    lines = (DATA / f"{name}.map").read_text().splitlines()
    height = int(lines[1].removeprefix("height "))
    blocked = grid([row.replace("@", "#").replace("T", "#") for row in lines[4 : 4 + height]])
    rows = (DATA / f"{name}-{scen}.scen").read_text().splitlines()[1 : 1 + k]
    fields = [r.split("\t") for r in rows]
    starts = np.array([(int(f[5]), int(f[4])) for f in fields])
    goals = np.array([(int(f[7]), int(f[6])) for f in fields])
    return MapfProblem(blocked, starts, goals)


# cbs: 8 agents already take seconds on the maze (its constraint tree grows exponentially)
AGENTS = {"lacam": 100, "pibt": 100, "prioritized": 40, "cbs": 6}
MAPS = ["random-32-32-10", "room-32-32-4", "maze-32-32-4"]


@pytest.mark.parametrize("map_name", MAPS)
@pytest.mark.parametrize("name", SOLVERS)
def test_movingai_maps_conflict_free(name: str, map_name: str) -> None:
    p = movingai(map_name, "random-1", AGENTS[name])
    result = solve(name, p, 20.0, **({"refine_s": 0.2} if name == "lacam" else {}))
    assert result.solved, (result.status, result.message)


def test_movingai_frame_matches_the_scenario_distances() -> None:
    """The scenario's optimal 8-connected lengths bound our 4-connected distances from below:
    a transposed frame (x as row) would break this on a non-square map (den312d is 65x81)."""
    p = movingai("den312d", "random-1", 30)
    lines = (DATA / "den312d-random-1.scen").read_text().splitlines()[1:31]
    octile = np.array([float(r.split("\t")[8]) for r in lines])
    result = run("pibt", p, seed=0, budget=Budget(10))
    assert result.solved and result.costs is not None
    assert (result.costs + 1e-6 >= octile).all()


def test_lacam_solves_1000_agents_on_den312d() -> None:
    p = movingai("den312d", "random-1", 1000)
    result = run("lacam", p, {"refine_s": 0.0}, seed=0, budget=Budget(30))
    assert result.solved, result.message


def _scenario_files() -> list[tuple[str, str]]:
    return [
        (p.name.removesuffix(f"-{scen}.scen"), scen)
        for scen in ("random-1", "even-1")
        for p in sorted(DATA.glob(f"*-{scen}.scen"))
    ]


@pytest.mark.slow
@pytest.mark.parametrize(("map_name", "scen"), _scenario_files())
def test_lacam_solves_every_mapf_scenario_file(map_name: str, scen: str) -> None:
    """All agents of every MAPF scenario file in the data (at most 1000), conflict-free (the
    runner re-checks), each within the benchmark's 10 s (with slack for a loaded machine)."""
    lines = (DATA / f"{map_name}-{scen}.scen").read_text().splitlines()
    k = min(1000, sum(1 for line in lines if line.count("\t") == 8))
    p = movingai(map_name, scen, k)
    assert p.agents == k >= 32
    result = run("lacam", p, {"refine_s": 0.0}, seed=0, budget=Budget(30))
    assert result.solved, (map_name, scen, k, result.status)


def test_a_conflicting_solution_is_a_bug_never_a_result(monkeypatch: pytest.MonkeyPatch) -> None:
    """A solver that returns colliding paths makes the runner raise (the service's 500)."""
    from dataclasses import replace

    from planners.mapf import registry
    from planners.mapf.instance import MapfResult

    def collide(problem, graph, dist, starts, goals, params, *, rng, budget):  # type: ignore[no-untyped-def]
        a = graph.vertices_of(np.array([(1, 0), (1, 1), (1, 2), (1, 3), (1, 4)]))
        b = graph.vertices_of(np.array([(1, 4), (1, 3), (1, 2), (1, 1), (1, 0)]))
        return MapfResult(Status.SOLVED), [a, b]  # both in (1, 2) at t = 2

    fake = replace(MAPF_REGISTRY["pibt"], plan=collide)
    monkeypatch.setitem(registry.MAPF_REGISTRY, "pibt", fake)
    p = problem(BAY, [(1, 0), (1, 4)], [(1, 4), (1, 0)])
    with pytest.raises(RuntimeError, match="vertex conflict"):
        run("pibt", p, seed=0)


def test_lacam_memory_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    from planners.mapf import lacam

    monkeypatch.setattr(lacam, "MEMORY_ENTRIES", 8)
    p = problem(["....."], [(0, 0), (0, 4)], [(0, 4), (0, 0)])  # needs all 20 configurations
    result = run("lacam", p, seed=0, budget=Budget(5))
    assert result.status is Status.TIMEOUT and "memory budget" in result.message


@pytest.mark.parametrize("name", SOLVERS)
@pytest.mark.parametrize(
    ("objective", "behavior"), [("makespan", "stay"), ("sum_of_costs", "disappear")]
)
def test_objectives_and_goal_behaviors_on_a_movingai_map(
    name: str, objective: str, behavior: str
) -> None:
    base = movingai("room-32-32-4", "even-1", {"cbs": 6, "prioritized": 20}.get(name, 40))
    p = MapfProblem(
        base.blocked, base.starts, base.goals, goal_behavior=behavior, objective=objective
    )  # type: ignore[arg-type]
    result = solve(name, p, 20.0, **({"refine_s": 0.2} if name == "lacam" else {}))
    assert result.solved, (result.status, result.message)  # and conflict-free (solve)


def test_lns_refinement_keeps_the_plan_valid_and_never_worse() -> None:
    """MAPF-LNS (lacam's default second half of refine_s) on LaCAM's first plan for 60 agents:
    still conflict-free, and its sum of costs never grows (groups are kept only if cheaper)."""
    from planners.mapf import lacam, lns
    from planners.mapf.instance import Graph, distance_table

    p = movingai("random-32-32-10", "random-1", 60)
    graph = Graph.from_blocked(p.blocked)
    starts = graph.vertices_of(p.starts).astype(np.int32)
    goals = graph.vertices_of(p.goals).astype(np.int32)
    dist = distance_table(graph, goals)
    params = lacam.LacamParams(refine_s=0.0)
    first, paths = lacam.plan(p, graph, dist, starts, goals, params, rng=np.random.default_rng(0),
                              budget=Budget(10))  # fmt: skip
    assert first.status is Status.SOLVED and paths is not None
    better, iterations = lns.improve(paths, graph, dist, starts, goals, stay=True, seconds=0.5,
                                     rng=np.random.default_rng(1), budget=Budget(10))  # fmt: skip
    assert iterations > 0
    cells = [graph.cells_of(q) for q in better]
    assert find_conflicts(p.blocked, p.starts, p.goals, cells) == []
    assert sum(len(q) for q in better) <= sum(len(q) for q in paths)
