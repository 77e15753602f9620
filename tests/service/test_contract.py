"""Issue 12, item 6: the published schema states what the server enforces, checked through the
real app and pool: map.kind required, rows/cells oneOf, the cursor bound, full Allow on 405,
quiet SSE disconnects, and a bounded schemathesis run (every check, 0 failures)."""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service.conftest import LiveServer, make_settings
from tests.service.maps import grid_request
from tests.service.test_jobs import long_request

KEY = "contract-key"
SCHEMATHESIS_SECONDS = int(os.environ.get("PLANNER_SCHEMATHESIS_SECONDS", "120"))


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    db = tmp_path_factory.mktemp("contract") / "jobs.sqlite3"
    server = LiveServer(
        make_settings(
            db=str(db),
            max_ants_x_iterations=1_000_000,
            access_log=False,
            api_keys=KEY,
            rate_limit_per_s=0,
            max_queue=512,
            max_queued_jobs_per_key=512,
        )
    )
    with server:
        server.client.headers["Authorization"] = f"Bearer {KEY}"
        yield server


def test_schema_states_kind_one_of_and_cursor_bound(live: LiveServer) -> None:
    schema = live.client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    grid = components["GridMap"]
    assert "kind" in grid["required"] and "default" not in grid["properties"]["kind"]
    assert grid["oneOf"] == [{"required": ["rows"]}, {"required": ["cells"]}]
    assert "null" not in str(grid["properties"]["rows"])
    assert "kind" in components["PolygonMap"]["required"]
    [cursor] = [
        p for p in schema["paths"]["/v1/jobs"]["get"]["parameters"] if p["name"] == "cursor"
    ]
    assert cursor["schema"]["maximum"] == 2**63 - 1


def test_the_server_enforces_what_the_schema_says(live: LiveServer) -> None:
    api = live.client
    no_kind = grid_request("astar")
    del no_kind["map"]["kind"]
    r = api.post("/v1/plan", json=no_kind)
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "map.kind", r.text
    null_cells = grid_request("astar")
    null_cells["map"]["cells"] = None  # read as absent: the rows are the one encoding
    assert api.post("/v1/plan", json=null_cells).status_code == 200
    neither = grid_request("astar")
    del neither["map"]["rows"]
    assert api.post("/v1/plan", json=neither).status_code == 422
    both = grid_request("astar")
    both["map"]["cells"] = [[0]]
    assert api.post("/v1/plan", json=both).status_code == 422
    assert api.get("/v1/jobs", params={"cursor": str(2**63 - 1)}).status_code == 200
    r = api.get("/v1/jobs", params={"cursor": str(2**63)})
    assert r.status_code == 422 and r.json()["code"] == "VALIDATION_ERROR"


def test_every_answer_of_the_body_layers_is_documented(live: LiveServer) -> None:
    """An over-limit or non-JSON body is refused before any route runs, so every operation that
    takes a body documents 413 and 415 (a schema-valid 400 kB job once got an undocumented 413)."""
    schema = live.client.get("/openapi.json").json()
    operations = [
        (path, method, op)
        for path, item in schema["paths"].items()
        for method, op in item.items()
        if "requestBody" in op
    ]
    assert {path for path, _, _ in operations} >= {"/v1/plan", "/v1/jobs", "/v1/mapf"}
    too_big = b'{"pad": "' + b"x" * 200_001 + b'"}'  # TEST_LIMITS max_body_bytes = 200_000
    for path, method, op in operations:
        headers = {"Content-Type": "application/json"}
        r = live.client.request(method, path, content=too_big, headers=headers)
        assert r.status_code == 413 and r.json()["code"] == "CONTENT_TOO_LARGE", (path, r.text)
        r = live.client.request(method, path, content=b"x,y", headers={"Content-Type": "text/csv"})
        assert r.status_code in (413, 415, 422), (path, r.status_code)
        for status in (413, r.status_code):
            assert str(status) in op["responses"], (path, status, sorted(op["responses"]))


@pytest.mark.parametrize(
    ("path", "methods"),
    [
        ("/v1/jobs/some-id", "DELETE, GET, HEAD"),
        ("/v1/jobs", "GET, HEAD, POST"),
        ("/v1/plan", "POST"),
    ],
)
def test_405_lists_every_allowed_method(live: LiveServer, path: str, methods: str) -> None:
    r = live.client.put(path, json={})
    assert r.status_code == 405 and r.json()["code"] == "METHOD_NOT_ALLOWED"
    assert r.headers["allow"] == methods


def test_an_sse_client_disconnect_is_quiet(
    live: LiveServer, caplog: pytest.LogCaptureFixture
) -> None:
    api = live.client
    job = api.post("/v1/jobs", json=long_request(20.0)).json()
    with caplog.at_level(logging.INFO):
        with api.stream("GET", f"/v1/jobs/{job['id']}/events") as stream:
            for line in stream.iter_lines():
                if line.startswith("event: progress"):
                    break
        time.sleep(1.0)  # the server notices the hang-up
        api.post(f"/v1/jobs/{job['id']}/cancel")
        time.sleep(0.3)
    noisy = [r for r in caplog.records if r.levelno >= logging.WARNING or r.exc_info]
    assert noisy == [], [r.getMessage() for r in noisy]


@pytest.mark.slow  # ~2.5 min: scripts/test runs it as its own step
def test_schemathesis_finds_no_failure(live: LiveServer, tmp_path: Path) -> None:
    """Every check schemathesis has, against every operation, for a bounded time."""
    binary = shutil.which("schemathesis", path=str(Path(sys.executable).parent))
    if binary is None:
        pytest.skip("schemathesis is not installed: pip install -e '.[dev]'")
    url = f"http://127.0.0.1:{live.port}/openapi.json"
    result = subprocess.run(
        [
            binary,
            "--config-file",
            str(Path(__file__).with_name("schemathesis.toml")),
            "run",
            url,
            "--checks",
            "all",
            "--max-examples",
            "30",
            "--max-time",
            str(SCHEMATHESIS_SECONDS),
            "--request-timeout",
            "60",
            "--max-response-time",
            "60",  # a shared 2-core machine: MAPF searches sometimes pass 10 s
            "--seed",
            os.environ.get("PLANNER_SCHEMATHESIS_SEED", "12"),
            "--workers",
            "2",
            "--suppress-health-check",
            "all",
            "--header",
            f"Authorization: Bearer {KEY}",
        ],
        capture_output=True,
        text=True,
        timeout=SCHEMATHESIS_SECONDS + 120,
        cwd=tmp_path,
    )
    (tmp_path / "schemathesis.txt").write_text(result.stdout)
    # Lines cut to 300 characters: a failing case's curl line can carry a 400 kB body, which
    # would otherwise push the status code and the check's name out of the report.
    report = "\n".join(line[:300] for line in result.stdout.splitlines())[-8000:]
    # 0 failures of any check, every generated case passed. Schemathesis's own "Schema
    # Error"s (it rewrites the 3.1 tuple ``prefixItems`` of two response models into a form
    # its validator refuses) and flaky-generation "Runtime Error"s are errors of the tool,
    # not findings, and are reported but not failed on.
    assert "Failures:" not in result.stdout, report
    counts = re.search(r"(\d+) generated, (\d+) passed", result.stdout)
    assert counts is not None and counts.group(1) == counts.group(2), report
    assert int(counts.group(1)) >= 1000, report
