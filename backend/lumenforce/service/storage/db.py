"""Engines and schema migrations of the trial database.

`make_engine` opens any SQLAlchemy URL; SQLite files get WAL journaling (readers never block
the recorder), foreign keys (ON DELETE CASCADE) and a busy timeout. The schema is managed by
the Alembic scripts in the repository's top-level ``migrations/`` folder, driven from here
(no alembic.ini needed): `upgrade`, `downgrade`, `current_revision`.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path
from typing import TYPE_CHECKING, Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError
from sqlalchemy.pool import StaticPool

from .errors import StorageError

if TYPE_CHECKING:
    from lumenforce.service.config import RigConfig

SQLITE_BUSY_TIMEOUT_MS = 10_000
MIGRATIONS_DIR = Path(__file__).resolve().parents[4] / "migrations"
"""The repository's top-level migrations/ folder (backend/lumenforce/service/storage/..)."""


def _url(url: str | URL) -> URL:
    try:
        return make_url(url)
    except ArgumentError as exc:
        raise StorageError(f"database URL {str(url)!r} is not a SQLAlchemy URL ({exc})") from None


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    """WAL journal, foreign keys and a busy timeout on every new SQLite connection."""
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = FULL")  # a commit survives power loss too
    finally:
        cursor.close()


def make_engine(url: str | URL, **kwargs: Any) -> Engine:
    """An engine for ``url``. SQLite: the file's parent folder is created, WAL journal,
    foreign_keys=ON, busy_timeout; ``sqlite://`` (memory) is shared by all threads. Any other
    URL is used as is (e.g. ``postgresql+psycopg://user@host/db``)."""
    parsed = _url(url)
    if parsed.get_backend_name() != "sqlite":
        try:
            return create_engine(parsed, pool_pre_ping=True, **kwargs)
        except (ArgumentError, ImportError) as exc:
            raise StorageError(f"database URL {parsed!r}: cannot open ({exc})") from None
    database = parsed.database or ""
    memory = database in ("", ":memory:") or database.startswith("file::memory:")
    if memory:
        kwargs.setdefault("poolclass", StaticPool)
        kwargs.setdefault("connect_args", {"check_same_thread": False})
    else:
        path = Path(database).expanduser()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # owner-only, like tokens.json (SQLite gives its -wal and -shm files the same mode)
            os.close(os.open(path, os.O_RDWR | os.O_CREAT, 0o600))
            os.chmod(path, 0o600)
        except OSError as exc:
            raise StorageError(f"database {path}: cannot be opened for writing "
                               f"({exc.strerror or exc})") from None
        kwargs.setdefault("connect_args", {"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
    engine = create_engine(parsed, **kwargs)
    event.listen(engine, "connect", _sqlite_pragmas)
    return engine


def migrations_dir() -> Path:
    """The Alembic script folder; StorageError naming the path when it is missing."""
    if not (MIGRATIONS_DIR / "env.py").is_file():
        raise StorageError(f"database migrations not found: {MIGRATIONS_DIR}/env.py is missing "
                           "(run LumenForce from a source checkout or an editable install)")
    return MIGRATIONS_DIR


def _alembic_config() -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    return cfg


def _engine_of(target: str | URL | Engine) -> tuple[Engine, bool]:
    if isinstance(target, Engine):
        return target, False
    return make_engine(target), True


def _cause(exc: BaseException) -> str:
    """The driver's own message of a database error on one line (startup failures are one
    line on stderr): SQLAlchemy's wrapper and its "Background on this error" link dropped."""
    cause = getattr(exc, "orig", None) or exc
    return " ".join(str(cause).split()) or type(cause).__name__


def _run(target: str | URL | Engine, action: str, revision: str,
         rig_name: str | None = None) -> str | None:
    cfg = _alembic_config()
    engine, owned = _engine_of(target)
    try:
        with engine.begin() as connection:
            cfg.attributes["connection"] = connection
            cfg.attributes["rig_name"] = rig_name  # 0003: the rig of the trials before it
            if action == "upgrade":
                command.upgrade(cfg, revision)
            else:
                command.downgrade(cfg, revision)
            return MigrationContext.configure(connection).get_current_revision()
    except (SQLAlchemyError, sqlite3.Error) as exc:
        raise StorageError(f"database {engine.url!r}: {action} to {revision} failed "
                           f"({_cause(exc)})") from None
    except CommandError as exc:
        raise StorageError(f"database {engine.url!r}: cannot {action} to {revision!r} "
                           f"({exc})") from None
    finally:
        if owned:
            engine.dispose()


def upgrade(url: str | URL | Engine, revision: str = "head", rig_name: str | None = None
            ) -> str | None:
    """Migrate the database up to ``revision``; returns the revision it is at afterwards.
    rig_name: the rig the trials recorded before trials had one are given (migration 0003;
    default the host name)."""
    return _run(url, "upgrade", revision, rig_name)


def downgrade(url: str | URL | Engine, revision: str) -> str | None:
    """Migrate the database down to ``revision`` ("base": no tables); returns the new one."""
    return _run(url, "downgrade", revision)


def current_revision(url: str | URL | Engine) -> str | None:
    """The revision the database is at (None: not migrated yet)."""
    engine, owned = _engine_of(url)
    try:
        with engine.connect() as connection:
            return MigrationContext.configure(connection).get_current_revision()
    except SQLAlchemyError as exc:
        raise StorageError(f"database {engine.url!r}: cannot read its revision "
                           f"({_cause(exc)})") from None
    finally:
        if owned:
            engine.dispose()


def head_revision() -> str | None:
    """The newest revision of the migration scripts."""
    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def check_integrity(engine: Engine) -> None:
    """SQLite: PRAGMA quick_check (pages, indexes; a few ms per MB); StorageError naming the
    file and what is wrong when it is damaged or not a database. Other backends check
    themselves."""
    if engine.url.get_backend_name() != "sqlite" or not engine.url.database:
        return
    where = engine.url.database
    try:
        with engine.connect() as connection:
            problems = [str(row[0]) for row in connection.exec_driver_sql(
                "PRAGMA quick_check").fetchall()]
    except (SQLAlchemyError, sqlite3.Error) as exc:
        raise StorageError(f"database {where}: cannot be read ({_cause(exc)}); move it away to "
                           "start with an empty one, or restore a backup") from None
    if problems != ["ok"]:
        raise StorageError(f"database {where} is damaged (PRAGMA quick_check: "
                           f"{'; '.join(problems[:3])}); restore a backup or move it away")


def open_database(url: str | URL, rig_name: str | None = None) -> Engine:
    """An engine on ``url``, checked (SQLite's quick_check) and with the schema migrated to
    head: what the service runs at start (rig_name: see `upgrade`)."""
    engine = make_engine(url)
    try:
        check_integrity(engine)
        upgrade(engine, rig_name=rig_name)
    except BaseException:
        engine.dispose()
        raise
    return engine


def upgrade_from_config(config: RigConfig, revision: str = "head") -> str | None:
    """`lumenforce db upgrade`: migrate the rig's database ([server] database_url)."""
    return upgrade(config.database_url(), revision, config.server.rig_name)


def downgrade_from_config(config: RigConfig, revision: str) -> str | None:
    """`lumenforce db downgrade REV`: migrate the rig's database down to ``revision``."""
    return downgrade(config.database_url(), revision)
