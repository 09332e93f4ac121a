"""Engines and migrations: up/down/up on SQLite and PostgreSQL, the models match the
migrations, SQLite pragmas, and errors that name the cause."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text

from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.storage import (
    StorageError,
    current_revision,
    downgrade,
    downgrade_from_config,
    head_revision,
    make_engine,
    upgrade,
    upgrade_from_config,
)
from lumenforce.service.storage import db as db_module
from lumenforce.service.storage.models import Base

TABLES = {"trials", "frames", "contacts", "resultants", "robot_samples", "images"}


def _tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(inspect(engine).get_table_names()) - {"alembic_version"}
    finally:
        engine.dispose()


def test_up_down_up(db_url: str) -> None:
    assert current_revision(db_url) is None
    assert upgrade(db_url) == head_revision() == "0006"
    assert _tables(db_url) == TABLES
    assert downgrade(db_url, "base") is None
    assert _tables(db_url) == set()
    assert current_revision(db_url) is None
    assert upgrade(db_url) == "0006"
    assert _tables(db_url) == TABLES


def test_the_tare_and_rig_migrations_keep_what_was_recorded_before_them(db_url: str) -> None:
    """0001 -> 0002 adds the bias columns: earlier rows keep their values, with no bias;
    0003 the trials' rig."""
    upgrade(db_url, "0001")
    engine = make_engine(db_url)
    try:
        with engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO trials (id, target, guidewire, operator, notes, status, created_at) "
                "VALUES (1, 'LSA', 'stiff-035', 'op', '', 'stopped', '2026-12-01 10:00:00+00')"))
            conn.execute(text('INSERT INTO resultants (trial_id, t_s, "fx_N", "fy_N", "fz_N", '
                              '"tx_Nmm", "ty_Nmm", "tz_Nmm") VALUES (1, 0.5, 0.1, 0.2, 0.3, 4, 5, '
                              '6)'))
        assert upgrade(db_url, "0002") == "0002"
        with engine.connect() as conn:
            row = conn.execute(text("SELECT * FROM resultants")).mappings().one()
        # 0003 gives the trials recorded before rigs the migrating service's rig
        # 0003 rig, 0004 config, 0005 replay, 0006 the contacts' force intervals
        assert upgrade(db_url, rig_name="bench-2") == "0006"
        with engine.connect() as conn:
            trial = conn.execute(text("SELECT * FROM trials")).mappings().one()
    finally:
        engine.dispose()
    assert (row["t_s"], row["fx_N"], row["fz_N"], row["tz_Nmm"]) == (0.5, 0.1, 0.3, 6.0)
    assert all(row[c] is None for c in ("bias_fx_N", "bias_fy_N", "bias_fz_N", "bias_tx_Nmm",
                                        "bias_ty_Nmm", "bias_tz_Nmm"))
    assert (trial["id"], trial["rig"], trial["target"], trial["status"]) == (
        1, "bench-2", "LSA", "stopped")


def test_models_match_migrations(db_url: str) -> None:
    """No model change is missing a migration: autogenerate finds nothing to do at head."""
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        with engine.connect() as connection:
            diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    finally:
        engine.dispose()
    assert diff == []


def test_indexes_and_cascade_in_schema(db_url: str) -> None:
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        insp = inspect(engine)
        frame_indexes = {tuple(ix["column_names"]) for ix in insp.get_indexes("frames")}
        assert {("trial_id", "frame"), ("trial_id", "t_s")} <= frame_indexes
        for table in TABLES - {"trials"}:
            (fk,) = insp.get_foreign_keys(table)
            assert fk["referred_table"] == "trials"
            assert fk["options"].get("ondelete") == "CASCADE"
    finally:
        engine.dispose()


def test_sqlite_engine_pragmas_and_folder(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "trials.sqlite"
    engine = make_engine(f"sqlite:///{path}")
    try:
        with engine.connect() as connection:
            assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
            assert (connection.exec_driver_sql("PRAGMA busy_timeout").scalar() or 0) >= 1000
    finally:
        engine.dispose()
    assert path.parent.is_dir()


def test_config_functions_use_the_rig_database(tmp_path: Path) -> None:
    config = rig_config_from_dict({"server": {"data_dir": str(tmp_path / "data")}}, environ={})
    assert upgrade_from_config(config) == "0006"
    assert (tmp_path / "data" / "lumenforce.sqlite").is_file()
    assert downgrade_from_config(config, "base") is None
    assert current_revision(config.database_url()) is None


def test_bad_url_and_revision_name_the_cause(tmp_path: Path) -> None:
    with pytest.raises(StorageError, match="not a SQLAlchemy URL"):
        make_engine("no url at all")
    url = f"sqlite:///{tmp_path / 't.sqlite'}"
    with pytest.raises(StorageError, match="'nonsense'"):
        upgrade(url, "nonsense")


def test_missing_migrations_folder_is_named(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(db_module, "MIGRATIONS_DIR", tmp_path / "nowhere")
    with pytest.raises(StorageError, match=r"nowhere/env\.py is missing"):
        upgrade(f"sqlite:///{tmp_path / 't.sqlite'}")
