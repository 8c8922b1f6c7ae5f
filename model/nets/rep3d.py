"""3DRL: the object's 3D centre from the backbone feature at its 2D centre, and the 3D feature built from it."""

from __future__ import annotations

import math

import torch
from torch import nn


class Rep3D(nn.Module):
    """o = MLP([feature at the centre, normalised centre position, log box extents]) with a learned log sigma^2.

    The MLP predicts the centre's ray (x/z, y/z) and log depth rather than x, y, z: the ray is an
    affine function of the image position and log depth is nearly affine in the log of the box's
    size (pinhole projection), so the last linear layer can express both, and the network learns
    the object's size prior instead of a division. The normalised (u, v) gives the position that a
    translation-equivariant feature lacks; the box extents are the detector's own (detached), so
    training and inference see the same input.
    """

    def __init__(self, cin: int, hidden: int, feat_dim: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(cin + 6, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                 nn.ReLU(inplace=True), nn.Linear(hidden, 4))
        nn.init.zeros_(self.mlp[-1].weight)
        with torch.no_grad():
            self.mlp[-1].bias.copy_(torch.tensor([0.0, 0.0, math.log(20.0), 0.0]))
        self.encoder = nn.Linear(3, feat_dim)

    def forward(self, feat: torch.Tensor, uv: torch.Tensor,
                log_extent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """feat (..., C), uv (..., 2) in 0..1, log l,t,r,b (..., 4) -> centre (..., 3) in metres, log sigma^2 (...)."""
        out = self.mlp(torch.cat([feat, uv, log_extent.detach()], -1))
        depth = out[..., 2:3].float().clamp(-3.0, 6.0).exp()
        return torch.cat([out[..., :2] * depth, depth], -1), out[..., 3]

    def encode(self, centers: torch.Tensor) -> torch.Tensor:
        return self.encoder(centers)
