"""The 90 % interval of each contact's force magnitude (f_lo_N, f_hi_N). Contacts recorded
before this revision keep their data and have none (NULL: their contacts.csv cells are empty).

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-22
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("contacts") as batch:
        batch.add_column(sa.Column("f_lo_N", sa.Double(), nullable=True))
        batch.add_column(sa.Column("f_hi_N", sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("contacts") as batch:
        batch.drop_column("f_hi_N")
        batch.drop_column("f_lo_N")
