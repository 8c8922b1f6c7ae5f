"""All training losses in one module, so DistributedDataParallel sees one forward per step."""

from __future__ import annotations

import torch
from torch import nn
from torchvision.ops import generalized_box_iou_loss

from model.nets.association import object_features
from model.nets.model import P3DTrackModel, cell_points, gather, head_log_depth, ltrb_to_boxes
from model.train.config import TrainConfig


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss: negatives near a peak count less, by (1 - target)^4."""
    p = logits.float().sigmoid().clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * (1 - pos)).sum()
    return (pos_loss + neg_loss) / pos.sum().clamp(min=1.0)


def uncertain_l1(pred: torch.Tensor, target: torch.Tensor, logvar: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """|pred - target|_1 / sigma^2 + log sigma^2 over masked objects (mean); zero when nothing is masked in."""
    err = (pred.float() - target).abs()
    err = err.sum(-1) if err.dim() > logvar.dim() else err
    loss = err * torch.exp(-logvar.float()) + logvar.float()
    return (loss * mask).sum() / mask.sum().clamp(min=1)


def object_points(batch: dict[str, torch.Tensor], width: int, stride: int) -> torch.Tensor:
    """The objects' true 2D centres (B,K,2) in input pixels: their cells plus the offset targets."""
    return (cell_points(batch["ind"], width) + batch["offset"]) * stride


def matching_targets(track_t: torch.Tensor, track_d: torch.Tensor, mask_t: torch.Tensor,
                     mask_d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    valid = mask_t[:, :, None] & mask_d[:, None, :]
    return (track_t[:, :, None] == track_d[:, None, :]) & valid, valid


class P3DTrackLoss(nn.Module):
    """Loss of one stage: det (heatmap, box, offset, depth), 3drl (+ L3D), assoc (+ association BCE), gnn (the
    association BCE alone)."""

    def __init__(self, model: P3DTrackModel, cfg: TrainConfig):
        super().__init__()
        self.model = model
        self.cfg = cfg

    def forward(self, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        cfg, model = self.cfg, self.model
        if stage == "gnn":
            return self.gnn_stage(batch)
        stride = model.config.stride
        out = model(batch["image"])
        ind, mask = batch["ind"], batch["mask"].float()
        parts: dict[str, torch.Tensor] = {"heatmap": focal_loss(out["hm"], batch["hm"])}
        nobj = mask.sum().clamp(min=1)
        points = object_points(batch, out["hm"].shape[3], stride)
        pred_boxes = ltrb_to_boxes(points, gather(out["ltrb"], ind).float(), stride)
        giou = generalized_box_iou_loss(pred_boxes.reshape(-1, 4), batch["boxes"].reshape(-1, 4), reduction="none")
        parts["box"] = (giou.reshape(mask.shape) * mask).sum() / nobj
        parts["offset"] = ((gather(out["offset"], ind).float() - batch["offset"]).abs().sum(-1) * mask).sum() / nobj
        c3d_mask = batch["c3d_mask"].float()
        depth = head_log_depth(out, ind, batch["camera"][:, 1:2]).exp()
        parts["depth"] = uncertain_l1(depth, batch["c3d"][..., 2], gather(out["depth_logvar"], ind)[..., 0], c3d_mask)
        weights = {"heatmap": cfg.w_heatmap, "box": cfg.w_box, "offset": cfg.w_offset,
                   "depth": cfg.w_depth if stage in cfg.depth_stages else 0.0}
        centers = None
        if stage in ("3drl", "assoc") and model.rep3d is not None:
            centers, logvar = model.centers_at(out, ind, points, batch["camera"], batch["extent"])
            parts["3d"] = uncertain_l1(centers, batch["c3d"], logvar, c3d_mask)
            weights["3d"] = cfg.w_3d
        if stage == "assoc":
            parts["assoc"], parts["match_f1"] = self.association_loss(batch, centers)
            weights["assoc"] = cfg.w_assoc
        parts["total"] = sum(weights[k] * parts[k] for k in weights)
        return parts

    def gnn_stage(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The association loss alone, on the frozen network's 3D centres when it has a 3DRL; a network
        without one never runs its backbone here (the ReID crops come from the images)."""
        centers = None
        if self.model.rep3d is not None:
            with torch.no_grad():
                out = self.model(batch["image"])
                points = object_points(batch, out["hm"].shape[3], self.model.config.stride)
                centers = self.model.centers_at(out, batch["ind"], points, batch["camera"], batch["extent"])[0]
        assoc, f1 = self.association_loss(batch, centers)
        return {"assoc": assoc, "match_f1": f1, "total": self.cfg.w_assoc * assoc}

    def association_loss(self, batch: dict[str, torch.Tensor],
                         centers: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """BCE between the QP's soft assignment of frame t's objects to frame t+k's and the true matching,
        and (logged only) the F1 score of the assignment thresholded at 0.5."""
        model = self.model
        mask = batch["mask"]
        k = max(int(mask.sum(1).max()), 1)
        rows = mask.nonzero()
        rois = torch.cat([rows[:, :1].to(batch["boxes"].dtype), batch["boxes"][rows[:, 0], rows[:, 1]]], 1)
        with torch.no_grad():  # the ReID network is trained apart and frozen
            model.reid.eval()
            appearance_rows = model.reid(model.crops(batch["image"], rois)).float()
        appearance = appearance_rows.new_zeros(mask.shape[0], mask.shape[1], appearance_rows.shape[1])
        appearance[rows[:, 0], rows[:, 1]] = appearance_rows
        feat3d = model.rep3d.encode(centers.float()) if centers is not None and model.rep3d is not None else None
        h = object_features(appearance, feat3d)[:, :k]
        m, track = mask[:, :k], batch["track"][:, :k]
        target, valid = matching_targets(track[0::2], track[1::2], m[0::2], m[1::2])
        x = model.association(h[0::2], h[1::2], valid)
        # written out: F.binary_cross_entropy refuses to run under CUDA autocast
        p, t = x.float().clamp(1e-6, 1 - 1e-6), target.float()
        bce = -(t * torch.log(p) + (1 - t) * torch.log(1 - p))
        with torch.no_grad():
            hit = (x > 0.5) & valid
            tp = (hit & target).sum()
            f1 = 2 * tp / (hit.sum() + target.sum()).clamp(min=1)
        return (bce * valid).sum() / valid.sum().clamp(min=1), f1.float()
