"""The `track` job: the trained P3DTrack network detects every frame of a stored clip and the online
tracker (learned scorer) links them, or, without a model, the clip's own uploaded detections are linked
by the geometric scorer; the whole clip is known here, unlike in a stream, so tracks can be completed
offline (`backfill`, `fill_gaps`: `model.track.gaps`). Results go to a TrackRun and its TrackBox rows
(a retry replaces this job's earlier run)."""

from __future__ import annotations

import dataclasses
from time import thread_time
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, Field, model_validator
from sqlalchemy import delete, select

from model.track.config import PRESET_HELP, AblationName, PresetName
from model.track.gaps import fill_gaps
from server.db.models import Clip, ModelVersion, TrackBox, TrackRun
from worker.jobs.base import JobContext, JobFailed, load_clip

if TYPE_CHECKING:
    from model.track.config import TrackerConfig

KIND = "track"


class Params(BaseModel):
    clip_id: int
    model_version_id: int | None = Field(None, description="the network that detects and associates; none: the "
                                         "clip's own detections (PUT /v1/clips/{id}/detections), tracked with the "
                                         "geometric scorer (3D Kalman term where they carry X,Y,Z, embeddings)")
    preset: PresetName = Field("default", description=PRESET_HELP)
    ablation: AblationName | None = Field(None, description="one of the paper's ablation rows (none: the full tracker)")
    settings: dict[str, Any] = Field(default_factory=dict, description="tracker settings overriding the preset")
    backfill: bool = Field(False, description="also report each track's detections from before it was confirmed")
    fill_gaps: int = Field(0, ge=0, le=1000, description="fill holes of up to this many frames inside a track "
                                                         "by interpolation (0: off); filled boxes are marked")

    @model_validator(mode="after")
    def _valid_config(self) -> Params:
        self.tracker_config()  # unknown names, values out of range: a 422 at submission, not a failed job
        return self

    def tracker_config(self) -> TrackerConfig:
        from model.track import make_config

        return make_config(self.preset, self.ablation, **self.settings)


def run(ctx: JobContext, params: Params) -> dict:
    try:
        config = params.tracker_config()
    except ValueError as exc:
        raise JobFailed(str(exc)) from exc
    if params.model_version_id is None:
        states, names, num_frames, seconds = _track_detections(ctx, params, config)
    else:
        states, names, num_frames, seconds = _track_with_model(ctx, params, config)
    states = fill_gaps(states, params.fill_gaps)
    ctx.progress(0.92, "saving")
    with ctx.session() as session:
        old = select(TrackRun.id).where(TrackRun.job_id == ctx.job_id)
        session.execute(delete(TrackBox).where(TrackBox.run_id.in_(old)))
        session.execute(delete(TrackRun).where(TrackRun.job_id == ctx.job_id))
        run_row = TrackRun(team_id=ctx.team_id, clip_id=params.clip_id, model_version_id=params.model_version_id,
                           job_id=ctx.job_id, source="job", config=dataclasses.asdict(config))
        session.add(run_row)
        session.flush()
        session.add_all(track_boxes(run_row.id, states, names))
        run_id = run_row.id
    ctx.progress(1.0, "done")
    return {"run_id": run_id, "frames": num_frames, "tracks": len({s.track_id for s in states}),
            "boxes": len(states), "interpolated": sum(s.interpolated for s in states),
            "association_fps": num_frames / max(seconds, 1e-9)}


def _track_with_model(ctx: JobContext, params: Params, config: TrackerConfig) -> tuple[list, dict[int, str], int, float]:
    """The network detects each frame and its learned scorer associates (states, class names, frames, CPU s)."""
    import cv2

    from model.nets import load_model
    from model.track import Tracker
    from model.track.gaps import backfill_tentative
    from model.track.learned import LearnedScorer

    ctx.progress(0.0, "materialize")
    seq = load_clip(ctx, params.clip_id)
    with ctx.session() as session:
        version = session.get(ModelVersion, params.model_version_id)
        if version is None or version.team_id != ctx.team_id:
            raise JobFailed(f"model version {params.model_version_id} not found")
        checkpoint_key = version.checkpoint_key
    ctx.progress(0.02, "load model")
    ckpt = ctx.workdir / "checkpoint.pt"
    ctx.storage.download(checkpoint_key, ckpt)
    model = load_model(ckpt)
    tracker = Tracker(config, LearnedScorer(model))
    states, tentative, seconds = [], [], 0.0
    for frame, path in enumerate(seq.image_paths):
        image = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        dets = model.detect(image, K=seq.K)
        pose = None if seq.poses is None else seq.poses[frame]
        start = thread_time()
        states += tracker.update(dets, pose)
        seconds += thread_time() - start
        if params.backfill:
            tentative += tracker.tentative_states(pose)
        ctx.progress(0.05 + 0.85 * (frame + 1) / len(seq.image_paths), f"tracking frame {frame + 1}/{seq.num_frames}")
    return backfill_tentative(states, tentative), dict(enumerate(model.config.classes)), seq.num_frames, seconds


def _track_detections(ctx: JobContext, params: Params, config: TrackerConfig) -> tuple[list, dict[int, str], int, float]:
    """The clip's uploaded detections, with its poses when it has them, through the geometric scorer; their
    tracks are named by the file's `class` column, or as KITTI's default, Car, without one."""
    from model.formats.errors import FormatError
    from model.track import Tracker, track_sequence
    from model.track.io import read_dets_csv
    from server.clips import detections_key, poses_of

    ctx.progress(0.0, "read detections")
    with ctx.session() as session:
        clip = session.get(Clip, params.clip_id)
        if clip is None or clip.team_id != ctx.team_id:
            raise JobFailed(f"clip {params.clip_id} not found")
        num_frames, poses = clip.num_frames, poses_of(session, clip)
    if not ctx.storage.exists(detections_key(params.clip_id)):
        raise JobFailed(f"clip {params.clip_id} has no detections and no model_version_id was given: upload its "
                        f"detections (PUT /v1/clips/{params.clip_id}/detections) or name a model")
    try:
        dets = read_dets_csv(ctx.storage.download(detections_key(params.clip_id), ctx.workdir / "detections.csv"))
    except FormatError as exc:
        raise JobFailed(f"clip {params.clip_id}'s detections: {exc}") from exc
    ctx.progress(0.1, f"tracking {num_frames} frames")
    states, seconds = track_sequence(Tracker(config), dets.by_frame, num_frames, poses, params.backfill)
    return states, dets.class_names or {0: "Car"}, num_frames, seconds


def track_boxes(run_id: int, states, names: dict[int, str]) -> list:
    """TrackBox rows of tracker output (`model.types.TrackState`s)."""

    def part(v, i):
        return None if v is None else float(v[i])

    return [TrackBox(run_id=run_id, frame=s.frame, track_id=s.track_id, cls=names.get(s.cls, str(s.cls)),
                     score=float(s.score), x1=s.box[0], y1=s.box[1], x2=s.box[2], y2=s.box[3],
                     cx=part(s.center_cam, 0), cy=part(s.center_cam, 1), cz=part(s.center_cam, 2),
                     wx=part(s.center_world, 0), wy=part(s.center_world, 1), wz=part(s.center_world, 2),
                     interpolated=s.interpolated)
            for s in states]


def run_boxes(session, run_id: int, frame_from: int | None = None, frame_to: int | None = None) -> list:
    """A run's TrackBox rows (optionally frames frame_from..frame_to inclusive), by frame and track id."""
    query = select(TrackBox).where(TrackBox.run_id == run_id)
    if frame_from is not None:
        query = query.where(TrackBox.frame >= frame_from)
    if frame_to is not None:
        query = query.where(TrackBox.frame <= frame_to)
    return list(session.scalars(query.order_by(TrackBox.frame, TrackBox.track_id)))


def run_states(session, run_id: int, frame_from: int | None = None, frame_to: int | None = None):
    """`run_boxes` as TrackStates, and the class names they carry by the class index used in the states."""
    from model.types import TrackState

    rows = run_boxes(session, run_id, frame_from, frame_to)
    classes = {name: i for i, name in enumerate(sorted({r.cls for r in rows}))}
    states = [TrackState(r.frame, r.track_id, (r.x1, r.y1, r.x2, r.y2), r.score, classes[r.cls],
                         None if r.cz is None else (r.cx, r.cy, r.cz),
                         None if r.wz is None else (r.wx, r.wy, r.wz), r.interpolated) for r in rows]
    return states, {i: name for name, i in classes.items()}
