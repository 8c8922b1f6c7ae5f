"""The labeller's input: images of one or several cameras, intrinsics, poses, 2D boxes with track ids."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.formats.errors import FormatError
from model.formats.kitti import KittiSequence, intrinsics_from_p2


@dataclass
class Box:
    track_id: int
    box: tuple[float, float, float, float]  # x1 y1 x2 y2 pixels
    cls: str = "Car"


@dataclass
class Clip:
    """One entry per image; several cameras share a frame index.

    Poses and labels live in the rig frame (KITTI's rectified reference camera); each camera
    sits at `rig_from_camera` in it (image_02 is a few centimetres right of the reference).
    """

    image_paths: list[Path]
    frames: np.ndarray  # (N,) frame index of each image
    cameras: np.ndarray  # (N,) camera index of each image
    intrinsics: list[np.ndarray]  # per camera, K (3x3)
    sizes: list[tuple[int, int]]  # per camera, (width, height)
    poses: np.ndarray | None  # (N,4,4) world_from_rig per image; None: estimate them (relative scale)
    boxes: list[list[Box]]  # per image
    rig_from_camera: list[np.ndarray]  # per camera, 4x4

    @property
    def num_images(self) -> int:
        return len(self.image_paths)

    def K_of(self, image: int) -> np.ndarray:
        return self.intrinsics[int(self.cameras[image])]

    def camera_poses(self, world_from_rig: np.ndarray) -> np.ndarray:
        """(N,4,4) world_from_camera of every image's own camera."""
        return world_from_rig @ np.stack([self.rig_from_camera[int(c)] for c in self.cameras])


def _rig_from_camera(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """K and rig_from_camera of a rectified KITTI camera, P = K [I | t]: the camera sits at -t in the rig."""
    K, offset = intrinsics_from_p2(p)
    rig_from_camera = np.eye(4)
    rig_from_camera[:3, 3] = -offset
    return K, rig_from_camera


def stereo_images(seq: KittiSequence) -> list[Path]:
    """image_03's frames when the sequence has them and its calib gives image_03 its own place (P3).

    A P3 equal to P2 describes no second camera (files written with P0..P3 = P2 as placeholders,
    e.g. a synthetic clip whose image_03 is a side camera), so it does not count.
    """
    p3 = seq.calib.get("P3")
    folder = seq.root / "image_03" / seq.name
    if p3 is None or np.allclose(p3, seq.p2) or not folder.is_dir():
        return []
    paths = sorted(p for p in folder.glob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if [p.name for p in paths] != [p.name for p in seq.image_paths]:
        raise FormatError(folder, f"image_03 holds {len(paths)} frames that do not match image_02's "
                          f"{len(seq.image_paths)} (same file names expected)")
    return paths


def from_kitti(seq: KittiSequence, use_poses: bool = True, stereo: bool = True) -> Clip:
    """A KITTI tracking sequence with its poses (if any) and image_02's label boxes.

    With `stereo` and an image_03 folder plus a P3 line (`stereo_images`), image_03 joins as a
    second camera without boxes: it adds observations (stereo and temporal matches) to the
    points that image_02's boxes select.
    """
    by_frame = seq.labels_by_frame()
    n = len(seq.image_paths)
    boxes = [[Box(o.track_id, o.bbox, o.type) for o in by_frame.get(f, []) if o.type != "DontCare"]
             for f in range(n)]
    K2, rig_from_02 = _rig_from_camera(seq.p2)
    right = stereo_images(seq) if stereo else []
    poses = seq.poses if use_poses else None
    if not right:
        return Clip(list(seq.image_paths), np.arange(n), np.zeros(n, np.int64), [K2], [seq.image_size],
                    poses, boxes, [rig_from_02])
    import cv2

    first = cv2.imread(str(right[0]), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise FormatError(right[0], "cannot be decoded as an image")
    K3, rig_from_03 = _rig_from_camera(seq.calib["P3"])
    frames = np.arange(n)
    return Clip(list(seq.image_paths) + right, np.r_[frames, frames], np.r_[np.zeros(n, np.int64), np.ones(n, np.int64)],
                [K2, K3], [seq.image_size, (int(first.shape[1]), int(first.shape[0]))],
                None if poses is None else np.concatenate([poses, poses]), boxes + [[] for _ in range(n)],
                [rig_from_02, rig_from_03])
