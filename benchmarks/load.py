"""Load: concurrent clients against ``python -m service`` vs the same plans in a bare pool.

Starts ``python -m service`` (``PLANNER_WORKERS``=2 by default, a fresh SQLite job store in a
temporary directory, loopback only) and drives ``--clients`` concurrent closed-loop clients
(each sends its next plan when its last one is answered) in four cases, ``--seconds``/4 each:

  astar/plan   small A* plans through POST /v1/plan
  astar/jobs   the same through POST /v1/jobs, each awaited on its SSE stream (events)
  aco/plan     small ant-colony plans (aco_hybrid) through POST /v1/plan
  aco/jobs     the same through jobs

Beside it (``*/bare``) the same plans run through a bare ``ProcessPoolExecutor`` of the same
size (numba warmed, the Problem built once, the PlanResult sent back; no HTTP, no JSON, no
store) with as many tasks in flight as there are clients. Every case runs in ``--rounds``
slices that alternate with the bare pool's, so that other load on the machine weighs on both
sides alike.

Every job id is read back at the end: "lost" counts jobs that are missing or not
``succeeded``, and GET /v1/jobs must list exactly the submitted jobs. Peak memory is the
largest sum of VmRSS over the server process and all its descendants (forkserver, pool
workers), sampled from /proc every 50 ms. The default client is a lean keep-alive HTTP/1.1
client (the load generator shares the CPUs with the server; httpx costs ~2 ms of CPU per
request), ``--client httpx`` uses httpx.AsyncClient instead.

Target: zero errors and lost jobs; HTTP throughput >= 50 % of the bare pool's for A*.

Run: ``.venv/bin/python benchmarks/load.py`` (``--seconds 30 --clients 8 --workers 2``)
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners.problem import Budget, PlanResult, Status  # noqa: E402
from planners.registry import REGISTRY  # noqa: E402
from planners.runner import run, warm_up  # noqa: E402
from schemas.requests import parse_request  # noqa: E402
from service.convert import to_problem  # noqa: E402

ACO = "aco_hybrid" if "aco_hybrid" in REGISTRY else "aco"


def astar_map() -> list[str]:
    """32 x 32 grid, 20 % random obstacles (rng 0), corners kept free."""
    blocked = np.random.default_rng(0).random((32, 32)) < 0.2
    blocked[0, 0] = blocked[-1, -1] = False
    return ["".join("#" if b else "." for b in row) for row in blocked]


def aco_map() -> list[str]:
    """30 x 30 grid with four staggered walls (a path exists around every wall end)."""
    return [("." * 2 + "#" * 26 + "." * 2) if r % 6 == 3 else "." * 30 for r in range(30)]


MOVINGAI = ROOT / "tests" / "data" / "movingai"


def movingai_astar() -> dict[str, Any]:
    """Moving AI random-64-64-10, its longest scenario line (as benchmarks/service.py)."""
    lines = (MOVINGAI / "random-64-64-10.map").read_text().splitlines()
    rows = lines[lines.index("map") + 1 :]
    scen = (MOVINGAI / "random-64-64-10-even-1.scen").read_text().splitlines()[1:]
    fields = max((line.split("\t") for line in scen), key=lambda f: float(f[8]))
    sx, sy, gx, gy = (int(v) for v in fields[4:8])
    h = len(rows)  # Moving AI (x, y) is (column, row from the top); world y points up
    return {"map": {"kind": "grid", "rows": rows}, "start": [sx + 0.5, h - sy - 0.5],
            "goal": [gx + 0.5, h - gy - 0.5], "algorithm": "astar", "seed": 1}  # fmt: skip


def requests(astar: str = "random32") -> dict[str, dict[str, Any]]:
    small = {
        "map": {"kind": "grid", "rows": astar_map()},
        "start": [0.5, 31.5],
        "goal": [31.5, 0.5],
        "algorithm": "astar",
        "seed": 1,
    }
    return {
        "astar": small if astar == "random32" else movingai_astar(),
        "aco": {
            "map": {"kind": "grid", "rows": aco_map()},
            "start": [0.5, 29.5],
            "goal": [29.5, 0.5],
            "algorithm": ACO,
            "params": {"ants": 10, "iterations": 20},
            "seed": 1,
        },
    }


# -- measuring ---------------------------------------------------------------------------------


@dataclass
class Phase:
    name: str
    latencies: list[float] = field(default_factory=list)
    errors: int = 0
    elapsed: float = 0.0
    job_ids: list[str] = field(default_factory=list)
    lost: int | None = None
    cpu: dict[str, float] = field(default_factory=dict)  # CPU seconds by process group

    def add_cpu(self, before: dict[str, float], after: dict[str, float]) -> None:
        for key in after:
            self.cpu[key] = self.cpu.get(key, 0.0) + after[key] - before.get(key, 0.0)

    def cpu_row(self) -> str:
        n = max(1, len(self.latencies))
        per = "  ".join(f"{k} {1000 * v / n:.2f}" for k, v in self.cpu.items())
        return f"{self.name:<12} CPU ms per plan: {per}"

    @property
    def throughput(self) -> float:
        return len(self.latencies) / self.elapsed if self.elapsed else 0.0

    def quantile_ms(self, q: float) -> float:
        if not self.latencies:
            return float("nan")
        xs = sorted(self.latencies)
        return 1000.0 * xs[min(len(xs) - 1, int(q * len(xs)))]

    def row(self) -> str:
        lost = "-" if self.lost is None else str(self.lost)
        return (
            f"{self.name:<12} {len(self.latencies):>6} {self.throughput:>9.1f} "
            f"{self.quantile_ms(0.5):>9.2f} {self.quantile_ms(0.99):>9.2f} "
            f"{self.errors:>6} {lost:>5}"
        )


HEADER = (
    f"{'case':<12} {'done':>6} {'plans/s':>9} {'p50 ms':>9} {'p99 ms':>9} {'errors':>6} {'lost':>5}"
)


def cpu_seconds(pid: int) -> float:
    """utime + stime of one process (all its threads)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def cpu_snapshot(server: int, pool: concurrent.futures.ProcessPoolExecutor) -> dict[str, float]:
    """CPU seconds so far: API process, its pool, bare pool workers, this load generator."""
    bare = list(getattr(pool, "_processes", {}) or {})
    return {
        "api": cpu_seconds(server),
        "api-pool": sum(cpu_seconds(p) for p in descendants(server)),
        "bare-pool": sum(cpu_seconds(p) for p in bare),
        "driver": time.process_time(),
    }


def rss_kib(pid: int) -> int:
    """VmRSS of ``pid`` and all its descendants (KiB)."""
    total = 0
    for p in [pid, *descendants(pid)]:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total


def store_latency(n: int = 500) -> str:
    """p50/p99 of the SQLite store's create and update, each through its thread, as awaited."""
    from service.store import JobRecord, JobState, SqliteJobStore

    async def measure() -> str:
        with tempfile.TemporaryDirectory(prefix="store-") as tmp:
            store = SqliteJobStore(Path(tmp) / "jobs.sqlite3")
            await store.open()
            request = requests()["astar"]
            creates, updates = [], []
            for i in range(n):
                record = JobRecord(str(i), "astar", request, "digest", idempotency_key=f"k{i}")
                t0 = time.perf_counter()
                await store.create(record)
                t1 = time.perf_counter()
                record.state, record.result = JobState.SUCCEEDED, {"path": [[0.5, 0.5]] * 64}
                await store.update(record)
                creates.append(t1 - t0)
                updates.append(time.perf_counter() - t1)
            await store.close()

        def q(xs: list[float], f: float) -> float:
            return 1000 * sorted(xs)[int(f * (len(xs) - 1))]

        return (
            f"job store (SQLite, WAL, synchronous=NORMAL) awaited from the loop, {n} jobs: "
            f"create p50 {q(creates, 0.5):.3f} ms p99 {q(creates, 0.99):.3f} ms; "
            f"update p50 {q(updates, 0.5):.3f} ms p99 {q(updates, 0.99):.3f} ms"
        )

    return asyncio.run(measure())


class MemorySampler(threading.Thread):
    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.peak, self.stopped = pid, 0, threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(0.05):
            self.peak = max(self.peak, rss_kib(self.pid))


# -- the HTTP side -----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_service(workers: int, db: Path, log: Path) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    env = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_HOST": "127.0.0.1",
        "PLANNER_WORKERS": str(workers),
        "PLANNER_DB": str(db),
        "PLANNER_ACCESS_LOG": "false",
        "PLANNER_LOG_LEVEL": "warning",
        "PLANNER_MAX_QUEUE": "1024",
    }
    out = log.open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=ROOT, env=env, stdout=out, stderr=out
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"service exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(base + "/readyz", timeout=5).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("service did not become ready")
        time.sleep(0.1)


class RawClient:
    """A lean keep-alive HTTP/1.1 client (one connection per simulated client), so that the
    load generator, which shares the CPUs with the server, costs far less than httpx."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def request(self, method: str, path: str, body: bytes = b"") -> tuple[int, bytes]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        head = (
            f"{method} {path} HTTP/1.1\r\nHost: {self.host}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
        )
        self.writer.write(head.encode() + body)
        status = int((await self.reader.readline()).split()[1])
        length, chunked = 0, False
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode().partition(":")
            if name.lower() == "content-length":
                length = int(value)
            elif name.lower() == "transfer-encoding" and "chunked" in value:
                chunked = True
        if not chunked:
            return status, await self.reader.readexactly(length)
        parts = []
        while size := int((await self.reader.readline()).strip(), 16):
            parts.append(await self.reader.readexactly(size))
            await self.reader.readexactly(2)
        await self.reader.readexactly(2)
        return status, b"".join(parts)

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def raw_plan(client: RawClient, body: bytes) -> bool:
    status, answer = await client.request("POST", "/v1/plan", body)
    return status == 200 and json.loads(answer)["status"] == "SOLVED"


async def raw_job(client: RawClient, body: bytes, phase: Phase) -> bool:
    status, answer = await client.request("POST", "/v1/jobs", body)
    if status != 202:
        return False
    job_id = json.loads(answer)["id"]
    phase.job_ids.append(job_id)
    status, stream = await client.request("GET", f"/v1/jobs/{job_id}/events")
    events = [line for line in stream.decode().splitlines() if line.startswith("event: ")]
    return status == 200 and bool(events) and events[-1] == "event: result"


async def one_plan(client: httpx.AsyncClient, body: dict[str, Any]) -> bool:
    r = await client.post("/v1/plan", json=body)
    return r.status_code == 200 and r.json()["status"] == "SOLVED"


async def one_job(client: httpx.AsyncClient, body: dict[str, Any], phase: Phase) -> bool:
    r = await client.post("/v1/jobs", json=body)
    if r.status_code != 202:
        return False
    job_id = r.json()["id"]
    phase.job_ids.append(job_id)
    outcome = ""
    async with client.stream("GET", f"/v1/jobs/{job_id}/events") as stream:
        async for line in stream.aiter_lines():
            if line.startswith("event: "):
                outcome = line.removeprefix("event: ")  # ends as "result" or "error"
    return outcome == "result"


async def drive(
    base: str,
    phase: Phase,
    body: dict[str, Any],
    kind: str,
    seconds: float,
    clients: int,
    lean: bool,
) -> None:
    stop_at = time.perf_counter() + seconds
    encoded = json.dumps(body).encode()
    host, port = base.removeprefix("http://").split(":")
    limits = httpx.Limits(max_connections=2 * clients, max_keepalive_connections=2 * clients)

    async def loop(client: httpx.AsyncClient) -> None:
        raw = RawClient(host, int(port))
        try:
            while time.perf_counter() < stop_at:
                t0 = time.perf_counter()
                try:
                    if lean:
                        work = (
                            raw_plan(raw, encoded)
                            if kind == "plan"
                            else raw_job(raw, encoded, phase)
                        )
                    else:
                        work = (
                            one_plan(client, body)
                            if kind == "plan"
                            else one_job(client, body, phase)
                        )
                    ok = await work
                except (httpx.HTTPError, OSError, asyncio.IncompleteReadError, ValueError):
                    ok = False
                if ok:
                    phase.latencies.append(time.perf_counter() - t0)
                else:
                    phase.errors += 1
        finally:
            await raw.close()

    async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as client:
        t0 = time.perf_counter()
        await asyncio.gather(*(loop(client) for _ in range(clients)))
        phase.elapsed += time.perf_counter() - t0


def audit_jobs(base: str, phases: list[Phase]) -> int:
    """Read every job back; returns how many jobs the list holds."""
    with httpx.Client(base_url=base, timeout=60) as client:
        for phase in phases:
            if not phase.job_ids:
                continue
            lost = 0
            for job_id in phase.job_ids:
                r = client.get(f"/v1/jobs/{job_id}")
                if r.status_code != 200 or r.json()["state"] != "succeeded":
                    lost += 1
            phase.lost = lost
        listed, cursor = 0, None
        while True:
            params: dict[str, Any] = {"limit": 500, **({"cursor": cursor} if cursor else {})}
            page = client.get("/v1/jobs", params=params).json()
            listed += len(page["items"])
            cursor = page["next_cursor"]
            if cursor is None:
                return listed


# -- the bare pool -----------------------------------------------------------------------------


def _bare_plan(name: str, problem: Any, params: dict[str, Any], seed: int) -> PlanResult:
    return run(name, problem, params, seed=seed, budget=Budget(60.0))  # the whole result back


def bare_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    ctx = multiprocessing.get_context("forkserver")
    pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx, initializer=warm_up)
    list(pool.map(time.sleep, [0.0] * workers))  # every worker started and warmed
    return pool


def bare_slice(
    pool: concurrent.futures.ProcessPoolExecutor,
    body: dict[str, Any],
    phase: Phase,
    seconds: float,
    in_flight_max: int,
) -> None:
    """Keep ``in_flight_max`` copies of the plan in the pool for ``seconds``."""
    request = parse_request(body)
    args = (request.algorithm, to_problem(request), request.params.model_dump(), 1)
    stop_at = time.perf_counter() + seconds
    in_flight: dict[concurrent.futures.Future[PlanResult], float] = {}
    t0 = time.perf_counter()
    while in_flight or time.perf_counter() < stop_at:
        while len(in_flight) < in_flight_max and time.perf_counter() < stop_at:
            in_flight[pool.submit(_bare_plan, *args)] = time.perf_counter()
        done, _ = concurrent.futures.wait(in_flight, return_when="FIRST_COMPLETED")
        for future in done:
            started = in_flight.pop(future)
            if future.result().status is Status.SOLVED:
                phase.latencies.append(time.perf_counter() - started)
            else:
                phase.errors += 1
    phase.elapsed += time.perf_counter() - t0


# -- main --------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="HTTP time (4 cases)")
    parser.add_argument("--clients", type=int, default=8, help="concurrent clients / in flight")
    parser.add_argument("--workers", type=int, default=2, help="pool size (both sides)")
    parser.add_argument(
        "--client", choices=["raw", "httpx"], default="raw", help="load generator's HTTP client"
    )
    parser.add_argument(
        "--astar",
        choices=["random32", "movingai64"],
        default="random32",
        help="A* map: 32x32 random 20 %% (default) or Moving AI random-64-64-10 (longest line)",
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help="slices per phase, interleaved with the bare pool"
    )
    args = parser.parse_args()
    per_phase = args.seconds / 4
    slice_s = per_phase / args.rounds
    lean = args.client == "raw"
    bodies = requests(args.astar)

    # HTTP and bare-pool slices alternate, so that other load on the machine hits both alike.
    phases = {f"{c}/{k}": Phase(f"{c}/{k}") for c in bodies for k in ("plan", "jobs", "bare")}
    with tempfile.TemporaryDirectory(prefix="load-") as tmp:
        proc, base = start_service(args.workers, Path(tmp) / "jobs.sqlite3", Path(tmp) / "log")
        sampler = MemorySampler(proc.pid)
        sampler.start()
        pool = bare_pool(args.workers)
        try:
            idle_kib = rss_kib(proc.pid)
            for case, body in bodies.items():
                for _ in range(args.rounds):
                    for kind in ("plan", "jobs"):
                        phase = phases[f"{case}/{kind}"]
                        before = cpu_snapshot(proc.pid, pool)
                        asyncio.run(drive(base, phase, body, kind, slice_s, args.clients, lean))
                        phase.add_cpu(before, cpu_snapshot(proc.pid, pool))
                    phase = phases[f"{case}/bare"]
                    before = cpu_snapshot(proc.pid, pool)
                    bare_slice(pool, body, phase, slice_s, args.clients)
                    phase.add_cpu(before, cpu_snapshot(proc.pid, pool))
            listed = audit_jobs(base, list(phases.values()))
        finally:
            pool.shutdown()
            sampler.stopped.set()
            sampler.join()
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()

    submitted = sum(len(p.job_ids) for p in phases.values())
    print(
        f"load: {args.clients} concurrent {args.client} clients, {per_phase:g} s per case "
        f"({args.rounds} slices interleaved with the bare pool's), "
        f"pool of {args.workers} on {os.cpu_count()} CPUs, loopback; A*: {args.astar}; "
        f"ACO: {ACO} ants=10 iterations=20, 30x30 grid"
    )
    print(HEADER)
    for phase in phases.values():
        print(phase.row())
    for phase in phases.values():
        print(phase.cpu_row())
    print(
        f"server RSS (with pool): idle {idle_kib / 1024:.0f} MiB, "
        f"peak {sampler.peak / 1024:.0f} MiB"
    )
    print(f"jobs submitted {submitted}, listed by GET /v1/jobs {listed}")
    print(store_latency())
    by_name = phases
    for case in ("astar", "aco"):
        for kind in ("plan", "jobs"):
            ratio = by_name[f"{case}/{kind}"].throughput / max(
                1e-9, by_name[f"{case}/bare"].throughput
            )
            print(f"{case}/{kind} throughput / bare pool: {ratio:.2f}")
    errors = sum(p.errors for p in phases.values())
    lost = sum(p.lost or 0 for p in phases.values()) + abs(listed - submitted)
    astar_ratio = by_name["astar/plan"].throughput / max(1e-9, by_name["astar/bare"].throughput)
    ok = errors == 0 and lost == 0 and astar_ratio >= 0.5
    print(f"target (0 errors, 0 lost, A* HTTP >= 50 % of bare): {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
