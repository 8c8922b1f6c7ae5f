"""P3DTrackModel: DLA-34 seg backbone, CenterNet heads, 3DRL, ReID and association, with a numpy `detect` API."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import batched_nms, roi_align

from model.nets.association import AssociationHead
from model.nets.config import NetConfig
from model.nets.dla import DLASeg
from model.nets.heads import CenterHeads
from model.nets.reid import ReIDNet
from model.nets.rep3d import Rep3D
from model.types import Detections


def gather(maps: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Values of maps (B,C,h,w) at flat indices (B,K) -> (B,K,C)."""
    b, c = maps.shape[:2]
    flat = maps.reshape(b, c, -1)
    return torch.gather(flat, 2, index[:, None, :].expand(b, c, index.shape[1])).transpose(1, 2)


def cell_points(index: torch.Tensor, width: int) -> torch.Tensor:
    """(column, row) (..., 2) as floats of flat indices into a feature map `width` cells wide."""
    return torch.stack([index % width, index // width], -1).float()


# The depth head's map is the log depth that a camera of this focal length (KITTI's, in pixels) would see: an
# object looks as large at depth z through focal length f as at z * DEPTH_FOCAL / f through this one, so a
# resized image or another camera gets the depth its own focal length implies.
DEPTH_FOCAL = 721.5


def head_log_depth(out: dict[str, torch.Tensor], index: torch.Tensor, focal_y: torch.Tensor) -> torch.Tensor:
    """log z (B,K), metres, of the depth head at flat feature-map indices (B,K), through cameras of vertical
    focal length focal_y (B,1) in input pixels."""
    return gather(out["depth"], index)[..., 0].float().clamp(max=8.0) + torch.log(focal_y.float() / DEPTH_FOCAL)


def ltrb_to_boxes(points: torch.Tensor, log_ltrb: torch.Tensor, stride: int) -> torch.Tensor:
    """Boxes (..., 4) in input pixels from centre points (..., 2) in pixels and log distances in cells."""
    d = log_ltrb.clamp(max=8.0).exp() * stride
    return torch.cat([points - d[..., :2], points + d[..., 2:]], -1)


class P3DTrackModel(nn.Module):
    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        self.backbone = DLASeg(config.levels, config.channels)
        c = self.backbone.out_channels
        self.heads = CenterHeads(c, config.head_conv, config.num_classes)
        # Built before the optional 3DRL, so that with or without 3D the ReID starts from the same weights
        # (drawn from the global RNG in this order): the baseline network then differs by the 3D alone.
        self.reid = ReIDNet(config.reid_layers, config.reid_dim)
        self.rep3d = Rep3D(c, config.rep3d_hidden, config.feat3d_dim) if config.with_3d else None
        dim = config.reid_dim + (config.feat3d_dim if config.with_3d else 0)
        self.association = AssociationHead(dim, config.gnn_hidden, config.gnn_layers, config.match_eps,
                                           config.match_cap)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def detector_parameters(self) -> int:
        """Parameters of everything but the separately trained ReID network (what the paper counts)."""
        return sum(p.numel() for name, p in self.named_parameters() if not name.startswith("reid."))

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """images (B,3,H,W) normalised, H and W multiples of 32 -> head maps and the shared feature 'feat'."""
        feat = self.backbone(images)
        out = self.heads(feat)
        out["feat"] = feat
        return out

    def centers_at(self, out: dict[str, torch.Tensor], index: torch.Tensor, points: torch.Tensor,
                   camera: torch.Tensor, extent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """3DRL at flat feature-map indices (B,K) of the forward's output, whose 2D centres are `points` (B,K,2);
        camera (B,4) = fx, fy, cx, cy and the image's extent (B,4) = x0, y0, x1, y1 on the input, all in input
        pixels -> centres (B,K,3) in the camera frame, log sigma^2 (B,K)."""
        assert self.rep3d is not None
        feat = out["feat"]
        camera, extent, points = camera[:, None].float(), extent[:, None].float(), points.float()
        focal = camera[..., :2]
        ray = (points - camera[..., 2:]) / focal
        position = (points - extent[..., :2]) / (extent[..., 2:] - extent[..., :2])
        log_extent = gather(out["ltrb"], index).float() + math.log(self.config.stride) - focal.log().repeat(1, 1, 2)
        return self.rep3d(gather(feat, index), *(x.to(feat.dtype) for x in (ray, position, log_extent)),
                          head_log_depth(out, index, camera[..., 1]))

    def image_geometry(self, K: np.ndarray | None, width: int, height: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`centers_at`'s camera and extent (1,4) of a (width x height) image on the input: the camera from its
        intrinsics K (3x3), or without them the camera the network was trained with (its focal length over
        the image width) looking through the image's centre."""
        if K is None:
            focal = self.config.focal_ratio * width
            camera = [focal, focal, width / 2, height / 2]
        else:
            K = np.asarray(K, np.float64)
            if K.shape != (3, 3) or not (K[0, 0] > 0 and K[1, 1] > 0):
                raise ValueError(f"intrinsics K must be a 3x3 matrix with positive focal lengths, got {K.tolist()}")
            camera = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        return (torch.tensor([camera], dtype=torch.float32, device=self.device),
                torch.tensor([[0.0, 0.0, width, height]], device=self.device))

    def normalise(self, images: torch.Tensor) -> torch.Tensor:
        """uint8-range (B,3,H,W) -> normalised float."""
        mean = torch.tensor(self.config.mean, device=images.device).view(1, 3, 1, 1)
        std = torch.tensor(self.config.std, device=images.device).view(1, 3, 1, 1)
        return (images.float() / 255.0 - mean) / std

    def crops(self, images: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
        """ReID crops (N,3,h,w) of rois (N,5) = (image index, x1, y1, x2, y2 pixels) from normalised images."""
        if len(rois) == 0:
            return images.new_zeros(0, 3, *self.config.reid_size)
        return roi_align(images, rois.to(images.dtype), self.config.reid_size, 1.0, 2, aligned=True)

    def embed(self, image: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """L2-normalised appearance of boxes (N,4) in one normalised image (3,H,W)."""
        rois = torch.cat([boxes.new_zeros(len(boxes), 1), boxes], 1)
        return F.normalize(self.reid(self.crops(image[None], rois)), dim=-1)

    def decode(self, out: dict[str, torch.Tensor], threshold: float) -> list[dict[str, torch.Tensor]]:
        """Peaks of the heatmap (3x3 max-pool NMS), top-K, then box NMS; one dict per image."""
        cfg = self.config
        heat = out["hm"].sigmoid()
        b, c, h, w = heat.shape
        peaks = heat * (F.max_pool2d(heat, 3, 1, 1) == heat)
        k = min(cfg.max_detections, c * h * w)
        scores, flat = peaks.reshape(b, -1).topk(k)
        classes, index = flat // (h * w), flat % (h * w)
        offset = gather(out["offset"], index)
        points = (cell_points(index, w) + offset) * cfg.stride
        boxes = ltrb_to_boxes(points, gather(out["ltrb"], index), cfg.stride)
        results = []
        for i in range(b):
            keep = scores[i] >= threshold
            keep_idx = keep.nonzero()[:, 0]
            nms = batched_nms(boxes[i, keep_idx].float(), scores[i, keep_idx].float(), classes[i, keep_idx],
                              cfg.nms_iou)
            sel = keep_idx[nms]
            results.append({"boxes": boxes[i, sel], "scores": scores[i, sel], "classes": classes[i, sel],
                            "index": index[i, sel], "points": points[i, sel]})
        return results

    @torch.no_grad()
    def detect(self, image: np.ndarray, threshold: float | None = None, K: np.ndarray | None = None) -> Detections:
        """One (H,W,3) uint8 RGB image, with its camera's intrinsics K (3x3) when known -> detections with 3D
        centres (in that camera's frame), appearance and 3D features."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"detect expects an (H, W, 3) uint8 RGB image, got {image.dtype} {image.shape}")
        height, width = image.shape[:2]
        camera, extent = self.image_geometry(K, width, height)
        was_training = self.training
        self.eval()
        x = self.normalise(torch.from_numpy(np.ascontiguousarray(image)).to(self.device).permute(2, 0, 1)[None])
        padded = F.pad(x, (0, -width % 32, 0, -height % 32))
        out = self(padded)
        det = self.decode(out, self.config.score_threshold if threshold is None else threshold)[0]
        boxes = det["boxes"].clone()
        boxes[:, 0::2] = boxes[:, 0::2].clamp(0, width)
        boxes[:, 1::2] = boxes[:, 1::2].clamp(0, height)
        centers = feat3d = error = None
        if self.rep3d is not None:
            c, logvar = self.centers_at(out, det["index"][None], det["points"][None], camera, extent)
            centers = c[0].cpu().numpy()
            feat3d = self.rep3d.encode(c[0]).cpu().numpy()
            error = logvar[0].exp().cpu().numpy()  # the uncertain-L1 loss makes sigma^2 the expected L1 error
        embeddings = self.embed(x[0], boxes).cpu().numpy()
        self.train(was_training)
        return Detections(boxes.cpu().numpy(), det["scores"].cpu().numpy(), det["classes"].cpu().numpy(),
                          centers, embeddings, feat3d, error)

