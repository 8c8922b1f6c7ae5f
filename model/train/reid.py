"""ReID stage: the appearance network learns from crops of annotated tracks with a batch-hard triplet loss."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from model.nets.config import NetConfig
from model.train.config import TrainConfig
from model.train.data import TrainClip, read_rgb


def batch_hard_triplet(embeddings: torch.Tensor, labels: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean over anchors of relu(farthest positive - nearest negative + margin) (Hermans et al. 2017)."""
    dist = torch.cdist(embeddings.float(), embeddings.float())
    same = labels[:, None] == labels[None, :]
    hardest_pos = (dist * same).max(1).values
    hardest_neg = dist.masked_fill(same, float("inf")).min(1).values
    return torch.relu(hardest_pos - hardest_neg + margin).mean()


class CropBank:
    """Crops of every track with at least two boxes, resized once to the ReID input size (uint8, RGB)."""

    def __init__(self, clips: list[TrainClip], cfg: TrainConfig, net: NetConfig):
        height, width = net.reid_size
        by_id: dict[tuple[int, int], list[tuple[int, tuple[float, float, float, float]]]] = {}
        for c, clip in enumerate(clips):
            for frame, boxes in clip.boxes.items():
                for b in boxes:
                    by_id.setdefault((c, b.track_id), []).append((frame, b.box))
        rng = np.random.default_rng(cfg.seed)
        chosen = []
        for key, items in by_id.items():
            if len(items) < 2:
                continue
            pick = rng.choice(len(items), min(len(items), cfg.reid_max_crops_per_track), replace=False)
            chosen.append((key[0], [items[i] for i in sorted(pick)]))
        wanted: dict[tuple[int, int], list[tuple[int, tuple[float, float, float, float]]]] = {}
        for identity, (c, items) in enumerate(chosen):
            for frame, box in items:
                wanted.setdefault((c, frame), []).append((identity, box))
        self.identities: list[list[np.ndarray]] = [[] for _ in chosen]
        for (c, frame), entries in sorted(wanted.items()):
            image = read_rgb(clips[c].image_paths[frame])
            for identity, box in entries:
                x1, y1, x2, y2 = (round(v) for v in box)
                crop = image[max(y1, 0):max(y2, y1 + 1), max(x1, 0):max(x2, x1 + 1)]
                if crop.size:
                    self.identities[identity].append(cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA))
        self.identities = [crops for crops in self.identities if len(crops) >= 2]
        if len(self.identities) < 2:
            raise ValueError("ReID training needs at least two annotated tracks with two boxes each")
        self.net = net

    def draw(self, rng: np.random.Generator, ids: int, per_id: int) -> list[tuple[int, int, bool]]:
        """A batch's (identity, crop, flipped): P identities x K crops (with replacement when a track has fewer).
        Drawn apart from the crops, so a resumed run can replay the draws of the steps it has done."""
        picks = []
        for identity in rng.choice(len(self.identities), min(ids, len(self.identities)), replace=False):
            pool = self.identities[identity]
            for i in rng.choice(len(pool), per_id, replace=len(pool) < per_id):
                picks.append((int(identity), int(i), bool(rng.random() < 0.5)))
        return picks

    def batch(self, picks: list[tuple[int, int, bool]]) -> tuple[torch.Tensor, torch.Tensor]:
        """The normalised crops of `draw`'s picks, and their identities."""
        crops = [self.identities[identity][i][:, ::-1] if flip else self.identities[identity][i]
                 for identity, i, flip in picks]
        x = torch.from_numpy(np.stack(crops).astype(np.float32) / 255.0).permute(0, 3, 1, 2)
        mean = torch.tensor(self.net.mean).view(1, 3, 1, 1)
        std = torch.tensor(self.net.std).view(1, 3, 1, 1)
        return (x - mean) / std, torch.tensor([identity for identity, _, _ in picks])

    def steps_per_epoch(self, ids: int) -> int:
        return max(1, len(self.identities) // ids)
