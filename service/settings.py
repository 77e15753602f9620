"""Service settings, read from ``PLANNER_*`` environment variables (pydantic-settings).

Built by the app factory (``service.app.create_app``) or ``python -m service``, never at import
time. Every limit the API enforces lives here and is published by ``GET /v1/algorithms``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


def cgroup_cpu_limit(root: str = "/sys/fs/cgroup") -> float | None:
    """CPUs the container's CPU quota allows (cgroup v2 ``cpu.max``, v1 ``cfs_quota_us``);
    None when there is no quota."""
    try:
        quota, period = Path(f"{root}/cpu.max").read_text().split()[:2]
        if quota == "max":
            return None
        return int(quota) / int(period)
    except (OSError, ValueError):
        pass
    try:
        quota_us = int(Path(f"{root}/cpu/cpu.cfs_quota_us").read_text())
        period_us = int(Path(f"{root}/cpu/cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return None
    return quota_us / period_us if quota_us > 0 and period_us > 0 else None


def available_cpus() -> int:
    """CPUs this process may use: its affinity (container CPU sets included), capped by the
    cgroup CPU quota rounded up (``--cpus 2`` on a 64-core node: 2)."""
    try:
        cpus = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        cpus = max(1, os.cpu_count() or 1)
    quota = cgroup_cpu_limit()
    if quota is not None:
        cpus = min(cpus, max(1, math.ceil(quota)))
    return cpus


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="PLANNER_", extra="ignore", frozen=True)

    # -- server -------------------------------------------------------------------------
    host: str = Field(default="127.0.0.1", description="Interface uvicorn listens on.")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port uvicorn listens on.")
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"
    access_log: bool = Field(default=True, description="Log one line per request.")

    # -- worker pool --------------------------------------------------------------------
    workers: int = Field(
        default_factory=available_cpus, ge=1, le=256, description="Planning processes."
    )
    start_method: Literal["forkserver", "spawn"] = Field(
        default="forkserver", description="multiprocessing start method of the pool."
    )
    warm_up: bool = Field(default=True, description="Warm numba in every worker before serving.")
    backend: Literal["local", "dask"] = Field(
        default="local",
        description="Where planning runs: the local process pool, or a Dask cluster.",
    )
    dask_scheduler: str | None = Field(
        default=None,
        description="Dask scheduler address (tcp://host:port); unset: an in-process "
        "LocalCluster of `workers` processes (PLANNER_BACKEND=dask).",
    )

    # -- request limits -----------------------------------------------------------------
    max_body_bytes: int = Field(
        default=16 * 1024 * 1024, ge=1024, description="Request body bytes."
    )
    max_grid_cells: int = Field(default=4_194_304, ge=1, description="Cells of a grid map (H x W).")
    max_raster_cells: int = Field(
        default=4_194_304,
        ge=1,
        description="Cells when a polygon map is rasterised for a grid planner.",
    )
    max_polygons: int = Field(default=2000, ge=1, description="Obstacle polygons of a polygon map.")
    max_vertices: int = Field(default=2000, ge=3, description="Vertices of one obstacle polygon.")
    max_ants_x_iterations: int = Field(
        default=2_000_000, ge=1, description="ants x iterations of an ant-colony request."
    )
    max_mapf_agents: int = Field(
        default=1000, ge=1, le=100_000, description="Robots in one MAPF request."
    )
    max_mapf_agent_cells: int = Field(
        default=40_000_000,
        ge=1,
        description="Robots x free cells of a MAPF request (its distance tables).",
    )
    max_waypoints: int = Field(default=32, ge=0, description="Via points of one plan request.")
    max_output_poses: int = Field(
        default=100_000, ge=2, description="Poses of one nav_path (path length / pose_spacing)."
    )
    max_matrix_cells: int = Field(
        default=10_000, ge=1, description="sources x targets of one POST /v1/matrix."
    )
    sync_time_limit_s: float = Field(
        default=30.0, gt=0, description="Largest (and default) time_limit_s of POST /v1/plan."
    )
    hard_cap_grace_s: float = Field(
        default=5.0, ge=0, description="Extra seconds before POST /v1/plan gives up on a worker."
    )

    # -- jobs (issue 6) -----------------------------------------------------------------
    max_job_time_s: float = Field(default=600.0, gt=0, description="Largest time_limit_s of a job.")
    max_queue: int = Field(
        default=64, ge=1, description="Plans waiting for a pool slot (jobs and /v1/plan); then 503."
    )
    job_ttl_s: float = Field(default=3600.0, gt=0, description="Seconds a finished job is kept.")
    db: str = Field(default="./data/jobs.sqlite3", description="SQLite job store file.")
    store: Literal["sqlite", "postgres"] = Field(
        default="sqlite",
        description="Job store: the embedded SQLite file, or PostgreSQL shared by API replicas.",
    )
    postgres_url: str | None = Field(
        default=None,
        description="libpq URL of the PostgreSQL job store (PLANNER_STORE=postgres).",
    )
    replica_id: str | None = Field(
        default=None,
        max_length=200,
        description="This API replica's name in a shared store (owner of its jobs); unset: "
        "host name and port. A restarted replica with the same name takes its jobs back.",
    )
    lease_s: float = Field(
        default=15.0,
        gt=0,
        le=3600,
        description="Replicas: a replica's jobs are taken over by another this long after it "
        "stopped renewing (every third of it).",
    )

    # -- fleet maps and batches (issue 11) ---------------------------------------------------
    map_cache_bytes: int = Field(
        default=256 * 1024 * 1024,
        ge=0,
        description="Bytes of prepared registered maps each worker (and the API) keeps.",
    )
    max_maps: int = Field(
        default=1000,
        ge=1,
        description="Registered maps the store holds per API key (in total without keys).",
    )
    max_batch_items: int = Field(default=1000, ge=1, description="Items of one batch.")

    # -- security, limits per client, operations (issue 12) -------------------------------
    api_keys: str = Field(
        default="",
        repr=False,
        description="Comma-separated API keys; set, every /v1 call needs one (Bearer or "
        "X-API-Key). Empty with no keys file: the service is open.",
    )
    api_keys_file: str | None = Field(
        default=None,
        description="File of API keys, one per line: a plain key, or 'name:sha256:<hex>' (the "
        "key's SHA-256); '#' starts a comment.",
    )
    rate_limit_per_s: float = Field(
        default=100.0, ge=0, description="Requests per second per key (0: no limit)."
    )
    rate_limit_burst: int = Field(default=200, ge=1, description="Burst above the rate per key.")
    max_queued_jobs_per_key: int = Field(
        default=64, ge=1, description="Queued or running jobs one key may hold; then 429."
    )
    allowed_hosts: str = Field(
        default="*", description="Comma-separated Host names served ('*' any); others 400."
    )
    cors_origins: str = Field(
        default="", description="Comma-separated origins allowed cross-site ('' none)."
    )
    log_format: Literal["text", "json"] = Field(default="text", description="Log line format.")
    max_connections: int = Field(
        default=1000,
        ge=8,
        description="Open connections at once (capped below the fd limit); then the oldest "
        "idle connection is closed, or a new one gets 503.",
    )
    header_timeout_s: float = Field(
        default=10.0, gt=0, description="Seconds a client has to send its request headers (408)."
    )
    body_timeout_s: float = Field(
        default=30.0, gt=0, description="Seconds a client may pause while sending a body (408)."
    )
    body_budget_bytes: int = Field(
        default=32 * 1024 * 1024,
        ge=0,
        description="Bytes of request bodies over 64 KiB buffered and worked on at once; more "
        "wait (then 503 OVERLOADED). 0: no budget.",
    )
    body_wait_s: float = Field(
        default=10.0,
        gt=0,
        description="Seconds a large body waits for the body budget before 503 OVERLOADED.",
    )
    keep_alive_s: int = Field(default=5, ge=1, description="Idle keep-alive connection seconds.")
    db_sync: Literal["normal", "full"] = Field(
        default="normal",
        description="SQLite synchronous mode: normal (WAL; survives a crash of the service, "
        "a power cut may lose the last commits) or full (fsync per commit).",
    )
