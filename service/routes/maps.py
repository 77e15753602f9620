"""The map registry: register a map once, then plan on it by ``{"id": ...}``."""

from __future__ import annotations

import json
from typing import Annotated, Any, cast

from fastapi import APIRouter, Header, Path, Query, Request
from pydantic import TypeAdapter
from pydantic.json_schema import SkipJsonSchema
from starlette.responses import Response

from schemas.maps import MapInfo, MapList, MapSource
from schemas.problems import ProblemDetails
from service.edge import owner_of
from service.errors import PROBLEM_JSON
from service.maps import MapRegistry, etag, wire_summary
from service.planning import read_request

router = APIRouter(prefix="/v1/maps", tags=["maps"])

map_source_adapter: TypeAdapter[Any] = TypeAdapter(cast(Any, MapSource))
BIG_BODY = 256 * 1024  # bodies bigger than this are normalised in a thread
_PROBLEM = {"model": ProblemDetails, "content": {PROBLEM_JSON: {}}}
MapId = Annotated[str, Path(description="Map id from POST /v1/maps.")]
REQUEST_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": map_source_adapter.json_schema(
                    ref_template="#/components/schemas/{model}"
                )
            }
        },
    }
}


def _registry(request: Request) -> MapRegistry:
    registry: MapRegistry = request.app.state.maps
    return registry


def _json(value: Any, status: int = 200, **headers: str) -> Response:
    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    return Response(text, status_code=status, headers=headers, media_type="application/json")


@router.post(
    "",
    status_code=201,
    response_model=MapInfo,
    summary="Register a map",
    openapi_extra=REQUEST_BODY,
    responses={
        200: {"model": MapInfo, "description": "Already registered (same normalised content)."},
        201: {"model": MapInfo, "description": "Registered; Location and a strong ETag."},
        413: _PROBLEM,
        422: _PROBLEM,
    },
)
async def register_map(request: Request) -> Response:
    """Store a map under its content digest: 201 when new, 200 when it was there already."""
    source = await read_request(request, map_source_adapter)
    big = int(request.headers.get("content-length") or 0) > BIG_BODY
    owner = owner_of(request.scope)  # the map is this key's (another key's ids are 404)
    registered, created = await _registry(request).register(source, big=big, owner=owner)
    return _json(
        wire_summary(registered.record),
        201 if created else 200,
        Location=f"/v1/maps/{registered.id}",
        ETag=etag(registered.id),
    )


@router.get("", response_model=MapList, summary="List registered maps, newest first")
async def list_maps(
    request: Request,
    limit: Annotated[int, Query(ge=1, le=500, description="Maps per page.")] = 50,
    cursor: Annotated[
        str | SkipJsonSchema[None],
        Query(pattern=r"^\d{1,18}$", description="next_cursor of the last page."),
    ] = None,
) -> Response:
    """One page of map summaries; follow ``next_cursor`` for more."""
    owner = owner_of(request.scope)  # this key's maps only
    page = await _registry(request).store.map_page(limit=limit, cursor=cursor, owner=owner)
    body = {"items": [wire_summary(r) for r in page.items], "next_cursor": page.next_cursor}
    return _json(body)


@router.get(
    "/{map_id}",
    summary="Get a registered map (normalised)",
    responses={
        200: {"description": "The normalised map (a grid or polygons map object)."},
        304: {"description": "If-None-Match matched the map's ETag."},
        404: _PROBLEM,
    },
)
async def get_map(
    request: Request,
    map_id: MapId,
    if_none_match: Annotated[str | SkipJsonSchema[None], Header(max_length=8192)] = None,
) -> Response:
    """The normalised map, which re-registers to the same id; ``If-None-Match`` → 304."""
    owner = owner_of(request.scope)  # another key's map is 404, like an unknown one
    record = await _registry(request).record(map_id, owner)
    tag = etag(record.id)
    # a key's map is its own: no shared cache may answer another client with it
    scope = (
        "max-age=31536000, immutable" if owner is None else "private, max-age=31536000, immutable"
    )
    headers = {"ETag": tag, "Cache-Control": scope}
    if if_none_match is not None:
        candidates = {t.strip().removeprefix("W/") for t in if_none_match.split(",")}
        if tag in candidates or "*" in candidates:
            return Response(status_code=304, headers=headers)
    return Response(record.text, headers=headers, media_type="application/json")


@router.delete(
    "/{map_id}",
    status_code=204,
    summary="Delete a registered map",
    responses={404: _PROBLEM, 409: {**_PROBLEM, "description": "MAP_IN_USE by a live job."}},
)
async def delete_map(request: Request, map_id: MapId) -> Response:
    """Forget the map (204); 409 ``MAP_IN_USE`` while a queued or running job uses it."""
    await _registry(request).delete(map_id, owner_of(request.scope))
    return Response(status_code=204)
