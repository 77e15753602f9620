"""``POST /v1/plan``: plan now, answer the result."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic_core import to_json
from starlette.responses import Response
from starlette.routing import Route

from schemas.problems import ProblemDetails
from schemas.requests import plan_request_adapter
from schemas.results import PlanResultModel
from service.edge import owner_of
from service.planning import plan_now, read_plan_request, until_disconnect

router = APIRouter(prefix="/v1", tags=["planning"])

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ProblemDetails, "description": "Request body over the byte limit."},
    422: {
        "model": ProblemDetails,
        "description": "Invalid request, a limit exceeded, or the planner found no path "
        "(VALIDATION_ERROR, LIMIT_EXCEEDED, INVALID_PLANNER, START_/GOAL_ codes, "
        "NO_VALID_PATH, TIMEOUT, LOCAL_MINIMUM).",
    },
    503: {
        "model": ProblemDetails,
        "description": "Retry after the Retry-After seconds: the queue is full (QUEUE_FULL), no "
        "worker became free within the hard cap (OVERLOADED), or the worker died (WORKER_LOST).",
    },
}


# The body is parsed by ``read_plan_request`` (one pass, pydantic's JSON parser), so its schema
# is declared here; ``service.app`` moves the ``$defs`` into the OpenAPI components.
REQUEST_BODY_SCHEMA = plan_request_adapter.json_schema(ref_template="#/components/schemas/{model}")
REQUEST_BODY = {
    "requestBody": {
        "required": True,
        "content": {"application/json": {"schema": REQUEST_BODY_SCHEMA}},
    }
}


@router.post(
    "/plan",
    response_model=PlanResultModel,
    responses=ERRORS,
    summary="Plan a path now",
    operation_id="plan",
    openapi_extra=REQUEST_BODY,
)
async def plan(request: Request) -> Response:
    """Plan a path in the worker pool and answer the result (hard time cap)."""
    body = await read_plan_request(request)
    owner = owner_of(request.scope)
    wire = await until_disconnect(plan_now(request.app.state, body, owner), request.receive)
    if wire is None:  # the client hung up; its plan is cancelled
        return Response(status_code=499)
    return _json_response(wire)


def _json_response(wire: dict[str, Any]) -> Response:
    """Compact JSON by pydantic-core's encoder (about 4x faster than ``json.dumps`` on a
    result); ``wire`` is plain JSON data already (``jsonable``: NaN/Infinity are null)."""
    return Response(to_json(wire, inf_nan_mode="null"), media_type="application/json")


def raw_route() -> Route:
    """``POST /v1/plan`` as a plain Starlette route, put ahead of FastAPI's by ``service.app``.

    The same endpoint (``plan`` above, one implementation), without FastAPI's per-request
    dependency solving and exit stacks; errors go through the app's exception handlers as for
    every route. FastAPI's route stays registered for OpenAPI only (this one matches first); a
    wrong method on the path still answers 405 with the route's ``Allow``.
    """
    return Route("/v1/plan", plan, methods=["POST"], include_in_schema=False, name="plan_raw")
