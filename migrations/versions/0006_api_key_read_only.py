"""API keys may be read-only: a key for the people who browse a team's tracks (the pages, the 3D viewer,
the exports) that cannot upload, submit, rename or delete anything.

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("api_key") as batch:
        batch.add_column(sa.Column("read_only", sa.Boolean(), nullable=False, server_default=sa.false()))


def downgrade() -> None:
    with op.batch_alter_table("api_key") as batch:
        batch.drop_column("read_only")
