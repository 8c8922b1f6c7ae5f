"""`p3dtrack train`: train the P3DTrack network on KITTI-layout sequences and their pseudo labels.

Several GPUs or machines: `torchrun --nproc_per_node=N $(which p3dtrack) train ...` (DDP, SyncBatchNorm).
"""

from __future__ import annotations

import os
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train_command(
        root: Path = typer.Argument(..., help="KITTI tracking folder (image_02/, calib/, label_02/)"),
        seq: list[str] = typer.Option(..., "--seq", help="sequence name; repeat for several"),
        pseudo: Path = typer.Option(None, "--pseudo", help="pseudo-label file (one --seq) or a folder of SEQ.txt "
                                                           "files, from `p3dtrack pseudolabel`; none: no 3D loss"),
        out: Path = typer.Option(..., "--out", help="output folder: checkpoint.pt, model.pt, log.jsonl"),
        stages: str = typer.Option("reid,det,3drl,assoc", help="comma-separated stages, in order"),
        tiny: bool = typer.Option(False, help="tiny network and 64x192 input, 3 steps a stage (smoke test)"),
        classes: str = typer.Option("Car,Pedestrian,Cyclist", help="comma-separated label classes to detect"),
        overrides: list[str] = typer.Option([], "--set", help="override a TrainConfig value: key=value, e.g. lr=1e-4"),
        init: Path = typer.Option(None, help="start from a P3DTrack checkpoint or a CenterNet/FairMOT DLA-34 file"),
        resume: bool = typer.Option(False, help="continue from OUT/checkpoint.pt"),
    ) -> None:
        """Stages as in the paper: ReID apart, then 2D detection, 3DRL and association."""
        from model.formats.errors import FormatError
        from model.nets import NetConfig
        from model.train import TrainConfig, clip_from_kitti, train

        try:
            cfg = (TrainConfig.tiny() if tiny else TrainConfig()).override([f"stages={stages}", *overrides])
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        if pseudo is not None and pseudo.is_file() and len(seq) > 1:
            typer.echo("error: one --pseudo file serves one --seq; pass a folder of SEQ.txt files", err=True)
            raise typer.Exit(2)
        names = tuple(c.strip() for c in classes.split(",") if c.strip())
        net = NetConfig.preset(cfg.net, classes=names)
        try:
            clips = [clip_from_kitti(root, s, net.classes, None if pseudo is None else
                                     (pseudo / f"{s}.txt" if pseudo.is_dir() else pseudo)) for s in seq]
            result = train(clips, cfg, out, net_config=net, init_weights=init, resume=resume,
                           progress=lambda f, stage: typer.echo(f"[{f:4.0%}] {stage}", err=True))
        except (FormatError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        if os.environ.get("RANK", "0") != "0":  # torchrun: rank 0 reports
            return
        for stage, losses in result.metrics.items():
            typer.echo(f"{stage:6s} " + " ".join(f"{k}={v:.4f}" for k, v in losses.items()))
        typer.echo(f"{result.steps} steps -> {result.checkpoint}")
