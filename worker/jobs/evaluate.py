"""The `evaluate` job: score a TrackRun against its clip's annotations (HOTA family, CLEAR MOT, IDF1,
and the depth of 3D centres for static and moving objects); the figures go to TrackRun.metrics."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, Field, model_validator

from worker.jobs.base import JobContext, JobFailed, load_clip

if TYPE_CHECKING:
    from model.metrics.errors import Boxes
    from model.metrics.protocols import SequenceFiles
    from model.metrics.track_depth import DepthPairs

KIND = "evaluate"


class Params(BaseModel):
    run_id: int | None = Field(None, description="the run to score")
    run_ids: list[int] | None = Field(None, min_length=1, max_length=1000,
                                      description="several runs scored together (a model over many clips): each "
                                                  "run's own figures, and the combined ones in the job's result")
    protocol: Literal["kitti", "mot"] = "kitti"
    cls: Literal["car", "pedestrian"] | None = Field(None, description="KITTI class to score (default car)")

    @model_validator(mode="after")
    def _runs_named_once(self) -> Params:
        if (self.run_id is None) == (self.run_ids is None):
            raise ValueError("give run_id (one run) or run_ids (several), not both or neither")
        if self.run_ids is not None and len(set(self.run_ids)) < len(self.run_ids):
            raise ValueError("run_ids lists a run more than once")
        return self

    def runs(self) -> list[int]:
        return [self.run_id] if self.run_ids is None else self.run_ids


def mot_ground_truth(labels) -> str:
    """Annotations as a MOT15-style gt.txt (1-based frames, no classes): every box counts."""
    return "".join(f"{o.frame + 1},{o.track_id},{o.bbox[0]},{o.bbox[1]},{o.bbox[2] - o.bbox[0]},"
                   f"{o.bbox[3] - o.bbox[1]},1,-1,-1,-1\n" for o in labels if o.track_id >= 0 and o.type != "DontCare")


@dataclass
class Scored:
    """One run as a sequence of the evaluation: its files, its depth pairs, and its boxes and its clip's true
    ones by frame (`model.metrics.errors` names the errors' boxes with them)."""

    files: SequenceFiles
    depth: DepthPairs
    truth: Boxes
    run: Boxes


def _sequence(ctx: JobContext, params: Params, run_id: int, name: str, clips: dict) -> Scored:
    """One run as a sequence of the evaluation (its results and its clip's ground truth written under
    `name`); each clip is materialised once, however many runs it has."""
    from model.metrics.errors import boxes_by_frame
    from model.metrics.protocols import SequenceFiles
    from model.metrics.track_depth import depth_pairs
    from model.track.io import format_tracks
    from server.db.models import TrackRun
    from worker.jobs.track import run_states

    with ctx.session() as session:
        run_row = session.get(TrackRun, run_id)
        if run_row is None or run_row.team_id != ctx.team_id:
            raise JobFailed(f"run {run_id} not found")
        if run_row.clip_id is None:
            raise JobFailed(f"run {run_id} has no clip to take ground truth from")
        clip_id = run_row.clip_id
        states, names = run_states(session, run_id)
    if clip_id not in clips:
        clips[clip_id] = load_clip(ctx, clip_id, require_images=False, require_labels=True)
    seq = clips[clip_id]
    if not seq.labels:
        raise JobFailed(f"clip {clip_id} (of run {run_id}) has no annotations to evaluate against")
    folder = ctx.workdir / "eval" / name
    folder.mkdir(parents=True, exist_ok=True)
    result, gt = folder / "result.txt", folder / "gt.txt"
    if params.protocol == "kitti":
        result.write_text(format_tracks(states, "kitti", names))
        gt.write_text((seq.root / "label_02" / "0000.txt").read_text())
    else:
        result.write_text(format_tracks(states, "mot"))
        gt.write_text(mot_ground_truth(seq.labels))
    num_frames = max([seq.num_frames, *(o.frame + 1 for o in seq.labels), *(s.frame + 1 for s in states)])
    return Scored(SequenceFiles(name, gt, result, num_frames), depth_pairs(seq.labels, states, seq.poses),
                  boxes_by_frame((o.frame, o.track_id, o.bbox) for o in seq.labels),
                  boxes_by_frame((s.frame, s.track_id, s.box) for s in states))


def _summary(tracking: dict, depth: dict) -> dict:
    return {**{k: tracking[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")}, "IDSW": int(tracking["IDSW"]),
            "depth_abs_rel": depth["all"]["abs_rel"], "depth_delta1": depth["all"]["delta1"],
            "depth_count": depth["all"]["count"]}


def errors_file(run_id: int) -> str:
    """The job file of a run's errors (`model.metrics.errors`), which the run's metrics name with the job."""
    return f"errors-{run_id}.json"


def run(ctx: JobContext, params: Params) -> dict:
    from model.formats.errors import FormatError
    from model.metrics.errors import frame_errors
    from model.metrics.evaluate import evaluate_data, json_safe
    from model.metrics.mot import accumulate
    from model.metrics.protocols import preprocess
    from model.metrics.track_depth import pooled, split_metrics
    from server.db.models import TrackRun

    runs, clips = params.runs(), {}
    scored = []
    for i, run_id in enumerate(runs):
        ctx.progress(0.6 * i / len(runs), f"materialize run {i + 1}/{len(runs)}")
        scored.append(_sequence(ctx, params, run_id, f"{i:04d}", clips))
    ctx.progress(0.6, "scoring")
    try:
        data = preprocess([s.files for s in scored], params.protocol, params.cls)
    except FormatError as exc:
        raise JobFailed(str(exc)) from exc
    accumulators = {name: accumulate(sequence) for name, sequence in data.items()}
    scores = evaluate_data(data, accumulators)
    per_run = {}
    for run_id, s in zip(runs, scored, strict=True):
        name = s.files.name
        errors = frame_errors(data[name], accumulators[name].mot_events, params.protocol, s.truth, s.run)
        (ctx.workdir / errors_file(run_id)).write_text(json.dumps({"run_id": run_id, "job_id": ctx.job_id, **errors}))
        ctx.storage.put_file(f"jobs/{ctx.job_id}/{errors_file(run_id)}", ctx.workdir / errors_file(run_id))
        per_run[run_id] = json_safe({"protocol": params.protocol, "tracking": scores[name], "depth": split_metrics(*s.depth),
                                     "errors": {"job_id": ctx.job_id, "file": errors_file(run_id), **errors["counts"]}})
    with ctx.session() as session:
        for run_id, metrics in per_run.items():
            session.get(TrackRun, run_id).metrics = metrics
    ctx.progress(1.0, "done")
    files = [errors_file(run_id) for run_id in runs]
    if params.run_ids is None:
        return {"run_id": params.run_id, **_summary(per_run[params.run_id]["tracking"], per_run[params.run_id]["depth"]),
                "files": files}
    combined = json_safe({"tracking": scores["COMBINED"], "depth": split_metrics(*pooled([s.depth for s in scored]))})
    return {"run_ids": runs, **_summary(combined["tracking"], combined["depth"]), "combined": combined,
            "runs": {str(run_id): _summary(m["tracking"], m["depth"]) for run_id, m in per_run.items()}, "files": files}
