"""Settings come from PLANNER_* environment variables, read when the app is built."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from pydantic import ValidationError

from service.app import create_app
from service.settings import Settings, available_cpus, cgroup_cpu_limit


def test_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(os.environ):
        if name.startswith("PLANNER_"):
            monkeypatch.delenv(name)
    settings = Settings()
    assert (settings.host, settings.port) == ("127.0.0.1", 8000)
    quota = cgroup_cpu_limit()
    expected = len(os.sched_getaffinity(0))
    if quota is not None:
        expected = min(expected, max(1, math.ceil(quota)))
    assert settings.workers == available_cpus() == expected


def test_cgroup_cpu_quota_is_read_for_v2_and_v1(tmp_path: Path) -> None:
    (tmp_path / "cpu.max").write_text("200000 100000\n")
    assert cgroup_cpu_limit(str(tmp_path)) == 2.0
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert cgroup_cpu_limit(str(tmp_path)) is None
    (tmp_path / "cpu.max").unlink()
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("150000\n")
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert cgroup_cpu_limit(str(tmp_path)) == 1.5
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")
    assert cgroup_cpu_limit(str(tmp_path)) is None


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
