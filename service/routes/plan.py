"""``POST /v1/plan``: plan now, answer the result."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request
from starlette.responses import Response

from schemas.problems import ProblemDetails
from schemas.requests import PlanRequest
from schemas.results import PlanResultModel
from service.planning import plan_now

router = APIRouter(prefix="/v1", tags=["planning"])

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ProblemDetails, "description": "Request body over the byte limit."},
    422: {
        "model": ProblemDetails,
        "description": "Invalid request, a limit exceeded, or the planner found no path "
        "(VALIDATION_ERROR, LIMIT_EXCEEDED, INVALID_PLANNER, START_/GOAL_ codes, "
        "NO_VALID_PATH, TIMEOUT, LOCAL_MINIMUM).",
    },
    503: {"model": ProblemDetails, "description": "The worker died (WORKER_LOST); retry."},
}


@router.post(
    "/plan",
    response_model=PlanResultModel,
    responses=ERRORS,
    summary="Plan a path now",
)
async def plan(body: PlanRequest, request: Request) -> Response:
    """Plan a path in the worker pool and answer the result (hard time cap)."""
    wire = await plan_now(request.app.state, body)
    return Response(
        json.dumps(wire, allow_nan=False, separators=(",", ":")),
        media_type="application/json",
    )
