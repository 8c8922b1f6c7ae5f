"""Plain data passed between the detector, the tracker, the service and the viewers."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Detections:
    """The detections of one frame. Optional fields are None when the source cannot give them."""

    boxes: np.ndarray  # (N, 4) float32, x1 y1 x2 y2 in pixels
    scores: np.ndarray  # (N,) float32 in 0..1
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (N,) class index
    centers: np.ndarray | None = None  # (N, 3) object centre in the camera frame, metres
    embeddings: np.ndarray | None = None  # (N, D) appearance embedding
    feat3d: np.ndarray | None = None  # (N, D3) the network's 3D feature, when a P3DTrack model made them
    center_error: np.ndarray | None = None  # (N,) the network's own expected L1 error of each centre, metres

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, np.float32).reshape(-1)
        if len(self.classes) != len(self.boxes):
            self.classes = np.zeros(len(self.boxes), np.int64)

    def __len__(self) -> int:
        return len(self.boxes)

    def subset(self, index: np.ndarray) -> Detections:
        pick = (lambda a: None if a is None else a[index])
        return Detections(self.boxes[index], self.scores[index], self.classes[index], pick(self.centers),
                          pick(self.embeddings), pick(self.feat3d), pick(self.center_error))


@dataclass
class TrackState:
    """One output track in one frame."""

    frame: int
    track_id: int
    box: tuple[float, float, float, float]
    score: float
    cls: int = 0
    center_cam: tuple[float, float, float] | None = None
    center_world: tuple[float, float, float] | None = None
    interpolated: bool = False  # filled offline between two of the track's frames (`model.track.gaps`)
