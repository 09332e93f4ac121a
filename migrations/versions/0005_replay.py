"""Replay: each recorded frame keeps the "frame" message the dashboard drew, and the camera
images at the live view's rate are kept in a table of their own. Trials recorded before this
revision keep their data; their replay has the charts but no overlay or images.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-21
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ROW_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    with op.batch_alter_table("frames") as batch:
        batch.add_column(sa.Column("message_json", sa.Text(), nullable=True))
    op.create_table(
        "images",
        sa.Column("id", ROW_ID, nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("message_json", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE",
                                name="fk_images_trial_id_trials"),
        sa.PrimaryKeyConstraint("id", name="pk_images"),
    )
    op.create_index("ix_images_trial_id_frame", "images", ["trial_id", "frame"])


def downgrade() -> None:
    op.drop_index("ix_images_trial_id_frame", table_name="images")
    op.drop_table("images")
    with op.batch_alter_table("frames") as batch:
        batch.drop_column("message_json")
