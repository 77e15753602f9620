"""Settings come from PLANNER_* environment variables, read when the app is built."""

from __future__ import annotations

import os

import pytest
from pydantic import ValidationError

from service.app import create_app
from service.settings import Settings, available_cpus


def test_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(os.environ):
        if name.startswith("PLANNER_"):
            monkeypatch.delenv(name)
    settings = Settings()
    assert (settings.host, settings.port) == ("127.0.0.1", 8000)
    assert settings.workers == available_cpus() == len(os.sched_getaffinity(0))


def test_environment_overrides(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PLANNER_WORKERS", "3")
    monkeypatch.setenv("PLANNER_PORT", "9123")
    monkeypatch.setenv("PLANNER_MAX_GRID_CELLS", "100")
    settings = Settings()
    assert (settings.workers, settings.port, settings.max_grid_cells) == (3, 9123, 100)
    assert create_app().state.settings == settings  # the factory reads the environment


def test_invalid_environment_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PLANNER_WORKERS", "0")
    with pytest.raises(ValidationError, match="workers"):
        Settings()
