"""Initial schema: trials and their recorded frames, contacts, F/T resultants, robot samples.

Revision ID: 0001
Revises:
Create Date: 2025-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ROW_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def _float(name: str, nullable: bool = True) -> sa.Column:
    return sa.Column(name, sa.Double(), nullable=nullable)


def _row_table(name: str, *columns: sa.Column) -> None:
    op.create_table(
        name,
        sa.Column("id", ROW_ID, nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        *columns,
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE",
                                name=f"fk_{name}_trial_id_trials"),
        sa.PrimaryKeyConstraint("id", name=f"pk_{name}"),
    )


def upgrade() -> None:
    op.create_table(
        "trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("target", sa.String(16), nullable=False),
        sa.Column("guidewire", sa.String(200), nullable=False),
        sa.Column("operator", sa.String(200), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("stopped_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint("status IN ('created', 'recording', 'stopped', 'interrupted')",
                           name="ck_trials_status"),
        sa.PrimaryKeyConstraint("id", name="pk_trials"),
    )
    op.create_index("ix_trials_one_recording", "trials", ["status"], unique=True,
                    sqlite_where=sa.text("status = 'recording'"),
                    postgresql_where=sa.text("status = 'recording'"))

    _row_table(
        "frames",
        sa.Column("frame", sa.Integer(), nullable=False),
        _float("t_s", nullable=False),
        sa.Column("status", sa.String(32), nullable=False),
        *(_float(c) for c in ("length_mm", "tip_x_mm", "tip_y_mm")),
        sa.Column("n_contacts", sa.Integer(), nullable=True),
        *(_float(c) for c in ("max_f_N", "max_stress_MPa", "shape_rmse_mm", "shape_maxe_mm",
                              "seconds", "deflection_mm", "sum_fx_N", "sum_fy_N",
                              "latency_ms")),
    )
    op.create_index("ix_frames_trial_id_frame", "frames", ["trial_id", "frame"])
    op.create_index("ix_frames_trial_id_t_s", "frames", ["trial_id", "t_s"])

    _row_table(
        "contacts",
        sa.Column("frame", sa.Integer(), nullable=False),
        _float("t_s", nullable=False),
        sa.Column("contact_id", sa.Integer(), nullable=False),
        *(_float(c) for c in ("s_mm", "x_mm", "y_mm", "fx_N", "fy_N", "f_N", "fn_N", "ft_N")),
    )
    op.create_index("ix_contacts_trial_id_frame", "contacts", ["trial_id", "frame"])

    _row_table(
        "resultants",
        _float("t_s", nullable=False),
        *(_float(c) for c in ("fx_N", "fy_N", "fz_N", "tx_Nmm", "ty_Nmm", "tz_Nmm")),
    )
    op.create_index("ix_resultants_trial_id_t_s", "resultants", ["trial_id", "t_s"])

    _row_table(
        "robot_samples",
        _float("t_s", nullable=False),
        *(_float(c) for c in ("insertion_mm", "rotation_deg", "insertion_mm_s",
                              "rotation_deg_s")),
        sa.Column("state", sa.String(32), nullable=True),
    )
    op.create_index("ix_robot_samples_trial_id_t_s", "robot_samples", ["trial_id", "t_s"])


def downgrade() -> None:
    for table in ("robot_samples", "resultants", "contacts", "frames"):
        op.drop_table(table)  # its indexes go with it
    op.drop_index("ix_trials_one_recording", table_name="trials")
    op.drop_table("trials")
