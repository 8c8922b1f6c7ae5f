"""Every clip a job works on, in its own table: a clip's job list finds the train jobs on it (a list of
clips in their params) and the renders and evaluations of its runs, not only the jobs on that one clip.

Revision ID: 0007
Revises: 0006
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def _ids(params: dict, *keys: str) -> list[int]:
    values = [params.get(key) for key in keys]
    flat = [v for value in values for v in (value if isinstance(value, list) else [value])]
    return [v for v in flat if isinstance(v, int) and not isinstance(v, bool)]


def upgrade() -> None:
    job_clip = op.create_table(
        "job_clip",
        sa.Column("job_id", sa.Integer(), sa.ForeignKey("job.id", name="fk_job_clip_job_id_job", ondelete="CASCADE"),
                  nullable=False),
        sa.Column("clip_id", sa.Integer(), sa.ForeignKey("clip.id", name="fk_job_clip_clip_id_clip", ondelete="CASCADE"),
                  nullable=False),
        sa.PrimaryKeyConstraint("job_id", "clip_id", name="pk_job_clip"),
    )
    op.create_index("ix_job_clip_clip_id", "job_clip", ["clip_id"])
    # The jobs before this revision: the clips their params name, then those of the runs they name.
    connection = op.get_bind()
    job = sa.table("job", sa.column("id", sa.Integer()), sa.column("clip_id", sa.Integer()), sa.column("params", sa.JSON()))
    clips = set(connection.scalars(sa.select(sa.column("id")).select_from(sa.table("clip"))))
    run_clip = dict(connection.execute(sa.select(sa.column("id"), sa.column("clip_id")).select_from(sa.table("track_run"))).all())
    rows = []
    for job_id, clip_id, params in connection.execute(sa.select(job.c.id, job.c.clip_id, job.c.params)).all():
        params = params or {}
        named = [clip_id, *_ids(params, "clip_id", "clip_ids"), *(run_clip.get(r) for r in _ids(params, "run_id", "run_ids"))]
        rows += [{"job_id": job_id, "clip_id": c} for c in dict.fromkeys(named) if c in clips]
    if rows:
        op.bulk_insert(job_clip, rows)


def downgrade() -> None:
    op.drop_index("ix_job_clip_clip_id", "job_clip")
    op.drop_table("job_clip")
