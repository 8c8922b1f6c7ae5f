"""The `evaluate` job: score a TrackRun against its clip's annotations (HOTA family, CLEAR MOT, IDF1,
and the depth of 3D centres for static and moving objects); the figures go to TrackRun.metrics."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from worker.jobs.base import JobContext, JobFailed, load_clip

KIND = "evaluate"


class Params(BaseModel):
    run_id: int
    protocol: Literal["kitti", "mot"] = "kitti"
    cls: Literal["car", "pedestrian"] | None = Field(None, description="KITTI class to score (default car)")


def mot_ground_truth(labels) -> str:
    """Annotations as a MOT15-style gt.txt (1-based frames, no classes): every box counts."""
    return "".join(f"{o.frame + 1},{o.track_id},{o.bbox[0]},{o.bbox[1]},{o.bbox[2] - o.bbox[0]},"
                   f"{o.bbox[3] - o.bbox[1]},1,-1,-1,-1\n" for o in labels if o.track_id >= 0 and o.type != "DontCare")


def run(ctx: JobContext, params: Params) -> dict:
    from model.formats.errors import FormatError
    from model.metrics.evaluate import evaluate, json_safe
    from model.metrics.protocols import SequenceFiles
    from model.metrics.track_depth import track_depth_metrics
    from model.track.io import format_tracks
    from server.db.models import TrackRun
    from worker.jobs.track import run_states

    with ctx.session() as session:
        run_row = session.get(TrackRun, params.run_id)
        if run_row is None or run_row.team_id != ctx.team_id:
            raise JobFailed(f"run {params.run_id} not found")
        if run_row.clip_id is None:
            raise JobFailed(f"run {params.run_id} has no clip to take ground truth from")
        clip_id = run_row.clip_id
        states, names = run_states(session, params.run_id)
    ctx.progress(0.1, "materialize")
    seq = load_clip(ctx, clip_id, require_images=False, require_labels=True)
    if not seq.labels:
        raise JobFailed(f"clip {clip_id} has no annotations to evaluate against")
    ctx.progress(0.3, "scoring")
    folder = ctx.workdir / "eval"
    folder.mkdir(parents=True, exist_ok=True)
    result, gt = folder / "result.txt", folder / "gt.txt"
    if params.protocol == "kitti":
        result.write_text(format_tracks(states, "kitti", names))
        gt.write_text((seq.root / "label_02" / "0000.txt").read_text())
    else:
        result.write_text(format_tracks(states, "mot"))
        gt.write_text(mot_ground_truth(seq.labels))
    num_frames = max([seq.num_frames, *(o.frame + 1 for o in seq.labels), *(s.frame + 1 for s in states)])
    try:
        scores = evaluate([SequenceFiles("0000", gt, result, num_frames)], params.protocol, params.cls)
    except FormatError as exc:
        raise JobFailed(str(exc)) from exc
    metrics = json_safe({"protocol": params.protocol, "tracking": scores["COMBINED"],
                         "depth": track_depth_metrics(seq.labels, states, seq.poses)})
    with ctx.session() as session:
        session.get(TrackRun, params.run_id).metrics = metrics
    ctx.progress(1.0, "done")
    depth = metrics["depth"]["all"]
    return {"run_id": params.run_id, **{k: metrics["tracking"][k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")},
            "IDSW": int(metrics["tracking"]["IDSW"]), "depth_abs_rel": depth["abs_rel"], "depth_delta1": depth["delta1"],
            "depth_count": depth["count"]}
