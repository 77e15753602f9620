"""The map registry (``/v1/maps``): normalisation, content-digest ids, and resolving
``{"id": ...}`` wherever a map goes.

Normalisation: a map's content becomes the planners' environment (``service.convert.map_env``:
every kind is validated and parsed there) and is written back in one canonical form – a grid as
``rows`` of ``.``/``@`` with float ``resolution`` and ``origin``; a polygon map with its
``bounds`` and every obstacle ring in GEOS normal form (closing vertex dropped), the obstacles
sorted. The id is the SHA-256 of that form's canonical JSON (first 32 hex digits), so the same
cells (``rows``, ``cells``, ``movingai``, ``occupancy_grid``, ``ros_map``) or the same polygons
(any ring start, orientation or order) always get the same id, and the normalised map
re-registers to itself.

Ownership: a map belongs to the API key that registered it (``owner``, the key's name; None
for the open service). Every registry call takes the request's owner, and another key's map
is 404 ``MAP_NOT_FOUND`` exactly like an unknown one – for reading, listing, deleting and for
``{"id": ...}`` in any request. Two keys registering the same content each get their own
entry under the same id (the content digest: knowing it means knowing the map already).

Resolving: ``MapRegistry.resolve`` answers a ``RegisteredMap`` (404 ``MAP_NOT_FOUND`` if
unknown) from a small in-process cache (by owner and id) in front of the store; its
``source`` is what a worker gets on a cache miss (``service.worker``, by id: content-addressed).
"""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
import shapely

from planners.grid import GridEnv
from planners.polygons import PolygonEnv
from planners.problem import InvalidInput
from schemas.maps import MapRef, MapSource
from service.convert import check_map_limits, map_env
from service.errors import ProblemError
from service.settings import Settings
from service.store import MapLimitReached, MapRecord, MapStore

ID_HEX = 32
OFF_LOOP_BYTES = 256 * 1024  # maps bigger than this (normalised) are (de)serialised in a thread


@dataclass(frozen=True)
class RegisteredMap:
    id: str
    kind: str
    source: dict[str, Any]  # the normalised map
    record: MapRecord


def not_found(map_id: str) -> ProblemError:
    shown = map_id if len(map_id) <= 64 else f"{map_id[:64]}..."
    return ProblemError(
        404,
        "MAP_NOT_FOUND",
        "Map not found",
        f"No registered map {shown!r}: unknown or deleted (register it with POST /v1/maps).",
    )


def normalised(env: GridEnv | PolygonEnv) -> dict[str, Any]:
    """The canonical form of a map's environment (see the module docstring)."""
    if isinstance(env, GridEnv):
        h, w = env.shape
        chars = np.where(env.blocked, ord("@"), ord(".")).astype(np.uint8).tobytes().decode()
        return {
            "kind": "grid",
            "resolution": float(env.resolution),
            "origin": [float(env.origin[0]), float(env.origin[1])],
            "rows": [chars[i * w : (i + 1) * w] for i in range(h)],
        }
    rings = []
    for polygon in shapely.normalize(np.array(env.obstacles, dtype=object)):
        coords = shapely.get_coordinates(polygon.exterior)[:-1]
        rings.append([[float(x), float(y)] for x, y in coords])
    rings.sort()
    return {
        "kind": "polygons",
        "bounds": [float(v) for v in env.boundary.bounds],
        "obstacles": rings,
    }


def canonical_json(doc: dict[str, Any]) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


def digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:ID_HEX]


def summary_of(doc: dict[str, Any]) -> dict[str, Any]:
    if doc["kind"] == "grid":
        rows = doc["rows"]
        return {
            "width": len(rows[0]),
            "height": len(rows),
            "resolution": doc["resolution"],
            "origin": doc["origin"],
        }
    return {"bounds": doc["bounds"], "obstacles": len(doc["obstacles"])}


def record_of(
    source: MapSource, settings: Settings, owner: str | None = None
) -> tuple[MapRecord, dict[str, Any]]:
    """Validate, normalise and digest a map's content (CPU-bound: big maps go to a thread)."""
    check_map_limits(source, settings, where="")
    try:
        doc = normalised(map_env(source, max_grid_cells=settings.max_grid_cells))
    except InvalidInput as exc:  # the body is the map: its fields are not under "map."
        raise InvalidInput(str(exc), code=exc.code, field=exc.field.removeprefix("map.")) from None
    text = canonical_json(doc)
    record = MapRecord(
        id=digest(text),
        kind=doc["kind"],
        summary=summary_of(doc),
        text=text,
        bytes=len(text.encode()),
        owner=owner,
    )
    return record, doc


def wire_summary(record: MapRecord) -> dict[str, Any]:
    """``{id, kind, width, height | bounds, bytes, created_at}`` (what POST and GET list say)."""
    return {
        "id": record.id,
        "kind": record.kind,
        **record.summary,
        "bytes": record.bytes,
        "created_at": datetime.fromtimestamp(record.created_at, UTC).isoformat(),
    }


def etag(map_id: str) -> str:
    return f'"{map_id}"'  # strong: a map id names one exact content, forever


CacheKey = tuple[str, str]  # (owner or "", map id)


def _cache_key(owner: str | None, map_id: str) -> CacheKey:
    return ("" if owner is None else owner, map_id)


class MapRegistry:
    """Registered maps: the store, with the most recently used ones parsed in memory."""

    def __init__(self, store: MapStore, settings: Settings) -> None:
        self.store = store
        self.settings = settings
        self.budget = settings.map_cache_bytes
        self._cache: OrderedDict[CacheKey, RegisteredMap] = OrderedDict()
        self._used = 0

    def _keep(self, registered: RegisteredMap) -> RegisteredMap:
        key = _cache_key(registered.record.owner, registered.id)
        known = self._cache.get(key)
        if known is not None:
            return known
        if registered.record.bytes <= self.budget:
            self._cache[key] = registered
            self._used += registered.record.bytes
            while self._used > self.budget:
                _, old = self._cache.popitem(last=False)
                self._used -= old.record.bytes
        return registered

    def forget(self, map_id: str, owner: str | None = None) -> None:
        old = self._cache.pop(_cache_key(owner, map_id), None)
        if old is not None:
            self._used -= old.record.bytes

    async def register(
        self, source: MapSource, *, big: bool, owner: str | None = None
    ) -> tuple[RegisteredMap, bool]:
        """(the map, created) for a map's content under ``owner``; 422 if invalid or over a
        limit."""
        if big:
            record, doc = await asyncio.to_thread(record_of, source, self.settings, owner)
        else:
            record, doc = record_of(source, self.settings, owner)
        try:  # always the store: another replica may have deleted what this one remembers
            stored, created = await self.store.put_map(record, max_maps=self.settings.max_maps)
        except MapLimitReached:
            whose = "This key holds" if owner is not None else "The registry holds"
            raise ProblemError(
                422,
                "LIMIT_EXCEEDED",
                "Request exceeds a service limit",
                f"{whose} {self.settings.max_maps} maps, its limit "
                "(PLANNER_MAX_MAPS); delete some with DELETE /v1/maps/{id}.",
            ) from None
        return self._keep(RegisteredMap(stored.id, stored.kind, doc, stored)), created

    async def resolve(self, map_id: str, owner: str | None = None) -> RegisteredMap:
        """``owner``'s registered map ``map_id``; 404 ``MAP_NOT_FOUND`` if unknown (or
        another key's)."""
        key = _cache_key(owner, map_id)
        known = self._cache.get(key)
        if known is not None:
            self._cache.move_to_end(key)
            return known
        record = None if len(map_id) > 128 else await self.store.get_map(map_id, owner)
        if record is None:
            raise not_found(map_id)
        if record.bytes > OFF_LOOP_BYTES:
            doc = await asyncio.to_thread(json.loads, record.text)
        else:
            doc = json.loads(record.text)
        return self._keep(RegisteredMap(record.id, record.kind, doc, record))

    async def record(self, map_id: str, owner: str | None = None) -> MapRecord:
        """The stored record (``GET /v1/maps/{id}`` asks the store, not the cache)."""
        record = None if len(map_id) > 128 else await self.store.get_map(map_id, owner)
        if record is None:
            raise not_found(map_id)
        return record

    async def delete(self, map_id: str, owner: str | None = None) -> None:
        """Forget ``owner``'s map; 409 ``MAP_IN_USE`` while a queued or running job of that
        key names it."""
        outcome = "missing" if len(map_id) > 128 else await self.store.delete_map(map_id, owner)
        if outcome == "in_use":
            raise ProblemError(
                409,
                "MAP_IN_USE",
                "Map in use",
                f"Map {map_id!r} is used by a queued or running job; cancel or wait for it.",
            )
        self.forget(map_id, owner)
        if outcome == "missing":
            raise not_found(map_id)


async def resolve_map(app_state: Any, m: object, owner: str | None = None) -> RegisteredMap | None:
    """The registered map a request names by ``{"id": ...}`` (``owner``'s: another key's is
    404), else None (an inline map)."""
    if not isinstance(m, MapRef):
        return None
    registry: MapRegistry = app_state.maps
    return await registry.resolve(m.id, owner)
