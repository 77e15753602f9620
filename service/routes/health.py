"""Liveness and readiness probes."""

from __future__ import annotations

import inspect
from collections.abc import Awaitable, Callable

from fastapi import APIRouter, Request
from starlette.responses import JSONResponse, Response

from service.errors import ProblemError

# A readiness check answers True when its part of the service can serve requests.
ReadyCheck = Callable[[], bool | Awaitable[bool]]

router = APIRouter(tags=["health"])


@router.get("/livez", summary="Liveness: the process answers", operation_id="livez")
async def livez() -> dict[str, str]:
    """Liveness: the API process is up and its event loop answers."""
    return {"status": "ok"}


@router.get("/readyz", summary="Readiness: the pool (and store) can serve", operation_id="readyz")
async def readyz(request: Request) -> Response:
    """Readiness: every registered check passes (worker pool alive; job store reachable)."""
    checks: dict[str, ReadyCheck] = getattr(request.app.state, "ready_checks", {})
    results: dict[str, bool] = {}
    for name, check in checks.items():
        try:
            outcome = check()
            results[name] = bool(await outcome) if inspect.isawaitable(outcome) else bool(outcome)
        except Exception:
            results[name] = False
    if results and all(results.values()):
        return JSONResponse({"status": "ready", "checks": results})
    failing = sorted(name for name, ok in results.items() if not ok) or ["startup"]
    raise ProblemError(
        503,
        "NOT_READY",
        "Service not ready",
        f"Failing readiness checks: {', '.join(failing)}.",
        extra={"checks": results},
        headers={"Retry-After": "1"},
    )
