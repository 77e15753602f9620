"""Oversize bodies: six concurrent 14 MiB bodies of a 1.2 M-vertex polygon against
``python -m service`` – peak RSS growth of the API process and the worst ``/livez`` latency.

Every body is refused ``422 LIMIT_EXCEEDED`` by the streaming pre-count; what they cost is the
buffering and the scan. ``--budget`` sets ``PLANNER_BODY_BUDGET_BYTES`` (0: no budget) so the
figures with and without the body budget come from one command:

    python benchmarks/oversize.py --budget 0 --budget 16777216 --budget 33554432 [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def body() -> bytes:
    ring = [[i % 997 + 0.5, i % 991 + 0.5] for i in range(1_200_000)]
    doc = {
        "map": {"kind": "polygons", "bounds": [0, 0, 1000, 1000], "obstacles": [ring]},
        "start": [0.5, 0.5],
        "goal": [999.5, 999.5],
        "algorithm": "visibility_graph",
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def measure(budget: int, rounds: int, payload: bytes) -> None:
    port = free_port()
    folder = tempfile.mkdtemp(prefix="oversize-")
    env = {
        **os.environ,
        "PLANNER_PORT": str(port),
        "PLANNER_WORKERS": "2",
        "PLANNER_DB": f"{folder}/jobs.sqlite3",
        "PLANNER_MAX_BODY_BYTES": str(16 * 1024 * 1024),
        "PLANNER_BODY_BUDGET_BYTES": str(budget),
        "PLANNER_BODY_WAIT_S": "60",
        "PLANNER_ACCESS_LOG": "false",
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
        for number in range(rounds):
            before = rss_mib(proc.pid)
            peak = before
            answers: list[str] = []

            def send(answers: list[str] = answers) -> None:
                with httpx.Client(timeout=120) as client:
                    r = client.post(
                        url + "/v1/plan",
                        content=payload,
                        headers={"content-type": "application/json"},
                    )
                    answers.append(f"{r.status_code} {r.json().get('code')}")

            threads = [threading.Thread(target=send) for _ in range(6)]
            started = time.monotonic()
            for thread in threads:
                thread.start()
            livez: list[float] = []
            while any(t.is_alive() for t in threads):
                t0 = time.monotonic()
                httpx.get(url + "/livez", timeout=30)
                livez.append(time.monotonic() - t0)
                peak = max(peak, rss_mib(proc.pid))
                time.sleep(0.05)
            for thread in threads:
                thread.join()
            print(
                f"budget {budget / 2**20:g} MiB, round {number + 1}: RSS {before:.0f} -> peak "
                f"{peak:.0f} MiB (+{peak - before:.0f}), after {rss_mib(proc.pid):.0f}; /livez "
                f"worst {max(livez):.2f} s; {time.monotonic() - started:.1f} s; answers "
                f"{sorted(set(answers))} x{len(answers)}; load average {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, action="append", help="bytes; repeatable")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    payload = body()
    print(f"body: {len(payload) / 2**20:.1f} MiB")
    for budget in args.budget or [0, 16 * 2**20, 32 * 2**20]:
        measure(budget, args.rounds, payload)


if __name__ == "__main__":
    main()
