"""Connection guard for uvicorn: a cap on open connections, a header read timeout, eviction of
idle connections when the cap is reached, and an fd-limit-aware cap.

uvicorn alone closes idle keep-alive connections but never a connection that has not sent its
headers, and its ``limit_concurrency`` answers 503 to a new connection even when all others
are idle. A few clients opening idle sockets could so exhaust the process's file descriptors:
``accept`` then fails, and ``/livez`` and a killed worker's replacement with it.

``guarded(base, ...)`` subclasses uvicorn's HTTP protocol class (h11 or httptools):

- every connection has ``header_timeout_s`` to complete its request headers (on connect and
  after each response); late, it gets ``408 REQUEST_TIMEOUT`` and is closed (slow loris);
- at most ``max_connections`` are open: a new one closes the longest-idle connection (no
  request in flight), or, when every one is busy, is answered ``503 OVERLOADED`` and closed;
- ``connection_cap`` keeps ``max_connections`` below the fd limit (raising the soft limit to
  the hard one first), leaving room for the pool, the store and the logs.
"""

from __future__ import annotations

import asyncio
import json
import logging
import resource
from typing import Any

log = logging.getLogger("service.connections")

FD_RESERVE = 96  # descriptors kept for everything but client connections (plus 8 per worker)
# asyncio accepts up to ``backlog`` connections in one go, before any of them (and so any
# eviction) runs: the cap leaves room for one such burst
BACKLOG = 128


def connection_cap(requested: int, workers: int) -> int:
    """``requested``, lowered to fit the fd limit (soft limit raised to the hard one)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and soft < hard:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
            soft = hard
        except (ValueError, OSError):
            pass
    if soft == resource.RLIM_INFINITY:
        return requested
    room = int(soft) - FD_RESERVE - BACKLOG - 8 * workers
    cap = max(8, min(requested, room))
    if cap < requested:
        log.warning(
            "open connections capped at %d (fd limit %d; PLANNER_MAX_CONNECTIONS %d)",
            cap,
            soft,
            requested,
        )
    return cap


def _raw_problem(status: int, reason: str, code: str, detail: str) -> bytes:
    body = json.dumps(
        {
            "type": "https://pathplanner.dev/problems/" + code.lower().replace("_", "-"),
            "title": reason,
            "status": status,
            "detail": detail,
            "code": code,
        }
    ).encode()
    head = (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/problem+json\r\n"
        f"connection: close\r\ncontent-length: {len(body)}\r\n"
    )
    if status == 503:
        head += "retry-after: 1\r\n"
    return head.encode() + b"\r\n" + body


def guarded(base: type, *, header_timeout_s: float, max_connections: int) -> type:
    """``base`` (a uvicorn HTTP protocol class) with the guard above."""

    class Guarded(base):  # type: ignore[misc]
        _timer: asyncio.TimerHandle | None = None
        _idle_since: float = 0.0

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            loop = asyncio.get_running_loop()
            self._idle_since = loop.time()
            connections = self.server_state.connections
            if len(connections) > max_connections and not self._evict_one(loop):
                transport.write(
                    _raw_problem(
                        503,
                        "Service Unavailable",
                        "OVERLOADED",
                        "Too many open connections; retry shortly.",
                    )
                )
                transport.close()
                return
            self._arm(loop)

        def _busy(self) -> bool:
            cycle = self.cycle
            return cycle is not None and not cycle.response_complete

        def _evict_one(self, loop: asyncio.AbstractEventLoop) -> bool:
            """Close the longest-idle other connection; False when all are busy."""
            oldest: Any = None
            for other in self.server_state.connections:
                if other is self or other._busy():
                    continue
                if oldest is None or other._idle_since < oldest._idle_since:
                    oldest = other
            if oldest is None:
                return False
            oldest._disarm()
            oldest.transport.close()
            return True

        def _arm(self, loop: asyncio.AbstractEventLoop) -> None:
            self._disarm()
            self._timer = loop.call_later(header_timeout_s, self._headers_late)

        def _disarm(self) -> None:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None

        def _headers_late(self) -> None:
            self._timer = None
            if self._busy() or self.transport.is_closing():
                return
            self.transport.write(
                _raw_problem(
                    408,
                    "Request Timeout",
                    "REQUEST_TIMEOUT",
                    f"The request headers did not arrive within {header_timeout_s:g} s.",
                )
            )
            self.transport.close()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self._timer is not None and self._busy():  # headers complete: a request runs
                self._disarm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():  # keep-alive: the next headers are timed too
                loop = asyncio.get_running_loop()
                self._idle_since = loop.time()
                self._arm(loop)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    Guarded.__name__ = f"Guarded{base.__name__}"
    return Guarded


def protocol_class(header_timeout_s: float, max_connections: int) -> type:
    """The guarded version of the HTTP protocol uvicorn would choose ("auto")."""
    try:
        import httptools  # noqa: F401
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol as base
    except ImportError:
        from uvicorn.protocols.http.h11_impl import H11Protocol as base  # type: ignore[assignment]
    return guarded(base, header_timeout_s=header_timeout_s, max_connections=max_connections)
