"""The Dockerfile's policy, and its exact CMD started outside Docker (no engine on CI)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / "Dockerfile"


def instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) in order, continuation lines joined, comments dropped."""
    out: list[tuple[str, str]] = []
    pending = ""
    for line in DOCKERFILE.read_text().splitlines():
        stripped = line.strip()
        if not pending and (not stripped or stripped.startswith("#")):
            continue
        if stripped.endswith("\\"):
            pending += stripped[:-1] + " "
            continue
        text = (pending + stripped).strip()
        pending = ""
        keyword, _, args = text.partition(" ")
        out.append((keyword.upper(), args.strip()))
    return out


def stages() -> list[list[tuple[str, str]]]:
    result: list[list[tuple[str, str]]] = []
    for keyword, args in instructions():
        if keyword == "FROM":
            result.append([])
        result[-1].append((keyword, args))
    return result


def exec_form(args: str) -> list[str]:
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
    return value


def test_multi_stage_with_pinned_base_images() -> None:
    all_stages = stages()
    assert len(all_stages) >= 2
    names = set()
    for stage in all_stages:
        image, *rest = stage[0][1].split()
        if image in names:
            continue  # FROM an earlier stage
        assert re.fullmatch(r"python:3\.11-slim-bookworm", image), image
        if rest:
            names.add(rest[-1])


def test_last_stage_runs_as_a_numeric_non_root_user() -> None:
    users = [args for keyword, args in stages()[-1] if keyword == "USER"]
    assert users, "the final stage must set USER"
    match = re.fullmatch(r"(\d+)(?::(\d+))?", users[-1])
    assert match, f"USER {users[-1]!r} is not numeric"
    assert int(match.group(1)) != 0 and (match.group(2) is None or int(match.group(2)) != 0)


def test_healthcheck_is_exec_form_python_on_livez() -> None:
    checks = [args for keyword, args in stages()[-1] if keyword == "HEALTHCHECK"]
    assert len(checks) == 1
    _, _, command = checks[0].partition("CMD ")
    argv = exec_form(command)
    assert argv[0] == "python" and "/livez" in " ".join(argv)
    assert "curl" not in checks[0] and "wget" not in checks[0]


def test_one_exec_form_cmd_and_no_shell_entrypoint() -> None:
    last = stages()[-1]
    cmds = [args for keyword, args in last if keyword == "CMD"]
    assert len(cmds) == 1
    assert exec_form(cmds[0])[:3] == ["python", "-m", "service"]
    assert all(keyword != "ENTRYPOINT" for keyword, _ in last)


def test_hadolint_passes() -> None:
    hadolint = shutil.which("hadolint") or str(Path(sys.executable).parent / "hadolint")
    if not Path(hadolint).exists():
        pytest.skip("hadolint not installed")
    proc = subprocess.run(
        [hadolint, "--failure-threshold", "warning", str(DOCKERFILE)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_the_image_cmd_serves_livez(tmp_path: Path) -> None:
    cmds = [args for keyword, args in stages()[-1] if keyword == "CMD"]
    argv = exec_form(cmds[-1])
    port = _free_port()
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "PLANNER_HOST": "127.0.0.1",
        "PLANNER_PORT": str(port),
        "PLANNER_WORKERS": "1",
        "PLANNER_DB": str(tmp_path / "jobs.sqlite3"),
    }
    proc = subprocess.Popen(
        argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 120
        status = None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/livez", timeout=2) as r:
                    status = r.status
                    break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                time.sleep(0.2)
        assert status == 200, f"no 200 from /livez; exit code {proc.poll()}"
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            output, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            output, _ = proc.communicate()
    assert proc.returncode == 0, output  # a graceful shutdown on SIGTERM (docker stop)
    assert "Application shutdown complete" in output
    assert "Traceback" not in output and "leaked" not in output
