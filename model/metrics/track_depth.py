"""Depth of tracked 3D centres against ground truth, split into static and moving objects (paper Tab. D).

Each result box is paired with the ground-truth box it overlaps most (IoU >= 0.5, Hungarian per
frame); an object is moving when its ground-truth centre, in the world frame, moves more than
`moving_threshold` metres over the clip (needs poses; without them everything counts as "all").
Each object is also counted as "truncated" (any part outside the image, as KITTI labels it) or
"untruncated": the tracking protocol ignores truncated ground truth, and a truncated box's centre
says little about where the car is, so their depth is worth seeing apart. And each is counted as
"beside" the camera (true centre less than `BESIDE_DEPTH` in front of it: a car alongside, mostly
outside the image) or "ahead": relative to under a metre an error of a metre or two is an AbsRel near
10, so a handful of such cars can make most of a mean (bench/runs.md, "A thirty-second run"), while
Eigen's metric, as the paper reports it, keeps them, and "all" does too.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from model.formats.kitti import KittiObject
from model.metrics.depth import depth_metrics
from model.types import TrackState

BESIDE_DEPTH = 1.0  # metres


def moving_objects(labels: list[KittiObject], poses: np.ndarray, moving_threshold: float = 1.0) -> set[int]:
    """Track ids of ground-truth objects whose world-frame centre travels farther than the threshold."""
    world: dict[int, list[np.ndarray]] = {}
    for obj in labels:
        if obj.has_3d and obj.track_id >= 0:
            world.setdefault(obj.track_id, []).append(poses[obj.frame, :3, :3] @ obj.center_3d + poses[obj.frame, :3, 3])
    return {tid for tid, pts in world.items() if np.linalg.norm(np.stack(pts) - pts[0], axis=1).max() > moving_threshold}


def match_to_truth(labels: list[KittiObject], boxes_by_frame: dict[int, np.ndarray]
                   ) -> list[tuple[int, int, KittiObject]]:
    """(frame, row, truth) for every box (rows of boxes_by_frame[frame], x1 y1 x2 y2) paired with the
    ground-truth object with a 3D box it overlaps most: IoU >= 0.5, Hungarian per frame."""
    from model.track.tracker import box_iou

    gt_by_frame: dict[int, list[KittiObject]] = {}
    for obj in labels:
        if obj.has_3d and obj.type != "DontCare":
            gt_by_frame.setdefault(obj.frame, []).append(obj)
    pairs = []
    for frame, boxes in boxes_by_frame.items():
        gt = gt_by_frame.get(frame, [])
        if not gt or not len(boxes):
            continue
        iou = box_iou(np.asarray(boxes, np.float64).reshape(-1, 4), np.array([o.bbox for o in gt]))
        rows, cols = linear_sum_assignment(-iou)
        pairs += [(frame, int(r), gt[c]) for r, c in zip(rows, cols) if iou[r, c] >= 0.5]
    return pairs


def split_metrics(pred: np.ndarray, truth: np.ndarray, moving: np.ndarray | None,
                  truncated: np.ndarray | None = None, max_depth: float = 75.0) -> dict[str, dict[str, float]]:
    """Depth metrics for "all" objects, "ahead" and "beside" by the true depth and, where the masks are
    given, for "static" and "moving" ones and for "untruncated" and "truncated" ones."""
    out = {"all": depth_metrics(pred, truth, max_depth)}
    for mask, (off, on) in ((truth < BESIDE_DEPTH, ("ahead", "beside")), (moving, ("static", "moving")),
                            (truncated, ("untruncated", "truncated"))):
        if mask is not None:
            out[off] = depth_metrics(pred[~mask], truth[~mask], max_depth)
            out[on] = depth_metrics(pred[mask], truth[mask], max_depth)
    return out


def is_truncated(obj: KittiObject) -> bool:
    """Truncated as KITTI's tracking protocol counts it: any truncation at all (its `max_truncation` is 0)."""
    return obj.truncated > 0


def centred_states(states: list[TrackState]) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Boxes (K, 4) and camera-frame centres (K, 3) per frame of the states that have a centre."""
    by_frame: dict[int, list[TrackState]] = {}
    for state in states:
        if state.center_cam is not None:
            by_frame.setdefault(state.frame, []).append(state)
    return ({f: np.array([s.box for s in group]) for f, group in by_frame.items()},
            {f: np.array([s.center_cam for s in group]) for f, group in by_frame.items()})


class DepthPairs(NamedTuple):
    """Each result centre paired with a true object: predicted and true depth, and the object's kind."""

    pred: np.ndarray
    truth: np.ndarray
    moving: np.ndarray | None  # None: no poses to tell
    truncated: np.ndarray


def depth_pairs(labels: list[KittiObject], states: list[TrackState], poses: np.ndarray | None = None,
                moving_threshold: float = 1.0) -> DepthPairs:
    """The pairs of one clip, apart from their metrics, so that several clips' can be pooled."""
    boxes, centers = centred_states(states)
    pairs = match_to_truth(labels, boxes)
    moving = moving_objects(labels, poses, moving_threshold) if poses is not None else set()
    return DepthPairs(np.array([centers[f][r, 2] for f, r, _ in pairs], np.float64),
                      np.array([o.center_3d[2] for _, _, o in pairs], np.float64),
                      np.array([o.track_id in moving for _, _, o in pairs], bool) if poses is not None else None,
                      np.array([is_truncated(o) for _, _, o in pairs], bool))


def pooled(parts: list[DepthPairs]) -> DepthPairs:
    """The pairs of several clips as one set (a model scored over all of them); static and moving only
    where every clip could tell them."""
    moving = None if any(p.moving is None for p in parts) else np.concatenate([p.moving for p in parts])
    return DepthPairs(np.concatenate([p.pred for p in parts]), np.concatenate([p.truth for p in parts]), moving,
                      np.concatenate([p.truncated for p in parts]))


def track_depth_metrics(labels: list[KittiObject], states: list[TrackState], poses: np.ndarray | None = None,
                        max_depth: float = 75.0, moving_threshold: float = 1.0) -> dict[str, dict[str, float]]:
    """Depth metrics of result centres (z, camera frame) for "all", "ahead" / "beside", "static" / "moving"
    and "untruncated" / "truncated" objects."""
    return split_metrics(*depth_pairs(labels, states, poses, moving_threshold), max_depth)
