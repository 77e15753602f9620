"""Soak: ``python -m service`` under a steady mixed load at ~80 % of its measured capacity.

Starts ``python -m service`` (2 workers, API keys on, JSON logs, a fresh SQLite store in a
temporary directory), measures its capacity for the mix below with 8 closed-loop clients for
``--probe-seconds``, then sends requests open-loop (Poisson arrivals) at ``--load`` (0.8) of
that rate for ``--minutes`` (default 30):

  70 %  A* on a 32x32 grid through POST /v1/plan
  10 %  aco_hybrid (10 ants x 20 iterations) through POST /v1/plan
  15 %  A* as a job: POST /v1/jobs, then GET until it is final
   5 %  GET /v1/algorithms

Reported: the RSS of the service and its descendants (API process, forkserver, workers)
sampled every ``--sample-seconds`` (first, last, max, and the growth from the first sample
after the warm-up minute to the last), errors (any answer other than the expected 200/202, a
job that did not succeed, a transport error), arrivals skipped because 256 requests were
already unanswered (the service fell behind), and p50/p99/max latency per kind. Every
submitted job is read back at the end. Exit status 1 on any error.

    python benchmarks/soak.py [--minutes 30]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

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
MAX_IN_FLIGHT = 256  # open-loop arrivals beyond this many unanswered requests are skipped
MIX = [("astar", 0.70), ("aco", 0.10), ("job", 0.15), ("algorithms", 0.05)]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def tree_rss_mib(pid: int) -> float:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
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


class Stats:
    def __init__(self) -> None:
        self.latency: dict[str, list[float]] = {name: [] for name, _ in MIX}
        self.errors: list[str] = []
        self.jobs: list[str] = []


async def one(client: httpx.AsyncClient, kind: str, stats: Stats) -> None:
    started = time.perf_counter()
    try:
        if kind == "astar":
            r = await client.post("/v1/plan", json=ASTAR)
            ok = r.status_code == 200
        elif kind == "aco":
            r = await client.post("/v1/plan", json=ACO)
            ok = r.status_code == 200
        elif kind == "algorithms":
            r = await client.get("/v1/algorithms")
            ok = r.status_code == 200
        else:
            r = await client.post("/v1/jobs", json=ASTAR)
            ok = r.status_code == 202
            if ok:
                job_id = r.json()["id"]
                stats.jobs.append(job_id)
                for _ in range(600):
                    state = (await client.get(f"/v1/jobs/{job_id}")).json()["state"]
                    if state in ("succeeded", "failed", "cancelled"):
                        break
                    await asyncio.sleep(0.02)
                ok = state == "succeeded"
        if not ok:
            stats.errors.append(f"{kind}: {r.status_code} {r.text[:160]}")
    except httpx.HTTPError as exc:
        stats.errors.append(f"{kind}: {type(exc).__name__} {exc}")
    stats.latency[kind].append((time.perf_counter() - started) * 1000.0)


def pick(rng: random.Random) -> str:
    x = rng.random()
    for name, share in MIX:
        if x < share:
            return name
        x -= share
    return MIX[0][0]


async def probe(url: str, seconds: float) -> float:
    """Requests per second of the mix with 8 closed-loop clients."""
    stats = Stats()
    done = 0
    deadline = time.monotonic() + seconds
    headers = {"Authorization": f"Bearer {KEY}"}

    async def client_loop(seed: int) -> None:
        nonlocal done
        rng = random.Random(seed)
        async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60) as client:
            while time.monotonic() < deadline:
                await one(client, pick(rng), stats)
                done += 1

    await asyncio.gather(*(client_loop(i) for i in range(8)))
    if stats.errors:
        print("probe errors:", stats.errors[:5])
    return done / seconds


async def soak(url: str, rate: float, minutes: float, pid: int, sample_s: float) -> int:
    stats = Stats()
    rss: list[tuple[float, float]] = []
    headers = {"Authorization": f"Bearer {KEY}"}
    rng = random.Random(12)
    limits = httpx.Limits(max_connections=64, max_keepalive_connections=32)
    started = time.monotonic()
    end = started + minutes * 60
    tasks: set[asyncio.Task[None]] = set()
    late = 0
    async with httpx.AsyncClient(
        base_url=url, headers=headers, timeout=60, limits=limits
    ) as client:
        next_sample = started
        next_arrival = started
        while (now := time.monotonic()) < end:
            if now >= next_sample:
                rss.append((now - started, tree_rss_mib(pid)))
                next_sample += sample_s
            if now >= next_arrival and len(tasks) >= MAX_IN_FLIGHT:
                late += 1  # the service fell behind: do not pile up an unbounded backlog
                next_arrival += rng.expovariate(rate)
                await asyncio.sleep(0.005)
                continue
            if now >= next_arrival:
                task = asyncio.create_task(one(client, pick(rng), stats))
                tasks.add(task)
                task.add_done_callback(tasks.discard)
                next_arrival += rng.expovariate(rate)
                continue
            await asyncio.sleep(min(next_arrival, next_sample) - now)
        await asyncio.gather(*tasks)
        rss.append((time.monotonic() - started, tree_rss_mib(pid)))
        lost = 0
        for job_id in stats.jobs:
            r = await client.get(f"/v1/jobs/{job_id}")
            if r.status_code != 200 or r.json()["state"] != "succeeded":
                lost += 1
    total = sum(len(v) for v in stats.latency.values())
    print(
        f"\n{total} requests in {minutes:g} min ({total / (minutes * 60):.1f}/s), "
        f"{len(stats.jobs)} jobs ({lost} not succeeded on read-back), "
        f"{len(stats.errors)} errors, {late} arrivals skipped (over {MAX_IN_FLIGHT} in flight)"
    )
    for line in stats.errors[:10]:
        print("  error:", line)
    print(f"{'kind':12s} {'n':>7s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}")
    every: list[float] = []
    for kind, values in stats.latency.items():
        if values:
            every.extend(values)
            q = statistics.quantiles(values, n=100) if len(values) > 1 else values * 99
            print(f"{kind:12s} {len(values):7d} {q[49]:8.1f} {q[98]:8.1f} {max(values):8.1f}")
    if len(every) > 1:
        q = statistics.quantiles(every, n=100)
        print(f"{'all':12s} {len(every):7d} {q[49]:8.1f} {q[98]:8.1f} {max(every):8.1f}")
    print("RSS of the service tree (MiB), every sample:")
    print("  " + ", ".join(f"{t / 60:.1f}m {m:.0f}" for t, m in rss))
    warm = [m for t, m in rss if t >= 60] or [m for _, m in rss]
    print(
        f"  first {rss[0][1]:.0f}, after warm-up {warm[0]:.0f}, last {rss[-1][1]:.0f}, "
        f"max {max(m for _, m in rss):.0f}; growth after warm-up {rss[-1][1] - warm[0]:+.0f}"
    )
    return 1 if stats.errors or lost or late else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--load", type=float, default=0.8, help="fraction of the capacity")
    parser.add_argument("--probe-seconds", type=float, default=20.0)
    parser.add_argument("--sample-seconds", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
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
    }
    log = open(f"{folder}/service.log", "wb")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=ROOT, env=env, stdout=log, stderr=log
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180
        while True:
            try:
                if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                sys.exit(f"service did not start; see {folder}/service.log")
            time.sleep(0.2)
        capacity = asyncio.run(probe(url, args.probe_seconds))
        rate = capacity * args.load
        print(
            f"capacity {capacity:.1f} requests/s of the mix (8 closed-loop clients, "
            f"{args.probe_seconds:g} s); soaking at {rate:.1f}/s for {args.minutes:g} min"
        )
        status = asyncio.run(soak(url, rate, args.minutes, proc.pid, args.sample_seconds))
        size = Path(f"{folder}/service.log").stat().st_size
        print(f"service log: {size / 1024:.0f} KiB ({folder}/service.log)")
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
