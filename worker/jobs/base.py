"""What a job body may ask of the runner, whichever runner (Celery worker or the embedded one) runs it."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
from sqlalchemy.orm import Session

if TYPE_CHECKING:
    from model.formats.kitti import KittiSequence
    from server.storage import Storage


class JobCancelled(Exception):
    """Raised by `JobContext.progress` once the job was cancelled; the runner records it, not as a failure."""


class JobFailed(Exception):
    """A failure the user can act on (bad parameters, unusable clip): its message is shown as the job's error."""


def stored_frames(storage: Storage, keys: list[str]) -> Iterator[np.ndarray]:
    """A clip's frames (BGR), decoded one at a time from their storage keys (`server.clips.frame_key`); a frame
    whose bytes are not an image fails the job, named."""
    import cv2

    for frame, key in enumerate(keys):
        image = cv2.imdecode(np.frombuffer(storage.get_bytes(key), np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise JobFailed(f"frame {frame} ({key}) cannot be decoded")
        yield image


class JobContext(Protocol):
    job_id: int
    team_id: int
    workdir: Path  # a private scratch folder, removed after the job

    @property
    def storage(self):  # server.storage.Storage
        ...

    def session(self) -> AbstractContextManager[Session]:
        """A DB session in a transaction: committed on leaving, rolled back on error."""
        ...

    def progress(self, fraction: float, stage: str) -> None:
        """Report progress (0..1) and the current stage; raises JobCancelled when the job was cancelled."""
        ...

    def materialize_clip(self, clip_id: int, dest: Path) -> Path:
        """Write a stored clip as a KITTI tracking folder (image_02, calib, poses, label_02 for sequence
        "0000") under `dest` and return the split root to pass to `model.formats.kitti.load_sequence`."""
        ...


def load_clip(ctx: JobContext, clip_id: int, require_images: bool = True,
              require_labels: bool = False) -> KittiSequence:
    """Materialise a stored clip and load it; a clip that does not load fails the job with the reason."""
    from model.formats.errors import FormatError
    from model.formats.kitti import load_sequence

    split = ctx.materialize_clip(clip_id, ctx.workdir / f"clip{clip_id}")
    try:
        return load_sequence(split, "0000", require_images=require_images, require_labels=require_labels)
    except FormatError as exc:
        raise JobFailed(f"clip {clip_id}: {exc}") from exc
