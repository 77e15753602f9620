"""``POST /v1/matrix``: shortest path lengths between many sources and targets, now."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic_core import to_json
from starlette.responses import Response

from schemas.matrix import MatrixResult, matrix_request_adapter
from schemas.problems import ProblemDetails
from service.edge import owner_of
from service.matrix import matrix_now
from service.planning import read_request

router = APIRouter(prefix="/v1", tags=["planning"])

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ProblemDetails, "description": "Request body over the byte limit."},
    422: {
        "model": ProblemDetails,
        "description": "Invalid request (a source or target off the map or in an obstacle: "
        "START_/GOAL_ codes naming sources.<i> / targets.<j>), a limit exceeded "
        "(LIMIT_EXCEEDED), or TIMEOUT.",
    },
    503: {"model": ProblemDetails, "description": "The worker died (WORKER_LOST); retry."},
}

MATRIX_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": matrix_request_adapter.json_schema(
                    ref_template="#/components/schemas/{model}"
                )
            }
        },
    }
}


@router.post(
    "/matrix",
    response_model=MatrixResult,
    responses=ERRORS,
    summary="Path lengths between many points",
    operation_id="costMatrix",
    openapi_extra=MATRIX_BODY,
)
async def matrix(request: Request) -> Response:
    """Exact shortest path lengths from every source to every target (null: no path)."""
    body = await read_request(request, matrix_request_adapter)
    wire = await matrix_now(request.app.state, body, owner_of(request.scope))
    return Response(to_json(wire, inf_nan_mode="null"), media_type="application/json")
