"""Render a run: its tracks drawn over its clip's frames as a WebM video (`jobs/{id}/run-{run}.webm`),
to watch or share without the service."""

from __future__ import annotations

from collections import defaultdict

import cv2
import numpy as np
from pydantic import BaseModel, Field

from model.viz.video import draw_tracks, open_video
from server.clips import frame_key
from server.db.models import Clip, TrackRun
from worker.jobs.base import JobContext, JobFailed
from worker.jobs.track import run_boxes

KIND = "render"


class Params(BaseModel):
    run_id: int
    scale: float = Field(1.0, gt=0.05, le=1.0, description="the video's size as a fraction of the clip's frames")
    fps: float | None = Field(None, gt=0, le=120, description="frames per second; default: the clip's")


def run(ctx: JobContext, params: Params) -> dict:
    with ctx.session() as session:
        track_run = session.get(TrackRun, params.run_id)
        if track_run is None or track_run.team_id != ctx.team_id:
            raise JobFailed(f"run {params.run_id} not found")
        clip = session.get(Clip, track_run.clip_id) if track_run.clip_id is not None else None
        if clip is None:
            raise JobFailed(f"run {params.run_id} has no clip (uploaded without one, or its clip was deleted): "
                            "there are no frames to draw its tracks on")
        keys, fps, clip_id = [frame_key(clip, f) for f in range(clip.num_frames)], params.fps or clip.fps, clip.id
        width, height = clip.width, clip.height
        size = (max(2, round(width * params.scale)) // 2 * 2, max(2, round(height * params.scale)) // 2 * 2)
        by_frame = defaultdict(list)
        for box in run_boxes(session, params.run_id):
            by_frame[box.frame].append((box.track_id, f"{box.track_id} {box.cls}", (box.x1, box.y1, box.x2, box.y2),
                                        box.interpolated))
    name = f"run-{params.run_id}.webm"
    path = ctx.workdir / name
    writer = open_video(path, fps, size)
    scale = np.array([size[0] / width, size[1] / height] * 2)
    try:
        for frame, key in enumerate(keys):
            image = cv2.imdecode(np.frombuffer(ctx.storage.get_bytes(key), np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                raise JobFailed(f"frame {frame} ({key}) cannot be decoded")
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            drawn = by_frame.get(frame, [])
            if drawn:
                ids, labels, boxes, filled = zip(*drawn)
                draw_tracks(image, np.array(boxes) * scale, np.array(ids), list(labels), np.array(filled))
            writer.write(image)
            ctx.progress((frame + 1) / len(keys), f"drawing frame {frame + 1}/{len(keys)}")
    finally:
        writer.release()
    ctx.storage.put_file(f"jobs/{ctx.job_id}/{name}", path)
    return {"run_id": params.run_id, "clip_id": clip_id, "frames": len(keys), "fps": fps, "width": size[0],
            "height": size[1], "files": [name]}
