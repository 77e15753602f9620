"""Pure ASGI middleware: the request-body byte limit, the body budget and the last-resort 500.

``BodyLimit`` enforces ``max_body_bytes`` on the raw body before anything parses it: a
``Content-Length`` over the limit is refused at once, and a chunked body (no length) is counted
while it is read and refused as soon as it passes the limit. The body is buffered (FastAPI reads
it whole anyway) and replayed to the app. ``CatchAll`` turns any unhandled exception into a
problem+json ``INTERNAL`` without a traceback (the traceback goes to the log).

The body budget (``BodyBudget``, ``PLANNER_BODY_BUDGET_BYTES``) bounds the memory that large
bodies cost together: a body over ``SMALL_BODY`` reserves its size before it is read (its
``Content-Length``; a chunked or gzip body as it grows, a MiB at a time) and holds it until its
response is sent – buffering, the pre-count, parsing and the plan. Each large body costs a few
times its size at its peak (buffer, pre-count, parse): six 15.8 MiB bodies at once cost ~200 MiB
of RSS without a budget (``benchmarks/oversize.py``). Bodies that do not fit wait in arrival
order before their bytes are read (uvicorn stops reading a socket after 64 KiB), for
``PLANNER_BODY_WAIT_S`` at most, then get ``503 OVERLOADED`` with ``Retry-After``. Small
bodies never wait.
"""

from __future__ import annotations

import asyncio
import io
import logging
import math
from collections import deque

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


SMALL_BODY = 64 * 1024  # bodies up to this size take nothing from the budget
STEP = 1 << 20  # a body of unknown size reserves as it grows, a MiB at a time
RESERVATION = "planner.body_reservation"  # scope key: the request's ``Reservation``


def overloaded(wait_s: float) -> ProblemError:
    retry = max(1, math.ceil(wait_s))
    return ProblemError(
        503,
        "OVERLOADED",
        "Service overloaded",
        f"Other large request bodies hold the body budget (PLANNER_BODY_BUDGET_BYTES) and none "
        f"finished within {wait_s:g} s; retry in {retry} s.",
        headers={"Retry-After": str(retry), "Connection": "close"},
    )


class BodyBudget:
    """Bytes of large request bodies in flight, granted in arrival order (FIFO)."""

    def __init__(self, budget_bytes: int, wait_s: float) -> None:
        self.budget = budget_bytes
        self.wait_s = wait_s
        self.free = budget_bytes
        self.refused = 0  # reservations that timed out (503 OVERLOADED)
        self._waiters: deque[tuple[int, asyncio.Future[None]]] = deque()

    @property
    def held(self) -> int:
        return self.budget - self.free

    @property
    def waiting(self) -> int:
        return sum(1 for _, future in self._waiters if not future.done())

    async def reserve(self, n: int) -> int | None:
        """Take ``n`` bytes (at most the whole budget, so one body alone always fits): the
        bytes taken, or None if they did not become free within ``wait_s``."""
        n = min(n, self.budget)
        if n <= 0:
            return 0
        if not self._waiters and n <= self.free:
            self.free -= n
            return n
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (n, future)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(self.wait_s):
                await future
        except BaseException as exc:
            granted = future.done() and not future.cancelled()
            if entry in self._waiters:
                self._waiters.remove(entry)
            if granted:  # granted just as the wait ended: give the bytes back
                self.free += n
            self._wake()  # a timed-out head may have held back smaller waiters
            if isinstance(exc, TimeoutError):
                self.refused += 1
                return None
            raise
        return n

    def release(self, n: int) -> None:
        if n > 0:
            self.free += n
            self._wake()

    def _wake(self) -> None:
        while self._waiters:
            n, future = self._waiters[0]
            if future.done():  # cancelled while waiting
                self._waiters.popleft()
                continue
            if n > self.free:
                return
            self._waiters.popleft()
            self.free -= n
            future.set_result(None)


class Reservation:
    """One request's share of the budget; grows with its body, released once, at its end."""

    def __init__(self, budget: BodyBudget | None) -> None:
        self.budget = budget
        self.held = 0

    async def grow_to(self, size: int, *, exact: bool = False) -> bool:
        """Hold at least ``size`` bytes (a whole number of ``STEP``s unless ``exact``, never
        more than the budget); False if the budget had no room within its wait."""
        budget = self.budget
        if budget is None or budget.budget <= 0 or size <= SMALL_BODY:
            return True
        if not exact:
            size = math.ceil(size / STEP) * STEP
        want = min(size, budget.budget) - self.held
        if want <= 0:
            return True
        got = await budget.reserve(want)
        if got is None:
            return False
        self.held += got
        return True

    def release(self) -> None:
        if self.budget is not None and self.held:
            self.budget.release(self.held)
        self.held = 0


class BodyLimit:
    def __init__(
        self,
        app: ASGIApp,
        max_body_bytes: int,
        body_timeout_s: float = 30.0,
        budget: BodyBudget | None = None,
    ) -> None:
        self.app = app
        self.limit = max_body_bytes
        self.body_timeout_s = body_timeout_s
        self.budget = budget

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        declared = -1
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.limit:
                    await _send_problem(send, too_large(self.limit), path)
                    return
        reservation = Reservation(self.budget)
        scope[RESERVATION] = reservation
        try:
            # a large body waits for its share of the budget before its bytes are read
            if declared > 0 and not await reservation.grow_to(declared, exact=True):
                await _send_problem(send, overloaded(self.budget_wait_s), path)
                return
            await self._read_and_run(scope, receive, send, path, reservation)
        finally:
            reservation.release()

    @property
    def budget_wait_s(self) -> float:
        return self.budget.wait_s if self.budget is not None else 0.0

    async def _read_and_run(
        self, scope: Scope, receive: Receive, send: Send, path: str, reservation: Reservation
    ) -> None:
        # one growing buffer (realloc'd in place, handed over without a copy by getvalue), not
        # a list of 64 KiB chunks joined at the end: half the peak memory of a large body
        buffer = io.BytesIO()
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
            buffer.write(chunk)
            if size > max(SMALL_BODY, reservation.held) and not await reservation.grow_to(size):
                await _send_problem(send, overloaded(self.budget_wait_s), path)  # no length
                return
            if not message.get("more_body", False):
                break
        body = buffer.getvalue()
        buffer.close()
        replayed = False

        async def replay() -> Message:
            nonlocal replayed, body
            if not replayed:
                replayed = True
                message: Message = {"type": "http.request", "body": body, "more_body": False}
                body = b""  # the reader holds it now: no second reference while the app runs
                return message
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
