"""POST /v1/plan latency over loopback vs the same planner called in-process.

Compares: p50/p99 wall time of ``POST /v1/plan`` (A*, Moving AI random-64-64-10, its longest
scenario line) against ``planners.runner.run`` on the same problem in this process. The server
is ``python -m service`` started by this script on a free port with 2 workers; two clients over
loopback, one request at a time, alternating with one in-process run so that all see the same
machine load: a lean keep-alive socket client (the service's overhead) and ``httpx`` (adds the
client library's own ~0.8 ms). Target: p50 overhead <= 2 ms (lean client).

    python benchmarks/service.py [--requests 500]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import httpx

from planners.grid import GridEnv
from planners.problem import Problem
from planners.runner import run, warm_up

ROOT = Path(__file__).resolve().parents[1]
MOVINGAI = ROOT / "tests" / "data" / "movingai"
MAP = "random-64-64-10"


def load_problem() -> tuple[list[str], tuple[float, float], tuple[float, float], float]:
    lines = (MOVINGAI / f"{MAP}.map").read_text().splitlines()
    rows = lines[lines.index("map") + 1 :]
    scen = (MOVINGAI / f"{MAP}-even-1.scen").read_text().splitlines()[1:]
    fields = max((line.split("\t") for line in scen), key=lambda f: float(f[8]))
    sx, sy, gx, gy = (int(v) for v in fields[4:8])
    h = len(rows)
    start = (sx + 0.5, h - sy - 0.5)
    goal = (gx + 0.5, h - gy - 0.5)
    return rows, start, goal, float(fields[8])


def percentile(samples: list[float], q: float) -> float:
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_server(access_log: bool) -> tuple[subprocess.Popen[bytes], int]:
    port = free_port()
    env = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_WORKERS": "2",
        "PLANNER_ACCESS_LOG": "true" if access_log else "false",
        "PLANNER_LOG_LEVEL": "warning",
        "PLANNER_DB": str(ROOT / ".bench" / f"service-{port}.sqlite3"),
    }
    return subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env), port


def wait_ready(client: httpx.Client, server: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 120
    while True:
        try:
            if client.get("/readyz").status_code == 200:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline or server.poll() is not None:
            raise RuntimeError("the service did not start")
        time.sleep(0.2)


class LeanClient:
    """A blocking keep-alive HTTP/1.1 client over one socket (TCP_NODELAY): it costs a few
    tens of microseconds per request, so its time is almost all the service's. httpx costs
    ~0.8 ms of client CPU per request on this machine, which is the client's, not the
    service's; both are measured."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buffer = b""

    def post(self, path: str, body: bytes) -> int:
        head = (
            f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\n\r\n"
        )
        self.sock.sendall(head.encode() + body)
        while b"\r\n\r\n" not in self.buffer:
            self.buffer += self.sock.recv(65536)
        header, self.buffer = self.buffer.split(b"\r\n\r\n", 1)
        lines = header.decode("latin-1").split("\r\n")
        fields = dict(line.split(":", 1) for line in lines[1:])
        length = int(next(v for k, v in fields.items() if k.lower() == "content-length"))
        while len(self.buffer) < length:
            self.buffer += self.sock.recv(65536)
        self.buffer = self.buffer[length:]
        return int(lines[0].split()[1])

    def close(self) -> None:
        self.sock.close()


def measure(
    problem: Problem, body: dict[str, object], n: int, access_log: bool
) -> tuple[list[float], list[float], list[float]]:
    """Alternate one in-process run, one lean-client request and one httpx request, so all
    three see the same machine load."""
    server, port = start_server(access_log)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
            warm_up()
            wait_ready(client, server)
            lean = LeanClient(port)
            payload = json.dumps(body).encode()
            headers = {"content-type": "application/json"}
            local: list[float] = []
            remote: list[float] = []
            remote_httpx: list[float] = []
            for i in range(n + 20):  # the first 20 rounds warm caches and connections
                t0 = time.perf_counter()
                run("astar", problem, seed=0)
                t1 = time.perf_counter()
                status = lean.post("/v1/plan", payload)
                t2 = time.perf_counter()
                r = client.post("/v1/plan", content=payload, headers=headers)
                t3 = time.perf_counter()
                r.raise_for_status()
                if status != 200:
                    raise RuntimeError(f"POST /v1/plan answered {status}")
                if i >= 20:
                    local.append((t1 - t0) * 1000)
                    remote.append((t2 - t1) * 1000)
                    remote_httpx.append((t3 - t2) * 1000)
            lean.close()
            return local, remote, remote_httpx
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=500)
    parser.add_argument("--access-log", action="store_true", help="keep uvicorn's access log")
    args = parser.parse_args()
    rows, start, goal, optimum = load_problem()
    problem = Problem(GridEnv.from_rows(rows), start, goal)
    body = {
        "map": {"kind": "grid", "rows": rows},
        "start": list(start),
        "goal": list(goal),
        "algorithm": "astar",
        "seed": 0,
    }
    print(f"map {MAP} ({len(rows)}x{len(rows[0])}), start {start}, goal {goal}, "
          f"Moving AI optimum {optimum:.6f}; {args.requests} sequential requests")  # fmt: skip
    result = run("astar", problem, seed=0)
    print(f"A* length {result.length:.6f}")
    (ROOT / ".bench").mkdir(exist_ok=True)
    local, remote, remote_httpx = measure(problem, body, args.requests, args.access_log)
    p50_l, p99_l = statistics.median(local), percentile(local, 99)
    print(f"in-process planners.runner.run  : p50 {p50_l:7.3f} ms   p99 {p99_l:7.3f} ms")
    for name, samples in (("lean client", remote), ("httpx", remote_httpx)):
        p50_r, p99_r = statistics.median(samples), percentile(samples, 99)
        print(f"POST /v1/plan, {name:<16}: p50 {p50_r:7.3f} ms   p99 {p99_r:7.3f} ms   "
              f"p50 overhead {p50_r - p50_l:.3f} ms (ratio {p50_r / p50_l:.2f}x)")  # fmt: skip
    overhead = statistics.median(remote) - p50_l
    verdict = "meets" if overhead <= 2.0 else "MISSES"
    print(f"service p50 overhead (lean client) {overhead:.3f} ms; {verdict} the 2 ms target")


if __name__ == "__main__":
    main()
