"""The network's configuration: every size and threshold in one dataclass, stored in each checkpoint."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import ClassVar


@dataclass
class NetConfig:
    classes: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")
    levels: tuple[int, ...] = (1, 1, 1, 2, 2, 1)
    channels: tuple[int, ...] = (16, 32, 64, 128, 256, 512)
    head_conv: int = 256
    with_3d: bool = True  # False: no 3DRL, the association sees appearance alone (with gnn_layers=0: the baseline)
    rep3d_hidden: int = 256
    feat3d_dim: int = 512
    reid_layers: tuple[int, ...] = (3, 4, 6, 3)  # ResNet-50; four 1s give a tiny basic-block ResNet
    reid_dim: int = 512
    reid_size: tuple[int, int] = (128, 128)  # crop height, width
    gnn_layers: int = 1  # 0: no GNN, the matching runs on the raw features
    gnn_hidden: int = 1024
    match_eps: float = 1.0
    match_cap: int = 1600  # n*m above this: linear assignment instead of the QP
    score_threshold: float = 0.3
    max_detections: int = 100
    nms_iou: float = 0.7
    # The camera assumed for an image without intrinsics: focal length over image width (KITTI's 721.5 / 1242);
    # training sets it to its clips' median, so an uncalibrated image gets the 3D scale the network learnt.
    focal_ratio: float = 0.581
    mean: tuple[float, float, float] = (0.408, 0.447, 0.470)
    std: tuple[float, float, float] = (0.289, 0.274, 0.278)

    stride: ClassVar[int] = 4  # the backbone's output stride: fixed by the architecture, not a setting

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @classmethod
    def preset(cls, name: str, **overrides: object) -> NetConfig:
        """`full` (the paper's DLA-34 and ResNet-50), `small` (narrow layers that a CPU trains in an hour)
        or `tiny` (a few channels per layer: tests and smoke runs), with some fields replaced."""
        if name not in NET_PRESETS:
            raise ValueError(f"unknown network preset {name!r} (known: {', '.join(NET_PRESETS)})")
        return cls(**{**NET_PRESETS[name], **overrides})  # type: ignore[arg-type]

    @classmethod
    def full(cls, **overrides: object) -> NetConfig:
        return cls.preset("full", **overrides)

    @classmethod
    def tiny(cls, **overrides: object) -> NetConfig:
        return cls.preset("tiny", **overrides)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> NetConfig:
        """Tolerates lists for tuples (JSON round trips); unknown keys are an error the caller reports."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise KeyError(", ".join(unknown))
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)  # type: ignore[arg-type]


NET_PRESETS: dict[str, dict[str, object]] = {
    "full": {},
    "small": {"levels": (1, 1, 1, 1, 1, 1), "channels": (8, 16, 32, 64, 128, 128), "head_conv": 32,
              "rep3d_hidden": 64, "feat3d_dim": 64, "reid_layers": (1, 1, 1, 1), "reid_dim": 64,
              "reid_size": (64, 64), "gnn_hidden": 128, "score_threshold": 0.1},
    "tiny": {"levels": (1, 1, 1, 1, 1, 1), "channels": (4, 8, 16, 16, 32, 32), "head_conv": 16,
             "rep3d_hidden": 16, "feat3d_dim": 16, "reid_layers": (1, 1, 1, 1), "reid_dim": 16,
             "reid_size": (32, 32), "gnn_hidden": 32, "score_threshold": 0.05},
}
