"""Uploads of every kind through the API (embedded default), their export, and separate annotation files."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import httpx2
import numpy as np
from fastapi.testclient import TestClient

from model.formats import kitti, mot


def _upload(client: TestClient, headers: dict, path: Path, **form: str) -> httpx2.Response:
    with open(path, "rb") as handle:
        return client.post("/v1/clips", headers=headers, files={"file": (path.name, handle)}, data=form)


def test_video_upload_decodes_every_frame(api_client: TestClient, auth_headers: dict, tiny_video, tmp_path: Path) -> None:
    response = _upload(api_client, auth_headers, tiny_video(tmp_path / "drive.mp4", frames=7, size=(64, 48)))
    assert response.status_code == 201, response.text
    clip = response.json()
    assert (clip["source_kind"], clip["num_frames"], clip["width"], clip["height"]) == ("video", 7, 64, 48)
    assert clip["status"] == "ready" and clip["meta"]["intrinsics_guessed"] is True
    frame = api_client.get(f"/v1/clips/{clip['id']}/frames/6", headers=auth_headers)
    assert frame.status_code == 200 and frame.content[:4] == b"\x89PNG"
    assert api_client.get(f"/v1/clips/{clip['id']}/frames/7", headers=auth_headers).status_code == 404


def test_kitti_zip_upload_and_export_round_trip(api_client: TestClient, auth_headers: dict, tiny_kitti, zip_dir,
                                                tmp_path: Path) -> None:
    archive = zip_dir(tiny_kitti(tmp_path / "kitti", frames=5), tmp_path / "seq.zip")
    response = _upload(api_client, auth_headers, archive)
    assert response.status_code == 201, response.text
    clip = response.json()
    assert clip["source_kind"] == "kitti" and clip["num_frames"] == 5 and clip["has_poses"]
    assert clip["num_annotations"] == 5 and clip["cameras"][0]["fx"] == 80.0

    labels = api_client.get(f"/v1/clips/{clip['id']}/annotations?format=kitti", headers=auth_headers).text
    (tmp_path / "exported.txt").write_text(labels)
    original = kitti.read_labels(tmp_path / "kitti/training/label_02/0000.txt")
    assert [(o.frame, o.bbox, o.location) for o in kitti.read_labels(tmp_path / "exported.txt")] == \
        [(o.frame, o.bbox, o.location) for o in original]
    poses_text = api_client.get(f"/v1/clips/{clip['id']}/poses", headers=auth_headers).text
    (tmp_path / "poses.txt").write_text(poses_text)
    assert np.allclose(kitti.read_poses(tmp_path / "poses.txt")[:, 2, 3], np.arange(5) * 0.5)

    exported = api_client.get(f"/v1/clips/{clip['id']}/export?format=kitti", headers=auth_headers)
    assert exported.status_code == 200
    (tmp_path / "export.zip").write_bytes(exported.content)
    again = _upload(api_client, auth_headers, tmp_path / "export.zip").json()
    assert (again["num_frames"], again["num_annotations"], again["has_poses"]) == (5, 5, True)
    assert again["cameras"][0]["projection"] == clip["cameras"][0]["projection"]


def test_mot_zip_upload_and_export(api_client: TestClient, auth_headers: dict, tiny_video, zip_dir,
                                   tmp_path: Path) -> None:
    import cv2

    seq = tmp_path / "MOT17-01" / "MOT17-01"
    (seq / "img1").mkdir(parents=True)
    (seq / "gt").mkdir()
    for f in range(1, 5):
        cv2.imwrite(str(seq / "img1" / f"{f:06d}.jpg"), np.full((40, 60, 3), 30 * f, np.uint8))
    mot.write_seqinfo(seq / "seqinfo.ini", "MOT17-01", 4, 60, 40, 25)
    rows = [mot.MotRow(f, 3, 5.0 + f, 6.0, 10.0, 20.0, 1.0, 1, 0.8) for f in range(1, 5)]
    mot.write_rows(seq / "gt" / "gt.txt", rows, "gt")
    response = _upload(api_client, auth_headers, zip_dir(tmp_path / "MOT17-01", tmp_path / "mot.zip"))
    assert response.status_code == 201, response.text
    clip = response.json()
    assert (clip["source_kind"], clip["num_frames"], clip["fps"], clip["meta"]["frame_ext"]) == ("mot", 4, 25.0, "jpg")
    annotations = api_client.get(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers).json()
    assert annotations[0]["frame"] == 0 and annotations[0]["x2"] == 16.0 and annotations[0]["cls"] == "Pedestrian"
    gt = api_client.get(f"/v1/clips/{clip['id']}/annotations?format=mot", headers=auth_headers).text
    (tmp_path / "gt.txt").write_text(gt)
    assert [(r.frame, r.track_id, r.box, r.cls) for r in mot.read_gt(tmp_path / "gt.txt")] == \
        [(r.frame, r.track_id, r.box, r.cls) for r in rows]
    exported = api_client.get(f"/v1/clips/{clip['id']}/export?format=mot", headers=auth_headers)
    archive = zipfile.ZipFile(io.BytesIO(exported.content))
    assert "MOT17-01/seqinfo.ini" in archive.namelist()
    assert sorted(n for n in archive.namelist() if "img1" in n) == [f"MOT17-01/img1/{f:06d}.jpg" for f in range(1, 5)]
    for f in range(1, 5):
        assert archive.read(f"MOT17-01/img1/{f:06d}.jpg") == (seq / "img1" / f"{f:06d}.jpg").read_bytes()


def test_cvat_mot_export_with_its_images_uploads_as_a_clip(api_client: TestClient, auth_headers: dict, zip_dir,
                                                           tmp_path: Path) -> None:
    """CVAT's "MOT 1.1" export: img1/, gt/gt.txt whose class ids are lines of gt/labels.txt, no seqinfo.ini."""
    import cv2

    task = tmp_path / "task"
    (task / "img1").mkdir(parents=True)
    (task / "gt").mkdir()
    for f in range(1, 4):
        cv2.imwrite(str(task / "img1" / f"frame_{f:06d}.png"), np.full((40, 60, 3), 30 * f, np.uint8))
    (task / "gt" / "labels.txt").write_text("pedestrian\ncar\n")
    (task / "gt" / "gt.txt").write_text("".join(f"{f},1,5,6,10,20,1,2,1\n{f},2,30,6,10,20,1,1,1\n" for f in range(1, 4)))
    response = _upload(api_client, auth_headers, zip_dir(task, tmp_path / "task.zip"))
    assert response.status_code == 201, response.text
    clip = response.json()
    assert (clip["name"], clip["source_kind"], clip["num_frames"], clip["fps"]) == ("task", "mot", 3, 10.0)
    annotations = api_client.get(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers).json()
    assert [(a["frame"], a["track_id"], a["cls"]) for a in annotations[:2]] == [(0, 1, "Car"), (0, 2, "Pedestrian")]
    back = api_client.get(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers, params={"format": "cvat"})
    with zipfile.ZipFile(io.BytesIO(back.content)) as archive:  # the labels as CVAT's zip, in our class names
        assert archive.read("gt/labels.txt") == b"Car\nPedestrian\n"
    put = api_client.put(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers, files={"file": ("t.zip", back.content)})
    assert put.status_code == 200 and put.json()["count"] == 6
    again = api_client.get(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers).json()
    assert [(a["frame"], a["track_id"], a["cls"], a["x1"]) for a in again] == [
        (a["frame"], a["track_id"], a["cls"], a["x1"]) for a in annotations]


def test_images_zip_in_natural_order(api_client: TestClient, auth_headers: dict, tmp_path: Path) -> None:
    import cv2

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for i in (10, 2, 1):
            _, png = cv2.imencode(".png", np.full((30, 40, 3), i * 10, np.uint8))
            archive.writestr(f"shots/img{i}.png", png.tobytes())
    response = api_client.post("/v1/clips", headers=auth_headers, files={"file": ("shots.zip", buffer.getvalue())})
    assert response.status_code == 201, response.text
    clip = response.json()
    assert (clip["source_kind"], clip["num_frames"]) == ("images", 3)
    last = api_client.get(f"/v1/clips/{clip['id']}/frames/2", headers=auth_headers).content
    assert cv2.imdecode(np.frombuffer(last, np.uint8), cv2.IMREAD_COLOR).mean() == 100


def test_separate_annotations_and_calibration(api_client: TestClient, auth_headers: dict, tiny_video, tiny_kitti,
                                              tmp_path: Path) -> None:
    clip = _upload(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=5, size=(96, 64))).json()
    base = f"/v1/clips/{clip['id']}"
    split = tiny_kitti(tmp_path / "k", frames=5) / "training"
    with open(split / "label_02/0000.txt", "rb") as labels:
        response = api_client.put(f"{base}/annotations", headers=auth_headers, files={"file": ("0000.txt", labels)})
    assert response.json() == {"clip_id": clip["id"], "count": 5}
    items = [{"frame": 1, "track_id": 4, "cls": "Pedestrian", "x1": 1, "y1": 2, "x2": 10, "y2": 30}]
    response = api_client.put(f"{base}/annotations", headers=auth_headers,
                              files={"file": ("ann.json", json.dumps(items).encode())})
    assert response.json()["count"] == 1
    assert api_client.get(f"{base}/annotations", headers=auth_headers).json()[0]["track_id"] == 4

    with open(split / "calib/0000.txt", "rb") as calib, open(split / "poses/0000.txt", "rb") as poses:
        response = api_client.put(f"{base}/calibration", headers=auth_headers,
                                  files={"calib": ("0000.txt", calib), "motion": ("poses.txt", poses)})
    assert response.status_code == 200, response.text
    assert response.json()["count"] == 5
    updated = api_client.get(base, headers=auth_headers).json()
    assert updated["cameras"][0]["fx"] == 80.0 and updated["has_poses"] and not updated["meta"]["intrinsics_guessed"]
    (tmp_path / "calib.txt").write_text(api_client.get(f"{base}/calibration", headers=auth_headers).text)
    assert kitti.read_calib(tmp_path / "calib.txt")["P2"][0, 0] == 80.0


def test_delete_clip_removes_rows_and_frames(api_client: TestClient, auth_headers: dict, tiny_video,
                                             embedded_env, tmp_path: Path) -> None:
    clip = _upload(api_client, auth_headers, tiny_video(tmp_path / "v.mp4")).json()
    frames_dir = embedded_env.resolved_storage_dir / "clips" / str(clip["id"])
    assert len(list(frames_dir.rglob("*.png"))) == 6
    assert api_client.delete(f"/v1/clips/{clip['id']}", headers=auth_headers).status_code == 204
    assert api_client.get(f"/v1/clips/{clip['id']}", headers=auth_headers).status_code == 404
    assert not frames_dir.exists()


def test_clips_are_found_by_name(api_client: TestClient, auth_headers: dict, tiny_video, tmp_path: Path) -> None:
    video = tiny_video(tmp_path / "v.mp4", frames=2, size=(32, 24))
    ids = {name: _upload(api_client, auth_headers, video, name=name).json()["id"] for name in ("QSearch_A", "qsearch%B")}

    def found(q: str) -> list[int]:
        response = api_client.get("/v1/clips", headers=auth_headers, params={"q": q})
        assert response.status_code == 200, response.text
        return [c["id"] for c in response.json()]

    assert found("QSEARCH") == [ids["qsearch%B"], ids["QSearch_A"]]  # any case, newest first
    assert found("h_") == [ids["QSearch_A"]] and found("h%") == [ids["qsearch%B"]]  # LIKE's wildcards are literal
    assert found("qsearch-none") == []
    narrowed = api_client.get("/v1/clips", headers=auth_headers, params={"q": "qsearch", "limit": 1})
    assert len(narrowed.json()) == 1 and narrowed.headers["x-total-count"] == "2"  # what the search leaves, all pages
    named = api_client.get("/v1/clips", headers=auth_headers, params={"clip_id": [ids["QSearch_A"], 10**9]})
    assert [c["id"] for c in named.json()] == [ids["QSearch_A"]]  # only those named, of the team's
