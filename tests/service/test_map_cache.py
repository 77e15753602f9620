"""Workers' prepared-map cache: a registered map crosses to a worker once and is prepared once
per derivation (service.worker), and the backend resends a task with its map on a miss."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest

from planners.grid import GridEnv
from planners.runner import run
from service import worker
from service.backends.local import LocalBackend, Task
from service.worker import MapCache, MapMissing, RegisteredProblem, bind

ROWS = ["." * 12] * 5 + ["." * 6 + "#" * 6] + ["." * 12] * 6
SOURCE: dict[str, Any] = {"kind": "grid", "resolution": 1.0, "origin": [0.0, 0.0], "rows": ROWS}
POLYGONS: dict[str, Any] = {
    "kind": "polygons",
    "bounds": [0.0, 0.0, 10.0, 10.0],
    "obstacles": [[[3.0, 3.0], [7.0, 3.0], [7.0, 7.0], [3.0, 7.0]]],
}


class CountingCache(MapCache):
    def __init__(self, budget: int) -> None:
        super().__init__(budget)
        self.built: list[tuple[Any, ...]] = []

    def put(self, key: tuple[Any, ...], value: Any) -> None:
        self.built.append(key)
        super().put(key, value)


def problem(map_id: str = "m1", source: dict[str, Any] | None = None, **kw: Any) -> Any:
    return RegisteredProblem(map_id, (0.5, 0.5), (11.5, 11.5), source=source, **kw)


def test_a_worker_without_the_map_says_so() -> None:
    with pytest.raises(MapMissing):
        bind(problem(), CountingCache(10**6))


@pytest.mark.parametrize(
    ("algorithm", "source", "derived"),
    [
        ("astar", SOURCE, {"native"}),  # the inflated grid
        ("visibility_graph", SOURCE, {"visibility_grid"}),  # the grid's corners, no polygons
        ("astar", POLYGONS, {"grid"}),  # polygons -> raster
        ("aco_maklink", POLYGONS, {"maklink"}),
    ],
)
def test_each_derivation_is_built_once(
    algorithm: str, source: dict[str, Any], derived: set[str]
) -> None:
    cache = CountingCache(10**8)
    params = {"iterations": 3, "ants": 5} if algorithm == "aco_maklink" else {}
    radius = 0.4
    start, goal = ((0.5, 0.5), (11.5, 11.5)) if source is SOURCE else ((1.0, 1.0), (9.0, 9.0))
    first = None
    for _ in range(3):
        p = RegisteredProblem("m", start, goal, robot_radius=radius, source=source)
        result = run(algorithm, bind(p, cache), params, seed=1)
        assert result.status.value == "SOLVED", result.message
        first = first or result
        assert result.length == pytest.approx(first.length)
    names = {part for key in cache.built for part in key if isinstance(part, str)}
    assert derived <= names, cache.built
    assert len(cache.built) == len(set(cache.built))  # nothing built twice
    assert all(key[0] == "m" for key in cache.built)


def test_another_radius_is_another_derivation() -> None:
    cache = CountingCache(10**8)
    for radius in (0.0, 0.5, 0.0, 0.5):
        run("astar", bind(problem(source=SOURCE, robot_radius=radius), cache), seed=1)
    natives = [key for key in cache.built if key[1] == "native" and len(key) == 5]
    assert sorted(key[3] for key in natives) == [0.0, 0.5]


def test_the_cache_keeps_to_its_byte_budget_least_recently_used_out() -> None:
    cache = MapCache(3000)
    for name in "abc":
        cache.put((name,), np.zeros(1000, dtype=np.uint8))
    assert cache.get(("a",)) is not None  # a is now the most recently used
    cache.put(("d",), np.zeros(1000, dtype=np.uint8))
    assert cache.get(("b",)) is None and cache.get(("a",)) is not None
    assert cache.used <= 3000
    cache.put(("huge",), np.zeros(10_000, dtype=np.uint8))
    assert cache.get(("huge",)) is None and cache.get(("a",)) is not None
    grid = GridEnv(np.zeros((10, 10), dtype=bool))
    assert worker.nbytes(grid) >= 100


def test_the_backend_sends_the_map_only_to_a_worker_that_lacks_it() -> None:
    async def scenario() -> tuple[list[Any], list[Any]]:
        backend = LocalBackend(1, warm=False)
        await backend.start()
        try:
            sent: list[bool] = []
            original = backend._run_once

            async def spy(task: Task, on_progress: Any) -> Any:
                sent.append(task.problem.source is not None)  # type: ignore[union-attr]
                return await original(task, on_progress)

            backend._run_once = spy  # type: ignore[method-assign]
            results = []
            for i in range(3):
                task = Task(f"t{i}", "astar", problem(source=SOURCE), {}, 1, 10.0)
                results.append((await backend.run(task)).length)
            return sent, results
        finally:
            await backend.close()

    sent, lengths = asyncio.run(scenario())
    # first: sent without the map, missing, resent with it; then never again
    assert sent == [False, True, False, False]
    assert len(set(lengths)) == 1


def test_routes_and_plain_plans_share_a_cache_without_mixing_radii() -> None:
    from planners.fleet.route import Route, plan_route
    from planners.problem import Problem
    from service.worker import env_from_source

    cache = MapCache(10**8)
    cases = [
        (1.0, Route(waypoints=((10.5, 2.5),))),
        (0.0, Route()),
        (1.0, Route(waypoints=((10.5, 2.5),))),
        (0.0, Route(waypoints=((10.5, 2.5),))),
        (1.0, Route()),
    ]
    lengths = {}
    for radius, route in cases:
        cached = plan_route(
            "astar", bind(problem(source=SOURCE, robot_radius=radius), cache), route=route, seed=1
        )
        plain = Problem(env_from_source(SOURCE), (0.5, 0.5), (11.5, 11.5), robot_radius=radius)
        fresh = plan_route("astar", plain, route=route, seed=1)
        assert cached.status == fresh.status and cached.length == pytest.approx(fresh.length)
        assert np.array_equal(cached.path, fresh.path)
        lengths[radius, bool(route.waypoints)] = fresh.length
    assert lengths[1.0, False] > lengths[0.0, False]  # the radius changes the answer


def test_a_chunk_plans_its_items_in_one_worker_trip_and_keeps_their_failures() -> None:
    from planners.problem import InvalidInput as Invalid
    from planners.problem import Status
    from service.worker import BatchChunk, ChunkResult

    async def scenario() -> Any:
        backend = LocalBackend(1, warm=False)
        await backend.start()
        try:
            ok = Task("a", "astar", problem(source=SOURCE), {}, 1, 10.0)
            occupied = Task(
                "b", "astar", RegisteredProblem("m1", (0.5, 0.5), (8.5, 6.5), source=SOURCE),
                {}, 1, 10.0,
            )  # fmt: skip
            bad = Task("c", "no_such_planner", problem(source=SOURCE), {}, 1, 10.0)
            return await backend.run(BatchChunk("chunk", (ok, occupied, bad), 10.0))
        finally:
            await backend.close()

    answer = asyncio.run(scenario())
    assert isinstance(answer, ChunkResult) and len(answer.outcomes) == 3
    first, second, third = answer.outcomes
    assert first.status is Status.SOLVED  # type: ignore[union-attr]
    assert second.status is Status.GOAL_OCCUPIED  # type: ignore[union-attr]
    assert isinstance(third, Invalid) and third.code == "INVALID_PLANNER"
