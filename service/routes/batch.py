"""``POST /v1/batch``: many start/goal items on one map, one preparation, per-item results."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request
from starlette.responses import Response

from schemas.batch import BatchResult, batch_request_adapter
from schemas.problems import ProblemDetails
from service.batch import run_batch
from service.edge import owner_of
from service.errors import PROBLEM_JSON
from service.planning import read_request

router = APIRouter(prefix="/v1", tags=["planning"])

BATCH_BODY_SCHEMA = batch_request_adapter.json_schema(ref_template="#/components/schemas/{model}")
_PROBLEM = {"model": ProblemDetails, "content": {PROBLEM_JSON: {}}}


@router.post(
    "/batch",
    response_model=BatchResult,
    summary="Plan many start/goal pairs on one map",
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": BATCH_BODY_SCHEMA}},
        }
    },
    responses={404: _PROBLEM, 413: _PROBLEM, 422: _PROBLEM, 503: _PROBLEM},
)
async def batch(request: Request) -> Response:
    """Plan every item (spread over the pool); an item's failure is its own ``problem``."""
    body = await read_request(request, batch_request_adapter)
    state: Any = request.app.state
    outcome = await run_batch(
        state,
        body,
        time_cap_s=state.settings.sync_time_limit_s,
        instance="/v1/batch",
        owner=owner_of(request.scope),  # a map {"id": ...} must be this key's
    )
    text = json.dumps(outcome.wire, separators=(",", ":"), allow_nan=False)
    return Response(text, media_type="application/json")
