"""Stores: the ``JobStore`` and ``MapStore`` seams and their embedded SQLite default."""

from __future__ import annotations

from service.store.base import (
    TERMINAL,
    JobRecord,
    JobState,
    JobStore,
    MapLimitReached,
    MapPage,
    MapRecord,
    MapStore,
    Page,
)
from service.store.sqlite import SqliteJobStore

__all__ = [
    "TERMINAL",
    "JobRecord",
    "JobState",
    "JobStore",
    "MapLimitReached",
    "MapPage",
    "MapRecord",
    "MapStore",
    "Page",
    "SqliteJobStore",
]
