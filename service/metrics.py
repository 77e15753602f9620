"""Prometheus metrics (prometheus-client), one registry per app, served at ``GET /metrics``.

Counted as they happen (a label lookup and an add, ~1 µs): requests and their latency by route
template and status, plans by algorithm and status, planning time by algorithm, finished jobs
by state. Read at scrape time from the live objects (nothing per request): queue depth, live
jobs by state, workers alive, pool rebuilds (worker restarts), the body budget (held bytes,
waiting bodies, refusals).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from fastapi import APIRouter, Request
from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.exposition import CONTENT_TYPE_LATEST, generate_latest
from prometheus_client.registry import Collector
from starlette.responses import Response

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60)
PLANNING_BUCKETS = (0.0005, 0.001, 0.005, 0.01, 0.05, 0.1, 0.5, 1, 5, 10, 30, 60, 300, 600)


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "planner_http_requests",
            "HTTP requests answered, by method, route template and status.",
            ("method", "route", "status"),
            registry=self.registry,
        )
        self.latency = Histogram(
            "planner_http_request_duration_seconds",
            "Time from the request's arrival to its last response byte, by route and status.",
            ("route", "status"),
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.plans = Counter(
            "planner_plans",
            "Plans answered (POST /v1/plan and jobs), by algorithm and status.",
            ("algorithm", "status"),
            registry=self.registry,
        )
        self.planning = Histogram(
            "planner_planning_seconds",
            "Planning time inside the worker, by algorithm.",
            ("algorithm",),
            buckets=PLANNING_BUCKETS,
            registry=self.registry,
        )
        self.jobs_finished = Counter(
            "planner_jobs_finished",
            "Jobs that reached a final state, by state.",
            ("state",),
            registry=self.registry,
        )
        self._observers: dict[tuple[str, str, int], tuple[Any, Any]] = {}
        self.live = LiveCollector()
        self.registry.register(self.live)

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        key = (method, route, status)
        pair = self._observers.get(key)
        if pair is None:  # label children cached: one dict lookup per request afterwards
            text = str(status)
            pair = (
                self.requests.labels(method, route, text),
                self.latency.labels(route, text),
            )
            self._observers[key] = pair
        pair[0].inc()
        pair[1].observe(seconds)

    def observe_plan(self, algorithm: str, status: str, planning_ms: float | None) -> None:
        self.plans.labels(algorithm, status).inc()
        if planning_ms is not None:
            self.planning.labels(algorithm).observe(planning_ms / 1000.0)

    def render(self) -> bytes:
        return bytes(generate_latest(self.registry))


class LiveCollector(Collector):
    """Gauges read from the app's live objects at scrape time."""

    def __init__(self) -> None:
        self.app_state: Any = None

    def collect(self) -> Iterator[Metric]:
        state = self.app_state
        jobs = getattr(state, "jobs", None)
        backend = getattr(state, "backend", None)
        queue = GaugeMetricFamily(
            "planner_queue_depth", "Jobs and POST /v1/plan calls waiting for a pool slot."
        )
        live = GaugeMetricFamily(
            "planner_jobs", "Live jobs (in this process) by state.", labels=("state",)
        )
        if jobs is not None:
            queue.add_metric((), float(jobs.waiting()))
            for name, count in sorted(jobs.live_counts().items()):
                live.add_metric((name,), float(count))
        yield queue
        yield live
        alive = GaugeMetricFamily("planner_workers_alive", "Planning worker processes alive.")
        restarts = CounterMetricFamily(
            "planner_worker_restarts", "Times the planning pool was rebuilt after a worker died."
        )
        if backend is not None:
            alive.add_metric((), float(len(getattr(backend, "pids", []) or [])))
            restarts.add_metric((), float(getattr(backend, "rebuilds", 0)))
        yield alive
        yield restarts
        budget = getattr(state, "body_budget", None)
        held = GaugeMetricFamily(
            "planner_body_budget_held_bytes",
            "Bytes of the body budget held by large request bodies in flight.",
        )
        waiting = GaugeMetricFamily(
            "planner_body_budget_waiting", "Large request bodies waiting for the body budget."
        )
        refused = CounterMetricFamily(
            "planner_body_budget_refused",
            "Large request bodies answered 503 OVERLOADED after waiting for the body budget.",
        )
        if budget is not None:
            held.add_metric((), float(budget.held))
            waiting.add_metric((), float(budget.waiting))
            refused.add_metric((), float(budget.refused))
        yield held
        yield waiting
        yield refused


router = APIRouter()


@router.get("/metrics", include_in_schema=False)
async def metrics(request: Request) -> Response:
    """Prometheus text format (version 0.0.4)."""
    registry: Metrics = request.app.state.metrics
    return Response(registry.render(), media_type=CONTENT_TYPE_LATEST)
