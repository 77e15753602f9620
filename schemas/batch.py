"""Batch requests: many start/goal items on one map with one planner (``POST /v1/batch``).

Nothing is declared twice: the batch's top-level fields are ``RequestBase``'s (map, algorithm,
params, robot_radius, time_limit_s, ...) without the per-item ones, and an item's fields
(``start``, ``goal``, ``goal_tolerance``, ``waypoints``) are ``RequestBase``'s own field
definitions, so an item plus its batch is exactly one plan request (``plan_request``).
"""

from __future__ import annotations

import typing
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, create_model

from planners.registry import REGISTRY
from schemas.common import RequestModel
from schemas.requests import RequestBase, params_model, request_model_for

ITEM_FIELDS = ("start", "goal", "goal_tolerance", "waypoints")
MAX_ITEMS = 100_000  # the schema's bound; PLANNER_MAX_BATCH_ITEMS is the service's
ITEM_ID_MAX = 128


def _fields(names: typing.Iterable[str]) -> dict[str, Any]:
    return {n: (RequestBase.model_fields[n].annotation, RequestBase.model_fields[n]) for n in names}


BatchItem: type[RequestModel] = create_model(
    "BatchItem",
    __base__=RequestModel,
    __doc__="One start/goal pair of a batch (with its own goal tolerance and via points).",
    id=(str, Field(min_length=1, max_length=ITEM_ID_MAX, description="Echoed in its result.")),
    **_fields(ITEM_FIELDS),
)

_BATCH_FIELDS = [n for n in RequestBase.model_fields if n not in (*ITEM_FIELDS, "algorithm")]


class BatchRequestBase(RequestModel):
    """Fields every batch has; the per-algorithm models add ``algorithm`` and ``params``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    if TYPE_CHECKING:
        map: Any
        params: Any
        time_limit_s: float | None
    algorithm: str
    items: list[Any]


def _batch_model(name: str) -> type[BatchRequestBase]:
    params = params_model(REGISTRY[name].params)
    fields: dict[str, Any] = _fields(
        n for n in _BATCH_FIELDS if n not in ("params", "time_limit_s")
    )
    fields["algorithm"] = (
        Literal[name],
        Field(description="Planner name (see GET /v1/algorithms)."),
    )
    fields["params"] = (params, Field(default_factory=params, description="Planner parameters."))
    fields["items"] = (
        list[BatchItem],  # type: ignore[valid-type]
        Field(min_length=1, max_length=MAX_ITEMS, description="The start/goal pairs."),
    )
    fields["time_limit_s"] = (
        float | None,
        Field(
            default=None,
            strict=True,
            gt=0,
            le=86_400,
            description="Deadline (s) of the whole batch; an item gets the time left when it "
            "starts. Omitted: the endpoint's cap.",
        ),
    )
    model: type[BatchRequestBase] = create_model(
        f"{''.join(p.capitalize() for p in name.split('_'))}BatchRequest",
        __base__=BatchRequestBase,
        __doc__=f"A batch for {name}: one map, many start/goal items.",
        **fields,
    )
    return model


BATCH_MODELS = {name: _batch_model(name) for name in REGISTRY}
if TYPE_CHECKING:
    BatchRequest = BatchRequestBase
else:
    BatchRequest = Annotated[
        typing.Union[tuple(BATCH_MODELS.values())],  # noqa: UP007
        Field(discriminator="algorithm"),
    ]
batch_request_adapter: TypeAdapter[BatchRequestBase] = TypeAdapter(BatchRequest)


def parse_batch(data: Any) -> BatchRequestBase:
    """Validate a decoded JSON batch (raises pydantic.ValidationError)."""
    return batch_request_adapter.validate_python(data)


def plan_request(batch: BatchRequestBase, item: Any) -> RequestBase:
    """The plan request of one item: the batch's fields with the item's (already validated,
    so no re-validation of the map per item)."""
    fields = {n: getattr(batch, n) for n in _BATCH_FIELDS}
    fields.update({n: getattr(item, n) for n in ITEM_FIELDS})
    return request_model_for(batch.algorithm).model_construct(algorithm=batch.algorithm, **fields)


class BatchItemResult(BaseModel):
    """One item's outcome: the plan result's members (``status`` SOLVED) or ``problem``."""

    model_config = ConfigDict(extra="allow")

    id: str
    status: str = Field(description="SOLVED, or the planner status / error code of a failure.")
    problem: dict[str, Any] | None = Field(
        None, description="The item's problem details (RFC 9457), when it failed."
    )


class BatchResult(BaseModel):
    """Every item's outcome, in the order of ``items``."""

    results: list[BatchItemResult]
    solved: int = Field(description="Items with status SOLVED.")
    failed: int = Field(description="Items that failed (their own problem each).")
    wall_ms: float = Field(description="Wall time of the whole batch (ms).")
