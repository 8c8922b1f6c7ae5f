"""The learned association scorer: the trained P3DTrack network's 3D features, GNN and matching.

Tracklet features follow the paper: the averaged appearance embedding, and `encode_3d` of the
Kalman-predicted centre (camera frame). With `use_gnn`, the network's cross-frame GNN and graph
matching turn them into a soft assignment that replaces the raw appearance term, chosen among the
pairs the tracker's gates allow; without it the network is not called. The raw appearance
similarity is always the gate (`appearance_gate`), and the 3D term is the Kalman position
likelihood of `model.track.scoring`.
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
        gate = track_appearance_similarity(tracks, dets)
        sim3d = position_similarity(geometry, config) if with_3d else None
        if not config.use_gnn:  # the raw appearance similarity is the gate's: no network call
            return PairScores(gate, sim3d, gate)
        track_3d = None
        if with_3d:
            known = ~np.isnan(geometry.predicted_cam[:, 0])
            track_3d = np.zeros((len(tracks), dets.feat3d.shape[1]), np.float32)
            if known.any():
                track_3d[known] = encode_3d(self.model, geometry.predicted_cam[known])
        allowed = gate >= config.appearance_gate
        if geometry.motion_ok is not None:
            allowed &= geometry.motion_ok
        result = association_scores(self.model, ObjectFeatures(np.stack([t.embedding for t in tracks]), track_3d),
                                    ObjectFeatures(dets.embeddings, dets.feat3d if with_3d else None), allowed)
        return PairScores(np.clip(result.matching, 0.0, 1.0), sim3d, gate)
