"""The runner's side of `worker.jobs.base.JobContext`: DB access, progress, cancellation, clip export."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy.orm import Session

from server.clips import write_kitti_sequence
from server.db.models import Clip, Job, utcnow
from server.db.session import session_scope
from server.storage import Storage
from worker.jobs.base import JobCancelled, JobFailed


def stage_key(stage: str) -> str:
    """Stages that differ only in their counters ("tracking frame 35/40") are one entry of the stage log,
    which keeps the latest text and when the first began."""
    return re.sub(r"\d+", "#", stage)


def stage_entry(stage: str, progress: float) -> dict[str, object]:
    return {"stage": stage, "at": utcnow().isoformat(), "progress": progress}


@dataclass
class RunnerContext:
    job_id: int
    team_id: int
    workdir: Path
    storage: Storage
    min_interval_s: float = 0.2  # progress writes closer together than this are dropped (but the last)
    _last_write: float = field(default=0.0, init=False, repr=False)
    _last_key: str = field(default="starting", init=False, repr=False)  # as the runner's claim logs it

    @contextmanager
    def session(self) -> Iterator[Session]:
        with session_scope() as session:
            yield session

    def progress(self, fraction: float, stage: str) -> None:
        """Per-frame calls are fine: the database sees at most one write per `min_interval_s`, and every
        new stage, which also goes to the job's stage log."""
        now = time.monotonic()
        key = stage_key(stage)
        new_stage = key != self._last_key
        if fraction < 1.0 and not new_stage and now - self._last_write < self.min_interval_s:
            return
        self._last_write, self._last_key = now, key
        with session_scope() as session:
            job = session.get(Job, self.job_id)
            if job is None or job.state == "cancelled":
                raise JobCancelled(f"job {self.job_id} was cancelled")
            job.progress = min(max(float(fraction), 0.0), 1.0)
            job.stage = stage[:200]
            # new lists: the JSON column does not see changes made in place
            if new_stage:
                job.stages = [*job.stages, stage_entry(job.stage, job.progress)]
            elif job.stages and job.stages[-1]["stage"] != job.stage:  # its counter moved on: "frame 40/40" at the end
                job.stages = [*job.stages[:-1], {**job.stages[-1], "stage": job.stage}]

    def materialize_clip(self, clip_id: int, dest: Path) -> Path:
        with session_scope() as session:
            clip = session.get(Clip, clip_id)
            if clip is None or clip.team_id != self.team_id:
                raise JobFailed(f"clip {clip_id} not found")
            if clip.status != "ready":
                raise JobFailed(f"clip {clip_id} is {clip.status}, not ready")
            return write_kitti_sequence(session, self.storage, clip, Path(dest))
