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

Scale-out (issue 16): ``--backend local,dask --store sqlite,postgres --replicas 1,2`` runs every
combination side by side in one run (each its own service, all started first; their slices
interleave with each other's and the bare pool's). ``local``/``sqlite``/1 is always among them,
as the anchor. ``postgres`` is a throwaway cluster (``tests/postgres.py``: ``initdb`` in a temp
folder, a free port, fsync off as in the tests, so its commits are an upper bound) with one
fresh database per combination. ``--replicas 2`` runs two API processes on one database with
``--workers`` split between them (local pools), or on one shared Dask cluster of ``--workers``
workers (``python -m service.dask_cluster`` scheduler and workers, as deployed), the clients
split between the replicas; SQLite cannot be shared, so it has no 2-replica combination. With
``dask`` among the backends, the Dask per-task overhead is measured first (``--overhead-tasks``):
the same tiny A* task (3 x 3 grid, ~0.25 ms of planning) through ``LocalBackend.run`` and
``DaskBackend.run`` (two workers each, in this process), interleaved in slices; overhead = Dask's
median latency minus the local pool's, one task at a time, and the same for the wall time per
task with 8 tasks in flight (saturation); the same cluster also runs the task as an ordinary
Dask task through the scheduler (the path the backend does not take), and a tiny plan and job
go one at a time through every deployment (``tiny/*``, one client). Targets: Dask
per-task overhead <= 3 ms; PostgreSQL job throughput >= SQLite's (same backend); 2 replicas vs
1 reported.

Before/after: ``--tree PATH`` (repeatable) also runs ``local`` with each ``--store`` from another
checkout (e.g. ``git worktree add --detach /tmp/base main``), its slices interleaved with the
others', so that a change is measured side by side with what it replaces (the job throughput
of this checkout over the other's is printed per store). ``--profile DIR`` records the API
processes with py-spy (see ``benchmarks/profile_api.py``); py-spy costs CPU, so the throughput
of a profiled run is not a figure to quote.

Run: ``.venv/bin/python benchmarks/load.py`` (``--seconds 30 --clients 8 --workers 2``);
scale-out: ``.venv/bin/python benchmarks/load.py --backend local,dask --store sqlite,postgres
--replicas 1,2``
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import contextlib
import itertools
import json
import multiprocessing
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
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


def cpu_snapshot(
    servers: Sequence[int],
    pool: concurrent.futures.ProcessPoolExecutor,
    cluster: Sequence[int] = (),
    database: int | None = None,
) -> dict[str, float]:
    """CPU seconds so far: the API processes, their pools (or Dask clusters), bare pool workers,
    this load generator, and (``database``: the postmaster's pid) the PostgreSQL server's
    processes, which share the machine's cores with the rest."""
    bare = list(getattr(pool, "_processes", {}) or {})
    pooled = [p for s in servers for p in descendants(s)]
    snapshot = {
        "api": sum(cpu_seconds(s) for s in servers),
        "api-pool": sum(cpu_seconds(p) for p in [*pooled, *cluster]),
        "bare-pool": sum(cpu_seconds(p) for p in bare),
        "driver": time.process_time(),
    }
    if database is not None:
        snapshot["postgres"] = sum(cpu_seconds(p) for p in [database, *descendants(database)])
    return snapshot


def postmaster_pid(url: str) -> int | None:
    """The pid of the throwaway cluster's postmaster (``tests.postgres``), from its data folder."""
    port = url.rsplit(":", 1)[1].split("/")[0]
    for pidfile in Path(tempfile.gettempdir()).glob("planner-pg-*/data/postmaster.pid"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            lines = pidfile.read_text().splitlines()
            if lines[3].strip() == port:  # line 4 of postmaster.pid: the port
                return int(lines[0])
    return None


def rss_kib(pid: int, *, alone: bool = False) -> int:
    """VmRSS of ``pid`` and all its descendants (KiB); ``alone``: of ``pid`` only."""
    total = 0
    for p in [pid] if alone else [pid, *descendants(pid)]:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total


def store_latency(n: int = 500, postgres_url: str | None = None) -> str:
    """p50/p99 of a store's create and update as awaited from the loop: the SQLite store
    (through its thread), or with ``postgres_url`` the PostgreSQL store."""
    from service.store import JobRecord, JobState, SqliteJobStore

    async def measure() -> str:
        with tempfile.TemporaryDirectory(prefix="store-") as tmp:
            store: Any
            if postgres_url is None:
                store = SqliteJobStore(Path(tmp) / "jobs.sqlite3")
                what = "SQLite, WAL, synchronous=NORMAL"
            else:
                from service.store.postgres import PostgresJobStore

                store = PostgresJobStore(postgres_url)
                what = "PostgreSQL, loopback, fsync off"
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
            f"job store ({what}) awaited from the loop, {n} jobs: "
            f"create p50 {q(creates, 0.5):.3f} ms p99 {q(creates, 0.99):.3f} ms; "
            f"update p50 {q(updates, 0.5):.3f} ms p99 {q(updates, 0.99):.3f} ms"
        )

    return asyncio.run(measure())


class MemorySampler(threading.Thread):
    """Peak RSS (with descendants) of the deployment being driven (``active``), every 50 ms."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.active: Deployment | None = None
        self.stopped = threading.Event()

    def run(self) -> None:
        # The process tree is walked once a second, not every 50 ms: a walk reads every
        # /proc/<pid>/stat (~1.5 ms of this process's CPU), which weighed on the HTTP slices'
        # driver CPU only (the sampler is idle in the bare pool's slices).
        tree: list[int] = []
        walked, of = 0.0, None
        while not self.stopped.wait(0.05):
            dep = self.active
            if dep is None:
                continue
            if dep is not of or time.monotonic() - walked > 1.0:
                tree = [q for p in dep.pids for q in [p, *descendants(p)]]
                walked, of = time.monotonic(), dep
            dep.peak_kib = max(dep.peak_kib, sum(rss_kib(p, alone=True) for p in tree))


# -- the HTTP side -----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_service(
    workers: int, db: Path, log: Path, extra: dict[str, str] | None = None, root: Path = ROOT
) -> tuple[subprocess.Popen[bytes], str]:
    """``python -m service`` on a free port (``extra``: more PLANNER_* settings); waits for
    /readyz. Its own session, so that ``stop_service`` ends its process group."""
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
        **(extra or {}),
    }
    out = log.open("ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=root, env=env, stdout=out, stderr=out,
        start_new_session=True,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 240
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"service exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(base + "/readyz", timeout=5).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            stop_service(proc)
            raise RuntimeError(f"service did not become ready: {log.read_text()[-2000:]}")
        time.sleep(0.1)


def stop_service(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM to the service's process group (its pool or Dask cluster), SIGKILL after 60 s."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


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


# -- profiling (``--profile DIR``) --------------------------------------------------------------

PYSPY = ROOT / ".bench" / "profile-venv" / "bin" / "py-spy"


def ensure_pyspy() -> Path:
    """py-spy (a profiler, never a product dependency) in its own venv under ``.bench/``."""
    if not PYSPY.exists():
        venv = PYSPY.parents[1]
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "py-spy==0.4.3"], check=True)
    return PYSPY


@contextlib.contextmanager
def profiled(folder: Path | None, pids: Sequence[int], name: str) -> Any:
    """``py-spy record --format raw`` of every API process in ``pids`` while the block runs
    (non-blocking sampling at 250 Hz, idle frames off: the samples are on-CPU stacks), one
    file per slice, ``DIR/<name>-<pid>-<n>.txt``."""
    if folder is None:
        yield
        return
    folder.mkdir(parents=True, exist_ok=True)
    procs = []
    for pid in pids:
        n = len(list(folder.glob(f"{name}-{pid}-*.txt")))
        out = folder / f"{name}-{pid}-{n}.txt"
        cmd = [str(ensure_pyspy()), "record", "--pid", str(pid), "--format", "raw", "--rate",
               "250", "--nonblocking", "--threads", "--output", str(out)]  # fmt: skip
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    time.sleep(0.5)  # attached
    before = {pid: thread_cpu(pid) for pid in pids}
    try:
        yield
    finally:
        for pid, proc in zip(pids, procs, strict=True):
            after = thread_cpu(pid)
            proc.send_signal(signal.SIGINT)  # py-spy writes its file on SIGINT
            delta = {
                tid: [a - b for a, b in zip(t, before[pid].get(tid, (0.0, 0.0)), strict=True)]
                for tid, t in after.items()
            }
            out = Path(str(proc.args[-1]))
            out.with_suffix(".cpu.json").write_text(json.dumps({"pid": pid, "threads": delta}))
        for proc in procs:
            proc.wait(timeout=60)


def thread_cpu(pid: int) -> dict[str, tuple[float, float]]:
    """(user, system) CPU seconds of every thread of ``pid``, by thread id."""
    tick = os.sysconf("SC_CLK_TCK")
    found = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        found[task.name] = (int(fields[11]) / tick, int(fields[12]) / tick)
    return found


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


# -- scale-out: deployments and the Dask per-task overhead --------------------------------------


@dataclass
class Deployment:
    """One combination of backend, store and replica count: its API processes (and, for Dask
    with several replicas, the shared cluster's scheduler and worker processes)."""

    backend: str
    store: str
    replicas: int
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    bases: list[str] = field(default_factory=list)
    cluster: list[subprocess.Popen[bytes]] = field(default_factory=list)
    idle_kib: int = 0
    peak_kib: int = 0
    root: Path = ROOT  # the source tree whose ``service`` runs (``--tree``: another checkout)

    @property
    def label(self) -> str:
        tree = "" if self.root == ROOT else f"@{self.root.name}"
        replicas = f" x{self.replicas}" if self.replicas > 1 else ""
        return f"{self.backend}+{self.store}{tree}{replicas}"

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in [*self.procs, *self.cluster]]

    def start(self, workers: int, tmp: Path, postgres: str | None) -> None:
        name = self.label.replace("+", "-").replace(" ", "").replace("@", "-")
        env = {"PLANNER_BACKEND": self.backend, "PLANNER_STORE": self.store}
        if self.store == "postgres":
            from tests.conftest import new_database

            assert postgres is not None
            env["PLANNER_POSTGRES_URL"] = new_database(postgres)
        per_replica = workers if self.replicas == 1 else max(1, workers // self.replicas)
        if self.backend == "dask" and self.replicas > 1:  # one cluster shared by the replicas
            env["PLANNER_DASK_SCHEDULER"] = self._start_cluster(workers, tmp / f"{name}.dask.log")
        for i in range(self.replicas):
            extra = {**env, "PLANNER_REPLICA_ID": f"{name}-{i}"}
            proc, base = start_service(
                per_replica, tmp / f"{name}-{i}.sqlite3", tmp / f"{name}-{i}.log", extra, self.root
            )
            self.procs.append(proc)
            self.bases.append(base)

    def _start_cluster(self, workers: int, log: Path) -> str:
        """``python -m service.dask_cluster`` scheduler and ``workers`` workers (the deployed
        topology); returns the scheduler's address once every worker joined."""
        from distributed import Client

        address = f"tcp://127.0.0.1:{free_port()}"
        out = log.open("ab")
        base = [sys.executable, "-m", "service.dask_cluster"]
        for part in (
            ["scheduler", "--port", address.rsplit(":", 1)[1]],
            ["worker", address, "--nworkers", str(workers)],
        ):
            self.cluster.append(
                subprocess.Popen(
                    [*base, *part], cwd=ROOT, stdout=out, stderr=out, start_new_session=True
                )  # fmt: skip
            )
        with Client(address, timeout=120) as client:
            client.wait_for_workers(workers, timeout=240)
        return address

    def stop(self) -> None:
        for proc in [*self.procs, *reversed(self.cluster)]:
            stop_service(proc)


async def drive_split(
    dep: Deployment, phase: Phase, body: dict[str, Any], kind: str, seconds: float,
    clients: int, lean: bool,
) -> None:  # fmt: skip
    """``drive`` with ``clients`` spread over the deployment's replicas, into one phase."""
    if len(dep.bases) == 1:
        await drive(dep.bases[0], phase, body, kind, seconds, clients, lean)
        return
    parts = [Phase(phase.name) for _ in dep.bases]
    n = len(dep.bases)
    share = [clients // n + (i < clients % n) for i in range(n)]
    await asyncio.gather(
        *(
            drive(b, p, body, kind, seconds, k, lean)
            for b, p, k in zip(dep.bases, parts, share, strict=True)
            if k > 0
        )
    )
    for part in parts:
        phase.latencies += part.latencies
        phase.errors += part.errors
        phase.job_ids += part.job_ids
    phase.elapsed += max(p.elapsed for p in parts)


def tiny_task(i: int) -> Any:
    """The overhead probe: A* on a 3 x 3 grid (~0.25 ms of planning in-process)."""
    from planners.grid import GridEnv
    from planners.problem import Problem
    from service.worker import Task

    env = GridEnv.from_rows(["...", ".#.", "..."])
    return Task(f"t{i}", "astar", Problem(env, (0.5, 0.5), (2.5, 2.5)), {}, 1, 10.0)


TINY = {"map": {"kind": "grid", "rows": ["...", ".#.", "..."]}, "start": [0.5, 0.5],
        "goal": [2.5, 2.5], "algorithm": "astar", "seed": 1}  # fmt: skip


async def one_at_a_time_ms(backend: Any, n: int, offset: int) -> list[float]:
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        await backend.run(tiny_task(offset + i))
        times.append(1000 * (time.perf_counter() - t0))
    return times


async def saturated_ms(backend: Any, n: int, in_flight: int, offset: int) -> float:
    """Wall time per task with ``in_flight`` tasks always submitted (a closed loop)."""
    queue = iter(range(n))

    async def lane() -> None:
        for i in queue:
            await backend.run(tiny_task(offset + i))

    t0 = time.perf_counter()
    await asyncio.gather(*(lane() for _ in range(in_flight)))
    return 1000 * (time.perf_counter() - t0) / n


def scheduled_plan(task: Any) -> Any:
    """The tiny task as an ordinary Dask task (``dask_overhead``'s scheduler row)."""
    from planners.problem import Budget
    from service.worker import plan_task

    return plan_task(task, Budget(task.time_limit_s))


class _Scheduled:
    """A Dask task per plan, through the scheduler (client → scheduler → worker → scheduler →
    client): what ``DaskBackend`` avoids by calling the worker directly."""

    def __init__(self, dask: Any) -> None:
        self.client = dask.client

    async def run(self, task: Any) -> Any:
        future = self.client.submit(scheduled_plan, task, pure=False)
        try:
            return await future
        finally:
            future.release()


async def dask_overhead(total: int, workers: int, slices: int = 6) -> tuple[float, float]:
    """Print the per-task latencies of ``LocalBackend`` and ``DaskBackend`` (interleaved), and
    of the same task as an ordinary Dask task through the scheduler (the path the backend does
    not take); returns Dask's overhead over the local pool (one at a time, saturated), in ms."""
    from service.backends.dask import DaskBackend
    from service.backends.local import LocalBackend

    local, dask = LocalBackend(workers), DaskBackend(workers)
    await local.start()
    await dask.start()
    variants = {"local": local, "dask": dask, "dask task (scheduler)": _Scheduled(dask)}
    try:
        inproc = []
        for _ in range(200):
            t0 = time.perf_counter()
            run("astar", tiny_task(0).problem, {}, seed=1)
            inproc.append(1000 * (time.perf_counter() - t0))
        for backend in variants.values():  # the workers' first tasks
            await one_at_a_time_ms(backend, 20, 900_000)
        one: dict[str, list[float]] = {name: [] for name in variants}
        sat: dict[str, list[float]] = {name: [] for name in variants}
        for k in range(slices):
            for name, backend in variants.items():
                one[name] += await one_at_a_time_ms(backend, total // slices, 20_000 * k)
                sat[name].append(await saturated_ms(backend, total // slices, 8, 20_000 * k))
    finally:
        await dask.close()
        await local.close()
    base = statistics.median(inproc)
    print(
        f"Dask per-task overhead: tiny A* (3x3), {total} tasks per backend, {workers} workers "
        f"each, interleaved in {slices} slices; in-process runner.run median {base:.3f} ms"
    )
    med = {name: statistics.median(xs) for name, xs in one.items()}
    for name, xs in one.items():
        p99 = sorted(xs)[int(0.99 * len(xs)) - 1]
        print(f"  one at a time  {name:<22} median {med[name]:.3f} ms  p99 {p99:.3f} ms")
    wall = {name: statistics.median(xs) for name, xs in sat.items()}
    for name in sat:
        print(f"  8 in flight    {name:<22} wall per task {wall[name]:.3f} ms")
    latency, saturated = med["dask"] - med["local"], wall["dask"] - wall["local"]
    via = "dask task (scheduler)"
    print(
        f"  overhead (Dask - local): one at a time {latency:.2f} ms, at saturation "
        f"{saturated:.2f} ms wall per task; as a task through the scheduler: "
        f"{med[via] - med['local']:.2f} ms, {wall[via] - wall['local']:.2f} ms"
    )
    return latency, saturated


def parse_list(text: str, allowed: Sequence[str]) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(f"choose from {', '.join(allowed)} (comma-separated)")
    return items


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
    parser.add_argument(
        "--backend", type=lambda t: parse_list(t, ["local", "dask"]), default=["local"],
        help="planning backends, e.g. local,dask",
    )  # fmt: skip
    parser.add_argument(
        "--store", type=lambda t: parse_list(t, ["sqlite", "postgres"]), default=["sqlite"],
        help="job stores, e.g. sqlite,postgres",
    )  # fmt: skip
    parser.add_argument(
        "--replicas", type=lambda t: parse_list(t, ["1", "2"]), default=["1"],
        help="API replicas on one store, e.g. 1,2 (2 only with postgres)",
    )  # fmt: skip
    parser.add_argument(
        "--tree", type=Path, action="append", default=[], metavar="PATH",
        help="also run local with each --store from this checkout (e.g. main's worktree), "
        "side by side",
    )  # fmt: skip
    parser.add_argument(
        "--profile", type=Path, default=None, metavar="DIR",
        help="py-spy record the API processes in every HTTP slice into DIR (raw stacks; "
        "summarised by benchmarks/profile_api.py); needs .bench/profile-venv",
    )  # fmt: skip
    parser.add_argument(
        "--overhead-tasks", type=int, default=300, help="tasks per backend, Dask overhead probe"
    )
    args = parser.parse_args()
    per_phase = args.seconds / 4
    slice_s = per_phase / args.rounds
    lean = args.client == "raw"
    bodies = requests(args.astar)
    combos = [("local", "sqlite", 1)] + [
        (b, s, int(r))
        for b, s, r in itertools.product(args.backend, args.store, args.replicas)
        if (b, s, int(r)) != ("local", "sqlite", 1) and (s == "postgres" or r == "1")
    ]
    deployments = [Deployment(b, s, r) for b, s, r in combos]
    trees = [t.resolve() for t in args.tree]  # local with each store, from those checkouts
    deployments += [Deployment("local", s, 1, root=t) for t in trees for s in args.store]
    scaled = len(deployments) > 1
    overhead = asyncio.run(dask_overhead(args.overhead_tasks, args.workers)) if (
        "dask" in args.backend
    ) else None  # fmt: skip
    if overhead is not None:  # one client, one tiny plan at a time, through the service
        bodies["tiny"] = TINY

    def clients_for(case: str) -> int:
        return 1 if case == "tiny" else args.clients

    # HTTP and bare-pool slices alternate, so that other load on the machine hits all alike.
    phases: dict[tuple[str, str], Phase] = {
        (dep.label, f"{c}/{k}"): Phase(f"{c}/{k}")
        for dep in deployments
        for c in bodies
        for k in ("plan", "jobs")
    }
    bare = {c: Phase(f"{c}/bare") for c in bodies}
    needs_pg = any(dep.store == "postgres" for dep in deployments)
    with contextlib.ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="load-")))
        postgres = None
        if needs_pg:
            from tests.postgres import PostgresCluster

            postgres = stack.enter_context(PostgresCluster())
        database = postmaster_pid(postgres) if postgres else None
        sampler = MemorySampler()
        sampler.start()
        pool = bare_pool(args.workers)
        try:
            for dep in deployments:
                dep.start(args.workers, tmp, postgres)
                dep.idle_kib = sum(rss_kib(p) for p in dep.pids)
            for case, body in bodies.items():
                for _ in range(args.rounds):
                    for dep in deployments:
                        sampler.active = dep
                        for kind in ("plan", "jobs"):
                            phase = phases[dep.label, f"{case}/{kind}"]
                            servers, cluster = (
                                [p.pid for p in dep.procs],
                                dep.pids[len(dep.procs) :],
                            )
                            db = database if dep.store == "postgres" else None
                            before = cpu_snapshot(servers, pool, cluster, db)
                            with profiled(args.profile, servers, f"{dep.label}-{case}-{kind}"):
                                asyncio.run(drive_split(dep, phase, body, kind, slice_s,
                                                        clients_for(case), lean))  # fmt: skip
                            phase.add_cpu(before, cpu_snapshot(servers, pool, cluster, db))
                    sampler.active = None
                    before = cpu_snapshot([], pool)
                    bare_slice(pool, body, bare[case], slice_s, clients_for(case))
                    bare[case].add_cpu(before, cpu_snapshot([], pool))
            listed = {
                dep.label: audit_jobs(
                    dep.bases[0], [p for (lb, _), p in phases.items() if lb == dep.label]
                )
                for dep in deployments
            }
            pg_latency = store_latency(postgres_url=postgres) if postgres else None
        finally:
            pool.shutdown()
            sampler.stopped.set()
            sampler.join()
            for dep in deployments:
                dep.stop()

    print(
        f"load: {args.clients} concurrent {args.client} clients, {per_phase:g} s per case "
        f"({args.rounds} slices interleaved with the bare pool's), "
        f"pool of {args.workers} on {os.cpu_count()} CPUs, loopback; A*: {args.astar}; "
        f"ACO: {ACO} ants=10 iterations=20, 30x30 grid"
        + ("; tiny: A* 3x3, 1 client" if "tiny" in bodies else "")
    )
    label = (lambda lb: f"{lb:<18} ") if scaled else (lambda lb: "")
    print(label("deployment") + HEADER)
    anchor = deployments[0].label
    for case in bodies:
        for dep in deployments:
            for kind in ("plan", "jobs"):
                print(label(dep.label) + phases[dep.label, f"{case}/{kind}"].row())
        print(label("bare pool") + bare[case].row())
    for case in bodies:
        for dep in deployments:
            for kind in ("plan", "jobs"):
                print(label(dep.label) + phases[dep.label, f"{case}/{kind}"].cpu_row())
        print(label("bare pool") + bare[case].cpu_row())
    for dep in deployments:
        submitted = sum(len(p.job_ids) for (lb, _), p in phases.items() if lb == dep.label)
        print(
            label(dep.label) + f"RSS (API processes with their pools/cluster): idle "
            f"{dep.idle_kib / 1024:.0f} MiB, peak {dep.peak_kib / 1024:.0f} MiB; "
            f"jobs submitted {submitted}, listed by GET /v1/jobs {listed[dep.label]}"
        )
    if args.profile is not None:  # what benchmarks/profile_api.py divides the samples by
        (args.profile / "phases.json").write_text(json.dumps({
            f"{lb}-{p.name.replace('/', '-')}": {"ops": len(p.latencies), "cpu_s": p.cpu}
            for (lb, _), p in phases.items()
        }, indent=1))  # fmt: skip
    print(store_latency())
    if pg_latency:
        print(pg_latency)

    def tput(lb: str, name: str) -> float:
        return phases[lb, name].throughput

    for dep in [d for d in deployments if d.label == anchor or d.root != ROOT]:
        for case in ("astar", "aco"):
            for kind in ("plan", "jobs"):
                ratio = tput(dep.label, f"{case}/{kind}") / max(1e-9, bare[case].throughput)
                print(label(dep.label) + f"{case}/{kind} throughput / bare pool: {ratio:.2f}")
    errors = sum(p.errors for p in phases.values())
    lost = 0
    for dep in deployments:
        mine = [p for (lb, _), p in phases.items() if lb == dep.label]
        lost += sum(p.lost or 0 for p in mine) + abs(
            listed[dep.label] - sum(len(p.job_ids) for p in mine)
        )
    astar_ratio = tput(anchor, "astar/plan") / max(1e-9, bare["astar"].throughput)
    ok = errors == 0 and lost == 0 and astar_ratio >= 0.5
    totals = f" ({errors} errors, {lost} lost over all deployments)" if scaled else ""
    print(
        f"target (0 errors, 0 lost, A* HTTP >= 50 % of bare): {'met' if ok else 'NOT met'}{totals}"
    )
    labels = {(d.backend, d.store, d.replicas): d.label for d in deployments if d.root == ROOT}
    for tree in trees:  # before/after: this checkout's jobs against the other's, per store
        for store in args.store:
            this, other = labels[("local", store, 1)], f"local+{store}@{tree.name}"
            r = {c: tput(this, f"{c}/jobs") / max(tput(other, f"{c}/jobs"), 1e-9)
                 for c in ("astar", "aco")}  # fmt: skip
            print(f"{this} / {other} job throughput: A* {r['astar']:.2f}, ACO {r['aco']:.2f}")
    for backend in args.backend:
        sq, pg = labels.get((backend, "sqlite", 1)), labels.get((backend, "postgres", 1))
        if sq and pg:
            ratios = {c: tput(pg, f"{c}/jobs") / max(tput(sq, f"{c}/jobs"), 1e-9)
                      for c in ("astar", "aco")}  # fmt: skip
            verdict = "met" if min(ratios.values()) >= 1.0 else "NOT met"
            print(f"{backend}: PostgreSQL / SQLite job throughput: A* {ratios['astar']:.2f}, "
                  f"ACO {ratios['aco']:.2f} (target >= 1.00: {verdict})")  # fmt: skip
        one, two = labels.get((backend, "postgres", 1)), labels.get((backend, "postgres", 2))
        if one and two:
            r = {
                c: tput(two, f"{c}/jobs") / max(tput(one, f"{c}/jobs"), 1e-9)
                for c in ("astar", "aco")
            }
            print(
                f"{backend}: 2 replicas / 1 replica on PostgreSQL ({args.workers} workers in all): "
                f"A* jobs {r['astar']:.2f}, ACO jobs {r['aco']:.2f}"
            )
    if overhead is not None:
        sq = labels.get(("dask", "sqlite", 1)) or labels.get(("dask", "postgres", 1))
        if sq is not None:
            local = labels.get(("local", sq.split("+")[1], 1), anchor)
            for kind in ("plan", "jobs"):
                extra = phases[sq, f"tiny/{kind}"].quantile_ms(0.5) - phases[
                    local, f"tiny/{kind}"
                ].quantile_ms(0.5)
                print(f"tiny {kind} one at a time through the service: {sq} p50 - {local} p50 "
                      f"= {extra:.2f} ms")  # fmt: skip
        verdict = "met" if overhead[0] <= 3.0 and overhead[1] <= 3.0 else "NOT met"
        print(f"target (Dask per-task overhead <= 3 ms, one at a time and saturated): {verdict} "
              f"({overhead[0]:.2f} ms, {overhead[1]:.2f} ms)")  # fmt: skip


if __name__ == "__main__":
    main()
