"""deploy/compose.yaml (no Docker engine here to run it): every setting it passes is a real
``PLANNER_*`` setting, every command is one this package answers, and the proxy balances over
both API replicas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from service.dask_cluster import command
from service.settings import Settings

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def compose() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    return data


def test_the_topology_is_two_apis_a_proxy_postgres_a_scheduler_and_two_workers() -> None:
    services = compose()["services"]
    assert set(services) == {
        "postgres", "scheduler", "worker-1", "worker-2", "api-1", "api-2", "proxy"
    }  # fmt: skip
    config = (DEPLOY / "nginx.conf").read_text()
    assert "server api-1:8000" in config and "server api-2:8000" in config


def test_every_api_setting_is_a_real_setting_and_replicas_have_distinct_ids() -> None:
    services = compose()["services"]
    fields = {f"PLANNER_{name.upper()}" for name in Settings.model_fields}
    ids = set()
    for name in ("api-1", "api-2"):
        env = services[name]["environment"]
        assert set(env) <= fields, set(env) - fields
        settings = Settings(**{k.removeprefix("PLANNER_").lower(): v for k, v in env.items()})
        assert settings.backend == "dask" and settings.store == "postgres"
        ids.add(settings.replica_id)
    assert len(ids) == 2


def test_cluster_commands_are_the_packages_own() -> None:
    services = compose()["services"]
    for name in ("scheduler", "worker-1", "worker-2"):
        argv = services[name]["command"]
        assert argv[:3] == ["python", "-m", "service.dask_cluster"]
        built = command(argv[3:])  # parses: a typo in the compose file fails here
        assert "dask" in built
