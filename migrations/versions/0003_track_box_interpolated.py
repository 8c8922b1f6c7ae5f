"""Track boxes filled offline between two of a track's frames (`fill_gaps` of the `track` job) are marked,
so exports and pages can tell them from detections.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("track_box") as batch:
        batch.add_column(sa.Column("interpolated", sa.Boolean(), nullable=False, server_default=sa.false()))


def downgrade() -> None:
    with op.batch_alter_table("track_box") as batch:
        batch.drop_column("interpolated")
