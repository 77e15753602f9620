"""Map wire models: an occupancy grid, a polygon workspace, the fleet formats
(``occupancy_grid``, ``ros_map``, ``movingai``), discriminated on ``kind``, or ``{"id": ...}`` of a
registered map (``POST /v1/maps``).

These models check shape and bounds only; the map's meaning (equal row lengths, known
characters, valid polygons) is checked by ``planners`` when the problem is built, so each rule
lives once and names the offending row or polygon by index.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

from schemas.common import Coordinate, Point, RequestModel, StrictInt

MAX_ROWS = 65_536
MAX_ROW_LENGTH = 65_536
MAX_POLYGONS = 100_000
MAX_VERTICES = 100_000
MAX_OCCUPANCY_VALUES = 16_777_216  # the schema's bound; PLANNER_MAX_GRID_CELLS is the real one
MAX_TEXT = 64 * 1024 * 1024  # characters of an inline .map text or base64 image (body limit first)
MAX_YAML = 64 * 1024
MAP_ID_MAX = 128

Row = Annotated[str, Field(max_length=MAX_ROW_LENGTH)]
CellRow = Annotated[list[StrictInt], Field(max_length=MAX_ROW_LENGTH)]
Polygon = Annotated[
    list[Point],
    Field(max_length=MAX_VERTICES, description="Vertices [[x, y], ...], open or closed ring."),
]


def _one_of_encodings(schema: dict[str, Any]) -> None:
    """The published grid schema: exactly one of ``rows`` / ``cells``, each an array (null is
    accepted as absent, but not advertised)."""
    schema["oneOf"] = [{"required": ["rows"]}, {"required": ["cells"]}]
    for name in ("rows", "cells"):
        prop = schema.get("properties", {}).get(name, {})
        options = [o for o in prop.pop("anyOf", []) if o.get("type") != "null"]
        if len(options) == 1:
            prop.update(options[0])
        prop.pop("default", None)


class GridMap(RequestModel):
    """An occupancy grid, top row first (as drawn, as in Moving AI ``.map`` files)."""

    kind: Literal["grid"] = Field(description="Map kind (the discriminator; required).")
    resolution: float = Field(
        default=1.0, strict=True, gt=0, le=1e6, description="Cell edge length in metres."
    )
    origin: Point = Field((0.0, 0.0), description="World position of the grid's bottom-left.")
    rows: list[Row] | None = Field(
        default=None,
        max_length=MAX_ROWS,
        description="Rows of Moving AI characters: '.' 'G' free; '@' 'O' 'T' 'W' '#' blocked.",
    )
    cells: list[CellRow] | None = Field(
        default=None, max_length=MAX_ROWS, description="Rows of 0 (free) / 1 (blocked) cells."
    )

    model_config = ConfigDict(json_schema_extra=lambda schema, cls: _one_of_encodings(schema))

    @model_validator(mode="before")
    @classmethod
    def _null_is_absent(cls, data: Any) -> Any:
        """``"cells": null`` reads as an absent ``cells`` (stored requests and model dumps
        carry it); the schema shows the two encodings as ``oneOf`` without null."""
        if isinstance(data, dict) and (data.get("rows", 0) is None or data.get("cells", 0) is None):
            data = {k: v for k, v in data.items() if not (k in ("rows", "cells") and v is None)}
        return data

    @model_validator(mode="after")
    def _one_encoding(self) -> Self:
        if (self.rows is None) == (self.cells is None):
            raise ValueError("give exactly one of 'rows' or 'cells'")
        return self

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) as given (the first row's length)."""
        grid: list[str] | list[list[int]] = self.rows if self.rows is not None else self.cells or []
        return len(grid), len(grid[0]) if grid else 0


class PolygonMap(RequestModel):
    """A rectangular workspace with polygon obstacles; free space = bounds − obstacles."""

    kind: Literal["polygons"] = Field(description="Map kind (the discriminator; required).")
    bounds: tuple[Coordinate, Coordinate, Coordinate, Coordinate] = Field(
        description="Workspace rectangle [xmin, ymin, xmax, ymax] in metres."
    )
    obstacles: list[Polygon] = Field(
        default_factory=list, max_length=MAX_POLYGONS, description="Obstacle polygons."
    )


Threshold = Annotated[
    int,
    Field(
        strict=True,
        ge=1,
        le=100,
        description="A cell with occupancy >= this (0-100) is blocked.",
    ),
]
Unknown = Annotated[
    Literal["blocked", "free"],
    Field(description="How unknown cells (-1, or between the ROS thresholds) are planned."),
]
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]


class Vector3(RequestModel):
    x: Coordinate = 0.0
    y: Coordinate = 0.0
    z: Coordinate = 0.0


class Quaternion(RequestModel):
    x: Number = 0.0
    y: Number = 0.0
    z: Number = 0.0
    w: Number = 1.0


class Pose(RequestModel):
    """``geometry_msgs/Pose``: only an unrotated one (yaw 0) is accepted as a map origin."""

    position: Vector3 = Field(default_factory=Vector3)
    orientation: Quaternion = Field(default_factory=Quaternion)


class OccupancyGridInfo(RequestModel):
    """``nav_msgs/MapMetaData``."""

    resolution: float = Field(strict=True, gt=0, le=1e6, description="Cell edge (m).")
    width: int = Field(strict=True, ge=1, le=MAX_ROW_LENGTH, description="Cells per row.")
    height: int = Field(strict=True, ge=1, le=MAX_ROWS, description="Rows.")
    origin: Pose = Field(default_factory=Pose, description="Pose of the bottom-left cell's corner.")
    map_load_time: Annotated[dict[str, Any], Field(max_length=4)] | None = None


class OccupancyGridMap(RequestModel):
    """``nav_msgs/OccupancyGrid`` as JSON: ``data`` row-major from the BOTTOM-left cell."""

    kind: Literal["occupancy_grid"]
    header: Annotated[dict[str, Any], Field(max_length=4)] | None = Field(
        default=None, description="std_msgs/Header (ignored)."
    )
    info: OccupancyGridInfo
    data: list[StrictInt] = Field(
        max_length=MAX_OCCUPANCY_VALUES,
        description="Occupancy per cell, -1 unknown or 0..100, row-major from the bottom-left.",
    )
    occupied_threshold: Threshold = 65
    unknown: Unknown = "blocked"


class RosMap(RequestModel):
    """A ``map_server`` map: its YAML text and the image it names, base64-encoded."""

    kind: Literal["ros_map"]
    yaml: str = Field(
        max_length=MAX_YAML,
        description="map.yaml: resolution, origin [x, y, yaw], negate, occupied_thresh, "
        "free_thresh, mode (trinary | scale); 'image' is ignored.",
    )
    image: str = Field(max_length=MAX_TEXT, description="The PGM or PNG image, base64.")
    occupied_threshold: Threshold = 65
    unknown: Unknown = "blocked"


class MovingAiMap(RequestModel):
    """A Moving AI ``.map`` file's text (first map row at the top)."""

    kind: Literal["movingai"]
    text: str = Field(max_length=MAX_TEXT, description="The .map file: header, then rows.")
    resolution: float = Field(
        default=1.0, strict=True, gt=0, le=1e6, description="Cell edge length in metres."
    )
    origin: Point = Field((0.0, 0.0), description="World position of the grid's bottom-left.")


class MapRef(RequestModel):
    """A registered map, by the id ``POST /v1/maps`` answered."""

    id: str = Field(min_length=1, max_length=MAP_ID_MAX, description="Map id (content digest).")


MAP_KINDS = ("grid", "polygons", "occupancy_grid", "ros_map", "movingai")


def _map_tag(value: Any) -> str | None:
    """The union member of a map: its ``kind``, or ``ref`` for ``{"id": ...}``."""
    if isinstance(value, dict):
        if "kind" in value:
            kind = value["kind"]
            return kind if isinstance(kind, str) else None
        return "ref" if "id" in value else None
    if isinstance(value, MapRef):
        return "ref"
    kind = getattr(value, "kind", None)
    return kind if isinstance(kind, str) else None


MapSource = Annotated[
    Annotated[GridMap, Tag("grid")]
    | Annotated[PolygonMap, Tag("polygons")]
    | Annotated[OccupancyGridMap, Tag("occupancy_grid")]
    | Annotated[RosMap, Tag("ros_map")]
    | Annotated[MovingAiMap, Tag("movingai")],
    Discriminator(
        _map_tag,
        custom_error_type="map_kind",
        custom_error_message=f"Unknown map kind; expected one of {list(MAP_KINDS)}.",
        custom_error_context={"discriminator": "'kind'"},
    ),
]
"""A map's content (what ``POST /v1/maps`` registers)."""

Map = Annotated[
    Annotated[GridMap, Tag("grid")]
    | Annotated[PolygonMap, Tag("polygons")]
    | Annotated[OccupancyGridMap, Tag("occupancy_grid")]
    | Annotated[RosMap, Tag("ros_map")]
    | Annotated[MovingAiMap, Tag("movingai")]
    | Annotated[MapRef, Tag("ref")],
    Discriminator(
        _map_tag,
        custom_error_type="map_kind",
        custom_error_message=f"Unknown map kind; expected one of {list(MAP_KINDS)} or "
        '{"id": ...} of a registered map.',
        custom_error_context={"discriminator": "'kind'"},
    ),
]
"""A map's content or a registered map's id."""


# -- the registry's answers ------------------------------------------------------------------
class MapInfo(BaseModel):
    """A registered map: ``POST /v1/maps`` answers it, ``GET /v1/maps`` lists it."""

    id: str = Field(description="Content digest of the normalised map; GET /v1/maps/{id}.")
    kind: Literal["grid", "polygons"] = Field(description="The normalised map's kind.")
    width: int | None = Field(None, description="Grid: cells per row.")
    height: int | None = Field(None, description="Grid: rows.")
    resolution: float | None = Field(None, description="Grid: cell edge (m).")
    origin: Point | None = Field(None, description="Grid: bottom-left corner (m).")
    bounds: tuple[float, float, float, float] | None = Field(
        None, description="Polygons: workspace [xmin, ymin, xmax, ymax]."
    )
    obstacles: int | None = Field(None, description="Polygons: obstacle count.")
    bytes: int = Field(description="Size of the normalised map's JSON.")
    created_at: datetime = Field(description="When it was first registered (UTC).")


class MapList(BaseModel):
    """One page of registered maps, newest first."""

    items: list[MapInfo]
    next_cursor: str | None = Field(
        None, description="Pass as ?cursor= to get the next (older) page; null on the last."
    )
