"""Fleet use: one 500 x 500 map, 50 long A* plans – inline map vs registered map vs one batch.

Compares, on a 500 x 500 grid with 20 % random obstacles (rng 0) and 50 long start/goal pairs
in its largest component (rng 1, at least 400 cells apart), over loopback against
``python -m service`` with 2 workers started by this script:

- inline: ``POST /v1/plan`` with the map's ``rows`` in every request (alternating pair by pair
  with the registered requests, so that both see the same machine load);
- registered: the map sent once (``POST /v1/maps``, gzip body), then ``POST /v1/plan`` with
  ``{"id": ...}``; the plan's cost beyond its own search is its wall time minus
  ``planning_time_ms`` (the worker's time, preparation included);
- batch: one ``POST /v1/batch`` of the 50 pairs on the registered map.

Targets (issue 11): a registered plan costs <= 3 ms beyond its own search (median); bytes sent
(request bodies, registration included) <= 2 % of inline; the batch's wall time <= 1.25 x its
items' planning_time_ms total / pool size + 50 ms. Every mode is warmed first (one untimed
round: numba, connections, each worker's map cache) and then timed ``--rounds`` times.

    python benchmarks/fleet.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
SIZE = 500
PAIRS = 50
WORKERS = 2
JSON = {"content-type": "application/json"}


def fleet_map() -> tuple[list[str], list[tuple[list[float], list[float]]]]:
    """The map's rows and 50 long start/goal pairs (world points, cell centres)."""
    blocked = np.random.default_rng(0).random((SIZE, SIZE)) < 0.2
    labels, _ = ndimage.label(~blocked)
    largest = np.bincount(labels.ravel())[1:].argmax() + 1
    free = np.argwhere(labels == largest)
    rng = np.random.default_rng(1)
    pairs: list[tuple[list[float], list[float]]] = []
    while len(pairs) < PAIRS:
        a, b = free[rng.integers(len(free), size=2)]
        if np.abs(a - b).max() < 400:
            continue
        start, goal = ([float(c + 0.5), float(SIZE - r - 0.5)] for r, c in (a, b))
        pairs.append((start, goal))
    rows = ["".join("#" if v else "." for v in row) for row in blocked]
    return rows, pairs


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_server() -> tuple[subprocess.Popen[bytes], int]:
    port = free_port()
    (ROOT / ".bench").mkdir(exist_ok=True)
    db = ROOT / ".bench" / f"fleet-{port}.sqlite3"
    env = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_WORKERS": str(WORKERS),
        "PLANNER_ACCESS_LOG": "false",
        "PLANNER_LOG_LEVEL": "warning",
        "PLANNER_DB": str(db),
    }
    return subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env), port


def wait_ready(client: httpx.Client, server: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 180
    while True:
        try:
            if client.get("/readyz").status_code == 200:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline or server.poll() is not None:
            raise RuntimeError("the service did not start")
        time.sleep(0.2)


def plan(client: httpx.Client, body: bytes) -> tuple[float, float]:
    """One POST /v1/plan: (wall ms, planning_time_ms)."""
    t0 = time.perf_counter()
    r = client.post("/v1/plan", content=body, headers=JSON)
    wall = (time.perf_counter() - t0) * 1000
    r.raise_for_status()
    return wall, float(r.json()["planning_time_ms"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds of 50 plans")
    args = parser.parse_args()
    rows, pairs = fleet_map()
    inline_map = {"kind": "grid", "rows": rows}

    def body(m: dict[str, Any], start: list[float], goal: list[float]) -> bytes:
        request = {"map": m, "start": start, "goal": goal, "algorithm": "astar", "seed": 0}
        return json.dumps(request, separators=(",", ":")).encode()

    inline = [body(inline_map, s, g) for s, g in pairs]
    load = os.getloadavg()[0]
    print(f"{SIZE}x{SIZE} grid, 20 % blocked (rng 0), {PAIRS} A* pairs >= 400 cells apart, "
          f"{WORKERS} workers, {args.rounds} timed rounds after one warm-up round; machine: "
          f"{os.cpu_count()} CPUs, load average {load:.1f}")  # fmt: skip
    server, port = start_server()
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as client:
            wait_ready(client, server)
            registration = gzip.compress(json.dumps(inline_map).encode())
            r = client.post(
                "/v1/maps", content=registration, headers={**JSON, "content-encoding": "gzip"}
            )
            r.raise_for_status()
            map_id = r.json()["id"]
            by_id = [body({"id": map_id}, s, g) for s, g in pairs]
            items = [{"id": str(i), "start": s, "goal": g} for i, (s, g) in enumerate(pairs)]
            batch = json.dumps(
                {"map": {"id": map_id}, "algorithm": "astar", "seed": 0, "items": items},
                separators=(",", ":"),
            ).encode()

            inline_wall, inline_search, reg_wall, reg_search = [], [], [], []
            batch_wall, batch_search = [], []
            for round_ in range(args.rounds + 1):  # round 0 warms everything
                # inline and registered alternate pair by pair: both see the same machine load
                pairs_ = zip(inline, by_id, strict=True)
                timed = [(plan(client, a), plan(client, b)) for a, b in pairs_]
                w, s = ([t[0][k] for t in timed] for k in (0, 1))
                w2, s2 = ([t[1][k] for t in timed] for k in (0, 1))
                t0 = time.perf_counter()
                rb = client.post("/v1/batch", content=batch, headers=JSON)
                wall = (time.perf_counter() - t0) * 1000
                rb.raise_for_status()
                results = rb.json()["results"]
                assert all(x["status"] == "SOLVED" for x in results), "a batch item failed"
                same = [x["length"] for x in results]
                if round_ == 0:
                    lengths = same
                assert same == lengths, "the batch's lengths changed between rounds"
                if round_:
                    inline_wall += w
                    inline_search += s
                    reg_wall += w2
                    reg_search += s2
                    batch_wall.append(wall)
                    batch_search.append(sum(x["planning_time_ms"] for x in results))
    finally:
        server.terminate()
        server.wait(timeout=30)

    def row(name: str, walls: list[float], searches: list[float]) -> float:
        extra = [w - s for w, s in zip(walls, searches, strict=True)]
        print(f"{name:<16} wall p50 {statistics.median(walls):7.2f} ms; search "
              f"(planning_time_ms) p50 {statistics.median(searches):6.2f} ms; beyond the "
              f"search p50 {statistics.median(extra):6.2f} ms, mean {statistics.fmean(extra):6.2f}"
              " ms")  # fmt: skip
        return statistics.median(extra)

    row("inline map", inline_wall, inline_search)
    extra = row("registered map", reg_wall, reg_search)
    inline_bytes = sum(len(b) for b in inline)
    reg_bytes = len(registration) + sum(len(b) for b in by_id)
    ratio = reg_bytes / inline_bytes
    print(f"bytes sent for {PAIRS} plans: inline {inline_bytes:,}; registered {reg_bytes:,} "
          f"(registration {len(registration):,} gzip + {PAIRS} requests) = {ratio:.2%} of "
          "inline")  # fmt: skip
    wall = statistics.median(batch_wall)
    searches = statistics.median(batch_search)
    bound = 1.25 * searches / WORKERS + 50
    print(f"one batch of {PAIRS}: wall p50 {wall:.1f} ms; items' planning_time_ms total "
          f"{searches:.1f} ms; bound 1.25 x total / {WORKERS} + 50 = {bound:.1f} ms "
          f"(wall / (total / {WORKERS}) = {wall / (searches / WORKERS):.2f})")  # fmt: skip
    verdicts = [
        ("registered plan <= 3 ms beyond its search", extra <= 3.0),
        ("bytes <= 2 % of inline", ratio <= 0.02),
        ("batch wall <= 1.25 x searches / pool + 50 ms", wall <= bound),
    ]
    for name, ok in verdicts:
        print(f"{'meets' if ok else 'MISSES'}: {name}")


if __name__ == "__main__":
    main()
