"""`p3dtrack infer`: detections with 3D centres (and optionally features) for a clip, image folder or video."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import typer

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def frames(source: Path, seq: str | None) -> Iterator[tuple[str, object, object]]:
    """(name, RGB uint8 image, intrinsics K or None) per frame of a KITTI sequence (its calib gives K), an
    image folder or a video file."""
    import cv2

    from model.formats.errors import FormatError
    from model.formats.kitti import load_sequence

    if source.is_file():
        capture = cv2.VideoCapture(str(source))
        if not capture.isOpened():
            raise FormatError(source, "cannot be opened as a video")
        index = 0
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            yield f"{index:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), None
            index += 1
        capture.release()
        return
    K = None
    if seq is not None:
        sequence = load_sequence(source, seq, require_images=True)
        paths, K = sequence.image_paths, sequence.K
    else:
        paths = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not paths:
            raise FormatError(source, f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder; "
                              "for a KITTI folder pass --seq")
    for path in paths:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FormatError(path, "cannot be decoded as an image")
        yield path.stem, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), K


def register(app: typer.Typer) -> None:
    @app.command("infer")
    def infer(
        source: Path = typer.Argument(..., help="KITTI folder (with --seq), image folder or video file"),
        checkpoint: Path = typer.Option(..., "--checkpoint", help="a P3DTrack checkpoint (model.pt)"),
        out: Path = typer.Option(..., "--out", help="JSON lines: one frame per line"),
        seq: str = typer.Option(None, "--seq", help="sequence of a KITTI folder"),
        threshold: float = typer.Option(None, help="score threshold (default: the model's)"),
        features: bool = typer.Option(False, help="also write the 512-d appearance and 3D features"),
        device: str = typer.Option("cpu", help="cpu, cuda, cuda:1, ..."),
    ) -> None:
        """Run the detector, 3DRL and ReID frame by frame (3D centres through a KITTI folder's calib; an image
        folder or video is assumed to have the training camera's field of view)."""
        from model.formats.errors import FormatError
        from model.nets import load_model

        try:
            model = load_model(checkpoint, device)
            classes = model.config.classes
            out.parent.mkdir(parents=True, exist_ok=True)
            count = 0
            with out.open("w") as f:
                for name, image, K in frames(source, seq):
                    dets = model.detect(image, threshold, K)
                    record: dict[str, object] = {
                        "frame": count, "name": name, "boxes": dets.boxes.astype(float).round(2).tolist(),
                        "scores": dets.scores.astype(float).round(4).tolist(), "classes": [classes[c] for c in dets.classes],
                        "centers": None if dets.centers is None else dets.centers.astype(float).round(3).tolist(),
                        "center_errors": None if dets.center_error is None
                        else dets.center_error.astype(float).round(3).tolist()}
                    if features:
                        record["embeddings"] = dets.embeddings.astype(float).round(5).tolist()
                        record["feat3d"] = None if dets.feat3d is None else dets.feat3d.astype(float).round(5).tolist()
                    f.write(json.dumps(record) + "\n")
                    count += 1
        except FormatError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        typer.echo(f"{count} frames -> {out}")
