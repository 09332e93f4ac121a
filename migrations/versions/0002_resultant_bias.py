"""The F/T tare: every resultant sample keeps the bias it was tared by (raw = tared + bias).

Rows recorded before this revision keep their values and get NULL bias: they were never tared
by the service (the sensor's own zero), which the export shows as empty cells.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-21
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

BIAS_COLUMNS = ("bias_fx_N", "bias_fy_N", "bias_fz_N", "bias_tx_Nmm", "bias_ty_Nmm",
                "bias_tz_Nmm")


def upgrade() -> None:
    with op.batch_alter_table("resultants") as batch:
        for name in BIAS_COLUMNS:
            batch.add_column(sa.Column(name, sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("resultants") as batch:
        for name in reversed(BIAS_COLUMNS):
            batch.drop_column(name)
