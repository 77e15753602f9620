"""Plan requests: one model per registered planner, discriminated on ``algorithm``.

Nothing here is written per planner. ``params_model`` turns a planner's params dataclass
(``planners.params`` declarations: default, bounds, choices, one-line doc) into a pydantic model,
and ``PlanRequest`` is the union of one request model per ``planners.registry.REGISTRY`` entry,
built when this module is imported. Defaults and bounds therefore live only in the dataclasses.
"""

from __future__ import annotations

import typing
from functools import cache
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BeforeValidator, ConfigDict, Field, TypeAdapter, create_model

from planners.params import specs
from planners.registry import REGISTRY
from schemas.common import Point, PointOrPose, RequestModel, exact_int
from schemas.maps import Map

SEED_MAX = 2**63 - 1
MAX_WAYPOINTS = 10_000  # shape bound; the service's PLANNER_MAX_WAYPOINTS is the real limit


class ParamsModel(RequestModel):
    """Base of the generated params models."""


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _annotation(cls: type, name: str, default: Any) -> Any:
    try:
        return typing.get_type_hints(cls)[name]
    except Exception:  # unresolvable annotation: fall back to the default's type
        return type(default)


@cache
def params_model(cls: type) -> type[ParamsModel]:
    """The pydantic model of a planner's params dataclass (cached per class)."""
    fields: dict[str, Any] = {}
    for name, (f, spec) in specs(cls).items():
        kind = _annotation(cls, name, f.default)
        if spec.choices is not None:
            kind = Literal[tuple(spec.choices)]
        bounds: dict[str, Any] = {
            key: value
            for key, value in (("ge", spec.ge), ("le", spec.le), ("gt", spec.gt), ("lt", spec.lt))
            if value is not None
        }
        if kind in (int, float, bool):  # strict: no "5" for 5, true for 1, 1.0 for an int
            bounds["strict"] = True
        fields[name] = (kind, Field(default=f.default, description=spec.doc, **bounds))
    lines = (cls.__doc__ or "").strip().splitlines()
    doc = lines[0] if lines and not lines[0].startswith(f"{cls.__name__}(") else None
    model: type[ParamsModel] = create_model(
        f"{cls.__name__}Model",
        __base__=ParamsModel,
        __doc__=doc or f"Parameters of {cls.__name__} (defaults and bounds from planners).",
        **fields,
    )
    return model


class RequestBase(RequestModel):
    """Fields every plan request has, whatever the algorithm."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    map: Map
    start: PointOrPose
    goal: PointOrPose
    algorithm: str
    params: ParamsModel
    robot_radius: float = Field(
        default=0.0, strict=True, ge=0, le=1e6, description="Robot radius in metres."
    )
    seed: int | None = Field(
        default=None,
        strict=True,
        ge=0,
        le=SEED_MAX,
        description="Random seed; echoed. Omitted: a fresh one.",
    )
    time_limit_s: float | None = Field(
        default=None,
        strict=True,
        gt=0,
        le=86_400,
        description="Cooperative deadline (s); omitted: the service's cap for this endpoint.",
    )
    compare_optimal: bool = Field(
        default=False,
        strict=True,
        description="Also report the optimal length for this map and the gap to it.",
    )
    connectivity: Annotated[Literal[4, 8], BeforeValidator(exact_int)] = Field(
        default=8, description="Grid moves: 4- or 8-connected."
    )
    allow_corner_cutting: bool = Field(
        default=False,
        strict=True,
        description="Allow diagonal steps past a blocked orthogonal neighbour.",
    )
    raster_resolution: float | None = Field(
        default=None,
        strict=True,
        gt=0,
        le=1e6,
        description="Cell size (m) when a polygon map meets a grid planner.",
    )
    refine: bool = Field(
        default=False,
        strict=True,
        description="Add the refine stage: string-pull the planner's path onto obstacle corners "
        "(never longer, same line of sight). Off by default so each planner's own result shows; "
        "astar + refine is a fast near-any-angle planner. compare_optimal then compares with "
        "the any-angle optimum.",
    )
    include_field: bool = Field(
        default=False,
        strict=True,
        description="Return the planner's potential field / environment matrix (fdt*).",
    )
    goal_tolerance: float = Field(
        default=0.0,
        strict=True,
        ge=0,
        le=1e6,
        description="Metres: an occupied or unreachable goal is replaced by the nearest "
        "reachable free point within this distance (goal_reached false).",
    )
    waypoints: list[Point] = Field(
        default_factory=list,
        max_length=MAX_WAYPOINTS,
        description="Via points [[x, y], ...] the path passes through in order (one leg each).",
    )
    output: list[Literal["nav_path", "vda5050"]] = Field(
        default_factory=list,
        max_length=2,
        description="Extra path forms: a nav_msgs/Path ('nav_path') and the nodes and edges "
        "of a VDA 5050 2.x order ('vda5050').",
    )
    pose_spacing: float | None = Field(
        default=None,
        strict=True,
        gt=0,
        le=1e6,
        description="Largest distance (m) between nav_path poses; default the map resolution.",
    )
    frame_id: str = Field(
        default="map",
        min_length=1,
        max_length=256,
        description="frame_id of nav_path and mapId of the vda5050 nodes.",
    )


def _request_model(name: str) -> type[RequestBase]:
    spec = REGISTRY[name]
    params = params_model(spec.params)
    doc = f"{name}: {spec.description}"
    tag: Any = Literal[name]
    model: type[RequestBase] = create_model(
        f"{_camel(name)}Request",
        __base__=RequestBase,
        __doc__=doc,
        algorithm=(tag, Field(description="Planner name (see GET /v1/algorithms).")),
        params=(params, Field(default_factory=params, description="Planner parameters.")),
    )
    return model


def _build_union() -> Any:
    REQUEST_MODELS.update((name, _request_model(name)) for name in REGISTRY)
    members = tuple(REQUEST_MODELS.values())
    if not members:
        return RequestBase
    if len(members) == 1:
        return members[0]
    return Annotated[typing.Union[members], Field(discriminator="algorithm")]  # noqa: UP007


REQUEST_MODELS: dict[str, type[RequestBase]] = {}

if TYPE_CHECKING:
    PlanRequest = RequestBase
else:
    PlanRequest = _build_union()

plan_request_adapter: TypeAdapter[RequestBase] = TypeAdapter(PlanRequest)


def parse_request(data: Any) -> RequestBase:
    """Validate a decoded JSON request (raises pydantic.ValidationError)."""
    return plan_request_adapter.validate_python(data)


def request_model_for(algorithm: str) -> type[RequestBase]:
    """The generated request model of one planner."""
    return REQUEST_MODELS[algorithm]
