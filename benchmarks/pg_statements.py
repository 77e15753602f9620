"""The SQL one job costs with the PostgreSQL store: statements per job, counted by the server.

Starts a throwaway cluster (``tests/postgres.py``) with ``pg_stat_statements`` loaded (the
contrib module must be installed beside the server; without it this says so and stops),
``python -m service`` on it (``--workers`` local pool, replica ``r0``), and drives ``--clients``
closed-loop clients as ``benchmarks/load.py`` does (POST /v1/jobs, then the job's SSE stream)
for ``--jobs`` A* jobs and as many ACO jobs (load.py's requests). Before each count 20 jobs
warm up and the counters are reset; after it every statement the server ran is listed with its
calls per job, rows and mean execution time, beside the CPU milliseconds per job of the API
process and of each PostgreSQL process (the pool's backend, the replica's LISTEN backend, the
WAL writer). The lease loop's renewals and adoption checks show up as the rare statements.

``--tree PATH`` runs the service of another checkout (e.g. ``git worktree add --detach
/tmp/base <commit>``) for a before/after. CPU figures move with the machine's other load;
the statement counts do not depend on it much (batching depends on timing).

Run: ``.venv/bin/python benchmarks/pg_statements.py --jobs 1500``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import load  # noqa: E402  (the service, the lean client, CPU readings)
from tests.conftest import new_database  # noqa: E402
from tests.postgres import PostgresCluster  # noqa: E402


async def drive(base: str, body: dict[str, Any], jobs: int, clients: int) -> None:
    host, port = base.removeprefix("http://").split(":")
    encoded = json.dumps(body).encode()
    phase = load.Phase("jobs")
    left = [jobs]

    async def loop() -> None:
        client = load.RawClient(host, int(port))
        try:
            while left[0] > 0:
                left[0] -= 1
                if not await load.raw_job(client, encoded, phase):
                    raise RuntimeError("a job did not succeed")
        finally:
            await client.close()

    await asyncio.gather(*(loop() for _ in range(clients)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=1000)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tree", type=Path, default=ROOT, help="source tree of the service")
    args = parser.parse_args()
    import psycopg

    cluster = PostgresCluster()
    with cluster as url, tempfile.TemporaryDirectory() as tmp:
        with psycopg.connect(url, autocommit=True) as conn:
            conn.execute("ALTER SYSTEM SET shared_preload_libraries = 'pg_stat_statements'")
        pg_ctl = str(cluster.bindir / "pg_ctl")
        log = str(cluster.root / "log")
        cluster._run(pg_ctl, "-D", str(cluster.data), "-l", log, "-w", "-t", "60", "restart")
        db = new_database(url)
        try:
            with psycopg.connect(db, autocommit=True) as conn:
                conn.execute("CREATE EXTENSION pg_stat_statements")
        except psycopg.Error as exc:
            sys.exit(f"pg_stat_statements is not available on this server: {exc}")
        env = {"PLANNER_STORE": "postgres", "PLANNER_POSTGRES_URL": db, "PLANNER_REPLICA_ID": "r0"}
        folder = Path(tmp)
        proc, base = load.start_service(
            args.workers, folder / "unused.sqlite3", folder / "service.log", env, args.tree
        )
        try:
            postmaster = load.postmaster_pid(url)
            assert postmaster is not None
            print(f"service of {args.tree}, {args.clients} clients, {args.workers} workers")
            for name, body in load.requests().items():
                asyncio.run(drive(base, body, 20, args.clients))  # warm up
                with psycopg.connect(db, autocommit=True) as conn:
                    conn.execute("SELECT pg_stat_statements_reset()")
                procs = [postmaster, *load.descendants(postmaster)]
                before = {p: load.cpu_seconds(p) for p in [proc.pid, *procs]}
                started = time.perf_counter()
                asyncio.run(drive(base, body, args.jobs, args.clients))
                elapsed = time.perf_counter() - started
                after = {p: load.cpu_seconds(p) for p in [proc.pid, *procs]}
                with psycopg.connect(db, autocommit=True) as conn:
                    rows = conn.execute(
                        "SELECT calls, rows, total_exec_time, query FROM pg_stat_statements "
                        "WHERE query NOT LIKE '%pg_stat_statements%' ORDER BY calls DESC"
                    ).fetchall()
                    kinds = dict(
                        conn.execute(
                            "SELECT pid, backend_type || ': ' || left(query, 24) "
                            "FROM pg_stat_activity"
                        ).fetchall()
                    )
                n = args.jobs
                print(f"\n== {name}: {n} jobs in {elapsed:.1f} s")
                print(f"{'per job':>8} {'rows':>6} {'mean ms':>8}  statement")
                total = 0.0
                for calls, count, exec_ms, query in rows:
                    total += calls / n
                    text = " ".join(query.split())
                    print(f"{calls / n:8.3f} {count:6d} {exec_ms / calls:8.3f}  {text[:110]}")
                print(f"{total:8.3f} statements per job in all")
                api = 1000 * (after[proc.pid] - before[proc.pid]) / n
                print(f"CPU ms per job: API process {api:.3f}")
                for p in procs:
                    spent = after[p] - before[p]
                    if spent > 0:
                        print(f"  PostgreSQL {p} ({kinds.get(p, 'other')}): {1000 * spent / n:.3f}")
                server = sum(after[p] - before[p] for p in procs)
                print(f"  PostgreSQL in all: {1000 * server / n:.3f}")
        finally:
            load.stop_service(proc)


if __name__ == "__main__":
    main()
