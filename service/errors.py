"""RFC 9457 problem details: the one place errors become HTTP responses.

Every error the API returns is ``application/problem+json`` with ``type``, ``title``,
``status``, ``detail``, a stable ``code`` clients branch on (DESIGN.md, "Errors"), optional
``errors[]`` (one entry per bad field, with a dotted ``field`` and an RFC 6901 ``pointer``) and
extension members (e.g. the partial trajectory of a ``LOCAL_MINIMUM``). Never a traceback.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from planners.mapf.registry import MAPF_REGISTRY
from planners.problem import InvalidInput, Status
from planners.registry import REGISTRY
from schemas.maps import MAP_KINDS

log = logging.getLogger("service.errors")

PROBLEM_JSON = "application/problem+json"
TYPE_BASE = "https://pathplanner.dev/problems/"

# Planner outcomes that are not a success, as answered by POST /v1/plan (a failed job otherwise).
STATUS_PROBLEMS: dict[Status, tuple[int, str]] = {
    Status.NO_VALID_PATH: (422, "No valid path"),
    Status.TIMEOUT: (422, "Planning timed out"),
    Status.LOCAL_MINIMUM: (422, "Stuck in a local minimum"),
    Status.CANCELLED: (409, "Planning was cancelled"),
    Status.START_OUTSIDE_MAP: (422, "Start outside the map"),
    Status.GOAL_OUTSIDE_MAP: (422, "Goal outside the map"),
    Status.START_OCCUPIED: (422, "Start in an obstacle"),
    Status.GOAL_OCCUPIED: (422, "Goal in an obstacle"),
}

# InvalidInput codes (planners) → title; all are 422.
INVALID_INPUT_TITLES: dict[str, str] = {
    "VALIDATION_ERROR": "Invalid request",
    "LIMIT_EXCEEDED": "Request exceeds a service limit",
    "INVALID_PLANNER": "Unknown algorithm",
}

HTTP_CODES: dict[int, tuple[str, str]] = {
    400: ("BAD_REQUEST", "Bad request"),
    404: ("NOT_FOUND", "Not found"),
    405: ("METHOD_NOT_ALLOWED", "Method not allowed"),
    406: ("NOT_ACCEPTABLE", "Not acceptable"),
    413: ("CONTENT_TOO_LARGE", "Content too large"),
    415: ("UNSUPPORTED_MEDIA_TYPE", "Unsupported media type"),
    500: ("INTERNAL", "Internal server error"),
    503: ("UNAVAILABLE", "Service unavailable"),
}


class ProblemError(Exception):
    """An error answered as one problem+json document."""

    def __init__(
        self,
        status: int,
        code: str,
        title: str,
        detail: str = "",
        errors: Sequence[Mapping[str, Any]] | None = None,
        extra: Mapping[str, Any] | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__(detail or title)
        self.status = status
        self.code = code
        self.title = title
        self.detail = detail
        self.errors = [dict(e) for e in errors] if errors else None
        self.extra = dict(extra) if extra else {}
        self.headers = dict(headers) if headers else {}

    def body(self, instance: str | None = None) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "type": TYPE_BASE + self.code.lower().replace("_", "-"),
            "title": self.title,
            "status": self.status,
            "detail": self.detail or self.title,
            "code": self.code,
        }
        if instance:
            doc["instance"] = instance
        if self.errors:
            doc["errors"] = self.errors
        for key, value in self.extra.items():
            doc.setdefault(key, value)
        return doc

    def response(self, instance: str | None = None) -> Response:
        return Response(
            json.dumps(self.body(instance), allow_nan=False),
            status_code=self.status,
            headers=self.headers,
            media_type=PROBLEM_JSON,
        )


def field_error(field: str, message: str, kind: str) -> dict[str, str]:
    """One ``errors[]`` entry: dotted field path, JSON pointer, message and error type."""
    pointer = "#/" + "/".join(field.split(".")) if field else "#"
    return {"field": field, "pointer": pointer, "message": message, "type": kind}


def from_invalid_input(exc: InvalidInput) -> ProblemError:
    code = exc.code if exc.code in INVALID_INPUT_TITLES else "VALIDATION_ERROR"
    errors = [field_error(exc.field, str(exc), code.lower())] if exc.field else None
    return ProblemError(422, code, INVALID_INPUT_TITLES[code], str(exc), errors=errors)


_STATUS_FIELDS = {
    Status.START_OUTSIDE_MAP: "start",
    Status.START_OCCUPIED: "start",
    Status.GOAL_OUTSIDE_MAP: "goal",
    Status.GOAL_OCCUPIED: "goal",
}


def from_status(
    status: Status, detail: str = "", extra: Mapping[str, Any] | None = None
) -> ProblemError:
    """The problem of a planner status that is not a success."""
    http, title = STATUS_PROBLEMS.get(status, (422, status.value))
    detail = detail or title
    field = _STATUS_FIELDS.get(status)
    errors = [field_error(field, detail, status.value.lower())] if field else None
    return ProblemError(http, status.value, title, detail, errors=errors, extra=extra)


# -- pydantic validation errors ------------------------------------------------------------
_TAGS_AFTER = {"map": frozenset(MAP_KINDS) | {"ref"}}


def _field_path(loc: Sequence[int | str]) -> list[str]:
    """Request-relative path of a pydantic error, without ``body`` and union tags."""
    parts = [str(p) for p in loc]
    if parts and parts[0] == "body":
        parts = parts[1:]
    if parts and (parts[0] in REGISTRY or parts[0] in MAPF_REGISTRY):  # algorithm union tag
        parts = parts[1:]
    out: list[str] = []
    for part in parts:
        if out and part in _TAGS_AFTER.get(out[-1], ()):
            continue
        out.append(part)
    return out


def from_validation_errors(raw: Sequence[Any]) -> ProblemError:
    """Map pydantic/FastAPI errors to INVALID_PLANNER, LIMIT_EXCEEDED or VALIDATION_ERROR."""
    errors: list[dict[str, str]] = []
    code = "VALIDATION_ERROR"
    for err in raw:
        kind = str(err.get("type", "value_error"))
        loc = err.get("loc", ())
        message = str(err.get("msg", "Invalid value."))
        ctx = err.get("ctx") or {}
        if kind == "json_invalid":
            error = ctx.get("error", "decode error")
            where = f" at character {loc[1]}" if len(loc) > 1 else ""  # FastAPI's json.loads
            message = f"Request body is not valid JSON: {error}{where}."
            errors.append(field_error("", message, kind))
            continue
        path = _field_path(loc)
        if kind.startswith("union_tag") and ctx.get("discriminator") == "'algorithm'":
            tag = ctx.get("tag")
            if kind == "union_tag_invalid":
                code = "INVALID_PLANNER"
                name = tag if len(str(tag)) <= 80 else f"{str(tag)[:77]}..."
                message = f"Unknown algorithm {name!r}; available: {sorted(REGISTRY)}."
            else:
                message = f"Field required; one of {sorted(REGISTRY)}."
            errors.append(field_error("algorithm", message, kind))
            continue
        elif kind == "mapf_algorithm" and not isinstance(err.get("input"), dict):
            message = "The request body must be a JSON object."
            errors.append(field_error("", message, "model_type"))
            continue
        elif kind == "mapf_algorithm":  # schemas.mapf's discriminator: an unknown solver
            code = "INVALID_PLANNER"
            body = err.get("input")
            tag = body.get("algorithm") if isinstance(body, dict) else None
            name = tag if len(str(tag)) <= 80 else f"{str(tag)[:77]}..."
            message = f"Unknown MAPF algorithm {name!r}; available: {list(MAPF_REGISTRY)}."
            errors.append(field_error("algorithm", message, kind))
            continue
        elif kind == "literal_error" and path == ["algorithm"]:
            code = "INVALID_PLANNER"
        elif kind == "map_kind":  # schemas.maps' discriminator: the map's kind is wrong
            if isinstance(err.get("input"), dict):
                path = [*path, "kind"]
            else:
                message = 'Input should be a map object (with its "kind") or {"id": ...}.'
                kind = "model_type"
        elif kind == "union_tag_invalid" or kind == "union_tag_not_found":
            discriminator = str(ctx.get("discriminator", "")).strip("'")
            path = [*path, discriminator] if discriminator else path
        elif kind == "too_long" and code == "VALIDATION_ERROR" and ctx.get("field_type") != "Tuple":
            # a list over its size bound is a limit; a point with 3 coordinates is just wrong
            code = "LIMIT_EXCEEDED"
        if not path and kind == "missing":
            message = "A JSON request body is required."
        elif not path and isinstance(err.get("input"), bytes | bytearray):
            message = "The request body must be JSON sent with Content-Type: application/json."
        elif path and "input" in err and kind != "missing" and not isinstance(err["input"], dict):
            value = _short(err["input"])
            if value is not None:
                message = f"{message} (got {value})"
        errors.append(field_error(".".join(path), message, kind))
    first = errors[0] if errors else field_error("", "Invalid request.", "value_error")
    where = f"'{first['field']}': " if first["field"] else ""
    detail = f"{where}{first['message']}"
    if len(errors) > 1:
        detail += f" (and {len(errors) - 1} more)"
    return ProblemError(422, code, INVALID_INPUT_TITLES[code], detail, errors=errors)


def _short(value: Any) -> str | None:
    """A short rendering of a bad input value, or None when it is a large structure."""
    if isinstance(value, dict | list | tuple) and len(value) > 4:
        return None
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


# -- handlers ------------------------------------------------------------------------------
def http_problem(status: int, detail: str = "") -> ProblemError:
    code, title = HTTP_CODES.get(status, (f"HTTP_{status}", "HTTP error"))
    return ProblemError(status, code, title, detail or title)


async def _problem_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ProblemError)
    return exc.response(request.url.path)


async def _validation_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    return from_validation_errors(exc.errors()).response(request.url.path)


async def _invalid_input_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, InvalidInput)
    return from_invalid_input(exc).response(request.url.path)


async def _http_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    detail = exc.detail if isinstance(exc.detail, str) else ""
    if exc.status_code == 404 and detail == "Not Found":
        detail = f"No resource at {request.method} {request.url.path}."
    problem = http_problem(exc.status_code, detail)
    problem.headers.update(exc.headers or {})
    if exc.status_code == 405:  # every method of every route on this path, not the first's
        problem.headers["Allow"] = ", ".join(allowed_methods(request))
    return problem.response(request.url.path)


def allowed_methods(request: Request) -> list[str]:
    """Every method the published API has on this path (OpenAPI paths, templates matched)."""
    methods: set[str] = set()
    path = request.url.path
    for template, operations in request.app.openapi().get("paths", {}).items():
        pattern = "^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(pattern, path):
            methods.update(m.upper() for m in operations if m in _HTTP_METHODS)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


_HTTP_METHODS = frozenset({"get", "put", "post", "delete", "patch", "options", "head"})


def install(app: FastAPI) -> None:
    """Register the problem+json handlers on ``app``."""
    app.add_exception_handler(ProblemError, _problem_handler)
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(InvalidInput, _invalid_input_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)
