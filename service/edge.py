"""The outermost ASGI layer: request id, Host check, API keys, rate limit, metrics, access log.

One pure-ASGI class so that every request – ``POST /v1/plan``'s plain route included – passes
the same checks before anything else runs, at the cost of one header scan and a wrapped
``send`` (a few microseconds; ``benchmarks/service.py`` measures it).

- ``X-Request-ID``: taken from the request when it is a short token, else generated; echoed on
  the response and set in a context variable that every log line carries (``service.logs``).
- Host: with ``PLANNER_ALLOWED_HOSTS`` other than ``*``, another ``Host`` is ``400 INVALID_HOST``
  (no redirect ever names a foreign host).
- API keys (``PLANNER_API_KEYS`` / ``PLANNER_API_KEYS_FILE``, kept as SHA-256 digests only):
  every ``/v1`` request needs ``Authorization: Bearer <key>`` or ``X-API-Key: <key>``;
  missing or unknown is ``401 UNAUTHENTICATED`` with ``WWW-Authenticate``. The key's name is
  put in ``scope["planner.owner"]``: jobs belong to it. A CORS preflight passes unauthenticated
  (browsers send no credentials with it). Each key has a token bucket
  (``PLANNER_RATE_LIMIT_PER_S`` / ``_BURST``): over it, ``429 RATE_LIMITED`` + ``Retry-After``.
- Metrics: request count and latency by route template and status; one access line per
  request (method, path, status, latency, problem code, key, request id).
"""

from __future__ import annotations

import contextvars
import hashlib
import logging
import math
import re
import secrets
import time
from pathlib import Path
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import ProblemError
from service.metrics import Metrics
from service.settings import Settings

log = logging.getLogger("service")
access = logging.getLogger("service.access")

request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")
OWNER = "planner.owner"  # scope key: the name of the request's API key (None: open service)
_REQUEST_ID = re.compile(rb"^[A-Za-z0-9._:\-]{1,128}$")
_PROBLEM_CODE = re.compile(rb'"code":\s*"([A-Z_0-9]{1,40})"')
OPEN_PATHS = ("/v1",)  # prefixes that need a key when keys are configured


def digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def load_keys(settings: Settings) -> dict[str, str]:
    """SHA-256 hex digest → key name, from ``PLANNER_API_KEYS`` and the keys file.

    A plain key is named ``key-<first 8 hex digits of its digest>``; a file line
    ``name:sha256:<hex>`` names a key by its digest, so the file need not hold secrets.
    """
    keys: dict[str, str] = {}

    def add_plain(key: str) -> None:
        d = digest(key)
        keys[d] = f"key-{d[:8]}"

    for key in settings.api_keys.split(","):
        if key.strip():
            add_plain(key.strip())
    if settings.api_keys_file:
        for number, raw in enumerate(Path(settings.api_keys_file).read_text().splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split(":")
            if len(parts) == 3 and parts[1] == "sha256":
                name, _, hexdigest = parts
                if not re.fullmatch(r"[0-9a-fA-F]{64}", hexdigest) or not name:
                    raise ValueError(f"{settings.api_keys_file}:{number}: bad 'name:sha256:<hex>'")
                keys[hexdigest.lower()] = name
            else:
                add_plain(line)
    return keys


def _split(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


class Edge:
    def __init__(self, app: ASGIApp, settings: Settings, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics
        self.keys = load_keys(settings)
        self.rate = settings.rate_limit_per_s
        self.burst = float(settings.rate_limit_burst)
        self.buckets: dict[str, list[float]] = {}  # key name → [tokens, last refill]
        hosts = _split(settings.allowed_hosts)
        self.hosts: frozenset[bytes] | None = (
            None if not hosts or "*" in hosts else frozenset(h.lower().encode() for h in hosts)
        )
        self.access_log = settings.access_log
        if self.keys:
            log.info("API keys required on /v1: %d keys configured", len(self.keys))
        else:
            log.warning(
                "NO API KEYS CONFIGURED: the service is OPEN – anyone who reaches its port can "
                "plan, and list, read, cancel and delete every job (set PLANNER_API_KEYS or "
                "PLANNER_API_KEYS_FILE)"
            )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        rid = auth = api_key = host = None
        preflight = False
        for name, value in scope["headers"]:
            if name == b"x-request-id":
                rid = value
            elif name == b"authorization":
                auth = value
            elif name == b"x-api-key":
                api_key = value
            elif name == b"host":
                host = value
            elif name == b"access-control-request-method":
                preflight = True
        request_id = rid.decode() if rid is not None and _REQUEST_ID.match(rid) else None
        if request_id is None:
            request_id = secrets.token_hex(8)
        token = request_id_var.set(request_id)
        status = 500
        code = ""
        rid_header = (b"x-request-id", request_id.encode())

        async def send_wrapped(message: Message) -> None:
            nonlocal status, code
            if message["type"] == "http.response.start":
                status = message["status"]
                message["headers"] = [*message.get("headers", ()), rid_header]
            elif message["type"] == "http.response.body" and status >= 400 and not code:
                found = _PROBLEM_CODE.search(message.get("body", b"")[:2048])
                code = found.group(1).decode() if found else "-"
            await send(message)

        owner: str | None = None
        path: str = scope["path"]
        try:
            problem = None
            if self.hosts is not None and not self._host_ok(host):
                problem = ProblemError(
                    400,
                    "INVALID_HOST",
                    "Invalid Host header",
                    "This service does not answer for that Host (PLANNER_ALLOWED_HOSTS).",
                )
            elif self.keys and path.startswith(OPEN_PATHS):
                if not (preflight and scope["method"] == "OPTIONS"):
                    owner = self._owner(auth, api_key)
                    if owner is None:
                        problem = _unauthenticated(auth is not None or api_key is not None)
                    else:
                        problem = self._rate_limited(owner)
            scope[OWNER] = owner
            if problem is not None:
                response = problem.response(path)
                await response(scope, receive, send_wrapped)
            else:
                await self.app(scope, receive, send_wrapped)
        finally:
            elapsed = time.perf_counter() - started
            route = _route_of(scope)
            self.metrics.observe_request(scope["method"], route, status, elapsed)
            if self.access_log:
                access.info(
                    "%s %s %d %.1fms code=%s key=%s",
                    scope["method"],
                    path,
                    status,
                    elapsed * 1000.0,
                    code or "-",
                    owner or "-",
                    extra={
                        "method": scope["method"],
                        "path": path,
                        "route": route,
                        "status": status,
                        "latency_ms": round(elapsed * 1000.0, 3),
                        "problem_code": code or None,
                        "key": owner,
                        "client": (scope.get("client") or ("-",))[0],
                    },
                )
            request_id_var.reset(token)

    def _host_ok(self, host: bytes | None) -> bool:
        if host is None or self.hosts is None:
            return self.hosts is None
        name = host.lower()
        if name.startswith(b"["):  # [::1]:8000
            name = name.split(b"]", 1)[0] + b"]"
        else:
            name = name.rsplit(b":", 1)[0] if name.count(b":") == 1 else name
        return name in self.hosts

    def _owner(self, auth: bytes | None, api_key: bytes | None) -> str | None:
        key: bytes | None = None
        if auth is not None:
            scheme, _, value = auth.partition(b" ")
            if scheme.lower() == b"bearer":
                key = value.strip()
        if key is None and api_key is not None:
            key = api_key.strip()
        if not key or len(key) > 512:
            return None
        return self.keys.get(hashlib.sha256(key).hexdigest())

    def _rate_limited(self, owner: str) -> ProblemError | None:
        if self.rate <= 0:
            return None
        now = time.monotonic()
        bucket = self.buckets.get(owner)
        if bucket is None:
            bucket = self.buckets[owner] = [self.burst, now]
        tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate)
        bucket[1] = now
        if tokens >= 1.0:
            bucket[0] = tokens - 1.0
            return None
        bucket[0] = tokens
        retry = max(1, math.ceil((1.0 - tokens) / self.rate))
        return ProblemError(
            429,
            "RATE_LIMITED",
            "Too many requests",
            f"This key may make {self.rate:g} requests per second (burst "
            f"{self.burst:g}); retry in {retry} s.",
            headers={"Retry-After": str(retry)},
        )


def _unauthenticated(given: bool) -> ProblemError:
    detail = (
        "The API key is not valid."
        if given
        else "An API key is required: send 'Authorization: Bearer <key>' or 'X-API-Key: <key>'."
    )
    error = '", error="invalid_token' if given else ""
    return ProblemError(
        401,
        "UNAUTHENTICATED",
        "Unauthenticated",
        detail,
        headers={"WWW-Authenticate": f'Bearer realm="planner{error}"'},
    )


def _route_of(scope: Scope) -> str:
    """The route template (bounded label values), ``/v1/plan`` for its plain route."""
    route: Any = scope.get("route")
    template = getattr(route, "path", None)
    if isinstance(template, str):
        return template
    path = scope.get("path", "")
    if path in ("/v1/plan", "/livez", "/readyz", "/metrics"):
        return str(path)
    return "other"


def owner_of(scope: Scope) -> str | None:
    """The name of the request's API key (None when the service runs without keys)."""
    owner = scope.get(OWNER)
    return owner if isinstance(owner, str) else None
