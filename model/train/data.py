"""Training data: clips (images, intrinsics, 2D tracks, 3D pseudo labels) and the augmented, padded targets.

A clip comes from a KITTI-layout folder plus a pseudo-label file (`frame track_id x y z`, camera
frame), or from the service's database through the `train` job, which writes the same two things.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from model.formats.errors import FormatError
from model.formats.kitti import load_sequence
from model.formats.pseudolabels import read_pseudo_labels
from model.nets.config import NetConfig
from model.train.config import TrainConfig


@dataclass
class Box:
    track_id: int
    cls: int
    box: tuple[float, float, float, float]


@dataclass
class TrainClip:
    name: str
    image_paths: list[Path]
    K: np.ndarray  # 3x3 of image_02
    image_size: tuple[int, int]  # width, height (every frame of a clip has the same size)
    boxes: dict[int, list[Box]]  # frame -> annotated objects of the network's classes
    pseudo: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)  # (frame, track_id) -> xyz camera

    @property
    def num_frames(self) -> int:
        return len(self.image_paths)


def clip_from_kitti(root: str | Path, seq: str, classes: tuple[str, ...],
                    pseudo_labels: str | Path | None = None) -> TrainClip:
    seq_data = load_sequence(root, seq, require_images=True, require_labels=True)
    boxes: dict[int, list[Box]] = {}
    for obj in seq_data.labels:
        if obj.type in classes:
            boxes.setdefault(obj.frame, []).append(Box(obj.track_id, classes.index(obj.type), obj.bbox))
    pseudo = read_pseudo_labels(pseudo_labels, seq_data.num_frames) if pseudo_labels is not None else {}
    return TrainClip(f"{Path(root).name}/{seq}", seq_data.image_paths, seq_data.K, seq_data.image_size, boxes, pseudo)


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FormatError(path, "cannot be decoded as an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


@dataclass
class Augment:
    """One draw of the augmentation, shared by both frames of an association pair."""

    scale: float
    flip: bool
    offset: tuple[int, int]  # where the resized image's top-left corner lands on the canvas (x, y)


def draw_augment(rng: np.random.Generator, cfg: TrainConfig, image_size: tuple[int, int]) -> Augment:
    width, height = image_size
    scale = float(rng.uniform(*cfg.resize_range))
    w, h = round(width * scale), round(height * scale)
    canvas_h, canvas_w = cfg.input_size
    ox = int(rng.integers(min(0, canvas_w - w), max(0, canvas_w - w) + 1))
    oy = int(rng.integers(min(0, canvas_h - h), max(0, canvas_h - h) + 1))
    return Augment(scale, bool(rng.random() < cfg.flip_p), (ox, oy))


def _gaussian(heat: np.ndarray, cx: int, cy: int, sx: float, sy: float) -> None:
    """Elliptic Gaussian peak of 1 at (cx, cy), sized with the box; keeps the max where peaks overlap."""
    h, w = heat.shape
    rx, ry = int(3 * sx), int(3 * sy)
    x0, x1, y0, y1 = max(0, cx - rx), min(w, cx + rx + 1), max(0, cy - ry), min(h, cy + ry + 1)
    xs = np.arange(x0, x1) - cx
    ys = np.arange(y0, y1) - cy
    g = np.exp(-(xs[None, :] ** 2) / (2 * sx * sx) - (ys[:, None] ** 2) / (2 * sy * sy))
    np.maximum(heat[y0:y1, x0:x1], g, out=heat[y0:y1, x0:x1])


def frame_targets(clip: TrainClip, frame: int, aug: Augment, cfg: TrainConfig,
                  net: NetConfig) -> dict[str, torch.Tensor]:
    """The augmented image on its zero-padded canvas and the padded per-object targets of one frame."""
    image = read_rgb(clip.image_paths[frame])
    height, width = image.shape[:2]
    canvas_h, canvas_w = cfg.input_size
    w, h = round(width * aug.scale), round(height * aug.scale)
    resized = cv2.resize(image, (w, h), interpolation=cv2.INTER_LINEAR)
    if aug.flip:
        resized = resized[:, ::-1]
    mean, std = np.array(net.mean, np.float32), np.array(net.std, np.float32)
    normalised = (resized.astype(np.float32) / 255.0 - mean) / std
    canvas = np.zeros((canvas_h, canvas_w, 3), np.float32)
    ox, oy = aug.offset
    sx0, sy0 = max(0, -ox), max(0, -oy)
    dx0, dy0 = max(0, ox), max(0, oy)
    cw, ch = min(w - sx0, canvas_w - dx0), min(h - sy0, canvas_h - dy0)
    canvas[dy0:dy0 + ch, dx0:dx0 + cw] = normalised[sy0:sy0 + ch, sx0:sx0 + cw]

    stride = net.stride
    fh, fw = canvas_h // stride, canvas_w // stride
    k = cfg.max_objects
    heat = np.zeros((net.num_classes, fh, fw), np.float32)
    t = {"ind": np.zeros(k, np.int64), "mask": np.zeros(k, bool), "cls": np.zeros(k, np.int64),
         "ltrb": np.zeros((k, 4), np.float32), "offset": np.zeros((k, 2), np.float32),
         "boxes": np.zeros((k, 4), np.float32), "track": np.full(k, -1, np.int64),
         "c3d": np.zeros((k, 3), np.float32), "c3d_mask": np.zeros(k, bool)}
    fx, cx = clip.K[0, 0], clip.K[0, 2]
    n = 0
    for obj in clip.boxes.get(frame, []):
        x1, y1, x2, y2 = (v * aug.scale for v in obj.box)
        if aug.flip:  # pixel-index mirror u -> w - 1 - u, the same as the 3D target's below
            x1, x2 = w - 1 - x2, w - 1 - x1
        x1, x2, y1, y2 = x1 + ox, x2 + ox, y1 + oy, y2 + oy
        x1, y1, x2, y2 = max(x1, 0.0), max(y1, 0.0), min(x2, canvas_w - 1.0), min(y2, canvas_h - 1.0)
        if x2 - x1 < 2 or y2 - y1 < 2 or n >= k:
            continue
        ctr = np.array([(x1 + x2) / 2, (y1 + y2) / 2]) / stride
        ci = np.minimum(ctr.astype(np.int64), [fw - 1, fh - 1])
        _gaussian(heat[obj.cls], int(ci[0]), int(ci[1]), max(0.54 * (x2 - x1) / stride / 6, 0.5),
                  max(0.54 * (y2 - y1) / stride / 6, 0.5))
        t["ind"][n] = ci[1] * fw + ci[0]
        t["mask"][n] = True
        t["cls"][n] = obj.cls
        t["offset"][n] = ctr - ci
        px, py = ctr * stride
        t["ltrb"][n] = np.log(np.maximum([px - x1, py - y1, x2 - px, y2 - py], 0.5) / stride)
        t["boxes"][n] = (x1, y1, x2, y2)
        t["track"][n] = obj.track_id
        xyz = clip.pseudo.get((frame, obj.track_id))
        if xyz is not None:
            xyz = xyz.copy()
            if aug.flip:  # u' = width - 1 - u at the original scale
                xyz[0] = xyz[2] * (width - 1 - 2 * cx) / fx - xyz[0]
            t["c3d"][n] = xyz
            t["c3d_mask"][n] = True
        n += 1
    out = {key: torch.from_numpy(v) for key, v in t.items()}
    # where the 3DRL's geometry comes from: the camera of the canvas (K scaled and shifted with the image; a
    # flip keeps K, as the flipped 3D targets above project through it) and the image's extent on it
    out["camera"] = torch.tensor([clip.K[0, 0] * aug.scale, clip.K[1, 1] * aug.scale, cx * aug.scale + ox,
                                  clip.K[1, 2] * aug.scale + oy], dtype=torch.float32)
    out["extent"] = torch.tensor([ox, oy, ox + w, oy + h], dtype=torch.float32)
    out["image"] = torch.from_numpy(canvas).permute(2, 0, 1).contiguous()
    out["hm"] = torch.from_numpy(heat)
    return out


class FrameDataset(Dataset):
    """Single frames (detection and 3DRL stages) or frame pairs t, t+k (association stage)."""

    def __init__(self, clips: list[TrainClip], cfg: TrainConfig, net: NetConfig, pairs: bool, epoch_seed: int = 0):
        self.clips, self.cfg, self.net, self.pairs = clips, cfg, net, pairs
        self.items = [(c, f) for c, clip in enumerate(clips) for f in range(clip.num_frames - (1 if pairs else 0))]
        if not self.items:
            raise ValueError("no training frames: " + ("association needs clips of at least 2 frames" if pairs
                                                         else "the clips have no images"))
        if not any(clip.boxes for clip in clips):
            raise ValueError(f"no annotated objects of the network's classes ({', '.join(net.classes)}) in "
                             f"{', '.join(c.name for c in clips)}")
        self.epoch_seed = epoch_seed

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> list[dict[str, torch.Tensor]]:
        c, frame = self.items[index]
        clip = self.clips[c]
        rng = np.random.default_rng([self.cfg.seed, self.epoch_seed, index])
        aug = draw_augment(rng, self.cfg, clip.image_size)
        frames = [frame]
        if self.pairs:
            frames.append(min(clip.num_frames - 1, frame + int(rng.integers(1, self.cfg.pair_gap + 1))))
        return [frame_targets(clip, f, aug, self.cfg, self.net) for f in frames]


def collate(samples: list[list[dict[str, torch.Tensor]]]) -> dict[str, torch.Tensor]:
    """Frames stacked in order: pair i is rows 2i and 2i+1."""
    frames = [f for sample in samples for f in sample]
    return {key: torch.stack([f[key] for f in frames]) for key in frames[0]}
