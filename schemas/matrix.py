"""Cost matrix wire models: ``POST /v1/matrix`` and its answer."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, Field, TypeAdapter

from schemas.common import Point, RequestModel, exact_int
from schemas.maps import Map

MATRIX_POINTS_MAX = 10_000  # schema bound per list; PLANNER_MAX_MATRIX_CELLS bounds the product


class MatrixMotion(RequestModel):
    """Grid moves (ignored on polygon maps)."""

    connectivity: Annotated[Literal[4, 8], BeforeValidator(exact_int)] = Field(
        default=8, description="Grid moves: 4- or 8-connected."
    )
    allow_corner_cutting: bool = Field(
        default=False,
        strict=True,
        description="Allow diagonal steps past a blocked orthogonal neighbour.",
    )


class MatrixRequest(RequestModel):
    """Shortest path lengths from every source to every target on one map."""

    map: Map
    sources: list[Point] = Field(
        min_length=1, max_length=MATRIX_POINTS_MAX, description="World points [[x, y], ...]."
    )
    targets: list[Point] = Field(
        min_length=1, max_length=MATRIX_POINTS_MAX, description="World points [[x, y], ...]."
    )
    robot_radius: float = Field(
        default=0.0, strict=True, ge=0, le=1e6, description="Robot radius in metres."
    )
    motion: MatrixMotion = Field(default_factory=MatrixMotion)
    time_limit_s: float | None = Field(
        default=None,
        strict=True,
        gt=0,
        le=86_400,
        description="Cooperative deadline (s); omitted: the service's cap for POST /v1/plan.",
    )


class MatrixResult(BaseModel):
    """``lengths[i][j]``: metres from source i to target j, null where no path exists."""

    lengths: list[list[float | None]]
    unreachable: list[tuple[int, int]] = Field(description="[i, j] of every null length.")
    searches: int = Field(description="Single-source searches run.")
    planning_time_ms: float = Field(description="Time in the planner processes, ms (summed).")


matrix_request_adapter: TypeAdapter[MatrixRequest] = TypeAdapter(MatrixRequest)
