"""``plan_now``: plan one request in the pool and answer its wire result (``POST /v1/plan``).

The planner runs in a worker process, never on the event loop, under two clocks: the
cooperative ``time_limit_s`` inside the planner's budget, and a hard cap (``time_limit_s`` +
``PLANNER_HARD_CAP_GRACE_S``) after which the request is answered ``TIMEOUT`` and the task's
stop flag is set. A non-SOLVED status is raised as its problem (422 ``NO_VALID_PATH``, ...).
"""

from __future__ import annotations

import asyncio
from typing import Any

from planners.problem import Status
from schemas.requests import RequestBase
from service.backends.local import LocalBackend, WorkerLost
from service.convert import failure_members, result_to_wire, to_task
from service.errors import ProblemError, from_status
from service.settings import Settings


async def plan_now(app_state: Any, request: RequestBase) -> dict[str, Any]:
    """Plan ``request`` now; the wire result on success, else raise its ``ProblemError``."""
    settings: Settings = app_state.settings
    backend: LocalBackend = app_state.backend
    task = to_task(request, settings, time_cap_s=settings.sync_time_limit_s)
    hard_cap = task.time_limit_s + settings.hard_cap_grace_s
    try:
        result = await asyncio.wait_for(backend.run(task), hard_cap)
    except TimeoutError:
        backend.cancel(task.task_id)
        raise ProblemError(
            422,
            "TIMEOUT",
            "Planning timed out",
            f"No answer from the planner within the hard cap of {hard_cap:g} s.",
        ) from None
    except WorkerLost as exc:
        raise ProblemError(
            503,
            "WORKER_LOST",
            "Worker lost",
            f"{exc}; the pool was restarted, retry the request.",
            headers={"Retry-After": "1"},
        ) from None
    wire = result_to_wire(result, include_field=request.include_field)
    if result.status is not Status.SOLVED or result.path is None:
        raise from_status(result.status, result.message, extra=failure_members(wire))
    return wire
