"""What a synthetic clip looks like: one dataclass, plus named presets."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

KITTI_FOCAL = 721.5377  # KITTI image_02 focal length at 1242 px width
KITTI_WIDTH = 1242
STEREO_BASELINE = 0.54  # metres between KITTI's image_02 and image_03 cameras

# Camera name -> (image folder suffix, yaw in degrees (+ is right), offset in metres from the front camera).
CAMERAS = {
    "front": ("02", 0.0, (0.0, 0.0, 0.0)),
    "front_left": ("03", -50.0, (-0.4, 0.0, -0.2)),
    "front_right": ("04", 50.0, (0.4, 0.0, -0.2)),
    # KITTI's right colour camera: parallel to the front one, 0.54 m to its right (folder 03, P3 in calib).
    "stereo_right": ("03", 0.0, (STEREO_BASELINE, 0.0, 0.0)),
}


@dataclass(frozen=True)
class SynthConfig:
    """Scene, rig, rendering and output options of one synthetic clip.

    Defaults describe a KITTI-like urban drive; the world and ground truth depend on
    `seed` only, so the same config gives the same bytes.
    """

    seq: str = "0000"
    frames: int = 100
    width: int = 1242
    height: int = 375
    fps: float = 10.0
    seed: int = 0
    focal: float | None = None  # pixels; None scales KITTI's focal length to `width`
    cameras: tuple[str, ...] = ("front",)
    ego_speed: float = 8.0  # m/s
    camera_height: float = 1.65  # m above the road
    sway_deg: float = 0.6  # amplitude of the camera's yaw wobble; pitch and roll get half of it
    moving: int = 8  # moving cars
    parked: int = 14  # parked cars and vans
    pedestrians: int = 4
    same_look: float = 0.3  # fraction of cars sharing their look (size and texture) with another car
    min_visible_pixels: int = 30  # objects with fewer visible pixels get no label
    max_depth: float = 80.0  # m; farther objects get no label
    noise: float = 0.0  # std of Gaussian pixel noise (0..255 scale)
    blur: float = 0.0  # Gaussian blur sigma in pixels
    lighting: float = 0.0  # relative amplitude of a slow global brightness change
    write_mot: bool = True
    write_video: bool = True
    write_instances: bool = True

    def __post_init__(self) -> None:
        if self.frames < 1 or self.width < 32 or self.height < 16 or self.fps <= 0:
            raise ValueError("need frames >= 1, width >= 32, height >= 16 and fps > 0")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        repeated = len(set(self.cameras)) < len(self.cameras)
        if unknown or repeated or not self.cameras or self.cameras[0] != "front":
            raise ValueError(f"cameras must start with 'front' and be distinct ones of {', '.join(CAMERAS)}; "
                             f"got {self.cameras}")
        folders = [CAMERAS[c][0] for c in self.cameras]
        if len(set(folders)) < len(folders):
            raise ValueError(f"cameras {self.cameras} would share an image folder (front_left and stereo_right "
                             "both write image_03): pick one of them")
        if not 0.0 <= self.same_look <= 1.0:
            raise ValueError("same_look is a fraction in 0..1")
        amounts = ("moving", "parked", "pedestrians", "ego_speed", "sway_deg", "noise", "blur", "lighting")
        negative = [name for name in amounts if getattr(self, name) < 0]
        if negative or self.camera_height <= 0 or self.min_visible_pixels < 1 or self.max_depth <= 0:
            raise ValueError(f"need non-negative {', '.join(negative) or 'counts and amounts'}, "
                             "camera_height > 0, min_visible_pixels >= 1 and max_depth > 0")

    @property
    def focal_px(self) -> float:
        return self.focal if self.focal is not None else KITTI_FOCAL * self.width / KITTI_WIDTH

    @property
    def duration(self) -> float:
        return self.frames / self.fps


PRESETS: dict[str, SynthConfig] = {
    "kitti-like": SynthConfig(),
    "small": SynthConfig(frames=20, width=320, height=96, moving=6, parked=10, pedestrians=3,
                         min_visible_pixels=12),
    "surround": SynthConfig(cameras=("front", "front_left", "front_right")),
    "crowded": SynthConfig(moving=14, parked=20, pedestrians=10, same_look=0.5),
}


def preset(name: str, **overrides: object) -> SynthConfig:
    """A preset with some fields replaced; None values keep the preset's choice."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
    known = {f.name for f in fields(SynthConfig)}
    bad = set(overrides) - known
    if bad:
        raise ValueError(f"unknown option(s) {', '.join(sorted(bad))}")
    return replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})
