"""``POST /v1/mapf``: conflict-free plans for many robots at once, now."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic_core import to_json
from starlette.responses import Response

from schemas.mapf import MapfResultModel, mapf_request_adapter
from schemas.problems import ProblemDetails
from service.edge import owner_of
from service.mapf import mapf_now
from service.planning import read_mapf_request, until_disconnect

router = APIRouter(prefix="/v1", tags=["planning"])

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ProblemDetails, "description": "Request body over the byte limit."},
    422: {
        "model": ProblemDetails,
        "description": "Invalid request (a robot's start or goal off the map, blocked or "
        "shared: START_/GOAL_ codes naming agents.<i>), a limit exceeded, or no plan "
        "(NO_VALID_PATH, TIMEOUT, LOCAL_MINIMUM).",
    },
    503: {"model": ProblemDetails, "description": "The worker died (WORKER_LOST); retry."},
}

MAPF_BODY_SCHEMA = mapf_request_adapter.json_schema(ref_template="#/components/schemas/{model}")
MAPF_BODY = {
    "requestBody": {
        "required": True,
        "content": {"application/json": {"schema": MAPF_BODY_SCHEMA}},
    }
}


@router.post(
    "/mapf",
    response_model=MapfResultModel,
    responses=ERRORS,
    summary="Plan many robots at once",
    operation_id="planMapf",
    openapi_extra=MAPF_BODY,
)
async def mapf(request: Request) -> Response:
    """Conflict-free paths for every robot, re-checked before they are returned (hard cap)."""
    body = await read_mapf_request(request)
    owner = owner_of(request.scope)  # a map {"id": ...} must be this key's
    wire = await until_disconnect(mapf_now(request.app.state, body, owner), request.receive)
    if wire is None:  # the client hung up: its solver is cancelled, nobody to answer
        return Response(status_code=499)
    return Response(to_json(wire, inf_nan_mode="null"), media_type="application/json")
