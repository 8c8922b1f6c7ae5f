"""Association scorers: what the tracker asks to compare tracklets with detections.

The tracker does the gating and the matching; a scorer only gives the two similarity
terms of the paper, appearance and 3D, each (T, N) or None when it cannot be computed.
`GeometricScorer` works on any detector's output (bring-your-own detections); the learned
scorer in `model.track.learned` wraps the trained GNN + matching model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from model.track.config import TrackerConfig
from model.types import Detections

if TYPE_CHECKING:
    from model.track.tracker import Tracklet


@dataclass
class PairGeometry:
    """What the tracker already computed for all pairs: squared 3D Mahalanobis distances (NaN where a
    tracklet has no 3D filter), the tracklets' Kalman-predicted centres in the camera frame, and the pairs
    its motion gates allow (a learned matching chooses among those only)."""

    d2_3d: np.ndarray | None  # (T, N)
    predicted_cam: np.ndarray | None  # (T, 3), NaN rows for tracklets without a 3D filter
    spread: np.ndarray | None = None  # (T,) ln det(innovation cov) - ln det(measurement noise), >= 0
    motion_ok: np.ndarray | None = None  # (T, N) bool; None: no motion gate


@dataclass
class PairScores:
    """The similarity terms, each (T, N) in [0, 1] or None when unavailable. `appearance_gate` is what
    the appearance threshold applies to (the raw embedding similarity), `appearance` what is weighted."""

    appearance: np.ndarray | None
    sim3d: np.ndarray | None
    appearance_gate: np.ndarray | None


class Scorer(Protocol):
    def scores(self, tracks: list[Tracklet], dets: Detections, geometry: PairGeometry,
               config: TrackerConfig) -> PairScores:
        ...


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return a @ b.T


class GeometricScorer:
    """Cosine similarity of embeddings, and a 3D similarity exp(-(d^2 + spread) / (2 * scale)): the Gaussian
    likelihood of the detection's centre under the tracklet's prediction, relative to a perfectly predicted
    tracklet. Far centres score low, and so do long-lost tracklets whose prediction has spread out."""

    def scores(self, tracks: list[Tracklet], dets: Detections, geometry: PairGeometry,
               config: TrackerConfig) -> PairScores:
        appearance = track_appearance_similarity(tracks, dets)
        return PairScores(appearance, position_similarity(geometry, config), appearance)


def position_similarity(geometry: PairGeometry, config: TrackerConfig) -> np.ndarray | None:
    """exp(-(d^2 + spread) / (2 * sim3d_scale)) of every pair, None without 3D (or with the 3D term off)."""
    if not config.use_3d or geometry.d2_3d is None:
        return None
    return np.exp(-0.5 * (geometry.d2_3d + geometry.spread[:, None]) / config.sim3d_scale)


def track_appearance_similarity(tracks: list[Tracklet], dets: Detections) -> np.ndarray | None:
    """Cosine similarity (clipped at 0) of tracklets' averaged embeddings and detections' embeddings."""
    if dets.embeddings is None or not tracks or any(t.embedding is None for t in tracks):
        return None
    return np.clip(cosine(np.stack([t.embedding for t in tracks]), dets.embeddings), 0.0, 1.0)
