"""``Content-Encoding: gzip`` request bodies, inflated incrementally under the body limit.

Strategy: the compressed chunks are inflated as they arrive, at most ``CHUNK`` output bytes per
``decompress`` call, and the inflated size is counted as it grows, so a gzip bomb is refused
(413) once its output passes ``max_body_bytes``, holding never more than the limit plus one
chunk. The app then sees a plain body (no ``Content-Encoding``, the inflated
``Content-Length``). Other encodings pass through untouched (and are refused with 415 by the
JSON reader). Sits inside ``BodyLimit``, which bounds the compressed bytes first; the
inflated bytes are reserved from the body budget (``service.middleware.BodyBudget``) a MiB
ahead of the output.
"""

from __future__ import annotations

import zlib

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import ProblemError
from service.middleware import (
    RESERVATION,
    SMALL_BODY,
    STEP,
    Reservation,
    _send_problem,
    overloaded,
)

CHUNK = 64 * 1024
GZIP_ENCODINGS = frozenset({"gzip", "x-gzip"})


class GzipTooLarge(Exception):
    """The inflated body passed the limit."""


def inflated_too_large(limit: int) -> ProblemError:
    return ProblemError(
        413,
        "CONTENT_TOO_LARGE",
        "Content too large",
        f"The request body inflates to more than the limit of {limit} bytes "
        "(PLANNER_MAX_BODY_BYTES applies to the decompressed body).",
        extra={"limit_bytes": limit},
    )


def bad_gzip(detail: str) -> ProblemError:
    return ProblemError(
        400,
        "BAD_REQUEST",
        "Bad request",
        f"The body sent with Content-Encoding: gzip is not valid gzip data: {detail}.",
    )


class Inflater:
    """gzip (possibly several members) → bytes, refusing output past ``limit``."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.size = 0
        self.parts: list[bytes] = []
        self._inflate = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self._started = False

    def feed(self, data: bytes, max_out: int | None = None) -> bytes:
        """Inflate ``data``; with ``max_out``, stop once that many bytes came out and return
        the part of ``data`` not consumed yet (feed it again), else b""."""
        out = self.size
        while data:
            if max_out is not None and self.size - out >= max_out:
                return data
            self._started = True
            piece = self._inflate.decompress(data, CHUNK)
            self._take(piece)
            data = self._inflate.unconsumed_tail
            if self._inflate.eof:
                rest = self._inflate.unused_data
                self._inflate = zlib.decompressobj(16 + zlib.MAX_WBITS)
                self._started = False
                data = rest + data
        return b""

    def _take(self, piece: bytes) -> None:
        self.size += len(piece)
        if self.size > self.limit:
            raise GzipTooLarge
        if piece:
            self.parts.append(piece)

    def finish(self) -> bytes:
        if self._started:
            self._take(self._inflate.flush())
            if not self._inflate.eof:
                raise zlib.error("truncated stream")
        return b"".join(self.parts)


class GunzipRequest:
    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.limit = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = scope.get("headers", ())
        encoding = next((v for k, v in headers if k == b"content-encoding"), None)
        if encoding is None or encoding.strip().lower().decode("latin-1") not in GZIP_ENCODINGS:
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        inflater = Inflater(self.limit)
        # the inflated body takes its share of the body budget (BodyLimit's reservation) a
        # step ahead of the output, so a small gzip body cannot inflate past the budget
        reservation = scope.get(RESERVATION)
        if not isinstance(reservation, Reservation):
            reservation = Reservation(None)
        compressed = 0
        try:
            while True:
                message = await receive()
                if message["type"] != "http.request":
                    return  # the client went away
                data = message.get("body", b"")
                compressed += len(data)
                while data:
                    # up to 64 KiB of output unreserved (small bodies never wait), then a step
                    # of output reserved before it is inflated
                    held = compressed + inflater.size
                    ahead = STEP if held >= SMALL_BODY else SMALL_BODY - held
                    reserve = held + ahead if ahead == STEP else held
                    if not await reservation.grow_to(reserve):
                        budget = reservation.budget
                        wait_s = budget.wait_s if budget is not None else 0.0
                        await _send_problem(send, overloaded(wait_s), path)
                        return
                    data = inflater.feed(data, ahead)
                if not message.get("more_body", False):
                    break
            body = inflater.finish()
        except GzipTooLarge:
            await _send_problem(send, inflated_too_large(self.limit), path)
            return
        except zlib.error as exc:
            await _send_problem(send, bad_gzip(str(exc)), path)
            return
        plain = [(k, v) for k, v in headers if k not in (b"content-encoding", b"content-length")]
        plain.append((b"content-length", str(len(body)).encode()))
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app({**scope, "headers": plain}, replay, send)
