"""Issue 12, item 2 against ``python -m service`` itself (its uvicorn, its connection guard)
under a low fd limit: idle connections, slow-loris headers and bodies, oversize bodies in
bounded memory, JSON access logs with the request id. Every case is bounded in time."""

from __future__ import annotations

import json
import os
import resource
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from tests.service.conftest import free_port
from tests.service.maps import grid_request

REPO = Path(__file__).resolve().parents[2]
FD_LIMIT = 1024


def _low_fd_limit() -> None:
    resource.setrlimit(resource.RLIMIT_NOFILE, (FD_LIMIT, FD_LIMIT))


class Service:
    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.log_path = tmp / "service.log"
        env = {
            **os.environ,
            "PLANNER_DB": str(tmp / "jobs.sqlite3"),
            "PLANNER_PORT": str(self.port),
            "PLANNER_WORKERS": "2",
            "PLANNER_LOG_FORMAT": "json",
            "PLANNER_HEADER_TIMEOUT_S": "2",
            "PLANNER_BODY_TIMEOUT_S": "2",
            "PLANNER_MAX_BODY_BYTES": str(16 * 1024 * 1024),
            # one 14 MiB body at a time; the others wait (long enough on a loaded machine)
            "PLANNER_BODY_BUDGET_BYTES": str(16 * 1024 * 1024),
            "PLANNER_BODY_WAIT_S": "60",
        }
        self.log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service"],
            cwd=REPO,
            env=env,
            stdout=self.log,
            stderr=self.log,
            preexec_fn=_low_fd_limit,
        )
        self.url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 120
        while True:
            assert self.proc.poll() is None, self.log_path.read_text()[-3000:]
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "service did not become ready"
            time.sleep(0.1)

    def rss_mib(self) -> float:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        raise AssertionError("no VmRSS")

    def lines(self) -> list[dict[str, object]]:
        out = []
        for raw in self.log_path.read_text().splitlines():
            try:
                out.append(json.loads(raw))
            except ValueError:
                pass
        return out

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    running = Service(tmp_path_factory.mktemp("connections"))
    try:
        yield running
    finally:
        running.stop()


def answered_quickly(url: str, path: str, timeout_s: float = 5.0) -> int:
    started = time.monotonic()
    with httpx.Client(timeout=timeout_s) as client:
        if path == "/v1/plan":
            status = client.post(url + path, json=grid_request("astar")).status_code
        else:
            status = client.get(url + path).status_code
    assert time.monotonic() - started < timeout_s
    return status


def test_1100_idle_connections_under_a_1024_fd_limit(service: Service) -> None:
    idle: list[socket.socket] = []
    try:
        for _ in range(1100):
            try:
                idle.append(socket.create_connection(("127.0.0.1", service.port), timeout=5))
            except OSError:  # this test process's own fd limit
                break
        assert len(idle) >= 1000
        time.sleep(0.3)
        for path in ("/livez", "/readyz", "/v1/plan"):
            assert answered_quickly(service.url, path) == 200, path
    finally:
        for sock in idle:
            sock.close()
    text = service.log_path.read_text()
    assert "Too many open files" not in text
    assert len(text.splitlines()) < 200  # no log flood


def test_slow_loris_headers_get_408_and_are_closed(service: Service) -> None:
    sock = socket.create_connection(("127.0.0.1", service.port), timeout=10)
    started = time.monotonic()
    try:
        sock.sendall(b"GET /livez HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        data = b""
        for _ in range(10):  # one header byte a second would never finish
            try:
                sock.sendall(b"X")
            except OSError:
                break
            try:
                sock.settimeout(0.9)  # 2 s header timeout: its answer arrives while we wait
                chunk = sock.recv(4096)
            except TimeoutError:
                continue
            except ConnectionResetError:
                break
            if not chunk:
                break
            data += chunk
        elapsed = time.monotonic() - started
    finally:
        sock.close()
    assert data.startswith(b"HTTP/1.1 408"), data[:200]
    assert b"REQUEST_TIMEOUT" in data and elapsed < 6


def test_a_stalled_body_gets_408(service: Service) -> None:
    body = json.dumps(grid_request("astar")).encode()
    sock = socket.create_connection(("127.0.0.1", service.port), timeout=10)
    started = time.monotonic()
    try:
        sock.sendall(
            b"POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            + f"Content-Length: {len(body)}\r\n\r\n".encode()
            + body[:10]
        )
        data = b""
        while chunk := sock.recv(4096):  # until the service closes the connection
            data += chunk
    finally:
        sock.close()
    assert data.startswith(b"HTTP/1.1 408"), data[:200]
    assert b"REQUEST_TIMEOUT" in data and time.monotonic() - started < 6


def budget_gauges(url: str) -> tuple[float, float]:
    """(held bytes, waiting bodies) of the body budget, from /metrics."""
    found: dict[str, float] = {}
    for family in text_string_to_metric_families(httpx.get(url + "/metrics", timeout=5).text):
        for sample in family.samples:
            found[sample.name] = float(sample.value)
    return found["planner_body_budget_held_bytes"], found["planner_body_budget_waiting"]


def test_over_limit_polygon_bodies_are_refused_in_bounded_memory(service: Service) -> None:
    """Six 14 MiB bodies of a 1.2 M-vertex polygon at once, under a 16 MiB body budget: they
    are read one at a time (the others wait: never more than the budget held), every one is
    LIMIT_EXCEEDED from the streaming pre-count (no parse tree), the API process's peak RSS
    grows by less than 160 MiB, and /livez keeps answering (under 2 s on a loaded 2-core
    machine).
    ``python benchmarks/oversize.py`` (load 3 on 2 cores): +53 MiB with this budget, +203 MiB
    without one (``PLANNER_BODY_BUDGET_BYTES=0``); +297 MiB before bodies were buffered in one
    growing buffer; 1.35 GiB before the pre-count."""
    ring = [[i % 997 + 0.5, i % 991 + 0.5] for i in range(1_200_000)]
    body = json.dumps(
        {
            "map": {"kind": "polygons", "bounds": [0, 0, 1000, 1000], "obstacles": [ring]},
            "start": [0.5, 0.5],
            "goal": [999.5, 999.5],
            "algorithm": "visibility_graph",
        },
        separators=(",", ":"),
    ).encode()
    assert 14 * 2**20 < len(body) < 16 * 2**20
    before = service.rss_mib()
    peak = before
    results: list[int] = []

    def send() -> None:
        with httpx.Client(timeout=120) as client:
            r = client.post(
                service.url + "/v1/plan", content=body, headers={"content-type": "application/json"}
            )
            results.append(r.status_code)
            results.append(0 if r.json()["code"] == "LIMIT_EXCEEDED" else -1)

    threads = [threading.Thread(target=send) for _ in range(6)]
    for thread in threads:
        thread.start()
    livez: list[float] = []
    held: list[float] = []
    waiting: list[float] = []
    deadline = time.monotonic() + 120
    while any(t.is_alive() for t in threads):
        assert time.monotonic() < deadline, "six bodies took over 2 minutes"
        started = time.monotonic()
        assert httpx.get(service.url + "/livez", timeout=5).status_code == 200
        livez.append(time.monotonic() - started)
        peak = max(peak, service.rss_mib())
        now_held, now_waiting = budget_gauges(service.url)
        held.append(now_held)
        waiting.append(now_waiting)
        time.sleep(0.05)
    for thread in threads:
        thread.join()
    assert sorted(results) == [0] * 6 + [422] * 6
    assert max(held) <= 16 * 2**20 and max(waiting) >= 1, (max(held), max(waiting))
    assert peak - before < 160, (before, peak)
    assert max(livez) < 2.0, max(livez)  # a shared 2-core machine; 2.5 s before the pre-count


def test_json_access_lines_carry_the_request_id(service: Service) -> None:
    r = httpx.post(
        service.url + "/v1/plan",
        json=grid_request("astar", start=[99.0, 99.0]),
        headers={"X-Request-ID": "trace-77"},
    )
    assert r.status_code == 422 and r.headers["x-request-id"] == "trace-77"
    deadline = time.monotonic() + 5
    while True:
        mine = [line for line in service.lines() if line.get("request_id") == "trace-77"]
        if mine or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    [access] = [line for line in mine if line["logger"] == "service.access"]
    assert access["status"] == 422 and access["problem_code"] == "START_OUTSIDE_MAP"
    assert access["path"] == "/v1/plan" and access["latency_ms"] > 0
    startup = [line["message"] for line in service.lines() if line["logger"] == "service"]
    assert any("planning pool ready" in str(m) for m in startup)  # the service's INFO lines
    assert any("OPEN" in str(m) for m in startup)  # and the loud one: no keys configured
