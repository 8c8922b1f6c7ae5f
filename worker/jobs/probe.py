"""Probe a clip: read every stored frame, measure it and write a thumbnail strip.

The smallest real job: it proves the queue, progress, cancellation and artefact paths end to end.
`frame_delay_s` slows it down on purpose so that progress and cancellation can be watched.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from pydantic import BaseModel, Field
from sqlalchemy import func, select

from server.clips import frame_key
from server.db.models import Annotation, Clip
from worker.jobs.base import JobContext, JobFailed, stored_frames

KIND = "probe"


class Params(BaseModel):
    clip_id: int
    thumbnail_height: int = Field(64, ge=8, le=512)
    max_thumbnails: int = Field(8, ge=1, le=64)
    frame_delay_s: float = Field(0.0, ge=0.0, le=10.0)


def run(ctx: JobContext, params: Params) -> dict:
    with ctx.session() as session:
        clip = session.get(Clip, params.clip_id)
        if clip is None or clip.team_id != ctx.team_id:
            raise JobFailed(f"clip {params.clip_id} not found")
        num_frames, fps = clip.num_frames, clip.fps
        keys = [frame_key(clip, f) for f in range(num_frames)]
        num_annotations = session.scalar(select(func.count()).where(Annotation.clip_id == clip.id)) or 0
    picks = set(np.linspace(0, num_frames - 1, min(params.max_thumbnails, num_frames)).round().astype(int).tolist())
    means, thumbs, size = [], [], None
    for frame, image in enumerate(stored_frames(ctx.storage, keys)):
        size = (image.shape[1], image.shape[0])
        means.append(float(image.mean()))
        if frame in picks:
            width = max(1, round(image.shape[1] * params.thumbnail_height / image.shape[0]))
            thumbs.append(cv2.resize(image, (width, params.thumbnail_height), interpolation=cv2.INTER_AREA))
        time.sleep(params.frame_delay_s)
        ctx.progress((frame + 1) / num_frames, f"reading frame {frame + 1}/{num_frames}")
    thumbnail_key = f"jobs/{ctx.job_id}/thumbnails.jpg"  # GET /v1/jobs/{id}/files/thumbnails.jpg
    ok, encoded = cv2.imencode(".jpg", np.hstack(thumbs))
    assert ok
    ctx.storage.put_bytes(thumbnail_key, encoded.tobytes())
    return {"clip_id": params.clip_id, "num_frames": num_frames, "fps": fps, "width": size[0], "height": size[1],
            "mean_intensity": float(np.mean(means)), "num_annotations": num_annotations,
            "thumbnail_key": thumbnail_key, "files": ["thumbnails.jpg"]}
