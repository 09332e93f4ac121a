"""Fixtures of the storage tests: a migrated database on SQLite (always) and on PostgreSQL
(when LUMENFORCE_TEST_POSTGRES_URL names a server; .ci/postgres.sh starts one)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine

from lumenforce.service.storage import downgrade, make_engine, upgrade

POSTGRES_ENV = "LUMENFORCE_TEST_POSTGRES_URL"


def postgres_url() -> str:
    """The test server's URL, or skip naming the variable to set."""
    url = os.environ.get(POSTGRES_ENV, "").strip()
    if not url:
        pytest.skip(f"{POSTGRES_ENV} is not set (start a server with .ci/postgres.sh and "
                    "export its URL)")
    return url


@pytest.fixture
def pg_url() -> Iterator[str]:
    """A PostgreSQL database with no LumenForce tables, emptied again afterwards."""
    url = postgres_url()
    downgrade(url, "base")
    yield url
    downgrade(url, "base")


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty (unmigrated) database on each backend."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'db' / 'trials.sqlite'}"
    else:
        yield request.getfixturevalue("pg_url")


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    """An engine on a database migrated to head."""
    upgrade(db_url)
    eng = make_engine(db_url)
    yield eng
    eng.dispose()
