"""Fixtures shared across the suite: real servers started by the suite itself."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import pytest

from tests.postgres import SKIP_REASON, PostgresCluster, binaries

_databases = itertools.count()


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[str]:
    """The superuser URL of a throwaway PostgreSQL cluster (one per test session)."""
    if binaries() is None:
        pytest.skip(SKIP_REASON)
    with PostgresCluster() as url:
        yield url


def new_database(cluster_url: str) -> str:
    """The URL of a fresh, empty database on the cluster."""
    import psycopg

    name = f"t{next(_databases)}"
    with psycopg.connect(cluster_url, autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")
    return cluster_url.rsplit("/", 1)[0] + "/" + name


@pytest.fixture
def postgres_url(postgres_cluster: str) -> str:
    """A fresh, empty database on the session's cluster, for one test."""
    return new_database(postgres_cluster)
