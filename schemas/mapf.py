"""MAPF wire models: ``POST /v1/mapf`` (and the same body as a job) and its result.

One request model per solver of ``planners.mapf.registry.MAPF_REGISTRY``, discriminated on
``algorithm`` (omitted: ``lacam``), each carrying that solver's params generated from its params
dataclass, as for single-robot plans.
"""

from __future__ import annotations

import typing
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    TypeAdapter,
    create_model,
)

from planners.mapf.registry import DEFAULT_SOLVER, MAPF_REGISTRY
from schemas.common import Point, RequestModel
from schemas.maps import Map
from schemas.requests import SEED_MAX, ParamsModel, params_model

MAPF_AGENTS_MAX = 100_000  # schema bound on the list; PLANNER_MAX_MAPF_AGENTS is the real limit
AGENT_ID_MAX = 64


class MapfAgent(RequestModel):
    """One robot: its id, start and goal (world points, snapped to the cells containing them)."""

    id: str = Field(min_length=1, max_length=AGENT_ID_MAX, description="Robot id, unique.")
    start: Point
    goal: Point


class MapfRequestBase(RequestModel):
    """Fields every MAPF request has, whatever the solver."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    map: Map = Field(description="A grid map (any grid kind); polygon maps are rejected.")
    agents: list[MapfAgent] = Field(
        min_length=1, max_length=MAPF_AGENTS_MAX, description="The robots, in priority order."
    )
    algorithm: str
    params: ParamsModel
    objective: Literal["sum_of_costs", "makespan"] = Field(
        default="sum_of_costs", description="What the solver minimises."
    )
    goal_behavior: Literal["stay", "disappear"] = Field(
        default="stay",
        description="stay: a robot rests at its goal and blocks it; disappear: it leaves the "
        "map on arrival.",
    )
    seed: int | None = Field(
        default=None, strict=True, ge=0, le=SEED_MAX, description="Random seed; echoed."
    )
    time_limit_s: float | None = Field(
        default=None,
        strict=True,
        gt=0,
        le=86_400,
        description="Cooperative deadline (s); omitted: the service's cap for this endpoint.",
    )


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _request_model(name: str) -> type[MapfRequestBase]:
    spec = MAPF_REGISTRY[name]
    params = params_model(spec.params)
    tag: Any = Literal[name]
    default = name if name == DEFAULT_SOLVER else ...
    model: type[MapfRequestBase] = create_model(
        f"Mapf{_camel(name)}Request",
        __base__=MapfRequestBase,
        __doc__=f"{name}: {spec.description}",
        algorithm=(tag, Field(default, description="MAPF solver (see GET /v1/algorithms).")),
        params=(params, Field(default_factory=params, description="Solver parameters.")),
    )
    return model


def _solver_tag(value: Any) -> str | None:
    if isinstance(value, dict):
        name = value.get("algorithm", DEFAULT_SOLVER)
        return name if isinstance(name, str) else None
    name = getattr(value, "algorithm", None)
    return name if isinstance(name, str) else None


MAPF_REQUEST_MODELS: dict[str, type[MapfRequestBase]] = {
    name: _request_model(name) for name in MAPF_REGISTRY
}

if TYPE_CHECKING:
    MapfRequest = MapfRequestBase
else:
    MapfRequest = Annotated[
        typing.Union[  # noqa: UP007
            tuple(Annotated[m, Tag(name)] for name, m in MAPF_REQUEST_MODELS.items())
        ],
        Discriminator(
            _solver_tag,
            custom_error_type="mapf_algorithm",
            custom_error_message=f"Unknown MAPF algorithm; available: {list(MAPF_REGISTRY)}.",
        ),
    ]

mapf_request_adapter: TypeAdapter[MapfRequestBase] = TypeAdapter(MapfRequest)


# -- the result ----------------------------------------------------------------------------
class MapfPathModel(BaseModel):
    """One robot's plan: a cell and a world point per time step from t = 0 to its last arrival
    at its goal (afterwards it rests there, or has left with ``disappear``)."""

    id: str
    cells: list[tuple[int, int]] = Field(description="Grid cells [col, row] (row 0 = top row).")
    path: list[Point] = Field(description="Cell centres [x, y] in metres, one per time step.")
    cost: int = Field(description="Time of the last arrival at the goal (steps).")


class MapfReservationModel(BaseModel):
    """What one cell is reserved for: ``[t_from, t_to, agent id]`` slots, inclusive, in time
    order; ``t_to`` null = for ever (a robot resting at its goal)."""

    cell: tuple[int, int] = Field(description="[col, row].")
    slots: list[tuple[int, int | None, str]]


class MapfResultModel(BaseModel):
    """A conflict-free plan for every robot (re-checked by the independent checker)."""

    model_config = ConfigDict(extra="forbid")

    status: str = Field(description="SOLVED, or the solver status of a failure.")
    algorithm: str
    objective: str
    goal_behavior: str
    paths: list[MapfPathModel] | None = None
    sum_of_costs: int | None = None
    makespan: int | None = None
    lower_bound: int | None = Field(
        default=None, description="Sum of the robots' own 4-connected shortest distances."
    )
    suboptimality: float | None = Field(default=None, description="sum_of_costs / lower_bound.")
    planning_time_ms: float = Field(description="Time in the planner process, ms.")
    first_solution_ms: float | None = Field(
        default=None, description="When the first solution was found (lacam), ms."
    )
    expanded: int | None = Field(
        default=None,
        description="Search nodes created (lacam: configurations; cbs, "
        "prioritized: space-time A* expansions).",
    )
    iterations: int | None = Field(
        default=None,
        description="lacam: high-level iterations; pibt: steps; prioritized: "
        "orders tried; cbs: constraint-tree nodes.",
    )
    seed: int | None = None
    params: dict[str, Any] = Field(description="Effective params, after defaults.")
    reservations: list[MapfReservationModel] | None = None
    warnings: list[str] = Field(default_factory=list)
    message: str = ""
