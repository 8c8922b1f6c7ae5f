"""Training configuration with the paper's defaults (Sec. 4 and appendix); every value can be overridden."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

STAGES = ("reid", "det", "3drl", "assoc")  # the paper's schedule, in order
# The association head alone (GNN and matching) on a trained, frozen detector and ReID: how the "+ GNN"
# ablation's network without 3D is made from the full one (model.train.synthetic).
EXTRA_STAGES = ("gnn",)
DETECTOR_STAGES = ("det", "3drl", "assoc")  # the stages whose loss includes the detection heads'


def _scalar(raw: str) -> object:
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


@dataclass
class TrainConfig:
    stages: tuple[str, ...] = STAGES
    epochs_reid: int = 20
    epochs_det: int = 40  # paper, KITTI: 40 + 20 + 5 (Waymo: 6 + 1 + 4)
    epochs_3drl: int = 20
    epochs_assoc: int = 5
    epochs_gnn: int = 5
    max_steps: int | None = None  # per stage; caps smoke runs and tests
    lr: float = 8e-5
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-5
    warmup_iters: int = 500
    batch_size: int = 8
    grad_clip: float = 5.0
    flip_p: float = 0.5
    resize_range: tuple[float, float] = (0.5, 1.5)  # KITTI's random resize; (1, 1) turns it off
    input_size: tuple[int, int] = (384, 1280)  # height, width: images are zero-padded (or cropped) to it
    w_heatmap: float = 1.0
    w_box: float = 1.0
    w_offset: float = 0.2
    w_depth: float = 0.1
    # The stages whose loss includes the depth head's, the 3DRL's starting depth (it learns from this loss
    # alone). Left out of "det", the detector trains as a network without 3D does.
    depth_stages: tuple[str, ...] = DETECTOR_STAGES
    w_3d: float = 1.0
    w_assoc: float = 0.5
    max_objects: int = 32  # per frame; the association QP has at most max_objects^2 variables
    pair_gap: int = 3  # association pairs are frames t and t+k, k in 1..pair_gap
    reid_lr: float = 3e-4
    reid_ids_per_batch: int = 8
    reid_crops_per_id: int = 4
    reid_margin: float = 0.3
    reid_max_crops_per_track: int = 16
    amp: bool = True  # mixed precision on CUDA; ignored on CPU
    device: str = "auto"
    num_workers: int = 0
    seed: int = 0
    checkpoint_every: int = 500  # steps
    net: str = "full"  # NetConfig preset: full | small | tiny

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES + EXTRA_STAGES]
        if unknown:
            raise ValueError(f"unknown training stage(s) {unknown}; stages are {', '.join(STAGES + EXTRA_STAGES)}")
        outside = [s for s in self.depth_stages if s not in DETECTOR_STAGES]
        if outside:
            raise ValueError(f"depth_stages {outside}: the depth loss belongs to the stages {', '.join(DETECTOR_STAGES)}")
        if self.batch_size < 1 or self.max_objects < 1 or self.pair_gap < 1:
            raise ValueError("batch_size, max_objects and pair_gap must be at least 1")
        if self.input_size[0] % 32 or self.input_size[1] % 32:
            raise ValueError(f"input_size {self.input_size} must be multiples of 32 (the backbone's stride)")
        from model.nets.config import NET_PRESETS

        if self.net not in NET_PRESETS:
            raise ValueError(f"net preset must be one of {', '.join(NET_PRESETS)}, got {self.net!r}")

    def epochs(self, stage: str) -> int:
        return getattr(self, f"epochs_{stage}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown training option(s): {', '.join(unknown)}")
        default = cls()
        values: dict[str, object] = {}
        for key, value in data.items():
            want = getattr(default, key)
            if isinstance(value, list):
                value = tuple(value)
            if isinstance(want, float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if isinstance(want, tuple) and isinstance(value, tuple) and want:
                kind = type(want[0])
                value = tuple(float(v) if kind is float and isinstance(v, int) else v for v in value)
                if not all(isinstance(v, kind) for v in value):
                    raise ValueError(f"training option {key}: expected {kind.__name__} values, got {value!r}")
            ok = (value is None or isinstance(value, int)) if key == "max_steps" else (
                isinstance(value, type(want)) and (isinstance(want, bool) or not isinstance(value, bool)))
            if not ok:
                raise ValueError(f"training option {key}: expected {type(want).__name__}, got {value!r}")
            values[key] = value
        return cls(**values)  # type: ignore[arg-type]

    def override(self, assignments: list[str]) -> TrainConfig:
        """A copy with `key=value` assignments applied (JSON values; `a,b` for pairs), e.g. `lr=1e-4`."""
        data = self.to_dict()
        for item in assignments:
            key, sep, raw = item.partition("=")
            if not sep or key not in data:
                raise ValueError(f"bad override {item!r}: expected key=value with key one of {', '.join(data)}")
            value = _scalar(raw)
            if isinstance(data[key], (tuple, list)) and not isinstance(value, list):
                value = [_scalar(v.strip()) for v in raw.split(",")]
            data[key] = value
        return TrainConfig.from_dict(data)

    @classmethod
    def tiny(cls, **overrides: object) -> TrainConfig:
        """Tests and smoke runs: the tiny network, 64x192 input, a few steps."""
        base: dict[str, object] = {"net": "tiny", "input_size": (64, 192), "batch_size": 2, "max_steps": 3,
                                   "warmup_iters": 1, "lr": 1e-3, "reid_lr": 1e-3, "max_objects": 8,
                                   "reid_ids_per_batch": 3, "reid_crops_per_id": 2, "resize_range": (1.0, 1.0)}
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]
