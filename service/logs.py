"""Logging for ``python -m service``: the service's own INFO lines visible, text or JSON
(``PLANNER_LOG_FORMAT``), the request id in every line, and a rate limit per message.

The rate limit keeps a flood of one message (``accept`` failing with "Too many open files" in
a tight loop, a client hammering a failing endpoint) from filling the disk: per logger and
message template, at most ``burst`` lines, refilled at ``per_s`` a second; the next line that
passes says how many were dropped.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from typing import Any

from service.edge import request_id_var

_STANDARD = frozenset(logging.LogRecord("", 0, "", 0, "", (), None).__dict__) | {
    "message",
    "asctime",
    "request_id",
}


class RequestIdFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        record.request_id = request_id_var.get()
        return True


class RateLimit(logging.Filter):
    """At most ``burst`` lines per (logger, template), refilled at ``per_s`` per second."""

    def __init__(self, per_s: float = 5.0, burst: int = 20) -> None:
        super().__init__()
        self.per_s = per_s
        self.burst = float(burst)
        self.buckets: dict[tuple[str, Any], list[float]] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name == "service.access":  # one line per request, by design
            return True
        now = time.monotonic()
        key = (record.name, record.msg)
        bucket = self.buckets.get(key)
        if bucket is None:
            if len(self.buckets) > 10_000:
                self.buckets.clear()
            bucket = self.buckets[key] = [self.burst, now, 0.0]
        bucket[0] = min(self.burst, bucket[0] + (now - bucket[1]) * self.per_s)
        bucket[1] = now
        if bucket[0] < 1.0:
            bucket[2] += 1
            return False
        bucket[0] -= 1.0
        if bucket[2]:
            record.msg = f"{record.msg} [{int(bucket[2])} similar lines dropped]"
            bucket[2] = 0
        return True


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "time": self.formatTime(record, "%Y-%m-%dT%H:%M:%S") + f".{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "request_id": getattr(record, "request_id", "-"),
            "message": record.getMessage(),
        }
        for key, value in record.__dict__.items():
            if key not in _STANDARD:
                doc[key] = value
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str)


TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s [%(request_id)s] %(message)s"


def configure(level: str = "info", fmt: str = "text") -> None:
    """One stderr handler on the root logger for the service, uvicorn and asyncio."""
    handler = logging.StreamHandler(sys.stderr)
    handler.addFilter(RequestIdFilter())
    handler.addFilter(RateLimit())
    if fmt == "json":
        formatter: logging.Formatter = JsonFormatter()
    else:
        formatter = logging.Formatter(TEXT_FORMAT)
        formatter.converter = time.gmtime
    handler.setFormatter(formatter)
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "service", "asyncio"):
        logger = logging.getLogger(name)
        logger.handlers = []
        logger.propagate = True
    logging.getLogger("uvicorn.access").disabled = True  # service.access has one line each
