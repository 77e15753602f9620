"""Job acceptance cost of the SQLite synchronous modes (PLANNER_DB_SYNC=normal|full).

Creates ``--jobs`` jobs one after the other in a fresh WAL store in a temporary directory on
the same disk as ``--dir`` (default: ./data), each awaited as ``POST /v1/jobs`` awaits it
before its 202, then writes one update per job (its run), and prints the p50/p99 time of one
create and the total, for each mode.

    python benchmarks/db_sync.py [--jobs 500] [--dir ./data]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # benchmarks/service.py would shadow the service package

from service.store import JobRecord, JobState, SqliteJobStore  # noqa: E402


async def measure(path: Path, mode: str, jobs: int) -> tuple[float, float, float]:
    store = SqliteJobStore(path, synchronous=mode)
    await store.open()
    times = []
    started = time.perf_counter()
    try:
        for i in range(jobs):
            record = JobRecord(
                id=str(uuid.uuid4()), algorithm="astar", request={"i": i}, request_hash="x"
            )
            t0 = time.perf_counter()
            await store.create(record)
            times.append((time.perf_counter() - t0) * 1000)
            record.state = JobState.SUCCEEDED
            await store.update(record)
    finally:
        await store.close()
    q = statistics.quantiles(times, n=100)
    return q[49], q[98], time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=500)
    parser.add_argument("--dir", default="./data")
    args = parser.parse_args()
    Path(args.dir).mkdir(parents=True, exist_ok=True)
    for mode in ("normal", "full"):
        with tempfile.TemporaryDirectory(dir=args.dir) as folder:
            p50, p99, total = asyncio.run(measure(Path(folder) / "jobs.sqlite3", mode, args.jobs))
        print(
            f"PLANNER_DB_SYNC={mode:6s}: create p50 {p50:.3f} ms, p99 {p99:.3f} ms; "
            f"{args.jobs} creates + updates in {total:.2f} s"
        )


if __name__ == "__main__":
    main()
