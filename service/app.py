"""The app factory: settings, middleware, problem+json handlers, routes and the lifespan.

The lifespan owns the service's resources (Starlette's lifespan pattern, no module globals):
it builds and starts the executor backend first (``app.state.backend``), registers its
readiness check, and closes everything in reverse order on shutdown.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import AsyncIterator
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute

from schemas import examples
from service import errors
from service.backends.local import LocalBackend
from service.compression import GunzipRequest
from service.edge import Edge
from service.errors import PROBLEM_JSON
from service.jobs import start_jobs
from service.metrics import Metrics
from service.metrics import router as metrics_router
from service.middleware import BodyBudget, BodyLimit, CatchAll
from service.routes import algorithms, batch, health, jobs, mapf, maps, matrix, plan, ui
from service.settings import Settings

log = logging.getLogger("service")

DESCRIPTION = (
    "Path planning for robot and AGV fleets: exact planners, ant colonies and fuzzy decision "
    "trees on occupancy grids and polygon maps. Every error is RFC 9457 problem+json with a "
    "stable `code`."
)


def make_backend(settings: Settings) -> Any:
    """The planning backend the settings choose (``PLANNER_BACKEND``); not started yet."""
    if settings.backend == "dask":
        from service.backends.dask import DaskBackend  # distributed only when used

        return DaskBackend(
            settings.workers, scheduler=settings.dask_scheduler, warm=settings.warm_up
        )
    return LocalBackend(settings.workers, start_method=settings.start_method, warm=settings.warm_up)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app; ``settings`` default to the ``PLANNER_*`` environment."""
    settings = settings or Settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with contextlib.AsyncExitStack() as stack:
            backend = make_backend(settings)
            stack.push_async_callback(backend.close)
            await backend.start()
            app.state.backend = backend
            app.state.ready_checks["pool"] = backend.healthy
            await start_jobs(app, stack)  # job store + manager on app.state (issue 6)
            log.info("planning pool ready: %d workers", settings.workers)
            yield

    app = FastAPI(
        title="Path planner",
        version="0.1.0",
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # served by service.routes.ui from vendored files (no CDN)
        redoc_url=None,
        generate_unique_id_function=operation_id,
    )
    app.state.settings = settings
    app.state.ready_checks = {}
    errors.install(app)
    app.include_router(plan.router)
    app.router.routes.insert(0, plan.raw_route())  # POST /v1/plan without FastAPI's costs
    app.include_router(mapf.router)
    app.include_router(matrix.router)
    app.include_router(algorithms.router)
    app.include_router(health.router)
    app.include_router(jobs.router)
    app.router.routes.insert(1, jobs.events_raw_route())  # SSE without FastAPI's stream tasks
    app.router.routes.insert(2, jobs.submit_raw_route())  # POST /v1/jobs without its dependencies
    app.include_router(maps.router)
    app.include_router(batch.router)
    app.include_router(ui.router)
    app.include_router(metrics_router)
    app.mount(ui.STATIC_URL, ui.static_files(), name="static")
    app.add_middleware(GunzipRequest, max_body_bytes=settings.max_body_bytes)  # gzip bodies
    # large bodies share a byte budget (bounded memory); over it they wait, then 503
    app.state.body_budget = budget = BodyBudget(settings.body_budget_bytes, settings.body_wait_s)
    app.add_middleware(
        BodyLimit,
        max_body_bytes=settings.max_body_bytes,
        body_timeout_s=settings.body_timeout_s,
        budget=budget,
    )
    origins = [o.strip() for o in settings.cors_origins.split(",") if o.strip()]
    if origins:  # none by default: browsers on other sites get no CORS headers at all
        app.add_middleware(
            CORSMiddleware,
            allow_origins=origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=[
                "Authorization",
                "X-API-Key",
                "Content-Type",
                "Idempotency-Key",
                "X-Request-ID",
                "If-None-Match",
                "Content-Encoding",
            ],
            expose_headers=["Location", "Retry-After", "X-Request-ID", "ETag"],
            max_age=600,
        )
    app.add_middleware(CatchAll)
    # outermost: request id, Host, API keys and rate limit, metrics, access log (issue 12)
    app.state.metrics = metrics = Metrics()
    metrics.live.app_state = app.state
    app.add_middleware(Edge, settings=settings, metrics=metrics)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def operation_id(route: APIRoute) -> str:
    """A route's operationId when its decorator gives none: its function name in camelCase
    (``list_maps`` -> ``listMaps``). The core routes name theirs explicitly, so renaming a
    function never changes a published id."""
    head, *rest = route.name.split("_")
    return head + "".join(part.capitalize() for part in rest)


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema, with error responses declared as ``application/problem+json``."""
    if app.openapi_schema is None:
        schema = get_openapi(
            title=app.title,
            version=app.version,
            description=app.description,
            routes=app.routes,
        )
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for path in schema.get("paths", {}).values():
            for operation in path.values():
                for content in operation.get("requestBody", {}).get("content", {}).values():
                    for name, definition in content.get("schema", {}).pop("$defs", {}).items():
                        components.setdefault(name, definition)
                for status, response in operation.get("responses", {}).items():
                    content = response.get("content", {})
                    if str(status)[0] in "45" and "application/json" in content:
                        content[PROBLEM_JSON] = content.pop("application/json")
        _add_examples(schema)
        _add_security(schema)
        app.openapi_schema = schema
    return app.openapi_schema


# operationId -> its request examples (a job takes either body)
_BY_ID = {"registered_map_astar": examples.REGISTERED_MAP_PLAN_EXAMPLE}
_BODY_EXAMPLES = {
    "plan": (examples.PLAN_REQUEST_EXAMPLES, _BY_ID),
    "planMapf": (examples.MAPF_REQUEST_EXAMPLES,),
    "createJob": (examples.PLAN_REQUEST_EXAMPLES, _BY_ID, examples.MAPF_REQUEST_EXAMPLES),
    "registerMap": (examples.MAP_EXAMPLES,),
    "costMatrix": (examples.MATRIX_REQUEST_EXAMPLES,),
}


def _add_examples(schema: dict[str, Any]) -> None:
    """Request and response examples (``schemas.examples``) on the operations they belong to."""
    for path in schema.get("paths", {}).values():
        for operation in path.values():
            op = operation.get("operationId")
            responses = operation.get("responses", {})
            if op in _BODY_EXAMPLES:
                body = operation.get("requestBody", {}).get("content", {}).get("application/json")
                if body is not None:
                    body["examples"] = examples.openapi_request_examples(*_BODY_EXAMPLES[op])
                problem = responses.get("422", {}).get("content", {}).get(PROBLEM_JSON)
                if problem is not None and op in ("plan", "createJob"):
                    problem["examples"] = {
                        "start_occupied": {
                            "summary": "Start inside an obstacle",
                            "value": examples.PROBLEM_EXAMPLE,
                        }
                    }
            answers = {"plan": ("200", examples.PLAN_RESULT_EXAMPLE)}
            answers["createJob"] = ("202", examples.JOB_EXAMPLE)
            if op in answers:
                status, value = answers[op]
                content = responses.get(status, {}).get("content", {}).get("application/json")
                if content is not None:
                    content["example"] = value


SECURITY_SCHEMES = {
    "bearerKey": {
        "type": "http",
        "scheme": "bearer",
        "description": "An API key as a bearer token (when PLANNER_API_KEYS is set).",
    },
    "headerKey": {"type": "apiKey", "in": "header", "name": "X-API-Key"},
}


# What BodyLimit, the gzip Inflater and the JSON readers answer for any operation with a body.
BODY_PROBLEMS = {
    "400": "BAD_REQUEST: the body sent with Content-Encoding: gzip is not valid gzip.",
    "408": "REQUEST_TIMEOUT: the client stopped sending the body (PLANNER_BODY_TIMEOUT_S).",
    "413": "CONTENT_TOO_LARGE: the (inflated) body is over PLANNER_MAX_BODY_BYTES.",
    "415": "UNSUPPORTED_MEDIA_TYPE: the body is not JSON (Content-Type application/json).",
    "503": "OVERLOADED: other large bodies hold the body budget (PLANNER_BODY_BUDGET_BYTES) "
    "longer than PLANNER_BODY_WAIT_S; retry after Retry-After seconds.",
}


def _add_security(schema: dict[str, Any]) -> None:
    """Every /v1 operation takes an API key, as a bearer token or an X-API-Key header; 401
    without one when keys are configured (a service without keys ignores them)."""
    schema.setdefault("components", {})["securitySchemes"] = SECURITY_SCHEMES
    unauthenticated = {
        "description": "UNAUTHENTICATED: no or an unknown API key (WWW-Authenticate says how).",
        "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/ProblemDetails"}}},
    }
    limited = {
        "description": "RATE_LIMITED: this key's request rate or its queued jobs are over "
        "the limit; retry after Retry-After seconds.",
        "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/ProblemDetails"}}},
    }
    problem = {"$ref": "#/components/schemas/ProblemDetails"}
    map_not_found = {
        "description": 'MAP_NOT_FOUND: the registered map {"id": ...} is unknown or deleted.',
        "content": {PROBLEM_JSON: {"schema": problem}},
    }
    for name, path in schema.get("paths", {}).items():
        for method, operation in path.items():
            for response in operation.get("responses", {}).values():
                for content in response.get("content", {}).values():
                    ref = content.get("schema", {}).get("$ref", "")
                    if ref.endswith("/HTTPValidationError"):  # every 422 is a problem
                        content["schema"] = problem
            if name.startswith("/v1") and method == "post":
                operation.setdefault("responses", {}).setdefault("404", map_not_found)
            if "requestBody" in operation:  # the body layers answer these before any route
                for status, description in BODY_PROBLEMS.items():
                    declared = operation["responses"].get(status)
                    if declared is not None:  # the route's own (503: its queue) and ours
                        if description not in declared.get("description", ""):
                            declared["description"] = (
                                f"{declared.get('description', '')} Or {description}".strip()
                            )
                        continue
                    operation["responses"][status] = {
                        "description": description,
                        "content": {PROBLEM_JSON: {"schema": problem}},
                    }
        if not name.startswith("/v1"):
            continue
        for operation in path.values():
            operation["security"] = [{"bearerKey": []}, {"headerKey": []}]
            operation.setdefault("responses", {}).setdefault("401", unauthenticated)
            operation["responses"].setdefault("429", limited)
