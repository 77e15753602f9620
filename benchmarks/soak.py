"""Soak: ``python -m service`` under a steady mixed load at ~80 % of its measured capacity.

Starts ``python -m service`` (2 workers, API keys on, JSON logs, a fresh SQLite store in a
temporary directory), then

1. **measures its capacity** for the mix below with a closed-loop ramp: 1, 2, 4, 8, ... clients
   (``--step-seconds`` each, after a warm-up), until two steps in a row raise the throughput by
   less than 5 %; the capacity is the best step's operations per second;
2. **holds ``--load`` (0.8) of it** for ``--minutes`` (default 30): open-loop Poisson arrivals,
   each sent on a free keep-alive connection of a pool (opened as needed, at most
   ``--connections``); an arrival that finds none free waits for one, and its latency counts
   from its arrival, so a service (or client) falling behind shows in the latencies and in the
   achieved rate, never hidden by a client that slows down with it.

The mix (one *operation* each):

  70 %  A* on a 32x32 grid through POST /v1/plan
  10 %  aco_hybrid (10 ants x 20 iterations) through POST /v1/plan
  15 %  A* as a job: POST /v1/jobs, then its Server-Sent Events (GET /v1/jobs/{id}/events)
        to the end of the stream, which must carry a result
   5 %  GET /v1/algorithms

The client speaks HTTP/1.1 on asyncio streams with every request's bytes built once: 0.19 ms
of client CPU per ``POST /v1/plan`` against httpx's 1.36 ms (7x; ``--client-cost`` measures
both, load average 13.5 on the 2-core development machine). On the 2 cores the service
shares with it, the old httpx-based open-loop version could not deliver 80 % of what the
service can do.

Reported: per ramp step the throughput and latencies; for the soak the target and achieved
rate, operations and HTTP requests, errors (any answer other than the expected 200/202 or a
plan that is not SOLVED, a job that did not succeed, a transport error), arrivals dropped
(over ``MAX_PENDING`` waiting: the run failed), p50/p99/max latency per kind and over all,
the RSS of the service and its descendants (API process, forkserver, workers) every
``--sample-seconds``, and the load average. Every submitted job is read back at the end. The
last block, "summary", is written to be pasted into the README. Exit status 1 on any error.

    python benchmarks/soak.py [--minutes 30] [--json soak.json]
    python benchmarks/soak.py --client-cost     # client CPU per request: httpx vs this one
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
KEY = "soak-key"
ROWS = [("." * 2 + "#" * 26 + "." * 4) if r % 8 == 4 else "." * 32 for r in range(32)]
ASTAR = {
    "map": {"kind": "grid", "rows": ROWS},
    "start": [0.5, 31.5],
    "goal": [31.5, 0.5],
    "algorithm": "astar",
}
ACO = {**ASTAR, "algorithm": "aco_hybrid", "params": {"ants": 10, "iterations": 20}, "seed": 1}
MIX = [("astar", 0.70), ("aco", 0.10), ("job", 0.15), ("algorithms", 0.05)]
KINDS = [name for name, _ in MIX]
MAX_PENDING = 4096  # arrivals waiting for a connection beyond this are dropped (run failed)
IDLE_MAX_S = 5.0  # idle connections older than this are not reused (the service's header
# timeout, 10 s, closes a connection that sends nothing after a response)
SUCCEEDED = b'"state":"succeeded"'


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _children() -> dict[int, list[int]]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    return children


def cpu_seconds(pid: int) -> tuple[float, float]:
    """(CPU seconds of ``pid`` itself, of all its descendants), user + system."""
    tick = os.sysconf("SC_CLK_TCK")

    def own(p: int) -> float:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(fields[11]) + int(fields[12])) / tick

    children = _children()
    below, todo = 0.0, list(children.get(pid, []))
    while todo:
        current = todo.pop()
        todo.extend(children.get(current, []))
        below += own(current)
    return own(pid), below


def tree_rss_mib(pid: int) -> float:
    """RSS of ``pid`` and all its descendants, MiB."""
    children = _children()
    total, todo = 0, [pid]
    while todo:
        current = todo.pop()
        todo.extend(children.get(current, []))
        try:
            for line in Path(f"/proc/{current}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024


# -- a small HTTP/1.1 keep-alive client --------------------------------------------------------


class StaleConnection(Exception):
    """The server had closed an idle connection before the request was sent on it."""


class Conn:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer
        self.used = 0
        self.idle_since = time.monotonic()

    def close(self) -> None:
        self.writer.close()


async def read_response(reader: asyncio.StreamReader) -> tuple[int, bytes, bool]:
    """(status, body, the server closes the connection)."""
    try:
        head = await reader.readuntil(b"\r\n\r\n")
    except asyncio.IncompleteReadError as exc:
        if not exc.partial:
            raise StaleConnection from None
        raise
    lines = head.split(b"\r\n")
    status = int(lines[0].split(b" ", 2)[1])
    length: int | None = None
    chunked = close = False
    for line in lines[1:]:
        name, _, value = line.partition(b":")
        name = name.strip().lower()
        value = value.strip().lower()
        if name == b"content-length":
            length = int(value)
        elif name == b"transfer-encoding":
            chunked = b"chunked" in value
        elif name == b"connection":
            close = value == b"close"
    if chunked:
        parts = []
        while True:
            size = int((await reader.readuntil(b"\r\n")).split(b";")[0], 16)
            if size == 0:
                await reader.readuntil(b"\r\n")
                break
            parts.append(await reader.readexactly(size))
            await reader.readexactly(2)
        return status, b"".join(parts), close
    if length is None:
        return status, await reader.read(), True
    return status, await reader.readexactly(length), close


class Pool:
    """Keep-alive connections, opened as needed up to ``size``; requests beyond wait (FIFO)."""

    def __init__(self, host: str, port: int, size: int) -> None:
        self.host, self.port, self.size = host, port, size
        self.idle: list[Conn] = []
        self.open = 0
        self.opened = 0  # connections opened in all
        self.waiters: deque[asyncio.Future[Conn | None]] = deque()
        self.requests = 0

    async def _connect(self) -> Conn:
        reader, writer = await asyncio.open_connection(self.host, self.port, limit=1 << 22)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.opened += 1
        return Conn(reader, writer)

    async def acquire(self) -> Conn:
        while self.idle:
            conn = self.idle.pop()
            if time.monotonic() - conn.idle_since < IDLE_MAX_S and not conn.reader.at_eof():
                return conn
            conn.close()  # the service may have closed it (header timeout): a fresh one
            self.open -= 1
        if self.open < self.size:
            self.open += 1
            try:
                return await self._connect()
            except BaseException:
                self.open -= 1
                raise
        future: asyncio.Future[Conn | None] = asyncio.get_running_loop().create_future()
        self.waiters.append(future)
        handed = await future
        if handed is None:  # a connection was closed: open a new one in its place
            try:
                return await self._connect()
            except BaseException:
                self.open -= 1
                raise
        return handed

    def release(self, conn: Conn, reusable: bool) -> None:
        if not reusable:
            conn.close()
        while self.waiters:
            waiter = self.waiters.popleft()
            if not waiter.done():
                waiter.set_result(conn if reusable else None)  # None: the waiter opens one
                return
        if reusable:
            conn.idle_since = time.monotonic()
            self.idle.append(conn)
        else:
            self.open -= 1

    async def call(self, raw: bytes) -> tuple[int, bytes]:
        """Send one prepared request; (status, body). A connection the server closed while
        idle is replaced and the request sent again (it was never received)."""
        for attempt in range(2):
            conn = await self.acquire()
            try:
                conn.writer.write(raw)
                status, body, close = await read_response(conn.reader)
            except StaleConnection:
                self.release(conn, False)
                if attempt == 0 and conn.used > 0:
                    continue
                raise ConnectionError("connection closed before any answer") from None
            except BaseException:
                self.release(conn, False)
                raise
            conn.used += 1
            self.requests += 1
            self.release(conn, not close)
            return status, body
        raise AssertionError("unreachable")

    def close(self) -> None:
        for conn in self.idle:
            conn.close()
        self.idle.clear()


def request_bytes(port: int, method: str, path: str, body: Any = None) -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAuthorization: Bearer {KEY}\r\n"
    data = b""
    if body is not None:
        data = json.dumps(body, separators=(",", ":")).encode()
        head += f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
    return head.encode() + b"\r\n" + data


# -- the mix -----------------------------------------------------------------------------------


@dataclass
class Stats:
    latency: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in KINDS})
    errors: list[str] = field(default_factory=list)
    error_count: int = 0
    by_cause: dict[str, int] = field(default_factory=dict)  # "kind status CODE" -> count
    jobs: list[str] = field(default_factory=list)

    def error(self, text: str, body: bytes = b"") -> None:
        self.error_count += 1
        if len(self.errors) < 20:
            self.errors.append(text)
        found = re.search(rb'"code": ?"([A-Z_]+)"', body)
        cause = " ".join(text.split()[:2]).rstrip(":")
        if found:
            cause += f" {found.group(1).decode()}"
        self.by_cause[cause] = self.by_cause.get(cause, 0) + 1

    @property
    def operations(self) -> int:
        return sum(len(v) for v in self.latency.values())


class Mix:
    def __init__(self, pool: Pool, events: Pool, port: int) -> None:
        self.pool = pool
        self.events = events  # the SSE streams' own connections (one per job, while it lasts)
        self.port = port
        self.raw = {
            "astar": request_bytes(port, "POST", "/v1/plan", ASTAR),
            "aco": request_bytes(port, "POST", "/v1/plan", ACO),
            "job": request_bytes(port, "POST", "/v1/jobs", ASTAR),
            "algorithms": request_bytes(port, "GET", "/v1/algorithms"),
        }

    async def run(self, kind: str, stats: Stats, since: float) -> None:
        """One operation; its latency counts from ``since`` (its arrival)."""
        try:
            status, body = await self.pool.call(self.raw[kind])
            if kind == "job":
                ok = status == 202
                if not ok:
                    stats.error(f"job: POST {status} {body[:160]!r}", body)
                else:
                    job_id = json.loads(body)["id"]
                    stats.jobs.append(job_id)
                    ok = await self._until_final(job_id, stats)
            elif kind == "algorithms":
                ok = status == 200
            else:
                ok = status == 200 and b'"status":"SOLVED"' in body
            if not ok and kind != "job":
                stats.error(f"{kind}: {status} {body[:160]!r}", body)
        except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
            stats.error(f"{kind}: {type(exc).__name__} {exc}")
        stats.latency[kind].append((time.monotonic() - since) * 1000.0)

    async def _until_final(self, job_id: str, stats: Stats) -> bool:
        """Follow the job's events to the end of the stream (it closes once the job ended)."""
        raw = request_bytes(self.port, "GET", f"/v1/jobs/{job_id}/events")
        status, body = await self.events.call(raw)
        if status != 200:
            stats.error(f"job-events: GET {status} {body[:160]!r}", body)
            return False
        if b"event: result" in body and b"event: error" not in body:
            return True
        stats.error(f"job-final: {job_id} {body[-300:]!r}", body)
        return False


def pick(rng: random.Random) -> str:
    x = rng.random()
    for name, share in MIX:
        if x < share:
            return name
        x -= share
    return MIX[0][0]


def quantiles(values: list[float]) -> tuple[float, float, float]:
    """(p50, p99, max)."""
    if not values:
        return (float("nan"),) * 3
    if len(values) == 1:
        return values[0], values[0], values[0]
    q = statistics.quantiles(values, n=100)
    return q[49], q[98], max(values)


# -- phases ------------------------------------------------------------------------------------


async def closed_loop(mix: Mix, clients: int, seconds: float, seed: int) -> tuple[float, Stats]:
    """Operations per second with ``clients`` closed-loop clients for ``seconds``."""
    stats = Stats()
    deadline = time.monotonic() + seconds

    async def client(n: int) -> None:
        rng = random.Random(seed * 1000 + n)
        while time.monotonic() < deadline:
            await mix.run(pick(rng), stats, time.monotonic())

    started = time.monotonic()
    await asyncio.gather(*(client(n) for n in range(clients)))
    return stats.operations / (time.monotonic() - started), stats


async def ramp(mix: Mix, step_s: float, max_clients: int, pid: int) -> tuple[float, int, list[str]]:
    """(capacity in operations/s, clients at the best step, report lines). Per step also the
    CPU per operation and the share of a core of the API process, of its workers (all its
    descendants) and of this client: a flat CPU per operation with small shares means the
    machine, not the service, set the step's throughput."""
    await closed_loop(mix, 4, min(5.0, step_s), seed=0)  # warm-up: caches, connections
    lines = [
        f"{'clients':>7s} {'ops/s':>8s} {'p50 ms':>8s} {'p99 ms':>8s} {'errors':>6s}   "
        "CPU ms/op (share of a core): API, workers, client; load average"
    ]
    print(lines[0], flush=True)
    best, best_clients, flat = 0.0, 1, 0
    clients = 1
    while clients <= max_clients:
        api0, workers0 = cpu_seconds(pid)
        client0, started = time.process_time(), time.monotonic()
        rate, stats = await closed_loop(mix, clients, step_s, seed=clients)
        api1, workers1 = cpu_seconds(pid)
        client1, elapsed = time.process_time(), time.monotonic() - started
        every = [v for values in stats.latency.values() for v in values]
        p50, p99, _ = quantiles(every)
        n = max(1, stats.operations)
        cpu = ", ".join(
            f"{1000 * used / n:.2f} ({used / elapsed:.0%})"
            for used in (api1 - api0, workers1 - workers0, client1 - client0)
        )
        lines.append(
            f"{clients:7d} {rate:8.1f} {p50:8.1f} {p99:8.1f} {stats.error_count:6d}   "
            f"{cpu}; {os.getloadavg()[0]:.1f}"
        )
        print(lines[-1], flush=True)
        if rate > best * 1.05:
            flat = 0
        else:
            flat += 1
        if rate > best:
            best, best_clients = rate, clients
        if flat >= 2:
            break
        clients *= 2
    return best, best_clients, lines


@dataclass
class Soak:
    target: float
    seconds: float
    stats: Stats
    rss: list[tuple[float, float]]
    load: list[tuple[float, float]]
    queue: list[tuple[float, float, float]]
    dropped: int
    http_requests: int
    lost_jobs: int


async def queue_sample(mix: Mix, at: float, into: list[tuple[float, float, float]]) -> None:
    """The service's queue depth (plans and jobs waiting for a pool slot) and its queued jobs,
    from /metrics."""
    try:
        status, body = await mix.pool.call(request_bytes(mix.port, "GET", "/metrics"))
    except OSError:
        return
    depth = re.search(rb"^planner_queue_depth ([0-9.e+]+)$", body, re.M)
    queued = re.search(rb'^planner_jobs\{state="queued"\} ([0-9.e+]+)$', body, re.M)
    if status == 200 and depth is not None:
        into.append((at, float(depth.group(1)), float(queued.group(1)) if queued else 0.0))


async def hold(mix: Mix, rate: float, minutes: float, pid: int, sample_s: float) -> Soak:
    """Open-loop Poisson arrivals at ``rate`` for ``minutes``."""
    stats = Stats()
    rss: list[tuple[float, float]] = []
    load: list[tuple[float, float]] = []
    queue: list[tuple[float, float, float]] = []  # (t, plans and jobs waiting, queued jobs)
    rng = random.Random(12)
    tasks: set[asyncio.Task[None]] = set()
    dropped = 0
    requests_before = mix.pool.requests + mix.events.requests
    started = time.monotonic()
    end = started + minutes * 60
    next_sample = started
    next_arrival = started + rng.expovariate(rate)
    sampling: asyncio.Task[float] | None = None
    sampled_at = 0.0
    while (now := time.monotonic()) < end:
        if now >= next_sample and sampling is None:
            sampling = asyncio.create_task(asyncio.to_thread(tree_rss_mib, pid))
            sampled_at = now - started
            next_sample += sample_s
        if sampling is not None and sampling.done():
            rss.append((sampled_at, sampling.result()))
            load.append((sampled_at, os.getloadavg()[0]))
            sampling = None
            tasks_queue = asyncio.create_task(queue_sample(mix, sampled_at, queue))
            tasks.add(tasks_queue)
            tasks_queue.add_done_callback(tasks.discard)
        while next_arrival <= now:
            if len(tasks) >= MAX_PENDING:
                dropped += 1
            else:
                task = asyncio.create_task(mix.run(pick(rng), stats, next_arrival))
                tasks.add(task)
                task.add_done_callback(tasks.discard)
            next_arrival += rng.expovariate(rate)
        await asyncio.sleep(max(0.0, min(next_arrival, next_sample) - time.monotonic()))
    elapsed = time.monotonic() - started
    if tasks:
        await asyncio.gather(*tasks)
    rss.append((time.monotonic() - started, await asyncio.to_thread(tree_rss_mib, pid)))
    http_requests = mix.pool.requests + mix.events.requests - requests_before
    lost = 0
    for job_id in stats.jobs:  # every accepted job, read back
        status, body = await mix.pool.call(request_bytes(mix.port, "GET", f"/v1/jobs/{job_id}"))
        if status != 200 or SUCCEEDED not in body:
            lost += 1
    return Soak(rate, elapsed, stats, rss, load, queue, dropped, http_requests, lost)


def report(
    capacity: float, best_clients: int, ramp_lines: list[str], soak: Soak, args: Any
) -> dict[str, Any]:
    stats = soak.stats
    ops = stats.operations
    achieved = ops / soak.seconds
    print(
        f"\nsoak: {soak.seconds / 60:.1f} min at target {soak.target:.1f} ops/s: "
        f"{ops} operations ({achieved:.1f}/s, {100 * achieved / soak.target:.1f} % of the "
        f"target), {soak.http_requests} HTTP requests ({soak.http_requests / soak.seconds:.1f}/s), "
        f"{len(stats.jobs)} jobs ({soak.lost_jobs} not succeeded on read-back), "
        f"{stats.error_count} errors, {soak.dropped} arrivals dropped"
    )
    for cause, count in sorted(stats.by_cause.items(), key=lambda item: -item[1]):
        print(f"  {count:7d} x {cause}")
    for line in stats.errors[:5]:
        print("  e.g.", line)
    print(f"{'kind':12s} {'n':>8s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}")
    kinds: dict[str, Any] = {}
    every: list[float] = []
    for kind, values in [*stats.latency.items(), ("all", every)]:
        if kind != "all":
            every.extend(values)
        p50, p99, top = quantiles(values)
        kinds[kind] = {"n": len(values), "p50_ms": p50, "p99_ms": p99, "max_ms": top}
        print(f"{kind:12s} {len(values):8d} {p50:8.1f} {p99:8.1f} {top:8.1f}")
    rss = soak.rss
    print(f"RSS of the service tree (MiB), every {args.sample_seconds:g} s:")
    print("  " + ", ".join(f"{t / 60:.1f}m {m:.0f}" for t, m in rss))
    if soak.queue:
        print("queue depth (plans and jobs waiting for a pool slot / of them queued jobs):")
        print("  " + ", ".join(f"{t / 60:.1f}m {d:.0f}/{j:.0f}" for t, d, j in soak.queue))
    warm = [m for t, m in rss if t >= 60] or [m for _, m in rss]
    growth = rss[-1][1] - warm[0]
    loads = [v for _, v in soak.load] or [os.getloadavg()[0]]
    status = "OK" if not (stats.error_count or soak.lost_jobs or soak.dropped) else "FAILED"
    summary = [
        f"- load: {achieved:.1f} ops/s achieved of a {soak.target:.1f} ops/s target "
        f"({100 * achieved / soak.target:.1f} %) = {args.load:.0%} of the measured capacity "
        f"{capacity:.1f} ops/s (closed-loop ramp, best at {best_clients} clients); "
        f"{soak.seconds / 60:.0f} min, {ops:,} operations, {soak.http_requests:,} HTTP requests",
        f"- errors: {stats.error_count}"
        + (
            " ("
            + ", ".join(f"{n} {c}" for c, n in sorted(stats.by_cause.items(), key=lambda i: -i[1]))
            + ")"
            if stats.by_cause
            else ""
        )
        + f"; arrivals dropped: {soak.dropped}; jobs: "
        f"{len(stats.jobs):,}, {len(stats.jobs) - soak.lost_jobs:,} succeeded on read-back",
        "- latency p50 / p99 ms (from arrival): "
        + "; ".join(
            f"{k} {v['p50_ms']:.1f} / {v['p99_ms']:.0f}" for k, v in kinds.items() if v["n"]
        ),
        f"- RSS of the service tree: first {rss[0][1]:.0f} MiB, after the first minute "
        f"{warm[0]:.0f}, last {rss[-1][1]:.0f}, max {max(m for _, m in rss):.0f} "
        f"(growth after the first minute {growth:+.0f} MiB; {len(rss)} samples)",
        f"- machine: {os.cpu_count()} CPUs, {args.workers} workers, client and service on the "
        f"same machine; load average during the soak {min(loads):.1f}–{max(loads):.1f}",
        f"- result: {status}",
    ]
    print("\nsummary (for the README; `python benchmarks/soak.py" + args.command_tail + "`):")
    print("\n".join(summary))
    return {
        "capacity_ops_s": capacity,
        "best_clients": best_clients,
        "ramp": ramp_lines,
        "target_ops_s": soak.target,
        "achieved_ops_s": achieved,
        "seconds": soak.seconds,
        "operations": ops,
        "http_requests": soak.http_requests,
        "errors": stats.error_count,
        "error_samples": stats.errors,
        "errors_by_cause": stats.by_cause,
        "dropped": soak.dropped,
        "jobs": len(stats.jobs),
        "jobs_not_succeeded": soak.lost_jobs,
        "latency": kinds,
        "rss_mib": rss,
        "loadavg": soak.load,
        "queue": soak.queue,
        "summary": summary,
        "ok": status == "OK",
    }


async def client_cost(port: int, n: int = 3000) -> None:
    """Client CPU (process time) per ``POST /v1/plan``, one at a time: httpx and ours."""
    import httpx  # only here: the soak itself does not use it

    async with httpx.AsyncClient(
        base_url=f"http://127.0.0.1:{port}", headers={"Authorization": f"Bearer {KEY}"}
    ) as client:
        for _ in range(50):
            await client.post("/v1/plan", json=ASTAR)
        started = time.process_time()
        for _ in range(n):
            await client.post("/v1/plan", json=ASTAR)
        theirs = (time.process_time() - started) / n * 1000.0
    pool = Pool("127.0.0.1", port, 1)
    raw = request_bytes(port, "POST", "/v1/plan", ASTAR)
    for _ in range(50):
        await pool.call(raw)
    started = time.process_time()
    for _ in range(n):
        await pool.call(raw)
    ours = (time.process_time() - started) / n * 1000.0
    pool.close()
    print(
        f"client CPU per POST /v1/plan ({n}, one at a time): httpx {theirs:.3f} ms, this "
        f"client {ours:.3f} ms ({theirs / ours:.1f}x); load average {os.getloadavg()[0]:.1f}"
    )


async def run(args: Any, port: int, pid: int) -> dict[str, Any]:
    pool = Pool("127.0.0.1", port, args.connections)
    events = Pool("127.0.0.1", port, 512)
    mix = Mix(pool, events, port)
    try:
        print(f"capacity: closed-loop ramp, {args.step_seconds:g} s per step", flush=True)
        capacity, best_clients, lines = await ramp(mix, args.step_seconds, args.max_clients, pid)
        rate = capacity * args.load
        print(
            f"capacity {capacity:.1f} ops/s (best at {best_clients} clients); holding "
            f"{args.load:.0%} = {rate:.1f} ops/s for {args.minutes:g} min",
            flush=True,
        )
        soak = await hold(mix, rate, args.minutes, pid, args.sample_seconds)
        return report(capacity, best_clients, lines, soak, args)
    finally:
        pool.close()
        events.close()


def wait_ready(port: int, proc: subprocess.Popen[bytes], folder: str) -> None:
    deadline = time.monotonic() + 180

    async def ready() -> bool:
        pool = Pool("127.0.0.1", port, 1)
        try:
            status, _ = await pool.call(request_bytes(port, "GET", "/readyz"))
            return status == 200
        except OSError:
            return False
        finally:
            pool.close()

    while not asyncio.run(ready()):
        if proc.poll() is not None or time.monotonic() > deadline:
            sys.exit(f"service did not start; see {folder}/service.log")
        time.sleep(0.2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--load", type=float, default=0.8, help="fraction of the capacity")
    parser.add_argument("--step-seconds", type=float, default=10.0, help="per ramp step")
    parser.add_argument("--max-clients", type=int, default=64, help="largest ramp step")
    parser.add_argument("--connections", type=int, default=64, help="soak connection pool")
    parser.add_argument("--sample-seconds", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the results here")
    parser.add_argument(
        "--client-cost", action="store_true", help="only compare the client CPU per request"
    )
    args = parser.parse_args()
    args.command_tail = "".join(f" {a}" for a in sys.argv[1:])
    port = free_port()
    folder = tempfile.mkdtemp(prefix="soak-")
    env = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_WORKERS": str(args.workers),
        "PLANNER_DB": f"{folder}/jobs.sqlite3",
        "PLANNER_API_KEYS": KEY,
        "PLANNER_RATE_LIMIT_PER_S": "0",
        "PLANNER_LOG_FORMAT": "json",
        "PLANNER_MAX_QUEUE": "256",
        "PLANNER_MAX_QUEUED_JOBS_PER_KEY": "256",
        "PLANNER_KEEP_ALIVE_S": "75",
    }
    print(f"load average before the start: {os.getloadavg()[0]:.1f}", flush=True)
    log = open(f"{folder}/service.log", "wb")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=ROOT, env=env, stdout=log, stderr=log
    )
    status = 1
    try:
        wait_ready(port, proc, folder)
        if args.client_cost:
            asyncio.run(client_cost(port))
            status = 0
            return
        result = asyncio.run(run(args, port, proc.pid))
        size = Path(f"{folder}/service.log").stat().st_size
        print(f"service log: {size / 1024:.0f} KiB ({folder}/service.log)")
        if args.json is not None:
            args.json.write_text(json.dumps(result, indent=1) + "\n")
        status = 0 if result["ok"] else 1
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
    sys.exit(status)


if __name__ == "__main__":
    main()
