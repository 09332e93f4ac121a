"""Rigs: every trial names the rig that recorded it, and one trial records at a time per rig
(not per database), so the rigs of a lab can share one PostgreSQL.

The trials already there are kept and given the rig of the service that migrates (its
[server] rig_name, passed as the alembic attribute "rig_name"; the host name otherwise): before
this revision only one trial could record in a whole database, so they were one rig's.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-21
"""

from __future__ import annotations

import socket
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import context, op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

RECORDING = sa.text("status = 'recording'")


def _rig_name() -> str:
    name = context.config.attributes.get("rig_name") or socket.gethostname() or "rig"
    return str(name)[:100]


def upgrade() -> None:
    op.drop_index("ix_trials_one_recording", table_name="trials")
    with op.batch_alter_table("trials") as batch:
        batch.add_column(sa.Column("rig", sa.String(100), nullable=False,
                                   server_default=_rig_name()))
    with op.batch_alter_table("trials") as batch:
        batch.alter_column("rig", server_default=None)
    op.create_index("ix_trials_rig", "trials", ["rig"])
    op.create_index("ix_trials_one_recording_per_rig", "trials", ["rig"], unique=True,
                    sqlite_where=RECORDING, postgresql_where=RECORDING)


def downgrade() -> None:
    op.drop_index("ix_trials_one_recording_per_rig", table_name="trials")
    op.drop_index("ix_trials_rig", table_name="trials")
    with op.batch_alter_table("trials") as batch:
        batch.drop_column("rig")
    op.create_index("ix_trials_one_recording", "trials", ["status"], unique=True,
                    sqlite_where=RECORDING, postgresql_where=RECORDING)
