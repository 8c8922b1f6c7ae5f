"""Render a run: its tracks drawn over its clip's frames as a WebM video (`jobs/{id}/run-{run}.webm`),
to watch or share without the service."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from pydantic import BaseModel, Field
from sqlalchemy.orm import Session

from model.viz.video import Box, frame_boxes, write_video
from server.clips import frame_key
from server.db.models import Clip, TrackRun
from server.storage import Storage
from worker.jobs.base import JobContext, JobFailed, stored_frames
from worker.jobs.track import run_boxes

KIND = "render"


class Params(BaseModel):
    run_id: int
    scale: float = Field(1.0, gt=0.05, le=1.0, description="the video's size as a fraction of the clip's frames")
    fps: float | None = Field(None, gt=0, le=120, description="frames per second; default: the clip's")


def run_frames(session: Session, storage: Storage, run: TrackRun) -> tuple[Clip, Iterator[tuple[np.ndarray, list[Box]]]]:
    """The run's clip and its frames (decoded from storage one at a time) with the run's boxes on each;
    JobFailed when the run has no clip to draw on."""
    clip = session.get(Clip, run.clip_id) if run.clip_id is not None else None
    if clip is None:
        raise JobFailed(f"run {run.id} has no clip (uploaded without one, or its clip was deleted): "
                        "there are no frames to draw its tracks on")
    by_frame = frame_boxes((b.frame, b.track_id, b.cls, (b.x1, b.y1, b.x2, b.y2), b.interpolated)
                           for b in run_boxes(session, run.id))
    keys = [frame_key(clip, f) for f in range(clip.num_frames)]
    return clip, ((image, by_frame.get(frame, [])) for frame, image in enumerate(stored_frames(storage, keys)))


def run(ctx: JobContext, params: Params) -> dict:
    with ctx.session() as session:
        track_run = session.get(TrackRun, params.run_id)
        if track_run is None or track_run.team_id != ctx.team_id:
            raise JobFailed(f"run {params.run_id} not found")
        clip, frames = run_frames(session, ctx.storage, track_run)
        clip_id, num_frames, size, fps = clip.id, clip.num_frames, (clip.width, clip.height), params.fps or clip.fps
    name = f"run-{params.run_id}.webm"
    width, height = write_video(ctx.workdir / name, frames, num_frames, size, fps, params.scale,
                                lambda n: ctx.progress(n / num_frames, f"drawing frame {n}/{num_frames}"))
    ctx.storage.put_file(f"jobs/{ctx.job_id}/{name}", ctx.workdir / name)
    return {"run_id": params.run_id, "clip_id": clip_id, "frames": num_frames, "fps": fps, "width": width,
            "height": height, "files": [name]}
