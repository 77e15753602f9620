"""Screenshots of the playground for the README: ``python scripts/screenshots.py``.

Starts the service (``python -m service``) on a free loopback port with a throw-away job store,
drives Debian's Chromium through Playwright (``apt-get install -y chromium``; the ``dev`` extra
has ``playwright``), runs the comparisons a new user would, and writes PNGs to ``docs/img/``.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "img"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# (file, example, algorithms, toggles)
SHOTS = [
    ("playground-grid.png", "aco_textbook_20x20", ["aco_hybrid", "astar", "theta_star"], []),
    (
        "playground-polygons.png",
        "factory_polygons",
        ["aco_maklink", "visibility_graph"],
        ["#show-graph"],
    ),
]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_ready(url: str, process: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit("the service exited during start-up")
        try:
            with urllib.request.urlopen(f"{url}/readyz", timeout=2) as response:
                if response.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise SystemExit("the service did not become ready in 120 s")


def shoot(
    page: Any, url: str, name: str, example: str, algorithms: list[str], toggles: list[str]
) -> None:
    page.goto(f"{url}/")
    page.wait_for_selector("body[data-ready=true]")
    page.get_by_test_id("example-select").select_option(example)
    page.get_by_test_id("algorithm-select").select_option(algorithms)
    for toggle in toggles:
        page.locator(toggle).check()
    page.get_by_test_id("run").click()
    page.wait_for_function(
        f"document.querySelectorAll('[data-testid=result-row]').length === {len(algorithms)}",
        timeout=120_000,
    )
    page.screenshot(path=str(OUT / name), full_page=True)
    sys.stdout.write(f"wrote docs/img/{name}\n")


def main() -> None:
    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("needs Debian's Chromium: apt-get update && apt-get install -y chromium")
    OUT.mkdir(parents=True, exist_ok=True)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "PLANNER_PORT": str(port),
            "PLANNER_HOST": "127.0.0.1",
            "PLANNER_WORKERS": "2",
            "PLANNER_DB": f"{tmp}/jobs.sqlite3",
        }
        process = subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env)
        try:
            wait_ready(url, process)
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, args=ARGS)
                page = browser.new_page(viewport={"width": 1360, "height": 900})
                for shot in SHOTS:
                    shoot(page, url, *shot)
                browser.close()
        finally:
            process.terminate()
            process.wait(timeout=30)


if __name__ == "__main__":
    main()
