"""A trained P3DTrack network on annotated KITTI-layout clips: tracking per ablation row, and 3D accuracy.

The network detects every frame once; each tracker row (a preset turned into one of the paper's
ablation rows) then links the same detections, so the rows differ in association only. The 3D
accuracy compares, against the centres of the true 3D boxes, the network's centres with the SfM
pseudo labels of the same clips (the labels the network would have been trained on).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from model.formats.kitti import KittiSequence, load_sequence
from model.formats.pseudolabels import read_pseudo_labels
from model.metrics.track_depth import match_to_truth, moving_objects, split_metrics
from model.track.config import TrackerConfig, make_config
from model.types import Detections

if TYPE_CHECKING:
    from model.nets.model import P3DTrackModel

TRACKING_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")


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
            dets[frame] = model.detect(image, threshold)
        labels = read_pseudo_labels(pseudo, seq.num_frames) if pseudo is not None and pseudo.is_file() else {}
        clips.append(EvalClip(seq, dets, labels))
    return clips


def tracking_scores(clips: list[EvalClip], model: P3DTrackModel | None, config: TrackerConfig) -> dict[str, float]:
    """KITTI-protocol (class car) metrics of all clips together; `model` None: the geometric scorer."""
    from model.metrics.evaluate import evaluate
    from model.metrics.protocols import SequenceFiles
    from model.track.io import format_tracks
    from model.track.learned import LearnedScorer
    from model.track.tracker import Tracker, track_sequence

    tracker = Tracker(config, LearnedScorer(model) if model is not None else None)
    names = dict(enumerate(model.config.classes)) if model is not None else None
    with tempfile.TemporaryDirectory(prefix="p3d-heldout-") as tmp:
        files = []
        for clip in clips:
            seq = clip.seq
            states, _ = track_sequence(tracker, clip.dets, seq.num_frames, seq.poses)
            result = Path(tmp) / f"{seq.name}.txt"
            result.write_text(format_tracks(states, "kitti", names))
            files.append(SequenceFiles(seq.name, seq.root / "label_02" / f"{seq.name}.txt", result, seq.num_frames))
        combined = evaluate(files, "kitti")["COMBINED"]
    return {k: float(combined[k]) for k in TRACKING_KEYS}


def depth_scores(clips: list[EvalClip]) -> dict[str, dict[str, dict[str, float]]]:
    """Depth metrics (all / static / moving) of the network's centres on every detection matched to a true
    object, of the same restricted to the (frame, track) pairs SfM labelled, and of the SfM labels."""
    net: list[tuple[float, float, bool, bool]] = []  # predicted z, true z, moving, SfM-labelled
    sfm: list[tuple[float, float, bool]] = []
    for clip in clips:
        seq = clip.seq
        moving = moving_objects(seq.labels, seq.poses) if seq.poses is not None else set()
        boxes = {f: d.boxes for f, d in clip.dets.items() if d.centers is not None}
        for frame, row, obj in match_to_truth(seq.labels, boxes):
            net.append((float(clip.dets[frame].centers[row, 2]), obj.center_3d[2], obj.track_id in moving,
                        (frame, obj.track_id) in clip.pseudo))
        truth = {(o.frame, o.track_id): o for o in seq.labels if o.has_3d}
        sfm += [(float(xyz[2]), truth[key].center_3d[2], key[1] in moving)
                for key, xyz in clip.pseudo.items() if key in truth]
    a = np.array(net, float).reshape(-1, 4)
    s = np.array(sfm, float).reshape(-1, 3)
    labelled = a[:, 3].astype(bool)
    return {"network": split_metrics(a[:, 0], a[:, 1], a[:, 2].astype(bool)),
            "network_on_sfm_labelled": split_metrics(a[labelled, 0], a[labelled, 1], a[labelled, 2].astype(bool)),
            "sfm_labels": split_metrics(s[:, 0], s[:, 1], s[:, 2].astype(bool))}


def evaluate_clips(clips: list[EvalClip], model: P3DTrackModel, rows: tuple[str, ...],
                   preset: str = "kitti-mono") -> dict[str, Any]:
    """Tracking metrics per ablation row (names of `model.track.ABLATIONS`) and the depth comparison."""
    return {"tracking": {row: tracking_scores(clips, model, make_config(preset, row)) for row in rows},
            "depth": depth_scores(clips)}
