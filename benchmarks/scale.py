"""Scale-out: the Dask backend and the PostgreSQL store against the embedded default, one run.

1. Per-task overhead: the same tiny A* task (3 x 3 grid) run one after another, 300 times,
   through ``LocalBackend`` and ``DaskBackend`` (an in-process ``LocalCluster``), both with two
   worker processes, interleaved in slices; overhead = median per task - the in-process
   ``runner.run`` median. Target: Dask's <= 3 ms.
2. Throughput through ``python -m service`` (``benchmarks/load.py``'s closed-loop clients and
   plans): A* and ACO, plans and jobs, for local+SQLite, Dask+SQLite, local+PostgreSQL and
   Dask+PostgreSQL. Target: PostgreSQL job throughput >= SQLite's (same backend).
3. Replicas: jobs/s through one replica (2 workers) vs two replicas (1 worker each) on one
   PostgreSQL database, the clients split between them.

PostgreSQL is a throwaway cluster (``tests/postgres.py``: ``initdb`` in a temp folder, a free
loopback port; the same fsync-off settings as the tests, so figures are an upper bound on
durable commit cost). Run: ``.venv/bin/python benchmarks/scale.py`` (``--seconds 8``).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from load import HEADER, Phase, drive, free_port, requests  # noqa: E402

from planners.grid import GridEnv  # noqa: E402
from planners.problem import Problem  # noqa: E402
from planners.runner import run  # noqa: E402
from service.backends.dask import DaskBackend  # noqa: E402
from service.backends.local import LocalBackend  # noqa: E402
from service.worker import Task  # noqa: E402
from tests.conftest import new_database  # noqa: E402
from tests.postgres import PostgresCluster  # noqa: E402

# -- 1. per-task overhead ------------------------------------------------------------------------


def tiny_task(i: int) -> Task:
    env = GridEnv.from_rows(["...", ".#.", "..."])
    return Task(f"t{i}", "astar", Problem(env, (0.5, 0.5), (2.5, 2.5)), {}, 1, 10.0)


async def per_task_ms(backend: Any, n: int, offset: int) -> list[float]:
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


async def overhead(total: int, slices: int = 6) -> None:
    local, dask = LocalBackend(2), DaskBackend(2)
    await local.start()
    await dask.start()
    try:
        inproc = []
        for _ in range(200):
            t0 = time.perf_counter()
            run("astar", tiny_task(0).problem, {}, seed=1)
            inproc.append(1000 * (time.perf_counter() - t0))
        samples: dict[str, list[float]] = {"local": [], "dask": []}
        saturated: dict[str, list[float]] = {"local": [], "dask": []}
        for k in range(slices):
            samples["local"] += await per_task_ms(local, total // slices, 10_000 * k)
            samples["dask"] += await per_task_ms(dask, total // slices, 10_000 * k + 5000)
            for name, backend in (("local", local), ("dask", dask)):
                per = await saturated_ms(backend, total // slices, 8, 100_000 * (k + 1))
                saturated[name].append(per)
    finally:
        await dask.close()
        await local.close()
    base = statistics.median(inproc)
    print(f"per-task latency, tiny A* (3x3), {total} sequential tasks per backend, interleaved:")
    print(f"  in-process runner.run: median {base:.3f} ms")
    for name, xs in samples.items():
        med = statistics.median(xs)
        p99 = sorted(xs)[int(0.99 * len(xs)) - 1]
        print(f"  {name:<6} median {med:.3f} ms  p99 {p99:.3f} ms  overhead {med - base:.3f} ms")
    print(
        "  (one task at a time, Dask's latency includes its batched sends: the client's "
        "stream to the scheduler flushes every 10 ms, the scheduler's to a worker every 5 ms)"
    )
    print("per-task cost at saturation, 8 tasks in flight, 2 workers: wall per task x 2 workers"
          " - in-process time")  # fmt: skip
    costs = {}
    for name, xs in saturated.items():
        costs[name] = 2 * statistics.median(xs) - base
        print(f"  {name:<6} wall per task {statistics.median(xs):.3f} ms  "
              f"overhead per task {costs[name]:.3f} ms")  # fmt: skip
    verdict = "met" if costs["dask"] <= 3.0 else "NOT met"
    print(f"  target (Dask per-task overhead <= 3 ms, at saturation): {verdict} "
          f"({costs['dask']:.2f} ms; one-at-a-time latency overhead "
          f"{statistics.median(samples['dask']) - base:.2f} ms)")  # fmt: skip


# -- 2./3. through the service ---------------------------------------------------------------


def start(env: dict[str, str], log: Path) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    full = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_HOST": "127.0.0.1",
        "PLANNER_ACCESS_LOG": "false",
        "PLANNER_LOG_LEVEL": "warning",
        "PLANNER_MAX_QUEUE": "1024",
        **env,
    }
    out = log.open("ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=ROOT, env=full, stdout=out, stderr=out,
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
            raise RuntimeError("service did not become ready")
        time.sleep(0.2)


def stop(proc: subprocess.Popen[bytes]) -> None:
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)


async def drive_split(bases: list[str], phase: Phase, body: dict[str, Any], seconds: float,
                      clients: int) -> None:  # fmt: skip
    """``clients`` closed-loop job clients spread over ``bases``, into one phase."""
    parts = [Phase(phase.name) for _ in bases]
    share = [clients // len(bases) + (i < clients % len(bases)) for i in range(len(bases))]
    await asyncio.gather(
        *(
            drive(b, p, body, "jobs", seconds, n, True)
            for b, p, n in zip(bases, parts, share, strict=True)
        )
    )
    for part in parts:
        phase.latencies += part.latencies
        phase.errors += part.errors
        phase.job_ids += part.job_ids
    phase.elapsed = max(p.elapsed for p in parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="per case")
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--tasks", type=int, default=300, help="per backend, part 1")
    args = parser.parse_args()
    asyncio.run(overhead(args.tasks))

    bodies = requests()
    with tempfile.TemporaryDirectory(prefix="scale-") as tmp, PostgresCluster() as cluster:
        configs = {
            "local+sqlite": {"PLANNER_BACKEND": "local"},
            "dask+sqlite": {"PLANNER_BACKEND": "dask"},
            "local+postgres": {"PLANNER_BACKEND": "local", "PLANNER_STORE": "postgres"},
            "dask+postgres": {"PLANNER_BACKEND": "dask", "PLANNER_STORE": "postgres"},
        }
        rows: dict[str, Phase] = {}
        for name, env in configs.items():
            env = {**env, "PLANNER_WORKERS": "2", "PLANNER_DB": f"{tmp}/{name}.sqlite3"}
            if env.get("PLANNER_STORE") == "postgres":
                env["PLANNER_POSTGRES_URL"] = new_database(cluster)
            proc, base = start(env, Path(tmp) / f"{name}.log")
            try:
                for case, body in bodies.items():
                    for kind in ("plan", "jobs"):
                        phase = Phase(f"{case}/{kind}")
                        asyncio.run(drive(base, phase, body, kind, args.seconds, args.clients,
                                          True))  # fmt: skip
                        rows[f"{name:<15} {phase.name}"] = phase
            finally:
                stop(proc)
        print(f"\nthroughput, {args.clients} closed-loop clients, {args.seconds:g} s per case, "
              f"2 workers, {os.cpu_count()} CPUs")  # fmt: skip
        print(f"{'config':<15} {HEADER}")
        for key, phase in rows.items():
            print(f"{key.split()[0]:<15} {phase.row()}")
        for backend in ("local", "dask"):
            sq = rows[f"{backend + '+sqlite':<15} astar/jobs"].throughput
            pg = rows[f"{backend + '+postgres':<15} astar/jobs"].throughput
            print(f"{backend}: PostgreSQL / SQLite A* job throughput {pg / max(sq, 1e-9):.2f}"
                  f" (target >= 1.00)")  # fmt: skip

        url = new_database(cluster)
        common = {"PLANNER_STORE": "postgres", "PLANNER_POSTGRES_URL": url}
        replicas: dict[str, Phase] = {}
        one, base = start({**common, "PLANNER_WORKERS": "2", "PLANNER_REPLICA_ID": "solo"},
                          Path(tmp) / "solo.log")  # fmt: skip
        try:
            replicas["1 replica"] = Phase("astar/jobs")
            asyncio.run(drive_split([base], replicas["1 replica"], bodies["astar"],
                                    args.seconds, args.clients))  # fmt: skip
        finally:
            stop(one)
        pair = [start({**common, "PLANNER_WORKERS": "1", "PLANNER_REPLICA_ID": f"r{i}"},
                      Path(tmp) / f"r{i}.log") for i in range(2)]  # fmt: skip
        try:
            replicas["2 replicas"] = Phase("astar/jobs")
            asyncio.run(drive_split([b for _, b in pair], replicas["2 replicas"],
                                    bodies["astar"], args.seconds, args.clients))  # fmt: skip
        finally:
            for proc, _ in pair:
                stop(proc)
        print("\nreplicas on one PostgreSQL (local pools; 2 workers in all either way):")
        print(f"{'':<15} {HEADER}")
        for name, phase in replicas.items():
            print(f"{name:<15} {phase.row()}")
        ratio = replicas["2 replicas"].throughput / max(replicas["1 replica"].throughput, 1e-9)
        print(f"2 replicas / 1 replica job throughput: {ratio:.2f}")


if __name__ == "__main__":
    main()
