"""Where the API process's CPU goes under ``benchmarks/load.py``: a summary of its profiles.

``benchmarks/load.py --profile DIR`` records every HTTP slice of the API process with
``py-spy record --format raw --threads --nonblocking`` (on-CPU stacks, idle frames off; py-spy
lives in ``.bench/profile-venv``, never in the product's venv), and beside each profile the
user and system CPU seconds of every thread of the process over the same slice (from
``/proc/<pid>/task/*/stat``) and, in ``DIR/phases.json``, how many plans or jobs the case
answered. This script sorts the event loop's samples into categories by their innermost frame
that matches a rule below and turns their shares into CPU milliseconds per answered plan or job.
The other threads (the SQLite store's) are reported by their measured CPU.

Samples are taken while a thread is not idle, which on a loaded 2-core machine includes time
the loop is runnable but preempted: right after a system call that woke another process (a
worker, the client), the kernel often runs that one first, so raw sample shares overstate the
system calls several times over. Hence innermost frames on a system-call line (``SYSCALLS``)
share the loop's measured *system* CPU, and the Python frames its measured *user* CPU; samples
with no Python frame above the loop (``NATIVE``: uvloop's C code, or waiting for a core) get
no share, so uvloop's own C work is folded into the Python categories in proportion. The
milliseconds are measured CPU; the samples only split it.

Run: ``.venv/bin/python benchmarks/load.py --profile /tmp/prof`` then
``.venv/bin/python benchmarks/profile_api.py /tmp/prof`` (``--top 25``: the hottest innermost
frames of each case as well).
"""

from __future__ import annotations

import argparse
import json
import linecache
import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

# (category, regex on "function (file:line)"), tried on each frame from the innermost outwards;
# the first frame that matches any rule decides the sample's category (rules in this order).
# fmt: off
RULES: list[tuple[str, str]] = [
    ("IPC to workers (pickle, socketpair send/recv)", r"service/backends/local\.py|pickle"),
    ("store calls on the loop (SQLite store, JSON of records)", r"service/store/"),
    ("SSE (EventSourceResponse, event framing)", r"fastapi/sse|StreamingResponse|EventSource|"
     r"(_event|_state|_final|_unreported|summary|_time|job_events) \(service/routes/jobs"),
    ("HTTP response write (uvicorn send + socket write)", r"RequestResponseCycle\.send "),
    ("HTTP parsing (uvicorn/httptools)", r"uvicorn/protocols/http"),
    ("JSON encode/decode", r"_json_response|/json/|_json \(|jsonable|to_json|from_json"),
    ("pydantic validation / dump", r"pydantic|read_request|parse_request"),
    ("request -> task conversion (maps, numpy)", r"service/convert\.py|planners/|numpy"),
    ("metrics (prometheus-client)", r"prometheus_client|service/metrics\.py"),
    ("job manager (service/jobs.py)", r"service/jobs\.py"),
    ("routes (service/routes, planning)", r"service/routes/|service/planning\.py"),
    ("service middleware (edge, limits, connections)",
     r"service/(edge|middleware|connections|compression)\.py"),
    ("Starlette/FastAPI routing, exception wrappers", r"starlette/|fastapi/"),
    ("asyncio/anyio in Python (tasks, timeouts, streams)",
     r"asyncio/|anyio/|contextlib|weakref"),
]
# fmt: on
COMPILED = [(name, re.compile(rx)) for name, rx in RULES]
OTHER = "other"
LINE = re.compile(r"^thread \((\w+)\): (.*) (\d+)$")
FRAME = re.compile(r"^.* \((.+):(\d+)\)$")
# Innermost frames whose source line is a system call. On 2 busy cores such a sample is often
# not CPU at all: the loop, having just woken a worker, the client or the store thread, is
# runnable but preempted by it. These categories get the loop's measured *system* CPU, the
# others its measured *user* CPU (each in proportion to its samples).
SYSCALLS: list[tuple[str, str]] = [
    ("syscalls: socketpair send/recv to the workers", r"sock\.(send|recv)\("),
    ("syscalls: socket writes to the clients", r"transport\.write\("),
    ("syscalls: waking the store thread", r"_work_queue\.put\(|call_soon_threadsafe\("),
]
ROOT = Path(__file__).resolve().parents[1]


def source_line(frame: str) -> str:
    """The text of a frame's line, looked up in the repo, then on ``sys.path``."""
    m = FRAME.match(frame)
    if m is None:
        return ""
    rel, line = m.group(1), int(m.group(2))
    for base in [ROOT, *map(Path, sys.path)]:
        path = base / rel
        if path.is_file():
            return linecache.getline(str(path), line)
    return ""


# Innermost frame ``Runner.run``: no Python frame above the loop, i.e. uvloop's own C code
# (libuv polling, C-level task steps) *or* the loop woken and runnable, waiting for a core;
# py-spy cannot tell them apart without native stacks, so these samples get no CPU share.
NATIVE = "uvloop C code or waiting for a core (not split)"


def categorise(frames: list[str]) -> str:
    if frames and frames[-1].startswith("Runner.run (asyncio/runners.py"):
        return NATIVE
    if frames:
        text = source_line(frames[-1])
        for name, rx in SYSCALLS:
            if re.search(rx, text):
                return name
    for frame in reversed(frames):
        for name, rx in COMPILED:
            if rx.search(frame):
                return name
    return OTHER


def read(folder: Path) -> dict[str, dict[str, object]]:
    """Per case: main-thread category counts, leaf counts, thread CPU sums."""
    cases: dict[str, dict[str, object]] = {}
    for profile in sorted(folder.glob("*.txt")):
        m = re.match(r"(.+)-(\d+)-(\d+)$", profile.stem)
        if m is None:
            continue
        case, pid = m.group(1), m.group(2)
        entry = cases.setdefault(
            case, {"cats": Counter(), "leaves": Counter(), "cpu": defaultdict(float)}
        )
        cats, leaves, cpu = entry["cats"], entry["leaves"], entry["cpu"]
        assert isinstance(cats, Counter) and isinstance(leaves, Counter)
        assert isinstance(cpu, defaultdict)
        for line in profile.read_text().splitlines():
            hit = LINE.match(line)
            if hit is None or hit.group(1) != pid:
                continue  # the event loop (main thread) only; other threads by their CPU
            frames = hit.group(2).split(";")[1:]  # drop the thread name
            n = int(hit.group(3))
            cats[categorise(frames)] += n
            leaves[frames[-1] if frames else "?"] += n
        side = profile.with_suffix(".cpu.json")
        if side.exists():
            for tid, (user, system) in json.loads(side.read_text())["threads"].items():
                which = "main" if tid == pid else "other"
                cpu[f"{which}-user"] += user
                cpu[f"{which}-system"] += system
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="the DIR of load.py --profile DIR")
    parser.add_argument("--top", type=int, default=0, help="also list the N hottest frames")
    args = parser.parse_args()
    phases = json.loads((args.folder / "phases.json").read_text())
    for case, entry in read(args.folder).items():
        ops = int(phases.get(case, {}).get("ops", 0))
        cats, leaves, cpu = entry["cats"], entry["leaves"], entry["cpu"]
        assert isinstance(cats, Counter) and isinstance(leaves, Counter)
        assert isinstance(cpu, defaultdict)
        total = sum(cats.values())
        main_s = cpu["main-user"] + cpu["main-system"]
        other_s = cpu["other-user"] + cpu["other-system"]

        def per(seconds: float, ops: int = ops) -> float:
            return 1000 * seconds / ops if ops else float("nan")

        print(
            f"\n{case}: {ops} answered; API CPU per op {per(main_s + other_s):.3f} ms = "
            f"event loop {per(main_s):.3f} (user {per(cpu['main-user']):.3f}, system "
            f"{per(cpu['main-system']):.3f}) + other threads {per(other_s):.3f} (user "
            f"{per(cpu['other-user']):.3f}, system {per(cpu['other-system']):.3f}); "
            f"{total} loop samples"
        )
        sys_names = {name for name, _ in SYSCALLS}
        sys_n = sum(n for name, n in cats.items() if name in sys_names)
        user_n = total - sys_n - cats[NATIVE]
        print(f"  {'event loop: category':<58} {'samples':>7} {'CPU ms/op':>9}")
        for name, n in cats.most_common():
            share = n / total if total else 0.0
            if name == NATIVE:
                ms = float("nan")
            elif name in sys_names:
                ms = per(cpu["main-system"] * n / sys_n)
            else:
                ms = per(cpu["main-user"] * n / user_n)
            shown = "-" if name == NATIVE else f"{ms:.3f}"
            print(f"  {name:<58} {100 * share:>6.1f}% {shown:>9}")
        if other_s:
            print(f"  {'other threads (SQLite store thread), measured':<58} {'':>7} "
                  f"{per(other_s):>9.3f}")  # fmt: skip
        for frame, n in leaves.most_common(args.top):
            print(f"    {100 * n / total:5.1f}%  {frame}")


if __name__ == "__main__":
    main()
