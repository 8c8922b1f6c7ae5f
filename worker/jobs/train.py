"""The `train` job: train the P3DTrack network on stored clips, their annotations and pseudo labels, and
register the result as a ModelVersion (`models/{id}/checkpoint.pt`, `models/{id}/log.jsonl`).

Checkpoints are copied to `checkpoints/train/{job_id}/checkpoint.pt` as training goes, so a retried
job (a worker that died) resumes instead of starting over. That prefix is outside the job's own
`jobs/{job_id}/`, which the runner clears before each attempt; the copy goes once the model is
registered or the job is cancelled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator
from sqlalchemy import select

from worker.jobs.base import JobCancelled, JobContext, JobFailed
from worker.jobs.pseudolabel import latest_job

KIND = "train"


class Params(BaseModel):
    clip_ids: list[int] = Field(..., min_length=1)
    pseudolabel_job_ids: list[int | None] | None = Field(
        None, description="per clip, the pseudolabel job whose labels to use; default: each clip's latest")
    name: str = Field("p3dtrack", min_length=1, max_length=200)
    net: Literal["full", "small", "tiny"] = Field("full", description="network preset (NetConfig.preset)")
    classes: list[str] = Field(["Car", "Pedestrian", "Cyclist"], min_length=1,
                               description="annotation classes the detector learns")
    stages: list[Literal["reid", "det", "3drl", "assoc", "gnn"]] = ["reid", "det", "3drl", "assoc"]
    with_3d: bool = Field(True, description="False: a network without 3DRL, its GNN on appearance alone; with "
                          "stages ['gnn'] and init_model_version_id, the '+ GNN' ablation's network made from it")
    overrides: dict[str, Any] = Field(default_factory=dict, description="TrainConfig values, e.g. {'lr': 1e-4}")
    init_model_version_id: int | None = Field(None, description="start from this model's weights")

    @model_validator(mode="after")
    def _one_label_job_per_clip(self) -> Params:
        if self.pseudolabel_job_ids is not None and len(self.pseudolabel_job_ids) != len(self.clip_ids):
            raise ValueError(f"pseudolabel_job_ids names {len(self.pseudolabel_job_ids)} jobs for "
                             f"{len(self.clip_ids)} clips: give one job (or null) per clip, in clip_ids' order")
        return self


def resume_prefix(job_id: int) -> str:
    return f"checkpoints/train/{job_id}/"


def _pseudo_rows(session, clip_id: int, job_id: int | None) -> list[tuple[int, int, float, float, float]]:
    from server.db.models import PseudoLabel

    if job_id is None:
        job_id = latest_job(session, clip_id)
        if job_id is None:
            return []
    rows = session.execute(select(PseudoLabel.frame, PseudoLabel.track_id, PseudoLabel.x, PseudoLabel.y, PseudoLabel.z)
                           .where(PseudoLabel.clip_id == clip_id, PseudoLabel.job_id == job_id)).all()
    if not rows:
        raise JobFailed(f"pseudolabel job {job_id} has no labels for clip {clip_id}")
    return [tuple(r) for r in rows]


def run(ctx: JobContext, params: Params) -> dict:
    from model.formats.errors import FormatError
    from model.formats.pseudolabels import format_pseudo_labels
    from model.nets import NetConfig
    from model.train import TrainConfig, clip_from_kitti, train
    from server.db.models import ModelVersion
    from server.model_versions import register_model

    base = TrainConfig.tiny() if params.net == "tiny" else TrainConfig()
    try:
        cfg = TrainConfig.from_dict({**base.to_dict(), **params.overrides, "stages": params.stages, "net": params.net})
    except (TypeError, ValueError) as exc:
        raise JobFailed(f"bad training options: {exc}") from exc
    net = NetConfig.preset(cfg.net, classes=tuple(params.classes), with_3d=params.with_3d)

    ctx.progress(0.0, "materialize")
    clips = []
    for i, clip_id in enumerate(params.clip_ids):
        split = ctx.materialize_clip(clip_id, ctx.workdir / f"clip{clip_id}")
        with ctx.session() as session:
            rows = _pseudo_rows(session, clip_id, params.pseudolabel_job_ids[i] if params.pseudolabel_job_ids else None)
        pseudo_path = None
        if rows:
            pseudo_path = ctx.workdir / f"pseudo{clip_id}.txt"
            pseudo_path.write_text(format_pseudo_labels(rows))
        try:
            clips.append(clip_from_kitti(split, "0000", net.classes, pseudo_path))
        except FormatError as exc:
            raise JobFailed(f"clip {clip_id}: {exc}") from exc

    init = None
    if params.init_model_version_id is not None:
        with ctx.session() as session:
            mv = session.get(ModelVersion, params.init_model_version_id)
            if mv is None or mv.team_id != ctx.team_id:
                raise JobFailed(f"model version {params.init_model_version_id} not found")
            key = mv.checkpoint_key
        init = ctx.storage.download(key, ctx.workdir / "init.pt")
    out_dir = ctx.workdir / "train"
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = resume_prefix(ctx.job_id)
    resume = ctx.storage.exists(prefix + "checkpoint.pt")
    if resume:
        for name in ("checkpoint.pt", "log.jsonl"):
            if ctx.storage.exists(prefix + name):
                ctx.storage.download(prefix + name, out_dir / name)

    def keep(path: Path) -> None:
        ctx.storage.put_file(prefix + "checkpoint.pt", path)
        ctx.storage.put_file(prefix + "log.jsonl", out_dir / "log.jsonl")

    try:
        result = train(clips, cfg, out_dir, net_config=net, init_weights=init, resume=resume,
                       progress=lambda f, stage: ctx.progress(0.05 + 0.9 * f, f"train {stage}"), on_checkpoint=keep)
    except JobCancelled:
        ctx.storage.delete_prefix(resume_prefix(ctx.job_id))
        raise
    except (FormatError, ValueError) as exc:
        raise JobFailed(str(exc)) from exc

    ctx.progress(0.96, "register")
    with ctx.session() as session:
        mv = register_model(session, ctx.storage, ctx.team_id, params.name, result.checkpoint,
                            {"net": net.to_dict(), "train": cfg.to_dict(), "clip_ids": params.clip_ids},
                            {"steps": result.steps, "losses": result.metrics}, ctx.job_id, out_dir / "log.jsonl")
        model_id, checkpoint_key = mv.id, mv.checkpoint_key
    ctx.storage.delete_prefix(resume_prefix(ctx.job_id))
    ctx.progress(1.0, "done")
    return {"model_version_id": model_id, "checkpoint_key": checkpoint_key, "steps": result.steps,
            "losses": result.metrics, "clips": len(clips)}
