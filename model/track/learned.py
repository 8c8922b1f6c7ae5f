"""The learned association scorer: the trained P3DTrack network's 3D features, GNN and matching.

Tracklet features follow the paper: the averaged appearance embedding, and `encode_3d` of the
Kalman-predicted centre (camera frame). The network returns the raw appearance similarity (gated
at `appearance_gate`), the 3D-feature similarity and, after the cross-frame GNN, the graph
matching's soft assignment, which replaces the raw appearance term when `use_gnn` is on.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from model.track.config import TrackerConfig
from model.track.scoring import PairGeometry, PairScores, position_similarity, track_appearance_similarity
from model.types import Detections

if TYPE_CHECKING:
    from model.nets.model import P3DTrackModel
    from model.track.tracker import Tracklet


class LearnedScorer:
    def __init__(self, model: P3DTrackModel):
        self.model = model

    def scores(self, tracks: list[Tracklet], dets: Detections, geometry: PairGeometry,
               config: TrackerConfig) -> PairScores:
        from model.nets.association import ObjectFeatures, association_scores, encode_3d

        if dets.embeddings is None or any(t.embedding is None for t in tracks):
            raise ValueError("the learned scorer needs appearance embeddings (detections from the P3DTrack model)")
        with_3d = config.use_3d and geometry.predicted_cam is not None and dets.feat3d is not None
        track_3d = None
        if with_3d:
            known = ~np.isnan(geometry.predicted_cam[:, 0])
            track_3d = np.zeros((len(tracks), dets.feat3d.shape[1]), np.float32)
            if known.any():
                track_3d[known] = encode_3d(self.model, geometry.predicted_cam[known])
        result = association_scores(self.model, ObjectFeatures(np.stack([t.embedding for t in tracks]), track_3d),
                                    ObjectFeatures(dets.embeddings, dets.feat3d if with_3d else None), config.use_gnn)
        gate = track_appearance_similarity(tracks, dets)
        appearance = np.clip(result.matching if config.use_gnn else result.appearance_sim, 0.0, 1.0)
        return PairScores(appearance, position_similarity(geometry, config) if with_3d else None, gate)
