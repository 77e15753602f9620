"""The app under test: the real ``create_app`` with its real process pool (2 workers), served by
uvicorn on a free loopback port in a thread, started once per test module, with small limits so
that limit errors are cheap to provoke. Tests talk real HTTP to it with ``httpx``."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
import uvicorn

from service.app import create_app
from service.settings import Settings

TEST_LIMITS = {
    "workers": 2,
    "max_body_bytes": 200_000,
    "max_grid_cells": 10_000,
    "max_raster_cells": 40_000,
    "max_polygons": 20,
    "max_vertices": 50,
    "max_ants_x_iterations": 200_000,
    "sync_time_limit_s": 20.0,
}


def make_settings(**overrides: object) -> Settings:
    return Settings(**{**TEST_LIMITS, **overrides})


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class LiveServer:
    """uvicorn serving ``create_app(settings)`` in a background thread."""

    def __init__(self, settings: Settings) -> None:
        self.app = create_app(settings)
        self.port = free_port()
        config = uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on"
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)

    def __enter__(self) -> httpx.Client:
        self.thread.start()
        # A cold numba cache compiles every kernel in the workers' initializer: on a loaded
        # 2-core machine that has taken over 120 s.
        deadline = time.monotonic() + 300
        while not self.server.started:
            if not self.thread.is_alive():
                raise RuntimeError("the app did not start: its startup failed (see the log)")
            if time.monotonic() > deadline:
                raise RuntimeError("the app did not start within 300 s")
            time.sleep(0.05)
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=60)
        return self.client

    def __exit__(self, *exc: object) -> None:
        self.client.close()
        self.server.should_exit = True
        self.thread.join(timeout=30)


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A client of the started app (lifespan entered: pool warmed up; job store in a temp dir)."""
    db = tmp_path_factory.mktemp("store") / "jobs.sqlite3"
    with LiveServer(make_settings(db=str(db))) as client:
        yield client
