"""`p3dtrack synth`: render a synthetic driving clip with exact ground truth."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer


def parse_size(size: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WIDTHxHEIGHT such as 1242x375, got {size!r}") from None
    return width, height


def register(app: typer.Typer) -> None:
    @app.command("synth")
    def synth(
        out: Annotated[Path, typer.Option("--out", help="Folder to write (KITTI split under OUT/training).")],
        seq: Annotated[str, typer.Option("--seq", help="Sequence name.")] = "0000",
        preset: Annotated[str, typer.Option("--preset", help="kitti-like, small, surround, crowded.")] \
            = "kitti-like",
        frames: Annotated[int | None, typer.Option("--frames", help="Number of frames.")] = None,
        size: Annotated[str | None, typer.Option("--size", help="Image size WxH, e.g. 1242x375.")] = None,
        seed: Annotated[int, typer.Option("--seed", help="Same seed, same bytes.")] = 0,
        fps: Annotated[float | None, typer.Option("--fps")] = None,
        cameras: Annotated[str | None, typer.Option("--cameras", help="front[,front_left][,front_right][,stereo_right]")] \
            = None,
        moving: Annotated[int | None, typer.Option("--moving", help="Moving cars.")] = None,
        parked: Annotated[int | None, typer.Option("--parked", help="Parked cars and vans.")] = None,
        pedestrians: Annotated[int | None, typer.Option("--pedestrians")] = None,
        same_look: Annotated[float | None, typer.Option("--same-look", help="Share of look-alike cars.")] \
            = None,
        ego_speed: Annotated[float | None, typer.Option("--ego-speed", help="m/s.")] = None,
        camera_height: Annotated[float | None, typer.Option("--camera-height", help="m.")] = None,
        noise: Annotated[float | None, typer.Option("--noise", help="Pixel noise std (0..255).")] = None,
        blur: Annotated[float | None, typer.Option("--blur", help="Gaussian blur sigma (pixels).")] = None,
        lighting: Annotated[float | None, typer.Option("--lighting", help="Brightness change, relative.")] \
            = None,
        mot: Annotated[bool, typer.Option("--mot/--no-mot", help="Also write a MOTChallenge copy.")] = True,
        video: Annotated[bool, typer.Option("--video/--no-video", help="Also write an mp4.")] = True,
        workers: Annotated[int, typer.Option("--workers", help="Processes rendering in parallel.")] = 1,
        sequences: Annotated[int, typer.Option("--sequences", help="Clips SEQ, SEQ+1, ... with seeds SEED, "
                                               "SEED+1, ... (a training set).")] = 1,
    ) -> None:
        """Render a procedural drive in KITTI tracking layout (plus MOTChallenge copy and mp4)."""
        from dataclasses import replace

        from rich.progress import Progress

        from model.synth import generate
        from model.synth import preset as make_preset

        width, height = parse_size(size) if size else (None, None)
        if sequences > 1 and not seq.isdigit():
            raise typer.BadParameter(f"--sequences needs a numeric --seq to count from, got {seq!r}")
        try:
            config = make_preset(
                preset, seq=seq, frames=frames, width=width, height=height, seed=seed, fps=fps,
                cameras=tuple(c.strip() for c in cameras.split(",")) if cameras else None, moving=moving,
                parked=parked, pedestrians=pedestrians, same_look=same_look, ego_speed=ego_speed,
                camera_height=camera_height, noise=noise, blur=blur, lighting=lighting, write_mot=mot,
                write_video=video)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        with Progress(transient=True) as bar:
            for index in range(sequences):
                name = f"{int(seq) + index:0{len(seq)}d}" if sequences > 1 else seq
                clip = replace(config, seq=name, seed=seed + index)
                task = bar.add_task(f"rendering {name}: {clip.frames} frames", total=1.0)
                start = time.perf_counter()
                split = generate(clip, out, workers, lambda done, task=task: bar.update(task, completed=done))
                elapsed = time.perf_counter() - start
                views = clip.frames * len(clip.cameras)
                typer.echo(f"wrote {name} (seed {clip.seed}): {clip.frames} frames x {len(clip.cameras)} "
                           f"camera(s) of {clip.width}x{clip.height} to {split} in {elapsed:.1f} s "
                           f"({views / elapsed:.1f} views/s)")
