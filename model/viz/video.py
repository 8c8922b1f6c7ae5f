"""Tracks drawn over a clip's frames, as a WebM (VP9) video that plays in the browser and in any player:
what a tracker run looks like, to share without the service. The render job and `p3dtrack render`
both write through `write_video`."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from model.viz.data import track_colors

FOURCC = "VP90"  # the WebM codec OpenCV's FFmpeg build writes everywhere (no H.264 encoder in the wheels)
Box = tuple[int, str, tuple[float, float, float, float], bool]  # track id, label, x1 y1 x2 y2, filled in a gap


def frame_boxes(rows: Iterable[tuple[int, int, str, Sequence[float], bool]]) -> dict[int, list[Box]]:
    """(0-based frame, track id, class, x1 y1 x2 y2, filled in a gap) rows as each frame's boxes to draw,
    labelled "id class"."""
    by_frame: dict[int, list[Box]] = defaultdict(list)
    for frame, track_id, cls, box, filled in rows:
        by_frame[frame].append((track_id, f"{track_id} {cls}".strip(), tuple(box), filled))
    return by_frame


def draw_tracks(image: np.ndarray, boxes: list[Box], scale: float = 1.0) -> np.ndarray:
    """Boxes (in the frame's own pixels, drawn at `scale`) on a BGR image, in each track's colour (the web
    pages' and the 3D viewer's), labelled; a box filled in a gap is drawn thin."""
    if not boxes:
        return image
    colors = track_colors(np.array([b[0] for b in boxes]))
    for (_, label, box, filled), color in zip(boxes, colors):
        x1, y1, x2, y2 = (round(v * scale) for v in box)
        bgr = tuple(int(c) for c in color[::-1])
        cv2.rectangle(image, (x1, y1), (x2, y2), bgr, 1 if filled else 2)
        cv2.putText(image, label, (x1, max(y1 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, bgr, 1, cv2.LINE_AA)
    return image


def video_size(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """The frame size `scale`d, rounded down to even pixels (the codec's 4:2:0 needs them)."""
    return max(2, round(size[0] * scale)) // 2 * 2, max(2, round(size[1] * scale)) // 2 * 2


def write_video(path: Path, frames: Iterable[tuple[np.ndarray, list[Box]]], num_frames: int, size: tuple[int, int],
                fps: float, scale: float = 1.0, progress: Callable[[int], None] | None = None) -> tuple[int, int]:
    """Each of the `num_frames` (BGR frame of `size`, its boxes) resized to `video_size(size, scale)` and
    drawn into a WebM at `path`; the video's size."""
    out_size = video_size(size, scale)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*FOURCC), fps, out_size)
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {FOURCC} video to {path}")
    written = 0
    try:
        for image, boxes in frames:
            resized = cv2.resize(image, out_size, interpolation=cv2.INTER_AREA)
            writer.write(draw_tracks(resized, boxes, out_size[0] / image.shape[1]))
            written += 1
            if progress is not None:
                progress(written)
    finally:
        writer.release()
    if written != num_frames:
        raise RuntimeError(f"wrote {written} frames of {num_frames}")
    return out_size
