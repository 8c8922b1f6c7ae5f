"""Shared fixtures of the viewer tests: a tiny two-camera scene made of arrays, and a real API server
(one per test module: its P3D_* settings are undone after the module) holding a tiny KITTI clip."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from web_service import Service, api, kitti_zip, running_service

from model.viz import CameraView, SceneData, TrackTable

NUM_FRAMES = 8
# Every figure the evaluate job stores for a run's tracking (its table on the run page is that wide).
TRACKING_COLUMNS = ("HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr", "MOTA", "MOTP", "FP", "FN",
                    "IDSW", "MT", "ML", "Frag", "IDF1", "IDP", "IDR", "Rcll", "Prcn", "GT", "PT", "IDSW_reborn",
                    "IDSW_replaced", "IDSW_swapped", "IDSW_drifted", "IDSW_fresh")
FAR = np.array([4.0e5, 0.0, 5.5e6])  # UTM-like world coordinates: float32 would lose centimetres here


def _poses(offset_x: float) -> np.ndarray:
    poses = np.tile(np.eye(4), (NUM_FRAMES, 1, 1))
    poses[:, :3, 3] = FAR + np.array([offset_x, 0.0, 0.0]) + np.outer(np.arange(NUM_FRAMES), [0.0, 0.0, 1.0])
    return poses


def _image(_camera: str, frame: int) -> np.ndarray:
    return np.full((96, 128, 3), 20 + 10 * frame, np.uint8)


@pytest.fixture
def scene_data() -> SceneData:
    """Track 1: a car driving away (moving, boxes); track 2: a parked car (static); GT and pseudo labels."""
    K = np.array([[100.0, 0.0, 64.0], [0.0, 100.0, 48.0], [0.0, 0.0, 1.0]])
    pred, gt, pseudo = [], [], []
    for f in range(NUM_FRAMES):
        car = FAR + [2.0, 0.0, 6.0 + 2.0 * f]
        parked = FAR + [-3.0, 0.0, 9.0]
        pred.append({"frame": f, "track_id": 1, "cls": "Car", "score": 0.5 + 0.05 * f, "box": [10, 10, 40, 40], "world": car})
        if f >= 2:
            pred.append({"frame": f, "track_id": 2, "cls": "Car", "score": 0.8, "box": [70, 20, 90, 50], "world": parked})
        gt.append({"frame": f, "track_id": 11, "cls": "Car", "box": [11, 10, 41, 40], "world": car, "moving": True})
        pseudo.append({"frame": f, "track_id": 21, "world": parked + 0.1})
    rng = np.random.default_rng(0)
    points = FAR + rng.uniform(-10, 10, (500, 3))
    return SceneData(
        title="tiny", num_frames=NUM_FRAMES,
        cameras=[CameraView("image_02", K, (128, 96), _poses(0.0)), CameraView("image_03", K, (128, 96), _poses(0.5))],
        tracks={"pred": TrackTable.from_rows(pred), "gt": TrackTable.from_rows(gt),
                "pseudo": TrackTable.from_rows(pseudo)},
        points=points, point_colors=rng.integers(0, 255, (500, 3), dtype=np.uint8), frame_image=_image, fps=10.0)


@pytest.fixture(scope="module")
def service(pg_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    with running_service(pg_url, tmp_path_factory.mktemp("web-data")) as svc:
        yield svc


@pytest.fixture(scope="module")
def clip(service: Service) -> dict:
    """The KITTI clip "street" of team alpha: frames, camera, poses and two annotated tracks."""
    with api(service) as client:
        response = client.post("/v1/clips", files={"file": ("street.zip", kitti_zip(), "application/zip")},
                               data={"name": "street"})
    assert response.status_code == 201, response.text
    return response.json()


@pytest.fixture(scope="module")
def run(service: Service, clip: dict) -> dict:
    """Rows the tracker and pseudo-labelling jobs would write for `clip`: a finished pseudolabel job
    (labels of the parked pedestrian plus its SfM points) and a run whose boxes follow the car with
    camera-frame centres only (the last frame's box marked as filled in a gap), and metrics per sequence."""
    from io import BytesIO

    from plyfile import PlyData, PlyElement
    from web_service import CAMERA_STEP, OBJECTS

    from server.db.models import Clip, Job, PseudoLabel, TrackBox, TrackRun
    from server.db.session import session_scope
    from server.storage import get_storage

    rng = np.random.default_rng(1)
    with session_scope() as session:
        owner = session.get(Clip, clip["id"])
        job = Job(team_id=owner.team_id, kind="pseudolabel", state="succeeded", progress=1.0, stage="done",
                  params={"clip_id": clip["id"]}, clip_id=clip["id"])
        session.add(job)
        session.flush()
        (ped_id, _, _, (px, py, pz), _), (car_id, car_cls, car_box, (cx, cy, cz), step) = OBJECTS[1], OBJECTS[0]
        centre = np.array([px, py - 0.75, pz])
        session.add_all(PseudoLabel(clip_id=clip["id"], job_id=job.id, frame=f, track_id=ped_id,
                                    x=centre[0], y=centre[1], z=centre[2] - CAMERA_STEP * f,
                                    wx=centre[0], wy=centre[1], wz=centre[2], num_points=30)
                        for f in range(clip["num_frames"]))
        vertex = np.zeros(50, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                                     ("blue", "u1")])
        xyz = centre + rng.normal(0, 0.3, (50, 3))
        vertex["x"], vertex["y"], vertex["z"] = xyz.T
        vertex["red"] = 200
        buffer = BytesIO()
        PlyData([PlyElement.describe(vertex, "vertex")]).write(buffer)
        get_storage().put_bytes(f"pseudolabels/{job.id}/points.ply", buffer.getvalue())
        track_run = TrackRun(team_id=owner.team_id, clip_id=clip["id"], source="job", config={"tracker": "p3d"},
                             metrics={"protocol": "kitti",  # the shape the evaluate job stores
                                      "tracking": {**dict.fromkeys(TRACKING_COLUMNS, 0.5), "HOTA": 0.71,
                                                   "DetA": 0.7, "AssA": 0.72, "MOTA": 0.8, "IDF1": 0.77, "IDSW": 1},
                                      "depth": {part: {"delta1": d1, "abs_rel": rel, "rmse": 2.1, "count": 8}
                                                for part, d1, rel in (("all", 0.93, 0.08), ("static", 0.97, 0.05),
                                                                      ("moving", 0.9, 0.11))}})
        session.add(track_run)
        session.flush()
        x1, y1, x2, y2 = car_box
        session.add_all(TrackBox(run_id=track_run.id, frame=f, track_id=5, cls=car_cls, score=0.9 - 0.01 * f,
                                 x1=x1 + round(step * 10 * f), y1=y1, x2=x2 + round(step * 10 * f), y2=y2,
                                 cx=cx + step * f, cy=cy - 0.75, cz=cz - CAMERA_STEP * f,
                                 interpolated=f == clip["num_frames"] - 1)
                        for f in range(clip["num_frames"]))
        return {"id": track_run.id, "pseudo_job": job.id, "track_id": 5, "gt_track_id": car_id}
