"""Pure ASGI middleware: the request-body byte limit and the last-resort 500.

``BodyLimit`` enforces ``max_body_bytes`` on the raw body before anything parses it: a
``Content-Length`` over the limit is refused at once, and a chunked body (no length) is counted
while it is read and refused as soon as it passes the limit. The body is buffered (FastAPI reads
it whole anyway) and replayed to the app. ``CatchAll`` turns any unhandled exception into a
problem+json ``INTERNAL`` without a traceback (the traceback goes to the log).
"""

from __future__ import annotations

import asyncio
import logging

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import ProblemError

log = logging.getLogger("service")


async def _send_problem(send: Send, problem: ProblemError, path: str) -> None:
    response = problem.response(path)
    await send(
        {
            "type": "http.response.start",
            "status": response.status_code,
            "headers": response.raw_headers,
        }
    )
    await send({"type": "http.response.body", "body": response.body})


def too_large(limit: int) -> ProblemError:
    return ProblemError(
        413,
        "CONTENT_TOO_LARGE",
        "Content too large",
        f"The request body is larger than the limit of {limit} bytes (PLANNER_MAX_BODY_BYTES).",
        extra={"limit_bytes": limit},
    )


def request_timeout(seconds: float) -> ProblemError:
    return ProblemError(
        408,
        "REQUEST_TIMEOUT",
        "Request timeout",
        f"The client sent no body data for {seconds:g} s (PLANNER_BODY_TIMEOUT_S).",
        headers={"Connection": "close"},
    )


class BodyLimit:
    def __init__(self, app: ASGIApp, max_body_bytes: int, body_timeout_s: float = 30.0) -> None:
        self.app = app
        self.limit = max_body_bytes
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.limit:
                    await _send_problem(send, too_large(self.limit), path)
                    return
        chunks: list[bytes] = []
        size = 0
        while True:
            try:  # a slow client (a trickled or stalled body) is cut off
                async with asyncio.timeout(self.body_timeout_s):
                    message = await receive()
            except TimeoutError:
                await _send_problem(send, request_timeout(self.body_timeout_s), path)
                return
            if message["type"] != "http.request":  # disconnect before the body was complete
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                await _send_problem(send, too_large(self.limit), path)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = chunks[0] if len(chunks) == 1 else b"".join(chunks)
        chunks.clear()  # one copy of a large body, not two, while the app runs
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class CatchAll:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception:
            log.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            if started:
                raise
            problem = ProblemError(
                500, "INTERNAL", "Internal server error", "An unexpected error occurred."
            )
            await _send_problem(tracking_send, problem, str(scope.get("path", "")))
