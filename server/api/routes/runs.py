"""Tracking runs: list, inspect, their boxes by frame range, exports (MOTChallenge, KITTI, JSON; one run, or
several in a zip), deletion."""

from __future__ import annotations

import io
import json
import re
import zipfile
from collections.abc import Iterator
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import StreamingResponse
from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from server.api.deps import IN_USE, SessionDep, StorageDep, TeamDep, owned, page_of, refuse_while_used
from server.api.schemas_runs import RunEdit, RunEditOut, RunOut, TrackBoxOut
from server.db.models import Clip, Team, TrackBox, TrackRun
from server.db.session import new_session
from server.jobs import named_ids
from server.run_edits import EditRefused, apply_edit, copy_run

router = APIRouter(prefix="/v1/runs", tags=["runs"])
MEDIA = {"mot": "text/plain", "kitti": "text/plain", "json": "application/json", "cvat": "application/zip"}
EXTENSION = {"mot": "txt", "kitti": "txt", "json": "json", "cvat": "zip"}
TrackFormat = Literal["mot", "kitti", "json"]
MAX_LISTED_RUNS = 1000  # a page lists, and a zip names by id, at most this many


def _team_runs(team: Team, clip_id: int | None, model_version_id: int | None) -> Select:
    query = select(TrackRun).where(TrackRun.team_id == team.id)
    if clip_id is not None:
        query = query.where(TrackRun.clip_id == clip_id)
    if model_version_id is not None:
        query = query.where(TrackRun.model_version_id == model_version_id)
    return query.order_by(TrackRun.id.desc())


@router.get("", response_model=list[RunOut])
def list_runs(session: SessionDep, team: TeamDep, response: Response, clip_id: int | None = None,
              model_version_id: int | None = None,
              run_id: Annotated[list[int] | None, Query(max_length=MAX_LISTED_RUNS,
                                                        description="only these runs (repeated)")] = None,
              limit: Annotated[int, Query(ge=1, le=MAX_LISTED_RUNS)] = 100,
              offset: Annotated[int, Query(ge=0)] = 0) -> list[TrackRun]:
    """The team's runs, newest first; `X-Total-Count` says how many the filters leave."""
    query = _team_runs(team, clip_id, model_version_id)
    if run_id:
        query = query.where(TrackRun.id.in_(run_id))
    return page_of(session, query, response, limit, offset)


def _track_file(session: Session, run_id: int, format: TrackFormat, frame_from: int | None = None,
                frame_to: int | None = None) -> str:
    from model.track.io import format_tracks
    from worker.jobs.track import run_states

    states, names = run_states(session, run_id, frame_from, frame_to)
    return format_tracks(states, format, names)


class _Chunks(io.RawIOBase):
    """A write-only stream that zipfile writes into and the response takes from, file by file: the zip
    is streamed with data descriptors (zipfile's way for an unseekable output), never held whole."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def writable(self) -> bool:
        return True

    def write(self, data: bytes) -> int:
        self.parts.append(bytes(data))
        return len(data)

    def take(self) -> bytes:
        data, self.parts = b"".join(self.parts), []
        return data


def _zip_runs(manifest: list[dict], format: TrackFormat) -> Iterator[bytes]:
    """The zip's bytes, a run's file at a time, read in a session of its own: the request's session is
    closed once the route returns, before the response streams."""
    sink = _Chunks()
    with new_session() as session, zipfile.ZipFile(sink, "w", zipfile.ZIP_DEFLATED) as archive:
        for entry in manifest:
            archive.writestr(entry["file"], _track_file(session, entry["run_id"], format))
            yield sink.take()
        archive.writestr("runs.json", json.dumps(manifest, indent=1))
    yield sink.take()


@router.get("/export", response_class=StreamingResponse, responses={200: {"content": {"application/zip": {}}}})
def export_runs(session: SessionDep, team: TeamDep,
                run_id: Annotated[list[int] | None, Query(max_length=MAX_LISTED_RUNS)] = None,
                clip_id: int | None = None, model_version_id: int | None = None,
                format: TrackFormat = "mot") -> StreamingResponse:
    """Several runs' tracks in one zip (every clip tracked with a model, downloaded at once): the runs named
    (`run_id`, repeated), or else every run the list's filters give; a file per run, named by its id and its
    clip, and `runs.json`, which says which run, clip and model each file is. Streamed as it is written."""
    if run_id:
        runs = [owned(session, TrackRun, i, team) for i in dict.fromkeys(run_id)]
    else:
        runs = list(session.scalars(_team_runs(team, clip_id, model_version_id)))
    clips = {c.id: c.name for c in session.scalars(select(Clip).where(Clip.id.in_({r.clip_id for r in runs})))}
    manifest = []
    for run in runs:
        clip = clips.get(run.clip_id)
        name = f"run-{run.id}-{re.sub(r'[^A-Za-z0-9._-]+', '_', clip) if clip else 'no-clip'}.{EXTENSION[format]}"
        manifest.append({"file": name, "run_id": run.id, "clip_id": run.clip_id, "clip_name": clip,
                         "model_version_id": run.model_version_id, "source": run.source})
    return StreamingResponse(_zip_runs(manifest, format), media_type="application/zip",
                             headers={"Content-Disposition": f'attachment; filename="runs-{format}.zip"'})


@router.get("/{run_id}", response_model=RunOut)
def get_run(run_id: int, session: SessionDep, team: TeamDep) -> TrackRun:
    return owned(session, TrackRun, run_id, team)


def _refuse_while_written(session: Session, team: Team, run: TrackRun) -> None:
    """409 while a job writes the run (the track job filling it) or scores it (an evaluate job)."""
    refuse_while_used(session, team, f"run {run.id}", lambda p: p["job_id"] == run.job_id or run.id in named_ids(p, TrackRun))


EDIT_REFUSALS = {404: {"description": "the run, or the track the edit names, is not there"},
                 409: {"description": "a job writes or scores the run, or a merge would give an object two boxes a frame"},
                 422: {"description": "the edit does not fit the track (a split outside it, a delete of no box)"}}


@router.post("/{run_id}/edits", response_model=RunEditOut, responses=EDIT_REFUSALS)
def edit_run(run_id: int, edit: RunEdit, session: SessionDep, team: TeamDep) -> RunEditOut:
    """Correct the run's tracks, one edit at a time (merge, split, delete, class: `server.run_edits`). Its
    metrics are dropped, since they no longer hold: evaluate it again."""
    run = owned(session, TrackRun, run_id, team)
    _refuse_while_written(session, team, run)
    try:
        changed = apply_edit(session, run, edit)
    except EditRefused as refused:
        raise HTTPException(refused.status, {"error": str(refused), "field": refused.field}) from None
    session.commit()
    return RunEditOut(run_id=run_id, op=edit.op, **changed)


@router.post("/{run_id}/copy", status_code=status.HTTP_201_CREATED, response_model=RunOut)
def copy_of_run(run_id: int, session: SessionDep, team: TeamDep) -> TrackRun:
    """A new run with this one's boxes (`config.copied_from`), to correct while this one stays as it is."""
    copy = copy_run(session, owned(session, TrackRun, run_id, team))
    session.commit()
    return copy


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT, responses=IN_USE)
def delete_run(run_id: int, session: SessionDep, team: TeamDep) -> Response:
    """Delete a run and its boxes. Refused while a job still writes to it (the track job filling it, an
    evaluate job scoring it): cancel the job first. A live stream's run may go; the stream stops saving."""
    run = owned(session, TrackRun, run_id, team)
    _refuse_while_written(session, team, run)
    session.delete(run)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


def _frame_range(frame_from: int | None, frame_to: int | None) -> None:
    if frame_from is not None and frame_to is not None and frame_to < frame_from:
        raise HTTPException(422, "frame_to is before frame_from")


@router.get("/{run_id}/tracks", response_model=list[TrackBoxOut])
def run_tracks(run_id: int, session: SessionDep, team: TeamDep,
               frame_from: Annotated[int | None, Query(ge=0)] = None,
               frame_to: Annotated[int | None, Query(ge=0)] = None) -> list[TrackBox]:
    """The run's boxes in frames frame_from..frame_to (inclusive), ordered by frame and track id."""
    from worker.jobs.track import run_boxes

    owned(session, TrackRun, run_id, team)
    _frame_range(frame_from, frame_to)
    return run_boxes(session, run_id, frame_from, frame_to)


@router.get("/{run_id}/errors", responses={200: {"content": {"application/json": {}}},
                                          404: {"description": "the run, or an evaluation of it, is not there"}})
def run_errors(run_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    """Where the run errs against its clip's labels, frame by frame, as its latest evaluate job found:
    the true boxes it misses, its false positives and its ID switches (`model.metrics.errors`)."""
    run = owned(session, TrackRun, run_id, team)
    made = (run.metrics or {}).get("errors")
    key = f"jobs/{made['job_id']}/{made['file']}" if made else None
    if key is None or not storage.exists(key):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"run {run_id} has not been evaluated: submit an evaluate "
                            f"job of it (POST /v1/jobs {{\"kind\": \"evaluate\", \"params\": {{\"run_id\": {run_id}}}}})")
    return Response(storage.get_bytes(key), media_type="application/json")


@router.get("/{run_id}/export", responses={200: {"content": {"text/plain": {}, "application/json": {},
                                                                "application/zip": {}}}})
def export_run(run_id: int, session: SessionDep, team: TeamDep,
               format: TrackFormat | Literal["cvat"] = "mot",
               frame_from: Annotated[int | None, Query(ge=0)] = None,
               frame_to: Annotated[int | None, Query(ge=0)] = None) -> Response:
    """MOTChallenge (1-based frames), KITTI tracking result lines, JSON with 3D centres, or `cvat`: a zip of
    CVAT's "MOT 1.1" annotations (gt/gt.txt, gt/labels.txt), whose export after correcting uploads back as
    the clip's annotations (PUT /v1/clips/{id}/annotations)."""
    from model.track.io import cvat_mot_zip
    from worker.jobs.track import run_boxes

    owned(session, TrackRun, run_id, team)
    _frame_range(frame_from, frame_to)
    body = (cvat_mot_zip((b.frame, b.track_id, (b.x1, b.y1, b.x2, b.y2), b.cls)
                         for b in run_boxes(session, run_id, frame_from, frame_to)) if format == "cvat"
            else _track_file(session, run_id, format, frame_from, frame_to))
    return Response(body, media_type=MEDIA[format],
                    headers={"Content-Disposition": f'attachment; filename="run-{run_id}-{format}.{EXTENSION[format]}"'})
