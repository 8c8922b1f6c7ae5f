"""3DRL: the object's 3D centre from the backbone feature at its 2D centre and the camera, and the 3D feature built from it."""

from __future__ import annotations

import torch
from torch import nn


class Rep3D(nn.Module):
    """centre = (ray of the 2D centre + learned offset) * depth, depth = the depth head's * learned factor.

    The ray through the detected 2D centre comes from the intrinsics, exactly, where an MLP learns it only
    roughly from a few hundred steps. The depth comes from the depth head at that centre (a dense map that
    sees the cells around it): on held-out clips it was nearer the truth than the pinhole depth of a
    learned object height over the box height, which an occluded or truncated box misleads. It is read
    detached, so the head learns from its own loss alone: L3D through it made the truncated cars' depth
    worse (bench/runs.md, "A twenty-ninth run"). The MLP corrects both: the offset from the box centre to
    the projection of the object's 3D centre, and the log depth. Its inputs are the feature, the position
    in the image (0..1, so truncation at an edge is visible), the ray, and the box extents over the focal
    length (angles: the same for a resized image or another camera), and it gives a log sigma^2 too.
    """

    def __init__(self, cin: int, hidden: int, feat_dim: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(cin + 8, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                 nn.ReLU(inplace=True), nn.Linear(hidden, 4))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)
        self.encoder = nn.Linear(3, feat_dim)

    def forward(self, feat: torch.Tensor, ray: torch.Tensor, position: torch.Tensor,
                log_extent: torch.Tensor, log_depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """feat (..., C); ray (..., 2) = ((u - cx) / fx, (v - cy) / fy) of the 2D centre; position (..., 2) in
        0..1 of the image; log_extent (..., 4) = log of l, t, r, b over the focal length; log_depth (...) the
        depth head's, in metres -> centre (..., 3) in metres, log sigma^2 (...)."""
        out = self.mlp(torch.cat([feat, position, ray, log_extent.detach()], -1))
        depth = (log_depth.detach().float() + out[..., 2].float()).clamp(-3.0, 6.0).exp()[..., None]
        return torch.cat([(ray + out[..., :2]).float() * depth, depth], -1), out[..., 3]

    def encode(self, centers: torch.Tensor) -> torch.Tensor:
        return self.encoder(centers)
