"""Tracker settings: one dataclass, the paper's two presets and the ablation switches of its Tables 2-5."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Literal

Motion = Literal["none", "kf2d", "kf3d"]


@dataclass
class TrackerConfig:
    """Every threshold of the tracker; the defaults are the paper's MOT17 setting."""

    alpha: float = 0.4  # weight of the 3D term: similarity = alpha * 3D + (1 - alpha) * appearance
    appearance_gate: float = 0.6  # pairs below this appearance similarity are never matched
    high_score: float = 0.5  # detections at or above it may start tracks and enter the first stage
    low_score: float = 0.1  # detections below it are dropped; between the two they feed the second stage
    max_age: int = 30  # frames a tracklet may stay unseen before it ends
    min_hits: int = 3  # matches before a new tracklet is reported
    # Frames a tentative (not yet confirmed) tracklet may stay unseen before it ends; 0, as in DeepSORT and
    # ByteTrack, ends it at its first miss. A car whose second detection falls under the score floor
    # otherwise starts again from zero matches, and its next frames are missed too (docs/tracking.md).
    tentative_max_age: int = 0
    iou_threshold: float = 0.3  # least IoU of a pair in the final 2D-IoU stage
    low_iou: float = 0.0  # least IoU with the tracklet's predicted box in the low-score stage (ByteTrack: 0.5)
    ema: float | None = None  # appearance momentum; None keeps the plain average of all detections
    # ablation switches
    low_score_stage: bool = True  # ByteTrack's second stage for low-score detections
    use_gnn: bool = True  # learned association (GNN + matching) when a model is given
    use_3d: bool = True  # the 3D representation term of the similarity
    motion: Motion = "kf3d"  # motion gate: none, a 2D box Kalman filter, or the 3D Kalman filter
    box_gate: bool = False  # with kf3d, the 2D box filter gates too (for noisy monocular depth; see "kitti-mono")
    # A tracklet matched in the previous frame passes the motion gates for a detection overlapping its
    # predicted box at this IoU or more (0: off); the appearance gate still applies (but see the next
    # setting). The gates judge one noisy measurement against a converged filter, and a lost tracklet, whose
    # gate has widened, would take the detection instead (docs/tracking.md).
    recent_iou: float = 0.0
    # Such a tracklet passes the appearance gate too for a detection overlapping its predicted box at this IoU
    # or more (0: off): a car half hidden by another looks unlike its average, but a box that close to where
    # it was a frame ago is itself (ByteTrack's second stage matches at IoU 0.5 alone).
    recent_appearance_iou: float = 0.0
    # With the 3D gate and the box gate, a tracklet missed in one frame or more, after at least this many
    # matches (0: never), is box-gated on its box's place and height only, or passes for a detection
    # overlapping its predicted box at `iou_threshold`: over a gap the box filter extrapolates the aspect
    # ratio of a turning or truncated car far off, while the 3D gate and the appearance still hold it.
    # Short tracklets are mostly false detections, which this would keep alive (docs/tracking.md).
    lost_gate_hits: int = 0
    # 3D Kalman filter, metres and frames
    meas_std: float = 0.3  # noise of a measured centre across the line of sight
    meas_depth_rel: float = 0.02  # extra noise along the line of sight, per metre of depth
    accel_std: float = 0.1  # process noise: unmodelled acceleration, m/frame^2
    init_vel_std: float = 1.0  # prior on a new tracklet's speed, m/frame
    gate_prob: float = 0.95  # motion gate: chi-square quantile of the squared Mahalanobis distance (DeepSORT)
    sim3d_scale: float = 3.0  # squared Mahalanobis distance where the geometric 3D similarity is exp(-1/2)

    def __post_init__(self) -> None:
        if self.motion not in ("none", "kf2d", "kf3d"):
            raise ValueError(f"motion must be none, kf2d or kf3d, got {self.motion!r}")
        for name in ("alpha", "appearance_gate", "high_score", "low_score", "iou_threshold", "low_iou",
                     "recent_iou", "recent_appearance_iou", "gate_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in 0..1, got {getattr(self, name)}")
        if self.low_score > self.high_score:
            raise ValueError(f"low_score ({self.low_score}) is above high_score ({self.high_score})")
        if self.min_hits < 1:
            raise ValueError(f"min_hits must be at least 1, got {self.min_hits}")
        for name in ("max_age", "tentative_max_age", "lost_gate_hits"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be at least 0, got {getattr(self, name)}")
        if self.tentative_max_age > self.max_age:
            raise ValueError(f"tentative_max_age ({self.tentative_max_age}) is above max_age ({self.max_age})")

    def replace(self, **changes: object) -> TrackerConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, TrackerConfig] = {
    "default": TrackerConfig(),
    # KITTI runs at 10 Hz, and cars accelerate gently: less process noise per frame.
    "kitti": TrackerConfig(alpha=0.3, high_score=0.2, accel_std=0.05),
    # KITTI with centres from one camera (the P3DTrack network): depth errors of ~10 % let the 3D gate
    # pass the next parked car in a row, so the box filter gates as well (with LiDAR centres it only hurts),
    # and the centres' frame-to-frame jitter needs the default process noise and a wider 3D similarity. The
    # small network's boxes scored under 0.2 are mostly off target, so none enters the low-score stage (a
    # low-score box, where a lower `low_score` lets one in, must overlap the tracklet's predicted box as in
    # ByteTrack); and a tracklet seen a frame ago may keep a box that overlaps it, whatever a jittery
    # centre, a truncated box's aspect or (at IoU 0.5) a half-hidden car's appearance tells the gates, and
    # a car back after a gap passes the box gate on its place and height, its 3D centre and appearance
    # doing the rest (all chosen on validation clips).
    "kitti-mono": TrackerConfig(alpha=0.3, high_score=0.2, low_score=0.2, low_iou=0.5, box_gate=True,
                                recent_iou=0.2, recent_appearance_iou=0.5, lost_gate_hits=15, sim3d_scale=5.0),
}

# The paper's ablation rows (Tables 2, 3 and 5), as changes to a preset.
ABLATIONS: dict[str, dict[str, object]] = {
    "baseline": {"low_score_stage": False, "use_gnn": False, "use_3d": False, "motion": "kf2d"},
    "+low_score": {"use_gnn": False, "use_3d": False, "motion": "kf2d"},
    "+gnn": {"use_3d": False, "motion": "kf2d"},
    "+3d": {},
    "2d_feature_only": {"use_3d": False, "motion": "none"},
    "2d_feature+2d_kf": {"use_3d": False, "motion": "kf2d"},
    "2d_feature+3d_kf": {"use_3d": False, "motion": "kf3d"},
    **{f"alpha={a:.1f}": {"alpha": a} for a in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)},
}

# The names as types, so that request schemas (jobs, streams) list them and clients can offer the choice,
# and what each is for, as those schemas and the CLI describe them.
PresetName = Literal[tuple(PRESETS)]
PRESET_HELP = ("tracker preset: default (MOT17), kitti (KITTI with accurate 3D centres), kitti-mono (KITTI-like "
               "driving video with the network's monocular centres)")
AblationName = Literal[tuple(ABLATIONS)]


def make_config(preset: str = "default", ablation: str | None = None, **overrides: object) -> TrackerConfig:
    """A preset, optionally turned into one ablation row, with explicit overrides last."""
    if preset not in PRESETS:
        raise ValueError(f"unknown tracker preset {preset!r} (known: {', '.join(PRESETS)})")
    if ablation is not None and ablation not in ABLATIONS:
        raise ValueError(f"unknown ablation {ablation!r} (known: {', '.join(ABLATIONS)})")
    config = PRESETS[preset].replace(**(ABLATIONS[ablation] if ablation else {}))
    unknown = set(overrides) - {f.name for f in dataclasses.fields(TrackerConfig)}
    if unknown:
        raise ValueError(f"unknown tracker setting(s): {', '.join(sorted(unknown))}")
    return config.replace(**overrides)


def parse_settings(items: list[str]) -> dict[str, object]:
    """`key=value` settings of a command line: numbers and booleans as JSON, anything else (motion=kf2d) as text."""
    settings: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects key=value, got {item!r}")
        try:
            settings[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            settings[key.strip()] = value.strip()
    return settings
