"""Alias of ``benchmarks/load.py --backend local,dask --store sqlite,postgres --replicas 1,2``.

The scale-out figures of issue 16 (the Dask backend and the PostgreSQL store against the local
pool and SQLite, 2 replicas against 1, the Dask per-task overhead) are options of
``benchmarks/load.py``; this runs them all (``--seconds``, ``--clients`` ... pass through).
Run: ``.venv/bin/python benchmarks/scale.py``.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    sys.argv[1:1] = ["--backend", "local,dask", "--store", "sqlite,postgres", "--replicas", "1,2"]
    runpy.run_path(str(Path(__file__).with_name("load.py")), run_name="__main__")
