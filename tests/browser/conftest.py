"""Browser tests: Playwright (Python) driving Debian's Chromium against the real app.

The app is the real ``create_app`` with its process pool, served by uvicorn on a free loopback
port (``tests.service.conftest.LiveServer``). Without a ``chromium`` binary on PATH the tests skip
with one line saying how to enable them (``playwright install`` cannot download browsers here;
``ENABLE`` says what to install).
Every request the page makes is recorded; anything not for 127.0.0.1 is aborted and fails the
test, and so does any console error or uncaught page error.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import pytest

from service.settings import Settings
from tests.service.conftest import LiveServer

CHROMIUM = shutil.which("chromium")
ENABLE = "browser tests need Debian's Chromium: apt-get update && apt-get install -y chromium"
LAUNCH_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
LOCAL_SCHEMES = {"data", "blob", "about"}


@dataclass
class Watch:
    """What a page did: console errors, page errors, and every request URL."""

    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)

    def assert_clean(self) -> None:
        assert not self.blocked, f"requests left 127.0.0.1: {self.blocked}"
        assert not self.errors, f"console errors: {self.errors}"


def is_local(url: str) -> bool:
    parts = urlsplit(url)
    return parts.scheme in LOCAL_SCHEMES or parts.hostname == "127.0.0.1"


# Module scope, not session: Playwright's sync API keeps an event loop running in the main thread
# while it is open, and later tests that call asyncio.run() would fail.
@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    db = tmp_path_factory.mktemp("browser-store") / "jobs.sqlite3"
    live = LiveServer(Settings(workers=2, db=str(db)))
    with live:
        yield f"http://127.0.0.1:{live.port}"


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        instance = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS)
        yield instance
        instance.close()


@pytest.fixture
def page(browser: Any) -> Iterator[tuple[Any, Watch]]:
    context = browser.new_context(viewport={"width": 1360, "height": 1000})
    watch = Watch()
    page = context.new_page()

    def route(route: Any) -> None:
        url = route.request.url
        watch.requests.append(url)
        if is_local(url):
            route.continue_()
        else:
            watch.blocked.append(url)
            route.abort()

    context.route("**/*", route)
    page.on("console", lambda m: watch.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: watch.errors.append(f"page error: {e}"))
    yield page, watch
    context.close()
