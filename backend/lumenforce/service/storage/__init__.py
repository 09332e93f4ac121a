"""Trial database of the monitoring service: models, migrations, store, recorder."""

from .db import (
    current_revision,
    downgrade,
    downgrade_from_config,
    head_revision,
    make_engine,
    migrations_dir,
    open_database,
    upgrade,
    upgrade_from_config,
)
from .errors import StorageError, TrialNotFound, TrialStateError, TrialValueError
from .export import CSV_TABLES, FRAME_CSV_COLUMNS, ROBOT_CSV_COLUMNS
from .recorder import Recorder
from .store import SUMMARY_METRICS, TrialInfo, TrialStore

__all__ = [
    "CSV_TABLES", "FRAME_CSV_COLUMNS", "ROBOT_CSV_COLUMNS", "SUMMARY_METRICS", "Recorder",
    "StorageError", "TrialInfo", "TrialNotFound", "TrialStateError", "TrialStore",
    "TrialValueError", "current_revision", "downgrade", "downgrade_from_config",
    "head_revision", "make_engine", "migrations_dir", "open_database", "upgrade",
    "upgrade_from_config",
]
