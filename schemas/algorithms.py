"""``GET /v1/algorithms``: every planner with its map kinds, docs and params schema, and the
service limits."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field


class AlgorithmInfo(BaseModel):
    name: str
    native_kind: str = Field(description="Map kind the planner works on natively.")
    kinds: list[str] = Field(description="Map kinds accepted (the other one by conversion).")
    description: str
    citation: str
    any_angle: bool
    stochastic: bool
    reactive: bool = Field(description="May end in LOCAL_MINIMUM instead of searching on.")
    params_schema: dict[str, Any] = Field(description="JSON schema of the params object.")
    defaults: dict[str, Any]


class MapfAlgorithmInfo(BaseModel):
    """A multi-robot (MAPF) solver of ``POST /v1/mapf``."""

    name: str
    description: str
    citation: str
    complete: bool = Field(description="Finds a plan whenever one exists (proves none).")
    optimal: bool = Field(description="Optimal for sum_of_costs.")
    default: bool = Field(description="Used when the request names no algorithm.")
    params_schema: dict[str, Any] = Field(description="JSON schema of the params object.")
    defaults: dict[str, Any]


class Limits(BaseModel):
    max_body_bytes: int
    max_grid_cells: int
    max_raster_cells: int
    max_polygons: int
    max_vertices: int
    max_ants_x_iterations: int
    max_mapf_agents: int
    max_mapf_agent_cells: int
    sync_time_limit_s: float
    max_job_time_s: float
    max_queue: int
    job_ttl_s: float
    max_waypoints: int
    max_output_poses: int
    max_matrix_cells: int


class AlgorithmsResponse(BaseModel):
    algorithms: list[AlgorithmInfo]
    mapf_algorithms: list[MapfAlgorithmInfo] = Field(
        description="Multi-robot solvers of POST /v1/mapf (listed apart from the planners)."
    )
    limits: Limits
