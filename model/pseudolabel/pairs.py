"""Stage 2: which image pairs to match: images whose frames are close in time (they overlap)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PairsConfig:
    window: int = 4  # match each frame with the next `window` frames (all cameras)
    # pairs of two different cameras only this many frames apart (0: the stereo pair of each frame);
    # None: `window`. Each extra camera multiplies the cross pairs, while temporal matches of each
    # camera and the stereo pair already link its points to the others.
    cross_camera_window: int | None = None


def main(frames: np.ndarray, config: PairsConfig | None = None, cameras: np.ndarray | None = None) -> np.ndarray:
    """(P, 2) image index pairs i < j with 0 <= frame_j - frame_i <= window (same-frame pairs join cameras)."""
    config = config or PairsConfig()
    frames = np.asarray(frames)
    i, j = np.triu_indices(len(frames), k=1)
    gap = np.abs(frames[j] - frames[i])
    keep = gap <= config.window
    if cameras is not None and config.cross_camera_window is not None:
        cameras = np.asarray(cameras)
        keep &= (cameras[i] == cameras[j]) | (gap <= config.cross_camera_window)
    return np.stack([i[keep], j[keep]], axis=1)
