"""A run's tracks drawn over its clip's frames, as a WebM (VP9) video that plays in the browser and in
any player: what a tracker run looks like, to share without the service."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from model.viz.data import track_colors

FOURCC = "VP90"  # the WebM codec OpenCV's FFmpeg build writes everywhere (no H.264 encoder in the wheels)


def draw_tracks(image: np.ndarray, boxes: np.ndarray, track_ids: np.ndarray, labels: list[str],
                interpolated: np.ndarray) -> np.ndarray:
    """Boxes (N, 4, x1 y1 x2 y2, in `image`'s pixels) on a BGR image, in each track's colour (the web pages'
    and the 3D viewer's), labelled; a box filled in a gap is drawn thin."""
    for box, color, label, filled in zip(np.round(boxes).astype(int), track_colors(track_ids), labels, interpolated):
        bgr = tuple(int(c) for c in color[::-1])
        cv2.rectangle(image, (box[0], box[1]), (box[2], box[3]), bgr, 1 if filled else 2)
        cv2.putText(image, label, (box[0], max(box[1] - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, bgr, 1, cv2.LINE_AA)
    return image


def open_video(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    """A WebM writer of frames of `size` (width, height)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*FOURCC), fps, size)
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {FOURCC} video to {path}")
    return writer
