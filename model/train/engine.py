"""The training engine: stages in order, on CPU, one GPU (mixed precision) or many (torchrun, DDP, SyncBatchNorm).

One checkpoint file (`checkpoint.pt` in the output folder) holds the model, the current stage's
optimiser, scheduler and grad scaler, and where training stands; `resume=True` continues from it.
Every step appends one JSON line to `log.jsonl` (rank 0 only).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler

from model.formats.errors import FormatError
from model.nets.checkpoint import load_backbone_weights, load_state, read_checkpoint, save_checkpoint
from model.nets.config import NetConfig
from model.nets.model import P3DTrackModel
from model.train.config import TrainConfig
from model.train.data import FrameDataset, TrainClip, collate
from model.train.losses import P3DTrackLoss
from model.train.reid import CropBank, batch_hard_triplet

Progress = Callable[[float, str], None]

TRAINABLE = {  # parameter-name prefixes each stage updates; the rest stays frozen
    "reid": ("reid.",),
    "det": ("backbone.", "heads."),
    "3drl": ("backbone.", "heads.", "rep3d.mlp."),
    "assoc": ("backbone.", "heads.", "rep3d.", "association."),
    "gnn": ("association.",),
}


@dataclass
class TrainResult:
    model: P3DTrackModel
    checkpoint: Path
    steps: int
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass
class Runtime:
    device: torch.device
    rank: int = 0
    world: int = 1
    amp: bool = False

    @property
    def main(self) -> bool:
        return self.rank == 0


def runtime(cfg: TrainConfig) -> Runtime:
    """Joins the torchrun process group when launched by torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if cfg.device == "auto":
        device = torch.device(f"cuda:{local}" if torch.cuda.is_available() else "cpu")
    else:
        device = torch.device(cfg.device)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    return Runtime(device, rank, world, cfg.amp and device.type == "cuda")


def warmup_cosine(warmup: int, total: int) -> Callable[[int], float]:
    """Linear warm-up to the base rate, then cosine decay to zero at `total` steps."""
    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))
    return factor


def set_trainable(model: nn.Module, stage: str) -> list[nn.Parameter]:
    prefixes = TRAINABLE[stage]
    params = []
    for name, p in model.named_parameters():
        p.requires_grad_(name.removeprefix("module.").startswith(prefixes))
        if p.requires_grad:
            params.append(p)
    return params


# What a network with another 3D or GNN layout than its starting checkpoint's starts afresh; the rest
# (backbone, heads, ReID) must fit exactly.
LAYOUT_PARTS = ("rep3d.", "association.")


def init_model(net: NetConfig, init_weights: str | Path | None) -> P3DTrackModel:
    """A fresh model, optionally starting from a P3DTrack checkpoint or a CenterNet/FairMOT DLA-34 file."""
    model = P3DTrackModel(net)
    if init_weights is None:
        return model
    try:
        payload = read_checkpoint(init_weights)
    except FormatError as exc:
        if exc.field != "format":
            raise
        load_backbone_weights(model, init_weights)
        return model
    state = payload["model"]
    start = payload["net_config"]
    if (start.get("with_3d"), start.get("gnn_layers")) != (net.with_3d, net.gnn_layers):
        state = {**{k: v for k, v in state.items() if not k.startswith(LAYOUT_PARTS)},
                 **{k: v for k, v in model.state_dict().items() if k.startswith(LAYOUT_PARTS)}}
    load_state(init_weights, model, state)
    return model


class JsonlLog:
    def __init__(self, path: Path, enabled: bool):
        self.path, self.enabled = path, enabled

    def write(self, record: dict[str, object]) -> None:
        if self.enabled:
            with self.path.open("a") as f:
                f.write(json.dumps(record) + "\n")


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


class Trainer:
    def __init__(self, clips: list[TrainClip], cfg: TrainConfig, out_dir: Path, rt: Runtime, model: P3DTrackModel,
                 progress: Progress | None, on_checkpoint: Callable[[Path], None] | None):
        self.clips, self.cfg, self.out_dir, self.rt = clips, cfg, out_dir, rt
        self.model = model
        self.progress = progress
        self.on_checkpoint = on_checkpoint
        self.log = JsonlLog(out_dir / "log.jsonl", rt.main)
        self.checkpoint_path = out_dir / "checkpoint.pt"
        self.metrics: dict[str, dict[str, float]] = {}
        self.global_step = 0
        self.datasets: dict[str, FrameDataset] = {}
        self.bank: CropBank | None = None
        self.plan = {stage: self._stage_steps(stage) for stage in cfg.stages}
        self.total = sum(self.plan.values())

    def _stage_steps(self, stage: str) -> int:
        if stage == "reid":
            self.bank = CropBank(self.clips, self.cfg, self.model.config)
            per_epoch = self.bank.steps_per_epoch(self.cfg.reid_ids_per_batch)
        else:
            ds = FrameDataset(self.clips, self.cfg, self.model.config, pairs=stage in ("assoc", "gnn"))
            self.datasets[stage] = ds
            per_epoch = math.ceil(len(ds) / (self.cfg.batch_size * self.rt.world))
        steps = self.cfg.epochs(stage) * per_epoch
        return min(steps, self.cfg.max_steps) if self.cfg.max_steps is not None else steps

    def _batches(self, stage: str, start: int) -> Iterator[tuple[int, dict[str, torch.Tensor]]]:
        """(epoch, batch) from step `start` on, forever; epochs reseed the augmentation."""
        if stage == "reid":
            assert self.bank is not None
            rng = np.random.default_rng([self.cfg.seed, self.rt.rank, 0])
            per_epoch = self.bank.steps_per_epoch(self.cfg.reid_ids_per_batch)
            shape = (self.cfg.reid_ids_per_batch, self.cfg.reid_crops_per_id)
            for _ in range(start):  # a resumed run replays the draws of the steps done: the batches stay the same
                self.bank.draw(rng, *shape)
            step = start
            while True:
                crops, labels = self.bank.batch(self.bank.draw(rng, *shape))
                yield step // per_epoch, {"crops": crops, "labels": labels}
                step += 1
        ds = self.datasets[stage]
        if self.rt.world > 1:
            sampler = DistributedSampler(ds, self.rt.world, self.rt.rank, shuffle=True, seed=self.cfg.seed)
        else:
            sampler = RandomSampler(ds, generator=torch.Generator().manual_seed(self.cfg.seed))
        loader = DataLoader(ds, self.cfg.batch_size, sampler=sampler, collate_fn=collate,
                            num_workers=self.cfg.num_workers, pin_memory=self.rt.device.type == "cuda")
        per_epoch = len(loader)
        epoch, skip = divmod(start, per_epoch)
        while True:
            ds.epoch_seed = epoch
            if isinstance(sampler, DistributedSampler):
                sampler.set_epoch(epoch)
            else:
                sampler.generator = torch.Generator().manual_seed(self.cfg.seed * 1000003 + epoch)
            for i, batch in enumerate(loader):
                if i >= skip:
                    yield epoch, batch
            epoch, skip = epoch + 1, 0

    def _save(self, stage: str, stage_step: int, optimizer: torch.optim.Optimizer, scheduler: object,
              scaler: torch.amp.GradScaler) -> None:
        if self.rt.main:
            save_checkpoint(self.checkpoint_path, self.model, optimizer=optimizer, scheduler=scheduler,
                            step=self.global_step,
                            train_config={"config": self.cfg.to_dict(), "stage": stage, "stage_step": stage_step,
                                          "scaler": scaler.state_dict(), "metrics": self.metrics})
            if self.on_checkpoint is not None:
                self.on_checkpoint(self.checkpoint_path)

    def run_stage(self, stage: str, start: int, resume_state: dict | None) -> None:
        cfg, rt = self.cfg, self.rt
        total = self.plan[stage]
        params = set_trainable(self.model, stage)
        if stage == "reid":
            lr, step_fn = cfg.reid_lr, self._reid_step
            wrapped: nn.Module = self.model.reid
        else:
            lr, step_fn = cfg.lr, self._detector_step
            wrapped = P3DTrackLoss(self.model, cfg)
        if rt.world > 1:
            wrapped = nn.parallel.DistributedDataParallel(
                wrapped, device_ids=[rt.device.index] if rt.device.type == "cuda" else None,
                find_unused_parameters=True)
        optimizer = torch.optim.Adam(params, lr=lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, warmup_cosine(cfg.warmup_iters, total))
        scaler = torch.amp.GradScaler("cuda", enabled=rt.amp)
        if resume_state is not None:
            optimizer.load_state_dict(resume_state["optimizer"])
            scheduler.load_state_dict(resume_state["scheduler"])
            scaler.load_state_dict(resume_state["train_config"]["scaler"])
        sums: dict[str, float] = {}
        counted = 0
        step = start
        self.model.train(stage != "gnn")  # the gnn stage's frozen detector keeps its batch-norm statistics
        for epoch, batch in self._batches(stage, start):
            if step >= total:
                break
            t0 = time.perf_counter()
            with torch.autocast(rt.device.type, dtype=torch.float16, enabled=rt.amp):
                parts = step_fn(wrapped, batch, stage)
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(parts["total"]).backward()
            scaler.unscale_(optimizer)
            grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
            lr_used = scheduler.get_last_lr()[0]
            scaler.step(optimizer)
            scaler.update()
            scheduler.step()
            step += 1
            self.global_step += 1
            values = {k: float(v.detach()) for k, v in parts.items()}
            if step > total - max(1, total // 4):  # the stage's last quarter gives its reported losses
                for k, v in values.items():
                    sums[k] = sums.get(k, 0.0) + v
                counted += 1
            self.log.write({"stage": stage, "step": step, "global_step": self.global_step, "epoch": epoch,
                            "world": rt.world,
                            "lr": lr_used, "grad_norm": grad_norm,
                            "seconds": time.perf_counter() - t0, **values})
            if self.progress is not None:
                self.progress(self.global_step / max(1, self.total), stage)
            if cfg.checkpoint_every and step % cfg.checkpoint_every == 0 and step < total:
                self._save(stage, step, optimizer, scheduler, scaler)
        if counted:
            self.metrics[stage] = {k: v / counted for k, v in sums.items()}
        self._save(stage, total, optimizer, scheduler, scaler)

    def _detector_step(self, loss: nn.Module, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        self.model.reid.eval()
        return loss(_to(batch, self.rt.device), stage)

    def _reid_step(self, reid: nn.Module, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        embeddings = reid(batch["crops"].to(self.rt.device))
        return {"total": batch_hard_triplet(embeddings, batch["labels"].to(self.rt.device), self.cfg.reid_margin)}


def training_focal_ratio(clips: list[TrainClip]) -> float:
    """The clips' median focal length over image width: the camera an uncalibrated image is assumed to have."""
    return float(np.median([clip.K[0, 0] / clip.image_size[0] for clip in clips]))


def train(clips: list[TrainClip], cfg: TrainConfig, out_dir: str | Path, *, net_config: NetConfig | None = None,
          init_weights: str | Path | None = None, resume: bool = False,
          progress: Progress | None = None, on_checkpoint: Callable[[Path], None] | None = None) -> TrainResult:
    """Run the configured stages; returns the model, the final checkpoint and per-stage mean losses.

    `on_checkpoint(path)` runs after each checkpoint write (the job copies it to storage for retries).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rt = runtime(cfg)
    net = net_config or NetConfig.preset(cfg.net)
    resume_state = None
    if resume and (out_dir / "checkpoint.pt").is_file():
        resume_state = read_checkpoint(out_dir / "checkpoint.pt")
        net = NetConfig.from_dict(resume_state["net_config"])
        model = P3DTrackModel(net)
        load_state(out_dir / "checkpoint.pt", model, resume_state["model"])
    else:
        model = init_model(replace(net, focal_ratio=training_focal_ratio(clips)), init_weights)
    model = model.to(rt.device)
    if rt.world > 1 and rt.device.type == "cuda":  # SyncBatchNorm has no CPU kernels; gloo runs keep local BN
        model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
    trainer = Trainer(clips, cfg, out_dir, rt, model, progress, on_checkpoint)
    done_stage, done_step = None, 0
    if resume_state is not None:
        done_stage, done_step = resume_state["train_config"]["stage"], resume_state["train_config"]["stage_step"]
        trainer.global_step = int(resume_state["step"])
        trainer.metrics = resume_state["train_config"].get("metrics", {})
    skipping = done_stage is not None
    for stage in cfg.stages:
        if skipping and stage != done_stage:
            continue
        if skipping:
            skipping = False
            if done_step >= trainer.plan[stage]:
                continue
            trainer.run_stage(stage, done_step, resume_state)
        else:
            trainer.run_stage(stage, 0, None)
    final = out_dir / "model.pt"
    if rt.main:
        save_checkpoint(final, model, step=trainer.global_step, train_config={"config": cfg.to_dict()},
                        metrics=trainer.metrics)
    if rt.world > 1:
        dist.barrier()
    return TrainResult(model, final, trainer.global_step, trainer.metrics)
