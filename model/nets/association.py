"""Association: object features, the cross-frame GNN and the graph-matching layer, and the tracker-facing API."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from model.nets.gnn import CrossFrameGNN
from model.nets.matching import linear_assignment, qp_match

if TYPE_CHECKING:
    from model.nets.model import P3DTrackModel


def object_features(appearance: torch.Tensor, feat3d: torch.Tensor | None) -> torch.Tensor:
    """[appearance / |appearance|, feat3d / |feat3d|]; the baseline has no 3D part."""
    parts = [F.normalize(appearance, dim=-1)]
    if feat3d is not None:
        parts.append(F.normalize(feat3d, dim=-1))
    return torch.cat(parts, -1)


def _cosine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.einsum("bnd,bmd->bnm", F.normalize(a, dim=-1), F.normalize(b, dim=-1))


def _intra(h: torch.Tensor) -> torch.Tensor:
    """Edge affinities inside one frame: cosine similarity, no self loops."""
    a = _cosine(h, h)
    return a * (1 - torch.eye(a.shape[1], dtype=a.dtype, device=a.device))


class AssociationHead(nn.Module):
    """GNN-updated features -> vertex affinity alpha*cos + beta, edge affinities -> QP matching."""

    def __init__(self, dim: int, hidden: int, gnn_layers: int, eps: float, cap: int):
        super().__init__()
        self.gnn = CrossFrameGNN(dim, hidden, gnn_layers) if gnn_layers > 0 else None
        self.alpha = nn.Parameter(torch.tensor(5.0))
        self.beta = nn.Parameter(torch.tensor(0.0))
        self.eps = eps
        self.cap = cap

    def affinities(self, h_t: torch.Tensor, h_d: torch.Tensor,
                   valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.gnn is not None:
            h_t, h_d = self.gnn(h_t, h_d, valid)
        vertex = self.alpha * _cosine(h_t, h_d) + self.beta
        return vertex, _intra(h_t), _intra(h_d)

    def forward(self, h_t: torch.Tensor, h_d: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Soft assignment (B,n,m) for training; `valid` masks padded tracks/detections."""
        vertex, a_t, a_d = self.affinities(h_t, h_d, valid)
        return qp_match(vertex, a_t, a_d, self.eps, valid, tol=1e-8)

    @torch.no_grad()
    def match(self, h_t: torch.Tensor, h_d: torch.Tensor, allowed: np.ndarray | None = None) -> np.ndarray:
        """One pair of frames (n,D), (m,D): the QP's soft assignment, or a hard one above the size cap.

        `allowed` (n, m), the tracker's gates: the matching only sees the tracks and detections with an
        allowed pair, and a gated pair's reward is made negative, so the assignment it returns is one the
        tracker can take (without it, a track's mass can go to a gated pair and leave its true one at 0).
        """
        n, m = len(h_t), len(h_d)
        valid = torch.ones(1, n, m, dtype=torch.bool, device=h_t.device)
        vertex, a_t, a_d = self.affinities(h_t[None], h_d[None], valid)
        out = np.zeros((n, m), np.float32)
        rows, cols = np.arange(n), np.arange(m)
        gated = np.zeros((n, m), bool)
        if allowed is not None:
            rows, cols = np.flatnonzero(allowed.any(axis=1)), np.flatnonzero(allowed.any(axis=0))
            gated = ~allowed[np.ix_(rows, cols)]
            vertex = vertex[:, rows][:, :, cols].masked_fill(torch.as_tensor(gated, device=vertex.device)[None],
                                                             -(self.alpha.abs() + self.beta.abs() + 1))
            a_t, a_d = a_t[:, rows][:, :, rows], a_d[:, cols][:, :, cols]
        if len(rows) * len(cols) > self.cap:
            x = linear_assignment(vertex[0].double().cpu().numpy())
        else:
            x = qp_match(vertex, a_t, a_d, self.eps)[0].float().cpu().numpy()
        out[np.ix_(rows, cols)] = np.where(gated, 0.0, x)
        return out


@dataclass
class ObjectFeatures:
    """What the tracker keeps per track (or gets per detection): appearance and 3D feature."""

    appearance: np.ndarray  # (N, reid_dim)
    feat3d: np.ndarray | None = None  # (N, feat3d_dim); None for the baseline model


@dataclass
class AssociationScores:
    appearance_sim: np.ndarray  # (T, D)
    matching: np.ndarray  # (T, D) in 0..1


def encode_3d(model: P3DTrackModel, centers: np.ndarray) -> np.ndarray:
    """3D features of camera-frame centres (T,3), e.g. a track's Kalman-predicted centre."""
    if model.rep3d is None:
        raise ValueError("this model has no 3D representation (NetConfig.with_3d is False)")
    with torch.no_grad():
        c = torch.as_tensor(np.asarray(centers, np.float32).reshape(-1, 3), device=model.device)
        return model.rep3d.encode(c).cpu().numpy()


def association_scores(model: P3DTrackModel, tracks: ObjectFeatures, dets: ObjectFeatures,
                       allowed: np.ndarray | None = None) -> AssociationScores:
    """Similarities and the learned matching between T tracks and D detections (only among the
    `allowed` pairs when given: the tracker's gates).

    A 3D model given no feat3d on one side (a track without a predicted centre, say) matches on
    zero 3D features there, i.e. on appearance alone. (The tracker's 3D term compares positions
    under the Kalman filter, `model.track.scoring.position_similarity`; the 3D features act here.)
    """
    dev = model.device

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, np.float32), device=dev)

    t_app, d_app = tensor(tracks.appearance), tensor(dets.appearance)
    t_3d = d_3d = None
    if model.config.with_3d:
        dim = model.config.feat3d_dim
        t_3d = tensor(tracks.feat3d) if tracks.feat3d is not None else t_app.new_zeros(len(t_app), dim)
        d_3d = tensor(dets.feat3d) if dets.feat3d is not None else d_app.new_zeros(len(d_app), dim)
    with torch.no_grad():
        app = _cosine(t_app[None], d_app[None])[0].cpu().numpy()
        if len(t_app) == 0 or len(d_app) == 0:
            matching = np.zeros((len(t_app), len(d_app)), np.float32)
        else:
            matching = model.association.match(object_features(t_app, t_3d), object_features(d_app, d_3d), allowed)
    return AssociationScores(app, matching)
