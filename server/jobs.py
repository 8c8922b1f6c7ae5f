"""What a job's params name (clips, models, runs, other jobs), and a new job with the clips it works on."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import Clip, Job, JobClip, ModelVersion, TrackRun

# Job params that name the team's rows, and the table of each: checked at submission (another team's id is a
# 404, not a failed job) and read before a delete (a row an unfinished job names is refused).
PARAM_ROWS = {"clip_id": Clip, "clip_ids": Clip, "model_version_id": ModelVersion, "init_model_version_id": ModelVersion,
              "run_id": TrackRun, "run_ids": TrackRun, "pseudolabel_job_ids": Job}


def named_ids(params: dict, model: type) -> list[int]:
    """The ids of `model`'s rows that a job's params name, in the params' order."""
    ids: dict[int, None] = {}
    for key, table in PARAM_ROWS.items():
        values = params.get(key) if table is model else None
        ids.update((v, None) for v in (values if isinstance(values, list) else [values]) if isinstance(v, int))
    return list(ids)


def clips_worked_on(session: Session, params: dict) -> list[int]:
    """The clips the params name, then those of the runs they name (a render or an evaluate job's)."""
    runs = named_ids(params, TrackRun)
    through_runs = session.scalars(select(TrackRun.clip_id).where(TrackRun.id.in_(runs), TrackRun.clip_id.is_not(None))
                                   .order_by(TrackRun.id)) if runs else []
    return list(dict.fromkeys([*named_ids(params, Clip), *through_runs]))


def new_job(session: Session, team_id: int, kind: str, params: dict) -> Job:
    """A queued job, added to the session with a JobClip row per clip it works on, so that a clip's job list
    (`GET /v1/jobs?clip_id=`) finds a train job on many clips and a render of one of its runs too."""
    clip_id = params.get("clip_id")
    job = Job(team_id=team_id, kind=kind, params=params, state="queued", stage="queued",
              clip_id=clip_id if isinstance(clip_id, int) else None,
              clip_links=[JobClip(clip_id=c) for c in clips_worked_on(session, params)])
    session.add(job)
    return job
