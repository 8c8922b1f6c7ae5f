"""Bring-your-own detections in, tracking results out (KITTI tracking, MOTChallenge, JSON, CVAT's MOT 1.1 zip).

DETS.csv: a header line, then `frame,x1,y1,x2,y2,score` (frame 0-based), optionally `X,Y,Z`
(3D centre in the camera frame, metres) and `e0..eN` (appearance embedding), in that order.
"""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from model.formats import mot
from model.formats.errors import FormatError
from model.formats.kitti import KittiObject, format_label, parse_float
from model.types import Detections, TrackState

BASE_COLUMNS = ("frame", "x1", "y1", "x2", "y2", "score")
CENTER_COLUMNS = ("X", "Y", "Z")


def check_header(path: Path, header: list[str]) -> tuple[bool, int]:
    """Whether the file has 3D centres, and its embedding size."""
    names = [h.strip() for h in header]
    if tuple(names[:6]) != BASE_COLUMNS:
        raise FormatError(path, f"header must start with {','.join(BASE_COLUMNS)}, got {','.join(names[:6])!r}", 1)
    rest = names[6:]
    has_center = tuple(rest[:3]) == CENTER_COLUMNS
    if not has_center and rest[:1] and rest[0] in CENTER_COLUMNS:
        raise FormatError(path, "3D centre columns must be X,Y,Z together", 1, rest[0])
    emb = rest[3:] if has_center else rest
    for j, name in enumerate(emb):
        if not re.fullmatch(rf"e{j}", name):
            raise FormatError(path, f"expected column e{j} (embedding columns are e0..eN)", 1, name)
    return has_center, len(emb)


def read_dets_csv(path: str | Path, num_frames: int | None = None) -> tuple[dict[int, Detections], int]:
    """Detections per frame and the number of frames (last frame + 1); every error names line and field.
    `num_frames` checks the frames against a clip's."""
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise FormatError(path, "empty file: expected a header line " + ",".join(BASE_COLUMNS))
    has_center, emb_dim = check_header(path, rows[0])
    names = [h.strip() for h in rows[0]]
    frames: dict[int, list[list[float]]] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise FormatError(path, f"expected {len(names)} columns, got {len(row)}", lineno)
        values = [parse_float(path, lineno, name, token.strip()) for name, token in zip(names, row)]
        frame = values[0]
        if frame != int(frame) or frame < 0:
            raise FormatError(path, f"frame must be a non-negative integer, got {row[0].strip()!r}", lineno, "frame")
        if num_frames is not None and frame >= num_frames:
            raise FormatError(path, f"frame {int(frame)} is outside the clip (0..{num_frames - 1}; frames are 0-based)",
                              lineno, "frame")
        if values[3] < values[1]:
            raise FormatError(path, f"x2 ({values[3]}) is left of x1 ({values[1]})", lineno, "x2")
        if values[4] < values[2]:
            raise FormatError(path, f"y2 ({values[4]}) is above y1 ({values[2]})", lineno, "y2")
        if has_center and values[8] <= 0:
            raise FormatError(path, f"Z must be positive (in front of the camera), got {values[8]}", lineno, "Z")
        frames.setdefault(int(frame), []).append(values[1:])
    if not frames:
        raise FormatError(path, "no detections after the header")
    return {f: to_detections(np.array(v), has_center, emb_dim) for f, v in frames.items()}, max(frames) + 1


def to_detections(a: np.ndarray, has_center: bool, emb_dim: int) -> Detections:
    centers = a[:, 5:8] if has_center else None
    embeddings = a[:, a.shape[1] - emb_dim:].astype(np.float32) if emb_dim else None
    return Detections(a[:, :4], a[:, 4], centers=centers, embeddings=embeddings)


def empty_detections(like: Detections | None) -> Detections:
    """A frame without detections, with the same optional fields as the others."""
    dim = None if like is None or like.embeddings is None else like.embeddings.shape[1]
    return Detections(np.zeros((0, 4)), np.zeros(0),
                      centers=None if like is None or like.centers is None else np.zeros((0, 3)),
                      embeddings=None if dim is None else np.zeros((0, dim), np.float32))


def format_tracks(states: Iterable[TrackState], fmt: str, class_names: dict[int, str] | None = None) -> str:
    """Results as a KITTI tracking result file, a MOTChallenge file (1-based frames) or JSON; classes
    without a name (bring-your-own detections) are written as KITTI's "Car"."""
    names = class_names or {}
    states = sorted(states, key=lambda s: (s.frame, s.track_id))
    if fmt == "kitti":
        return "".join(format_label(KittiObject(s.frame, s.track_id, names.get(s.cls, "Car"), s.box, 0, 0, -10.0,
                                                score=s.score)) + "\n" for s in states)
    if fmt == "mot":
        return "".join(f"{s.frame + 1},{s.track_id},{s.box[0]:.2f},{s.box[1]:.2f},{s.box[2] - s.box[0]:.2f},"
                       f"{s.box[3] - s.box[1]:.2f},{s.score:.4f},-1,-1,-1\n" for s in states)
    if fmt == "json":
        return json.dumps([{"frame": s.frame, "track_id": s.track_id, "cls": names.get(s.cls, "Car"),
                            "box": list(s.box), "score": s.score, "center_cam": s.center_cam,
                            "center_world": s.center_world, "interpolated": s.interpolated} for s in states])
    raise ValueError(f"unknown result format {fmt!r} (known: kitti, mot, json)")


def cvat_mot_zip(boxes: Iterable[tuple[int, int, tuple[float, float, float, float], str]]) -> bytes:
    """Boxes (0-based frame, track id, x1 y1 x2 y2, class name) as CVAT's "MOT 1.1" annotations: `gt/gt.txt`
    whose class ids are line numbers of `gt/labels.txt`, to correct the tracks in CVAT and upload its export
    back as the clip's annotations."""
    boxes = list(boxes)
    labels = sorted({cls for *_, cls in boxes}) or ["Car"]
    ids = {name: i for i, name in enumerate(labels, start=1)}
    rows = [mot.MotRow(frame + 1, track_id, x1, y1, x2 - x1, y2 - y1, 1.0, ids[cls], 1.0)
            for frame, track_id, (x1, y1, x2, y2), cls in boxes]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("gt/gt.txt", mot.format_rows(rows, "gt"))
        archive.writestr("gt/labels.txt", "".join(f"{name}\n" for name in labels))
    return out.getvalue()


def read_tracks_json(path: str | Path) -> tuple[list[TrackState], dict[int, str]]:
    """Results written by `format_tracks(..., "json")` (or the API's JSON export), back as TrackStates,
    and their class names by the class index the states carry (in order of appearance)."""
    path = Path(path)
    try:
        rows = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise FormatError(path, f"not JSON: {exc.msg}", exc.lineno) from None
    if not isinstance(rows, list):
        raise FormatError(path, "expected a JSON list of boxes")
    classes: dict[str, int] = {}
    states = []
    for n, row in enumerate(rows):
        try:
            cam, world = row.get("center_cam"), row.get("center_world")
            states.append(TrackState(int(row["frame"]), int(row["track_id"]), tuple(float(v) for v in row["box"]),
                                     float(row["score"]), classes.setdefault(str(row.get("cls", "Car")), len(classes)),
                                     None if cam is None else tuple(float(v) for v in cam),
                                     None if world is None else tuple(float(v) for v in world),
                                     bool(row.get("interpolated", False))))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise FormatError(path, f"box #{n + 1} is malformed ({type(exc).__name__}: {exc})", None,
                              exc.args[0] if isinstance(exc, KeyError) else None) from None
    return states, {i: name for name, i in classes.items()}

