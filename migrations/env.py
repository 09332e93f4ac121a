"""Alembic environment of the LumenForce trial database.

Driven programmatically by `lumenforce.service.storage.db` (upgrade/downgrade), which passes
an open connection in ``config.attributes["connection"]``; without one (the alembic command
line) the URL comes from ``sqlalchemy.url`` or the environment variable LUMENFORCE_DATABASE_URL.
SQLite runs in batch mode (ALTER TABLE through table copies).
"""

from __future__ import annotations

import os

from alembic import context
from sqlalchemy.engine import Connection

from lumenforce.service.storage.db import make_engine
from lumenforce.service.storage.models import Base

config = context.config
target_metadata = Base.metadata


def _configure(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=target_metadata,
                      render_as_batch=connection.dialect.name == "sqlite", compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_offline() -> None:
    """Emit SQL to stdout (``alembic upgrade --sql``)."""
    url = config.get_main_option("sqlalchemy.url") or os.environ.get("LUMENFORCE_DATABASE_URL")
    if not url:
        raise RuntimeError("no database: set sqlalchemy.url or LUMENFORCE_DATABASE_URL")
    context.configure(url=url, target_metadata=target_metadata, literal_binds=True,
                      render_as_batch=url.startswith("sqlite"))
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _configure(connection)
        return
    url = config.get_main_option("sqlalchemy.url") or os.environ.get("LUMENFORCE_DATABASE_URL")
    if not url:
        raise RuntimeError("no database: set sqlalchemy.url or LUMENFORCE_DATABASE_URL")
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            _configure(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
