"""3DRL: the object's 3D centre from the backbone feature at its 2D centre and the camera, and the 3D feature built from it."""

from __future__ import annotations

import math

import torch
from torch import nn

CAR_HEIGHT = 1.5  # metres: the starting guess of the learned object height


class Rep3D(nn.Module):
    """centre = (ray of the 2D centre + learned offset) * depth, depth = f * learned height / box height.

    Geometry gives the two relations an MLP learns only roughly from a few hundred steps: the ray through
    the detected 2D centre (the intrinsics map a pixel to it exactly), and the pinhole depth at which an
    object of height H spans the box's h pixels, f H / h. The MLP corrects both: the offset from the box
    centre to the projection of the object's 3D centre, and log H (the class's size; a box that occlusion
    or the image edge cuts is smaller than the object). Its inputs are the feature, the position in the
    image (0..1, so truncation at an edge is visible), the ray, and the box extents over the focal length
    (angles: the same for a resized image or another camera), and it gives a log sigma^2 too.
    """

    def __init__(self, cin: int, hidden: int, feat_dim: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(cin + 8, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                 nn.ReLU(inplace=True), nn.Linear(hidden, 4))
        nn.init.zeros_(self.mlp[-1].weight)
        with torch.no_grad():
            self.mlp[-1].bias.copy_(torch.tensor([0.0, 0.0, math.log(CAR_HEIGHT), 0.0]))
        self.encoder = nn.Linear(3, feat_dim)

    def forward(self, feat: torch.Tensor, ray: torch.Tensor, position: torch.Tensor,
                log_extent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """feat (..., C); ray (..., 2) = ((u - cx) / fx, (v - cy) / fy) of the 2D centre; position (..., 2) in
        0..1 of the image; log_extent (..., 4) = log of l, t, r, b over the focal length -> centre (..., 3) in
        metres, log sigma^2 (...)."""
        log_extent = log_extent.detach()
        out = self.mlp(torch.cat([feat, position, ray, log_extent], -1))
        log_box_height = torch.logaddexp(log_extent[..., 1], log_extent[..., 3])
        depth = (out[..., 2] - log_box_height).float().clamp(-3.0, 6.0).exp()[..., None]
        return torch.cat([(ray + out[..., :2]).float() * depth, depth], -1), out[..., 3]

    def encode(self, centers: torch.Tensor) -> torch.Tensor:
        return self.encoder(centers)
