"""Map wire models: an occupancy grid or a polygon workspace, discriminated on ``kind``.

These models check shape and bounds only; the map's meaning (equal row lengths, known
characters, valid polygons) is checked by ``planners`` when the problem is built, so each rule
lives once and names the offending row or polygon by index.
"""

from __future__ import annotations

from typing import Annotated, Literal, Self

from pydantic import Field, model_validator

from schemas.common import Coordinate, Point, RequestModel, StrictInt

MAX_ROWS = 65_536
MAX_ROW_LENGTH = 65_536
MAX_POLYGONS = 100_000
MAX_VERTICES = 100_000

Row = Annotated[str, Field(max_length=MAX_ROW_LENGTH)]
CellRow = Annotated[list[StrictInt], Field(max_length=MAX_ROW_LENGTH)]
Polygon = Annotated[
    list[Point],
    Field(max_length=MAX_VERTICES, description="Vertices [[x, y], ...], open or closed ring."),
]


class GridMap(RequestModel):
    """An occupancy grid, top row first (as drawn, as in Moving AI ``.map`` files)."""

    kind: Literal["grid"] = "grid"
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

    kind: Literal["polygons"] = "polygons"
    bounds: tuple[Coordinate, Coordinate, Coordinate, Coordinate] = Field(
        description="Workspace rectangle [xmin, ymin, xmax, ymax] in metres."
    )
    obstacles: list[Polygon] = Field(
        default_factory=list, max_length=MAX_POLYGONS, description="Obstacle polygons."
    )


Map = Annotated[GridMap | PolygonMap, Field(discriminator="kind")]
