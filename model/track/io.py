"""Bring-your-own detections in, tracking results out (KITTI tracking, MOTChallenge, JSON, CVAT's MOT 1.1 zip).

DETS.csv: a header line, then `frame,x1,y1,x2,y2,score` (frame 0-based), optionally `class` (the
detector's class name: its tracks are named so; without it they are KITTI's "Car"), `X,Y,Z` (3D centre in
the camera frame, metres) and `e0..eN` (appearance embedding), in that order.
"""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from model.formats import mot
from model.formats.errors import FormatError
from model.formats.kitti import KittiObject, format_label, parse_float
from model.types import Detections, TrackState

BASE_COLUMNS = ("frame", "x1", "y1", "x2", "y2", "score")
CLASS_COLUMN = "class"
CENTER_COLUMNS = ("X", "Y", "Z")


class Columns(NamedTuple):
    """Which optional DETS.csv columns a header has, in their fixed order after `score`."""

    has_class: bool
    has_center: bool
    emb_dim: int

    def index(self, name: str) -> int:
        """Where a column is among those after `frame` (a stream's rows and `to_detections`' array)."""
        return [*BASE_COLUMNS[1:], *([CLASS_COLUMN] if self.has_class else []),
                *(CENTER_COLUMNS if self.has_center else ())].index(name)


def check_header(path: Path | str, header: list[str]) -> Columns:
    """The optional columns of a header (`frame` first), each misplaced or misnamed one an error naming it."""
    names = [h.strip() for h in header]
    if tuple(names[:6]) != BASE_COLUMNS:
        raise FormatError(path, f"header must start with {','.join(BASE_COLUMNS)}, got {','.join(names[:6])!r}", 1)
    has_class = names[6:7] == [CLASS_COLUMN]
    rest = names[6 + has_class:]
    has_center = tuple(rest[:3]) == CENTER_COLUMNS
    if not has_center and rest[:1] and rest[0] in CENTER_COLUMNS:
        raise FormatError(path, "3D centre columns must be X,Y,Z together", 1, rest[0])
    emb = rest[3:] if has_center else rest
    for j, name in enumerate(emb):
        if not re.fullmatch(rf"e{j}", name):
            hint = f"{CLASS_COLUMN} comes right after score" if name == CLASS_COLUMN else "embedding columns are e0..eN"
            raise FormatError(path, f"expected column e{j} ({hint})", 1, name)
    return Columns(has_class, has_center, len(emb))


class DetsFile(NamedTuple):
    """A DETS.csv read whole: detections per frame, the number of frames (last frame + 1), and the class names
    by the class index the detections carry (empty without a `class` column)."""

    by_frame: dict[int, Detections]
    num_frames: int
    class_names: dict[int, str]


def read_dets_csv(path: str | Path, num_frames: int | None = None) -> DetsFile:
    """Every error names line and field. `num_frames` checks the frames against a clip's. Class names become
    class indices in order of first appearance."""
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise FormatError(path, "empty file: expected a header line " + ",".join(BASE_COLUMNS))
    names = [h.strip() for h in rows[0]]
    columns = check_header(path, names)
    z = 1 + columns.index("Z") if columns.has_center else None
    classes: dict[str, int] = {}
    frames: dict[int, list[list[float]]] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise FormatError(path, f"expected {len(names)} columns, got {len(row)}", lineno)
        if columns.has_class:
            class_name = row[len(BASE_COLUMNS)].strip()
            if not class_name:
                raise FormatError(path, "empty class name", lineno, CLASS_COLUMN)
            row = [*row[:len(BASE_COLUMNS)], str(classes.setdefault(class_name, len(classes))), *row[len(BASE_COLUMNS) + 1:]]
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
        if z is not None and values[z] <= 0:
            raise FormatError(path, f"Z must be positive (in front of the camera), got {values[z]}", lineno, "Z")
        frames.setdefault(int(frame), []).append(values[1:])
    if not frames:
        raise FormatError(path, "no detections after the header")
    by_frame = {f: to_detections(np.array(v), columns) for f, v in frames.items()}
    return DetsFile(by_frame, max(frames) + 1, {i: name for name, i in classes.items()})


def to_detections(a: np.ndarray, columns: Columns) -> Detections:
    """Rows of the columns after `frame` (the class as its index), a DETS.csv's or a stream's, as one frame's
    Detections."""
    classes = a[:, columns.index(CLASS_COLUMN)].astype(np.int64) if columns.has_class else np.zeros(len(a), np.int64)
    centers = a[:, columns.index("X"):columns.index("X") + 3] if columns.has_center else None
    embeddings = a[:, a.shape[1] - columns.emb_dim:].astype(np.float32) if columns.emb_dim else None
    return Detections(a[:, :4], a[:, 4], classes, centers=centers, embeddings=embeddings)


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

