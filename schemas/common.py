"""Shared wire types: finite bounded numbers, points and the base config of request models.

Scalars are strict (``Field(strict=True)``): a JSON string, boolean or fractional number where
a number, integer or boolean belongs is a VALIDATION_ERROR instead of being coerced ("0.5" for
0.5, true for 1, 1.0 for an integer, "yes" for true). Integers are still accepted as floats.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field
from pydantic_core import PydanticCustomError

COORDINATE_BOUND = 1e9  # metres; any real site is far smaller

StrictInt = Annotated[int, Field(strict=True)]

Coordinate = Annotated[float, Field(strict=True, ge=-COORDINATE_BOUND, le=COORDINATE_BOUND)]
Point = Annotated[
    tuple[Coordinate, Coordinate], Field(description="A world point [x, y] in metres.")
]

PointOrPose = Annotated[
    tuple[Coordinate, ...],
    Field(
        min_length=2,
        max_length=3,
        description="A world point [x, y] in metres, optionally with a yaw [x, y, yaw] "
        "(radians, counter-clockwise from +x).",
    ),
]


def exact_int(value: Any) -> Any:
    """Before-validator of integer literals (``Literal[4, 8]``): no booleans, no 8.0."""
    if type(value) is not int:
        raise PydanticCustomError("int_type", "Input should be a valid integer")
    return value


class RequestModel(BaseModel):
    """Base of request models: unknown fields and NaN/Infinity are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)
