"""Shared wire types: finite bounded numbers, points and the base config of request models."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

COORDINATE_BOUND = 1e9  # metres; any real site is far smaller

Coordinate = Annotated[float, Field(ge=-COORDINATE_BOUND, le=COORDINATE_BOUND)]
Point = Annotated[
    tuple[Coordinate, Coordinate], Field(description="A world point [x, y] in metres.")
]


class RequestModel(BaseModel):
    """Base of request models: unknown fields and NaN/Infinity are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)
