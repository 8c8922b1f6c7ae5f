"""Jobs: submit (params validated by the kind's pydantic model), inspect, list, cancel, watch live (SSE)."""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import StreamingResponse
from kombu.exceptions import OperationalError as BrokerError
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.deps import SessionDep, StorageDep, TeamDep, owned, page_of
from server.api.schemas import CurvesOut, JobBatchIn, JobCancelIn, JobIn, JobKindOut, JobOut
from server.db.models import JOB_FINAL_STATES, JOB_STATES, Job, JobClip, Team, utcnow
from server.db.session import new_session
from server.jobs import PARAM_ROWS, named_ids, new_job
from server.model_versions import log_key, stored_curves
from server.webhooks import job_ended

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
JobState = Literal[JOB_STATES]  # type: ignore[valid-type]

# The OpenAPI entries of a submission's refusals beside the 422 of bad params.
SUBMIT_ERRORS = {404: {"description": "a clip, model, run or job the params name is not the team's"},
                 503: {"description": "the job queue is unreachable; the jobs it could not take are failed and named"}}


def _kinds() -> dict:
    from worker.jobs import registry

    return registry()


def _check_owned_params(session: Session, team: Team, params: dict) -> None:
    for model in dict.fromkeys(PARAM_ROWS.values()):
        for row_id in named_ids(params, model):
            owned(session, model, row_id, team)


@router.get("/kinds", response_model=list[JobKindOut])
def list_kinds(_team: TeamDep) -> list[JobKindOut]:
    return [JobKindOut(kind=k, params_schema=m.Params.model_json_schema()) for k, m in sorted(_kinds().items())]


def _validated(kinds: dict, kind: str, params: dict) -> dict:
    """The params as the kind's model stores them; a 422 naming each bad field otherwise."""
    if kind not in kinds:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"error": f"unknown job kind {kind!r} (known: {', '.join(sorted(kinds))})", "field": "kind"})
    try:
        return kinds[kind].Params.model_validate(params).model_dump(mode="json")
    except ValidationError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, [
            {"field": ".".join(str(p) for p in e["loc"]), "message": e["msg"], "type": e["type"]}
            for e in error.errors(include_url=False)]) from None


def _queue(session: Session, team: Team, kind: str, stored: list[dict]) -> list[Job]:
    """Commit the jobs together, then hand each to the runner; if the queue is unreachable, the jobs not
    yet handed over are failed with that reason (none stays queued forever) and the reply is a 503."""
    from worker.dispatch import submit

    jobs = [new_job(session, team.id, kind, params) for params in stored]
    session.commit()
    for i, job in enumerate(jobs):
        try:
            submit(job.id)
        except BrokerError as error:
            for unqueued in jobs[i:]:
                unqueued.state, unqueued.error, unqueued.finished_at = "failed", f"could not queue the job: {error}", utcnow()
            session.commit()
            job_ended(j.id for j in jobs[i:])
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                                {"error": f"the job queue is unreachable: {error}", "job_id": job.id,
                                 "failed_job_ids": [j.id for j in jobs[i:]]}) from None
    return jobs


@router.post("", status_code=status.HTTP_201_CREATED, response_model=JobOut, responses=SUBMIT_ERRORS)
def create_job(body: JobIn, session: SessionDep, team: TeamDep) -> Job:
    stored = _validated(_kinds(), body.kind, body.params)
    _check_owned_params(session, team, stored)
    return _queue(session, team, body.kind, [stored])[0]


@router.post("/batch", status_code=status.HTTP_201_CREATED, response_model=list[JobOut], responses=SUBMIT_ERRORS)
def create_jobs(body: JobBatchIn, session: SessionDep, team: TeamDep) -> list[Job]:
    """One job per clip with the same params (track every clip with a model, label them all): all are
    validated before any is created, so a bad clip or param submits none."""
    kinds = _kinds()
    if body.kind in kinds and "clip_id" not in kinds[body.kind].Params.model_fields:
        per_clip = sorted(k for k, m in kinds.items() if "clip_id" in m.Params.model_fields)
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"error": f"a {body.kind} job takes no clip_id; one job per clip is for "
                                      f"{', '.join(per_clip)}", "field": "kind"})
    if "clip_id" in body.params:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"error": "give the clips in clip_ids, not params.clip_id", "field": "params.clip_id"})
    repeated = sorted(c for c, n in Counter(body.clip_ids).items() if n > 1)
    if repeated:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"error": f"clip_ids lists {', '.join(map(str, repeated))} more than once", "field": "clip_ids"})
    stored = [_validated(kinds, body.kind, {**body.params, "clip_id": clip_id}) for clip_id in body.clip_ids]
    for params in stored:
        _check_owned_params(session, team, params)
    return _queue(session, team, body.kind, stored)


@router.get("", response_model=list[JobOut])
def list_jobs(session: SessionDep, team: TeamDep, response: Response,
              state: Annotated[JobState | None, Query()] = None,
              kind: str | None = None, clip_id: int | None = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 100, offset: Annotated[int, Query(ge=0)] = 0) -> list[Job]:
    query = select(Job).where(Job.team_id == team.id)
    if state is not None:
        query = query.where(Job.state == state)
    if kind is not None:
        query = query.where(Job.kind == kind)
    if clip_id is not None:
        query = query.where(Job.id.in_(select(JobClip.job_id).where(JobClip.clip_id == clip_id)))
    return page_of(session, query.order_by(Job.id.desc()), response, limit, offset)


@router.get("/{job_id}", response_model=JobOut)
def get_job(job_id: int, session: SessionDep, team: TeamDep) -> Job:
    return owned(session, Job, job_id, team)


def _cancel(session: Session, team: Team, job_ids: list[int]) -> list[Job]:
    """Cancel the queued or running ones (a running one stops at its next progress report); final jobs stay.
    Each row is locked first, so a job that ends meanwhile keeps its own final state."""
    jobs = [owned(session, Job, i, team) for i in dict.fromkeys(job_ids)]
    cancelled = []
    for job in jobs:
        session.refresh(job, with_for_update=True)
        if job.state not in JOB_FINAL_STATES:
            job.state, job.stage, job.finished_at = "cancelled", "cancelled", utcnow()
            cancelled.append(job.id)
    session.commit()
    job_ended(cancelled)
    return jobs


@router.delete("/{job_id}", response_model=JobOut)
def cancel_job(job_id: int, session: SessionDep, team: TeamDep) -> Job:
    return _cancel(session, team, [job_id])[0]


@router.post("/cancel", response_model=list[JobOut])
def cancel_jobs(body: JobCancelIn, session: SessionDep, team: TeamDep) -> list[Job]:
    """Cancel several jobs at once (a batch submitted with the wrong model); all are the team's or none is
    cancelled (404)."""
    return _cancel(session, team, body.job_ids)


@router.get("/{job_id}/curves", response_model=CurvesOut)
def job_curves(job_id: int, session: SessionDep, team: TeamDep, storage: StorageDep,
               points: Annotated[int, Query(ge=2, le=2000)] = 200) -> CurvesOut:
    """A train job's training curves while it trains (its log as of its last checkpoint: every
    `checkpoint_every` steps and at each stage's end), then its model's."""
    from worker.jobs.train import resume_prefix

    job = owned(session, Job, job_id, team)
    if job.kind != "train":
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            {"error": f"job {job_id} is a {job.kind} job: only train jobs have training curves",
                             "field": "job_id"})
    model_id = (job.result or {}).get("model_version_id")
    key = log_key(model_id) if model_id is not None else resume_prefix(job_id) + "log.jsonl"
    return CurvesOut(stages=stored_curves(storage, key, points))


FILE_MEDIA = {".webm": "video/webm", ".jpg": "image/jpeg", ".png": "image/png", ".json": "application/json"}


@router.get("/{job_id}/files/{name}", response_class=Response,
            responses={200: {"content": {m: {} for m in FILE_MEDIA.values()}}})
def job_file(job_id: int, name: str, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    """A file a job made, one its result lists under `files` (a render job's video, a probe's thumbnails)."""
    job = owned(session, Job, job_id, team)
    if name not in (job.result or {}).get("files", []) or not storage.exists(f"jobs/{job_id}/{name}"):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"job {job_id} made no file {name!r}")
    return Response(storage.get_bytes(f"jobs/{job_id}/{name}"),
                    media_type=FILE_MEDIA.get(Path(name).suffix, "application/octet-stream"),
                    headers={"Content-Disposition": f'attachment; filename="job-{job_id}-{name}"'})


def _snapshot(job_id: int) -> dict | None:
    with new_session() as session:
        job = session.get(Job, job_id)
        return None if job is None else JobOut.model_validate(job).model_dump(mode="json")


@router.get("/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
def job_events(job_id: int, session: SessionDep, team: TeamDep,
               interval_s: Annotated[float, Query(ge=0.05, le=10)] = 0.5) -> StreamingResponse:
    """Server-Sent Events: one `progress` event per change, then `done` with the final job. The state is
    read from the database, so it works the same with the embedded runner and Celery workers."""
    owned(session, Job, job_id, team)

    async def events() -> AsyncIterator[str]:
        last = None
        while True:
            snap = await asyncio.to_thread(_snapshot, job_id)
            if snap is None:
                return
            key = (snap["state"], snap["progress"], snap["stage"])
            if snap["state"] in JOB_FINAL_STATES:
                yield f"event: done\ndata: {json.dumps(snap)}\n\n"
                return
            if key != last:
                last = key
                yield f"event: progress\ndata: {json.dumps(snap)}\n\n"
            await asyncio.sleep(interval_s)

    return StreamingResponse(events(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})
