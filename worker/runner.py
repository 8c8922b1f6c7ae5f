"""The one job executor both runners call (Celery task and embedded thread pool).

All job state lives in the database, so the runners share every rule: a job already final is
skipped (duplicate delivery); a running job whose heartbeat is fresh is left to its live worker
(Redis redelivers jobs that outlast the visibility timeout); a running job whose heartbeat went
stale lost its worker and starts again from a clean slate after its partial outputs are deleted;
a job that keeps losing workers gives up after `job_max_attempts`.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import threading
import traceback
from datetime import UTC, datetime, timedelta
from pathlib import Path

from pydantic import ValidationError
from sqlalchemy import delete, select

from model.formats.errors import FormatError
from server.config import get_settings
from server.db.models import JOB_FINAL_STATES, Job, ModelVersion, PseudoLabel, TrackRun, utcnow
from server.db.session import session_scope
from server.storage import Storage, get_storage
from server.webhooks import job_ended
from worker.context import RunnerContext, stage_entry
from worker.jobs import registry
from worker.jobs.base import JobCancelled, JobFailed

log = logging.getLogger(__name__)


def job_prefixes(job_id: int) -> list[str]:
    """Storage prefixes a job may write under, besides those of the models it creates."""
    return [f"jobs/{job_id}/", f"pseudolabels/{job_id}/"]


def delete_outputs(storage: Storage, job_id: int) -> None:
    """Remove everything a (partial) earlier attempt of the job wrote: rows first, then files."""
    with session_scope() as session:
        model_ids = session.scalars(select(ModelVersion.id).where(ModelVersion.job_id == job_id)).all()
        session.execute(delete(PseudoLabel).where(PseudoLabel.job_id == job_id))
        session.execute(delete(TrackRun).where(TrackRun.job_id == job_id))
        session.execute(delete(ModelVersion).where(ModelVersion.job_id == job_id))
    for prefix in [*job_prefixes(job_id), *(f"models/{i}/" for i in model_ids)]:
        storage.delete_prefix(prefix)


LIVE = "live"  # execute_job's answer when another worker is still running the job


def _alive(job: Job, heartbeat_s: float) -> bool:
    beat = job.heartbeat_at
    if job.state != "running" or beat is None:
        return False
    beat = beat if beat.tzinfo else beat.replace(tzinfo=UTC)  # SQLite keeps no time zone
    return datetime.now(UTC) - beat < timedelta(seconds=3 * heartbeat_s)


def _claim(job_id: int) -> Job | str | None:
    """Mark the job running for a new attempt; None when there is nothing to do, LIVE when its worker lives."""
    settings = get_settings()
    with session_scope() as session:
        job = session.scalar(select(Job).where(Job.id == job_id).with_for_update())
        if job is None or job.state in JOB_FINAL_STATES:
            return None
        if _alive(job, settings.job_heartbeat_s):
            return LIVE
        max_attempts = settings.job_max_attempts
        if job.attempts < max_attempts:
            job.state, job.attempts, job.started_at, job.heartbeat_at = "running", job.attempts + 1, utcnow(), utcnow()
            job.progress, job.stage, job.error, job.result, job.finished_at = 0.0, "starting", None, None, None
            job.stages = [stage_entry("starting", 0.0)]
            session.flush()
            session.expunge(job)
            return job
        job.state, job.finished_at = "failed", utcnow()
        job.error = f"gave up after {job.attempts} attempts: the worker stopped during each of them"
    job_ended([job_id])
    return None


def _finish(job_id: int, state: str, result: dict | None = None, error: str | None = None) -> bool:
    """Record the outcome; False when the job was cancelled meanwhile (the outcome is then dropped)."""
    with session_scope() as session:
        job = session.scalar(select(Job).where(Job.id == job_id).with_for_update())
        if job is None or job.state == "cancelled":
            return False
        job.state, job.result, job.error, job.finished_at = state, result, error, utcnow()
        if state == "succeeded":
            job.progress, job.stage = 1.0, "done"
    job_ended([job_id])
    return True


def _discard(storage: Storage, job_id: int) -> None:
    """Delete a failed attempt's outputs; a failure here must not hide the job's own error."""
    try:
        delete_outputs(storage, job_id)
    except Exception:
        log.exception("job %s: could not delete its partial outputs", job_id)


class Heartbeat(threading.Thread):
    """Stamps the job's heartbeat while its body runs, whatever the body does between progress reports."""

    def __init__(self, job_id: int, interval_s: float):
        super().__init__(name=f"p3d-heartbeat-{job_id}", daemon=True)
        self.job_id, self.interval_s, self.stopped = job_id, interval_s, threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(self.interval_s):
            with session_scope() as session:
                job = session.get(Job, self.job_id)
                if job is not None and job.state == "running":
                    job.heartbeat_at = utcnow()

    def stop(self) -> None:
        self.stopped.set()
        self.join()


def execute_job(job_id: int) -> str | None:
    """Run one attempt of the job; returns its final state, None when skipped, LIVE when another worker runs it."""
    job = _claim(job_id)
    if job is None or job == LIVE:
        return job
    storage = get_storage()
    heartbeat = Heartbeat(job_id, get_settings().job_heartbeat_s)
    heartbeat.start()
    workdir = Path(tempfile.mkdtemp(prefix=f"p3d-job{job_id}-"))
    try:
        delete_outputs(storage, job_id)
        module = registry()[job.kind]
        ctx = RunnerContext(job_id=job_id, team_id=job.team_id, workdir=workdir, storage=storage)
        result = module.run(ctx, module.Params.model_validate(job.params))
        if _finish(job_id, "succeeded", result=result):
            return "succeeded"
        _discard(storage, job_id)
        return "cancelled"
    except JobCancelled:
        _discard(storage, job_id)
        return "cancelled"
    except (JobFailed, FormatError, ValidationError) as error:
        _discard(storage, job_id)
        _finish(job_id, "failed", error=str(error))
        return "failed"
    except Exception as error:
        log.exception("job %s crashed", job_id)
        _discard(storage, job_id)
        tail = "".join(traceback.format_exception(error)[-3:])
        _finish(job_id, "failed", error=f"{type(error).__name__}: {error}\n{tail}")
        return "failed"
    finally:
        heartbeat.stop()
        shutil.rmtree(workdir, ignore_errors=True)
