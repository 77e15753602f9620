"""The planning nouns: problem, status, budget and result (OMPL's vocabulary, no lifecycle).

A planner is a function ``plan(problem, params, *, rng, budget) -> PlanResult``. Expected
outcomes (no path, timeout, local minimum) are a ``Status``; only invalid input raises, and
only ``InvalidInput``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np

if TYPE_CHECKING:
    from planners.grid import GridEnv
    from planners.polygons import PolygonEnv


class Status(StrEnum):
    SOLVED = "SOLVED"
    NO_VALID_PATH = "NO_VALID_PATH"
    TIMEOUT = "TIMEOUT"
    LOCAL_MINIMUM = "LOCAL_MINIMUM"
    CANCELLED = "CANCELLED"
    START_OUTSIDE_MAP = "START_OUTSIDE_MAP"
    GOAL_OUTSIDE_MAP = "GOAL_OUTSIDE_MAP"
    START_OCCUPIED = "START_OCCUPIED"
    GOAL_OCCUPIED = "GOAL_OCCUPIED"


class InvalidInput(ValueError):
    """The one exception family planners raise: the input itself is wrong.

    ``code`` is the stable error code (``VALIDATION_ERROR``, ``LIMIT_EXCEEDED``, ...), ``field``
    a dotted path to the offending input where one is known.
    """

    def __init__(self, message: str, *, code: str = "VALIDATION_ERROR", field: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.field = field

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across the process pool
        return (_rebuild_invalid_input, (str(self), self.code, self.field))


def _rebuild_invalid_input(message: str, code: str, field: str) -> InvalidInput:
    return InvalidInput(message, code=code, field=field)


@dataclass(frozen=True)
class Motion:
    """Grid motion model (ALGORITHMS.md §0): 8-connected without corner cutting by default."""

    connectivity: int = 8
    allow_corner_cutting: bool = False


T = TypeVar("T")


class PreparedCache(Protocol):
    """Structures derived from one map, kept by the caller between problems (planners keep
    no state): the service's workers hold one per registered map (``service.worker``)."""

    def get(self, key: tuple[Any, ...]) -> Any | None: ...

    def put(self, key: tuple[Any, ...], value: Any) -> None: ...


@dataclass(frozen=True)
class Prepared:
    """A ``PreparedCache`` seen from one derived environment: keys are prefixed by how the
    problem's ``env`` was derived from the map (robot radius, map-kind conversion, ...)."""

    cache: PreparedCache
    prefix: tuple[Any, ...] = ()

    def scoped(self, *key: Any) -> Prepared:
        return Prepared(self.cache, (*self.prefix, *key))

    def get(self, key: tuple[Any, ...], build: Callable[[], T]) -> T:
        """The cached value of ``key``, else ``build()`` (kept unless it is a ``Status``: a
        build the budget stopped is not a structure)."""
        full = (*self.prefix, *key)
        value = self.cache.get(full)
        if value is None:
            value = build()
            if not isinstance(value, Status):
                self.cache.put(full, value)
        return value


def prepared(problem: Problem, key: tuple[Any, ...], build: Callable[[], T]) -> T:
    """``build()``, or its cached value when the problem's map has a prepared cache."""
    return build() if problem.prepared is None else problem.prepared.get(key, build)


@dataclass(frozen=True)
class Problem:
    """An environment (grid or polygons), a start and a goal in world metres."""

    env: GridEnv | PolygonEnv
    start: tuple[float, float]
    goal: tuple[float, float]
    robot_radius: float = 0.0
    motion: Motion = field(default_factory=Motion)
    # Resolution used when a polygon map is rasterised for a grid planner.
    raster_resolution: float | None = None
    # Structures already derived from this problem's env (a registered map), if any.
    prepared: Prepared | None = field(default=None, compare=False, repr=False)
    # Request-level stage: string-pull the planner's path (planners.stages); off by default.
    refine: bool = False


@dataclass(frozen=True)
class Progress:
    """One iteration's report: ``best_length`` is the shortest *final-stage* path so far (what
    ``length`` will measure), ``best_walk_length`` the shortest raw walk so far."""

    iteration: int
    best_length: float | None
    elapsed_ms: float
    best_walk_length: float | None = None


class Budget:
    """Composable termination condition checked inside planner loops (OMPL's ``ptc``).

    ``time_limit_s`` starts counting at construction. ``stop`` is a cancel flag (any callable
    returning True when the caller wants the planner to stop), ``progress`` receives one
    ``Progress`` per iteration of iterative planners.
    """

    def __init__(
        self,
        time_limit_s: float | None = None,
        *,
        max_iterations: int | None = None,
        stop: Callable[[], bool] | None = None,
        progress: Callable[[Progress], None] | None = None,
    ) -> None:
        self.started = time.monotonic()
        self.deadline = None if time_limit_s is None else self.started + max(0.0, time_limit_s)
        self.max_iterations = max_iterations
        self._stop = stop
        self._progress = progress

    def elapsed_ms(self) -> float:
        return (time.monotonic() - self.started) * 1000.0

    def remaining_s(self) -> float:
        if self.deadline is None:
            return float("inf")
        return max(0.0, self.deadline - time.monotonic())

    def timed_out(self) -> bool:
        return self.deadline is not None and time.monotonic() >= self.deadline

    def cancelled(self) -> bool:
        return self._stop is not None and bool(self._stop())

    def should_stop(self) -> bool:
        """Deadline passed or cancelled (for follow-up stages such as ``refine``)."""
        return self.timed_out() or self.cancelled()

    def exhausted(self, iteration: int = 0) -> Status | None:
        """``None`` while the planner may go on, else the status to stop with."""
        if self.cancelled():
            return Status.CANCELLED
        if self.timed_out():
            return Status.TIMEOUT
        if self.max_iterations is not None and iteration >= self.max_iterations:
            return Status.TIMEOUT
        return None

    def remainder(self) -> Budget:
        """A budget for follow-up work: the time left and the same cancel flag, no progress."""
        left = None if self.deadline is None else self.remaining_s()
        return Budget(left, stop=self._stop)

    def report(
        self, iteration: int, best_length: float | None, best_walk_length: float | None = None
    ) -> None:
        """``best_length``: final stage so far; ``best_walk_length``: raw walk (default: the
        same, for planners without a stage after the walk)."""
        if self._progress is not None:
            walk = best_length if best_walk_length is None else best_walk_length
            self._progress(Progress(iteration, best_length, self.elapsed_ms(), walk))


@dataclass
class Convergence:
    """One row per iteration (ALGORITHMS.md §0); NaN in ``iteration_best``/``mean_length``
    means no ant arrived in that iteration (null on the wire).

    ``best_length`` is the shortest **final-stage** path so far – the same quantity as the
    result's ``length`` (after the planner's smoothing and any ``refine`` stage), so its last
    value is ``length`` and ``best_iteration`` is defined on it. ``best_walk_length`` is the
    shortest **raw walk** so far; ``iteration_best`` and ``mean_length`` are raw walks too.
    A planner that fills only ``best_length`` (no stage after its walk) gets
    ``best_walk_length`` copied from it by the runner."""

    best_length: np.ndarray
    iteration_best: np.ndarray
    mean_length: np.ndarray
    arrived_fraction: np.ndarray
    elapsed_ms: np.ndarray
    best_walk_length: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        if self.best_walk_length.shape != self.best_length.shape:  # not given: all null
            self.best_walk_length = np.full(self.best_length.shape, np.nan)

    @property
    def iterations(self) -> int:
        return int(self.best_length.shape[0])

    def best_iteration(self) -> int | None:
        """1-based first iteration whose best-so-far equals the final best."""
        finite = np.isfinite(self.best_length)
        if not finite.any():
            return None
        final = self.best_length[finite][-1]
        return int(np.flatnonzero(self.best_length <= final)[0]) + 1

    def truncated(self, n: int) -> Convergence:
        return Convergence(
            self.best_length[:n].copy(),
            self.iteration_best[:n].copy(),
            self.mean_length[:n].copy(),
            self.arrived_fraction[:n].copy(),
            self.elapsed_ms[:n].copy(),
            self.best_walk_length[:n].copy(),
        )

    @staticmethod
    def empty(n: int) -> Convergence:
        nan = np.full(n, np.nan)
        return Convergence(nan.copy(), nan.copy(), nan.copy(), np.zeros(n), np.zeros(n))


@dataclass
class Stage:
    """One stage of a result's pipeline (``search``/``walk``/``trajectory``, ``smooth``,
    ``refine``): its path and, once the runner has fixed the endpoints, its length and turns."""

    name: str
    path: np.ndarray
    length: float = 0.0
    turns: int = 0


@dataclass
class RawPath:
    """A path before secondary optimisation (smoothing)."""

    path: np.ndarray
    length: float
    turns: int


@dataclass
class PlanResult:
    """What every planner returns. ``path`` is an ``(N, 2)`` array of world points or None.

    Planners fill in what they know; ``planners.runner`` fills ``length``/``turns`` from
    ``path``, ``planning_time_ms``, ``seed``, ``params`` and ``optimal``.
    """

    status: Status
    path: np.ndarray | None = None
    length: float | None = None
    turns: int | None = None
    cells: np.ndarray | None = None
    raw: RawPath | None = None
    convergence: Convergence | None = None
    best_iteration: int | None = None
    iterations: int | None = None
    expanded: int | None = None
    planning_time_ms: float = 0.0
    seed: int | None = None
    params: dict[str, Any] = field(default_factory=dict)
    optimal: float | None = None
    optimality_gap: float | None = None
    graph: dict[str, Any] | None = None
    # Ordered stages, first (the planner's search/walk) to last (= ``path``); planners may
    # fill it, the runner completes it (see ``planners.runner.settle_stages``).
    stages: list[Stage] = field(default_factory=list)
    extras: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    message: str = ""
    # Route members (planners.fleet.route): poses (N, 3) x, y, yaw; per-leg metrics; whether
    # the path ends at the requested goal and how far from it; the wire outputs asked for.
    poses: np.ndarray | None = None
    legs: list[dict[str, Any]] | None = None
    goal_reached: bool | None = None
    goal_distance: float | None = None
    nav_path: dict[str, Any] | None = None
    vda5050: dict[str, Any] | None = None

    @property
    def solved(self) -> bool:
        return self.status is Status.SOLVED and self.path is not None
