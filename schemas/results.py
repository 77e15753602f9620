"""The plan result on the wire (``POST /v1/plan`` answers it; a job's ``result`` holds it)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from schemas.common import Point

Path = list[Point]


class RawPathModel(BaseModel):
    """The path before secondary optimisation (smoothing), where smoothing ran."""

    path: Path
    length: float
    turns: int


class StageModel(BaseModel):
    """One stage of the result: what the path measured after it."""

    name: str = Field(
        description="search | walk | trajectory (the planner's own path), smooth (its "
        "secondary optimisation), refine (string pulling, request-level)."
    )
    length: float = Field(description="Path length after this stage, metres.")
    turns: int = Field(description="Heading changes after this stage.")


class ConvergenceModel(BaseModel):
    """One row per iteration, as columns; null where no ant arrived in that iteration."""

    iteration: list[int]
    best_length: list[float | None] = Field(
        description="Best FINAL-stage length so far (what `length` measures; its last value is "
        "`length`, `best_iteration` is defined on it)."
    )
    best_walk_length: list[float | None] = Field(
        description="Shortest raw walk so far (before smoothing/refine)."
    )
    iteration_best: list[float | None] = Field(description="This iteration's shortest raw walk.")
    mean_length: list[float | None] = Field(description="Mean raw walk of the arriving ants.")
    arrived_fraction: list[float | None]
    elapsed_ms: list[float | None]


class LegModel(BaseModel):
    """One leg of a route: from the start or a waypoint to the next waypoint or the goal."""

    start: Point
    goal: Point
    length: float
    turns: int


class PlanResultModel(BaseModel):
    """A planner's result: the path with its metrics, history and the effective inputs."""

    model_config = ConfigDict(extra="forbid")

    status: str = Field(description="SOLVED, or the planner status of a failure.")
    path: Path | None = Field(default=None, description="World points [x, y] from start to goal.")
    length: float | None = Field(default=None, description="Path length in metres.")
    turns: int | None = Field(default=None, description="Heading changes along the path.")
    cells: list[tuple[int, int]] | None = Field(default=None, description="Grid cells [row, col].")
    raw: RawPathModel | None = None
    stages: list[StageModel] = Field(
        default_factory=list,
        description="Ordered stages, the planner's own path first; the last is `path`.",
    )
    convergence: ConvergenceModel | None = None
    best_iteration: int | None = Field(
        default=None,
        description="1-based first iteration whose best final-stage length equals `length`.",
    )
    iterations: int | None = None
    expanded: int | None = Field(default=None, description="Nodes expanded (searches).")
    planning_time_ms: float = Field(description="Time in the planner process, ms.")
    seed: int | None = None
    params: dict[str, Any] = Field(description="Effective params, after defaults.")
    optimal: float | None = Field(
        default=None, description="Optimal length (with compare_optimal)."
    )
    optimality_gap: float | None = Field(default=None, description="length / optimal − 1.")
    graph: dict[str, Any] | None = Field(
        default=None, description="Roadmap built (MAKLINK), if any."
    )
    extras: dict[str, Any] = Field(default_factory=dict, description="Planner-specific data.")
    warnings: list[str] = Field(default_factory=list)
    message: str = ""
    poses: list[tuple[float, float, float]] | None = Field(
        default=None, description="[x, y, yaw] per path point; yaw of the segment leaving it."
    )
    legs: list[LegModel] | None = Field(
        default=None, description="One entry per leg (start -> waypoints -> goal)."
    )
    goal_reached: bool | None = Field(
        default=None, description="False when goal_tolerance replaced the goal."
    )
    goal_distance: float | None = Field(
        default=None, description="Metres from the path's end to the requested goal."
    )
    nav_path: dict[str, Any] | None = Field(
        default=None, description="nav_msgs/Path (with output: ['nav_path'])."
    )
    vda5050: dict[str, Any] | None = Field(
        default=None, description="VDA 5050 order nodes and edges (with output: ['vda5050'])."
    )
