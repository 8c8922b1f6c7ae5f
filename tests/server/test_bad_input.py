"""Every kind of bad input gets a 4xx naming file, line and field, and loses nothing already stored."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from server.config import Settings
from server.db.models import Annotation, Clip
from server.db.session import session_scope

GOOD_LINE = "0 1 Car 0 0 -10 10 20 30 40 1.5 1.6 3.9 0.5 1.6 12 0.1"


def _post(client: TestClient, headers: dict, name: str, data: bytes, **form: str) -> dict:
    response = client.post("/v1/clips", headers=headers, files={"file": (name, data)}, data=form)
    assert 400 <= response.status_code < 500, response.text
    return {"status": response.status_code, **response.json()["detail"]}


def _stored(settings: Settings) -> tuple[int, int, list[Path]]:
    with session_scope() as session:
        clips = session.scalar(select(func.count()).select_from(Clip)) or 0
        annotations = session.scalar(select(func.count()).select_from(Annotation)) or 0
    storage = settings.resolved_storage_dir
    return clips, annotations, sorted(p for p in storage.rglob("*") if p.is_file()) if storage.exists() else []


@pytest.fixture
def kitti_zip(tiny_kitti: Callable[..., Path], zip_dir: Callable, tmp_path: Path) -> Callable[..., bytes]:
    """A zipped tiny KITTI sequence with one file replaced: `kitti_zip(label_02="...")`."""
    def make(**replace: str) -> bytes:
        root = tiny_kitti(tmp_path / f"k{len(list(tmp_path.iterdir()))}", frames=5)
        for sub, text in replace.items():
            (root / "training" / sub / "0000.txt").write_text(text)
        return zip_dir(root, tmp_path / f"z{len(list(tmp_path.iterdir()))}.zip").read_bytes()
    return make


@pytest.mark.parametrize(("label_text", "line", "field", "words"), [
    (GOOD_LINE + "\n0 1 Car 0 0\n", 2, None, "columns"),
    (GOOD_LINE.replace("Car", "Spaceship"), 1, "type", "unknown class"),
    (GOOD_LINE.replace("10 20 30 40", "10 20 300 40"), 1, "x1", "outside the 96x64 image"),
    (GOOD_LINE + "\n" + GOOD_LINE.replace("0 1 Car", "9 1 Car", 1), 2, "frame", "outside the clip"),
    (GOOD_LINE.replace(" 20 30", " twenty 30"), 1, "y1", "expected a number"),
])
def test_bad_kitti_labels_name_line_and_field(api_client: TestClient, auth_headers: dict, embedded_env: Settings,
                                              kitti_zip: Callable[..., bytes], label_text: str, line: int,
                                              field: str | None, words: str) -> None:
    before = _stored(embedded_env)
    detail = _post(api_client, auth_headers, "seq.zip", kitti_zip(label_02=label_text))
    assert (detail["status"], detail["file"], detail["line"], detail["field"]) == (422, "0000.txt", line, field)
    assert words in detail["message"]
    assert _stored(embedded_env) == before


def test_wrong_calib_shape(api_client: TestClient, auth_headers: dict, embedded_env: Settings,
                           kitti_zip: Callable[..., bytes]) -> None:
    detail = _post(api_client, auth_headers, "seq.zip", kitti_zip(calib="P2: 1 0 0 0 0 1 0 0 0 0 1\n"))
    assert (detail["file"], detail["line"], detail["field"]) == ("0000.txt", 1, "P2")
    assert "3x4" in detail["message"]
    assert _stored(embedded_env)[0] == 0


def test_poses_of_wrong_length(api_client: TestClient, auth_headers: dict, kitti_zip: Callable[..., bytes]) -> None:
    detail = _post(api_client, auth_headers, "seq.zip", kitti_zip(poses="1 0 0 0 0 1 0 0 0 0 1 0\n"))
    assert detail["file"] == "0000.txt" and "1 poses for a clip of 5 frames" in detail["message"]


def test_non_video_bytes_with_a_video_name(api_client: TestClient, auth_headers: dict, embedded_env: Settings) -> None:
    detail = _post(api_client, auth_headers, "holiday.mp4", b"this is a text file, not a video\n" * 50)
    assert (detail["status"], detail["file"], detail["field"]) == (422, "holiday.mp4", "file")
    assert _stored(embedded_env)[0] == 0


def test_corrupt_video(api_client: TestClient, auth_headers: dict, tiny_video: Callable[..., Path],
                       tmp_path: Path) -> None:
    data = tiny_video(tmp_path / "v.avi", frames=40, size=(64, 48)).read_bytes()
    truncated = data[: len(data) // 3]
    detail = _post(api_client, auth_headers, "broken.avi", truncated)
    assert (detail["file"], detail["field"]) == ("broken.avi", "file")
    assert "corrupt" in detail["message"] or "decode" in detail["message"]


def test_unknown_file_type(api_client: TestClient, auth_headers: dict) -> None:
    detail = _post(api_client, auth_headers, "notes.txt", b"hello")
    assert detail["file"] == "notes.txt" and "unsupported file type" in detail["message"]


def test_bad_annotation_files_keep_the_old_annotations(api_client: TestClient, auth_headers: dict,
                                                       kitti_zip: Callable[..., bytes]) -> None:
    clip = api_client.post("/v1/clips", headers=auth_headers, files={"file": ("s.zip", kitti_zip())}).json()
    url = f"/v1/clips/{clip['id']}/annotations"
    cases = [
        ("gt.txt", b"1,1,10,10,20,20,1,1,1\n2,1,10,10,20,20,1,99,1\n", "mot", 2, "cls"),
        ("gt.txt", b"1,1,10,10,20,20,1,1,1\n7,1,10,10,20,20,1,1,1\n", "mot", 2, "frame"),
        ("gt.txt", b"1,1,500,10,20,20,1,1,1\n", "mot", 1, "x"),
        ("a.json", (b'[{"frame": 0, "track_id": 1, "cls": "Car", "x1": 0, "y1": 0, "x2": 5, "y2": 5},\n'
                    b' {"frame": 0, "track_id": 1, "cls": "Car", "x1": 0, "y1": 0, "x2": 5}]'), "json", 2, "y2"),
        ("a.json", b'[\n\n {"frame": 0, "track_id": 1, "cls": "Ufo", "x1": 0, "y1": 0, "x2": 5, "y2": 5}]', "json", 3,
         "cls"),
        ("a.json", b'{"annotations": 5}', "json", 1, "annotations"),
        ("a.json", b'[{"frame": 0,\n "track_id": }]', "json", 2, None),
        ("0000.txt", GOOD_LINE.replace("0 1 Car", "5 1 Car", 1).encode(), "kitti", 1, "frame"),
    ]
    for name, data, fmt, line, field in cases:
        response = api_client.put(url, headers=auth_headers, files={"file": (name, data)}, data={"format": fmt})
        assert response.status_code == 422, (name, response.text)
        detail = response.json()["detail"]
        assert (detail["file"], detail["line"], detail["field"]) == (name, line, field), detail
    assert len(api_client.get(url, headers=auth_headers).json()) == 5


def test_bad_cvat_annotation_zips_keep_the_old_annotations(api_client: TestClient, auth_headers: dict,
                                                           kitti_zip: Callable[..., bytes]) -> None:
    clip = api_client.post("/v1/clips", headers=auth_headers, files={"file": ("s.zip", kitti_zip())}).json()
    url = f"/v1/clips/{clip['id']}/annotations"

    def cvat(gt: str, labels: str | None) -> bytes:
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as archive:
            archive.writestr("gt/gt.txt", gt)
            if labels is not None:
                archive.writestr("gt/labels.txt", labels)
        return out.getvalue()

    cases = [(cvat("1,1,10,10,20,20,1,1,1\n1,2,10,10,20,20,1,3,1\n", "car\npedestrian\n"), "gt.txt", 2, "cls"),
             (cvat("1,1,10,10,20,20,1,1,1\n", "car\nufo\n"), "labels.txt", 2, "name"),
             (cvat("1,1,10,10,20,20,1,1,1\n", "car\n\npedestrian\n"), "labels.txt", 2, "name")]
    for data, file, line, field in cases:
        response = api_client.put(url, headers=auth_headers, files={"file": ("task.zip", data)})
        assert response.status_code == 422, response.text
        detail = response.json()["detail"]
        assert (detail["file"], detail["line"], detail["field"]) == (file, line, field), detail
    empty = io.BytesIO()
    with zipfile.ZipFile(empty, "w") as archive:
        archive.writestr("notes.txt", "no tracks here")
    response = api_client.put(url, headers=auth_headers, files={"file": ("task.zip", empty.getvalue())})
    assert response.status_code == 422 and "holds no gt.txt" in response.text
    assert "the lines of labels.txt" in api_client.put(url, headers=auth_headers, files={"file": ("t.zip", cases[0][0])}).text
    assert len(api_client.get(url, headers=auth_headers).json()) == 5


def test_bad_calibration_upload_keeps_the_camera(api_client: TestClient, auth_headers: dict,
                                                 kitti_zip: Callable[..., bytes]) -> None:
    clip = api_client.post("/v1/clips", headers=auth_headers, files={"file": ("s.zip", kitti_zip())}).json()
    url = f"/v1/clips/{clip['id']}/calibration"
    response = api_client.put(url, headers=auth_headers, files={"calib": ("calib.txt", b"P2: 1 2 3\n")})
    assert response.status_code == 422 and response.json()["detail"]["field"] == "P2"
    oxts = b"49.0 8.4 112.0 0.0 0.0 0.0\n"  # one row for five frames
    response = api_client.put(url, headers=auth_headers, files={
        "calib": ("calib.txt", b"P2: 80 0 48 0 0 80 32 0 0 0 1 0\n"), "motion": ("oxts.txt", oxts)})
    assert response.status_code == 422 and response.json()["detail"]["file"] == "oxts.txt"
    assert api_client.get(f"/v1/clips/{clip['id']}", headers=auth_headers).json()["cameras"] == clip["cameras"]


def _zip(members: dict[str, bytes], compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def test_zip_path_traversal_is_refused(api_client: TestClient, auth_headers: dict, embedded_env: Settings,
                                       tmp_path: Path) -> None:
    for evil in ("../../escape.png", "/etc/escape.png", "a/../../escape.png"):
        detail = _post(api_client, auth_headers, "evil.zip", _zip({evil: b"x"}))
        assert (detail["file"], detail["field"]) == ("evil.zip", "path"), detail
    assert not list(tmp_path.parent.rglob("escape.png"))


def test_zip_symlink_is_refused(api_client: TestClient, auth_headers: dict) -> None:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        info = zipfile.ZipInfo("frames/link.png")
        info.external_attr = (0o120777 << 16)
        archive.writestr(info, "/etc/passwd")
    detail = _post(api_client, auth_headers, "links.zip", buffer.getvalue())
    assert "symbolic link" in detail["message"]


def test_zip_bomb_is_refused(api_client: TestClient, auth_headers: dict) -> None:
    detail = _post(api_client, auth_headers, "bomb.zip", _zip({"a.png": bytes(50 * 1024 * 1024)}))
    assert detail["status"] == 413 and "zip bomb" in detail["message"]


def test_not_a_zip(api_client: TestClient, auth_headers: dict) -> None:
    detail = _post(api_client, auth_headers, "frames.zip", b"PK\x03\x04 but not really")
    assert (detail["status"], detail["file"]) == (422, "frames.zip")


def test_configured_limits(api_client: TestClient, auth_headers: dict, configure: Callable[..., Settings],
                           embedded_env: Settings, tiny_video: Callable[..., Path], tmp_path: Path) -> None:
    video = tiny_video(tmp_path / "v.mp4", frames=6, size=(64, 48)).read_bytes()
    configure(max_frames=5)
    detail = _post(api_client, auth_headers, "v.mp4", video)
    assert (detail["status"], detail["field"]) == (413, "frames")
    configure(max_frames=100, max_width=32)
    detail = _post(api_client, auth_headers, "v.mp4", video)
    assert (detail["status"], detail["field"]) == (413, "resolution")
    configure(max_width=4096, max_upload_bytes=len(video) - 1)
    detail = _post(api_client, auth_headers, "v.mp4", video)
    assert detail["status"] == 413 and detail["file"] == "v.mp4"
    configure(max_upload_bytes=1000, max_zip_entries=3)
    detail = _post(api_client, auth_headers, "many.zip", _zip({f"{i}.png": b"" for i in range(4)}))
    assert detail["status"] == 413 and "4 members" in detail["message"]
    assert _stored(embedded_env)[0] == 0


def test_bad_frames_in_an_image_zip(api_client: TestClient, auth_headers: dict) -> None:
    import cv2
    import numpy as np

    def png(width: int, height: int) -> bytes:
        return cv2.imencode(".png", np.zeros((height, width, 3), np.uint8))[1].tobytes()

    detail = _post(api_client, auth_headers, "shots.zip", _zip({"a/1.png": png(8, 8), "a/2.png": b"\x89PNG broken"}))
    assert (detail["file"], detail["field"]) == ("2.png", "file") and "cannot be decoded" in detail["message"]
    detail = _post(api_client, auth_headers, "shots.zip", _zip({"a/1.png": png(8, 8), "a/2.png": png(8, 9)}))
    assert (detail["file"], detail["field"]) == ("2.png", "size")


def test_mot_seqinfo_disagreeing_with_the_images(api_client: TestClient, auth_headers: dict) -> None:
    import cv2
    import numpy as np

    frame = cv2.imencode(".jpg", np.zeros((20, 30, 3), np.uint8))[1].tobytes()
    info = "[Sequence]\nname=S\nimDir=img1\nframeRate=10\nseqLength=3\nimWidth=30\nimHeight=20\nimExt=.jpg\n"
    members = {"S/seqinfo.ini": info.encode(), "S/img1/000001.jpg": frame, "S/img1/000002.jpg": frame}
    detail = _post(api_client, auth_headers, "S.zip", _zip(members))
    assert (detail["file"], detail["field"]) == ("seqinfo.ini", "seqLength")
    members["S/img1/000003.jpg"] = frame
    members["S/gt/gt.txt"] = b"1,1,1,1,5,5,1,1,1\n4,1,1,1,5,5,1,1,1\n"
    detail = _post(api_client, auth_headers, "S.zip", _zip(members))
    assert (detail["file"], detail["line"], detail["field"]) == ("gt.txt", 2, "frame")
