"""Where a run errs against the ground truth, frame by frame: the true boxes it misses, its false
positives and its ID switches (with their kind), the very events CLEAR MOT counts as FN, FP and IDSW,
so that the clip page can draw them over the frames and a reviewer can step from one to the next.

Boxes come from the protocol's preprocessed data (what is ignored there, DontCare regions or distractor
classes, is no error here either); TrackEval renumbers the ids, so each box is named again by the track of
the run (or of the ground truth) that has it in that frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from model.metrics.switches import switches
from model.track.tracker import box_iou

if TYPE_CHECKING:
    import pandas as pd

    from model.metrics.protocols import Protocol

Boxes = dict[int, list[tuple[int, tuple[float, float, float, float]]]]  # frame -> (track id, x1 y1 x2 y2)


def boxes_by_frame(rows: Iterable[tuple[int, int, Sequence[float]]]) -> Boxes:
    """(0-based frame, track id, x1 y1 x2 y2) rows grouped by frame, to name the errors' boxes with."""
    grouped: Boxes = {}
    for frame, track_id, box in rows:
        grouped.setdefault(frame, []).append((track_id, tuple(box)))
    return grouped


def file_boxes(path: Path, protocol: Protocol) -> Boxes:
    """The boxes of a KITTI label or result file, or of a MOTChallenge one (1-based frames, x y w h)."""
    from model.formats import kitti, mot

    if protocol == "kitti":
        return boxes_by_frame((o.frame, o.track_id, o.bbox) for o in kitti.read_labels(path))
    return boxes_by_frame((r.frame - 1, r.track_id, (r.x, r.y, r.x + r.w, r.y + r.h)) for r in mot.read_gt(path))


def _corners(dets: np.ndarray, protocol: Protocol) -> np.ndarray:
    """The preprocessed boxes as x1 y1 x2 y2 (MOTChallenge keeps x y w h)."""
    boxes = np.asarray(dets, np.float64).reshape(-1, 4).copy()
    if protocol == "mot":
        boxes[:, 2:] += boxes[:, :2]
    return boxes


def _named(box: np.ndarray, candidates: list[tuple[int, tuple[float, float, float, float]]]) -> int | None:
    """The id of the candidate box that is `box` (best IoU; files round coordinates to 0.01 px)."""
    if not candidates:
        return None
    ious = box_iou(box[None], np.array([b for _, b in candidates], np.float64))[0]
    return candidates[int(np.argmax(ious))][0] if ious.max() > 0.9 else None


def frame_errors(data: dict, events: pd.DataFrame, protocol: Protocol, truth: Boxes, run: Boxes) -> dict:
    """The errors of one preprocessed sequence (`model.metrics.protocols.preprocess`) from its motmetrics
    events (`model.metrics.mot.accumulate(data).mot_events`): the frames with any, each listing its
    misses (true boxes, named by the ground truth's track id), false positives and ID switches (the run's
    boxes and track ids), and the counts, which are the sequence's FN, FP and IDSW."""
    kinds = {(s.frame, s.new_track): s for s in switches(data, events)}
    frames: dict[int, dict[str, list]] = {}
    for (t, _), event in events[events.Type.isin(["MISS", "FP", "SWITCH"])].iterrows():
        t = int(t)
        entry = frames.setdefault(t, {"misses": [], "false_positives": [], "switches": []})
        if event.Type == "MISS":
            k = list(data["gt_ids"][t]).index(int(event.OId))
            box = _corners(data["gt_dets"][t], protocol)[k]
            entry["misses"].append({"track_id": _named(box, truth.get(t, [])), "box": box.round(2).tolist()})
            continue
        k = list(data["tracker_ids"][t]).index(int(event.HId))
        box = _corners(data["tracker_dets"][t], protocol)[k]
        item = {"track_id": _named(box, run.get(t, [])), "box": box.round(2).tolist()}
        if event.Type == "SWITCH":
            switch = kinds[(t, int(event.HId))]
            item.update(kind=switch.kind, gap=switch.gap)
            entry["switches"].append(item)
        else:
            entry["false_positives"].append(item)
    listed = [{"frame": t, **frames[t]} for t in sorted(frames)]
    counts = {name: sum(len(f[key]) for f in listed)
              for name, key in (("FN", "misses"), ("FP", "false_positives"), ("IDSW", "switches"))}
    return {"protocol": protocol, "iou": 0.5, "counts": counts, "frames": listed}
