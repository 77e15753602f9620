"""``python -m service.dask_cluster scheduler|worker``: start the parts of a Dask cluster for
``PLANNER_BACKEND=dask`` with the settings the backend relies on.

- ``scheduler [--port 8786]``: ``dask scheduler`` with ``allowed-failures = 0`` (an ordinary
  task that kills its worker fails at once; plans are direct calls, see ``DaskBackend``).
- ``worker tcp://HOST:8786 [--nworkers N]``: ``dask worker`` with one thread per process and
  this package preloaded (the planning handler installed and numba warmed before the worker
  joins). The API must reach the workers' addresses: it calls them directly. The machine
  needs this project installed (``pip install .``), the same version as the API's.
"""

from __future__ import annotations

import argparse
import os
import sys

from service.backends.dask import DASK_CONFIG


def _env_of_config() -> dict[str, str]:
    """DASK_CONFIG as Dask environment variables (``DASK_DISTRIBUTED__SCHEDULER__...``)."""
    env: dict[str, str] = {}
    for key, value in DASK_CONFIG.items():
        name = "DASK_" + "__".join(part.upper().replace("-", "_") for part in key.split("."))
        env[name] = str(value)
    return env


def command(argv: list[str]) -> list[str]:
    parser = argparse.ArgumentParser(prog="python -m service.dask_cluster", description=__doc__)
    sub = parser.add_subparsers(dest="part", required=True)
    scheduler = sub.add_parser("scheduler", help="start a Dask scheduler")
    scheduler.add_argument("--host", default="127.0.0.1")
    scheduler.add_argument("--port", type=int, default=8786)
    worker = sub.add_parser("worker", help="start Dask worker processes for a scheduler")
    worker.add_argument("scheduler", help="scheduler address, e.g. tcp://10.0.0.5:8786")
    worker.add_argument("--nworkers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    if args.part == "scheduler":
        scheduler_args = ["--host", args.host, "--port", str(args.port)]
        return [sys.executable, "-m", "dask", "scheduler", *scheduler_args, "--no-dashboard"]
    worker_args = ["--nthreads", "1", "--nworkers", str(args.nworkers)]
    preload = ["--preload", "service.backends.dask_worker"]
    return [sys.executable, "-m", "dask", "worker", args.scheduler, *worker_args, *preload]


def main() -> None:
    argv = command(sys.argv[1:])
    os.environ.update(_env_of_config())
    os.execvp(argv[0], argv)


if __name__ == "__main__":
    main()
