"""A real API server for the page tests: a fresh PostgreSQL database, local storage, the embedded job
runner, uvicorn on a free port, two teams; plus a tiny KITTI clip to upload."""

from __future__ import annotations

import io
import os
import secrets
import socket
import tempfile
import threading
import time
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import httpx2
import numpy as np
import pytest

from model.formats.kitti import KittiObject, format_label, write_calib, write_poses

WIDTH, HEIGHT, FRAMES = 320, 192, 8
CAMERA_STEP = 0.5  # metres forward per frame; object locations are written relative to the moving camera
P2 = np.array([[250.0, 0.0, 160.0, 0.0], [0.0, 250.0, 96.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
# (track id, class, box at frame 0, 3D bottom centre in the first camera frame, metres moved right per frame)
OBJECTS = [(3, "Car", (40, 80, 120, 150), (-2.0, 1.5, 12.0), 0.6), (7, "Pedestrian", (210, 60, 240, 150), (3.0, 1.6, 9.0), 0.0)]


@dataclass
class Service:
    url: str
    key: str  # team "alpha"
    other_key: str  # team "beta": must see nothing of alpha's


def api(service: Service, key: str | None = None) -> httpx2.Client:
    return httpx2.Client(base_url=service.url, headers={"Authorization": f"Bearer {key or service.key}"}, timeout=60)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def kitti_zip(frames: int = FRAMES) -> bytes:
    """A one-sequence KITTI tracking zip: images with the objects painted in, calib, poses, labels."""
    out = io.BytesIO()
    labels: list[KittiObject] = []
    with zipfile.ZipFile(out, "w") as z:
        for f in range(frames):
            image = np.full((HEIGHT, WIDTH, 3), (70 + 5 * f, 60, 50), np.uint8)
            cv2.rectangle(image, (0, 150), (WIDTH, HEIGHT), (90, 90, 90), -1)
            for tid, cls, (x1, y1, x2, y2), (x, y, z_), step in OBJECTS:
                shift = round(step * 10 * f)
                box = (x1 + shift, y1, x2 + shift, y2)
                cv2.rectangle(image, box[:2], box[2:], (30, 140, 200) if cls == "Car" else (200, 200, 60), -1)
                labels.append(KittiObject(f, tid, cls, tuple(float(v) for v in box), dims=(1.5, 1.6, 3.9),
                                          location=(x + step * f, y, z_ - CAMERA_STEP * f), rotation_y=0.0))
            ok, png = cv2.imencode(".png", image)
            assert ok
            z.writestr(f"image_02/0000/{f:06d}.png", png.tobytes())
        with tempfile.TemporaryDirectory() as tmp:
            write_calib(Path(tmp) / "calib.txt", P2)
            poses = np.tile(np.eye(4), (frames, 1, 1))
            poses[:, 2, 3] = np.arange(frames) * CAMERA_STEP  # the camera drives forward
            write_poses(Path(tmp) / "poses.txt", poses)
            z.write(Path(tmp) / "calib.txt", "calib/0000.txt")
            z.write(Path(tmp) / "poses.txt", "poses/0000.txt")
        z.writestr("label_02/0000.txt", "".join(format_label(o) + "\n" for o in labels))
    return out.getvalue()


@contextmanager
def running_service(pg_url: str, data_dir: Path) -> Iterator[Service]:
    """The API (with its embedded job runner) served by uvicorn in a thread, on `pg_url`."""
    import uvicorn

    from server.app import create_app
    from server.auth import create_team
    from server.config import get_settings
    from server.db.session import session_scope
    from server.storage import get_storage
    from server.viewer import get_viewer_pool

    with pytest.MonkeyPatch.context() as env:
        for key in [k for k in os.environ if k.startswith("P3D_") and k != "P3D_REQUIRE_SERVICES"]:
            env.delenv(key)
        env.setenv("P3D_DATABASE_URL", pg_url)
        env.setenv("P3D_DATA_DIR", str(data_dir))
        env.setenv("P3D_EMBEDDED_WORKERS", "2")
        get_settings.cache_clear()
        get_storage.cache_clear()
        with session_scope() as session:
            _, key = create_team(session, f"alpha-{secrets.token_hex(3)}")
            _, other_key = create_team(session, f"beta-{secrets.token_hex(3)}")
        port = _free_port()
        server = uvicorn.Server(uvicorn.Config(create_app(get_settings()), host="127.0.0.1", port=port,
                                               log_level="warning"))
        thread = threading.Thread(target=server.run, name="uvicorn-web-tests", daemon=True)
        thread.start()
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "the API server did not start"
            time.sleep(0.05)
        try:
            yield Service(f"http://127.0.0.1:{port}", key, other_key)
        finally:
            server.should_exit = True
            thread.join(timeout=30)
            get_viewer_pool().close_all()
            get_settings.cache_clear()
            get_storage.cache_clear()
