"""Job stores: the ``JobStore`` seam and its embedded SQLite default."""

from __future__ import annotations

from service.store.base import TERMINAL, JobRecord, JobState, JobStore, Page
from service.store.sqlite import SqliteJobStore

__all__ = ["TERMINAL", "JobRecord", "JobState", "JobStore", "Page", "SqliteJobStore"]
