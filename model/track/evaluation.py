"""A trained P3DTrack network on annotated KITTI-layout clips: tracking per ablation row, and 3D accuracy.

The network detects every frame once; each tracker row (a preset turned into one of the paper's
ablation rows) then links the same detections, so the rows differ in association only. The 3D
accuracy compares, against the centres of the true 3D boxes, the network's centres with the SfM
pseudo labels of the same clips (the labels the network would have been trained on), and with the
Kalman-filtered centres the tracks carry (what the viewers show).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from model.formats.kitti import KittiSequence, load_sequence
from model.formats.pseudolabels import read_pseudo_labels
from model.metrics.track_depth import (
    centred_states,
    is_truncated,
    match_to_truth,
    moving_objects,
    split_metrics,
)
from model.track.config import TrackerConfig, make_config
from model.types import Detections, TrackState

if TYPE_CHECKING:
    from model.nets.model import P3DTrackModel

TRACKING_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")
DepthRow = tuple[float, float, bool, bool, bool]  # predicted z, true z, moving, truncated, SfM-labelled


@dataclass
class EvalClip:
    seq: KittiSequence
    dets: dict[int, Detections]  # the network's detections per frame
    pseudo: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)  # (frame, track) -> SfM centre, camera


def load_eval_clips(sources: list[tuple[Path, str, Path | None]], model: P3DTrackModel,
                    threshold: float | None = None) -> list[EvalClip]:
    """(KITTI root, sequence, pseudo-label file or None) -> clips with the network's detections of every frame."""
    import cv2

    clips = []
    for root, name, pseudo in sources:
        seq = load_sequence(root, name, require_images=True, require_labels=True)
        dets = {}
        for frame, path in enumerate(seq.image_paths):
            image = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            dets[frame] = model.detect(image, threshold, seq.K)
        labels = read_pseudo_labels(pseudo, seq.num_frames) if pseudo is not None and pseudo.is_file() else {}
        clips.append(EvalClip(seq, dets, labels))
    return clips


def track_clips(clips: list[EvalClip], model: P3DTrackModel | None, config: TrackerConfig,
                backfill: bool = False) -> list[list[TrackState]]:
    """The tracker's output on every clip; `model` None: the geometric scorer; `backfill`: as `track_sequence`."""
    from model.track.learned import LearnedScorer
    from model.track.tracker import Tracker, track_sequence

    tracker = Tracker(config, LearnedScorer(model) if model is not None else None)
    return [track_sequence(tracker, clip.dets, clip.seq.num_frames, clip.seq.poses, backfill)[0] for clip in clips]


def tracking_scores(clips: list[EvalClip], model: P3DTrackModel | None, config: TrackerConfig) -> dict[str, float]:
    """KITTI-protocol (class car) metrics of all clips together; `model` None: the geometric scorer."""
    return score_tracks(clips, track_clips(clips, model, config), model)


def score_tracks(clips: list[EvalClip], tracked: list[list[TrackState]], model: P3DTrackModel | None = None
                 ) -> dict[str, float]:
    """KITTI-protocol (class car) metrics of the tracker's output on the clips (class names from `model`), with
    GT, the true boxes scored, and FN_undetected, those of them no detection overlaps at IoU 0.5: no
    association can report them, so 1 - FN_undetected / GT bounds the MOTA of every row on these detections."""
    from model.metrics.evaluate import SWITCH_COLUMNS, evaluate_data
    from model.metrics.protocols import SequenceFiles, preprocess
    from model.track.io import format_tracks

    names = dict(enumerate(model.config.classes)) if model is not None else None
    # Keyed by place as well as name: clip sets made apart (two validation seeds) both name theirs 0000, 0001...
    keys = [f"{index:03d}-{clip.seq.name}" for index, clip in enumerate(clips)]
    with tempfile.TemporaryDirectory(prefix="p3d-heldout-") as tmp:
        files = []
        for key, clip, states in zip(keys, clips, tracked):
            seq = clip.seq
            result = Path(tmp) / f"{key}.txt"
            result.write_text(format_tracks(states, "kitti", names))
            files.append(SequenceFiles(key, seq.root / "label_02" / f"{seq.name}.txt", result, seq.num_frames))
        data = preprocess(files, "kitti")
    combined = evaluate_data(data)["COMBINED"]
    truth = [data[key]["gt_dets"] for key in keys]
    gt = sum(len(boxes) for frames in truth for boxes in frames)
    undetected = sum(_undetected(clip.dets, frames) for clip, frames in zip(clips, truth))
    return {**{k: float(combined[k]) for k in (*TRACKING_KEYS, *SWITCH_COLUMNS[1:])}, "GT": float(gt),
            "FN_undetected": float(undetected)}


def _undetected(dets: dict[int, Detections], truth: list[np.ndarray]) -> int:
    """True boxes (per frame, x1 y1 x2 y2) that no detection of their frame overlaps at IoU 0.5 or more."""
    from model.track.tracker import box_iou

    missed = 0
    for frame, boxes in enumerate(truth):
        found = dets.get(frame)
        if found is None or not len(found):
            missed += len(boxes)
        elif len(boxes):
            missed += int((box_iou(boxes.astype(np.float64), found.boxes.astype(np.float64)).max(axis=1) < 0.5).sum())
    return missed


def _centre_depths(clip: EvalClip, moving: set[int], boxes: dict[int, np.ndarray], centers: dict[int, np.ndarray]
                   ) -> list[DepthRow]:
    """(predicted z, true z, moving, truncated, SfM-labelled) of every box matched to a true object."""
    return [(float(centers[frame][row, 2]), obj.center_3d[2], obj.track_id in moving, is_truncated(obj),
             (frame, obj.track_id) in clip.pseudo) for frame, row, obj in match_to_truth(clip.seq.labels, boxes)]


def _split(a: np.ndarray) -> dict[str, dict[str, float]]:
    """split_metrics of rows (predicted z, true z, moving, truncated, ...)."""
    return split_metrics(a[:, 0], a[:, 1], a[:, 2].astype(bool), a[:, 3].astype(bool))


def _depth_of(name: str, rows: list[DepthRow]) -> dict[str, dict[str, dict[str, float]]]:
    """Depth metrics of one source on all its matched objects and on the (frame, track) pairs SfM labelled."""
    a = np.array(rows, float).reshape(-1, 5)
    return {name: _split(a), f"{name}_on_sfm_labelled": _split(a[a[:, 4].astype(bool)])}


def depth_scores(clips: list[EvalClip], tracked: list[list[TrackState]] | None = None
                 ) -> dict[str, dict[str, dict[str, float]]]:
    """Depth metrics (all / ahead / beside / static / moving / untruncated / truncated) of the network's
    centres on every detection matched to a true object and on the (frame, track) pairs SfM labelled, of
    the SfM labels, and with `tracked` (the tracker's output on the clips) of the tracks' Kalman-filtered
    centres likewise."""
    net: list[DepthRow] = []
    tracks: list[DepthRow] = []
    sfm: list[tuple[float, float, bool, bool]] = []
    for index, clip in enumerate(clips):
        seq = clip.seq
        moving = moving_objects(seq.labels, seq.poses) if seq.poses is not None else set()
        with_3d = {f: d for f, d in clip.dets.items() if d.centers is not None}
        net += _centre_depths(clip, moving, {f: d.boxes for f, d in with_3d.items()},
                              {f: d.centers for f, d in with_3d.items()})
        if tracked is not None:
            tracks += _centre_depths(clip, moving, *centred_states(tracked[index]))
        truth = {(o.frame, o.track_id): o for o in seq.labels if o.has_3d}
        sfm += [(float(xyz[2]), truth[key].center_3d[2], key[1] in moving, is_truncated(truth[key]))
                for key, xyz in clip.pseudo.items() if key in truth]
    out = {**_depth_of("network", net), "sfm_labels": _split(np.array(sfm, float).reshape(-1, 4))}
    return {**out, **_depth_of("tracker", tracks)} if tracked is not None else out


def evaluate_clips(clips: list[EvalClip], model: P3DTrackModel, rows: tuple[str, ...],
                   preset: str = "kitti-mono") -> dict[str, Any]:
    """Tracking metrics per ablation row (names of `model.track.ABLATIONS`) and the depth comparison, with
    the centres of the full tracker's ("+3d") tracks when it is one of the rows."""
    tracked = {row: track_clips(clips, model, make_config(preset, row)) for row in rows}
    return {"tracking": {row: score_tracks(clips, states, model) for row, states in tracked.items()},
            "depth": depth_scores(clips, tracked.get("+3d"))}
