"""Issue 12, items 1, 2 (Host, CORS) and 7 (metrics, request ids) through the real app and pool:
API keys in the outermost layer (the /v1/plan fast path included), jobs owned by their key,
per-key rate limit and queued-jobs cap, Host allow-list, CORS, /metrics parsed with
prometheus-client's own parser."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from service.edge import digest
from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import GRID_GOAL, GRID_ROWS, GRID_START, grid_request
from tests.service.test_jobs import long_request

PROBLEM = "application/problem+json"
ALPHA, BETA, GAMMA, DELTA = "alpha-secret-1", "beta-secret-2", "gamma-secret-3", "delta-secret-4"
EPSILON, ZETA = "epsilon-secret-5", "zeta-secret-6"  # the map isolation matrix's own keys


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    folder = tmp_path_factory.mktemp("security")
    keys_file = folder / "keys"
    # a hashed entry (no secret in the file) and a plain one
    keys_file.write_text(f"# test keys\ngamma:sha256:{digest(GAMMA)}\n{DELTA}\n")
    settings = make_settings(
        db=str(folder / "jobs.sqlite3"),
        api_keys=f"{ALPHA},{BETA},{EPSILON},{ZETA}",
        api_keys_file=str(keys_file),
        rate_limit_per_s=2.0,
        rate_limit_burst=40,
        max_queued_jobs_per_key=3,
        max_ants_x_iterations=1_000_000,
        allowed_hosts="127.0.0.1,localhost",
        cors_origins="https://fleet.example",
        access_log=False,
    )
    server = LiveServer(settings)
    with server:
        yield server


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def assert_problem(r: httpx.Response, status: int, code: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM
    doc: dict[str, Any] = r.json()
    assert doc["code"] == code
    return doc


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", "/v1/plan"),  # the pure-ASGI fast path
        ("POST", "/v1/jobs"),
        ("GET", "/v1/jobs"),
        ("GET", "/v1/jobs/some-id"),
        ("POST", "/v1/jobs/some-id/cancel"),
        ("DELETE", "/v1/jobs/some-id"),
        ("GET", "/v1/jobs/some-id/events"),
        ("GET", "/v1/algorithms"),
        ("GET", "/v1/maps"),
        ("POST", "/v1/maps"),
        ("GET", "/v1/maps/some-id"),
        ("DELETE", "/v1/maps/some-id"),
        ("POST", "/v1/batch"),
        ("POST", "/v1/matrix"),
        ("POST", "/v1/mapf"),
    ],
)
@pytest.mark.parametrize("credentials", [None, "Bearer wrong", "Basic YWxhZGRpbjpvcGVu"])
def test_every_v1_call_needs_a_valid_key(
    live: LiveServer, method: str, path: str, credentials: str | None
) -> None:
    headers = {} if credentials is None else {"Authorization": credentials}
    r = live.client.request(method, path, json=grid_request("astar"), headers=headers)
    doc = assert_problem(r, 401, "UNAUTHENTICATED")
    assert r.headers["www-authenticate"].startswith('Bearer realm="planner"')
    assert "API key" in doc["detail"]


def test_keys_by_bearer_header_x_api_key_and_hashed_file_entry(live: LiveServer) -> None:
    for headers in (bearer(ALPHA), {"X-API-Key": BETA}, bearer(GAMMA), {"X-API-Key": DELTA}):
        r = live.client.post("/v1/plan", json=grid_request("astar"), headers=headers)
        assert r.status_code == 200, r.text
    assert_problem(
        live.client.get("/v1/jobs", headers={"X-API-Key": "nope"}), 401, "UNAUTHENTICATED"
    )
    # open endpoints stay open: health, metrics, docs
    for path in ("/livez", "/readyz", "/metrics", "/openapi.json"):
        assert live.client.get(path).status_code == 200, path


def test_jobs_belong_to_their_key(live: LiveServer) -> None:
    api = live.client
    r = api.post("/v1/jobs", json=grid_request("astar"), headers=bearer(ALPHA))
    assert r.status_code == 202, r.text
    job = r.json()["id"]
    r = api.post(
        "/v1/jobs", json=grid_request("astar"), headers={**bearer(ALPHA), "Idempotency-Key": "k1"}
    )
    keyed = r.json()["id"]
    # the owner sees and may act on them
    assert api.get(f"/v1/jobs/{job}", headers=bearer(ALPHA)).status_code == 200
    listed = [j["id"] for j in api.get("/v1/jobs", headers=bearer(ALPHA)).json()["items"]]
    assert job in listed and keyed in listed
    # another key: as if they did not exist, for every operation
    other = bearer(BETA)
    for method, path in [
        ("GET", f"/v1/jobs/{job}"),
        ("GET", f"/v1/jobs/{job}/events"),
        ("POST", f"/v1/jobs/{job}/cancel"),
        ("DELETE", f"/v1/jobs/{job}"),
    ]:
        assert_problem(api.request(method, path, headers=other), 404, "NOT_FOUND")
    assert [j["id"] for j in api.get("/v1/jobs", headers=other).json()["items"]] == []
    # the same Idempotency-Key from another key is another job, not a replay of alpha's
    r = api.post("/v1/jobs", json=grid_request("astar"), headers={**other, "Idempotency-Key": "k1"})
    assert r.status_code == 202 and r.json()["id"] != keyed
    assert "idempotent-replayed" not in r.headers
    # and the owner can still delete its own
    assert api.delete(f"/v1/jobs/{job}", headers=bearer(ALPHA)).status_code == 204


def map_uses(ref: dict[str, str]) -> list[tuple[str, dict[str, Any], int]]:
    """(path, body naming the map ``ref``, the owner's status) for every request taking a map."""
    items = [{"id": "a", "start": GRID_START, "goal": GRID_GOAL}]
    agents = [{"id": "r0", "start": GRID_START, "goal": [2.5, 0.5]}]
    plan = {**grid_request("astar"), "map": ref}
    batch = {"map": ref, "items": items, "algorithm": "astar"}
    mapf = {"map": ref, "agents": agents, "seed": 1}
    return [
        ("/v1/plan", plan, 200),
        ("/v1/batch", batch, 200),
        ("/v1/matrix", {"map": ref, "sources": [GRID_START], "targets": [GRID_GOAL]}, 200),
        ("/v1/mapf", mapf, 200),
        ("/v1/jobs", plan, 202),
        ("/v1/jobs", batch, 202),
        ("/v1/jobs", mapf, 202),
    ]


def test_maps_belong_to_their_key(live: LiveServer) -> None:
    api = live.client
    owner, other = bearer(EPSILON), bearer(ZETA)
    grid = {"kind": "grid", "rows": GRID_ROWS}
    r = api.post("/v1/maps", json=grid, headers=owner)
    assert r.status_code == 201, r.text
    map_id = r.json()["id"]
    # the owner reads, lists and uses it everywhere a map goes
    r = api.get(f"/v1/maps/{map_id}", headers=owner)
    assert r.status_code == 200 and r.headers["cache-control"].startswith("private")
    assert [m["id"] for m in api.get("/v1/maps", headers=owner).json()["items"]] == [map_id]
    uses = map_uses({"id": map_id})
    for path, body, status in uses:
        r = api.post(path, json=body, headers=owner)
        assert r.status_code == status, (path, r.text)
    # another key: as if it did not exist, for every operation and every request naming it
    assert api.get("/v1/maps", headers=other).json()["items"] == []
    for method, path in [("GET", f"/v1/maps/{map_id}"), ("DELETE", f"/v1/maps/{map_id}")]:
        assert_problem(api.request(method, path, headers=other), 404, "MAP_NOT_FOUND")
    for path, body, _ in uses:
        assert_problem(api.post(path, json=body, headers=other), 404, "MAP_NOT_FOUND")
    # registering the same content makes it the other key's too (same id, its own entry) ...
    r = api.post("/v1/maps", json=grid, headers=other)
    assert r.status_code == 201 and r.json()["id"] == map_id, r.text
    assert api.post("/v1/plan", json=uses[0][1], headers=other).status_code == 200
    # ... which the owner's delete leaves alone
    deadline = time.monotonic() + 30  # the owner's jobs on it must end before it may go
    while (r := api.delete(f"/v1/maps/{map_id}", headers=owner)).status_code == 409:
        assert time.monotonic() < deadline, r.text
        time.sleep(0.2)
    assert r.status_code == 204, r.text
    assert_problem(api.get(f"/v1/maps/{map_id}", headers=owner), 404, "MAP_NOT_FOUND")
    assert api.get(f"/v1/maps/{map_id}", headers=other).status_code == 200


def test_rate_limit_per_key_with_retry_after(live: LiveServer) -> None:
    codes = [
        live.client.get("/v1/algorithms", headers=bearer(GAMMA)).status_code for _ in range(60)
    ]
    assert codes.count(200) >= 35 and codes.count(429) >= 10, codes
    r = live.client.get("/v1/algorithms", headers=bearer(GAMMA))
    doc = assert_problem(r, 429, "RATE_LIMITED")
    assert 1 <= int(r.headers["retry-after"]) <= 2 and "per second" in doc["detail"]
    # another key is not affected
    assert live.client.get("/v1/algorithms", headers=bearer(DELTA)).status_code == 200


def test_queued_jobs_cap_per_key(live: LiveServer) -> None:
    api = live.client
    held = [
        api.post("/v1/jobs", json=long_request(20.0, seed=i), headers=bearer(BETA))
        for i in range(3)
    ]
    try:
        assert all(r.status_code == 202 for r in held), [r.text for r in held]
        r = api.post("/v1/jobs", json=grid_request("astar"), headers=bearer(BETA))
        doc = assert_problem(r, 429, "RATE_LIMITED")
        assert "limit 3" in doc["detail"] and int(r.headers["retry-after"]) >= 1
        # other keys still submit
        ok = api.post("/v1/jobs", json=grid_request("astar"), headers=bearer(DELTA))
        assert ok.status_code == 202, ok.text
    finally:
        for r in held:
            api.post(f"/v1/jobs/{r.json()['id']}/cancel", headers=bearer(BETA))
    # delta's job ran once the cancelled ones freed the workers: let it end here, not in the
    # middle of the metrics test's counts
    deadline = time.monotonic() + 30
    while api.get(f"/v1/jobs/{ok.json()['id']}", headers=bearer(DELTA)).json()["state"] in (
        "queued",
        "running",
    ):
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_host_allow_list_and_cors(live: LiveServer) -> None:
    api = live.client
    r = api.get("/v1/jobs", headers={**bearer(DELTA), "Host": "evil.example"})
    assert_problem(r, 400, "INVALID_HOST")
    assert "location" not in r.headers
    # CORS: the configured origin gets a preflight answer (without a key) and headers
    pre = api.options(
        "/v1/jobs/x/cancel",
        headers={
            "Origin": "https://fleet.example",
            "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "authorization",
        },
    )
    assert pre.status_code == 200, pre.text
    assert pre.headers["access-control-allow-origin"] == "https://fleet.example"
    other = api.options(
        "/v1/jobs/x/cancel",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in other.headers
    simple = api.get("/v1/jobs", headers={**bearer(DELTA), "Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in simple.headers


def test_openapi_declares_the_security_schemes(live: LiveServer) -> None:
    schema = live.client.get("/openapi.json").json()
    schemes = schema["components"]["securitySchemes"]
    assert schemes["bearerKey"]["scheme"] == "bearer"
    assert schemes["headerKey"] == {"type": "apiKey", "in": "header", "name": "X-API-Key"}
    plan = schema["paths"]["/v1/plan"]["post"]
    assert {"bearerKey": []} in plan["security"] and "401" in plan["responses"]
    assert "security" not in schema["paths"]["/livez"]["get"]


def test_request_id_is_echoed_or_generated(live: LiveServer) -> None:
    r = live.client.get("/livez", headers={"X-Request-ID": "fleet-42.a"})
    assert r.headers["x-request-id"] == "fleet-42.a"
    generated = live.client.get("/livez").headers["x-request-id"]
    assert len(generated) == 16 and int(generated, 16) >= 0
    junk = live.client.get("/livez", headers={"X-Request-ID": "bad id\twith spaces"})
    assert junk.headers["x-request-id"] != "bad id\twith spaces"
    r = live.client.get("/v1/jobs", headers={"X-Request-ID": "rid-401"})  # errors too
    assert r.status_code == 401 and r.headers["x-request-id"] == "rid-401"


def samples(live: LiveServer) -> dict[str, list[Any]]:
    r = live.client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    found: dict[str, list[Any]] = {}
    for family in text_string_to_metric_families(r.text):
        found.setdefault(family.name, []).extend(family.samples)
    return found


def value(found: dict[str, list[Any]], name: str, **labels: str) -> float:
    return sum(
        s.value
        for family in found.values()
        for s in family
        if s.name == name and all(s.labels.get(k) == v for k, v in labels.items())
    )


def test_metrics_in_prometheus_text_format(live: LiveServer) -> None:
    before = samples(live)
    api = live.client
    assert (
        api.post("/v1/plan", json=grid_request("astar"), headers=bearer(DELTA)).status_code == 200
    )
    bad = api.post(
        "/v1/plan", json=grid_request("astar", start=[99.0, 99.0]), headers=bearer(DELTA)
    )
    assert bad.status_code == 422
    job = api.post("/v1/jobs", json=grid_request("dijkstra"), headers=bearer(DELTA)).json()
    deadline = time.monotonic() + 30
    while api.get(f"/v1/jobs/{job['id']}", headers=bearer(DELTA)).json()["state"] != "succeeded":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    after = samples(live)

    def grew(name: str, **labels: str) -> float:
        return value(after, name, **labels) - value(before, name, **labels)

    assert grew("planner_http_requests_total", route="/v1/plan", status="200") == 1
    assert grew("planner_http_requests_total", route="/v1/plan", status="422") == 1
    assert grew("planner_http_requests_total", route="/v1/jobs/{job_id}", status="200") >= 1
    assert grew("planner_http_request_duration_seconds_count", route="/v1/plan") == 2
    assert grew("planner_plans_total", algorithm="astar", status="SOLVED") == 1
    assert grew("planner_plans_total", algorithm="astar", status="START_OUTSIDE_MAP") == 1
    assert grew("planner_plans_total", algorithm="dijkstra", status="SOLVED") == 1
    assert grew("planner_planning_seconds_count", algorithm="astar") == 2
    assert grew("planner_jobs_finished_total", state="succeeded") == 1
    assert value(after, "planner_workers_alive") == 2
    assert value(after, "planner_queue_depth") == 0
    assert "planner_worker_restarts_total" in {s.name for f in after.values() for s in f}
    assert {s.labels["state"] for s in after["planner_jobs"]} >= {"queued", "running"}
