"""RFC 9457 problem details, as documented in OpenAPI (``service.errors`` renders them)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class FieldError(BaseModel):
    """One bad input: where it is and what is wrong with it."""

    field: str = Field(description="Dotted path of the field, e.g. 'map.rows.3'.")
    pointer: str = Field(description="RFC 6901 JSON pointer into the request body.")
    message: str
    type: str = Field(description="Machine-readable error type.")


class ProblemDetails(BaseModel):
    """An error (``application/problem+json``); clients branch on ``code``."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="URI identifying the problem type.")
    title: str
    status: int = Field(description="HTTP status code.")
    detail: str
    code: str = Field(
        description="Stable error code: VALIDATION_ERROR, LIMIT_EXCEEDED, INVALID_PLANNER, "
        "START_OUTSIDE_MAP, GOAL_OUTSIDE_MAP, START_OCCUPIED, GOAL_OCCUPIED, NO_VALID_PATH, "
        "TIMEOUT, LOCAL_MINIMUM, QUEUE_FULL, OVERLOADED, NOT_FOUND, CONTENT_TOO_LARGE, "
        "UNSUPPORTED_MEDIA_TYPE, WORKER_LOST, UNAUTHENTICATED, RATE_LIMITED, REQUEST_TIMEOUT, "
        "METHOD_NOT_ALLOWED, INTERNAL."
    )
    instance: str | None = Field(default=None, description="The request path.")
    errors: list[FieldError] | None = None
