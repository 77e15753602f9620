"""Cost of the outermost ASGI layer (``service.edge.Edge``) per request, in-process.

Calls a trivial ASGI app directly and through ``Edge`` (request id, Host check, key lookup,
rate-limit bucket, metrics, no access log / with it to a null handler), 20,000 times each,
and prints the mean per call. No network: it isolates the middleware's own CPU.

    python benchmarks/edge_overhead.py
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # benchmarks/service.py would shadow the service package

from service.edge import Edge  # noqa: E402
from service.metrics import Metrics  # noqa: E402
from service.settings import Settings  # noqa: E402

N = 20_000


async def app(scope: dict, receive: object, send: object) -> None:  # type: ignore[type-arg]
    await send({"type": "http.response.start", "status": 200, "headers": []})  # type: ignore[operator]
    await send({"type": "http.response.body", "body": b"{}"})  # type: ignore[operator]


async def measure(layer: object, headers: list[tuple[bytes, bytes]]) -> float:
    async def receive() -> dict:  # type: ignore[type-arg]
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: dict) -> None:  # type: ignore[type-arg]
        pass

    scope = {"type": "http", "method": "POST", "path": "/v1/plan", "headers": headers}
    start = time.perf_counter()
    for _ in range(N):
        await layer(dict(scope), receive, send)  # type: ignore[operator]
    return (time.perf_counter() - start) / N * 1e6


def main() -> None:
    logging.getLogger("service").addHandler(logging.NullHandler())
    logging.getLogger("service").propagate = False
    headers = [(b"host", b"127.0.0.1:8000"), (b"content-type", b"application/json")]
    bare = asyncio.run(measure(app, headers))
    open_edge = Edge(app, Settings(access_log=False), Metrics())
    keyed = Edge(app, Settings(access_log=False, api_keys="k1,k2", rate_limit_per_s=1e9), Metrics())
    logged = Edge(app, Settings(access_log=True), Metrics())
    results = {
        "bare app": bare,
        "Edge, no keys, no access log": asyncio.run(measure(open_edge, headers)),
        "Edge, API key + rate limit": asyncio.run(
            measure(keyed, [*headers, (b"authorization", b"Bearer k1")])
        ),
        "Edge, access log (null handler)": asyncio.run(measure(logged, headers)),
    }
    for name, micros in results.items():
        extra = "" if name == "bare app" else f"  (+{micros - bare:.1f} µs)"
        print(f"{name:34s}: {micros:6.1f} µs per request{extra}")


if __name__ == "__main__":
    main()
